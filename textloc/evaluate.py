"""Scoring text detections against ground truth: two protocols, one pass.

**IoU protocol (the paper's criteria).**  Recall (eq. 13) = correctly
detected text regions / all text regions; False Alarm Rate (eq. 14) = false
detections / all detections (= 1 - precision); Speed (eq. 15) = images per
second.  Rules, in this order, per image:

1. *Don't care.*  A detection whose area lies more than ``ignore_overlap``
   (0.5) inside one don't-care box (intersection / detection area, ICDAR
   2015's rule), or that would match a don't-care box (IoU >=
   ``iou_threshold``), is ignored: neither a hit nor a false alarm, and not
   counted among the detections.  Don't-care boxes are never matched or
   missed.  This is decided before matching, as the ICDAR scripts do.
2. *One-to-one matching.*  A detection and a box may match when their IoU
   >= ``iou_threshold`` (0.5).  We take a **maximum** one-to-one matching
   (Kuhn's augmenting paths, detections visited in descending score order,
   each trying boxes in descending IoU order), so the number of hits is the
   largest any one-to-one assignment achieves; greedy-by-IoU can find fewer.
   Matched boxes are hits; unmatched counted detections are false alarms.

**DetEval (ICDAR 2013, Wolf & Jolion 2006)** on the axis-aligned boxes, as the
official RRC script does it: area recall ``r = |G∩D|/|G|``, area precision
``p = |G∩D|/|D|``, ``tr = 0.8``, ``tp = 0.4``.  A detection with ``p > tp``
against a don't-care box is ignored.  Then, in the script's order (box index,
then detection index): one-to-one matches (the pair is the only one meeting
both thresholds in its row and column, each is the other's only overlap, and
the centre distance ``2 d / (diag_G + diag_D) < 1``; credit 1); one-to-many
(split: the unmatched detections with ``p >= tp`` cover ``>= tr`` of the box
and it overlaps ``>= 2`` detections; recall credit 0.8 to the box, precision
credit 0.8 to *each* detection; a single detection gets 1); many-to-one
(merge: the unmatched boxes with ``r >= tr`` have summed ``p >= tp`` and the
detection overlaps ``>= 2`` boxes; credit ``merge_credit`` = 1 to each box
and to the detection, the script's ``MTYPE_OM_M``).  Recall = recall credit /
care boxes; precision = precision credit / counted detections.

**One deliberate change**: for a split the script *sums* the pieces' area
recalls, so two duplicated half-boxes "cover" 100 %.  ``split_rule='union'``
(default) uses the area of the union of the pieces inside the box instead;
``split_rule='sum'`` reproduces the script.

**Empty cases** (0/0): recall = 1 when there is no care box (nothing to
find), precision = 1 when no detection counts (nothing false), FAR = 0 then,
F = 2PR/(P+R) and 0 when P + R = 0.  So no boxes and no detections score
P = R = F = 1; boxes but no detections P = 1, R = 0, F = 0.  (The script's
dataset totals say P = 0 without detections; F is the same whenever there is
a box.)  Totals pool counts and credits over all images (not a mean of
per-image rates), as the script does.

The duplicate rate is the fraction of detections whose IoU with an earlier
detection (list order) of the same image is ``>= duplicate_iou`` (0.8).  The
nesting rate is the fraction of detections that lie for ``>= nesting_inside``
(0.8) of their area inside a larger detection of the same image: a word
reported beside its own line, a line beside the plate around it.  Both
protocols forgive nesting (IoU matching lets one of the nested boxes match,
DetEval credits the pieces of a split), a reader does not: it reads the same
text twice.  The merge rate is the fraction of detections that DetEval credits
as a merge (one detection over two or more boxes: at line level, a block of
lines given as one line, which a line recognizer cannot read).

**Levels.**  A record's regions may carry word boxes (``"words"``, the
``textloc detect`` contract): :meth:`ImageDetections.at_level` gives its
lines (the regions) or its words (each region's words; a region without
words counts as one word), to be scored against line-level ground truth
(MSRA-TD500) or word-level ground truth (AU-MSTR, ICDAR 2013):
:func:`level_for`.

Boxes are ``(x, y, w, h)`` in continuous pixel coordinates (area ``w*h``);
for integer boxes this equals the script's inclusive ``+1`` pixel areas
(see :mod:`textloc.datasets`).  Detections are matched to ground-truth
samples by image file name.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .boxes import as_xywh as _as_boxes, iou_matrix, nesting_mask, overlaps as _overlaps, safe_div as _safe_div

__all__ = [
    "DetEvalMatch", "DetEvalTotals", "EvalConfig", "EvaluationResult", "ImageDetections",
    "ImageResult", "IoUMatch", "IoUTotals", "PRCurve", "PRPoint", "deteval", "duplicate_mask",
    "evaluate", "iou_matrix", "level_for", "LEVELS", "load_detections_jsonl", "match_iou", "match_rotated_iou",
    "nesting_mask", "polygon_overlaps", "pr_curve",
    "save_detections_jsonl",
]

_SPLIT_RULES = ("union", "sum")
_MISSING = ("error", "empty", "skip")
#: Levels a detection can be scored at: its regions (text lines) or their words.
LEVELS = ("line", "word")
#: The level of each dataset format's ground truth (``textloc.datasets.FORMATS``).
_FORMAT_LEVEL = {"msra-td500": "line", "au-mstr": "word", "icdar2013": "word"}


def level_for(format) -> str:
    """The level of a ground-truth format: ``"line"`` for MSRA-TD500, ``"word"`` for AU-MSTR and ICDAR 2013.

    >>> level_for("msra-td500"), level_for("icdar2013")
    ('line', 'word')
    """
    if format not in _FORMAT_LEVEL:
        raise ValueError(f"unsupported format, got {format!r} (accepted: {', '.join(map(repr, _FORMAT_LEVEL))})")
    return _FORMAT_LEVEL[format]


# --------------------------------------------------------------------------- helpers
def _ratio(num, den, empty):
    return float(num) / float(den) if den else float(empty)


def _f(p, r):
    return 0.0 if p + r == 0 else 2.0 * p * r / (p + r)


def _as_mask(a, n, name) -> np.ndarray:
    if a is None:
        return np.zeros(n, bool)
    m = np.asarray(a)
    if m.shape != (n,) or (m.size and m.dtype != np.bool_ and not np.isin(m, (0, 1)).all()):
        raise ValueError(f"{name} must be {n} booleans, got shape {m.shape}")
    return m.astype(bool)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def duplicate_mask(boxes, *, iou_threshold: float = 0.8) -> np.ndarray:
    """True for each box whose IoU with an earlier box is ``>= iou_threshold``.

    Examples
    --------
    >>> duplicate_mask([[0, 0, 10, 10], [1, 0, 10, 10], [50, 0, 5, 5]]).tolist()
    [False, True, False]
    """
    iou = iou_matrix(boxes, boxes)
    return np.triu(iou >= iou_threshold, k=1).any(axis=0)


def _order(scores, m):
    if scores is None:
        return np.arange(m)
    return np.argsort(-np.asarray(scores, np.float64), kind="stable")


# --------------------------------------------------------------------------- IoU protocol
@dataclass(frozen=True, eq=False)
class IoUMatch:
    """One image under the IoU protocol (see the module docstring)."""

    pairs: tuple  # ((gt index, det index), ...)
    gt_matched: np.ndarray  # (n,) bool, False for don't-care boxes
    det_matched: np.ndarray  # (m,) bool
    det_ignored: np.ndarray  # (m,) bool: mostly inside a don't-care box
    n_gt: int  # care boxes
    n_det: int  # counted detections (not ignored)

    @property
    def hits(self) -> int:
        return len(self.pairs)

    @property
    def misses(self) -> int:
        return self.n_gt - self.hits

    @property
    def false_alarms(self) -> int:
        return self.n_det - self.hits

    @property
    def precision(self) -> float:
        return _ratio(self.hits, self.n_det, 1.0)

    @property
    def recall(self) -> float:
        return _ratio(self.hits, self.n_gt, 1.0)

    @property
    def f(self) -> float:
        return _f(self.precision, self.recall)

    def to_dict(self) -> dict:
        return {"hits": self.hits, "misses": self.misses, "false_alarms": self.false_alarms,
                "n_gt": self.n_gt, "n_det": self.n_det, "precision": self.precision,
                "recall": self.recall, "f": self.f, "pairs": [list(p) for p in self.pairs],
                "det_ignored": [int(i) for i in np.flatnonzero(self.det_ignored)]}


def _iou_core(gt, det, dc, order, iou_threshold, ignore_overlap, overlaps=None):
    """Maximum matching built incrementally; gain[j] = 1 if det j grew it.

    ``overlaps``: ``(inter, area_gt, area_det)`` if not those of the boxes (polygons).
    """
    n, m = len(gt), len(det)
    inter, ag, ad = _overlaps(gt, det) if overlaps is None else overlaps
    iou = _safe_div(inter, ag[:, None] + ad[None] - inter)
    ignored = ((_safe_div(inter[dc], ad[None]) > ignore_overlap) | (iou[dc] >= iou_threshold)).any(axis=0)
    ok = (iou >= iou_threshold) & ~dc[:, None] & ~ignored[None]
    adj = [sorted(np.flatnonzero(ok[:, j]), key=lambda g: -iou[g, j]) for j in range(m)]
    match_gt, match_det = np.full(n, -1), np.full(m, -1)
    gain = np.zeros(m, np.int64)
    for start in order:
        if not adj[start]:
            continue
        reached_from, seen = {}, set()
        stack = [(start, iter(adj[start]))]
        while stack:  # depth-first search for an augmenting path
            d, it = stack[-1]
            for g in it:
                if g in seen:
                    continue
                seen.add(g)
                reached_from[g] = d
                if match_gt[g] < 0:  # free box: flip the path back to start
                    while True:
                        d0 = reached_from[g]
                        prev = match_det[d0]
                        match_gt[g], match_det[d0] = d0, g
                        if d0 == start:
                            break
                        g = prev
                    gain[start] = 1
                    stack = []
                else:
                    stack.append((match_gt[g], iter(adj[match_gt[g]])))
                break
            else:
                stack.pop()
    pairs = tuple((int(g), int(match_gt[g])) for g in range(n) if match_gt[g] >= 0)
    res = IoUMatch(pairs=pairs, gt_matched=_frozen(match_gt >= 0), det_matched=_frozen(match_det >= 0),
                   det_ignored=_frozen(ignored), n_gt=int(np.count_nonzero(~dc)),
                   n_det=int(np.count_nonzero(~ignored)))
    return res, gain


def match_iou(gt, det, *, dont_care=None, scores=None, iou_threshold: float = 0.5,
              ignore_overlap: float = 0.5) -> IoUMatch:
    """One-to-one IoU matching of one image (the paper's eqs. 13-14).

    Parameters
    ----------
    gt, det : (n, 4), (m, 4) array
        Ground-truth boxes and detections, ``x, y, w, h``.
    dont_care : (n,) bool, optional
        Don't-care boxes.
    scores : (m,) array, optional
        Detection scores: the visiting order (descending); ties and None keep
        the list order.  The number of hits does not depend on it.
    iou_threshold : float
        A pair may match when IoU >= this.
    ignore_overlap : float
        A detection more than this fraction inside a don't-care box (or matching
        one at ``iou_threshold``) is ignored.

    Examples
    --------
    >>> r = match_iou([[0, 0, 10, 10], [20, 0, 10, 10]], [[0, 0, 10, 6], [50, 0, 5, 5]])
    >>> r.hits, r.misses, r.false_alarms, r.recall, r.precision
    (1, 1, 1, 0.5, 0.5)
    """
    gt, det = _as_boxes(gt, "gt"), _as_boxes(det, "det")
    dc = _as_mask(dont_care, len(gt), "dont_care")
    return _iou_core(gt, det, dc, _order(scores, len(det)), iou_threshold, ignore_overlap)[0]


def _polygon_area(q):
    x, y = q[..., 0], q[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y, axis=-1))


def polygon_overlaps(a, b):
    """``(intersection (n, m), area_a (n,), area_b (m,))`` of convex quadrilaterals ``(n|m, 4, 2)``.

    Intersections by ``cv2.intersectConvexConvex`` (pairs whose bounding boxes
    are disjoint are skipped).

    Examples
    --------
    >>> sq = [[[0, 0], [2, 0], [2, 2], [0, 2]]]
    >>> diamond = [[[1, 0], [2, 1], [1, 2], [0, 1]]]
    >>> inter, aa, ab = polygon_overlaps(sq, diamond)
    >>> float(inter[0, 0]), float(aa[0]), float(ab[0])
    (2.0, 4.0, 2.0)
    """
    import cv2

    a = np.asarray(a, np.float64).reshape(-1, 4, 2)
    b = np.asarray(b, np.float64).reshape(-1, 4, 2)
    inter = np.zeros((len(a), len(b)))
    lo_a, hi_a, lo_b, hi_b = a.min(1), a.max(1), b.min(1), b.max(1)
    touch = ((lo_a[:, None] < hi_b[None]) & (lo_b[None] < hi_a[:, None])).all(-1)
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    for i, j in zip(*np.nonzero(touch)):
        area, _ = cv2.intersectConvexConvex(fa[i], fb[j], handleNested=True)
        inter[i, j] = max(float(area), 0.0)
    return inter, _polygon_area(a), _polygon_area(b)


def match_rotated_iou(gt_quads, det_quads, *, dont_care=None, scores=None, iou_threshold: float = 0.5,
                      ignore_overlap: float = 0.5) -> IoUMatch:
    """:func:`match_iou` on oriented quadrilaterals (rotated-rectangle IoU).

    Examples
    --------
    >>> diamond = [[[10, 0], [20, 10], [10, 20], [0, 10]]]
    >>> match_rotated_iou(diamond, diamond).hits
    1
    >>> match_rotated_iou(diamond, [[[0, 0], [20, 0], [20, 20], [0, 20]]]).hits  # IoU 200/400
    1
    >>> match_rotated_iou(diamond, [[[0, 0], [20, 0], [20, 20], [0, 20]]], iou_threshold=0.51).hits
    0
    """
    g = np.asarray(gt_quads, np.float64).reshape(-1, 4, 2)
    d = np.asarray(det_quads, np.float64).reshape(-1, 4, 2)
    dc = _as_mask(dont_care, len(g), "dont_care")
    return _iou_core(g, d, dc, _order(scores, len(d)), iou_threshold, ignore_overlap,
                     overlaps=polygon_overlaps(g, d))[0]


def _det_quads(d) -> np.ndarray:
    if d.polygons is not None:
        return d.polygons
    x, y, w, h = (d.boxes[:, k] for k in range(4))
    return np.stack([np.stack([x, y], -1), np.stack([x + w, y], -1), np.stack([x + w, y + h], -1),
                     np.stack([x, y + h], -1)], 1)


# --------------------------------------------------------------------------- DetEval
@dataclass(frozen=True, eq=False)
class DetEvalMatch:
    """One image under ICDAR 2013 DetEval (see the module docstring)."""

    matches: tuple  # ((kind, (gt indices), (det indices)), ...)
    gt_credit: np.ndarray  # (n,) recall credit of each box (0 for don't care)
    det_credit: np.ndarray  # (m,) precision credit of each detection
    det_ignored: np.ndarray  # (m,) bool
    n_gt: int
    n_det: int

    @property
    def recall_credit(self) -> float:
        return float(self.gt_credit.sum())

    @property
    def precision_credit(self) -> float:
        return float(self.det_credit.sum())

    @property
    def recall(self) -> float:
        return _ratio(self.recall_credit, self.n_gt, 1.0)

    @property
    def precision(self) -> float:
        return _ratio(self.precision_credit, self.n_det, 1.0)

    @property
    def f(self) -> float:
        return _f(self.precision, self.recall)

    def to_dict(self) -> dict:
        return {"recall_credit": self.recall_credit, "precision_credit": self.precision_credit,
                "n_gt": self.n_gt, "n_det": self.n_det, "precision": self.precision,
                "recall": self.recall, "f": self.f,
                "matches": [{"kind": k, "gt": list(g), "det": list(d)} for k, g, d in self.matches],
                "det_ignored": [int(i) for i in np.flatnonzero(self.det_ignored)]}


def _union_cover(g, boxes):
    """Area of (union of boxes) ∩ g, exactly, by coordinate compression."""
    x0 = np.clip(boxes[:, 0], g[0], g[0] + g[2])
    x1 = np.clip(boxes[:, 0] + boxes[:, 2], g[0], g[0] + g[2])
    y0 = np.clip(boxes[:, 1], g[1], g[1] + g[3])
    y1 = np.clip(boxes[:, 1] + boxes[:, 3], g[1], g[1] + g[3])
    xs, ys = np.unique(np.r_[x0, x1]), np.unique(np.r_[y0, y1])
    if len(xs) < 2 or len(ys) < 2:
        return 0.0
    cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
    inside = ((x0[:, None, None] <= cx) & (cx < x1[:, None, None])
              & (y0[:, None, None] <= cy[:, None]) & (cy[:, None] < y1[:, None, None])).any(axis=0)
    return float((np.diff(ys)[:, None] * np.diff(xs)[None] * inside).sum())


class _DetEvalPre:
    """Per-image matrices, computed once and sliced per score threshold."""

    def __init__(self, gt, det, dc):
        self.gt, self.det, self.dc = gt, det, dc
        inter, ag, ad = _overlaps(gt, det)
        self.ag = ag
        self.touched = (inter > 0).any(axis=0)  # detections overlapping some box
        self.det_overlap = _overlaps(det, det)[0] > 0  # for the union rule's shortcut
        self.R = _safe_div(inter, ag[:, None])
        self.P = _safe_div(inter, ad[None])
        cg = gt[:, :2] + gt[:, 2:] / 2
        cd = det[:, :2] + det[:, 2:] / 2
        dist = np.hypot(cg[:, None, 0] - cd[None, :, 0], cg[:, None, 1] - cd[None, :, 1])
        diag = np.hypot(gt[:, 2], gt[:, 3])[:, None] + np.hypot(det[:, 2], det[:, 3])[None]
        self.norm_dist = np.where(diag > 0, 2 * dist / np.where(diag > 0, diag, 1), np.inf)


def _deteval_core(pre, cols, cfg) -> DetEvalMatch:
    gt, dc = pre.gt, pre.dc
    det = pre.det[cols]
    R, P, nd = pre.R[:, cols], pre.P[:, cols], pre.norm_dist[:, cols]
    overlap = pre.det_overlap[np.ix_(cols, cols)]
    n, m = R.shape
    tr, tp = cfg.area_recall, cfg.area_precision
    care = ~dc
    ign = (P[dc] > tp).any(axis=0)
    ok = (R >= tr) & (P >= tp)
    touch = R > 0
    ov_gt = (touch & ~ign[None]).sum(axis=1)  # counted detections overlapping each box
    ov_det = (touch & care[:, None]).sum(axis=0)  # care boxes overlapping each detection
    gt_credit, det_credit = np.zeros(n), np.zeros(m)
    gt_done, det_done = np.zeros(n, bool), np.zeros(m, bool)
    matches = []
    # one-to-one: unique in row and column (counting all boxes/detections as
    # the script does), single overlap both ways, centres close
    oo = (ok & (ok.sum(axis=1) == 1)[:, None] & (ok.sum(axis=0) == 1)[None]
          & (ov_gt == 1)[:, None] & (ov_det == 1)[None] & care[:, None] & ~ign[None]
          & (nd < cfg.center_threshold))
    for g, d in zip(*np.nonzero(oo)):
        gt_credit[g] = det_credit[d] = 1.0
        gt_done[g] = det_done[d] = True
        matches.append(("one-to-one", (int(g),), (int(d),)))
    # one-to-many (split), in box order
    for g in np.flatnonzero(care & (ov_gt >= 2) & ~gt_done):
        sel = ~det_done & ~ign & (P[g] >= tp)
        if not sel.any():
            continue
        cover = float(R[g, sel].sum())
        if cfg.split_rule == "union" and np.triu(overlap[np.ix_(sel, sel)], k=1).any():
            # pieces overlap each other: the sum over-counts, measure the union
            cover = _union_cover(gt[g], det[sel]) / pre.ag[g] if pre.ag[g] > 0 else 0.0
        if round(cover, 4) >= tr:
            k = int(sel.sum())
            gt_credit[g] = 1.0 if k == 1 else cfg.split_credit
            det_credit[sel] = 1.0 if k == 1 else cfg.split_credit
            gt_done[g], det_done[sel] = True, True
            idx = tuple(int(i) for i in np.flatnonzero(sel))
            matches.append(("one-to-one" if k == 1 else "one-to-many", (int(g),), idx))
    # many-to-one (merge), in detection order
    for d in np.flatnonzero(~ign & (ov_det >= 2) & ~det_done):
        sel = ~gt_done & care & (R[:, d] >= tr)
        if sel.any() and round(float(P[sel, d].sum()), 4) >= tp:
            k = int(sel.sum())
            gt_credit[sel] = 1.0 if k == 1 else cfg.merge_credit
            det_credit[d] = 1.0 if k == 1 else cfg.merge_credit
            gt_done[sel], det_done[d] = True, True
            idx = tuple(int(i) for i in np.flatnonzero(sel))
            matches.append(("one-to-one" if k == 1 else "many-to-one", idx, (int(d),)))
    return DetEvalMatch(matches=tuple(matches), gt_credit=_frozen(gt_credit), det_credit=_frozen(det_credit),
                        det_ignored=_frozen(ign), n_gt=int(care.sum()), n_det=int((~ign).sum()))


def deteval(gt, det, *, dont_care=None, area_recall: float = 0.8, area_precision: float = 0.4,
            center_threshold: float = 1.0, split_credit: float = 0.8, merge_credit: float = 1.0,
            split_rule: str = "union") -> DetEvalMatch:
    """ICDAR 2013 DetEval of one image (see the module docstring).

    Examples
    --------
    >>> gt = [[0, 0, 100, 20]]
    >>> halves = [[0, 0, 50, 20], [50, 0, 50, 20]]
    >>> r = deteval(gt, halves)
    >>> r.matches, r.recall, r.precision
    ((('one-to-many', (0,), (0, 1)),), 0.8, 0.8)
    >>> twice = [[0, 0, 50, 20], [0, 0, 50, 20]]  # the same half twice
    >>> deteval(gt, twice).recall, deteval(gt, twice, split_rule="sum").recall
    (0.0, 0.8)
    """
    cfg = EvalConfig(area_recall=area_recall, area_precision=area_precision,
                     center_threshold=center_threshold, split_credit=split_credit,
                     merge_credit=merge_credit, split_rule=split_rule)
    gt, det = _as_boxes(gt, "gt"), _as_boxes(det, "det")
    pre = _DetEvalPre(gt, det, _as_mask(dont_care, len(gt), "dont_care"))
    return _deteval_core(pre, np.ones(len(det), bool), cfg)


# --------------------------------------------------------------------------- config, detections
@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """Evaluation parameters; defaults are the protocols' values.

    Examples
    --------
    >>> EvalConfig(split_rule="sum").split_rule
    'sum'
    >>> EvalConfig(split_rule="max")
    Traceback (most recent call last):
    ...
    ValueError: split_rule must be one of ('union', 'sum'), got 'max'
    """

    iou_threshold: float = 0.5
    ignore_overlap: float = 0.5
    area_recall: float = 0.8
    area_precision: float = 0.4
    center_threshold: float = 1.0
    split_credit: float = 0.8
    merge_credit: float = 1.0
    split_rule: str = "union"
    duplicate_iou: float = 0.8
    nesting_inside: float = 0.8

    def __post_init__(self):
        if self.split_rule not in _SPLIT_RULES:
            raise ValueError(f"split_rule must be one of {_SPLIT_RULES}, got {self.split_rule!r}")
        for k, v in asdict(self).items():
            if k == "split_rule":
                continue
            number = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if k == "center_threshold":
                if not (number and v > 0):
                    raise ValueError(f"center_threshold must be a number > 0, got {v!r}")
            elif k == "iou_threshold":
                if not (number and 0 < v <= 1):
                    raise ValueError(f"iou_threshold must be a number in (0, 1], got {v!r}")
            elif not (number and 0 <= v <= 1):
                raise ValueError(f"{k} must be a number in [0, 1], got {v!r}")

    def to_dict(self) -> dict:
        return {k: (v if isinstance(v, str) else float(v)) for k, v in asdict(self).items()}


def _basename(image: str) -> str:
    return re.split(r"[\\/]", str(image))[-1]


@dataclass(frozen=True, eq=False, kw_only=True)
class ImageDetections:
    """A detector's output for one image (one JSON Lines record).

    Examples
    --------
    ``words``, when given, holds per region an (k, 4) array of its word boxes ``x, y, w, h``
    (:meth:`at_level`).

    Examples
    --------
    >>> d = ImageDetections(image="a/img_1.png", boxes=[[1, 2, 30, 10]], scores=[0.9], ms=12.5)
    >>> d.name, d.to_dict()["regions"][0]["w"]
    ('img_1.png', 30.0)
    >>> w = ImageDetections(image="b.png", boxes=[[0, 0, 50, 10]], words=[[[0, 0, 20, 10], [25, 0, 25, 10]]])
    >>> w.at_level("word").boxes.tolist()
    [[0.0, 0.0, 20.0, 10.0], [25.0, 0.0, 25.0, 10.0]]
    """

    image: str
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    scores: np.ndarray | None = None  # default: all 1.0
    polygons: np.ndarray | None = None  # (m, 4, 2) or None
    width: int | None = None
    height: int | None = None
    ms: float | None = None
    error: str | None = None
    words: tuple | None = None  # per region, (k, 4) word boxes x, y, w, h

    def __post_init__(self):
        boxes = _as_boxes(self.boxes, "boxes").copy()  # copies: the record is immutable
        m = len(boxes)
        scores = np.ones(m) if self.scores is None else np.array(self.scores, np.float64).reshape(-1)
        if scores.shape != (m,) or not np.isfinite(scores).all():
            raise ValueError(f"scores must be {m} finite numbers to match boxes, got shape {scores.shape}")
        polys = self.polygons
        if polys is not None:
            polys = np.array(polys, np.float64)
            if polys.size == 0:
                polys = polys.reshape(0, 4, 2)
            if polys.shape != (m, 4, 2):
                raise ValueError(f"polygons must have shape ({m}, 4, 2), got shape {polys.shape}")
            polys.setflags(write=False)
        for a in (boxes, scores):
            a.setflags(write=False)
        if self.words is not None:
            if len(self.words) != m:
                raise ValueError(f"words must hold one list of word boxes per region ({m}), got {len(self.words)}")
            words = tuple(_as_boxes(w, f"words[{k}]").copy() for k, w in enumerate(self.words))
            for w in words:
                w.setflags(write=False)
            object.__setattr__(self, "words", words)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "polygons", polys)
        object.__setattr__(self, "image", str(self.image))

    @property
    def name(self) -> str:
        """File name of the image (how records are matched to samples)."""
        return _basename(self.image)

    def __len__(self) -> int:
        return len(self.boxes)

    def above(self, threshold: float | None) -> ImageDetections:
        """The detections with ``score >= threshold`` (all when None), order kept."""
        if threshold is None:
            return self
        keep = self.scores >= threshold
        return ImageDetections(image=self.image, boxes=self.boxes[keep], scores=self.scores[keep],
                               polygons=None if self.polygons is None else self.polygons[keep],
                               width=self.width, height=self.height, ms=self.ms, error=self.error,
                               words=None if self.words is None else [w for w, k in zip(self.words, keep) if k])

    def at_level(self, level: str) -> ImageDetections:
        """The record at ``level``: ``"line"``, its regions (words dropped); ``"word"``, each region's
        words (a region without words is one word), with the region's score, in region order."""
        if level not in LEVELS:
            raise ValueError(f"unsupported level, got {level!r} (accepted: {', '.join(map(repr, LEVELS))})")
        if self.words is None:
            return self
        if level == "line":
            return ImageDetections(image=self.image, boxes=self.boxes, scores=self.scores, polygons=self.polygons,
                                   width=self.width, height=self.height, ms=self.ms, error=self.error)
        boxes, scores = [], []
        for b, s, w in zip(self.boxes, self.scores, self.words):
            w = w if len(w) else b[None]
            boxes.append(w)
            scores.append(np.full(len(w), s))
        return ImageDetections(image=self.image, boxes=np.concatenate(boxes) if boxes else np.zeros((0, 4)),
                               scores=np.concatenate(scores) if scores else None, width=self.width,
                               height=self.height, ms=self.ms, error=self.error)

    def to_dict(self) -> dict:
        """The JSON Lines record."""
        if self.error is not None:
            return {"image": self.image, "error": self.error}
        out = {"image": self.image, "width": self.width, "height": self.height, "ms": self.ms}
        regions = []
        for k, (b, s) in enumerate(zip(self.boxes.tolist(), self.scores.tolist())):
            r = dict(zip("xywh", b), score=s)
            if self.polygons is not None:
                r["polygon"] = self.polygons[k].tolist()
            if self.words is not None:
                r["words"] = [dict(zip("xywh", wb)) for wb in self.words[k].tolist()]
            regions.append(r)
        out["regions"] = regions
        return out


