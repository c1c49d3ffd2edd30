"""tikernels.label against cv2.connectedComponentsWithStats (tikernels.reference.label).

OpenCV may number components differently, so each comparison first puts the
reference in raster order of first pixels (the numbering ``label`` promises,
worked out here from OpenCV's label image with ``np.unique(...,
return_index=True)``) and then demands exact equality of the stats rows and of
the label images.  Independent of that ordering, the sorted stats rows must
agree and the two label images must correspond by a bijection of labels.
"""

import concurrent.futures
import contextlib
import os
import re
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tikernels
from tikernels import _labeling
from tikernels import reference as ref

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _runtime():
    # taichi 1.7.4 calls the deprecated locale.getdefaultlocale() when imported, and the
    # pytest config turns warnings into errors: start the runtime with that one ignored.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "'locale.getdefaultlocale' is deprecated", DeprecationWarning)
        tikernels.init()


# --------------------------------------------------------------------------- helpers
def raster_reference(mask, connectivity):
    """OpenCV's result renumbered 1..n in raster order of each component's first pixel."""
    stats, labels = ref.label(mask, connectivity=connectivity, return_labels=True)
    n = len(stats)
    flat = labels.ravel()
    lab, first = np.unique(flat, return_index=True)
    fg = lab != 0
    lab, first = lab[fg], first[fg]
    order = lab[np.argsort(first)]  # old labels in raster order of first pixels
    new_of_old = np.zeros(n + 1, np.int32)
    new_of_old[order] = np.arange(1, n + 1, dtype=np.int32)
    return stats[order - 1], new_of_old[labels]


def sorted_rows(stats):
    return stats[np.lexsort(stats.T[::-1])] if len(stats) else stats


def assert_bijection(ours, theirs):
    assert ours.shape == theirs.shape
    assert np.array_equal(ours == 0, theirs == 0), "foreground differs"
    fg = ours != 0
    a, b = ours[fg].astype(np.int64), theirs[fg].astype(np.int64)
    pairs = np.unique(a * (int(b.max(initial=0)) + 1) + b)
    assert len(np.unique(a)) == len(pairs) == len(np.unique(b)), "labels are not a bijection"


def check(mask, connectivity=8):
    """Full comparison with the reference; returns our (stats, labels)."""
    stats, labels = tikernels.label(mask, connectivity=connectivity, return_labels=True)
    only_stats, none = tikernels.label(mask, connectivity=connectivity)
    m = np.asarray(mask) != 0
    ref_stats, ref_labels = ref.label(m.astype(np.uint8), connectivity=connectivity, return_labels=True)
    want_stats, want_labels = raster_reference(m.astype(np.uint8), connectivity)

    assert none is None
    for s in (stats, only_stats):
        assert s.dtype == np.int32 and s.ndim == 2 and s.shape[1] == 5 and s.flags.c_contiguous
    assert labels.dtype == np.int32 and labels.shape == m.shape
    np.testing.assert_array_equal(sorted_rows(stats), sorted_rows(ref_stats))
    assert_bijection(labels, ref_labels)
    np.testing.assert_array_equal(stats, want_stats)  # numbering: raster order of first pixels
    np.testing.assert_array_equal(labels, want_labels)
    np.testing.assert_array_equal(only_stats, stats)
    assert int(stats[:, 4].sum()) == int(np.count_nonzero(m))
    return stats, labels


def checkerboard(h, w):
    return ((np.add.outer(np.arange(h), np.arange(w)) % 2) == 0).astype(np.uint8) * 255


def spiral(n):
    """A square spiral with 1-pixel arms and 1-pixel gaps: one long winding component."""
    m = np.zeros((n, n), np.uint8)
    lengths = [n - 1] + [k for k in range(n - 1, 0, -2) for _ in (0, 1)]
    y = x = 0
    m[0, 0] = 1
    for i, length in enumerate(lengths):
        dy, dx = [(0, 1), (1, 0), (0, -1), (-1, 0)][i % 4]
        for _ in range(length):
            y, x = y + dy, x + dx
            m[y, x] = 1
    return m


