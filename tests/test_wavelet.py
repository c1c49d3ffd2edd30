"""tikernels.haar_dwt / dwt_moments against PyWavelets, NumPy and an exact oracle.

Independent references: ``pywt.dwt2`` (its sub-bands, and NumPy two-pass moments of them, floating
point) and an exact oracle built here from integer 2x2 block sums and :class:`fractions.Fraction`.
``tikernels.reference.haar_dwt`` / ``dwt_moments`` (NumPy block sums: what textloc's reference
backend runs) are checked against both, then stand for them in the kernel's many cases.  The kernel
must agree with the exact oracle to a few ulp and with the float reference to 1e-9 relative
(PyWavelets' own error is ~1e-13 per coefficient).  For the 3rd moment, which is often ~0 by
symmetry, the tolerance is absolute: 1e-9 * m2**1.5.
"""

from __future__ import annotations

import concurrent.futures
import os
import subprocess
import sys
import textwrap
import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import pywt
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tikernels
from tikernels import reference as ref

REPO = Path(__file__).resolve().parents[1]
# columns of dwt_moments(..., magnitudes=True): LH, HL, HH, then |LH|, |HL|, |HH|
MEAN, M2, M3 = [0, 3, 6, 9, 12, 15], [1, 4, 7, 10, 13, 16], [2, 5, 8, 11, 14, 17]


@pytest.fixture(scope="module", autouse=True)
def _runtime():
    # taichi 1.7.4 calls the deprecated locale.getdefaultlocale() when imported, and the
    # pytest config turns warnings into errors: start the runtime with that one ignored.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "'locale.getdefaultlocale' is deprecated", DeprecationWarning)
        tikernels.init()


# --------------------------------------------------------------------------- helpers
def random_image(rng, shape):
    return rng.integers(0, 256, size=shape, dtype=np.uint8)


def random_rects(rng, shape, n, *, wmax=None, hmax=None):
    h_img, w_img = shape
    out = np.empty((n, 4), np.int64)
    for i in range(n):
        w = int(rng.integers(1, (wmax or w_img) + 1)) if w_img > 1 else 1
        h = int(rng.integers(1, (hmax or h_img) + 1)) if h_img > 1 else 1
        w, h = min(w, w_img), min(h, h_img)
        out[i] = rng.integers(0, w_img - w + 1), rng.integers(0, h_img - h + 1), w, h
    return out


def text_rects(rng, shape, n):
    """Candidate boxes of text-line shape (w 20..300, h 8..60) clipped to the image."""
    h_img, w_img = shape
    w = np.minimum(rng.integers(20, 301, n), w_img)
    h = np.minimum(rng.integers(8, 61, n), h_img)
    x = rng.integers(0, w_img - w + 1)
    y = rng.integers(0, h_img - h + 1)
    return np.stack([x, y, w, h], axis=1)


def pywt_bands(img):
    """LL, LH, HL, HH of ``pywt.dwt2(img, "haar", mode="symmetric")``."""
    ll, (lh, hl, hh) = pywt.dwt2(np.asarray(img, np.float64), "haar", mode="symmetric")
    return ll, lh, hl, hh


def pywt_moments(img, rects):
    """The 18 moments from PyWavelets' sub-bands, one band and rectangle at a time (NumPy two-pass)."""
    _, lh, hl, hh = pywt_bands(img)
    bands = [lh, hl, hh, np.abs(lh), np.abs(hl), np.abs(hh)]
    out = []
    for rect in np.asarray(rects).reshape(-1, 4):
        r0, r1, c0, c1 = ref.band_rect(rect, lh.shape)
        row = []
        for band in bands:
            v = band[r0:r1, c0:c1].ravel()
            dv = v - v.mean()
            row += [v.mean(), np.mean(dv * dv), np.mean(dv * dv * dv)]
        out.append(row)
    return np.array(out, np.float64).reshape(-1, 18)