def _num(v, where, what):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: {what} must be a finite number, got {v!r}")
    return float(v)


def load_detections_jsonl(path: str | Path) -> list[ImageDetections]:
    """Read a detector's output: JSON Lines, one object per image.

    Each line is ``{"image": str, "width": W, "height": H, "ms": float,
    "regions": [{"x", "y", "w", "h", "score", "polygon": [[x, y] x 4],
    "words": [{"x", "y", "w", "h"}]}]}`` or ``{"image": str, "error": str}``.
    ``score`` defaults to 1, ``polygon``, ``words``, ``width``, ``height`` and
    ``ms`` are optional (other keys, such as ``text``, are ignored); blank
    lines are skipped.  Errors name the file, line and field.
    """
    path = Path(path)
    out = []
    with open(path, encoding="utf-8-sig") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            where = f"{path}, line {lineno}"
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{where}: not valid JSON ({exc.msg})") from None
            if not isinstance(rec, dict) or not isinstance(rec.get("image"), str):
                raise ValueError(f"{where}: expected an object with a string 'image', got {line.strip()[:80]!r}")
            if rec.get("error") is not None:
                out.append(ImageDetections(image=rec["image"], error=str(rec["error"])))
                continue
            regions = rec.get("regions")
            if not isinstance(regions, list):
                raise ValueError(f"{where}: expected 'regions' to be a list (or an 'error'), got {regions!r:.80}")
            boxes, scores, polys, words = [], [], [], []
            for k, r in enumerate(regions):
                rw = f"{where}, region {k}"
                if not isinstance(r, dict):
                    raise ValueError(f"{rw}: expected an object with x, y, w, h, got {r!r:.80}")
                b = [_num(r.get(c), rw, c) for c in "xywh"]
                if b[2] < 0 or b[3] < 0:
                    raise ValueError(f"{rw}: w and h must be >= 0, got w={b[2]}, h={b[3]}")
                boxes.append(b)
                scores.append(_num(r.get("score", 1.0), rw, "score"))
                p = r.get("polygon")
                if p is not None:
                    pa = np.asarray(p, dtype=object)
                    if pa.shape != (4, 2):
                        raise ValueError(f"{rw}: polygon must be 4 [x, y] pairs, got {p!r:.80}")
                    p = [[_num(v, rw, "polygon") for v in xy] for xy in p]
                polys.append(p)
                ws = r.get("words")
                if ws is not None:
                    if not isinstance(ws, list) or not all(isinstance(w, dict) for w in ws):
                        raise ValueError(f"{rw}: words must be a list of objects with x, y, w, h, got {ws!r:.80}")
                    ws = [[_num(w.get(c), f"{rw}, word {j}", c) for c in "xywh"] for j, w in enumerate(ws)]
                    if any(w[2] < 0 or w[3] < 0 for w in ws):
                        raise ValueError(f"{rw}: word w and h must be >= 0")
                words.append(ws)
            have = [p is not None for p in polys]
            if any(have) and not all(have):
                raise ValueError(f"{where}: either every region has a polygon or none does")
            have_words = [w is not None for w in words]
            if any(have_words) and not all(have_words):
                raise ValueError(f"{where}: either every region has words or none does")
            ms = rec.get("ms")
            for key in ("width", "height"):
                v = rec.get(key)
                if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                    raise ValueError(f"{where}: {key} must be a positive integer, got {v!r}")
            out.append(ImageDetections(
                image=rec["image"], boxes=np.array(boxes, float).reshape(-1, 4), scores=scores,
                polygons=np.array(polys, float).reshape(-1, 4, 2) if polys and all(have) else None,
                width=rec.get("width"), height=rec.get("height"),
                ms=None if ms is None else _num(ms, where, "ms"),
                words=[np.array(w, float).reshape(-1, 4) for w in words] if words and all(have_words) else None))
    return out


