"""Texture features of a candidate (paper §III-B, eqs. 10-12) and the additions beyond the paper.

``"paper"`` (9 features): one-level Haar DWT of the grey image; inside the
candidate's box, the mean (eq. 10), the 2nd central moment (eq. 11) and the
3rd central moment (eq. 12) of the signed coefficients of each detail
sub-band LH, HL and HH.  Computed by ``tikernels.dwt_moments`` (one launch
for all boxes of an image); the definition is
``tikernels.reference.dwt_moments`` (PyWavelets + NumPy).

``"extended"``: the 9, then per detail band the mean, standard deviation and
cube root of the 3rd central moment of the *magnitudes* ``|c|`` (the
signed moments of LH/HL/HH are near zero on text and background alike; the
magnitude is the edge energy), then the component's shape: ``log(W/H)``,
pixel density area/(W H) and height relative to its level's image height.
Computed from the sub-bands of ``haar_dwt`` with integral images
(:func:`extra_features`).  The measurements that justify them are in
``bench/out/ablation.md``.

The order is fixed by :data:`FEATURE_SETS`; :data:`FEATURE_VERSION` is stored
in model files so a model trained on other features is refused.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["FEATURE_NAMES", "FEATURE_SETS", "FEATURE_VERSION", "N_FEATURES", "extra_features", "feature_names"]

FEATURE_NAMES = tuple(f"{band}_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "m2", "m3"))
N_FEATURES = len(FEATURE_NAMES)
_ABS = tuple(f"{band}_abs_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "std", "cbrt_m3"))
_SHAPE = ("log_aspect", "density", "rel_height")
FEATURE_SETS = {"paper": FEATURE_NAMES, "extended": FEATURE_NAMES + _ABS + _SHAPE}
#: Bumped whenever the feature definition changes (2: named feature sets, "extended" added).
FEATURE_VERSION = 2


def feature_names(feature_set: str) -> tuple:
    """Names of the features of ``feature_set`` in column order.

    Examples
    --------
    >>> len(feature_names("paper")), len(feature_names("extended"))
    (9, 21)
    """
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"unsupported features, got {feature_set!r} (accepted: {', '.join(map(repr, FEATURE_SETS))})")
    return FEATURE_SETS[feature_set]


def _band_sums(band: np.ndarray, r0, r1, c0, c1):
    """Sums of |c| and |c|^3 over the sub-band rectangles (integral images, float64)."""
    a = np.abs(band)
    out = []
    for v in (a, a * a * a):
        ii = cv2.integral(v, sdepth=cv2.CV_64F)
        out.append(ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0])
    return out


def extra_features(bands, rects: np.ndarray, stats: np.ndarray, level_heights: np.ndarray,
                   moments: np.ndarray) -> np.ndarray:
    """The 12 features ``"extended"`` adds to the paper's 9 (see the module docstring).

    ``bands`` are the LH, HL, HH sub-bands of the grey image, ``rects`` the
    candidates' ``x, y, w, h`` in its pixels (sub-band samples whose 2x2
    support touches the rectangle are used, as ``tikernels.reference.band_rect``),
    ``stats`` the components' ``x, y, w, h, area`` at their level,
    ``level_heights`` the height of each candidate's level image and
    ``moments`` the paper's 9 features of the same rectangles: their signed
    mean and 2nd central moment give ``E[c^2] = E[|c|^2]``, so only sums of
    ``|c|`` and ``|c|^3`` are computed here (two integral images per band).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> lh, hl, hh = (rng.normal(size=(4, 5)) for _ in range(3))
    >>> m = np.array([[lh.mean(), lh.var(), 0, hl.mean(), hl.var(), 0, hh.mean(), hh.var(), 0]])
    >>> f = extra_features((lh, hl, hh), np.array([[0, 0, 10, 8]]), np.array([[0, 0, 10, 5, 25]]),
    ...                    np.array([20]), m)
    >>> bool(np.isclose(f[0, 0], np.abs(lh).mean())), bool(np.isclose(f[0, 1], np.abs(lh).std()))
    (True, True)
    >>> f[0, 9:].round(3).tolist()
    [0.693, 0.5, 0.25]
    """
    rects = np.asarray(rects, np.int64).reshape(-1, 4)
    n = len(rects)
    out = np.empty((n, 12), np.float64)
    bh, bw = bands[0].shape
    x, y, w, h = rects.T
    r0, c0 = y // 2, x // 2
    r1 = np.minimum((y + h + 1) // 2, bh)
    c1 = np.minimum((x + w + 1) // 2, bw)
    cnt = ((r1 - r0) * (c1 - c0)).astype(np.float64)
    moments = np.asarray(moments, np.float64).reshape(n, 9)
    for b, band in enumerate(bands):
        s1, s3 = _band_sums(np.asarray(band, np.float64), r0, r1, c0, c1)
        mu = s1 / cnt
        e2 = moments[:, 3 * b + 1] + moments[:, 3 * b] ** 2
        e3 = s3 / cnt
        var = e2 - mu * mu
        m3 = e3 - 3.0 * mu * e2 + 2.0 * mu ** 3
        # raw-moment formulas cancel: values within rounding noise of 0 are 0 (the cube root would
        # magnify the noise to ~1e-3 and make the backends disagree)
        var[var <= 1e-12 * e2] = 0.0
        m3[np.abs(m3) <= 1e-12 * (e3 + 3.0 * mu * e2 + 2.0 * mu ** 3)] = 0.0
        out[:, 3 * b] = mu
        out[:, 3 * b + 1] = np.sqrt(var)
        out[:, 3 * b + 2] = np.cbrt(m3)
    st = np.asarray(stats, np.float64).reshape(-1, 5)
    out[:, 9] = np.log(st[:, 2] / st[:, 3])
    out[:, 10] = st[:, 4] / (st[:, 2] * st[:, 3])
    out[:, 11] = st[:, 3] / np.asarray(level_heights, np.float64)
    return out
