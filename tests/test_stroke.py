"""tikernels.stroke_stats against OpenCV (tikernels.reference.stroke_stats) and against hand-worked cases.

The reference thresholds each crop with ``cv2.threshold(THRESH_OTSU)``, takes
the runs with NumPy and the distance transform with
``cv2.distanceTransform(DIST_L2, 3)``: the kernel must agree exactly (the
counts are integers; the width sums add the same fixed-point distances).
"""

from __future__ import annotations

import concurrent.futures
import warnings

import cv2
import numpy as np
import pytest

import tikernels
from tikernels import STROKE_STATS, reference as ref
from textloc.features import stroke_features


@pytest.fixture(scope="module", autouse=True)
def _runtime():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        tikernels.init()


def random_rects(rng, shape, n, max_w=120, max_h=60):
    H, W = shape
    out = []
    for _ in range(n):
        w = int(rng.integers(1, min(max_w, W) + 1))
        h = int(rng.integers(1, min(max_h, H) + 1))
        out.append((int(rng.integers(0, W - w + 1)), int(rng.integers(0, H - h + 1)), w, h))
    return np.array(out, np.int64)


def text_like(rng, shape):
    """Blurred noise with a band of dark 'strokes' on a light ground and light ones on dark."""
    img = cv2.GaussianBlur(rng.integers(0, 256, shape, dtype=np.uint8), (3, 3), 1)
    H, W = shape
    img[H // 5 : H // 5 + 20, 10 : W - 10] = np.where(rng.random((20, W - 20)) < 0.35, 20, 230)
    cv2.putText(img, "ROOM 101", (10, H - 20), cv2.FONT_HERSHEY_SIMPLEX, 1.2, 255, 3)
    return img


@pytest.mark.parametrize("shape", [(240, 320), (61, 83), (5, 300), (300, 7)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_matches_opencv(rng, shape):
    img = text_like(rng, shape) if min(shape) > 40 else rng.integers(0, 256, shape, dtype=np.uint8)
    rects = np.concatenate([random_rects(rng, shape, 150), [(0, 0, shape[1], shape[0])]])
    got = tikernels.stroke_stats(img, rects)
    want = ref.stroke_stats(img, rects)
    np.testing.assert_array_equal(got[:, :6], want[:, :6])  # level, pixels, runs and their sums, ridge pixels
    np.testing.assert_allclose(got[:, 6:], want[:, 6:], rtol=1e-12, atol=0)  # width sums (summation order)


@pytest.mark.parametrize("value", [0, 7, 255])
def test_constant_crop(value):
    # Otsu finds no split (level 0): either every pixel is above it (the minority side is then
    # the pixels <= 0: none) or none is
    img = np.full((9, 12), value, np.uint8)
    s = tikernels.stroke_stats(img, [(0, 0, 12, 9), (3, 2, 1, 1)])
    np.testing.assert_array_equal(s, ref.stroke_stats(img, [(0, 0, 12, 9), (3, 2, 1, 1)]))
    assert (s[:, 1:] == 0).all() and (s[:, 0] == 0).all()


def test_worked_example():
    # a 3x3 square and a 1x2 bar (in the square's middle row) on black: Otsu level 0, runs 3 | 3, 2
    # | 3; the square's centre is 2 steps of 0.955 from the background, its edge pixels and the
    # bar's 1 step
    img = np.zeros((5, 9), np.uint8)
    img[1:4, 2:5] = 200
    img[2, 6:8] = 200
    s = dict(zip(STROKE_STATS, tikernels.stroke_stats(img, [(0, 0, 9, 5)])[0].tolist()))
    assert (s["otsu"], s["stroke_pixels"], s["runs"], s["run_sum"], s["run_sum2"]) == (0, 11, 4, 11, 9 + 9 + 4 + 9)
    hv = round(0.955 * 65536) / 65536
    # ridge: the centre (2 hv) and the two bar pixels (hv each: their neighbours are hv or 0)
    assert s["ridge"] == 3
    assert s["width_sum"] == pytest.approx(2 * (2 * hv) + 2 * (2 * hv), abs=1e-12)


def test_minority_side_is_the_strokes():
    # light strokes on dark and dark strokes on light give the same statistics
    rng = np.random.default_rng(3)
    img = np.where(rng.random((30, 60)) < 0.3, 220, 30).astype(np.uint8)
    a = tikernels.stroke_stats(img, [(0, 0, 60, 30)])
    b = tikernels.stroke_stats(255 - img, [(0, 0, 60, 30)])
    np.testing.assert_array_equal(a[:, 1:], b[:, 1:])


def test_rect_outside_is_background():
    # a crop that is all stroke has no minority side; around it, the 10 rows of 10 stroke pixels
    img = np.zeros((20, 20), np.uint8)
    img[5:15, 5:15] = 255
    inner = tikernels.stroke_stats(img, [(5, 5, 10, 10)])  # all 255: level 0, no pixel <= 0 ...
    whole = tikernels.stroke_stats(img, [(0, 0, 20, 20)])
    assert inner[0, 1] == 0  # a constant crop has no minority
    assert whole[0, 1] == 100 and whole[0, 2] == 10 and whole[0, 3] == 100


def test_order_and_thread_count_do_not_matter(rng):
    img = text_like(rng, (200, 300))
    rects = random_rects(rng, img.shape, 40)
    serial = np.concatenate([tikernels.stroke_stats(img, rects[i : i + 1]) for i in range(len(rects))])
    np.testing.assert_array_equal(tikernels.stroke_stats(img, rects), serial)
    perm = rng.permutation(len(rects))
    np.testing.assert_array_equal(tikernels.stroke_stats(img, rects[perm]), serial[perm])
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        for got in pool.map(lambda _: tikernels.stroke_stats(img, rects), range(8)):
            np.testing.assert_array_equal(got, serial)


def test_deal_gives_each_rectangle_to_the_least_loaded_thread():
    from tikernels._stroke import _deal

    # worked by hand: 10 -> thread 0; 6, 5 -> thread 1 (6 < 10, then 11 > 10); 4 -> thread 0 (10 < 11)
    item, rows = _deal(np.array([10, 6, 5, 4]), 2)
    assert item.tolist() == [0, 2, 3, 1] and rows == 4
    # one large rectangle alone on its thread, the small ones on the other: 3 items a thread
    item, rows = _deal(np.array([1, 100, 1, 1]), 2)
    assert item.tolist() == [3, 0, 4, 5] and rows == 6
    assert _deal(np.array([7]), 1)[0].tolist() == [0]


def test_uneven_threads_match_one_rectangle_at_a_time(rng):
    img = text_like(rng, (200, 300))
    rects = np.concatenate([[(0, 0, 300, 200)], random_rects(rng, img.shape, 9, max_w=12, max_h=8)])
    serial = np.concatenate([tikernels.stroke_stats(img, rects[i : i + 1]) for i in range(len(rects))])
    np.testing.assert_array_equal(tikernels.stroke_stats(img, rects), serial)
    np.testing.assert_array_equal(tikernels.stroke_stats(img, rects), ref.stroke_stats(img, rects))


def test_empty_rects():
    assert tikernels.stroke_stats(np.zeros((4, 4), np.uint8), np.empty((0, 4))).shape == (0, len(STROKE_STATS))


@pytest.mark.parametrize("rects, err, msg", [
    ([(0, 0, 5, 4)], ValueError, r"rects\[0\] = \(x=0, y=0, w=5, h=4\) is not a non-empty rectangle inside the 4x4"),
    ([(0, 0, 0, 1)], ValueError, r"not a non-empty rectangle"),
    ([(0, 0, 1)], ValueError, r"rects must be an \(N, 4\) integer array"),
    ([(0.5, 0, 1, 1)], TypeError, r"rects must hold whole numbers"),
    ("abc", TypeError, r"rects must be an \(N, 4\) integer array"),
])
def test_bad_rects(rects, err, msg):
    with pytest.raises(err, match=msg):
        tikernels.stroke_stats(np.zeros((4, 4), np.uint8), rects)


def test_bad_image():
    with pytest.raises((TypeError, ValueError), match="image"):
        tikernels.stroke_stats(np.zeros((4, 4, 3), np.uint8), [(0, 0, 1, 1)])


def test_stroke_features_from_stats():
    # runs 3, 3, 2, 3 (mean 2.75, population std 0.433) in a box of height 5; fewer than 2 ridge
    # pixels: the width pair is 0
    s = np.array([[0, 11, 4, 11, 31, 1, 1.91, 1.91**2]])
    f = stroke_features(s, [5])[0]
    assert f[0] == f[1] == 0.0
    assert f[2] == pytest.approx(np.std([3, 3, 2, 3]) / (2.75 + 1e-6))
    assert f[3] == pytest.approx(2.75 / 5)
