"""The paper's candidate map (Fig. 6) as one fused Taichi kernel.

``candidate_map`` returns exactly :func:`tikernels.reference.candidate_map`:
smoothing ``S`` (opening then closing with S(3,4), a box mean, or nothing),
``A = opening(S, se)``, ``B = closing(S, se)``, ``D = |A - B|`` (eq. 5), a
threshold ``t`` from ``D`` (fixed / ``floor(factor * mean)`` / ``floor(factor
* Otsu)``) and ``mask = closing(D, close) > t``.

How the kernel works
--------------------
* One launch, two top-level loops (Taichi puts a barrier between them), one
  band of rows per thread in each (``bands * 512`` iterations, because Taichi
  hands out chunks of at least 512).  Pass 1 takes the band through the grey
  chain in per-band scratch (recomputing the few halo rows it needs from its
  neighbours' rows), writes ``D`` and the band's integer statistic (sum, or
  histogram for Otsu).  Pass 2 computes ``t`` from all bands' statistics and
  makes the band's mask.  Integer statistics: results do not depend on the
  thread count.
* Grey rows are 64-pixel ``u8`` vectors whose max LLVM turns into AVX2 byte
  max; erosions are complemented dilations; windows grow by one-pixel shift
  steps (see :mod:`tikernels._swar`).
* ``opening(S) then closing(S)`` is ``E(D(D(E(x))))``; the two dilations merge
  into one with a ``(2r-1) x (2c-1)`` rectangle anchored at twice the anchor
  (exact with replicated borders: composing clipped windows on a rectangle
  clips the summed window).
* Thresholding commutes with flat min/max (``max > t`` iff some pixel ``> t``),
  so ``closing(D) > t`` is the binary closing of ``D > t``: pass 2 works on
  bit rows (64 pixels per word), ``|`` and ``&`` instead of grey min/max.
* ``t`` (mean mode) is ``floor(factor * sum / n)`` in float64 as in the
  reference; the kernel cannot reproduce Python's float64 rounding (Taichi
  compiles with fast-math), so Python precomputes, per ``(factor, n)``, the
  smallest integer sum giving each ``t`` (monotone in the sum) into a small
  field and the kernel counts thresholds passed.  Otsu needs two launches:
  the histogram comes back to Python, which picks the level (:func:`otsu_level`).
"""

# (no "from __future__ import annotations": Taichi reads the kernel annotations at run time)

import functools
import math
import numbers
import types

import numpy as np

from ._morphology import _as_pixels, _blur_simd_block, _nbands, _Output
from ._runtime import LOCK, launch, runtime_info, ti_module
from ._swar import funcs
from ._validate import as_int, as_ksize, as_u8_image

__all__ = ["candidate_map", "otsu_level"]

_SMOOTH = {"none": 0, "morph": 1, "box": 2}
_MODES = {"fixed": 0, "mean": 1, "otsu": 2}
_MIN_CAPACITY = 1 << 18  # grey scratch elements (64 px, 16 MiB): enough for 1920x1080; grows by doubling
_NO_T = 1 << 62  # "this t is never reached" in the mean-mode table


# --------------------------------------------------------------- thresholds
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


# ------------------------------------------------------------------ kernels
def _halo(smooth, sr, er):
    """Vertical reach (rows, an upper bound for both sides) of pass 1 around a band."""
    reach = 2 * (er - 1)
    if smooth == 1:
        reach += 4 * (sr - 1)
    elif smooth == 2:
        reach += sr - 1
    return reach + 1


def _layout(h, w, nb, smooth, sr, er, cr):
    """Scratch sizes (vector elements, scalar words) mirrored by the kernel's index arithmetic."""
    ne = (w + 63) >> 6
    rb = (h + nb - 1) // nb + 2 * _halo(smooth, sr, er)
    vec = max(nb * (4 * rb * ne + ne + 16), 64 * nb * (3 * ne + 16))  # v16 has vec // 64 elements
    rbb = (h + nb - 1) // nb + 2 * cr
    sca = nb * (2 * rbb * ne + (ne + 16))
    return vec, sca, h * ne


