"""tikernels erode/dilate/opening/closing/box_filter/absdiff/threshold against OpenCV, bit-exact.

The references are the OpenCV calls of :mod:`tikernels.reference`.  Images are
seeded random or adversarial (constant, checkerboard, single pixel, widths
that are not multiples of 8 or 64).
"""

from __future__ import annotations

import concurrent.futures

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

import tikernels
from tikernels import reference as ref

MORPH = {
    "erode": (tikernels.erode, ref.erode),
    "dilate": (tikernels.dilate, ref.dilate),
    "opening": (tikernels.opening, ref.opening),
    "closing": (tikernels.closing, ref.closing),
}
ALL = {**MORPH, "box_filter": (tikernels.box_filter, ref.box_filter)}
SIZES_1_15 = [(r, c) for r in range(1, 16) for c in range(1, 16)]
HYP = settings(deadline=None, max_examples=60, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def adversarial(shape, rng):
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    bright = np.zeros(shape, np.uint8)
    bright[h // 2, w // 2] = 255
    dark = np.full(shape, 200, np.uint8)
    dark[h // 3, (2 * w) // 3] = 0
    return {
        "random": rng.integers(0, 256, shape, dtype=np.uint8),
        "zeros": np.zeros(shape, np.uint8),
        "full": np.full(shape, 255, np.uint8),
        "checker": (((yy + xx) % 2) * 255).astype(np.uint8),
        "checker3": (((yy // 3 + xx // 2) % 2) * 255).astype(np.uint8),
        "bright_pixel": bright,
        "dark_pixel": dark,
        "binary": (rng.random(shape) < 0.5).astype(np.uint8) * 255,
        "low": rng.integers(0, 4, shape, dtype=np.uint8),
    }


@pytest.mark.slow
@pytest.mark.parametrize("op", sorted(ALL))
def test_every_size_1_to_15(op, rng):
    ours, reference = ALL[op]
    images = [rng.integers(0, 256, (23, 37), dtype=np.uint8), rng.integers(0, 256, (9, 70), dtype=np.uint8)]
    for img in images:
        for k in SIZES_1_15:
            assert_array_equal(ours(img, k), reference(img, k), err_msg=f"{op} ksize={k} shape={img.shape}")


SHAPES = [(1, 1), (1, 7), (7, 1), (1, 64), (2, 63), (3, 65), (5, 127), (4, 128), (6, 129), (11, 9), (2, 200), (70, 3)]
SOME_SIZES = [(1, 1), (1, 2), (2, 1), (2, 2), (3, 4), (4, 3), (5, 5), (8, 3), (1, 15), (15, 1), (15, 15)]


@pytest.mark.slow
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_adversarial_images_and_odd_widths(shape, rng):
    for name, img in adversarial(shape, rng).items():
        for op, (ours, reference) in ALL.items():
            for k in SOME_SIZES:
                assert_array_equal(ours(img, k), reference(img, k), err_msg=f"{op} {name} ksize={k} shape={shape}")


@pytest.mark.parametrize("op", sorted(MORPH))
def test_large_structuring_elements(op, rng):
    ours, reference = MORPH[op]
    img = rng.integers(0, 256, (40, 300), dtype=np.uint8)
    for k in [(255, 255), (1, 255), (255, 1), (16, 64), (100, 30), (3, 200), (65, 65), (128, 1), (1, 128)]:
        assert_array_equal(ours(img, k), reference(img, k), err_msg=f"{op} ksize={k}")


@pytest.mark.slow
def test_box_large_windows(rng):
    img = rng.integers(0, 256, (40, 300), dtype=np.uint8)
    for k in [(1, 255), (255, 1), (16, 16), (2, 128), (128, 2), (1, 200)]:
        assert_array_equal(tikernels.box_filter(img, k), ref.box_filter(img, k), err_msg=f"ksize={k}")


def _all_sums_image(r, c):
    """r rows whose c-column window sums at row r // 2 take every value 0 .. 255 * r * c once.

    Column j holds ``min(j // c, 255 r)`` spread over its r pixels, so sliding
    the window one column adds exactly 1 to its sum.
    """
    n = r * c
    cols = np.minimum(np.arange(255 * n + c) // c, 255 * r)
    q, rem = np.divmod(cols, r)
    return (q[None, :] + (np.arange(r)[:, None] < rem[None, :])).astype(np.uint8)


@pytest.mark.slow
@pytest.mark.parametrize("r", range(1, 16))
def test_box_every_possible_sum_every_size(r):
    for c in range(1, 16):
        img = _all_sums_image(r, c)
        # the image really produces every sum at the anchor row
        sums = cv2.boxFilter(img.astype(np.float64), -1, (c, r), normalize=False, borderType=cv2.BORDER_REPLICATE)
        assert set(np.rint(sums[r // 2]).astype(np.int64)) >= set(range(255 * r * c + 1))
        assert_array_equal(tikernels.box_filter(img, (r, c)), ref.box_filter(img, (r, c)), err_msg=f"ksize={(r, c)}")


@pytest.mark.slow
def test_box_magic_equals_opencv_fixed_point_for_every_size_and_sum():
    # OpenCV 5.1's ColumnSum<ushort, uchar>: scale = floor(2^23 / n) (+1 when frac >= 0.5, else
    # delta + 1), delta = n // 2, result (sum + delta) * scale >> 23; box_rows uses one 32-bit
    # product (x * M) >> k instead
    from tikernels._swar import box_magic

    for n in range(1, 257):
        scale, delta = (1 << 23) // n, n // 2
        if (1 << 23) / n - scale < 0.5:
            delta += 1
        else:
            scale += 1
        x = np.arange(255 * n + 1, dtype=np.int64) + delta
        m = box_magic(n)
        mul, k = m & 0xFFFF, (m >> 16) & 31
        assert m >> 21 == delta and 0 < mul < 1 << 16 and x.max() * mul < 1 << 32
        assert_array_equal((x * mul) >> k, (x * scale) >> 23, err_msg=f"n={n}")


@pytest.mark.parametrize("ksize", [(1, 2), (2, 1)])
@pytest.mark.parametrize("w", [1, 7, 15, 16, 17, 31, 33, 64, 65, 100, 640])
def test_box_two_pixel_overflow_matches_opencv_simd_and_tail(ksize, w):
    # sum 510 over 2 pixels: OpenCV's fixed point gives 256, saturated to 255 in its SIMD
    # body and wrapped to 0 in its scalar tail; we reproduce both
    img = np.full((3, w), 255, np.uint8)
    assert_array_equal(tikernels.box_filter(img, ksize), ref.box_filter(img, ksize))


@HYP
@given(
    h=st.integers(1, 40), w=st.integers(1, 140), kr=st.integers(1, 15), kc=st.integers(1, 15),
    op=st.sampled_from(sorted(ALL)), seed=st.integers(0, 2**32 - 1), levels=st.sampled_from([2, 16, 256]),
)
def test_random_shapes_sizes_match_reference(h, w, kr, kc, op, seed, levels):
    img = (np.random.default_rng(seed).integers(0, levels, (h, w)) * (255 // (levels - 1))).astype(np.uint8)
    ours, reference = ALL[op]
    assert_array_equal(ours(img, (kr, kc)), reference(img, (kr, kc)))


@HYP
@given(h=st.integers(1, 30), w=st.integers(1, 100), kr=st.integers(1, 15), kc=st.integers(1, 15), seed=st.integers(0, 2**32 - 1))
def test_duality(h, w, kr, kc, seed):
    x = np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)
    assert_array_equal(tikernels.erode(x, (kr, kc)), 255 - tikernels.dilate(255 - x, (kr, kc)))
    assert_array_equal(tikernels.opening(x, (kr, kc)), 255 - tikernels.closing(255 - x, (kr, kc)))


@HYP
@given(h=st.integers(1, 30), w=st.integers(1, 100), kr=st.integers(0, 7), kc=st.integers(0, 7), seed=st.integers(0, 2**32 - 1))
def test_opening_below_closing_above_for_symmetric_rectangles(h, w, kr, kc, seed):
    # only odd sizes: OpenCV does not reflect the rectangle, so with even sizes the
    # opening is not anti-extensive
    k = (2 * kr + 1, 2 * kc + 1)
    x = np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)
    assert np.all(tikernels.opening(x, k) <= x)
    assert np.all(tikernels.closing(x, k) >= x)


@pytest.mark.parametrize("shape", [(1, 1), (5, 9), (64, 64), (33, 130), (480, 640)], ids=str)
def test_absdiff(shape, rng):
    a = rng.integers(0, 256, shape, dtype=np.uint8)
    b = rng.integers(0, 256, shape, dtype=np.uint8)
    assert_array_equal(tikernels.absdiff(a, b), ref.absdiff(a, b))
    assert_array_equal(tikernels.absdiff(a, a), np.zeros(shape, np.uint8))
    ext_a = np.where(rng.random(shape) < 0.5, 0, 255).astype(np.uint8)
    assert_array_equal(tikernels.absdiff(ext_a, 255 - ext_a), ref.absdiff(ext_a, 255 - ext_a))


@pytest.mark.parametrize("thresh", [-5, -1, 0, 1, 100, 127, 128, 254, 255, 256, 1000])
@pytest.mark.parametrize("maxval", [255, 128, 1, 0])
def test_threshold(thresh, maxval, rng):
    img = rng.integers(0, 256, (13, 70), dtype=np.uint8)
    img[0, :3] = [0, 255, 128]
    assert_array_equal(tikernels.threshold(img, thresh, maxval=maxval), ref.threshold(img, thresh, maxval=maxval))


def test_out_parameter_and_in_place(rng):
    img = rng.integers(0, 256, (20, 70), dtype=np.uint8)
    expected = ref.dilate(img, (3, 5))
    out = np.empty_like(img)
    got = tikernels.dilate(img, (3, 5), out=out)
    assert got is out
    assert_array_equal(out, expected)
    inplace = img.copy()
    assert tikernels.dilate(inplace, (3, 5), out=inplace) is inplace
    assert_array_equal(inplace, expected)
    big = np.zeros((20, 140), np.uint8)
    view = big[:, ::2]  # a non-contiguous out is written through
    assert tikernels.erode(img, (2, 2), out=view) is view
    assert_array_equal(view, ref.erode(img, (2, 2)))
    out64 = np.empty((20, 64), np.uint8)
    img64 = img[:, :64].copy()
    assert tikernels.box_filter(img64, (3, 3), out=out64) is out64
    assert_array_equal(out64, ref.box_filter(img64, (3, 3)))


def test_results_are_fresh_arrays(rng):
    img = rng.integers(0, 256, (8, 64), dtype=np.uint8)
    a = tikernels.erode(img, (3, 3))
    b = tikernels.erode(img, (3, 3))
    assert a is not b and not np.shares_memory(a, b) and not np.shares_memory(a, img)
    assert a.flags.c_contiguous and a.dtype == np.uint8 and a.shape == img.shape


def test_lossless_inputs_and_views(rng):
    base = rng.integers(0, 256, (30, 90), dtype=np.uint8)
    inputs = {
        "strided": base[::2, ::3],
        "transposed": base.T,
        "fortran": np.asfortranarray(base),
        "int64": base.astype(np.int64),
        "float": base.astype(np.float32),
        "bool": base > 128,
        "list": base[:3, :5].tolist(),
    }
    for name, x in inputs.items():
        x8 = np.ascontiguousarray(np.asarray(x), dtype=np.uint8)
        for op, (ours, reference) in ALL.items():
            assert_array_equal(ours(x, (3, 4)), reference(x8, (3, 4)), err_msg=f"{op} {name}")
        assert_array_equal(tikernels.threshold(x, 0), ref.threshold(x8, 0))
        assert_array_equal(tikernels.absdiff(x, x8), np.zeros_like(x8))


def test_many_threads_give_serial_results(rng):
    images = [rng.integers(0, 256, (int(h), int(w)), dtype=np.uint8) for h, w in rng.integers(1, 90, (24, 2))]

    def job(i):
        img = images[i % len(images)]
        k = (1 + i % 5, 1 + (i * 7) % 9)
        return [
            tikernels.erode(img, k),
            tikernels.closing(img, k),
            tikernels.box_filter(img, k),
            tikernels.absdiff(img, 255 - img),
            tikernels.threshold(img, i * 9),
        ]

    serial = [job(i) for i in range(48)]
    with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
        threaded = list(pool.map(job, range(48)))
    for s, t in zip(serial, threaded):
        for a, b in zip(s, t):
            assert_array_equal(a, b)


GOOD = np.zeros((4, 5), np.uint8)


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: tikernels.erode(np.zeros((2, 2, 3), np.uint8), (3, 3)), ValueError, r"image must be a 2-D array \(H, W\), got shape \(2, 2, 3\)"),
        (lambda: tikernels.dilate(np.zeros(5, np.uint8), (3, 3)), ValueError, "2-D"),
        (lambda: tikernels.opening(np.zeros((0, 5), np.uint8), (3, 3)), ValueError, "must not be empty"),
        (lambda: tikernels.closing(np.full((3, 3), 0.5), (3, 3)), TypeError, "losslessly"),
        (lambda: tikernels.erode(np.full((3, 3), 300), (3, 3)), TypeError, "max 300"),
        (lambda: tikernels.erode(np.full((3, 3), -1), (3, 3)), TypeError, "min -1"),
        (lambda: tikernels.erode(np.zeros((3, 3), np.complex64), (3, 3)), TypeError, "unsupported dtype complex64"),
        (lambda: tikernels.erode(None, (3, 3)), TypeError, "image must be"),
        (lambda: tikernels.erode(GOOD, (0, 3)), ValueError, r"ksize must be \(rows, cols\) with each in \[1, 255\], got \(0, 3\)"),
        (lambda: tikernels.dilate(GOOD, (-1, 2)), ValueError, r"got \(-1, 2\)"),
        (lambda: tikernels.dilate(GOOD, (256, 1)), ValueError, r"got \(256, 1\)"),
        (lambda: tikernels.erode(GOOD, (True, 3)), TypeError, "ksize must be a pair"),
        (lambda: tikernels.erode(GOOD, (3, 4, 5)), TypeError, r"ksize must be a pair \(rows, cols\) of ints, got \(3, 4, 5\)"),
        (lambda: tikernels.erode(GOOD, (3.0, 4)), TypeError, "of ints"),
        (lambda: tikernels.erode(GOOD, "ab"), TypeError, "ksize"),
        (lambda: tikernels.erode(GOOD, 3), TypeError, "ksize must be a pair"),
        (lambda: tikernels.box_filter(GOOD, (16, 17)), ValueError, r"rows \* cols <= 256"),
        (lambda: tikernels.box_filter(GOOD, (0, 1)), ValueError, "ksize"),
        (lambda: tikernels.absdiff(GOOD, np.zeros((4, 6), np.uint8)), ValueError, r"same shape, got \(4, 5\) and \(4, 6\)"),
        (lambda: tikernels.absdiff(GOOD, np.full((4, 5), 1.5)), TypeError, "b has dtype float64"),
        (lambda: tikernels.threshold(GOOD, 3.5), TypeError, "thresh must be an int, got 3.5"),
        (lambda: tikernels.threshold(GOOD, True), TypeError, "thresh must be an int"),
        (lambda: tikernels.threshold(GOOD, 3, maxval=256), ValueError, r"maxval must be in \[0, 255\], got 256"),
        (lambda: tikernels.erode(GOOD, (3, 3), out=np.zeros((4, 6), np.uint8)), ValueError, r"out must be a uint8 array of shape \(4, 5\)"),
        (lambda: tikernels.erode(GOOD, (3, 3), out=np.zeros((4, 5), np.int32)), ValueError, "dtype int32"),
        (lambda: tikernels.erode(GOOD, (3, 3), out=[[0] * 5] * 4), TypeError, "out must be a numpy.ndarray"),
    ],
)
def test_errors(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_read_only_out_is_refused():
    out = np.zeros((4, 5), np.uint8)
    out.flags.writeable = False
    with pytest.raises(ValueError, match="out must be writeable"):
        tikernels.erode(GOOD, (3, 3), out=out)