def save_detections_jsonl(path: str | Path, detections) -> None:
    """Write records in the format :func:`load_detections_jsonl` reads."""
    with open(path, "w", encoding="utf-8") as fh:
        for d in detections:
            fh.write(json.dumps(d.to_dict()) + "\n")


# --------------------------------------------------------------------------- dataset level
@dataclass(frozen=True, eq=False)
class ImageResult:
    """Both protocols on one image.

    Detection indices in ``iou`` and ``deteval`` refer to the image's
    detections with ``score >= score_threshold``, in their original order
    (``ImageDetections.above(threshold)``).
    """

    image: str
    n_dont_care: int
    n_det: int  # all detections kept (score >= threshold), ignored ones included
    iou: IoUMatch
    deteval: DetEvalMatch
    duplicates: int
    ms: float | None
    error: str | None
    rotated: IoUMatch | None = None  # IoU matching of the oriented polygons
    nested: int = 0  # detections >= nesting_inside inside a larger one

    @property
    def merged(self) -> int:
        """Detections DetEval credited as a merge (one detection over several boxes)."""
        return sum(len(d) for kind, _, d in self.deteval.matches if kind == "many-to-one")

    def to_dict(self) -> dict:
        return {"image": self.image, "n_dont_care": self.n_dont_care, "n_det": self.n_det,
                "iou": self.iou.to_dict(), "deteval": self.deteval.to_dict(),
                "rotated": None if self.rotated is None else self.rotated.to_dict(),
                "duplicates": self.duplicates, "nested": self.nested, "merged": self.merged, "ms": self.ms,
                "error": self.error}