def rings(n, step=2):
    """Concentric square rings (every ``step``-th distance from the border)."""
    y, x = np.mgrid[:n, :n]
    d = np.minimum(np.minimum(y, x), np.minimum(n - 1 - y, n - 1 - x))
    return (d % step == 0).astype(np.uint8)


# --------------------------------------------------------------------------- reference equality
def _default_algorithm(mask, connectivity):
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=connectivity, ltype=cv2.CV_32S)
    return stats[1:, :5], labels


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("connectivity", [8, 4])
def test_reference_label_is_the_default_algorithm(rng, connectivity, threads):
    # ref.label runs CCL_GRANA for speed: the same numbering and stats as OpenCV's default algorithm
    import cv2

    img = (rng.random((270, 480)) * 60).astype(np.uint8)
    for _ in range(40):
        y, x = rng.integers(0, 250), rng.integers(0, 440)
        img[y : y + 12, x : x + 30 : 3] = 220
    masks = [ref.candidate_map(img)[0] != 0, checkerboard(31, 45) != 0, spiral(63) != 0, rings(40) != 0]
    masks += [rng.random(shape) < d for shape in ((1, 1), (7, 300), (480, 640), (533, 800))
              for d in (0.02, 0.13, 0.5, 0.9)]
    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        for m in masks:
            m = m.astype(np.uint8)
            stats, labels = ref.label(m, connectivity=connectivity, return_labels=True)
            want_stats, want_labels = _default_algorithm(m, connectivity)
            np.testing.assert_array_equal(stats, want_stats)
            np.testing.assert_array_equal(labels, want_labels)
    finally:
        cv2.setNumThreads(before)


@pytest.mark.slow
@pytest.mark.parametrize("connectivity", [8, 4])
@pytest.mark.parametrize("density", [0.02, 0.2, 0.45, 0.5, 0.6, 0.8, 0.97])
@pytest.mark.parametrize("shape", [(37, 53), (64, 64), (100, 129), (7, 300)])
def test_random_masks(rng, shape, density, connectivity):
    mask = (rng.random(shape) < density).astype(np.uint8) * 255
    check(mask, connectivity)


@pytest.mark.parametrize("connectivity", [8, 4])
def test_all_background(connectivity):
    stats, labels = tikernels.label(np.zeros((17, 23), np.uint8), connectivity=connectivity, return_labels=True)
    assert stats.shape == (0, 5) and stats.dtype == np.int32
    assert labels.dtype == np.int32 and not labels.any()
    assert tikernels.label(np.zeros((17, 23), np.uint8))[0].shape == (0, 5)


@pytest.mark.parametrize("connectivity", [8, 4])
@pytest.mark.parametrize("shape", [(1, 1), (1, 70), (70, 1), (13, 64), (9, 65), (480, 640)])
def test_all_foreground(shape, connectivity):
    h, w = shape
    stats, labels = check(np.full(shape, 255, np.uint8), connectivity)
    np.testing.assert_array_equal(stats, [[0, 0, w, h, h * w]])
    assert np.all(labels == 1)


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (8, 8), (31, 45), (64, 129)])
def test_checkerboard(shape):
    h, w = shape
    mask = checkerboard(h, w)
    s8, _ = check(mask, 8)
    assert len(s8) == 1
    s4, _ = check(mask, 4)
    assert len(s4) == np.count_nonzero(mask)  # every pixel alone
    assert np.all(s4[:, 2:] == 1)


@pytest.mark.parametrize("connectivity", [8, 4])
def test_single_pixels(connectivity):
    mask = np.zeros((40, 50), np.uint8)
    pts = [(0, 0), (0, 49), (39, 0), (39, 49), (20, 7), (20, 9), (5, 31)]
    for y, x in pts:
        mask[y, x] = 1
    stats, labels = check(mask, connectivity)
    want = sorted(pts)
    np.testing.assert_array_equal(stats, [[x, y, 1, 1, 1] for y, x in want])


