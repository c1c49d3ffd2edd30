"""The paper's candidate map (Fig. 6): :func:`candidate_map` and :func:`candidate_regions`.

``candidate_map`` returns exactly :func:`tikernels.reference.candidate_map`:
smoothing ``S`` (opening then closing with S(3,4), a box mean, or nothing),
``A = opening(S, se)``, ``B = closing(S, se)``, ``D = |A - B|`` (eq. 5), a
threshold ``t`` from ``D`` (fixed / ``floor(factor * mean)`` / ``floor(factor
* Otsu)``) and ``mask = closing(D, close) > t``.  ``candidate_regions`` does
that for up to ``MAX_SEGMENTS`` images at once and labels the masks
(:func:`tikernels.label`) in the same launch.

This module validates the options and lays the images out; the work is one
fused Taichi kernel:

* :mod:`tikernels._candidates_kernel`: the kernel (how it works: its docstring);
* :mod:`tikernels._bitrows`: the binary closing on bit rows of its pass 2;
* :mod:`tikernels._candidates_thresholds`: the mean-mode table, the kernel's threshold step,
  Otsu's exact level;
* :mod:`tikernels._candidates_params`: the layout of its packed launch parameters;
* :mod:`tikernels._candidates_plan`: buffers, launch planning, :class:`PackedMask`.

What was measured to choose the kernel's design: docs/studies/kernel-candidates.md.
"""

import math
import numbers

import numpy as np

from ._candidates_kernel import MAX_SEGMENTS, _pixels_per_word
from ._candidates_plan import PackedMask, _run
from ._candidates_thresholds import otsu_level
from ._labeling import _Scratch as _LabelScratch
from ._labeling import _as_connectivity
from ._morphology import _as_pixels, _Output
from ._runtime import LOCK
from ._swar import LANES
from ._validate import as_int, as_ksize, as_u8_image

__all__ = ["candidate_map", "candidate_regions", "otsu_level", "MAX_SEGMENTS", "PackedMask"]

_SMOOTH = {"none": 0, "morph": 1, "box": 2}
_MODES = {"fixed": 0, "mean": 1, "otsu": 2}


def _as_factor(value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"threshold_factor must be a real number, got {value!r}")
    f = float(value)
    if not math.isfinite(f) or f < 0:
        raise ValueError(f"threshold_factor must be finite and >= 0, got {value!r}")
    return f


def _chain_options(smooth, smooth_size, se_size, threshold_mode, threshold_factor, threshold_value):
    """Validated ``(sm, sr, sc, er, ec, mode, factor, tfix)`` of the chain's options (shared by both calls)."""
    if not isinstance(smooth, str) or smooth not in _SMOOTH:
        raise ValueError(f"unsupported smooth, got {smooth!r}; expected one of {sorted(_SMOOTH)}")
    if not isinstance(threshold_mode, str) or threshold_mode not in _MODES:
        raise ValueError(f"unsupported threshold_mode, got {threshold_mode!r}; expected one of {sorted(_MODES)}")
    sr, sc = as_ksize(smooth_size, "smooth_size")
    er, ec = as_ksize(se_size, "se_size")
    if smooth == "box" and sr * sc > 256:
        raise ValueError(f"smooth_size must have rows * cols <= 256 for smooth='box', got {smooth_size!r}")
    factor = _as_factor(threshold_factor)
    if threshold_mode == "fixed":
        if threshold_value is None:
            raise ValueError("threshold_value is required when threshold_mode='fixed'")
        tfix = as_int(threshold_value, "threshold_value", lo=0, hi=255)
    else:
        if threshold_value is not None:
            raise ValueError(
                f"threshold_value is only used with threshold_mode='fixed', got {threshold_value!r} "
                f"with threshold_mode={threshold_mode!r}"
            )
        tfix = 0
    return _SMOOTH[smooth], sr, sc, er, ec, _MODES[threshold_mode], factor, tfix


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
    """Text-candidate mask of the paper's Fig. 6 chain; returns ``(mask, t)``.

    Exactly :func:`tikernels.reference.candidate_map`:

    1. ``S``: ``smooth="morph"``: ``closing(opening(gray, smooth_size), smooth_size)``;
       ``"box"``: ``box_filter(gray, smooth_size)``; ``"none"``: ``gray``;
    2. ``A = opening(S, se_size)``, ``B = closing(S, se_size)``;
    3. ``D = |A - B|`` (paper eq. 5);
    4. ``t``: ``"fixed"``: ``threshold_value``; ``"mean"``:
       ``floor(threshold_factor * sum(D) / D.size)`` (float64); ``"otsu"``:
       ``floor(threshold_factor * otsu(D))`` with OpenCV's Otsu level; clipped to 0..255;
    5. ``mask = 255 * (closing(D, close_size) > t)``.

    Parameters
    ----------
    gray : (H, W) array
        uint8, or losslessly convertible.
    smooth : {"morph", "box", "none"}
    smooth_size, se_size, close_size : (int, int)
        Rectangles ``(rows, cols)``, each side 1..255 (``rows * cols <= 256``
        for ``smooth="box"``).
    threshold_mode : {"mean", "otsu", "fixed"}
    threshold_factor : float
        Finite, >= 0; ignored for ``"fixed"``.
    threshold_value : int, optional
        0..255; required for, and only allowed with, ``threshold_mode="fixed"``.

    Returns
    -------
    mask : (H, W) uint8 ndarray of 0 / 255
    t : int

    See Also
    --------
    candidate_regions : several images and their labelling in one launch.

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> img = np.zeros((8, 16), np.uint8); img[2:6, 4:12:2] = 200
    >>> mask, t = tikernels.candidate_map(img, smooth="none", threshold_mode="fixed", threshold_value=10)
    >>> t, mask.shape, int(mask.max())
    (10, (8, 16), 255)
    """
    img = as_u8_image(gray, "gray")
    cr, cc = as_ksize(close_size, "close_size")
    opts = _chain_options(smooth, smooth_size, se_size, threshold_mode, threshold_factor, threshold_value)
    h, w = img.shape
    dst = _Output(None, (h, w), align=64)
    src = _as_pixels(img)
    with LOCK:
        (t,), _ = _run(src, dst.words, [(h, w)], [(cr, cc)], [0], opts, None)
    return dst.result(), t


