"""Thresholds of the candidate chain: the tables the fused kernel looks ``t`` up in, the
kernel's own threshold step (:func:`_segment_threshold`), and the exact Otsu level for near
ties.

* ``threshold_mode="mean"``: ``t = floor(factor * sum(D) / n)`` in float64, as in the
  reference.  The kernel cannot reproduce float64 rounding (Taichi compiles with
  fast-math), so :func:`_mean_table` lists, per ``(factor, n)``, the smallest integer sum
  giving each ``t``, and the kernel counts the entries its sum has passed.
* ``threshold_mode="otsu"``: the kernel finds the level in float64 and looks ``t`` up in
  :func:`_otsu_table`; when the best two partitions are within 1e-9 it hands the histogram
  back and Python picks the level exactly (:func:`otsu_level`).
"""

# (no "from __future__ import annotations": Taichi reads the annotations at run time)

import functools
import math

import numpy as np

from ._runtime import ti_module

__all__ = ["otsu_level"]

_NO_T = 1 << 62  # "this t is never reached" in the mean-mode table


@functools.lru_cache(maxsize=64)
def _mean_table(factor: float, n: int) -> np.ndarray:
    """``table[k]`` = smallest integer sum s with ``floor(factor * s / n) >= k + 1`` (k = 0..254).

    The threshold of the reference, ``floor(factor * float(s) / n)`` evaluated
    in float64, is non-decreasing in ``s``, so ``t = #{k : table[k] <= s}``
    (clipped to 255) reproduces it for every ``s`` in ``0 .. 255 * n``.
    """
    hi_s = 255 * n
    k = np.arange(1, 256, dtype=np.float64)
    lo = np.zeros(255, np.int64)
    hi = np.full(255, hi_s + 1, np.int64)  # hi_s + 1 = "not reached"
    with np.errstate(over="ignore"):
        while np.any(lo < hi):
            mid = (lo + hi) // 2
            val = np.floor((factor * mid.astype(np.float64)) / n)
            ok = val >= k
            hi = np.where(ok & (lo < hi), mid, hi)
            lo = np.where(~ok & (lo < hi), mid + 1, lo)
    table = np.full(256, _NO_T, np.int64)
    table[:255] = np.where(lo > hi_s, _NO_T, lo)
    return table


@functools.lru_cache(maxsize=64)
def _otsu_table(factor: float) -> np.ndarray:
    """``table[level] = clip(floor(factor * level), 0, 255)``: the reference's t for an Otsu level."""
    return np.array([min(max(math.floor(factor * float(v)), 0), 255) for v in range(256)], np.int64)