@pytest.mark.parametrize("n", [1, 2, 9, 64, 200])
def test_diagonal_lines(n):
    main = np.eye(n, dtype=np.uint8)
    anti = main[:, ::-1]
    for mask in (main, anti):
        s8, _ = check(mask, 8)
        assert len(s8) == 1
        s4, _ = check(mask, 4)
        assert len(s4) == n
    cross = np.maximum(main, anti)
    assert len(check(cross, 8)[0]) == 1
    check(cross, 4)


@pytest.mark.parametrize("n", [5, 16, 63, 150, 401])
def test_spirals_and_rings(n):
    for mask in (spiral(n), rings(n), rings(n, 3)):
        for connectivity in (8, 4):
            check(mask, connectivity)
    s, _ = check(spiral(n), 4)
    assert len(s) == 1  # one winding component: a long union chain


def test_comb_and_zigzag():
    # a comb: many vertical teeth joined only at the very bottom row (deep merges at the end)
    comb = np.zeros((300, 257), np.uint8)
    comb[:, ::2] = 1
    comb[-1] = 1
    s, _ = check(comb, 4)
    assert len(s) == 1
    # teeth joined only at the top, and alternately at top and bottom (a serpentine)
    check(comb[::-1], 4)
    snake = np.zeros((129, 300), np.uint8)
    snake[::2] = 1
    snake[1::4, -1] = 1
    snake[3::4, 0] = 1
    s, _ = check(snake, 4)
    assert len(s) == 1


@pytest.mark.parametrize("w", list(range(1, 20)) + [63, 64, 65, 127, 128, 129, 255, 1000])
def test_widths(rng, w):
    for h in (1, 3, 16):
        for density in (0.3, 0.7):
            mask = (rng.random((h, w)) < density).astype(np.uint8)
            check(mask, 8)
            check(mask, 4)


@pytest.mark.parametrize("h", [1, 2, 9, 100, 2500])
def test_columns(rng, h):
    mask = (rng.random((h, 1)) < 0.5).astype(np.uint8)
    check(mask, 8)
    check(mask, 4)


@pytest.mark.slow
def test_full_hd(rng):
    for density in (0.1, 0.5):
        mask = (rng.random((1080, 1920)) < density).astype(np.uint8) * 255
        check(mask, 8)
    check(mask, 4)


def test_candidate_mask_of_a_photo(rng):
    # a photo-like image: smooth blobs plus strokes; the real photo case is in test_real_photo
    img = (rng.random((270, 480)) * 60).astype(np.uint8)
    for _ in range(40):
        y, x = rng.integers(0, 250), rng.integers(0, 440)
        img[y : y + 12, x : x + 30 : 3] = 220
    mask, _ = ref.candidate_map(img)
    check(mask, 8)
    check(mask, 4)


@pytest.mark.slow
@pytest.mark.data
def test_real_photo(data_dir):
    import cv2

    path = sorted((data_dir / "msra-td500" / "train" / "images").iterdir())[0]
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    for size in ((640, 480), (1920, 1080)):
        mask, _ = ref.candidate_map(cv2.resize(gray, size, interpolation=cv2.INTER_AREA))
        check(mask, 8)
        check(mask, 4)


def test_input_kinds(rng):
    base = (rng.random((33, 47)) < 0.4)
    want, want_labels = tikernels.label(base.astype(np.uint8) * 255, return_labels=True)
    values = base * rng.integers(1, 256, base.shape)  # any nonzero value is foreground
    for mask in (base, base.astype(np.int64), values, values.astype(np.float32), values.astype(np.uint8)):
        got, got_labels = tikernels.label(mask, return_labels=True)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_labels, want_labels)
    # non-contiguous views
    big = (rng.random((66, 94)) < 0.4).astype(np.uint8)
    shifted = np.zeros(66 * 96 + 1, np.uint8)[1:].reshape(66, 96)  # contiguous, not 8-byte aligned
    shifted[:, :94] = big
    for view in (big[::2, ::2], big[:, 1:48], big.T, big[1:, 3:], shifted):
        assert not view.flags.c_contiguous or view.ctypes.data % 8
        np.testing.assert_array_equal(tikernels.label(view)[0], tikernels.label(view.copy())[0])
        check(view, 8)
    # read-only input, left unchanged
    frozen = big.copy()
    frozen.flags.writeable = False
    check(frozen, 8)
    np.testing.assert_array_equal(frozen, big)