@functools.lru_cache(maxsize=None)
def _kernels(vcap: int, scap: int, dcap: int):
    runtime_info()
    ti = ti_module()
    sw = funcs()
    u64 = ti.u64
    u8 = ti.u8
    i32 = ti.i32
    i64 = ti.i64
    el2 = ti.types.ndarray(dtype=ti.types.vector(8, u64), ndim=2)
    px2 = ti.types.ndarray(dtype=ti.types.vector(64, u8), ndim=2)

    fb = ti.FieldsBuilder()
    vf = ti.Vector.field(64, u8)  # grey rows: 4 regions + a row buffer per band
    fb.dense(ti.i, vcap).place(vf)
    bs = ti.field(u64)  # bit rows: 2 regions + a row buffer per band
    fb.dense(ti.i, scap).place(bs)
    dw = ti.Vector.field(8, u64)  # D of the whole image as words (row r at r * NE)
    fb.dense(ti.i, dcap).place(dw)
    v16 = ti.Vector.field(64, ti.u16)  # box-filter sums, 3 * NE + 16 elements per band
    fb.dense(ti.i, vcap // 64).place(v16)
    sums = ti.field(i64)
    fb.dense(ti.i, 16).place(sums)
    hist = ti.field(i32)  # 8 interleaved sub-histograms per band (breaks store-to-load chains)
    fb.dense(ti.ij, (16 * 8, 256)).place(hist)
    table = ti.field(i64)
    fb.dense(ti.i, 256).place(table)
    lut = ti.field(u64)
    fb.dense(ti.i, 256).place(lut)
    tres = ti.field(i32)
    fb.dense(ti.i, 1).place(tres)
    fb.finalize()

    @ti.kernel
    def init_lut():
        for b in range(256):
            v = u64(0)
            for j in range(8):
                if (b >> j) & 1:
                    v |= u64(0xFF) << ti.cast(8 * j, u64)
            lut[b] = v

    @ti.kernel
    def set_table(t: ti.types.ndarray(dtype=i64, ndim=1)):
        for k in range(256):
            table[k] = t[k]

    @ti.func
    def fld(c, shift, bits):
        return ti.cast((c >> i64(shift)) & i64((1 << bits) - 1), i32)

    def make_fused(BOX):
        """The fused kernel; two compiled variants: smoothing "box" (BOX) and "morph"/"none".

        The box code roughly doubles the (cached, once per machine) compile
        time, so the default path does not carry it.
        """

        @ti.kernel
        def fused(src: px2, dst: el2, c0: i64, c1: i64) -> i32:
            # c0: W[0:20] NB[20:24] smooth[24:26] mode[26:28] phase[28:30] tfix[30:39] wsimd[39:59]
            # c1: sr[0:8] sc[8:16] er[16:24] ec[24:32] cr[32:40] cc[40:48]
            H = src.shape[0]
            NE = src.shape[1]
            W = fld(c0, 0, 20)
            NB = fld(c0, 20, 4)
            smooth = fld(c0, 24, 2)
            mode = fld(c0, 26, 2)
            phase = fld(c0, 28, 2)
            tfix = fld(c0, 30, 9)
            wsimd = fld(c0, 39, 20)
            sr = fld(c1, 0, 8)
            sc = fld(c1, 8, 8)
            er = fld(c1, 16, 8)
            ec = fld(c1, 24, 8)
            cr = fld(c1, 32, 8)
            cc = fld(c1, 40, 8)
            # layout (mirrors _layout)
            reach = 2 * (er - 1)
            if smooth == 1:
                reach += 4 * (sr - 1)
            elif smooth == 2:
                reach += sr - 1
            HALO = reach + 1
            RB = (H + NB - 1) // NB + 2 * HALO
            PBUF = NE + 16
            BAND = 4 * RB * NE + PBUF
            RBB = (H + NB - 1) // NB + 2 * cr
            SBAND = 2 * RBB * NE + (NE + 16)
            lastn = W - 64 * (NE - 1)
            lane = sw.lanes()

            # ---------------------------------------------------------- pass 1
            for it in range(NB * 512):
                if it % 512 == 0 and (phase & 1) != 0:
                    b = it // 512
                    y0 = b * H // NB
                    y1 = (b + 1) * H // NB
                    org = b * BAND - (y0 - HALO) * NE  # region k row r at org + k * RB * NE + r * NE
                    pb = b * BAND + 4 * RB * NE
                    # rows to produce, from the end of the chain backwards
                    ae = er // 2
                    de = er - 1 - ae
                    a0 = ti.max(y0 - ae, 0)  # A1 = E(S), B1 = D(S)
                    a1 = ti.min(y1 + de, H)
                    s0 = ti.max(a0 - ae, 0)  # S
                    s1 = ti.min(a1 + de, H)
                    au = sr // 2
                    ad = sr - 1 - au
                    p0 = ti.max(s0 - au, 0)  # smoothing op 1 (the merged dilation)
                    p1 = ti.min(s1 + ad, H)
                    q0 = ti.max(p0 - 2 * au, 0)  # smoothing op 0
                    q1 = ti.min(p1 + 2 * ad, H)
                    i0 = ti.max(q0 - au, 0)  # input rows for op 0
                    i1 = ti.min(q1 + ad, H)
                    if ti.static(BOX):
                        sw.box_rows(src, s0, s1, H, W, sr, sc, wsimd, v16, b * (3 * NE + 16) + 8,
                                    vf, False, org + RB * NE, NE)
                    else:
                        c0r = s0
                        c1r = s1
                        creg = 1
                        if smooth == 1:
                            c0r = i0
                            c1r = i1
                            creg = 0
                        for r in range(c0r, c1r):
                            for e in range(NE):
                                vf[org + creg * RB * NE + r * NE + e] = src[r, e]
                    # the grey chain on band regions: 0/1 smoothing ping-pong (S ends in 1);
                    # A1 = E(S) -> 2, B1 = D(S) -> 3, A = D(A1) -> 0, B = E(B1) -> 2
                    first = 3
                    if smooth == 1:
                        first = 0
                    for op in range(first, 7):
                        kr = er
                        kc = ec
                        mx = 0
                        sreg = 1
                        dreg = 2
                        r0 = a0
                        r1 = a1
                        if op < 3:
                            kr = sr
                            kc = sc
                            sreg = op % 2
                            dreg = 1 - sreg
                            r0 = s0
                            r1 = s1
                            if op == 0:
                                r0 = q0
                                r1 = q1
                            elif op == 1:
                                kr = 2 * sr - 1
                                kc = 2 * sc - 1
                                mx = 1
                                r0 = p0
                                r1 = p1
                        elif op == 4:
                            mx = 1
                            dreg = 3
                        elif op == 5:
                            mx = 1
                            sreg = 2
                            dreg = 0
                            r0 = y0
                            r1 = y1
                        elif op == 6:
                            sreg = 3
                            dreg = 2
                            r0 = y0
                            r1 = y1
                        ar = kr // 2
                        ac = kc // 2
                        if op == 1:
                            ar = 2 * (sr // 2)
                            ac = 2 * (sc // 2)
                        sw.morph_rows(vf, org + sreg * RB * NE, NE, org + dreg * RB * NE, NE,
                                      r0, r1, H, W, kr, kc, ar, ac, mx, pb)
                    # D = |A - B| and the band's statistic
                    tot = i64(0)
                    if mode == 2:
                        for q in range(8):
                            for v in range(256):
                                hist[8 * b + q, v] = 0
                    zero = sw.zeros8()
                    for r in range(y0, y1):
                        for e in range(NE):
                            x = vf[org + r * NE + e]
                            y = vf[org + 2 * RB * NE + r * NE + e]
                            d = ti.select(x > y, x - y, y - x)
                            if e == NE - 1:
                                d = ti.select(lane < lastn, d, zero)
                            dw[r * NE + e] = sw.to64(d)
                            if mode == 1:
                                tot += sw.sum8(d)
                            elif mode == 2:
                                w = dw[r * NE + e]
                                nz = u64(0)
                                for j in ti.static(range(8)):
                                    nz |= w[j]
                                nv = ti.min(64, W - 64 * e)
                                if nz == 0:
                                    hist[8 * b, 0] = hist[8 * b, 0] + nv
                                else:
                                    for j in ti.static(range(8)):
                                        for k in range(8):
                                            if 8 * j + k < nv:
                                                v = ti.cast((w[j] >> ti.cast(8 * k, u64)) & u64(0xFF), i32)
                                                hist[8 * b + k, v] = hist[8 * b + k, v] + 1
                    sums[b] = tot

            # ---------------------------------------------------------- pass 2
            for it in range(NB * 512):
                if it % 512 == 0 and (phase & 2) != 0:
                    b = it // 512
                    y0 = b * H // NB
                    y1 = (b + 1) * H // NB
                    t = tfix
                    if mode == 1:
                        total = i64(0)
                        for k in range(NB):
                            total += sums[k]
                        t = 0
                        for k in range(255):
                            if table[k] <= total:
                                t += 1
                    elif mode == 2 and (phase & 1) != 0:
                        # Otsu from the merged histogram: maximise (N s1 - S n1)^2 / (n1 (N - n1)) over
                        # the first levels of runs of equal n1 (where h > 0).  float64 decides unless the
                        # best two partitions are within 1e-9 (relative): then t = -1 and Python redoes
                        # it exactly (otsu_level).  table[level] = clip(floor(factor * level)).
                        N = i64(H) * i64(W)
                        S = i64(0)
                        for v in range(256):
                            hv = i64(0)
                            for q in range(8 * NB):
                                hv += hist[q, v]
                            S += hv * v
                        n1 = i64(0)
                        s1 = i64(0)
                        best = ti.f64(-1.0)  # f64: a bare -1.0 would declare f32 variables
                        second = ti.f64(-1.0)
                        level = 0
                        for v in range(256):
                            hv = i64(0)
                            for q in range(8 * NB):
                                hv += hist[q, v]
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
                        t = ti.cast(table[level], i32)
                        if second >= 0.0 and second >= best * ti.f64(1.0 - 1e-9):
                            t = -1
                    if b == 0:
                        tres[0] = t
                    sbase = b * SBAND
                    borg = sbase - (y0 - cr) * NE  # bit region k row r at borg + k * RBB * NE + r * NE
                    bpb = sbase + 2 * RBB * NE
                    cu = cr // 2
                    cd = cr - 1 - cu
                    m0 = ti.max(y0 - cu, 0)
                    m1 = ti.min(y1 + cd, H)
                    g0 = ti.max(m0 - cu, 0)
                    g1 = ti.min(m1 + cd, H)
                    T1 = ti.cast(ti.min(t + 1, 255), u64) * u64(0x0101010101010101)
                    for r in range(g0, g1):
                        for e in range(NE):
                            bits = u64(0)
                            if t < 255 and t >= 0:
                                bits = sw.gt_bits(dw[r * NE + e], T1)
                            bs[borg + r * NE + e] = bits
                    for op in range(2):
                        r0 = m0
                        r1 = m1
                        if op == 1:
                            r0 = y0
                            r1 = y1
                        sw.bin_rows(bs, borg + op * RBB * NE, NE, bs, borg + (1 - op) * RBB * NE, NE,
                                    r0, r1, H, W, cr, cc, 1 - op, bs, bpb)
                    for r in range(y0, y1):
                        for e in range(NE):
                            bits = bs[borg + r * NE + e]
                            dst[r, e] = ti.Vector([lut[ti.cast((bits >> u64(8 * j)) & u64(0xFF), i32)]
                                                   for j in ti.static(range(8))])
            return tres[0]

        return fused

    @ti.kernel
    def read_hist(out: ti.types.ndarray(dtype=i64, ndim=1), NB: i32):
        for v in range(256):
            acc = i64(0)
            for q in range(8 * NB):
                acc += hist[q, v]
            out[v] = acc

    init_lut()
    fused = make_fused(False)
    fused_box = make_fused(True)
    return types.SimpleNamespace(fused=fused, fused_box=fused_box, set_table=set_table, read_hist=read_hist)


_STATE = {"caps": None, "table_key": None, "kernels": None}


def _kernels_for(vec: int, sca: int, dwn: int):
    """Kernels whose scratch holds the given sizes (capacities grow by doubling; call under LOCK)."""
    old = _STATE["caps"] or (_MIN_CAPACITY, _MIN_CAPACITY // 2, _MIN_CAPACITY // 8)
    caps = []
    for have, need in zip(old, (vec, sca, dwn)):
        while have < need:
            have *= 2
        caps.append(have)
    caps = tuple(caps)
    if _STATE["kernels"] is None or caps != _STATE["caps"]:
        _STATE.update(caps=caps, table_key=None)
        _STATE["kernels"] = _kernels(*caps)
    return _STATE["kernels"]


# ------------------------------------------------------------------ public
def _as_factor(value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"threshold_factor must be a real number, got {value!r}")
    f = float(value)
    if not math.isfinite(f) or f < 0:
        raise ValueError(f"threshold_factor must be finite and >= 0, got {value!r}")
    return f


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

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> img = np.zeros((8, 16), np.uint8); img[2:6, 4:12:2] = 200
    >>> mask, t = tikernels.candidate_map(img, smooth="none", threshold_mode="fixed", threshold_value=10)
    >>> t, mask.shape, int(mask.max())
    (10, (8, 16), 255)
    """
    img = as_u8_image(gray, "gray")
    if not isinstance(smooth, str) or smooth not in _SMOOTH:
        raise ValueError(f"unsupported smooth, got {smooth!r}; expected one of {sorted(_SMOOTH)}")
    if not isinstance(threshold_mode, str) or threshold_mode not in _MODES:
        raise ValueError(f"unsupported threshold_mode, got {threshold_mode!r}; expected one of {sorted(_MODES)}")
    sr, sc = as_ksize(smooth_size, "smooth_size")
    er, ec = as_ksize(se_size, "se_size")
    cr, cc = as_ksize(close_size, "close_size")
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
    h, w = img.shape
    nb = _nbands()
    sm = _SMOOTH[smooth]
    mode = _MODES[threshold_mode]
    dst = _Output(None, (h, w), align=64)
    src = _as_pixels(img)
    wsimd = w - w % _blur_simd_block() if sm == 2 else 0
    c1 = sr | sc << 8 | er << 16 | ec << 24 | cr << 32 | cc << 40
    sizes = _layout(h, w, nb, sm, sr, er, cr)

    def c0(phase, t):
        return w | nb << 20 | sm << 24 | mode << 26 | phase << 28 | t << 30 | wsimd << 39

    with LOCK:
        k = _kernels_for(*sizes)
        if mode in (1, 2):
            key = (mode, factor, h * w if mode == 1 else 0)
            if _STATE["table_key"] != key:
                table = _mean_table(factor, h * w) if mode == 1 else _otsu_table(factor)
                launch(k.set_table, table)
                _STATE["table_key"] = key
        fused = k.fused_box if sm == 2 else k.fused
        t = int(launch(fused, src, dst.blocks, c0(3, tfix), c1))
        if t < 0:  # Otsu near-tie: decide exactly, then make the mask with that t
            hist = np.empty(256, np.int64)
            launch(k.read_hist, hist, nb)
            t = min(max(math.floor(factor * otsu_level(hist)), 0), 255)
            launch(fused, src, dst.blocks, c0(2, t), c1)
    return dst.result(), t