def otsu_level(hist) -> int:
    """The Otsu level ``cv2.threshold(d, 0, 255, THRESH_BINARY | THRESH_OTSU)[0]`` of an image
    with 256-bin histogram ``hist``.

    OpenCV 5.1 with IPP computes the level with ``ippiComputeThreshold_Otsu_8u``
    (its own code ``getThreshVal_Otsu_8u`` when IPP is off).  Both maximise the
    between-class variance ``(N s1 - S n1)^2 / (n1 (N - n1))`` and take the
    first level of a run of empty bins; they differ only where two different
    partitions tie (up to rounding), which IPP resolves by its own floating
    point.  We compute the maximum exactly in integers; when the best
    partition is unique by a margin no double or float rounding can bridge we
    return it, otherwise (genuine ties, mostly tiny or synthetic images) we ask
    OpenCV itself on an image with the same histogram, so the level is the
    reference's in every case.

    Examples
    --------
    >>> h = np.zeros(256, np.int64); h[10] = 5; h[200] = 5
    >>> otsu_level(h)
    10
    """
    h = np.asarray(hist, dtype=np.int64).reshape(256)
    n = int(h.sum())
    if n == 0:
        return 0
    k = np.arange(256, dtype=np.int64)
    n1 = np.cumsum(h)
    s1 = np.cumsum(k * h)
    total = int(s1[-1])
    valid = (n1 > 0) & (n1 < n)
    if not valid.any():
        return 0
    # first level of each run of equal n1 (empty bins repeat the partition)
    first = valid & np.concatenate(([True], n1[1:] != n1[:-1]))
    idx = np.nonzero(first)[0]
    num = (n * s1[idx] - total * n1[idx]).astype(np.float64)
    den = (n1[idx] * (n - n1[idx])).astype(np.float64)
    sig = num * num / den
    order = np.argsort(-sig, kind="stable")
    best = int(idx[order[0]])
    if len(order) == 1:
        return best
    second = sig[order[1]]
    if sig[order[0]] > second * (1 + 1e-6):
        return best
    # near tie: exact comparison in integers, then OpenCV for genuine ties
    def exact(i):
        a, b = int(n1[i]), int(s1[i])
        return (n * b - total * a) ** 2, a * (n - a)

    cands = [int(idx[j]) for j in order if sig[j] * (1 + 1e-6) >= sig[order[0]]]
    vals = [exact(i) for i in cands]
    top = max(range(len(cands)), key=lambda j: (vals[j][0] / vals[j][1], -cands[j]))
    tn, td = vals[top]
    tied = [cands[j] for j in range(len(cands)) if vals[j][0] * td == tn * vals[j][1]]
    if len(tied) == 1 and all(vals[j][0] * td < tn * vals[j][1] * (1 - 1e-6) for j in range(len(cands)) if j != top):
        return cands[top]
    import cv2

    syn = np.repeat(np.arange(256, dtype=np.uint8), h).reshape(1, -1)
    return int(cv2.threshold(syn, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[0])


# ------------------------------------------- the kernel's threshold step (ti.func)
def _segment_threshold(f, MODE):
    """Segment s's ``t`` (into ``seg[s, 263]``) from its bands' statistics, serial between the
    passes; and the row after the segment (in no segment) cleared to background."""
    ti = ti_module()
    T = ti.template()
    i32, i64, u64 = ti.i32, ti.i64, ti.u64
    hm, total, tie = f.hm, f.total, f.tie

    @ti.func
    def segment_threshold(s: T, seg: T, dst: T, phase: T):
        t = ti.cast(seg[s, 261], i32)
        if (phase & 1) != 0:
            if ti.static(MODE == 1):
                # t = #{k : seg[s, k] <= sum} (the table is non-decreasing): a binary search
                S = total[s]
                lo = 0
                hi = 255
                while lo < hi:
                    mid = (lo + hi) >> 1
                    if seg[s, mid] <= S:
                        lo = mid + 1
                    else:
                        hi = mid
                t = lo
            if ti.static(MODE == 2):
                # Otsu from the merged histogram: maximise (N s1 - S n1)^2 / (n1 (N - n1)) over
                # the first levels of runs of equal n1 (where h > 0).  float64 decides unless the
                # best two partitions are within 1e-9 (relative): then t = -1 and Python redoes
                # it exactly (otsu_level).  seg[s, level] = clip(floor(factor * level)).
                N = seg[s, 257] * seg[s, 258]
                S = total[s]
                n1 = i64(0)
                s1 = i64(0)
                best = ti.f64(-1.0)  # f64: a bare -1.0 would declare f32 variables
                second = ti.f64(-1.0)
                level = 0
                for v in range(256):
                    hv = hm[s * 256 + v]
                    n1 += hv
                    s1 += hv * v
                    if hv > 0 and n1 > 0 and n1 < N:
                        num = ti.cast(N * s1 - S * n1, ti.f64)
                        sig = num * num / (ti.cast(n1, ti.f64) * ti.cast(N - n1, ti.f64))
                        if sig > best:
                            second = best
                            best = sig
                            level = v
                        elif sig > second:
                            second = sig
                t = ti.cast(seg[s, level], i32)
                if second >= 0.0 and second >= best * ti.f64(1.0 - 1e-9):
                    t = -1
                    tie[0] = 1
        seg[s, 263] = i64(t)
        # the row after each segment (in no segment) is background
        r = ti.cast(seg[s, 256], i32) + ti.cast(seg[s, 257], i32)
        if tie[0] == 0 and r < dst.shape[0]:
            for k in range(dst.shape[1]):
                dst[r, k] = u64(0)

    return segment_threshold