class _PooledPRF:
    """F and ``to_dict`` of a protocol's pooled totals, from their ``precision`` and ``recall``."""

    @property
    def f(self) -> float:
        return _f(self.precision, self.recall)

    def to_dict(self) -> dict:
        return {**asdict(self), "precision": self.precision, "recall": self.recall, "f": self.f}


@dataclass(frozen=True)
class IoUTotals(_PooledPRF):
    """IoU protocol pooled over images."""

    hits: int
    misses: int
    false_alarms: int
    n_gt: int
    n_det: int
    n_ignored: int

    @property
    def precision(self) -> float:
        return _ratio(self.hits, self.n_det, 1.0)

    @property
    def recall(self) -> float:
        return _ratio(self.hits, self.n_gt, 1.0)


@dataclass(frozen=True)
class DetEvalTotals(_PooledPRF):
    """DetEval pooled over images."""

    recall_credit: float
    precision_credit: float
    n_gt: int
    n_det: int
    n_ignored: int

    @property
    def precision(self) -> float:
        return _ratio(self.precision_credit, self.n_det, 1.0)

    @property
    def recall(self) -> float:
        return _ratio(self.recall_credit, self.n_gt, 1.0)


@dataclass(frozen=True, eq=False)
class EvaluationResult:
    """Totals over a dataset, plus the per-image results."""

    iou: IoUTotals
    deteval: DetEvalTotals
    n_images: int
    n_dont_care: int
    n_det: int
    n_duplicates: int
    n_errors: int
    ms: tuple  # per timed image, in image order
    score_threshold: float | None
    config: EvalConfig
    images: tuple = ()
    rotated: "IoUTotals | None" = None  # the IoU protocol on oriented polygons
    n_nested: int = 0

    @property
    def recall(self) -> float:
        """Paper eq. 13: correctly detected text regions / all text regions."""
        return self.iou.recall

    @property
    def false_alarm_rate(self) -> float:
        """Paper eq. 14: false detections / all (counted) detections."""
        return _ratio(self.iou.false_alarms, self.iou.n_det, 0.0)

    @property
    def images_per_second(self) -> float | None:
        """Paper eq. 15: timed images / their total time (None if untimed)."""
        total = sum(self.ms)
        return len(self.ms) / (total / 1000.0) if total > 0 else None

    @property
    def ms_median(self) -> float | None:
        return float(np.median(self.ms)) if self.ms else None

    @property
    def ms_p95(self) -> float | None:
        return float(np.percentile(self.ms, 95)) if self.ms else None

    @property
    def duplicate_rate(self) -> float:
        return _ratio(self.n_duplicates, self.n_det, 0.0)

    @property
    def nesting_rate(self) -> float:
        """Share of detections lying >= ``config.nesting_inside`` inside a larger one of their image."""
        return _ratio(self.n_nested, self.n_det, 0.0)

    @property
    def n_merged(self) -> int:
        return sum(r.merged for r in self.images)

    @property
    def merge_rate(self) -> float:
        """Share of DetEval's counted detections credited as a merge (one detection over several boxes)."""
        return _ratio(self.n_merged, self.deteval.n_det, 0.0)

    def to_dict(self, *, images: bool = False) -> dict:
        out = {"iou": self.iou.to_dict(), "deteval": self.deteval.to_dict(),
               "rotated": None if self.rotated is None else self.rotated.to_dict(),
               "paper": {"recall": self.recall, "false_alarm_rate": self.false_alarm_rate,
                         "images_per_second": self.images_per_second},
               "ms_median": self.ms_median, "ms_p95": self.ms_p95, "n_timed": len(self.ms),
               "n_images": self.n_images, "n_dont_care": self.n_dont_care, "n_det": self.n_det,
               "n_duplicates": self.n_duplicates, "duplicate_rate": self.duplicate_rate,
               "n_nested": self.n_nested, "nesting_rate": self.nesting_rate,
               "n_merged": self.n_merged, "merge_rate": self.merge_rate,
               "n_errors": self.n_errors, "score_threshold": self.score_threshold,
               "config": self.config.to_dict()}
        if images:
            out["images"] = [r.to_dict() for r in self.images]
        return out


