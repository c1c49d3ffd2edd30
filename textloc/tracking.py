"""Tracking text regions across the frames of a video.

A detector run frame by frame flickers: a sign found in one frame is missed in
the next, and a patch of texture is "text" for a single frame.  A robot wants
landmarks that persist.  :class:`Tracker` associates each frame's regions with
the tracks of the previous frames and reports a track only once it is
*confirmed*:

1. **Gating.**  A detection may continue a track when their IoU is at least
   ``min_iou``, or when its centre lies within ``max_center_shift`` times the
   track box's diagonal of the track's centre (fast motion, or a box that
   grew or shrank).
2. **Assignment.**  Among eligible pairs, the one-to-one assignment of least
   total cost ``(1 - IoU) + centre distance / diagonal`` (Hungarian method,
   :func:`linear_assignment`, a small own implementation: no SciPy).
3. **Update.**  A matched track's box is smoothed by an exponential moving
   average of its corners, ``box <- (1 - alpha) box + alpha detection``.
   An unmatched detection starts a tentative track.  A track missed
   ``max_missed`` frames in a row is removed.
4. **Confirmation.**  A track is confirmed while it was matched in at least
   ``confirm_hits`` of the last ``confirm_window`` frames (k of n).  It gets its
   public, stable ``track_id`` (1, 2, ... in order of confirmation) the first
   time it is confirmed and keeps it for its whole life.  A confirmed track
   missed in the current frame is still reported (with its last smoothed box)
   as long as the k-of-n rule holds: one missed frame does not drop a sign.

Examples
--------
>>> tracker = Tracker(confirm_hits=2, confirm_window=3)
>>> tracker.update([[10, 10, 40, 10]])            # seen once: tentative
[]
>>> [(t.track_id, t.box) for t in tracker.update([[12, 10, 40, 10]])]
[(1, (11.0, 10.0, 40.0, 10.0))]
"""

from __future__ import annotations

import collections
import dataclasses
import math
import numbers

import numpy as np

from .boxes import iou_matrix

__all__ = ["Track", "Tracker", "linear_assignment", "box_iou"]


def _check_int(value, name, lo):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {value!r}")
    return int(value)


def _check_real(value, name, lo, hi, *, lo_open=False):
    bad = isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value)
    if bad or value < lo or value > hi or (lo_open and value == lo):
        bound = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
        raise ValueError(f"{name} must be a number in {bound}, got {value!r}")
    return float(value)


