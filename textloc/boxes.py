"""Box and rectangle geometry shared by detection, tracking and evaluation.

Two box conventions meet here, each named where it is used: ``(x, y, w, h)``
rows (the output regions, ground truth, :func:`iou_matrix`) and ``(x0, y0,
x1, y1)`` rows (candidates inside the localizer, :func:`nms`,
:func:`group_lines`).  Rectangles are 4 corners clockwise on screen from the
top-left one, in continuous coordinates (a pixel is a unit square).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["as_xywh", "overlaps", "safe_div", "iou_matrix", "nesting_mask", "nms", "group_lines", "pad_quad", "pad_corners",
           "clockwise_corners", "cyclic_clockwise", "enclosing_rect"]


# --------------------------------------------------------------------------- (x, y, w, h) boxes
def as_xywh(a, name) -> np.ndarray:
    """``a`` as a float64 (n, 4) array of ``x, y, w, h`` rows; a clear error naming ``name`` otherwise."""
    try:
        b = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an (n, 4) array of x, y, w, h, got {type(a).__name__}") from None
    if b.size == 0:
        b = b.reshape(0, 4)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"{name} must have shape (n, 4) as x, y, w, h, got shape {b.shape}")
    if not np.isfinite(b).all() or (b[:, 2:] < 0).any():
        raise ValueError(f"{name} must be finite with w >= 0 and h >= 0")
    return b


def overlaps(a, b):
    """Intersection areas (n, m) of ``x, y, w, h`` boxes ``a`` and ``b``, and the areas of each."""
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.minimum(ax2[:, None], bx2[None]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(ay2[:, None], by2[None]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    return inter, a[:, 2] * a[:, 3], b[:, 2] * b[:, 3]


def safe_div(num, den):
    """``num / den`` element-wise (broadcast), 0 where ``den`` is not positive."""
    out = np.zeros(np.broadcast_shapes(num.shape, den.shape))
    np.divide(num, den, out=out, where=np.broadcast_to(den > 0, out.shape))
    return out


def iou_matrix(a, b) -> np.ndarray:
    """Intersection over union of every box in ``a`` with every box in ``b``.

    Boxes are ``(x, y, w, h)``; a pair whose union is empty has IoU 0.

    Examples
    --------
    >>> iou_matrix([[0, 0, 10, 10]], [[0, 0, 10, 5], [20, 0, 5, 5]]).tolist()
    [[0.5, 0.0]]
    """
    a, b = as_xywh(a, "a"), as_xywh(b, "b")
    inter, aa, ab = overlaps(a, b)
    return safe_div(inter, aa[:, None] + ab[None] - inter)


def nesting_mask(boxes, *, inside: float = 0.8) -> np.ndarray:
    """True for each ``x, y, w, h`` box that lies for >= ``inside`` of its area inside a larger box.

    Examples
    --------
    >>> nesting_mask([[0, 0, 100, 20], [10, 2, 30, 16], [90, 0, 20, 20], [200, 0, 5, 5]]).tolist()
    [False, True, False, False]
    """
    b = as_xywh(boxes, "boxes")
    if len(b) <= SMALL:
        return np.array(_nested_rows(b.tolist(), inside), bool)
    inter, area, _ = overlaps(b, b)
    nested = (inter >= inside * area[:, None]) & (area[None, :] > area[:, None]) & (area[:, None] > 0)
    return nested.any(axis=1)


#: Up to this many boxes, :func:`nesting_mask`, :func:`nms` and :mod:`textloc.layout` compare them
#: pair by pair in Python floats: the same operations on the same doubles as their arrays, so the same
#: results, and for the 2-6 boxes of most photos a few microseconds instead of NumPy's 30-45 per call
#: (8 boxes: the same; docs/studies/python-overhead.md).
SMALL = 6


def _nested_rows(rows, inside: float = 0.8) -> list:
    """:func:`nesting_mask` of a few valid ``x, y, w, h`` rows (Python numbers), as a list."""
    ext = [(x, y, x + w, y + h, w * h) for x, y, w, h in rows]
    return [any(row) for row in _inside_pairs(ext, inside)]


def _intersections(rows) -> list:
    """Intersection areas ``m[i][j]`` of a few ``x0, y0, x1, y1, ...`` rows (Python numbers), computed as
    the arrays compute them (``clip(min(x1) - max(x0), 0) * clip(min(y1) - max(y0), 0)``)."""
    return [[max(min(r[2], q[2]) - max(r[0], q[0]), 0.0) * max(min(r[3], q[3]) - max(r[1], q[1]), 0.0) for q in rows]
            for r in rows]


def _inside_pairs(ext, inside):
    """``m[i][j]``: box ``i`` lies for >= ``inside`` of its area inside the larger box ``j``, for a few
    boxes given as ``(x0, y0, x1, y1, area)`` tuples (lists of bools)."""
    return [[t >= inside * r[4] and q[4] > r[4] and r[4] > 0 for t, q in zip(row, ext)]
            for row, r in zip(_intersections(ext), ext)]


# --------------------------------------------------------------------------- (x0, y0, x1, y1) boxes
def nms(boxes: np.ndarray, scores: np.ndarray, iou: float, *, inside: float = 0.8,
        contain: str = "larger") -> np.ndarray:
    """Indices kept (best score first) after removing duplicates found at several scales.

    1. Greedy non-maximum suppression: a box whose IoU with a better-scoring
       kept box is >= ``iou`` is dropped.
    2. Containment (``contain="larger"``): a kept box lying for >= ``inside``
       of its area inside a larger kept box is dropped (a word found alone at
       a fine scale and within its whole line at a coarser one: the line is
       kept).  ``contain="score"``: dropped only when that larger box scores
       higher; ``"off"``: no containment rule.

    Examples
    --------
    >>> b = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 60, 30], [30, 21, 40, 29]], float)
    >>> nms(b, np.array([0.9, 0.8, 0.6, 0.7]), 0.5).tolist()
    [0, 2]
    """
    if len(boxes) < 2:
        return np.arange(len(boxes), dtype=np.int64)
    order = np.argsort(-scores, kind="stable")
    small = len(boxes) <= SMALL  # (the same operations on Python floats)
    if small:
        b = boxes.tolist()
        area = [(x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in b]
        inter = _intersections(b)
        overlap = [[t >= iou * (a + a2 - t) for t, a2 in zip(row, area)] for row, a in zip(inter, area)]
    else:
        area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        iw = np.clip(np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0]),
                     0, None)
        ih = np.clip(np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1]),
                     0, None)
        inter = iw * ih
        overlap = (inter >= iou * (area[:, None] + area[None, :] - inter)).tolist()
    keep = []
    for i in order.tolist():
        if not any(overlap[i][k] for k in keep):
            keep.append(i)
    if contain == "off":
        return np.asarray(keep, np.int64).reshape(-1)
    # contained[i][k]: box i lies for >= `inside` of its area in the larger box k
    if small:
        contained = [[t >= inside * a and a2 > a for t, a2 in zip(row, area)] for row, a in zip(inter, area)]
    else:
        contained = ((inter >= inside * area[:, None]) & (area[None, :] > area[:, None])).tolist()
    if contain == "score":
        final = [i for i in keep if not any(contained[i][k] for k in keep if scores[k] > scores[i])]
    else:
        final = [i for i in keep if not any(contained[i][k] for k in keep if k != i)]
    return np.asarray(final, np.int64).reshape(-1)


def group_lines(boxes: np.ndarray, *, gap: float = 1.0, min_overlap: float = 0.5,
                max_height_ratio: float = 2.0) -> "list[np.ndarray]":
    """Group boxes ``x0, y0, x1, y1`` into text lines; a list of index arrays (input order within each).

    Two boxes are linked when their vertical overlap is at least
    ``min_overlap`` of the lower one's height, their heights differ by at
    most ``max_height_ratio`` and the horizontal gap between them is at most
    ``gap`` times the taller one's height; a line is a connected set of links.

    Examples
    --------
    >>> b = np.array([[0, 0, 20, 10], [25, 1, 45, 11], [0, 30, 20, 40], [200, 0, 220, 10]], float)
    >>> [g.tolist() for g in group_lines(b)]
    [[0, 1], [2], [3]]
    """
    n = len(boxes)
    h = boxes[:, 3] - boxes[:, 1]
    ov = np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1])
    hmin = np.minimum(h[:, None], h[None, :])
    hmax = np.maximum(h[:, None], h[None, :])
    dx = np.maximum(boxes[:, None, 0], boxes[None, :, 0]) - np.minimum(boxes[:, None, 2], boxes[None, :, 2])
    link = (ov >= min_overlap * hmin) & (hmax <= max_height_ratio * hmin) & (dx <= gap * hmax)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(link, 1))):
        ri, rj = find(int(i)), find(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = [find(i) for i in range(n)]
    order = {}
    for i, r in enumerate(roots):
        order.setdefault(r, []).append(i)
    return [np.asarray(v, np.int64) for v in order.values()]


# --------------------------------------------------------------------------- rectangles (4 corners)
def clockwise_corners(corners) -> np.ndarray:
    """4 corners of a rectangle (any order) as a (4, 2) float64 array, clockwise on screen from
    the top-left one (the first with the smallest ``x + y``).

    Examples
    --------
    >>> clockwise_corners([(0, 2), (3, 0), (0, 0), (3, 2)]).tolist()
    [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]]
    """
    pts = [(float(px), float(py)) for px, py in corners]
    cx = sum(p[0] for p in pts) / 4.0
    cy = sum(p[1] for p in pts) / 4.0
    pts.sort(key=lambda p: math.atan2(p[1] - cy, p[0] - cx))  # stable, as np.argsort(kind="stable")
    start = min(range(4), key=lambda k: pts[k][0] + pts[k][1])
    return np.array(pts[start:] + pts[:start], np.float64)


def cyclic_clockwise(pts: list) -> list:
    """:func:`clockwise_corners` of a rectangle's 4 corners given in order around it (as
    ``cv2.boxPoints`` gives them), as a list of 4 ``(x, y)`` float pairs, without sorting:
    reversed if counter-clockwise on screen, then rotated to start at the one with the smallest
    ``x + y`` (a tie goes to the general rule).

    Examples
    --------
    >>> cyclic_clockwise([(0.0, 2.0), (3.0, 2.0), (3.0, 0.0), (0.0, 0.0)])
    [(0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (0.0, 2.0)]
    """
    (x0, y0), (x1, y1), (x2, y2), _ = pts
    cross = (x1 - x0) * (y2 - y1) - (y1 - y0) * (x2 - x1)  # > 0: clockwise on screen (y down)
    if cross < 0:
        pts = pts[::-1]
    s = [px + py for px, py in pts]
    m = min(s)
    if cross == 0 or s.count(m) != 1:
        return [tuple(p) for p in clockwise_corners(pts).tolist()]
    k = s.index(m)
    return pts[k:] + pts[:k]


def enclosing_rect(points: np.ndarray) -> np.ndarray:
    """Minimum-area rectangle of ``points`` (n, 2) as 4 corners clockwise from the top-left one.

    Examples
    --------
    >>> (enclosing_rect(np.array([[0, 0], [4, 0], [4, 2], [0, 2]])).round(6) + 0.0).tolist()
    [[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]]
    """
    return clockwise_corners(cv2.boxPoints(cv2.minAreaRect(points.astype(np.float32))).tolist())


def pad_quad(corners: np.ndarray, along: float, across: float, width: float, height: float) -> np.ndarray:
    """A rectangle's 4 corners (clockwise from the top-left one) grown by ``along`` times its short
    side at both ends of its long axis and by ``across`` times it on both sides of the long axis,
    then clipped to ``[0, width] x [0, height]`` (``Config.box_pad``).

    Examples
    --------
    >>> q = np.array([[10.0, 10.0], [50.0, 10.0], [50.0, 20.0], [10.0, 20.0]])
    >>> pad_quad(q, 0.25, 0.1, 100, 100).tolist()
    [[7.5, 9.0], [52.5, 9.0], [52.5, 21.0], [7.5, 21.0]]
    >>> pad_quad(q, 0.25, 0.1, 51, 100)[1].tolist()
    [51.0, 9.0]
    """
    return np.array(pad_corners(np.asarray(corners, np.float64).tolist(), along, across, width, height), np.float64)


def pad_corners(corners: list, along: float, across: float, width: float, height: float) -> list:
    """:func:`pad_quad` on 4 ``(x, y)`` pairs of Python floats, as a list of 4 pairs (no NumPy: the
    localizer pads a handful of rectangles per image)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners
    e1x, e1y, e2x, e2y = x1 - x0, y1 - y0, x3 - x0, y3 - y0
    l1, l2 = math.hypot(e1x, e1y), math.hypot(e2x, e2y)
    short = min(l1, l2)
    if short <= 0:
        return [(x0, y0), (x1, y1), (x2, y2), (x3, y3)]
    a1, a2 = ((along, across) if l1 >= l2 else (across, along))
    dux, duy = a1 * short * (e1x / l1), a1 * short * (e1y / l1)
    dvx, dvy = a2 * short * (e2x / l2), a2 * short * (e2y / l2)
    pts = ((x0 - dux - dvx, y0 - duy - dvy), (x1 + dux - dvx, y1 + duy - dvy),
           (x2 + dux + dvx, y2 + duy + dvy), (x3 - dux + dvx, y3 - duy + dvy))
    return [(min(max(px, 0.0), width), min(max(py, 0.0), height)) for px, py in pts]