def _pair(samples, detections, missing):
    if missing not in _MISSING:
        raise ValueError(f"missing must be one of {_MISSING}, got {missing!r}")
    by_name = {}
    for d in detections:
        if not isinstance(d, ImageDetections):
            raise TypeError(f"detections must be ImageDetections records, got {type(d).__name__}")
        if d.name in by_name:
            raise ValueError(f"detections hold image name {d.name!r} twice; names must be unique")
        by_name[d.name] = d
    pairs, absent, names = [], [], set()
    for s in samples:
        if s.name in names:
            raise ValueError(f"samples hold image name {s.name!r} twice; names must be unique")
        names.add(s.name)
        d = by_name.get(s.name)
        if d is None:
            absent.append(s.name)
            if missing == "skip":
                continue
            d = ImageDetections(image=s.name)
        pairs.append((s, d))
    if absent and missing == "error":
        raise ValueError(f"no detections for {len(absent)} of {len(names)} images, e.g. {absent[:3]}; "
                         "pass missing='empty' to score them as images without detections "
                         "or missing='skip' to leave them out")
    return pairs


def evaluate(samples, detections, *, config: EvalConfig | None = None,
             score_threshold: float | None = None, missing: str = "error",
             rotated: bool = False, level: str | None = None) -> EvaluationResult:
    """Score detections against ground truth with both protocols.

    Parameters
    ----------
    samples : sequence of textloc.datasets.Sample
        Ground truth; image names must be unique.
    detections : iterable of ImageDetections
        Matched to samples by image file name; records for other images are
        ignored.  An ``error`` record counts as an image without detections.
    config : EvalConfig, optional
    score_threshold : float, optional
        Keep detections with ``score >= score_threshold``.
    missing : {'error', 'empty', 'skip'}
        What to do with samples that have no record.
    rotated : bool
        Also run the IoU protocol on the oriented shapes (ground-truth quads,
        detection polygons; a detection without one counts as its box):
        ``result.rotated``.
    level : {None, "line", "word", "auto"}
        Score each record :meth:`~ImageDetections.at_level` this level;
        ``"auto"``: the level of each sample's ground truth (:func:`level_for`
        of its format; a sample without one is scored at ``"line"``);
        ``None``: the records as they are.

    Examples
    --------
    >>> from textloc.datasets import Sample
    >>> gt = [Sample(image="a.png", boxes=[[0, 0, 10, 10], [20, 0, 10, 10]])]
    >>> det = [ImageDetections(image="a.png", boxes=[[0, 0, 10, 10]], ms=50.0)]
    >>> r = evaluate(gt, det)
    >>> r.recall, r.false_alarm_rate, r.deteval.recall, r.images_per_second
    (0.5, 0.0, 0.5, 20.0)
    """
    cfg = EvalConfig() if config is None else config
    if level is not None and level != "auto" and level not in LEVELS:
        raise ValueError(f"unsupported level, got {level!r} (accepted: None, 'auto', 'line', 'word')")
    results = []
    for s, d in _pair(samples, detections, missing):
        d = d.above(score_threshold)
        if level is not None:
            d = d.at_level(level if level != "auto" else level_for(s.format) if s.format else "line")
        gt, dc = s.boxes, s.dont_care
        order = _order(d.scores, len(d))
        iou, _ = _iou_core(gt, d.boxes, dc, order, cfg.iou_threshold,
                           cfg.ignore_overlap)
        de = _deteval_core(_DetEvalPre(gt, d.boxes, dc), np.ones(len(d), bool), cfg)
        dup = int(duplicate_mask(d.boxes, iou_threshold=cfg.duplicate_iou).sum())
        nested = int(nesting_mask(d.boxes, inside=cfg.nesting_inside).sum())
        rot = None
        if rotated:
            dq = _det_quads(d)
            rot, _ = _iou_core(s.quads, dq, dc, order, cfg.iou_threshold, cfg.ignore_overlap,
                               overlaps=polygon_overlaps(s.quads, dq))
        results.append(ImageResult(image=s.name, n_dont_care=int(dc.sum()), n_det=len(d), iou=iou,
                                   deteval=de, duplicates=dup, nested=nested,
                                   ms=None if d.error is not None else d.ms, error=d.error, rotated=rot))
    return _totals(results, cfg, score_threshold)


