"""From verified regions to text lines with their words, in reading order (the reader's side).

Verification keeps regions found at several scales; a word found at full resolution and its whole
line found at a coarser scale are both text, and both are kept.  A reader wants each piece of
text once: :func:`resolve_lines` turns the nested regions into non-nested lines, :func:`split_words`
cuts a line into words at the wide gaps of its binarised column profile, and
:func:`reading_order` sorts lines top to bottom, then left to right.  The rules and their
thresholds were chosen on the training data (docs/studies/lines-and-words.md).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from . import boxes as _boxes
from .boxes import cyclic_clockwise

__all__ = ["Line", "resolve_lines", "reading_order", "split_words", "rows"]


def _inside_lists(boxes: np.ndarray, inside: float) -> list:
    """:func:`_inside_matrix` as nested lists (a few boxes: compared in Python floats, the same results)."""
    if len(boxes) <= _boxes.SMALL:
        ext = [(x0, y0, x1, y1, (x1 - x0) * (y1 - y0)) for x0, y0, x1, y1 in boxes.tolist()]
        return _boxes._inside_pairs(ext, inside)
    return _inside_matrix(boxes, inside).tolist()


def _inside_matrix(boxes: np.ndarray, inside: float) -> np.ndarray:
    """``m[i, j]``: box ``i`` lies for >= ``inside`` of its area inside the larger box ``j``."""
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    iw = np.clip(np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1]), 0, None)
    return (iw * ih >= inside * area[:, None]) & (area[None, :] > area[:, None]) & (area[:, None] > 0)


def rows(boxes, *, overlap: float = 0.5) -> "list[list[int]]":
    """Indices of ``x0, y0, x1, y1`` boxes grouped into rows: boxes whose vertical overlap is at least
    ``overlap`` of the smaller height are in one row (and so are chains of them); rows in order of
    their first box, indices in input order.

    Examples
    --------
    >>> rows(np.array([[0, 0, 10, 10], [20, 2, 30, 12], [0, 20, 10, 30]], float))
    [[0, 1], [2]]
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    n = len(b)
    if n <= _boxes.SMALL:  # (pair by pair in Python floats: the same results)
        ys = [(y0, y1, y1 - y0) for _, y0, _, y1 in b.tolist()]
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)
                 if min(ys[i][1], ys[j][1]) - max(ys[i][0], ys[j][0]) >= overlap * min(ys[i][2], ys[j][2])]
    else:
        h = b[:, 3] - b[:, 1]
        ov = np.minimum(b[:, None, 3], b[None, :, 3]) - np.maximum(b[:, None, 1], b[None, :, 1])
        link = ov >= overlap * np.minimum(h[:, None], h[None, :])
        pairs = zip(*np.nonzero(np.triu(link, 1)))
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in pairs:
        ri, rj = find(int(i)), find(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    out = {}
    for i in range(n):
        out.setdefault(find(i), []).append(i)
    return list(out.values())


def _union(boxes: np.ndarray) -> np.ndarray:
    return np.concatenate([boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)])


@dataclasses.dataclass(frozen=True)
class Line:
    """One text line of :func:`resolve_lines`.

    Attributes
    ----------
    members : tuple of int
        The regions it is made of: its own region, or the regions whose union it is, or (a band)
        the block it was cut from followed by the regions of its row.
    box : tuple of 4 floats
        ``x0, y0, x1, y1``: the region's box, the union of the members', or (a band) the block's
        columns at the row's height.
    band : bool
        Cut out of a block (its box is no region's box).
    """

    members: tuple
    box: tuple
    band: bool = False