def doubled_details(img):
    """2*LH, 2*HL, 2*HH as exact int64 arrays, from an edge-padded image (odd sides repeat)."""
    x = np.asarray(img, np.int64)
    x = np.pad(x, ((0, x.shape[0] % 2), (0, x.shape[1] % 2)), mode="edge")
    a, b, c, d = x[0::2, 0::2], x[0::2, 1::2], x[1::2, 0::2], x[1::2, 1::2]
    return a + b - c - d, a - b + c - d, a - b - c + d


def exact_moments(img, rects):
    """The 18 moments (LH, HL, HH, then |LH|, |HL|, |HH|) as Fractions from exact integer
    power sums (independent oracle)."""
    bands = doubled_details(img)
    bands = bands + tuple(np.abs(b) for b in bands)
    rows = []
    for rect in np.asarray(rects).reshape(-1, 4):
        r0, r1, c0, c1 = ref.band_rect(rect, bands[0].shape)
        row = []
        for band in bands:
            v = band[r0:r1, c0:c1].ravel()
            n = v.size
            s1, s2, s3 = (int(np.sum(v**k)) for k in (1, 2, 3))
            mu = Fraction(s1, n)
            e2, e3 = Fraction(s2, n), Fraction(s3, n)
            # v = 2 * coefficient: mean / 2, m2 / 4, m3 / 8.
            row += [mu / 2, (e2 - mu * mu) / 4, (e3 - 3 * mu * e2 + 2 * mu**3) / 8]
        rows.append(row)
    return rows