def _iou_totals(results, attr) -> IoUTotals:
    ms = [getattr(r, attr) for r in results]
    return IoUTotals(hits=sum(m.hits for m in ms), misses=sum(m.misses for m in ms),
                     false_alarms=sum(m.false_alarms for m in ms), n_gt=sum(m.n_gt for m in ms),
                     n_det=sum(m.n_det for m in ms), n_ignored=sum(r.n_det - m.n_det for r, m in zip(results, ms)))


def _totals(results, cfg, score_threshold):
    iou = _iou_totals(results, "iou")
    de = DetEvalTotals(recall_credit=float(sum(r.deteval.recall_credit for r in results)),
                       precision_credit=float(sum(r.deteval.precision_credit for r in results)),
                       n_gt=sum(r.deteval.n_gt for r in results),
                       n_det=sum(r.deteval.n_det for r in results),
                       n_ignored=sum(r.n_det - r.deteval.n_det for r in results))
    rot = _iou_totals(results, "rotated") if results and all(r.rotated is not None for r in results) else None
    return EvaluationResult(
        rotated=rot, iou=iou, deteval=de, n_images=len(results), n_dont_care=sum(r.n_dont_care for r in results),
        n_det=sum(r.n_det for r in results), n_duplicates=sum(r.duplicates for r in results),
        n_nested=sum(r.nested for r in results), n_errors=sum(r.error is not None for r in results),
        ms=tuple(float(r.ms) for r in results if r.ms is not None),
        score_threshold=None if score_threshold is None else float(score_threshold),
        config=cfg, images=tuple(results))