def resolve_lines(boxes, *, inside: float = 0.8, blob_ratio: float = 1.5, cover: float = 0.6,
                  block_cover: float = 0.5, bands: bool = True) -> "list[Line]":
    """Text lines of nested regions ``x0, y0, x1, y1`` (:class:`Line` each); no line lies inside another.

    Each outermost region is resolved with the regions inside it (>= ``inside`` of their area):

    * nothing inside: the region is a line;
    * the outermost regions inside it lie in two or more rows: a block of lines.  When every row
      spans >= ``block_cover`` of its width, each inner region is resolved in turn; else (the rows
      are pieces of lines) with ``bands`` each row becomes a line as wide as the block (a band),
      without, the block is kept as one line;
    * they lie in one row that spans >= ``cover`` of its width while the region is more than
      ``blob_ratio`` times as tall as the row: the region is a plate, frame or blob around a
      line, and the row is the line (one inner region: resolved in turn; several: their union);
    * otherwise the region is the line and what lies inside it are its pieces (dropped).

    Examples
    --------
    >>> def members(lines):
    ...     return [list(line.members) for line in lines]
    >>> line, word = [0, 0, 100, 20], [5, 2, 40, 18]           # a word inside its line: the line
    >>> members(resolve_lines(np.array([line, word], float)))
    [[0]]
    >>> plate = [0, 0, 100, 60]                                 # a plate around the line: the line
    >>> members(resolve_lines(np.array([plate, [5, 20, 95, 36]], float)))
    [[1]]
    >>> block = [0, 0, 100, 50]                                 # two full rows: two lines
    >>> members(resolve_lines(np.array([block, [0, 0, 90, 20], [5, 28, 100, 48]], float)))
    [[1], [2]]
    >>> [line.box for line in resolve_lines(np.array([block, [0, 0, 40, 20], [5, 28, 30, 48]], float))]
    [(0.0, 0.0, 100.0, 20.0), (0.0, 28.0, 100.0, 48.0)]
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    ins = _inside_lists(b, inside)
    lines = []

    def box(v):
        return tuple(float(x) for x in v)

    def maximal(pool):
        return [i for i in pool if not any(ins[i][j] for j in pool)]

    def within(node, pool):
        return [i for i in pool if ins[i][node]]

    def resolve(node, pool):
        kids = maximal(pool)
        if not kids:
            lines.append(Line((node,), box(b[node])))
            return
        width = b[node, 2] - b[node, 0]
        groups = rows(b[kids])
        if len(groups) >= 2:
            spans = [np.ptp(b[[kids[k] for k in g]][:, [0, 2]]) for g in groups]
            if min(spans) >= block_cover * width:
                for k in kids:
                    resolve(k, within(k, pool))
            elif bands:
                for g in groups:
                    row = sorted(kids[k] for k in g)
                    u = _union(b[row])  # (its regions lie >= `inside` in the block: the band is cut to it)
                    y0, y1 = max(u[1], b[node, 1]), min(u[3], b[node, 3])
                    lines.append(Line((node, *row), (float(b[node, 0]), float(y0), float(b[node, 2]), float(y1)),
                                      band=True))
            else:
                lines.append(Line((node,), box(b[node])))
            return
        u = _union(b[kids])
        if b[node, 3] - b[node, 1] > blob_ratio * (u[3] - u[1]) and u[2] - u[0] >= cover * width:
            if len(kids) == 1:
                resolve(kids[0], within(kids[0], pool))
            else:
                lines.append(Line(tuple(sorted(kids)), box(u)))
            return
        lines.append(Line((node,), box(b[node])))

    every = list(range(len(b)))
    roots = maximal(every)
    # (inside is not transitive at 80%: a region inside one that lies inside a root may itself lie
    # outside that root; such a region is resolved as a root too, so that nothing is lost)
    roots += maximal([i for i in every if not any(ins[i][r] for r in roots) and i not in roots])
    for root in roots:
        resolve(root, within(root, every))
    # a region inside two overlapping outer ones is resolved twice: keep each line once, and no
    # line inside another
    lines = list(dict.fromkeys(lines))
    if len(lines) > 1:
        nested = [any(row) for row in _inside_lists(np.array([line.box for line in lines]), inside)]
        lines = [line for line, n in zip(lines, nested) if not n]
    return lines


def reading_order(boxes) -> np.ndarray:
    """Indices of ``x0, y0, x1, y1`` boxes in reading order: rows (:func:`rows`) top to bottom, each
    left to right.

    Examples
    --------
    >>> reading_order(np.array([[50, 0, 90, 10], [0, 30, 40, 40], [0, 1, 40, 11]], float)).tolist()
    [2, 0, 1]
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    if len(b) == 0:
        return np.zeros(0, np.int64)
    groups = rows(b)
    xy = b[:, :2].tolist()
    groups.sort(key=lambda g: (min(xy[i][1] for i in g), min(xy[i][0] for i in g)))
    return np.asarray([i for g in groups for i in sorted(g, key=lambda i: xy[i])], np.int64)


