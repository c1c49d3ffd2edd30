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
The magnitude moments come from the same ``tikernels.dwt_moments`` launch
(``magnitudes=True``), the rest from :func:`extra_features`.  The
measurements that justify them are in ``bench/out/ablation.md``.

Tried and not kept: 3 context features, per band the log ratio of the mean
magnitude inside the box to that in the box grown by its height (a whole
line stands out of its surroundings, a piece of one does not).  Validation
DetEval F / IoU F with the shipped default: 0.487 / 0.333 without, 0.469 /
0.322 with (grown on all sides), 0.479 / 0.325 (grown along the text only).
Nor the index of the candidate's pyramid level as a 22nd feature (fragments
are mostly found at full resolution): 5-fold DetEval F / IoU F over the
training data (``bench/folds.py``) 0.498 / 0.332 with it, 0.497 / 0.333
without.

The order is fixed by :data:`FEATURE_SETS`; :data:`FEATURE_VERSION` is stored
in model files so a model trained on other features is refused.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FEATURE_NAMES", "FEATURE_SETS", "FEATURE_VERSION", "N_FEATURES", "extra_features", "feature_names",
           "strip_features", "strip_rects"]

FEATURE_NAMES = tuple(f"{band}_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "m2", "m3"))
N_FEATURES = len(FEATURE_NAMES)
_ABS = tuple(f"{band}_abs_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "std", "cbrt_m3"))
_SHAPE = ("log_aspect", "density", "rel_height")
_STRIPS = ("top", "middle", "bottom", "left", "centre", "right")
_SPATIAL = tuple(f"{band}_{strip}" for strip in _STRIPS for band in ("LH", "HL", "HH"))
FEATURE_SETS = {"paper": FEATURE_NAMES, "extended": FEATURE_NAMES + _ABS + _SHAPE,
                "spatial": FEATURE_NAMES + _ABS + _SHAPE + _SPATIAL}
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


def extra_features(moments: np.ndarray, stats: np.ndarray, level_heights: np.ndarray) -> np.ndarray:
    """The 12 features ``"extended"`` adds to the paper's 9 (see the module docstring).

    ``moments`` are the 18 columns of ``dwt_moments(gray, rects,
    magnitudes=True)`` for the candidates' rectangles (the last 9: mean, 2nd
    and 3rd central moment of ``|LH|, |HL|, |HH|``), ``stats`` the
    components' ``x, y, w, h, area`` at their level and ``level_heights``
    the height of each candidate's level image.

    Examples
    --------
    >>> m = np.zeros((1, 18)); m[0, 9:12] = 2.0, 0.25, -1.0
    >>> f = extra_features(m, np.array([[0, 0, 10, 5, 25]]), np.array([20]))
    >>> f[0, :3].tolist(), f[0, 9:].round(3).tolist()
    ([2.0, 0.5, -1.0], [0.693, 0.5, 0.25])
    """
    moments = np.asarray(moments, np.float64).reshape(-1, 18)
    n = len(moments)
    out = np.empty((n, 12), np.float64)
    bands = out[:, :9].reshape(n, 3, 3)  # (candidate, band, statistic), a view of out
    m = moments[:, 9:18].reshape(n, 3, 3)
    mu, var, m3 = m[:, :, 0], m[:, :, 1], m[:, :, 2]
    # A float reference computes exact zeros as ~1e-17 (the kernel's integer sums give exact
    # 0): values within rounding noise of 0 are 0, or the cube root would magnify the noise
    # to ~1e-6 and make the backends disagree.
    e2 = var + mu * mu
    bands[:, :, 0] = mu
    bands[:, :, 1] = np.sqrt(np.where(var <= 1e-12 * e2, 0.0, var))
    bands[:, :, 2] = np.cbrt(np.where(np.abs(m3) <= 1e-10 * e2 ** 1.5, 0.0, m3))
    st = np.asarray(stats, np.float64).reshape(-1, 5)
    out[:, 9] = np.log(st[:, 2] / st[:, 3])
    out[:, 10] = st[:, 4] / (st[:, 2] * st[:, 3])
    out[:, 11] = st[:, 3] / np.asarray(level_heights, np.float64)
    return out


def strip_rects(rects: np.ndarray) -> np.ndarray:
    """The 6 strips of each rectangle ``x, y, w, h``: 3 of its rows (top, middle, bottom thirds), then
    3 of its columns (left, centre, right), each at least 1 pixel; (6 N, 4) int32, rectangle-major.

    Examples
    --------
    >>> strip_rects(np.array([[0, 0, 6, 3]])).tolist()
    [[0, 0, 6, 1], [0, 1, 6, 1], [0, 2, 6, 1], [0, 0, 2, 3], [2, 0, 2, 3], [4, 0, 2, 3]]
    """
    r = np.asarray(rects, np.int64).reshape(-1, 4)
    out = np.empty((len(r), 6, 4), np.int64)
    for k in range(3):
        for axis, base in ((1, 0), (0, 3)):  # rows: y and h; columns: x and w
            lo = r[:, axis] + (r[:, axis + 2] * k) // 3
            hi = np.minimum(np.maximum(r[:, axis] + (r[:, axis + 2] * (k + 1)) // 3, lo + 1),
                            r[:, axis] + r[:, axis + 2])
            lo = np.minimum(lo, hi - 1)
            o = out[:, base + k]
            o[:] = r
            o[:, axis] = lo
            o[:, axis + 2] = hi - lo
    return out.reshape(-1, 4).astype(np.int32)


def strip_features(whole: np.ndarray, strips: np.ndarray) -> np.ndarray:
    """The 18 features ``"spatial"`` adds: per strip of :func:`strip_rects` and detail band,
    ``log((1 + mean |c| in the strip) / (1 + mean |c| in the box))``.

    ``whole`` are the (N, 18) ``dwt_moments(..., magnitudes=True)`` of the boxes, ``strips`` the
    (6 N, 18) ones of their strips.  A line of text has its edge energy in the middle rows and
    spread over the columns; a piece of a character, a frame or two lines merged do not.
    """
    w = np.asarray(whole, np.float64).reshape(-1, 18)[:, 9::3]  # mean |LH|, |HL|, |HH|
    s = np.asarray(strips, np.float64).reshape(len(w), 6, 18)[:, :, 9::3]
    return np.log((1.0 + s) / (1.0 + w[:, None, :])).reshape(len(w), 18)
