"""Benchmark cases: Haar DWT and the 9 DWT moment features vs PyWavelets + NumPy.

* ``haar_dwt``: ``tikernels.haar_dwt`` vs ``pywt.dwt2(x, "haar", mode="symmetric")``.
* ``dwt_moments 50 rects``: 50 candidate boxes of text-line shape (w 20..300,
  h 8..60, seeded RNG, fixed per size) vs :func:`pywt_moments` (pywt.dwt2 + NumPy
  two-pass moments, a band at a time: the kernel targets' baseline; textloc's
  reference backend runs the faster ``reference.dwt_moments``, NumPy block sums).
* ``dwt_moments whole``: one rectangle covering the image.

Checks: sub-bands to 1e-12 absolute; moments to 1e-9 relative for mean and m2
(plus a 1e-12 floor for PyWavelets' own rounding noise) and 1e-9 * m2**1.5 for
m3.  The largest errors are printed to stderr.
"""

from __future__ import annotations

import sys

import numpy as np
import pywt

import tikernels
from tikernels import reference
from bench.speed._harness import Case

MEAN_M2 = [0, 1, 3, 4, 6, 7]
M2, M3 = [1, 4, 7], [2, 5, 8]


def text_rects(shape, n, seed=20240611):
    rng = np.random.default_rng(seed)
    h_img, w_img = shape
    w = np.minimum(rng.integers(20, 301, n), w_img)
    h = np.minimum(rng.integers(8, 61, n), h_img)
    return np.stack([rng.integers(0, w_img - w + 1), rng.integers(0, h_img - h + 1), w, h], axis=1)


def pywt_haar(gray):
    ll, (lh, hl, hh) = pywt.dwt2(np.asarray(gray, np.float64), "haar", mode="symmetric")
    return ll, lh, hl, hh


def pywt_moments(gray, rects):
    """The 9 moments from ``pywt.dwt2``'s sub-bands, one NumPy mean at a time."""
    _, lh, hl, hh = pywt_haar(gray)
    out = np.empty((len(rects), 9), np.float64)
    for i, rect in enumerate(np.asarray(rects).reshape(-1, 4)):
        r0, r1, c0, c1 = reference.band_rect(rect, lh.shape)
        for b, band in enumerate((lh, hl, hh)):
            v = band[r0:r1, c0:c1].ravel()
            mu = v.mean()
            dv = v - mu
            out[i, 3 * b : 3 * b + 3] = mu, np.mean(dv * dv), np.mean(dv * dv * dv)
    return out


def _check_bands(label):
    def check(ours, ref):
        err = max(float(np.max(np.abs(o - r))) for o, r in zip(ours, ref))
        print(f"# {label}: max |err| {err:.3g}", file=sys.stderr)
        return None if err <= 1e-12 else f"max |err| {err:.3g} > 1e-12"

    return check


def _check_moments(label):
    def check(ours, ref):
        if ours.shape != ref.shape:
            return f"shape {ours.shape} != {ref.shape}"
        err = np.abs(ours - ref)
        m2 = np.maximum(ref[:, M2], 0.0)
        # Relative errors where the reference is well above PyWavelets' rounding noise
        # (~1e-13 per coefficient; an exact 0 comes back as ~1e-17).
        big = np.abs(ref[:, MEAN_M2]) > 1e-9
        rel = np.where(big, err[:, MEAN_M2], 0.0) / np.where(big, np.abs(ref[:, MEAN_M2]), 1.0)
        big3 = m2 > 1e-9
        rel3 = np.where(big3, err[:, M3], 0.0) / np.where(big3, m2**1.5, 1.0)
        ok = bool(np.all(err[:, MEAN_M2] <= 1e-9 * np.abs(ref[:, MEAN_M2]) + 1e-12)
                  and np.all(err[:, M3] <= 1e-9 * m2**1.5 + 1e-12))
        msg = (f"max rel err mean/m2 {rel.max():.3g}, m3 |err|/m2**1.5 {rel3.max():.3g}, "
               f"max |err| {err.max():.3g}")
        print(f"# {label}: {msg}", file=sys.stderr)
        return None if ok else msg

    return check


def cases(gray: np.ndarray, size_name: str) -> list[Case]:
    gray = np.ascontiguousarray(gray, dtype=np.uint8)
    rects50 = text_rects(gray.shape, 50)
    whole = np.array([[0, 0, gray.shape[1], gray.shape[0]]])
    return [
        Case("dwt", f"haar_dwt {size_name}", lambda: tikernels.haar_dwt(gray),
             lambda: pywt_haar(gray), "pywt.dwt2 haar", _check_bands(f"haar_dwt {size_name}")),
        Case("dwt", f"dwt_moments 50 {size_name}", lambda: tikernels.dwt_moments(gray, rects50),
             lambda: pywt_moments(gray, rects50), "pywt.dwt2 + numpy moments",
             _check_moments(f"dwt_moments 50 rects {size_name}")),
        Case("dwt", f"dwt_moments whole {size_name}", lambda: tikernels.dwt_moments(gray, whole),
             lambda: pywt_moments(gray, whole), "pywt.dwt2 + numpy moments",
             _check_moments(f"dwt_moments whole {size_name}")),
    ]