def _frame(corners):
    """Origin, along / across unit vectors and lengths of a rectangle read along its long side, left
    to right (the along vector within 90 degrees of +x), as floats: ``(sx, sy), (ux, uy), (vx, vy),
    length, thick``.  (Python floats: for 2-vectors ~5x faster than NumPy, the same roundings.)"""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners
    e1x, e1y, e2x, e2y = x1 - x0, y1 - y0, x3 - x0, y3 - y0
    l1, l2 = float(np.hypot(e1x, e1y)), float(np.hypot(e2x, e2y))  # (NumPy's hypot: math.hypot rounds otherwise)
    ax, ay = (e1x, e1y) if l1 >= l2 else (e2x, e2y)
    length, thick = max(l1, l2), min(l1, l2)
    if ax < 0 or (ax == 0 and ay > 0):
        ax, ay = -ax, -ay
    ux, uy = (ax / length, ay / length) if length > 0 else (1.0, 0.0)
    vx, vy = -uy, ux
    cx, cy = (((x0 + x1) + x2) + x3) / 4, (((y0 + y1) + y2) + y3) / 4  # (as NumPy's mean of 4 rows)
    return (cx - ux * length / 2 - vx * thick / 2, cy - uy * length / 2 - vy * thick / 2), (ux, uy), (vx, vy), \
        length, thick


def split_words(gray: np.ndarray, corners, *, gap: float = 2.0, min_gap: float = 0.1) -> "list[list]":
    """A text line cut into words: 4 corners per word (clockwise from the top-left one), left to right.

    The line (the rectangle ``corners`` of ``gray``, input pixels) is warped upright at its own
    scale and binarised by Otsu's threshold, the minority class being the ink; its columns with
    ink form runs, and a gap between runs wider than both ``gap`` times the median gap of the line
    and ``min_gap`` times its height separates two words (letters are closer than words, at any
    type size).  A line without ink is one word.

    Examples
    --------
    >>> g = np.full((20, 100), 220, np.uint8)
    >>> for x0 in (5, 12, 19, 50, 57):           # two words: 3 letters, 2 letters
    ...     g[5:15, x0 : x0 + 5] = 20
    >>> [round(w[0][0]) for w in split_words(g, [(0, 0), (100, 0), (100, 20), (0, 20)])]
    [5, 50]
    """
    c = np.asarray(corners, np.float64).reshape(4, 2)
    (sx, sy), (ux, uy), (vx, vy), length, thick = _frame(c.tolist())
    w, h = math.ceil(length), math.ceil(thick)
    if w < 2 or h < 1:
        return [c.tolist()]
    A = np.array([[ux, uy], [vx, vy]])
    M = np.concatenate([A, (-A @ np.array([sx, sy]) + A @ np.array([0.5, 0.5]) - 0.5)[:, None]], axis=1)
    crop = cv2.warpAffine(gray, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    _, high = cv2.threshold(crop, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n_high = cv2.countNonZero(high)
    # columns with ink: the minority class; any 1 in a column of high (its max), or any 0 (its min)
    if n_high < high.size - n_high:
        on = cv2.reduce(high, 0, cv2.REDUCE_MAX)[0].astype(np.int8)
    else:
        on = 1 - cv2.reduce(high, 0, cv2.REDUCE_MIN)[0].astype(np.int8)
    # the columns where ink starts or stops: np.diff(on, prepend=0, append=0)'s nonzeros, a tenth of its cost
    edges = (np.flatnonzero(on[1:] != on[:-1]) + 1).tolist()
    if on[0]:
        edges.insert(0, 0)
    if on[-1]:
        edges.append(len(on))
    if not edges:
        return [c.tolist()]
    starts, ends = edges[0::2], edges[1::2]  # [start, end) of each run of columns with ink
    gaps = [b - a for a, b in zip(ends, starts[1:])]
    cut = math.inf
    if gaps:
        ordered = sorted(gaps)
        m = len(ordered) // 2
        median = ordered[m] if len(ordered) % 2 else (ordered[m - 1] + ordered[m]) / 2  # (as np.median)
        cut = max(min_gap * thick, gap * float(median))
    words, s0 = [], starts[0]
    for k, g in enumerate(gaps):
        if g > cut:
            words.append((s0, ends[k]))
            s0 = starts[k + 1]
    words.append((s0, ends[-1]))
    out = []
    tx, ty = vx * thick, vy * thick
    for s, e in words:
        ax, ay, bx, by = sx + ux * s, sy + uy * s, sx + ux * e, sy + uy * e
        quad = [(ax, ay), (bx, by), (bx + tx, by + ty), (ax + tx, ay + ty)]
        out.append([list(p) for p in cyclic_clockwise(quad)])
    return out