def linear_assignment(cost) -> "tuple[np.ndarray, np.ndarray]":
    """Minimum-cost one-to-one assignment of the rows and columns of ``cost``.

    The Hungarian method with potentials (Kuhn-Munkres, ``O(n^2 m)``) on a
    rectangular matrix: ``min(n, m)`` pairs, each row and column used at most
    once, whose summed cost is the least possible.  Same result as
    ``scipy.optimize.linear_sum_assignment`` (up to ties).

    Parameters
    ----------
    cost : (n, m) array_like of finite float

    Returns
    -------
    rows, cols : (min(n, m),) int64 arrays
        Pairs ``(rows[i], cols[i])``, sorted by row.

    Examples
    --------
    >>> rows, cols = linear_assignment([[4, 1, 3], [2, 0, 5], [3, 2, 2]])
    >>> rows.tolist(), cols.tolist()
    ([0, 1, 2], [1, 0, 2])
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"cost must be a 2-dimensional array, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("cost must contain only finite values, got inf or nan")
    n, m = c.shape
    if n == 0 or m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    transposed = n > m
    if transposed:
        c, n, m = c.T, m, n
    # e-maxx formulation, 1-based: p[j] = row assigned to column j (0 = none).
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, np.int64)
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            free = ~used
            free[0] = False
            cur = c[i0 - 1] - u[i0] - v[1:]
            better = free[1:] & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            cand = np.where(free[1:], minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[p[used]] += delta
            v[used] -= delta
            minv[free] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    cols = np.flatnonzero(p[1:]).astype(np.int64)
    rows = p[1:][cols] - 1
    if transposed:
        rows, cols = cols, rows
    order = np.argsort(rows, kind="stable")
    return rows[order].astype(np.int64), cols[order].astype(np.int64)


#: IoU of every ``(x, y, w, h)`` box in ``a`` with every box in ``b``: the evaluation's own.
box_iou = iou_matrix


@dataclasses.dataclass(frozen=True)
class Track:
    """One confirmed track in one frame.

    Attributes
    ----------
    track_id : int
        Stable id (1, 2, ... in order of first confirmation).
    x, y, w, h : float
        Smoothed box (continuous pixel coordinates of the frame).
    score : float
        Score of the last matched detection.
    hits : int
        Frames matched among the last ``confirm_window``.
    age : int
        Frames since the track started (1 in its first frame).
    missed : int
        Consecutive frames without a match (0 = matched in this frame).
    detection : int or None
        Index of the matched detection in this frame's input, None if missed.
    """

    track_id: int
    x: float
    y: float
    w: float
    h: float
    score: float
    hits: int
    age: int
    missed: int
    detection: "int | None"

    @property
    def box(self) -> tuple:
        """``(x, y, w, h)``, rounded to 0.01 px."""
        return (round(self.x, 2), round(self.y, 2), round(self.w, 2), round(self.h, 2))

    def to_dict(self) -> dict:
        """JSON-ready built-in types.

        Examples
        --------
        >>> Track(3, 1.0, 2.0, 30.0, 8.0, 0.5, 3, 4, 0, 1).to_dict()["id"]
        3
        """
        x, y, w, h = self.box
        return {"id": int(self.track_id), "x": x, "y": y, "w": w, "h": h, "score": round(float(self.score), 4),
                "hits": int(self.hits), "age": int(self.age), "missed": int(self.missed),
                "detection": None if self.detection is None else int(self.detection)}


class _State:
    __slots__ = ("box", "score", "history", "age", "missed", "track_id")

    def __init__(self, box, score, window):
        self.box = np.asarray(box, np.float64)  # x0, y0, x1, y1
        self.score = score
        self.history = collections.deque([True], maxlen=window)
        self.age = 1
        self.missed = 0
        self.track_id = None


def _as_detections(regions):
    """(boxes (n, 4) x0 y0 x1 y1, scores (n,)) from TextRegion-like objects or an (n, 4) xywh array."""
    if isinstance(regions, np.ndarray) or (len(regions) and not hasattr(regions[0], "w")):
        a = np.asarray(regions, np.float64)
        if a.size == 0:
            a = a.reshape(0, 4)
        if a.ndim != 2 or a.shape[1] != 4 or not np.all(np.isfinite(a)):
            raise ValueError(f"regions must be TextRegion objects or an (n, 4) array of finite x, y, w, h, "
                             f"got array of shape {a.shape}")
        scores = np.zeros(len(a))
    else:
        a = np.array([[r.x, r.y, r.w, r.h] for r in regions], np.float64).reshape(-1, 4)
        scores = np.array([float(getattr(r, "score", 0.0)) for r in regions], np.float64)
    if np.any(a[:, 2:] <= 0):
        raise ValueError("regions must have positive widths and heights")
    return np.concatenate([a[:, :2], a[:, :2] + a[:, 2:]], axis=1), scores


class Tracker:
    """Associate text regions across frames; report confirmed, smoothed tracks.

    See the module docstring for the rules.

    Parameters
    ----------
    min_iou : float
        A detection may continue a track when their IoU >= this (0.3).
    max_center_shift : float
        ... or when the centres are within this fraction of the track box's
        diagonal (0.25).  0 disables the centre gate.
    confirm_hits, confirm_window : int
        Confirmed while matched in >= ``confirm_hits`` of the last
        ``confirm_window`` frames (3 of 5).
    max_missed : int
        A track missed this many frames in a row is removed (5).
    alpha : float
        Weight of the new detection in the box average, in (0, 1]; 1 = no
        smoothing (0.5).

    Examples
    --------
    >>> t = Tracker(confirm_hits=1, confirm_window=1, alpha=1.0)
    >>> [tr.track_id for tr in t.update([[0, 0, 50, 10], [0, 40, 50, 10]])]
    [1, 2]
    >>> [(tr.track_id, tr.detection) for tr in t.update([[2, 41, 50, 10]])]
    [(2, 0)]
    """

    def __init__(self, *, min_iou: float = 0.3, max_center_shift: float = 0.25, confirm_hits: int = 3,
                 confirm_window: int = 5, max_missed: int = 5, alpha: float = 0.5):
        self.min_iou = _check_real(min_iou, "min_iou", 0.0, 1.0, lo_open=True)
        self.max_center_shift = _check_real(max_center_shift, "max_center_shift", 0.0, 10.0)
        self.confirm_window = _check_int(confirm_window, "confirm_window", 1)
        self.confirm_hits = _check_int(confirm_hits, "confirm_hits", 1)
        if self.confirm_hits > self.confirm_window:
            raise ValueError(f"confirm_hits must be <= confirm_window ({self.confirm_window}), got {confirm_hits!r}")
        self.max_missed = _check_int(max_missed, "max_missed", 1)
        self.alpha = _check_real(alpha, "alpha", 0.0, 1.0, lo_open=True)
        self.reset()

    def reset(self) -> "Tracker":
        """Forget every track (ids restart at 1)."""
        self._tracks: list[_State] = []
        self._next_id = 1
        self.frames = 0
        return self

    @property
    def n_live(self) -> int:
        """Tracks alive, confirmed or tentative."""
        return len(self._tracks)

    def _cost(self, tboxes, dboxes):
        """(cost, eligible) matrices, tracks x detections."""
        t_xywh = np.concatenate([tboxes[:, :2], tboxes[:, 2:] - tboxes[:, :2]], axis=1)
        d_xywh = np.concatenate([dboxes[:, :2], dboxes[:, 2:] - dboxes[:, :2]], axis=1)
        iou = box_iou(t_xywh, d_xywh)
        tc = (tboxes[:, :2] + tboxes[:, 2:]) / 2
        dc = (dboxes[:, :2] + dboxes[:, 2:]) / 2
        diag = np.hypot(t_xywh[:, 2], t_xywh[:, 3])[:, None]
        dist = np.hypot(tc[:, None, 0] - dc[None, :, 0], tc[:, None, 1] - dc[None, :, 1]) / diag
        eligible = (iou >= self.min_iou) | (dist <= self.max_center_shift)
        return (1.0 - iou) + dist, eligible

    def _associate(self, tboxes, dboxes):
        """Pairs (track index, detection index) of the least-cost gated assignment."""
        if len(tboxes) == 0 or len(dboxes) == 0:
            return []
        cost, ok = self._cost(tboxes, dboxes)
        pairs = []
        rows = np.flatnonzero(ok.any(axis=1))
        cols = np.flatnonzero(ok.any(axis=0))
        # Unambiguous pairs (one candidate each way) need no search: the common case.
        single_r = ok.sum(axis=1) == 1
        single_c = ok.sum(axis=0) == 1
        rest_r = []
        for i in rows:
            j = int(np.flatnonzero(ok[i])[0])
            if single_r[i] and single_c[j]:
                pairs.append((int(i), j))
            else:
                rest_r.append(int(i))
        if rest_r:
            done_c = {j for _, j in pairs}
            rest_c = [int(j) for j in cols if j not in done_c]
            sub = cost[np.ix_(rest_r, rest_c)]
            big = 1e6 + 10 * (sub.max() if sub.size else 0.0)
            sub = np.where(ok[np.ix_(rest_r, rest_c)], sub, big)
            for a, b in zip(*linear_assignment(sub)):
                i, j = rest_r[a], rest_c[b]
                if ok[i, j]:
                    pairs.append((i, j))
        return sorted(pairs)

    def update(self, regions) -> "list[Track]":
        """Add one frame's detections; return the confirmed tracks, by ``track_id``.

        Parameters
        ----------
        regions : list of TextRegion, or (n, 4) array_like
            The frame's detections (anything with ``x, y, w, h`` and optionally
            ``score`` attributes, or rows ``x, y, w, h``).

        Returns
        -------
        list of Track
        """
        dboxes, scores = _as_detections(regions)
        self.frames += 1
        tboxes = np.array([t.box for t in self._tracks], np.float64).reshape(-1, 4)
        pairs = self._associate(tboxes, dboxes)
        matched_t = {i: j for i, j in pairs}
        matched_d = set(matched_t.values())
        a = self.alpha
        detection_of = {}
        survivors = []
        for i, t in enumerate(self._tracks):
            t.age += 1
            j = matched_t.get(i)
            if j is None:
                t.history.append(False)
                t.missed += 1
                if t.missed >= self.max_missed:
                    continue
            else:
                t.history.append(True)
                t.missed = 0
                t.box = (1.0 - a) * t.box + a * dboxes[j]
                t.score = float(scores[j])
                detection_of[id(t)] = j
            survivors.append(t)
        for j in range(len(dboxes)):
            if j not in matched_d:
                t = _State(dboxes[j], float(scores[j]), self.confirm_window)
                detection_of[id(t)] = j
                survivors.append(t)
        self._tracks = survivors
        out = []
        for t in self._tracks:
            hits = sum(t.history)
            if hits < self.confirm_hits:
                continue
            if t.track_id is None:
                t.track_id = self._next_id
                self._next_id += 1
            x0, y0, x1, y1 = (float(v) for v in t.box)
            out.append(Track(t.track_id, x0, y0, x1 - x0, y1 - y0, t.score, hits, t.age, t.missed,
                             detection_of.get(id(t))))
        out.sort(key=lambda tr: tr.track_id)
        return out