def assert_matches_exact(ours, exact, *, rtol=1e-13):
    """Within a few ulp of the exact value (m3: of max(|m3|, m2**1.5)); exactly 0 where it is 0."""
    ours = np.asarray(ours)
    assert ours.shape == (len(exact), 18)
    worst = 0.0
    for i, row in enumerate(exact):
        scale3 = [float(row[k]) ** 1.5 for k in M2]
        for k, val in enumerate(row):
            if val == 0:
                assert ours[i, k] == 0.0, f"[{i}, {k}]: expected exactly 0, got {ours[i, k]!r}"
                continue
            tol = rtol * (abs(float(val)) if k not in M3 else max(abs(float(val)), scale3[k // 3]))
            err = abs(Fraction(float(ours[i, k])) - val)
            worst = max(worst, float(err) / tol)
            assert err <= tol, f"[{i}, {k}]: got {ours[i, k]!r}, exact {float(val)!r}, err {float(err):.3g}"
    return worst


def assert_moments_close(ours, expected, *, rtol=1e-9):
    """Kernel vs the float reference, reporting the largest errors on failure.

    mean and m2: ``rtol * |ref|``; m3: ``rtol * m2**1.5``.  Floors for PyWavelets'
    own rounding (~1e-13 per coefficient; an exact 0 comes back as ~1e-17): 1e-12
    for the mean, 1e-15 for m2 and m3.
    """
    ours, expected = np.asarray(ours), np.asarray(expected)
    assert ours.shape == expected.shape and ours.dtype == np.float64
    err = np.abs(ours - expected)
    m2 = np.maximum(expected[:, M2], 0.0)
    tol = rtol * np.abs(expected) + 1e-15
    tol[:, MEAN] += 1e-12
    tol[:, M3] = rtol * m2**1.5 + 1e-15
    bad = np.argwhere(err > tol)
    if bad.size:
        big = np.abs(expected[:, MEAN + M2]) > 1e-9
        rel = np.max(np.where(big, err[:, MEAN + M2], 0) / np.where(big, np.abs(expected[:, MEAN + M2]), 1))
        rel3 = np.max(np.where(m2 > 1e-9, err[:, M3], 0) / np.where(m2 > 1e-9, m2**1.5, 1))
        i = tuple(int(v) for v in bad[0])
        pytest.fail(
            f"{len(bad)} values out of tolerance, first at {i}: ours {ours[i]!r} ref {expected[i]!r}; "
            f"max rel err mean/m2 {rel:.3g}, max |err|/m2**1.5 for m3 {rel3:.3g}, max |err| {err.max():.3g}"
        )


def check_moments(img, rects):
    """The 18 moments against the float reference; the first 9 are those of ``magnitudes=False``."""
    ours = tikernels.dwt_moments(img, rects, magnitudes=True)
    assert_moments_close(ours, ref.dwt_moments(img, rects, magnitudes=True))
    np.testing.assert_array_equal(tikernels.dwt_moments(img, rects), ours[:, :9])
    return ours


# --------------------------------------------------------------------------- haar_dwt
SHAPES = [(1, 1), (1, 9), (9, 1), (1, 2), (2, 1), (2, 2), (3, 5), (5, 3), (4, 6), (7, 13),
          (31, 65), (33, 63), (16, 127), (64, 129), (65, 200), (240, 321)]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_haar_dwt_matches_pywt(rng, shape):
    img = random_image(rng, shape)
    ours = tikernels.haar_dwt(img)
    expected = pywt_bands(img)
    for name, o, e in zip(("LL", "LH", "HL", "HH"), ours, expected):
        assert o.dtype == np.float64 and o.shape == e.shape and o.flags.c_contiguous, name
        np.testing.assert_allclose(o, e, rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_reference_haar_dwt_is_pywt_and_exact(rng, shape):
    """The NumPy reference: PyWavelets' sub-bands to 1e-12, and the exact half-integers bit for bit."""
    img = random_image(rng, shape)
    got = ref.haar_dwt(img)
    x = np.pad(img.astype(np.int64), ((0, shape[0] % 2), (0, shape[1] % 2)), mode="edge")
    exact = [(x[0::2, 0::2] + x[0::2, 1::2] + x[1::2, 0::2] + x[1::2, 1::2]) / 2] + [d / 2 for d in doubled_details(img)]
    for name, g, p, e in zip(("LL", "LH", "HL", "HH"), got, pywt_bands(img), exact):
        assert g.dtype == np.float64 and g.shape == p.shape, name
        np.testing.assert_allclose(g, p, rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_array_equal(g, e, err_msg=name)
    # other inputs take float64 sums instead of int16 ones: fractions, signed and wide integers, views
    for other in (img / 3.0, img.astype(np.int32) - 300, img.astype(np.int64) * 1000, img.T, img[:, ::-1],
                  img > 127):
        for name, g, p in zip(("LL", "LH", "HL", "HH"), ref.haar_dwt(other), pywt_bands(other)):
            np.testing.assert_allclose(g, p, rtol=1e-15, atol=1e-12 * max(1, np.abs(p).max()), err_msg=name)


def test_reference_moments_equal_the_band_at_a_time_loop(rng):
    """All bands of a rectangle in one stacked array: bit for bit the 1-D means of each band's values."""
    img = random_image(rng, (121, 203))
    rects = np.concatenate([random_rects(rng, img.shape, 40), [(0, 0, 203, 121)]])
    _, lh, hl, hh = ref.haar_dwt(img)
    bands = [lh, hl, hh, np.abs(lh), np.abs(hl), np.abs(hh)]
    want = []
    for rect in rects:
        r0, r1, c0, c1 = ref.band_rect(rect, lh.shape)
        row = []
        for band in bands:
            v = band[r0:r1, c0:c1].ravel()
            mu = v.mean()
            dv = v - mu
            row += [mu, np.mean(dv * dv), np.mean(dv * dv * dv)]
        want.append(row)
    np.testing.assert_array_equal(ref.dwt_moments(img, rects, magnitudes=True), np.array(want))


@pytest.mark.parametrize("shape", [(480, 640), (61, 83), (7, 5), (1, 1), (300, 1)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_reference_moments_are_pywt_moments(rng, shape):
    """The NumPy reference's moments (all bands of a rectangle at once) against PyWavelets' sub-bands
    one band at a time (1e-9, as the kernel) and the exact oracle (a few ulp)."""
    img = random_image(rng, shape)
    rects = np.concatenate([random_rects(rng, shape, 30), [(0, 0, shape[1], shape[0])]])
    got = ref.dwt_moments(img, rects, magnitudes=True)
    assert_moments_close(got, pywt_moments(img, rects))
    assert_matches_exact(got, exact_moments(img, rects), rtol=1e-12)
    np.testing.assert_array_equal(ref.dwt_moments(img, rects), got[:, :9])


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (8, 8), (17, 30), (31, 33)])
def test_haar_dwt_is_exact(rng, shape):
    """2 * coefficient is the integer +-a+-b+-c+-d of the (edge-padded) block, bit-exactly."""
    img = random_image(rng, shape)
    ll, lh, hl, hh = tikernels.haar_dwt(img)
    x = np.pad(img.astype(np.int64), ((0, shape[0] % 2), (0, shape[1] % 2)), mode="edge")
    a, b, c, d = x[0::2, 0::2], x[0::2, 1::2], x[1::2, 0::2], x[1::2, 1::2]
    np.testing.assert_array_equal(ll, (a + b + c + d) / 2)
    for o, e in zip((lh, hl, hh), doubled_details(img)):
        np.testing.assert_array_equal(o, e / 2)


def test_haar_dwt_full_hd(rng):
    img = random_image(rng, (1080, 1920))
    for o, e in zip(tikernels.haar_dwt(img), ref.haar_dwt(img)):
        assert o.shape == (540, 960)
        np.testing.assert_allclose(o, e, rtol=0, atol=1e-12)


def test_haar_dwt_accepts_convertible_input(rng):
    img = random_image(rng, (20, 31))
    base = tikernels.haar_dwt(img)
    for variant in (img.astype(np.int32), img.astype(np.float64), np.asfortranarray(img), img.tolist()):
        for o, e in zip(tikernels.haar_dwt(variant), base):
            np.testing.assert_array_equal(o, e)
    # Strided view: columns 0, 2, 4, ... of a wider image.
    wide = random_image(rng, (20, 62))
    for o, e in zip(tikernels.haar_dwt(wide[:, ::2]), tikernels.haar_dwt(np.ascontiguousarray(wide[:, ::2]))):
        np.testing.assert_array_equal(o, e)


def test_haar_dwt_returns_fresh_arrays(rng):
    img = random_image(rng, (10, 10))
    first = tikernels.haar_dwt(img)
    keep = [b.copy() for b in first]
    second = tikernels.haar_dwt(np.zeros_like(img))
    assert all(not np.shares_memory(a, b) for a in first for b in second)
    for a, b in zip(first, keep):
        np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- dwt_moments
@pytest.mark.parametrize("shape", [(480, 640), (61, 83), (7, 5), (2, 300), (300, 1)],
                         ids=lambda s: f"{s[0]}x{s[1]}")
def test_moments_random_images(rng, shape):
    img = random_image(rng, shape)
    rects = np.concatenate([random_rects(rng, shape, 40), [(0, 0, shape[1], shape[0])]])
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


def test_moments_text_boxes_smooth_image(rng):
    """Realistic: text-line boxes on a smooth image (small coefficients, means near 0)."""
    yy, xx = np.mgrid[0:480, 0:640]
    img = (127 + 60 * np.sin(xx / 37.0) * np.cos(yy / 23.0) + rng.normal(0, 3, (480, 640)))
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    rects = text_rects(rng, img.shape, 50)
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


@pytest.mark.parametrize("value", [0, 1, 128, 255])
@pytest.mark.parametrize("shape", [(1, 1), (5, 7), (48, 64)])
def test_moments_constant_image_is_exactly_zero(rng, value, shape):
    img = np.full(shape, value, np.uint8)
    rects = np.concatenate([random_rects(rng, shape, 10), [(0, 0, shape[1], shape[0])]])
    ours = tikernels.dwt_moments(img, rects, magnitudes=True)
    assert np.all(ours == 0.0), ours[ours != 0]
    assert_moments_close(ours, ref.dwt_moments(img, rects, magnitudes=True))


@pytest.mark.parametrize("period", [1, 2, 3])
@pytest.mark.parametrize("shape", [(16, 16), (15, 17), (9, 40)])
def test_moments_checkerboard(rng, period, shape):
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    img = np.where(((yy // period) + (xx // period)) % 2 == 0, 255, 0).astype(np.uint8)
    rects = np.concatenate([random_rects(rng, shape, 20), [(0, 0, shape[1], shape[0]), (1, 1, 2, 2)]])
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))
    if period == 1 and shape == (16, 16):
        # Every block is 255 0 / 0 255: HH = |HH| = 255 everywhere, LH = HL = 0.
        np.testing.assert_array_equal(ours[:, [6, 15]], 255.0)
        np.testing.assert_array_equal(ours[:, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12, 13, 14, 16, 17]], 0.0)


@pytest.mark.parametrize("pos", [(0, 0), (3, 4), (9, 6), (10, 7), (10, 2)])
def test_moments_single_pixel(pos):
    img = np.zeros((8, 11), np.uint8)
    img[pos[1], pos[0]] = 200
    rects = [(0, 0, 11, 8), (pos[0], pos[1], 1, 1), (max(pos[0] - 2, 0), max(pos[1] - 1, 0), 3, 2),
             (pos[0] // 2 * 2, pos[1] // 2 * 2, min(2, 11 - pos[0] // 2 * 2), 2)]
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))
    if pos[0] == 10:  # last (odd) column repeated: block 200 200 / . . or . . / 200 200
        np.testing.assert_array_equal(ours[0, [3, 4, 5, 6, 7, 8, 12, 13, 14, 15, 16, 17]], 0.0)
        np.testing.assert_allclose(np.abs(ours[0, 0]), 200 / 24, rtol=1e-15)
        np.testing.assert_allclose(ours[0, 9], 200 / 24, rtol=1e-15)
        return
    # One nonzero sample among n: mean +-100/n, m2 = 100**2 (n - 1)/n**2 for every band;
    # of the magnitudes: mean +100/n, the same m2, m3 = 100**3 (n - 1)(n - 2)/n**3.
    n = 6 * 4
    np.testing.assert_allclose(np.abs(ours[0, MEAN]), 100 / n, rtol=1e-15)
    np.testing.assert_allclose(ours[0, M2], 100**2 * (n - 1) / n**2, rtol=1e-15)
    np.testing.assert_allclose(ours[0, [9, 12, 15]], 100 / n, rtol=1e-15)
    np.testing.assert_allclose(ours[0, [11, 14, 17]], 100**3 * (n - 1) * (n - 2) / n**3, rtol=1e-14)


def test_moments_one_outlier_in_full_hd():
    """Tiny variance in a huge rectangle: the case where raw power sums cancel."""
    img = np.full((1080, 1920), 200, np.uint8)
    img[501, 777] = 201
    rects = [(0, 0, 1920, 1080), (700, 480, 200, 50)]
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


@pytest.mark.parametrize("shape", [(1080, 1920), (1079, 1917)])
def test_moments_large_mean_tiny_variance(shape):
    """HH = 255 everywhere but one sample: S2/n - (S1/n)**2 would cancel 11 digits."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    img = np.where((yy + xx) % 2 == 0, 255, 0).astype(np.uint8)
    img[500, 700] = 254
    rects = [(0, 0, shape[1], shape[0]), (600, 400, 300, 60), (700, 500, 1, 1), (0, 0, 1, 1)]
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


def test_moments_extreme_values_full_hd(rng):
    """|2 * coefficient| = 510 everywhere possible: the largest int64 power sums."""
    img = (rng.integers(0, 2, (1080, 1920)) * 255).astype(np.uint8)
    img[::2, ::2] = 255 - img[1::2, 1::2]
    rects = np.concatenate([[(0, 0, 1920, 1080), (1, 1, 1919, 1079)], text_rects(rng, img.shape, 20)])
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


@pytest.mark.parametrize("shape", [(9, 13), (10, 14), (1, 7), (7, 1), (1, 1)])
def test_moments_border_odd_and_unit_rects(rng, shape):
    h, w = shape
    img = random_image(rng, shape)
    rects = [(0, 0, w, h), (w - 1, h - 1, 1, 1), (0, h - 1, w, 1), (w - 1, 0, 1, h), (0, 0, 1, 1)]
    rects += [(x, y, 1, 1) for y in range(h) for x in range(w)][:60]
    if w > 2 and h > 2:
        rects += [(1, 1, w - 2, h - 2), (1, 1, 1, 1), (w - 2, h - 2, 2, 2), (1, 0, w - 1, h)]
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


@pytest.mark.slow
def test_moments_many_rects_one_launch(rng):
    """Thousands of rectangles (work items far above Taichi's 512-iteration chunk)."""
    img = random_image(rng, (120, 160))
    rects = random_rects(rng, img.shape, 3000, wmax=40, hmax=20)
    check_moments(img, rects)


def test_moments_large_rect_many_items(rng):
    """A rectangle 2 band columns wide and 540 rows tall splits into many row items."""
    img = random_image(rng, (1080, 64))
    rects = [(0, 0, 3, 1080), (0, 0, 64, 1080), (60, 3, 4, 1077)]
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))


def test_moments_empty_and_input_forms(rng):
    img = random_image(rng, (12, 12))
    for empty in ([], np.empty((0, 4), np.int32), np.zeros((0, 4))):
        out = tikernels.dwt_moments(img, empty)
        assert out.shape == (0, 9) and out.dtype == np.float64
        assert tikernels.dwt_moments(img, empty, magnitudes=True).shape == (0, 18)
    rects = [(0, 0, 12, 12), (3, 1, 5, 7)]
    base = tikernels.dwt_moments(img, rects)
    for variant in (np.array(rects, np.int32), np.array(rects, np.uint16), np.array(rects, np.float64),
                    tuple(map(tuple, rects)), np.asfortranarray(np.array(rects))):
        np.testing.assert_array_equal(tikernels.dwt_moments(img, variant), base)
    np.testing.assert_array_equal(tikernels.dwt_moments(img.astype(np.float32), rects), base)
    np.testing.assert_array_equal(tikernels.dwt_moments(np.asfortranarray(img), rects), base)
    out = tikernels.dwt_moments(img, rects)
    assert out.flags.c_contiguous and out.flags.writeable and not np.shares_memory(out, base)


@pytest.mark.slow
@settings(max_examples=80, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_moments_property(data):
    h = data.draw(st.integers(1, 40), label="h")
    w = data.draw(st.integers(1, 40), label="w")
    seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
    rng = np.random.default_rng(seed)
    kind = data.draw(st.sampled_from(["uniform", "binary", "narrow"]), label="kind")
    if kind == "uniform":
        img = random_image(rng, (h, w))
    elif kind == "binary":
        img = (rng.integers(0, 2, (h, w)) * 255).astype(np.uint8)
    else:
        img = rng.integers(100, 103, (h, w)).astype(np.uint8)
    rects = []
    for _ in range(data.draw(st.integers(1, 6), label="n")):
        x = data.draw(st.integers(0, w - 1))
        y = data.draw(st.integers(0, h - 1))
        rects.append((x, y, data.draw(st.integers(1, w - x)), data.draw(st.integers(1, h - y))))
    ours = check_moments(img, rects)
    assert_matches_exact(ours, exact_moments(img, rects))
    for o, e in zip(tikernels.haar_dwt(img), ref.haar_dwt(img)):
        np.testing.assert_allclose(o, e, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- threads
def test_thread_pool_matches_serial(rng):
    """Like PyWavelets' concurrency test: 8 threads at once give the serial results."""
    jobs = []
    for k in range(16):
        shape = (int(rng.integers(20, 200)), int(rng.integers(20, 200)))
        img = random_image(rng, shape)
        jobs.append((img, random_rects(rng, shape, int(rng.integers(1, 30)))))
    serial = [(tikernels.dwt_moments(img, r), tikernels.haar_dwt(img)) for img, r in jobs]

    def work(job):
        img, r = job
        return tikernels.dwt_moments(img, r), tikernels.haar_dwt(img)

    with concurrent.futures.ThreadPoolExecutor(max_workers=8) as pool:
        for _ in range(3):
            results = list(pool.map(work, jobs))
            for (m, bands), (m0, bands0) in zip(results, serial):
                np.testing.assert_array_equal(m, m0)
                for b, b0 in zip(bands, bands0):
                    np.testing.assert_array_equal(b, b0)


_SUBPROCESS = textwrap.dedent(
    """
    import sys
    import numpy as np
    import tikernels
    inp = np.load(sys.argv[1])
    out = tikernels.dwt_moments(inp["img"], inp["rects"], magnitudes=True)
    assert tikernels.runtime_info().num_threads == int(sys.argv[3])
    np.save(sys.argv[2], out)
    """
)


@pytest.mark.slow
def test_deterministic_across_thread_counts(tmp_path):
    """Integer power sums: 1 thread, 3 threads and this process agree bit for bit."""
    rng = np.random.default_rng(7)
    img = random_image(rng, (480, 640))
    rects = np.concatenate([text_rects(rng, img.shape, 50), [(0, 0, 640, 480), (1, 1, 639, 479)]])
    np.savez(tmp_path / "in.npz", img=img, rects=rects)
    here = tikernels.dwt_moments(img, rects, magnitudes=True)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for threads in (1, 3):
        env["TEXTLOC_NUM_THREADS"] = str(threads)
        out = tmp_path / f"out_{threads}.npy"
        cmd = [sys.executable, "-c", _SUBPROCESS, str(tmp_path / "in.npz"), str(out), str(threads)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert np.load(out).tobytes() == here.tobytes(), f"{threads} threads differ from this process"


# --------------------------------------------------------------------------- errors
IMG = np.zeros((10, 12), np.uint8)


@pytest.mark.parametrize(
    "rects, exc, match",
    [
        ([(0, 0, 13, 1)], ValueError, r"rects\[0\] = \(x=0, y=0, w=13, h=1\).*12x10 image"),
        ([(0, 0, 2, 2), (11, 9, 2, 1)], ValueError, r"rects\[1\] = \(x=11, y=9, w=2, h=1\)"),
        ([(0, 0, 2, 2), (5, 5, 1, 6)], ValueError, r"rects\[1\] = \(x=5, y=5, w=1, h=6\)"),
        ([(-1, 0, 2, 2)], ValueError, r"rects\[0\] = \(x=-1, y=0, w=2, h=2\)"),
        ([(0, -3, 2, 2)], ValueError, r"rects\[0\] = \(x=0, y=-3"),
        ([(1, 1, 0, 2)], ValueError, r"rects\[0\] = \(x=1, y=1, w=0, h=2\).*w, h >= 1"),
        ([(1, 1, 2, 2), (1, 1, 2, 2), (1, 1, 2, 0)], ValueError, r"rects\[2\] = .*h=0"),
        # int32 and narrower rectangles take the two-reduction check: each edge once
        (np.array([[0, 0, 2, 2], [11, 9, 2, 1]], np.int32), ValueError, r"rects\[1\] = \(x=11, y=9, w=2, h=1\)"),
        (np.array([[0, 0, 2, 2], [5, 5, 1, 6]], np.int32), ValueError, r"rects\[1\] = \(x=5, y=5, w=1, h=6\)"),
        (np.array([[0, 0, 2, 2], [-1, 0, 2, 2]], np.int16), ValueError, r"rects\[1\] = \(x=-1, y=0"),
        (np.array([[0, -3, 2, 2]], np.int32), ValueError, r"rects\[0\] = \(x=0, y=-3"),
        (np.array([[1, 1, 0, 2]], np.int32), ValueError, r"rects\[0\] = \(x=1, y=1, w=0, h=2\)"),
        (np.array([[1, 1, 2, 0]], np.uint8), ValueError, r"rects\[0\] = \(x=1, y=1, w=2, h=0\)"),
        (np.array([[0, 0, 2**31 - 1, 1]], np.int32), ValueError, r"w=2147483647"),
        ([(0, 0, 2**63 - 1, 1)], ValueError, r"rects\[0\] = \(x=0, y=0, w=9223372036854775807"),
        (np.array([[0, 0, 2**64 - 1, 1]], np.uint64), ValueError, r"w=18446744073709551615"),
        ([(0, 0, 1e30, 1)], ValueError, r"rects\[0\] = "),
        ([(0, 0, 2, 2, 2)], ValueError, r"rects must be an \(N, 4\) integer array.*got shape \(1, 5\)"),
        (np.zeros((3, 3), int), ValueError, r"got shape \(3, 3\)"),
        ((0, 0, 2, 2), ValueError, r"got shape \(4,\)"),
        (np.zeros((2, 2, 4), int), ValueError, r"got shape \(2, 2, 4\)"),
        ([(0, 0, 1.5, 2)], TypeError, r"whole numbers.*float64.*rects\[0\] = \[0.0, 0.0, 1.5, 2.0\]"),
        ([(0, 0, 2, 2), (0, np.nan, 2, 2)], TypeError, r"whole numbers.*rects\[1\]"),
        ([(0, 0, np.inf, 2)], TypeError, r"whole numbers"),
        (np.ones((1, 4), bool), TypeError, r"rects has unsupported dtype bool"),
        (np.ones((1, 4), complex), TypeError, r"unsupported dtype complex128"),
        ([("a", "b", "c", "d")], TypeError, r"unsupported dtype <U1"),
        ("0,0,1,1", TypeError, r"rects must be an \(N, 4\) integer array .*got str"),
        (None, TypeError, r"got NoneType"),
        (3, TypeError, r"got int"),
        ([(0, 0, 1, 1), (0, 0, 1)], TypeError, r"got list"),
    ],
)
def test_moments_bad_rects(rects, exc, match):
    with pytest.raises(exc, match=match):
        tikernels.dwt_moments(IMG, rects)


@pytest.mark.parametrize("dtype", [np.int32, np.int16, np.uint8, np.uint16, np.int64])
def test_moments_rects_of_any_integer_dtype_up_to_the_edges(dtype):
    img = (np.arange(120).reshape(10, 12) * 37 % 251).astype(np.uint8)
    rects = [(0, 0, 12, 10), (11, 9, 1, 1), (3, 2, 9, 8), (0, 9, 12, 1)]
    want = check_moments(img, rects)  # (a list: the int64 path, against the reference)
    np.testing.assert_array_equal(tikernels.dwt_moments(img, np.array(rects, dtype), magnitudes=True), want)


@pytest.mark.parametrize("bad", [1, "yes", None, np.array([True])])
def test_moments_bad_magnitudes(bad):
    with pytest.raises(TypeError, match=r"magnitudes must be a bool, got"):
        tikernels.dwt_moments(IMG, [(0, 0, 1, 1)], magnitudes=bad)


@pytest.mark.parametrize(
    "image, exc, match",
    [
        (np.zeros((4, 4, 3), np.uint8), ValueError, r"image must be a 2-D array \(H, W\), got shape \(4, 4, 3\)"),
        (np.zeros(16, np.uint8), ValueError, r"got shape \(16,\)"),
        (np.zeros((0, 4), np.uint8), ValueError, r"image must not be empty"),
        (np.full((4, 4), 256, np.int32), TypeError, r"do not fit uint8"),
        (np.full((4, 4), 0.5), TypeError, r"do not fit uint8"),
        ("image", TypeError, r"image must be"),
    ],
)
@pytest.mark.parametrize("func", ["haar_dwt", "dwt_moments"])
def test_bad_images(func, image, exc, match):
    with pytest.raises(exc, match=match):
        if func == "haar_dwt":
            tikernels.haar_dwt(image)
        else:
            tikernels.dwt_moments(image, [(0, 0, 1, 1)])