# --------------------------------------------------------------------------- PR curve
@dataclass(frozen=True)
class PRPoint:
    """Both protocols at one score threshold (detections with score >= it)."""

    threshold: float
    n_det: int
    iou_precision: float
    iou_recall: float
    deteval_precision: float
    deteval_recall: float

    @property
    def iou_f(self) -> float:
        return _f(self.iou_precision, self.iou_recall)

    @property
    def deteval_f(self) -> float:
        return _f(self.deteval_precision, self.deteval_recall)

    def to_dict(self) -> dict:
        return {**asdict(self), "iou_f": self.iou_f, "deteval_f": self.deteval_f}


@dataclass(frozen=True)
class PRCurve:
    """Precision and recall of both protocols over score thresholds (descending)."""

    points: tuple

    def as_tuples(self, protocol: str = "iou") -> list[tuple[float, float, float]]:
        """``[(threshold, precision, recall), ...]`` for 'iou' or 'deteval'."""
        if protocol not in ("iou", "deteval"):
            raise ValueError(f"protocol must be 'iou' or 'deteval', got {protocol!r}")
        return [(p.threshold, getattr(p, f"{protocol}_precision"), getattr(p, f"{protocol}_recall"))
                for p in self.points]

    def to_dict(self) -> dict:
        return {"points": [p.to_dict() for p in self.points]}