def test_results_are_fresh_arrays(rng):
    mask = (rng.random((20, 30)) < 0.5).astype(np.uint8)
    s1, l1 = tikernels.label(mask, return_labels=True)
    keep_s, keep_l = s1.copy(), l1.copy()
    s1[:] = -7
    l1[:] = -7
    tikernels.label(1 - mask, return_labels=True)
    s2, l2 = tikernels.label(mask, return_labels=True)
    np.testing.assert_array_equal(s2, keep_s)
    np.testing.assert_array_equal(l2, keep_l)
    assert s2.base is None and l2.base is None


@pytest.mark.slow
def test_scratch_grows_and_shrinks(rng):
    masks = [(rng.random(s) < 0.5).astype(np.uint8) for s in ((5, 5), (1500, 1501), (3, 3000), (7, 9))]
    for m in masks + masks[::-1]:
        check(m, 8)


# --------------------------------------------------------------------------- properties
@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(
    h=st.integers(1, 24),
    w=st.integers(1, 80),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    connectivity=st.sampled_from([4, 8]),
)
def test_property_matches_reference(h, w, density, seed, connectivity):
    mask = (np.random.default_rng(seed).random((h, w)) < density).astype(np.uint8)
    stats, labels = tikernels.label(mask, connectivity=connectivity, return_labels=True)
    want_stats, want_labels = raster_reference(mask, connectivity)
    np.testing.assert_array_equal(stats, want_stats)
    np.testing.assert_array_equal(labels, want_labels)
    assert int(stats[:, 4].sum()) == int(np.count_nonzero(mask))


