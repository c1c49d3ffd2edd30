"""Plain references for every tikernels kernel: OpenCV and NumPy.

Each function here defines, by a short chain of library calls, exactly what
the Taichi kernel of the same name must return; tests compare the two
bit-exactly (integer results, labelling) or to 1e-9 relative (DWT moments),
and ``bench/speed/kernels.py`` times the two side by side (the DWT kernels
against PyWavelets, their targets' baseline).  textloc's reference backend
runs them (``backend="reference"``, and ``"auto"`` until the kernels have
loaded); the tests check the Haar DWT against PyWavelets.

Conventions (shared with the kernels)
-------------------------------------
* Images are 2-D ``uint8``.  Structuring elements are flat rectangles given
  as ``ksize=(rows, cols)``, anchored like OpenCV (anchor ``(cols // 2,
  rows // 2)``, so an even size reaches one pixel further left/up than
  right/down), with replicated borders.  ``opening`` is ``dilate(erode(x))``
  and ``closing`` is ``erode(dilate(x))`` with the same anchor, as in
  ``cv2.morphologyEx``.
* Binary outputs are 0 / ``maxval`` (255 by default), as ``cv2.threshold``.
* Haar sub-bands follow PyWavelets' ``pywt.dwt2(x, "haar", mode="symmetric")``:
  ``LH = cH`` (horizontal detail), ``HL = cV`` (vertical detail),
  ``HH = cD`` (diagonal detail).  An odd side is extended by repeating its
  last sample.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = [
    "erode",
    "dilate",
    "opening",
    "closing",
    "box_filter",
    "absdiff",
    "threshold",
    "candidate_map",
    "candidate_regions",
    "candidate_threshold",
    "label",
    "haar_dwt",
    "dwt_moments",
    "band_rect",
    "stroke_stats",
]


def _se(ksize):
    rows, cols = ksize
    return np.ones((rows, cols), np.uint8)


def erode(image, ksize):
    """Grey erosion (minimum over the rectangle), ``cv2.erode``."""
    return cv2.erode(image, _se(ksize), borderType=cv2.BORDER_REPLICATE)


def dilate(image, ksize):
    """Grey dilation (maximum over the rectangle), ``cv2.dilate``."""
    return cv2.dilate(image, _se(ksize), borderType=cv2.BORDER_REPLICATE)


def opening(image, ksize):
    """``dilate(erode(image))``, ``cv2.morphologyEx(MORPH_OPEN)``."""
    return cv2.morphologyEx(image, cv2.MORPH_OPEN, _se(ksize), borderType=cv2.BORDER_REPLICATE)


def closing(image, ksize):
    """``erode(dilate(image))``, ``cv2.morphologyEx(MORPH_CLOSE)``."""
    return cv2.morphologyEx(image, cv2.MORPH_CLOSE, _se(ksize), borderType=cv2.BORDER_REPLICATE)


def box_filter(image, ksize):
    """Mean over the rectangle, rounded as OpenCV does, ``cv2.blur``."""
    rows, cols = ksize
    return cv2.blur(image, (cols, rows), borderType=cv2.BORDER_REPLICATE)


def absdiff(a, b):
    """``|a - b|`` per pixel, ``cv2.absdiff``."""
    return cv2.absdiff(a, b)


def threshold(image, thresh, *, maxval=255):
    """``maxval`` where ``image > thresh`` else 0, ``cv2.threshold(THRESH_BINARY)``."""
    return cv2.threshold(image, int(thresh), int(maxval), cv2.THRESH_BINARY)[1]


def candidate_threshold(d, *, mode="mean", factor=1.0, value=None):
    """The integer threshold the candidate map applies to the closed difference image.

    ``mode="fixed"``: ``value``; ``mode="mean"``: ``floor(factor * mean(d))``;
    ``mode="otsu"``: ``floor(factor * otsu(d))`` with OpenCV's Otsu level.  The
    statistic is taken on ``d`` (before its closing), clipped to 0..255; the
    product is evaluated in float64 as ``factor * sum / size``.
    """
    if mode == "fixed":
        t = int(value)
    elif mode == "mean":
        t = math.floor(factor * float(d.sum(dtype=np.int64)) / d.size)
    elif mode == "otsu":
        t = math.floor(factor * cv2.threshold(d, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0])
    else:
        raise ValueError(f"unsupported threshold mode, got {mode!r}")
    return min(max(t, 0), 255)


def candidate_map(
    gray,
    *,
    smooth="morph",
    smooth_size=(3, 4),
    se_size=(1, 5),
    close_size=(3, 9),
    threshold_mode="mean",
    threshold_factor=1.0,
    threshold_value=None,
):
    """The paper's Fig. 6 chain as OpenCV calls; returns ``(mask, t)``.

    1. smoothing with S(3,4): ``smooth="morph"`` is an opening followed by a
       closing, ``"box"`` a mean filter, ``"none"`` skips it;
    2. ``A = opening(S, se_size)``, ``B = closing(S, se_size)``;
    3. ``D = |A - B|`` (paper eq. 5);
    4. ``t = candidate_threshold(D, ...)``;
    5. ``mask = (closing(D, close_size) > t) * 255``.
    """
    if smooth == "morph":
        s = closing(opening(gray, smooth_size), smooth_size)
    elif smooth == "box":
        s = box_filter(gray, smooth_size)
    elif smooth == "none":
        s = gray
    else:
        raise ValueError(f"unsupported smooth, got {smooth!r}")
    d = absdiff(opening(s, se_size), closing(s, se_size))
    t = candidate_threshold(d, mode=threshold_mode, factor=threshold_factor, value=threshold_value)
    return threshold(closing(d, close_size), t), t


def candidate_regions(images, *, close_sizes, connectivity=8, **options):
    """``(mask, t, stats)`` of each image: :func:`candidate_map` with its ``close_sizes`` entry and the
    other ``options``, then :func:`label` of the mask."""
    out = []
    for img, close_size in zip(images, close_sizes, strict=True):
        mask, t = candidate_map(img, close_size=close_size, **options)
        out.append((mask, t, label(mask, connectivity=connectivity)[0]))
    return out


def label(mask, *, connectivity=8, return_labels=False):
    """Connected components of ``mask != 0``, ``cv2.connectedComponentsWithStats``.

    Returns ``(stats, labels)``: ``stats`` is an ``(n, 5)`` int32 array of
    ``x, y, w, h, area`` per component (background excluded); ``labels`` is
    the int32 label image (0 = background) or ``None``.  Computed with
    ``cv2.CCL_GRANA``: the default algorithm's labels and stats (tested); on one
    OpenCV thread ~2.2x faster on candidate masks, where the default spends most
    of its time in its statistics pass (docs/studies/reference-backend.md).
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        (mask != 0).astype(np.uint8), connectivity, cv2.CV_32S, cv2.CCL_GRANA
    )
    stats = np.ascontiguousarray(stats[1:, :5], dtype=np.int32)
    return stats, (labels if return_labels else None)