def pr_curve(samples, detections, *, config: EvalConfig | None = None, thresholds=None,
             missing: str = "error") -> PRCurve:
    """Precision-recall of both protocols as the score threshold falls.

    Each point equals ``evaluate(..., score_threshold=t)`` at its threshold
    (tested).  Cost: the IoU matching is built once per image, adding
    detections in descending score order (a maximum matching grows by at most
    one augmenting path per detection); DetEval runs once per distinct score
    of each image on matrices computed once, and images only contribute
    changes at their own scores.

    Parameters
    ----------
    thresholds : sequence of float, optional
        Default: every distinct detection score.

    Examples
    --------
    >>> from textloc.datasets import Sample
    >>> gt = [Sample(image="a.png", boxes=[[0, 0, 10, 10]])]
    >>> det = [ImageDetections(image="a.png", boxes=[[0, 0, 10, 10], [50, 0, 9, 9]], scores=[0.9, 0.3])]
    >>> pr_curve(gt, det).as_tuples("iou")
    [(0.9, 1.0, 1.0), (0.3, 0.5, 1.0)]
    """
    cfg = EvalConfig() if config is None else config
    pairs = _pair(samples, detections, missing)
    all_scores = np.concatenate([d.scores for _, d in pairs] + [np.zeros(0)])
    if thresholds is None:
        ts = np.unique(all_scores)[::-1]
    else:
        ts = np.asarray(thresholds, np.float64).reshape(-1)
        if not np.isfinite(ts).all():
            raise ValueError(f"thresholds must be finite numbers, got {thresholds!r}")
        ts = np.sort(ts)[::-1]
    n_gt = 0
    ev_s, ev = [], []  # event score; (hits, n_det_iou, recall_credit, precision_credit, n_det_de, n_det)
    for s, d in pairs:
        gt, dc, scores = s.boxes, s.dont_care, d.scores
        m = len(d)
        n_gt += int((~dc).sum())
        if m == 0:
            continue
        order = _order(scores, m)
        res, gain = _iou_core(gt, d.boxes, dc, order, cfg.iou_threshold, cfg.ignore_overlap)
        ev_s.append(scores)
        ev.append(np.stack([gain, ~res.det_ignored, np.zeros(m), np.zeros(m), np.zeros(m),
                            np.ones(m)], axis=1).astype(float))
        # DetEval at each distinct score of this image that some threshold selects
        pre = _DetEvalPre(gt, d.boxes, dc)
        levels = np.unique(scores)[::-1]
        levels = levels[[bool(((ts <= u) & (ts > nxt)).any()) for u, nxt in
                         zip(levels, np.r_[levels[1:], -np.inf])]]
        prev, prev_cols = np.zeros(3), np.zeros(m, bool)
        # detections that overlap no box cannot change any match when tr, tp > 0
        inert = cfg.area_recall > 0 and cfg.area_precision > 0
        for u in levels:
            cols = scores >= u
            new = cols & ~prev_cols
            if inert and not pre.touched[new].any():
                cur = prev + [0, 0, new.sum()]
            else:
                r = _deteval_core(pre, cols, cfg)
                cur = np.array([r.recall_credit, r.precision_credit, r.n_det])
            prev_cols = cols
            ev_s.append(np.array([u]))
            ev.append(np.r_[0, 0, cur - prev, 0][None])
            prev = cur
    if ev:
        es, e = np.concatenate(ev_s), np.concatenate(ev)
        o = np.argsort(-es, kind="stable")
        es, cum = es[o], np.cumsum(e[o], axis=0)
        cum = np.vstack([np.zeros(6), cum])
        sums = cum[np.searchsorted(-es, -ts, side="right")]
    else:
        sums = np.zeros((len(ts), 6))
    points = tuple(
        PRPoint(threshold=float(t), n_det=int(round(c[5])),
                iou_precision=_ratio(c[0], round(c[1]), 1.0), iou_recall=_ratio(c[0], n_gt, 1.0),
                deteval_precision=_ratio(c[3], round(c[4]), 1.0),
                deteval_recall=_ratio(c[2], n_gt, 1.0))
        for t, c in zip(ts, sums))
    return PRCurve(points=points)
