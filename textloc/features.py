"""Texture features of a candidate (paper §III-B, eqs. 10-12) and the additions beyond the paper.

``"paper"`` (9 features): one-level Haar DWT of the grey image; inside the
candidate's box, the mean (eq. 10), the 2nd central moment (eq. 11) and the
3rd central moment (eq. 12) of the signed coefficients of each detail
sub-band LH, HL and HH.  Computed by ``tikernels.dwt_moments`` (one launch
for all boxes of an image); the definition is
``tikernels.reference.dwt_moments`` (NumPy).

``"extended"`` (21, the ``fast`` preset): the 9, then per detail band the
mean, standard deviation and cube root of the 3rd central moment of the
*magnitudes* ``|c|`` (the signed moments of LH/HL/HH are near zero on text
and background alike; the magnitude is the edge energy), then the
component's shape: ``log(W/H)``, pixel density area/(W H) and height
relative to its level's image height.  The magnitude moments come from the
same ``tikernels.dwt_moments`` launch (``magnitudes=True``), the rest from
:func:`extra_features`.

``"stroke"`` (25, the default): the 21, then 4 stroke statistics from
``tikernels.stroke_stats`` (one launch for all boxes) inside each box on the
input grey image: the box's Otsu binarisation with the minority side as
strokes, the coefficient of variation and the mean relative to the box
height of the stroke widths (twice the 3x3 chamfer distance transform on its
ridge, the box's outside counting as background) and of the horizontal
stroke runs (:func:`stroke_features`).  Text has strokes of one width;
textures, frames and merged blobs do not.

Measurements, and the feature sets tried and not kept: docs/studies/features.md,
docs/studies/stroke-features.md and docs/studies/importance.md.

The order is fixed by :data:`FEATURE_SETS`; :data:`FEATURE_VERSION` is stored
in model files so a model trained on other features is refused.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FEATURE_NAMES", "FEATURE_SETS", "FEATURE_VERSION", "N_FEATURES", "extra_features", "feature_names",
           "stroke_features"]

FEATURE_NAMES = tuple(f"{band}_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "m2", "m3"))
N_FEATURES = len(FEATURE_NAMES)
_ABS = tuple(f"{band}_abs_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "std", "cbrt_m3"))
_SHAPE = ("log_aspect", "density", "rel_height")
_STROKE = ("width_cv", "width_rel", "run_cv", "run_rel")
FEATURE_SETS = {"paper": FEATURE_NAMES, "extended": FEATURE_NAMES + _ABS + _SHAPE,
                "stroke": FEATURE_NAMES + _ABS + _SHAPE + _STROKE}
#: Bumped whenever the feature definition changes (2: named feature sets, "extended" added).
FEATURE_VERSION = 2


def feature_names(feature_set: str) -> tuple:
    """Names of the features of ``feature_set`` in column order.

    Examples
    --------
    >>> len(feature_names("paper")), len(feature_names("extended")), len(feature_names("stroke"))
    (9, 21, 25)
    """
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"unsupported features, got {feature_set!r} (accepted: {', '.join(map(repr, FEATURE_SETS))})")
    return FEATURE_SETS[feature_set]


def extra_features(moments: np.ndarray, stats: np.ndarray, level_heights: np.ndarray, *,
                   out: "np.ndarray | None" = None) -> np.ndarray:
    """The 12 features ``"extended"`` adds to the paper's 9 (see the module docstring).

    ``moments`` are the 18 columns of ``dwt_moments(gray, rects,
    magnitudes=True)`` for the candidates' rectangles (the last 9: mean, 2nd
    and 3rd central moment of ``|LH|, |HL|, |HH|``), ``stats`` the
    components' ``x, y, w, h, area`` at their level and ``level_heights``
    the height of each candidate's level image.  ``out``: an (n, 12)
    float64 array (a view is fine) to write them into, which is returned.

    Examples
    --------
    >>> m = np.zeros((1, 18)); m[0, 9:12] = 2.0, 0.25, -1.0
    >>> f = extra_features(m, np.array([[0, 0, 10, 5, 25]]), np.array([20]))
    >>> f[0, :3].tolist(), f[0, 9:].round(3).tolist()
    ([2.0, 0.5, -1.0], [0.693, 0.5, 0.25])
    """
    moments = np.asarray(moments, np.float64).reshape(-1, 18)
    n = len(moments)
    if out is None:
        out = np.empty((n, 12), np.float64)
    m = moments[:, 9:18].reshape(n, 3, 3)
    mu, var, m3 = m[:, :, 0], m[:, :, 1], m[:, :, 2]
    # A float reference computes exact zeros as ~1e-17 (the kernel's integer sums give exact
    # 0): values within rounding noise of 0 are 0, or the cube root would magnify the noise
    # to ~1e-6 and make the backends disagree.
    e2 = var + mu * mu
    out[:, 0:9:3] = mu  # per band: mean, std, cube root of the 3rd central moment
    out[:, 1:9:3] = np.sqrt(np.where(var <= 1e-12 * e2, 0.0, var))
    out[:, 2:9:3] = np.cbrt(np.where(np.abs(m3) <= 1e-10 * e2 ** 1.5, 0.0, m3))
    st = np.asarray(stats, np.float64).reshape(-1, 5)
    out[:, 9] = np.log(st[:, 2] / st[:, 3])
    out[:, 10] = st[:, 4] / (st[:, 2] * st[:, 3])
    out[:, 11] = st[:, 3] / np.asarray(level_heights, np.float64)
    return out


def stroke_features(stats: np.ndarray, heights, *, out: "np.ndarray | None" = None) -> np.ndarray:
    """The 4 features ``"stroke"`` adds to ``"extended"``, from ``tikernels.stroke_stats`` rows.

    Per box: the coefficient of variation (std / mean, population std) of
    the stroke widths on the distance transform's ridge and their mean
    relative to the box height, then the same two of the horizontal stroke
    runs; both pairs are 0 when fewer than 2 samples were counted.
    ``stats``: the (n, 8) columns of :data:`tikernels.STROKE_STATS`;
    ``heights``: the boxes' heights in the same pixels.

    Examples
    --------
    >>> s = np.array([[0, 11, 4, 11, 31, 1, 1.91, 3.6481]])  # runs 3, 3, 2, 3; one ridge pixel
    >>> stroke_features(s, [5]).round(3).tolist()
    [[0.0, 0.0, 0.157, 0.55]]
    """
    st = np.asarray(stats, np.float64).reshape(-1, 8)
    hgt = np.asarray(heights, np.float64)
    if out is None:
        out = np.empty((len(st), 4), np.float64)
    for c, (cnt, s1, s2) in enumerate(((st[:, 5], st[:, 6], st[:, 7]), (st[:, 2], st[:, 3], st[:, 4]))):
        use = cnt >= 2
        n = np.where(use, cnt, 1.0)
        mean = s1 / n
        std = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))
        out[:, 2 * c] = np.where(use, std / (mean + 1e-6), 0.0)
        out[:, 2 * c + 1] = np.where(use, mean / hgt, 0.0)
    return out