def haar_dwt(image):
    """One-level Haar DWT as ``pywt.dwt2(x, "haar", mode="symmetric")``, by 2x2 block sums and
    differences; returns float64 ``(LL, LH, HL, HH)``.  Exact for integer images (``integer *
    0.5``), where PyWavelets rounds to ~1e-13: the tests compare the two."""
    x = np.asarray(image)
    if x.ndim != 2:
        raise ValueError(f"image must be 2-D, got shape {x.shape}")
    # uint8: the block sums in int16 (|sum| <= 1020), 3-5x faster than in float64 and as exact
    x = x.astype(np.int16) if x.dtype == np.uint8 else x.astype(np.float64, copy=False)
    h, w = x.shape
    if h % 2 or w % 2:  # (an odd side repeats its last sample: "symmetric" for one sample)
        x = np.pad(x, ((0, h % 2), (0, w % 2)), mode="edge")
    a, b, c, d = x[0::2, 0::2], x[0::2, 1::2], x[1::2, 0::2], x[1::2, 1::2]
    s, t, u, v = a + b, c + d, a - b, c - d
    return (s + t) * 0.5, (s - t) * 0.5, (u + v) * 0.5, (u - v) * 0.5


def band_rect(rect, band_shape):
    """Sub-band slice ``(r0, r1, c0, c1)`` of an image rectangle ``(x, y, w, h)``.

    Rows ``y // 2 .. ceil((y + h) / 2)`` and columns likewise: every sub-band
    sample whose 2x2 support touches the rectangle.
    """
    x, y, w, h = (int(v) for v in rect)
    r1 = min((y + h + 1) // 2, band_shape[0])
    c1 = min((x + w + 1) // 2, band_shape[1])
    return y // 2, r1, x // 2, c1


def dwt_moments(image, rects, *, magnitudes=False):
    """Mean, 2nd and 3rd central moment (paper eqs. 10-12) of LH, HL, HH per rectangle.

    Returns an ``(N, 9)`` float64 array ordered
    ``[LH mean, LH m2, LH m3, HL mean, HL m2, HL m3, HH mean, HH m2, HH m3]``;
    with ``magnitudes`` ``(N, 18)``: then the same of ``|LH|, |HL|, |HH|``.
    """
    _, lh, hl, hh = haar_dwt(image)
    rects = np.asarray(rects).reshape(-1, 4)
    nb = 6 if magnitudes else 3
    out = np.empty((len(rects), 3 * nb), np.float64)
    for i, rect in enumerate(rects):
        r0, r1, c0, c1 = band_rect(rect, lh.shape)
        v = np.stack([lh[r0:r1, c0:c1], hl[r0:r1, c0:c1], hh[r0:r1, c0:c1]]).reshape(3, -1)
        if magnitudes:
            v = np.concatenate([v, np.abs(v)])
        mu = v.mean(axis=1)  # (each row reduced as a 1-D array is: the same pairwise sums)
        dv = v - mu[:, None]
        d2 = dv * dv
        out[i, 0::3], out[i, 1::3], out[i, 2::3] = mu, d2.mean(axis=1), (d2 * dv).mean(axis=1)
    return out


_K3 = np.ones((3, 3), np.uint8)


def _distance_3x3(mask):
    """``cv2.distanceTransform(mask, DIST_L2, 3)`` by OpenCV's own code (16-bit fixed point), not
    Intel IPP's float32 version that OpenCV builds with IPP switch to: the two differ by ~1e-6,
    enough to move ridge pixels."""
    was = cv2.ipp.useIPP()
    cv2.ipp.setUseIPP(False)
    try:
        return cv2.distanceTransform(mask, cv2.DIST_L2, 3)
    finally:
        cv2.ipp.setUseIPP(was)


def stroke_stats(image, rects):
    """Otsu level, stroke pixels, run-length and stroke-width sums per rectangle (:data:`tikernels.STROKE_STATS`).

    On each crop: ``cv2.threshold(..., THRESH_OTSU)``, the minority side as
    strokes, the lengths of the horizontal stroke runs, then
    ``cv2.distanceTransform(DIST_L2, 3)`` (OpenCV's fixed-point code) of the strokes padded with one row
    of background all round and the widths ``2 * dt`` where ``dt`` equals its
    3x3 dilation (the ridge).
    """
    rects = np.asarray(rects).reshape(-1, 4)
    out = np.empty((len(rects), 8), np.float64)
    for i, (x, y, w, h) in enumerate(rects.tolist()):
        t, bw = cv2.threshold(image[y : y + h, x : x + w], 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        if 2 * int(bw.sum()) > w * h:
            bw = 1 - bw
        pad = cv2.copyMakeBorder(bw, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)  # (as np.pad(bw, 1), ~40 us less)
        edges = np.diff(pad[1:-1].astype(np.int8), axis=1)
        runs = (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).astype(np.float64)
        dt = _distance_3x3(pad)
        widths = 2.0 * dt[(dt > 0) & (dt >= cv2.dilate(dt, _K3))].astype(np.float64)
        out[i] = (t, bw.sum(), runs.size, runs.sum(), (runs * runs).sum(),
                  widths.size, widths.sum(), (widths * widths).sum())
    return out