# --------------------------------------------------------------------------- many blocks
@contextlib.contextmanager
def small_blocks():
    """Blocks of 2 rows (kernels built for it): small masks then exercise the
    lock-free merges of block boundaries that big images rely on."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_labeling, "_MIN_BLOCK", 2)
        mp.setattr(_labeling, "_BLOCKS_PER_THREAD", 1 << 20)
        yield


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(
    h=st.integers(1, 40),
    w=st.integers(1, 70),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    connectivity=st.sampled_from([4, 8]),
)
def test_property_many_blocks(h, w, density, seed, connectivity):
    mask = (np.random.default_rng(seed).random((h, w)) < density).astype(np.uint8)
    with small_blocks():
        stats, labels = tikernels.label(mask, connectivity=connectivity, return_labels=True)
    want_stats, want_labels = raster_reference(mask, connectivity)
    np.testing.assert_array_equal(stats, want_stats)
    np.testing.assert_array_equal(labels, want_labels)


@pytest.mark.slow
def test_deep_chains_many_blocks():
    comb = np.zeros((301, 130), np.uint8)
    comb[:, ::2] = 1
    comb[-1] = 1
    with small_blocks():
        for mask in (spiral(151), rings(120), comb, comb[::-1], checkerboard(99, 101)):
            for connectivity in (8, 4):
                check(mask, connectivity)


# --------------------------------------------------------------------------- threads
def test_thread_pool_matches_serial(rng):
    masks = [(rng.random(s) < d).astype(np.uint8) for s, d in
             [((480, 640), 0.5), ((31, 77), 0.3), ((200, 201), 0.6), ((1, 500), 0.5)] * 4]
    conns = [8, 4] * (len(masks) // 2)
    serial = [tikernels.label(m, connectivity=c, return_labels=bool(i % 2)) for i, (m, c) in enumerate(zip(masks, conns))]
    with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
        futures = [pool.submit(tikernels.label, m, connectivity=c, return_labels=bool(i % 2))
                   for i, (m, c) in enumerate(zip(masks, conns))]
        results = [f.result() for f in futures]
    for (s, l), (rs, rl) in zip(serial, results):
        np.testing.assert_array_equal(s, rs)
        if l is None:
            assert rl is None
        else:
            np.testing.assert_array_equal(l, rl)


@pytest.mark.slow
def test_independent_of_thread_count(tmp_path):
    """One Taichi runtime per process: other thread counts run in subprocesses."""
    script = textwrap.dedent(
        """
        import sys, warnings
        import numpy as np
        warnings.simplefilter("ignore")
        import tikernels
        rng = np.random.default_rng(7)
        masks = [(rng.random((300, 413)) < 0.5), (rng.random((1100, 70)) < 0.62)]
        out = {}
        for i, m in enumerate(masks):
            for c in (4, 8):
                out[f"s{i}{c}"], out[f"l{i}{c}"] = tikernels.label(m, connectivity=c, return_labels=True)
        from tikernels import _labeling
        _labeling._MIN_BLOCK, _labeling._BLOCKS_PER_THREAD = 2, 1 << 20  # many blocks
        out["s08b"], out["l08b"] = tikernels.label(masks[0], connectivity=8, return_labels=True)
        out["threads"] = tikernels.runtime_info().num_threads
        np.savez(sys.argv[1], **out)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    procs = {}
    for n in (1, 3):
        env_n = dict(env, TEXTLOC_NUM_THREADS=str(n))
        path = tmp_path / f"t{n}.npz"
        procs[n] = (path, subprocess.Popen([sys.executable, "-c", script, str(path)], env=env_n, cwd=tmp_path,
                                           stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    rng = np.random.default_rng(7)
    masks = [(rng.random((300, 413)) < 0.5), (rng.random((1100, 70)) < 0.62)]
    here = {}
    for i, m in enumerate(masks):
        for c in (4, 8):
            here[f"s{i}{c}"], here[f"l{i}{c}"] = tikernels.label(m, connectivity=c, return_labels=True)
    here["s08b"], here["l08b"] = here["s08"], here["l08"]
    for n, (path, proc) in procs.items():
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.decode(errors="replace")[-2000:]
        got = np.load(path)
        assert int(got["threads"]) == n
        for key, value in here.items():
            np.testing.assert_array_equal(got[key], value, err_msg=f"{key} with {n} threads")


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "mask, exc, match",
    [
        (np.zeros((4, 4, 3), np.uint8), ValueError, r"mask must be a 2-D array \(H, W\), got shape \(4, 4, 3\)"),
        (np.zeros(5, np.uint8), ValueError, r"mask must be a 2-D array \(H, W\), got shape \(5,\)"),
        (np.zeros((0, 5), np.uint8), ValueError, r"mask must not be empty, got shape \(0, 5\)"),
        (np.full((3, 3), 0.5), TypeError, r"mask has dtype float64 with values that do not fit uint8 losslessly"),
        (np.full((3, 3), 300, np.int32), TypeError, r"mask has dtype int32 with values that do not fit uint8"),
        (np.full((3, 3), -1, np.int8), TypeError, r"mask has dtype int8 with values that do not fit uint8"),
        (np.zeros((3, 3), np.complex64), TypeError, r"mask has unsupported dtype complex64"),
        (None, TypeError, r"mask must be a 2-D \(H, W\) uint8 array.*got NoneType"),
        ("mask", TypeError, r"mask must be a 2-D \(H, W\) uint8 array.*got str"),
    ],
)
def test_bad_mask(mask, exc, match):
    with pytest.raises(exc, match=match):
        tikernels.label(mask)


@pytest.mark.parametrize("connectivity", [0, 6, 1, 2, -8, 16, "8", None, 8.0, True, [8]])
def test_bad_connectivity(connectivity):
    with pytest.raises(ValueError, match=re.escape(f"connectivity must be 4 or 8, got {connectivity!r}")):
        tikernels.label(np.ones((3, 3), np.uint8), connectivity=connectivity)


@pytest.mark.parametrize("return_labels", [1, "yes", None])
def test_bad_return_labels(return_labels):
    with pytest.raises(TypeError, match=rf"return_labels must be a bool, got {return_labels!r}"):
        tikernels.label(np.ones((3, 3), np.uint8), return_labels=return_labels)


def test_connectivity_numpy_int():
    mask = checkerboard(6, 6)
    assert len(tikernels.label(mask, connectivity=np.int64(4))[0]) == 18
    assert len(tikernels.label(mask, connectivity=np.uint8(8))[0]) == 1