def candidate_regions(
    images,
    *,
    close_sizes,
    connectivity=8,
    smooth="morph",
    smooth_size=(3, 4),
    se_size=(1, 5),
    threshold_mode="mean",
    threshold_factor=1.0,
    threshold_value=None,
    packed=False,
):
    """Candidate maps of several images and the connected components of each, in one kernel launch.

    For image ``i``, exactly ``mask, t = candidate_map(images[i], close_size=close_sizes[i], ...)``
    (the other options shared) and ``stats = label(mask, connectivity=connectivity)[0]``.  The images
    are stacked in one buffer, one background row apart; each is processed as an image of its own
    (its own borders, histogram and threshold), and the stacked masks are labelled together (no
    component crosses a background row).  One launch instead of two per image: the fixed cost of a
    launch and of its parallel loops (0.1-0.2 ms here) is paid once.

    Parameters
    ----------
    images : sequence of (H, W) arrays
        1 to ``MAX_SEGMENTS`` (8) images, uint8 or losslessly convertible.
    close_sizes : sequence of (int, int)
        The closing of each image's ``D``, as ``close_size`` of :func:`candidate_map`.
    connectivity : {8, 4}
    smooth, smooth_size, se_size, threshold_mode, threshold_factor, threshold_value
        As for :func:`candidate_map`, shared by all images.
    packed : bool
        Return each mask as a :class:`PackedMask` (one bit per pixel, as the kernel makes it)
        instead of uint8: the kernel then skips writing a byte per pixel and the labelling reads
        64 pixels a word (faster: docs/studies/kernel-candidates.md).

    Returns
    -------
    list of (mask, t, stats)
        Per image: its (H, W) uint8 0 / 255 mask (a view into one buffer, read-only use) or, with
        ``packed``, its :class:`PackedMask`; its threshold; and the ``x, y, w, h, area`` int32 rows
        of its components in raster order of their first pixel (as :func:`tikernels.label`).

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> a = np.zeros((8, 16), np.uint8); a[2:6, 4:12:2] = 200
    >>> (m, t, st), (m2, _, st2) = tikernels.candidate_regions([a, a[:5].copy()], close_sizes=[(1, 1), (3, 9)],
    ...     smooth="none", threshold_mode="fixed", threshold_value=10)
    >>> t, st.tolist(), m2.shape, st2.tolist()
    (10, [[4, 2, 7, 4, 28]], (5, 16), [[0, 2, 11, 3, 33]])
    >>> (p, _, _), _ = tikernels.candidate_regions([a, a[:5].copy()], close_sizes=[(1, 1), (3, 9)],
    ...     smooth="none", threshold_mode="fixed", threshold_value=10, packed=True)
    >>> p.shape, bool((np.asarray(p) == m).all())
    ((8, 16), True)
    """
    if not isinstance(packed, (bool, np.bool_)):
        raise TypeError(f"packed must be a bool, got {packed!r}")
    if isinstance(images, np.ndarray) or not isinstance(images, (list, tuple)):
        raise TypeError(f"images must be a list or tuple of 2-D arrays, got {type(images).__name__}")
    if not 1 <= len(images) <= MAX_SEGMENTS:
        raise ValueError(f"images must hold 1 to {MAX_SEGMENTS} images, got {len(images)}")
    if not isinstance(close_sizes, (list, tuple)) or len(close_sizes) != len(images):
        raise ValueError(f"close_sizes must be a list or tuple of one (rows, cols) per image ({len(images)}), "
                         f"got {close_sizes!r}")
    imgs = [as_u8_image(g, f"images[{i}]") for i, g in enumerate(images)]
    closes = [as_ksize(c, f"close_sizes[{i}]") for i, c in enumerate(close_sizes)]
    d = 1 if _as_connectivity(connectivity) == 8 else 0
    opts = _chain_options(smooth, smooth_size, se_size, threshold_mode, threshold_factor, threshold_value)
    rows, y = [], 0
    for g in imgs:
        rows.append(y)
        y += g.shape[0] + 1  # one background row after each image
    wp = -(-max(g.shape[1] for g in imgs) // 64) * 64
    src = np.empty((y - 1, wp), np.uint8)
    for g, r in zip(imgs, rows):
        h, w = g.shape
        src[r : r + h, :w] = g
        src[r : r + h, w:] = 0
    words = np.empty((y - 1, wp // _pixels_per_word(packed)), np.uint64)
    shapes = [g.shape for g in imgs]
    with LOCK:
        ts, n = _run(src.reshape(y - 1, wp // LANES, LANES), words, shapes, closes, rows, opts, d, bool(packed))
        stats = _LabelScratch.out[1 : n + 1].copy()
    cut = np.searchsorted(stats[:, 1], rows + [y])
    dst = words if packed else words.view(np.uint8)
    result = []
    for s, ((h, w), r) in enumerate(zip(shapes, rows)):
        st = stats[cut[s] : cut[s + 1]]
        st[:, 1] -= r
        result.append((PackedMask(dst, r, 0, (h, w)) if packed else dst[r : r + h, :w], ts[s], st))
    return result
