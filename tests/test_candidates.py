"""The fused candidate map against the OpenCV chain of tikernels.reference.candidate_map.

Both the mask and the threshold ``t`` must be identical for every smoothing,
threshold mode and size tried, on seeded random, text-like and adversarial
images (and a real photograph when ../shared/data is present).
"""

from __future__ import annotations

import concurrent.futures
import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

import tikernels
from tikernels import reference as ref
from tikernels._candidates_thresholds import _mean_table, otsu_level

HYP = settings(deadline=None, max_examples=50, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def text_like(shape, rng):
    """Noisy background with a few dark 'words' of thin strokes."""
    h, w = shape
    img = np.clip(rng.normal(170, 12, shape), 0, 255)
    for _ in range(max(1, h * w // 4000)):
        y, x = int(rng.integers(0, max(1, h - 12))), int(rng.integers(0, max(1, w - 40)))
        for k in range(int(rng.integers(3, 8))):
            x0 = x + 6 * k
            img[y : y + 10, x0 : x0 + 2] = rng.integers(20, 80)
            img[y : y + 2, x0 : x0 + 5] = rng.integers(20, 80)
    return img.astype(np.uint8)


def check(img, **kw):
    ref_kw = dict(kw)
    mask, t = tikernels.candidate_map(img, **kw)
    rmask, rt = ref.candidate_map(img, **ref_kw)
    assert t == rt, f"t {t} != {rt} for {kw} shape {img.shape}"
    assert isinstance(t, int)
    assert mask.dtype == np.uint8 and mask.shape == img.shape and mask.flags.c_contiguous
    assert_array_equal(mask, rmask, err_msg=f"{kw} shape {img.shape}")
    return mask, t


MODES = [
    dict(threshold_mode="mean"),
    dict(threshold_mode="mean", threshold_factor=0.8),
    dict(threshold_mode="mean", threshold_factor=1.2),
    dict(threshold_mode="otsu"),
    dict(threshold_mode="otsu", threshold_factor=0.5),
    dict(threshold_mode="fixed", threshold_value=0),
    dict(threshold_mode="fixed", threshold_value=20),
    dict(threshold_mode="fixed", threshold_value=255),
]


@pytest.mark.slow
@pytest.mark.parametrize("smooth", ["morph", "box", "none"])
@pytest.mark.parametrize("mode", MODES, ids=lambda m: "-".join(str(v) for v in m.values()))
def test_modes_and_smoothings(smooth, mode, rng):
    for shape in [(60, 200), (37, 70)]:
        img = text_like(shape, rng)
        for close in [(3, 9), (1, 1), (2, 4), (5, 3)]:
            check(img, smooth=smooth, close_size=close, **mode)


@pytest.mark.slow
@pytest.mark.parametrize(
    "sizes",
    [
        dict(smooth_size=(1, 1), se_size=(1, 1), close_size=(1, 1)),
        dict(smooth_size=(2, 2), se_size=(1, 2), close_size=(2, 2)),
        dict(smooth_size=(4, 3), se_size=(2, 3), close_size=(7, 15)),
        dict(smooth_size=(5, 5), se_size=(3, 5), close_size=(3, 9)),
        dict(smooth_size=(3, 4), se_size=(1, 8), close_size=(4, 4)),
        dict(smooth_size=(1, 6), se_size=(4, 1), close_size=(9, 1)),
        dict(smooth_size=(6, 1), se_size=(5, 5), close_size=(1, 17)),
        dict(smooth_size=(8, 8), se_size=(9, 3), close_size=(15, 15)),
    ],
    ids=lambda d: "-".join(f"{a}x{b}" for a, b in d.values()),
)
@pytest.mark.parametrize("smooth", ["morph", "box", "none"])
def test_structuring_element_sizes(sizes, smooth, rng):
    img = text_like((50, 130), rng)
    for mode in [dict(threshold_mode="mean"), dict(threshold_mode="otsu")]:
        check(img, smooth=smooth, **sizes, **mode)


@pytest.mark.slow
@pytest.mark.parametrize("close", [(3, 63), (2, 64), (1, 65), (3, 130), (1, 255), (40, 70), (255, 3), (6, 200)],
                         ids=lambda c: f"{c[0]}x{c[1]}")
@pytest.mark.parametrize("shape", [(50, 300), (37, 64), (20, 129)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_wide_closings(close, shape, rng):
    """Closing windows and anchors spanning several 64-pixel bit words, and wider than the image."""
    img = text_like(shape, rng)
    for mode in [dict(threshold_mode="otsu", threshold_factor=0.8), dict(threshold_mode="fixed", threshold_value=3)]:
        check(img, smooth="box", close_size=close, **mode)


@pytest.mark.slow
@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (1, 200), (2, 7), (3, 63), (4, 65), (5, 127), (6, 128), (64, 64), (97, 53)], ids=str)
def test_adversarial_images(shape, rng):
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    bright = np.zeros(shape, np.uint8)
    bright[h // 2, w // 2] = 255
    dark = np.full(shape, 255, np.uint8)
    dark[h // 2, w // 2] = 0
    images = [
        np.zeros(shape, np.uint8),
        np.full(shape, 255, np.uint8),
        (((yy + xx) % 2) * 255).astype(np.uint8),
        bright,
        dark,
        rng.integers(0, 256, shape, dtype=np.uint8),
        (rng.random(shape) < 0.3).astype(np.uint8) * 255,
    ]
    for img in images:
        for smooth in ["morph", "box", "none"]:
            for mode in [dict(threshold_mode="mean"), dict(threshold_mode="otsu"), dict(threshold_mode="fixed", threshold_value=0)]:
                check(img, smooth=smooth, **mode)


@pytest.mark.slow
@pytest.mark.parametrize("smooth", ["morph", "box"])
@pytest.mark.parametrize("mode", ["mean", "otsu"])
def test_full_hd(smooth, mode, rng):
    img = text_like((1080, 1920), rng)
    check(img, smooth=smooth, threshold_mode=mode)


@pytest.mark.slow
@pytest.mark.data
def test_real_photograph(data_dir):
    paths = sorted((data_dir / "msra-td500" / "train" / "images").glob("*"))[:2]
    if not paths:
        pytest.skip("no MSRA-TD500 training images")
    for path in paths:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        for size in [(640, 480), (1277, 719)]:
            img = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
            for smooth in ["morph", "box"]:
                for mode in ["mean", "otsu"]:
                    check(img, smooth=smooth, threshold_mode=mode)


@pytest.mark.slow
@HYP
@given(
    h=st.integers(1, 30), w=st.integers(1, 100), seed=st.integers(0, 2**32 - 1),
    smooth=st.sampled_from(["morph", "box", "none"]), mode=st.sampled_from(["mean", "otsu", "fixed"]),
    ss=st.tuples(st.integers(1, 6), st.integers(1, 6)), se=st.tuples(st.integers(1, 6), st.integers(1, 6)),
    cs=st.tuples(st.integers(1, 9), st.integers(1, 12)), factor=st.sampled_from([0.0, 0.8, 1.0, 1.2, 3.0]),
    levels=st.sampled_from([2, 8, 256]), tv=st.integers(0, 255),
)
def test_random_configurations(h, w, seed, smooth, mode, ss, se, cs, factor, levels, tv):
    img = (np.random.default_rng(seed).integers(0, levels, (h, w)) * (255 // (levels - 1))).astype(np.uint8)
    kw = dict(smooth=smooth, smooth_size=ss, se_size=se, close_size=cs, threshold_mode=mode)
    if mode == "fixed":
        kw["threshold_value"] = tv
    else:
        kw["threshold_factor"] = factor
    check(img, **kw)


@pytest.mark.slow
def test_inputs_views_and_dtypes(rng):
    base = text_like((40, 150), rng)
    expected = ref.candidate_map(base[::2, ::3].copy())
    got = tikernels.candidate_map(base[::2, ::3])
    assert got[1] == expected[1]
    assert_array_equal(got[0], expected[0])
    for x in [base.astype(np.int64), base.astype(np.float64), np.asfortranarray(base)]:
        m, t = tikernels.candidate_map(x)
        rm, rt = ref.candidate_map(base)
        assert t == rt
        assert_array_equal(m, rm)
    b = base > 150
    m, t = tikernels.candidate_map(b)
    rm, rt = ref.candidate_map(b.astype(np.uint8))
    assert t == rt
    assert_array_equal(m, rm)


@pytest.mark.slow
def test_many_threads_give_serial_results(rng):
    images = [text_like((int(h), int(w)), rng) for h, w in rng.integers(20, 120, (12, 2))]
    configs = [
        dict(),
        dict(threshold_mode="otsu"),
        dict(smooth="box", threshold_mode="mean", threshold_factor=1.1),
        dict(smooth="none", threshold_mode="fixed", threshold_value=5),
        dict(se_size=(2, 3), close_size=(4, 7)),
    ]

    def job(i):
        return tikernels.candidate_map(images[i % len(images)], **configs[i % len(configs)])

    serial = [job(i) for i in range(40)]
    with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
        threaded = list(pool.map(job, range(40)))
    for (sm, st_), (tm, tt) in zip(serial, threaded):
        assert st_ == tt
        assert_array_equal(sm, tm)


# ------------------------------------------------------------ threshold rules
def _otsu_cv2(hist):
    img = np.repeat(np.arange(256, dtype=np.uint8), hist).reshape(1, -1)
    return int(cv2.threshold(img, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0])


def test_otsu_level_matches_opencv_including_ties():
    rng = np.random.default_rng(7)
    for trial in range(3000):
        kind = trial % 5
        n = int(rng.integers(1, 40))
        if kind == 0:
            vals = rng.integers(0, rng.integers(1, 8), n)
        elif kind == 1:
            vals = rng.choice(rng.integers(0, 256, rng.integers(1, 5)), n)
        elif kind == 2:  # symmetric histograms: exact ties between partitions
            k = int(rng.integers(2, 6))
            c = rng.integers(1, 6, k)
            c = np.concatenate([c, c[::-1]])
            vals = np.repeat(int(rng.integers(0, 200)) + int(rng.integers(1, 10)) * np.arange(len(c)), c)
        elif kind == 3:
            vals = np.minimum(rng.exponential(rng.uniform(0.5, 30), n * 50), 255)
        else:
            vals = rng.integers(0, 256, n * 20)
        hist = np.bincount(np.minimum(np.asarray(vals, np.int64).ravel(), 255), minlength=256)
        assert otsu_level(hist) == _otsu_cv2(hist), f"hist nonzero {np.nonzero(hist)[0].tolist()}"


def test_otsu_level_edge_cases():
    assert otsu_level(np.zeros(256, np.int64)) == 0
    h = np.zeros(256, np.int64)
    h[37] = 1000
    assert otsu_level(h) == _otsu_cv2(h)
    h[200] = 1
    assert otsu_level(h) == _otsu_cv2(h)


@pytest.mark.parametrize("factor", [0.0, 0.1, 0.8, 1.0, 1.2, 1 / 3, 2.5, 7.0, 1e6])
@pytest.mark.parametrize("n", [1, 7, 640 * 480, 1920 * 1080])
def test_mean_threshold_table_reproduces_float64_formula(factor, n):
    table = _mean_table(factor, n)

    def t_table(s):
        return int(np.count_nonzero(table[:255] <= s))

    def t_ref(s):
        return min(max(math.floor(factor * float(s) / n), 0), 255)

    rng = np.random.default_rng(3)
    probes = set(rng.integers(0, 255 * n + 1, 200).tolist()) | {0, 1, 255 * n}
    for k in range(255):
        if table[k] <= 255 * n:
            probes |= {int(table[k]) - 1, int(table[k]), int(table[k]) + 1}
    for s in sorted(p for p in probes if 0 <= p <= 255 * n):
        assert t_table(s) == t_ref(s), f"sum {s}"


# ------------------------------------------------------------------- errors
G = np.zeros((8, 8), np.uint8)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(smooth="median"), ValueError, "unsupported smooth, got 'median'"),
        (dict(smooth=None), ValueError, "unsupported smooth, got None"),
        (dict(threshold_mode="x"), ValueError, "unsupported threshold_mode, got 'x'"),
        (dict(threshold_mode="Mean"), ValueError, "unsupported threshold_mode, got 'Mean'"),
        (dict(threshold_mode="fixed"), ValueError, "threshold_value is required when threshold_mode='fixed'"),
        (dict(threshold_value=3), ValueError, "threshold_value is only used with threshold_mode='fixed', got 3"),
        (dict(threshold_mode="otsu", threshold_value=3), ValueError, "only used with threshold_mode='fixed'"),
        (dict(threshold_mode="fixed", threshold_value=256), ValueError, r"threshold_value must be in \[0, 255\], got 256"),
        (dict(threshold_mode="fixed", threshold_value=-1), ValueError, "threshold_value must be in"),
        (dict(threshold_mode="fixed", threshold_value=2.5), TypeError, "threshold_value must be an int, got 2.5"),
        (dict(threshold_mode="fixed", threshold_value=True), TypeError, "threshold_value must be an int"),
        (dict(threshold_factor=-0.1), ValueError, r"threshold_factor must be finite and >= 0, got -0.1"),
        (dict(threshold_factor=float("nan")), ValueError, "threshold_factor must be finite"),
        (dict(threshold_factor=float("inf")), ValueError, "threshold_factor must be finite"),
        (dict(threshold_factor="1"), TypeError, "threshold_factor must be a real number, got '1'"),
        (dict(threshold_factor=True), TypeError, "threshold_factor must be a real number"),
        (dict(smooth_size=(0, 4)), ValueError, r"smooth_size must be \(rows, cols\) with each in \[1, 255\], got \(0, 4\)"),
        (dict(se_size=(1, 5, 1)), TypeError, "se_size must be a pair"),
        (dict(close_size=(3, -9)), ValueError, r"close_size must be .* got \(3, -9\)"),
        (dict(close_size=(False, 9)), TypeError, "close_size must be a pair"),
        (dict(smooth="box", smooth_size=(16, 17)), ValueError, r"smooth_size must have rows \* cols <= 256"),
    ],
)
def test_errors(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        tikernels.candidate_map(G, **kwargs)


@pytest.mark.parametrize(
    "gray, exc, match",
    [
        (np.zeros((2, 3, 3), np.uint8), ValueError, r"gray must be a 2-D array \(H, W\), got shape \(2, 3, 3\)"),
        (np.zeros((4,), np.uint8), ValueError, "gray must be a 2-D array"),
        (np.full((3, 3), 256), TypeError, "gray has dtype int64 with values that do not fit uint8"),
        (np.full((3, 3), 0.25), TypeError, "losslessly"),
        ("image.png", TypeError, "gray must be"),
    ],
)
def test_image_errors(gray, exc, match):
    with pytest.raises(exc, match=match):
        tikernels.candidate_map(gray)


@pytest.mark.slow
def test_otsu_near_ties_fall_back_to_the_exact_level(monkeypatch, rng):
    # tiny three-level images make D histograms with exactly tied partitions; the kernel
    # flags them and Python decides exactly (otsu_level), which must be exercised here
    import tikernels._candidates_plan as cand  # (where _run looks otsu_level up)

    calls = []
    real = cand.otsu_level
    monkeypatch.setattr(cand, "otsu_level", lambda h: calls.append(1) or real(h))
    for _ in range(150):
        h, w = (int(v) for v in rng.integers(1, 12, 2))
        img = (rng.integers(0, 3, (h, w)) * 100).astype(np.uint8)
        for smooth in ["none", "morph"]:
            for se in [(1, 2), (1, 3), (2, 2)]:
                check(img, smooth=smooth, se_size=se, threshold_mode="otsu")
    assert calls, "no near-tie fallback was exercised"


# ------------------------------------------------------------------ candidate_regions
def _sorted_rows(a):
    return a[np.lexsort(a.T[::-1])] if len(a) else a


def check_regions(images, close_sizes, connectivity=8, **kw):
    """candidate_regions, with byte masks and with packed ones, against, per image, the reference chain
    and labelling (and tikernels.label's raster numbering); returns its result (byte masks)."""
    got = tikernels.candidate_regions(images, close_sizes=close_sizes, connectivity=connectivity, **kw)
    packed = tikernels.candidate_regions(images, close_sizes=close_sizes, connectivity=connectivity, packed=True,
                                         **kw)
    assert len(got) == len(images) == len(packed)
    for i, (img, cs, (mask, t, stats), (pmask, pt, pstats)) in enumerate(zip(images, close_sizes, got, packed)):
        rmask, rt = ref.candidate_map(img, close_size=cs, **kw)
        where = f"image {i} of {len(images)}, shape {img.shape}, close {cs}, {kw}"
        assert t == rt and isinstance(t, int) and pt == rt, where
        assert mask.dtype == np.uint8 and mask.shape == img.shape, where
        assert_array_equal(mask, rmask, err_msg=where)
        assert isinstance(pmask, tikernels.PackedMask) and pmask.shape == img.shape, where
        assert_array_equal(np.asarray(pmask), rmask, err_msg=where)
        assert stats.dtype == np.int32 and stats.shape[1:] == (5,), where
        assert_array_equal(_sorted_rows(stats), _sorted_rows(ref.label(rmask, connectivity=connectivity)[0]),
                           err_msg=where)
        assert_array_equal(stats, tikernels.label(rmask, connectivity=connectivity)[0], err_msg=where)
        assert_array_equal(pstats, stats, err_msg=where)
    return got


@pytest.mark.slow
@pytest.mark.parametrize("smooth", ["box", "morph", "none"])
@pytest.mark.parametrize("mode", [m for m in MODES if m.get("threshold_factor", 1.0) != 0.5])
def test_candidate_regions_match_per_image_reference(smooth, mode, rng):
    for _ in range(3):
        n = int(rng.integers(1, 5))
        images = [text_like((int(rng.integers(1, 90)), int(rng.integers(1, 200))), rng) for _ in range(n)]
        closes = [tuple(int(v) for v in rng.integers(1, 16, 2)) for _ in range(n)]
        check_regions(images, closes, connectivity=int(rng.choice([4, 8])), smooth=smooth, **mode)


@pytest.mark.slow
def test_candidate_regions_as_detect_calls_them(rng):
    # the default configuration's two passes: a 640x427 image and its packed coarse levels
    img = text_like((427, 640), rng)
    packed = np.full((213, 526), 170, np.uint8)
    packed[:, :320] = cv2.resize(img, (320, 213), interpolation=cv2.INTER_AREA)
    packed[:107, 366:526] = cv2.resize(img, (160, 107), interpolation=cv2.INTER_AREA)
    got = check_regions([img, packed], [(3, 15), (5, 15)], smooth="box", threshold_mode="otsu",
                        threshold_factor=0.8)
    assert all(len(st) > 0 for _, _, st in got)


@pytest.mark.slow
def test_candidate_regions_eight_images_and_one(rng):
    images = [rng.integers(0, 256, (int(rng.integers(5, 40)), int(rng.integers(5, 130))), dtype=np.uint8)
              for _ in range(tikernels.MAX_SEGMENTS)]
    check_regions(images, [(3, 9)] * len(images), threshold_mode="otsu")
    check_regions(images[:1], [(3, 9)], threshold_mode="otsu")


@pytest.mark.slow
def test_candidate_regions_near_ties_fall_back_to_the_exact_level(monkeypatch, rng):
    # as test_otsu_near_ties_fall_back_to_the_exact_level: tiny three-level images whose D histogram
    # has exactly tied partitions (found with candidate_map), launched beside untied images
    import tikernels._candidates_plan as cand  # (where _run looks otsu_level up)

    calls = []
    real = cand.otsu_level
    monkeypatch.setattr(cand, "otsu_level", lambda h: calls.append(1) or real(h))
    kw = dict(smooth="none", se_size=(1, 3), threshold_mode="otsu")
    tied = []
    for _ in range(400):
        img = (rng.integers(0, 3, tuple(int(v) for v in rng.integers(1, 12, 2))) * 100).astype(np.uint8)
        n = len(calls)
        tikernels.candidate_map(img, **kw)
        if len(calls) > n:
            tied.append(img)
    assert len(tied) >= 4, "no near-tie image found"
    calls.clear()
    for k in range(0, len(tied) - 1, 2):
        images = [text_like((30, 70), rng), tied[k], text_like((9, 20), rng), tied[k + 1]]
        check_regions(images, [(3, 9), (1, 1), (3, 3), (2, 5)], **kw)
    assert calls, "no near-tie fallback was exercised"


@pytest.mark.slow
def test_candidate_regions_in_threads_equal_serial(rng):
    groups = [[text_like((int(rng.integers(10, 120)), int(rng.integers(10, 300))), rng) for _ in range(2)]
              for _ in range(12)]

    def job(images):
        return tikernels.candidate_regions(images, close_sizes=[(3, 15), (5, 15)], smooth="box",
                                           threshold_mode="otsu", threshold_factor=0.8)

    serial = [job(g) for g in groups]
    with concurrent.futures.ThreadPoolExecutor(max_workers=6) as pool:
        threaded = list(pool.map(job, groups))
    for a, b in zip(serial, threaded):
        for (ma, ta, sa), (mb, tb, sb) in zip(a, b):
            assert ta == tb
            assert_array_equal(ma, mb)
            assert_array_equal(sa, sb)


@pytest.mark.slow
def test_packed_mask_slices_like_an_array(rng):
    # crops at every bit offset and size, across word boundaries, against the byte mask's own slices
    img = text_like((70, 300), rng)
    (mask, _, _), = tikernels.candidate_regions([img], close_sizes=[(3, 15)], smooth="box", threshold_mode="otsu")
    (pm, _, _), = tikernels.candidate_regions([img], close_sizes=[(3, 15)], smooth="box", threshold_mode="otsu",
                                              packed=True)
    assert mask.any() and repr(pm) == "PackedMask(shape=(70, 300))"
    for _ in range(200):
        y0, x0 = int(rng.integers(0, 70)), int(rng.integers(0, 300))
        y1, x1 = y0 + int(rng.integers(0, 40)), x0 + int(rng.integers(0, 140))
        sub = pm[y0:y1, x0:x1]
        assert sub.shape == mask[y0:y1, x0:x1].shape
        assert_array_equal(np.asarray(sub), mask[y0:y1, x0:x1])
        assert_array_equal(sub.bits(), mask[y0:y1, x0:x1] // 255)
        assert_array_equal(np.asarray(sub[1:, 3:]), mask[y0:y1, x0:x1][1:, 3:])  # a window of a window
    assert_array_equal(np.asarray(pm[-5:, :-7]), mask[-5:, :-7])
    assert np.asarray(pm[3:3, :]).shape == (0, 300)
    assert np.asarray(pm, dtype=bool).dtype == bool


@pytest.mark.parametrize("key", [1, (slice(None), 2), (slice(None, None, 2), slice(None)), "x",
                                 (slice(None),) * 3])
def test_packed_mask_refuses_other_indexing(key):
    pm = tikernels.PackedMask(np.zeros((2, 1), np.uint64), 0, 0, (2, 64))
    with pytest.raises(TypeError, match="a PackedMask takes \\[rows, cols\\] slices with step 1, got"):
        pm[key]


@pytest.mark.parametrize(
    "images, kwargs, exc, match",
    [
        ([np.zeros((4, 4), np.uint8)], {"packed": "yes"}, TypeError, "packed must be a bool, got 'yes'"),
        (np.zeros((2, 4, 4), np.uint8), {}, TypeError, "images must be a list or tuple of 2-D arrays, got ndarray"),
        ([], {}, ValueError, "images must hold 1 to 8 images, got 0"),
        ([np.zeros((4, 4), np.uint8)] * 9, {"close_sizes": [(1, 1)] * 9}, ValueError, "got 9"),
        ([np.zeros((4, 4), np.uint8)] * 2, {"close_sizes": [(1, 1)]}, ValueError,
         r"close_sizes must be a list or tuple of one \(rows, cols\) per image \(2\)"),
        ([np.zeros((4, 4), np.uint8), np.zeros(4, np.uint8)], {}, ValueError, r"images\[1\] must be a 2-D array"),
        ([np.zeros((4, 4), np.uint8)], {"close_sizes": [(0, 3)]}, ValueError, r"close_sizes\[0\]"),
        ([np.zeros((4, 4), np.uint8)], {"connectivity": 6}, ValueError, "connectivity must be 4 or 8, got 6"),
        ([np.zeros((4, 4), np.uint8)], {"smooth": "x"}, ValueError, "unsupported smooth, got 'x'"),
        ([np.zeros((4, 4), np.uint8)], {"threshold_mode": "fixed"}, ValueError, "threshold_value is required"),
    ],
)
def test_candidate_regions_errors(images, kwargs, exc, match):
    kwargs = {"close_sizes": [(3, 9)] * (len(images) if isinstance(images, list) else 1), **kwargs}
    with pytest.raises(exc, match=match):
        tikernels.candidate_regions(images, **kwargs)
