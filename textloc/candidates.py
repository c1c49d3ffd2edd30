"""Step 1 of the method (paper §III-A, Fig. 6): text candidates and their features.

For every scale of ``Config.scales`` the grey image is resized (area
average), the fused candidate map of Fig. 6 is computed (smoothing S(3,4),
opening and closing with S(1,5), D = |A - B| (eq. 5), closing of D,
threshold), its connected components are labelled, the region rules keep
components with W/H > 1.5 (eq. 8), density area/(W H) > 0.1 (eq. 9) and a
minimum size, and the features of ``Config.features`` (the 9 Haar-DWT
moments of eqs. 10-12, step 2, and the additions of :mod:`textloc.features`)
are computed inside each kept box on the input grey image (the paper's
"original image", whatever scale the box was found at).

Both polarities are found by construction: B - A is the sum of the white
top-hat (light strokes) and the black top-hat (dark strokes) at S(1,5); one
map of both beats either polarity alone and the two maps apart
(docs/studies/candidate-variants.md).  The choices of the candidate stage:
docs/studies/candidates.md.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from tikernels import MAX_SEGMENTS, PackedMask

from ._image import resize_to
from .boxes import cyclic_clockwise
from .config import Config
from .features import extra_features, feature_names, stroke_features

__all__ = ["Candidates", "Level", "extract_candidates", "mser_lines", "pixel_rects", "region_rules",
           "oriented_rules", "oriented_box", "oriented_corners"]

#: Levels smaller than this (either side, in pixels) are skipped.
MIN_LEVEL_SIDE = 8


@dataclasses.dataclass(frozen=True)
class Level:
    """One scale of the search: its size relative to the input, threshold and candidate mask.

    ``mask`` is the level's (h, w) 0 / 255 candidate mask: a uint8 array, or (from the Taichi
    backend) a :class:`tikernels.PackedMask`, one bit per pixel, which slices like an array
    and gives the uint8 array through ``np.asarray``; None when masks are not kept.
    """

    scale_x: float
    scale_y: float
    threshold: int
    mask: "np.ndarray | PackedMask | None"
    connectivity: int = 8


@dataclasses.dataclass(frozen=True)
class Candidates:
    """Candidate regions of one image, all scales together.

    Attributes
    ----------
    boxes : (n, 4) float64
        ``x0, y0, x1, y1`` in input-image pixel coordinates (continuous:
        pixel ``i`` covers ``[i, i + 1)``).
    features : (n, k) float64
        Features of ``Config.features`` (see :mod:`textloc.features`).
    level : (n,) int
        Index into ``levels``: ``Config.scales`` in order, then the scale-1
        pass of ``Config.split_close`` when set, then the MSER lines of
        ``Config.mser_scale`` when set (a level of the input's pixels, no mask).
    stats : (n, 5) int32
        ``x, y, w, h, area`` of the component in its level's pixels.
    levels : tuple of Level
    """

    boxes: np.ndarray
    features: np.ndarray
    level: np.ndarray
    stats: np.ndarray
    levels: tuple

    def __len__(self) -> int:
        return len(self.boxes)


def region_rules(stats: np.ndarray, config: Config, height) -> np.ndarray:
    """Boolean mask of components that pass the region rules.

    ``W / H > min_aspect`` (eq. 8), ``area / (W H) > min_density`` (eq. 9),
    ``H >= min_height``, ``W >= min_width`` and ``H <= max_height_fraction *
    height``, where ``height`` (an int, or one per row of ``stats``) is the
    height of the image the component was found in.

    Examples
    --------
    >>> st = np.array([[0, 0, 30, 10, 200], [0, 0, 10, 10, 100], [0, 0, 30, 10, 20]])
    >>> region_rules(st, Config(), 100).tolist()
    [True, False, False]
    """
    w, h = stats[:, 2], stats[:, 3]  # (integers: each product below is float64, as exact as with floats)
    ok = _size_rules(w, h, config, height)
    ok &= w > config.min_aspect * h
    ok &= stats[:, 4] > config.min_density * w * h
    return ok


def _size_rules(w: np.ndarray, h: np.ndarray, config: Config, height: int) -> np.ndarray:
    """``H >= min_height``, ``W >= min_width`` and ``H <= max_height_fraction * height``."""
    ok = h >= config.min_height
    ok &= w >= config.min_width
    ok &= h <= config.max_height_fraction * height
    return ok


def _component_rect(mask: np.ndarray, x: int, y: int, w: int, h: int):
    """``cv2.minAreaRect`` (in crop coordinates, pixel centres) of the component of ``mask`` whose
    bounding box is ``x, y, w, h``: its outer contour is the one whose bounding rectangle is the
    whole crop (8-connected ``cv2.findContours``; the rectangle of a pixel set is that of its
    outer boundary, so this equals ``minAreaRect`` of all its pixels at a tenth of the cost)."""
    crop = mask[y : y + h, x : x + w]
    if isinstance(crop, PackedMask):  # (the Taichi backend's masks: unpacked to 0 / 1, all OpenCV needs)
        crop = crop.bits()
    contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if len(contours) == 1:  # (the component always has one: a lone contour is its)
        return cv2.minAreaRect(contours[0])
    whole = [c for c in contours if cv2.boundingRect(c) == (0, 0, w, h)]
    return cv2.minAreaRect(whole[0] if whole else np.concatenate(contours))


def oriented_rules(mask: np.ndarray, stats: np.ndarray, kept: np.ndarray, config: Config, height: int) -> np.ndarray:
    """Components not ``kept`` that pass eqs. 8 and 9 on their minimum-area rectangle.

    For each component of ``mask`` (its level's candidate mask, ``stats`` its
    ``x, y, w, h, area`` rows) that is not yet ``kept`` and passes the size
    rules (``min_height``, ``min_width``, ``max_height_fraction`` on the
    axis-aligned box), its minimum-area rectangle (:func:`_component_rect`,
    sides ``L >= S`` in pixels) must have ``L / S >
    min_aspect``, ``area / (L S) > min_density`` and ``S >= min_height``.

    Examples
    --------
    >>> m = np.zeros((50, 60), np.uint8)
    >>> for i in range(30):
    ...     m[5 + i, 5 + i : 17 + i] = 255  # a bar at 45 degrees, 12 pixels wide along the rows
    >>> st = cv2.connectedComponentsWithStats(m)[2][1:]
    >>> st.tolist()
    [[5, 5, 41, 30, 360]]
    >>> region_rules(st, Config(), 50).tolist(), oriented_rules(m, st, np.array([False]), Config(), 50).tolist()
    ([False], [True])
    >>> m[:] = 0; m[10:30, 10:30] = 255  # a square stays out
    >>> st = cv2.connectedComponentsWithStats(m)[2][1:]
    >>> oriented_rules(m, st, np.array([False]), Config(), 50).tolist()
    [False]
    """
    todo = ~kept & _size_rules(stats[:, 2], stats[:, 3], config, height)
    out = np.zeros(len(stats), bool)
    for i in np.flatnonzero(todo).tolist():
        x, y, wi, hi, area = stats[i].tolist()
        _, (rw, rh), _ = _component_rect(mask, x, y, wi, hi)
        long_side, short_side = max(rw, rh) + 1.0, min(rw, rh) + 1.0
        out[i] = (long_side > config.min_aspect * short_side and area > config.min_density * long_side * short_side
                  and short_side >= config.min_height)
    return out


def level_image(gray: np.ndarray, scale: float, cache: dict):
    """The grey image at ``scale`` and its exact scale factors ``(img, sx, sy)``.

    A power-of-two scale is made by repeated exact halving (odd last row /
    column dropped, then a 2x2 area mean): OpenCV's integer-factor path,
    about 30x faster here than an area resize to a non-integer factor.
    ``cache`` maps scales already made for this image to their results.

    Examples
    --------
    >>> img, sx, sy = level_image(np.zeros((7, 9), np.uint8), 0.5, {})
    >>> img.shape, sx, sy
    ((3, 4), 0.5, 0.5)
    """
    if scale in cache:
        return cache[scale]
    H, W = gray.shape
    k = round(-math.log2(scale))
    if scale < 1 and 2.0 ** -k == scale:
        prev, _, _ = level_image(gray, scale * 2, cache)
        h2, w2 = prev.shape[0] // 2, prev.shape[1] // 2
        if h2 >= 1 and w2 >= 1:
            img = cv2.resize(prev[: 2 * h2, : 2 * w2], (w2, h2), interpolation=cv2.INTER_AREA)
        else:
            img = np.zeros((max(h2, 1), max(w2, 1)), np.uint8)
        out = (img, scale, scale)
    else:
        ws, hs = max(1, round(W * scale)), max(1, round(H * scale))
        out = (resize_to(gray, ws, hs), ws / W, hs / H)
    cache[scale] = out
    return out


def _pack_gap(config: Config) -> int:
    """Columns of constant grey between packed levels: wider than the smoothing, the S(1,5) pair and the
    closing of D can reach together."""
    return 2 + config.smooth_size[1] + 2 * config.se_size[1] + 2 * config.close_size[1]


def _group_image(imgs, gap: int):
    """One image holding ``imgs`` side by side, ``gap`` columns of constant grey (the first image's
    mean, rounded down) between them and below the shorter ones."""
    if len(imgs) == 1:
        return imgs[0], [0]
    h = max(g.shape[0] for g in imgs)
    w = sum(g.shape[1] for g in imgs) + gap * (len(imgs) - 1)
    fill = int(cv2.sumElems(imgs[0])[0]) // imgs[0].size  # (an exact float64 sum: 2x faster than cv2.mean)
    out = np.empty((h, w), np.uint8)
    offsets, x = [], 0
    for g in imgs:
        gh, gw = g.shape
        out[:gh, x : x + gw] = g
        out[gh:, x : x + gw] = fill
        out[:, x + gw : x + gw + gap] = fill
        offsets.append(x)
        x += gw + gap
    return out, offsets


def extract_candidates(gray: np.ndarray, config: Config, ops, *, keep_masks: bool = True) -> Candidates:
    """Candidates of a grey image over all scales (see module docstring).

    ``ops`` is a namespace from :func:`textloc._ops.get_ops`.  With
    ``keep_masks`` the candidate masks are kept for :func:`oriented_box`.
    With ``config.pack_levels`` the levels after the first are packed side by
    side into one image (separated by a constant-grey gap wider than every
    structuring element can reach) that gets one candidate map, hence one
    threshold, and one labelling.  The maps and labellings of all passes
    are one call of ``ops.candidate_regions`` (one kernel launch).
    The features of all candidates are computed in one call on ``gray``
    itself (the paper's "original image"), inside each candidate's box
    mapped to ``gray``'s pixels.
    """
    H, W = gray.shape
    cache = {1.0: (gray, 1.0, 1.0)}
    made = [level_image(gray, s, cache) for s in config.scales]
    levels = [None] * len(made)
    usable = [i for i, (g, _, _) in enumerate(made) if i == 0 or min(g.shape) >= MIN_LEVEL_SIDE]
    for i, (g, sx, sy) in enumerate(made):
        if i not in usable:
            levels[i] = Level(sx, sy, -1, None, config.connectivity)
    groups = [[i] for i in usable]
    if config.pack_levels and len(usable) > 2:
        groups = [usable[:1], usable[1:]]
    gap = _pack_gap(config)
    first = config.close_size if config.first_close_size is None else config.first_close_size
    passes = [(group, first if gi == 0 else config.close_size) for gi, group in enumerate(groups)]
    if config.split_close is not None:
        passes.append(([0], config.split_close))  # Config.split_close: scale 1 again, a smaller closing
    packed = [_group_image([made[i][0] for i in group], gap) for group, _ in passes]
    maps = []
    for k in range(0, len(passes), MAX_SEGMENTS):  # (one launch for up to MAX_SEGMENTS passes)
        maps += ops.candidate_regions(
            [img for img, _ in packed[k : k + MAX_SEGMENTS]],
            close_sizes=[close_size for _, close_size in passes[k : k + MAX_SEGMENTS]],
            connectivity=config.connectivity,
            smooth=config.smooth,
            smooth_size=config.smooth_size,
            se_size=config.se_size,
            threshold_mode=config.threshold_mode,
            threshold_factor=config.threshold_factor,
            threshold_value=config.threshold_value,
        )
    levels_h = [g.shape[0] for g, _, _ in made]  # height of each level's image
    scale_xy = [(sx, sy) for _, sx, sy in made]
    parts = []  # per pass: (its stats with x in level pixels, the level index of each row)
    masks = {}  # level index -> its candidate mask (for Config.oriented_rules)
    for pi, ((group, _), (_, offsets), (mask, t, st)) in enumerate(zip(passes, packed, maps)):
        extra = pi >= len(groups)
        ids = []
        for li, ox in zip(group, offsets):
            g, sx, sy = made[li]
            hs, ws = g.shape
            view = mask[:hs, ox : ox + ws]
            level = Level(sx, sy, int(t), view if keep_masks else None, config.connectivity)
            if extra:
                levels.append(level)
                levels_h.append(hs)
                scale_xy.append((sx, sy))
                li = len(levels) - 1
            else:
                levels[li] = level
            masks[li] = view
            ids.append(li)
        if len(group) == 1:
            parts.append((st, np.full(len(st), ids[0], np.int64)))
            continue
        # packed levels: a component belongs to the level whose columns hold it (stable order: level
        # by level, raster order within each, as if each level had been labelled alone)
        ox = np.asarray(offsets)
        k = np.searchsorted(ox, st[:, 0], side="right") - 1
        ws = np.array([made[li][0].shape[1] for li in group])
        hs = np.array([made[li][0].shape[0] for li in group])
        inside = (st[:, 0] + st[:, 2] <= ox[k] + ws[k]) & (st[:, 1] + st[:, 3] <= hs[k])
        order = np.flatnonzero(inside)
        order = order[np.argsort(k[order], kind="stable")]
        sl = st[order]  # (a copy)
        sl[:, 0] -= ox[k[order]]
        parts.append((sl, np.asarray(ids, np.int64)[k[order]]))
    if config.mser_scale is not None:  # Config.mser_scale: MSER lines, in a level of the input's pixels
        img = level_image(gray, config.mser_scale, cache)[0]
        st = mser_lines(img, config.mser_scale)
        levels.append(Level(1.0, 1.0, -1, None, config.connectivity))
        levels_h.append(H)
        scale_xy.append((1.0, 1.0))
        parts.append((st, np.full(len(st), len(levels) - 1, np.int64)))
    stats_all = np.concatenate([p[0] for p in parts])
    lev = np.concatenate([p[1] for p in parts])
    heights = np.asarray(levels_h, np.int64)[lev]
    keep = region_rules(stats_all, config, heights)
    if config.oriented_rules:
        for li, view in masks.items():
            rows = np.flatnonzero(lev == li)
            keep[rows] |= oriented_rules(view, stats_all[rows], keep[rows], config, levels_h[li])
    if not keep.any():
        return Candidates(np.zeros((0, 4)), np.zeros((0, len(feature_names(config.features)))),
                          np.zeros(0, np.int64), np.zeros((0, 5), np.int32), tuple(levels))
    stats_all, lev, heights = stats_all[keep], lev[keep], heights[keep]
    boxes = stats_all[:, :4].astype(np.float64)
    boxes[:, 2:] += boxes[:, :2]
    sxy = np.asarray(scale_xy, np.float64)[lev]
    boxes /= np.concatenate([sxy, sxy], axis=1)
    rects = pixel_rects(boxes, W, H)
    if config.features != "paper":
        moments = ops.dwt_moments(gray, rects, magnitudes=True)
        features = np.empty((len(moments), len(feature_names(config.features))))
        features[:, :9] = moments[:, :9]
        extra_features(moments, stats_all, heights, out=features[:, 9:21])
        if config.features == "stroke":
            stroke_features(ops.stroke_stats(gray, rects), rects[:, 3], out=features[:, 21:])
    else:
        features = ops.dwt_moments(gray, rects)
    return Candidates(boxes, features, lev, stats_all, tuple(levels))


#: MSER parameters of :func:`mser_lines` (``cv2.MSER_create``): the stability step and the area range
#: of a region (the smallest in pixels of the input, the largest a share of the level's image).
MSER_DELTA = 5
MSER_MIN_AREA = 20
MSER_MAX_AREA = 0.1


def mser_lines(img: np.ndarray, scale: float) -> np.ndarray:
    """Text lines from MSER character candidates of ``img`` (the input at ``scale``), as ``x, y, w, h,
    area`` rows (int32) in pixels of the input (``Config.mser_scale``).

    The maximally stable extremal regions of ``img`` (``cv2.MSER_create``: both polarities of a grey
    image, delta :data:`MSER_DELTA`, areas from :data:`MSER_MIN_AREA` input pixels to
    :data:`MSER_MAX_AREA` of the image) whose boxes are character-shaped (at least 5 input pixels
    tall, at most half the image, width 0.1 to 3 times the height), each box once, are grouped into
    lines by :func:`textloc.boxes.group_lines` (vertical overlap >= half the smaller height, heights
    within 1.5x, gap <= the taller height); a line of two or more regions is a row: the union of
    their boxes mapped to the input, its area the count of their distinct pixels (at most its box's).
    The region rules then apply to the rows as to components (:func:`region_rules`).  Measured in
    docs/studies/candidate-misses.md (what it recovers) and docs/studies/mser-candidates.md.

    Examples
    --------
    >>> img = np.full((60, 120), 200, np.uint8)
    >>> for x in (10, 30, 50, 70):
    ...     img[20:40, x : x + 12] = 30  # four dark "characters" in a row
    >>> mser_lines(img, 1.0)[:, :4].tolist()
    [[10, 20, 72, 20]]
    """
    from .boxes import group_lines

    h, w = img.shape
    f = float(scale)
    mser = cv2.MSER_create(MSER_DELTA, max(4, round(MSER_MIN_AREA * f * f)), max(5, int(MSER_MAX_AREA * h * w)))
    regions, bb = mser.detectRegions(img)
    if len(bb) < 2:
        return np.zeros((0, 5), np.int32)
    bb = np.asarray(bb, np.int64).reshape(-1, 4)
    bw, bh = bb[:, 2], bb[:, 3]
    ok = (bh >= 5 * f) & (2 * bh <= h) & (bw <= 3 * bh) & (10 * bw >= bh)
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return np.zeros((0, 5), np.int32)
    _, first = np.unique(bb[idx], axis=0, return_index=True)
    idx = idx[np.sort(first)]  # (each box once, in MSER's order)
    xyxy = np.c_[bb[idx, :2], bb[idx, :2] + bb[idx, 2:]].astype(np.float64)
    rows = []
    for grp in group_lines(xyxy, gap=1.0, max_height_ratio=1.5):
        if len(grp) < 2:
            continue
        x0, y0 = xyxy[grp, :2].min(axis=0)
        x1, y1 = xyxy[grp, 2:].max(axis=0)
        pts = np.concatenate([regions[i] for i in idx[grp].tolist()])
        canvas = np.zeros((int(y1 - y0), int(x1 - x0)), np.uint8)
        canvas[pts[:, 1] - int(y0), pts[:, 0] - int(x0)] = 1
        n_px = int(np.count_nonzero(canvas))
        X0, Y0 = math.floor(x0 / f), math.floor(y0 / f)
        X1, Y1 = math.ceil(x1 / f), math.ceil(y1 / f)
        rows.append((X0, Y0, X1 - X0, Y1 - Y0, min(round(n_px / (f * f)), (X1 - X0) * (Y1 - Y0))))
    return np.array(rows, np.int32).reshape(-1, 5)


def pixel_rects(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Integer ``x, y, w, h`` (int32) covering continuous boxes ``x0, y0, x1, y1``, clipped to the image.

    Examples
    --------
    >>> pixel_rects(np.array([[0.5, 1.0, 4.2, 3.0]]), 4, 4).tolist()
    [[0, 1, 4, 2]]
    """
    lo = np.floor(boxes[:, :2] + 1e-9)
    np.maximum(lo, 0.0, out=lo)  # (np.clip's value; minimum / maximum with arrays cost less here)
    np.minimum(lo, np.array([width - 1.0, height - 1.0]), out=lo)
    hi = np.ceil(boxes[:, 2:] - 1e-9)
    np.maximum(hi, lo + 1.0, out=hi)
    np.minimum(hi, np.array([float(width), float(height)]), out=hi)
    out = np.empty((len(boxes), 4), np.int32)
    out[:, :2] = lo
    out[:, 2:] = hi - lo
    return out


def oriented_corners(cands: Candidates, i: int) -> list:
    """:func:`oriented_box` as a list of 4 ``(x, y)`` float pairs."""
    level = cands.levels[cands.level[i]]
    if level.mask is None:
        x0, y0, x1, y1 = cands.boxes[i].tolist()
        return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    x, y, w, h, _ = cands.stats[i].tolist()
    (cx, cy), (rw, rh), angle = _component_rect(level.mask, x, y, w, h)
    corners = cv2.boxPoints(((cx + x + 0.5, cy + y + 0.5), (rw + 1.0, rh + 1.0), angle)).tolist()
    sx, sy = level.scale_x, level.scale_y
    return cyclic_clockwise([(px / sx, py / sy) for px, py in corners])


def oriented_box(cands: Candidates, i: int) -> np.ndarray:
    """Minimum-area rectangle of candidate ``i``'s pixels, as 4 corners in input pixels.

    Corners are in continuous coordinates (a pixel is a unit square),
    clockwise from the top-left one: a (4, 2) float64 array.  The component
    is found again in the crop of its level's mask to its box
    (:func:`_component_rect`).  Without a mask the axis-aligned box is
    returned.
    """
    return np.array(oriented_corners(cands, i), np.float64)
