"""The paper's candidate map (Fig. 6) as one fused Taichi kernel.

``candidate_map`` returns exactly :func:`tikernels.reference.candidate_map`:
smoothing ``S`` (opening then closing with S(3,4), a box mean, or nothing),
``A = opening(S, se)``, ``B = closing(S, se)``, ``D = |A - B|`` (eq. 5), a
threshold ``t`` from ``D`` (fixed / ``floor(factor * mean)`` / ``floor(factor
* Otsu)``) and ``mask = closing(D, close) > t``.  ``candidate_regions`` does
that for up to ``MAX_SEGMENTS`` images at once and labels the masks
(:func:`tikernels.label`) in the same launch.

How the kernel works
--------------------
* The images ("segments") lie in one buffer, one row apart, each with its own
  height, width, closing size and threshold; every band of rows belongs to
  one segment and clips its windows to that segment's rows, so each is
  processed as an image of its own.
* One launch, two top-level loops (Taichi puts a barrier between them), one
  band of rows per thread and segment in each: ``segments * bands * 512``
  iterations, because Taichi cuts a loop into one contiguous chunk per thread
  of at least 512; band ``b`` is band ``b // segments`` of segment ``b %
  segments``, so that every thread's chunk holds one band of each segment
  (segment-major bands gave one thread the whole first image: detect() at
  640 ran 4.9 instead of 4.4 ms, at 1920x1280 17.7 instead of 14.9 ms).
  Pass 1 takes the band through the grey
  chain in per-band scratch (recomputing the few halo rows it needs from its
  neighbours' rows), writes ``D`` and the band's integer statistic (sum, or
  histogram for Otsu).  Between the passes each segment's ``t`` is computed
  once from its bands' statistics (and the row after the segment is cleared);
  pass 2 makes the band's mask.  With labelling, the passes of
  :mod:`tikernels._labeling` (one parallel loop) follow on the whole buffer:
  no component crosses a background row.  Integer statistics:
  results do not depend on the thread count.
* Grey rows are ``LANES``-pixel ``u8`` vectors whose max LLVM turns into SSE
  byte max; erosions are complemented dilations; windows grow by one-pixel
  shift steps, S(1,5) in one pass (see :mod:`tikernels._swar`).
* ``opening(S) then closing(S)`` is ``E(D(D(E(x))))``; the two dilations merge
  into one with a ``(2r-1) x (2c-1)`` rectangle anchored at twice the anchor
  (exact with replicated borders: composing clipped windows on a rectangle
  clips the summed window).
* With ``packed=True`` (what ``textloc`` asks for) pass 2 leaves the masks as
  its bit rows, 64 pixels a word (:class:`PackedMask`), and the labelling
  reads those words directly, instead of spreading each bit to a byte and
  packing the bytes back.
* Thresholding commutes with flat min/max (``max > t`` iff some pixel ``> t``),
  so ``closing(D) > t`` is the binary closing of ``D > t``: pass 2 works on
  bit rows (64 pixels per word), ``|`` and ``&`` over windows grown by
  doubling spans instead of grey min/max (0.2 ms less at 640x480 than the
  grey closing by 5x15).
* ``t`` (mean mode) is ``floor(factor * sum / n)`` in float64 as in the
  reference; the kernel cannot reproduce Python's float64 rounding (Taichi
  compiles with fast-math), so Python precomputes, per ``(factor, n)``, the
  smallest integer sum giving each ``t`` (monotone in the sum) into a 256-entry
  table (a kernel argument) and the kernel counts thresholds passed.  Otsu's level is decided in
  the kernel in float64 unless the best two partitions are within 1e-9; then
  the histogram comes back to Python, which picks the level exactly
  (:func:`otsu_level`), and a second launch makes the mask.

Measured and not kept (``bench/profile_detect.py --tasks`` gives the per-pass
times; in ``detect()`` pass 1 takes ~0.77 ms, pass 2 ~0.25, the labelling
~0.18 at 640 with packed masks (~0.31 and ~0.23 with byte masks), means over
the 200 MSRA-TD500 test images with the pool threads
pinned (``tikernels._runtime._pin_workers``); unpinned they were ~0.9-1.2,
~0.4 and ~0.25, one worker often doing every band; the items below were
measured unpinned):

* The chain row by row for S(1, c), whose steps after the smoothing are
  row-local, with A1, B1, A and B in one-row slots instead of band-high
  regions (a quarter of the scratch): ``candidate_map`` p10 0.841-0.850 ms
  against 0.800-0.811 at 640x480, and with 8 MB of other memory read between
  calls 2.24-2.62 against 2.18-2.36 (cold caches are not what the chain pays for).
* Bands handed out from a counter (the labelling's scheme; largest segment
  first) so that a thread that starts late takes fewer: pass 1 mean 0.915
  against 1.03 ms (medians of 9 runs), ``detect()`` faster in 3 of 4
  alternations, but the first ``detect()`` 60 ms later (start-up medians
  1.515 against 1.455 s, 6 alternating runs): over the 1.5 s target.
* Twice as many bands (static): pass 1 minimum 0.67-0.72 against 0.63-0.70 ms
  (the halo rows recomputed), means no better.
"""

# (no "from __future__ import annotations": Taichi reads the kernel annotations at run time)

import functools
import math
import numbers
import types

import numpy as np

from ._morphology import _as_pixels, _blur_simd_block, _elems, _nbands, _Output, _pad
from ._labeling import _Scratch as _LabelScratch
from ._labeling import _as_connectivity
from ._labeling import label_kernels as _label_kernels
from ._runtime import LOCK, launch, on_runtime_thread, ti_module
from ._swar import HI, LANES, LO7, _macro, box_magic, funcs
from ._validate import as_int, as_ksize, as_u8_image

__all__ = ["candidate_map", "candidate_regions", "otsu_level", "MAX_SEGMENTS", "PackedMask"]

_SMOOTH = {"none": 0, "morph": 1, "box": 2}
_MODES = {"fixed": 0, "mean": 1, "otsu": 2}
MAX_SEGMENTS = 8  # images per launch of candidate_regions
_MAX_BANDS = 16  # bands per launch, all segments together (rows of the sub-histogram field)
_MIN_CAPACITY = (16 << 20) // LANES  # grey scratch elements (16 MiB): enough for 1920x1080; grows by doubling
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
def _halo(smooth, sr, er, cr):
    """Vertical reach (rows, an upper bound for both sides) of pass 1 around a band."""
    reach = 2 * (er - 1) + 2 * (cr - 1)
    if smooth == 1:
        reach += 4 * (sr - 1)
    elif smooth == 2:
        reach += sr - 1
    return reach + 1


@functools.lru_cache(maxsize=None)
@on_runtime_thread  # builds fields: only on the runtime's thread
def _kernels(vcap: int):
    """Scratch fields for ``vcap`` grey elements, and the fused kernels on them (each compiled on first use)."""
    ti = ti_module()
    from taichi.lang.impl import subscript

    sw = funcs(LANES)
    L = LANES
    LW = LANES // 8
    PAD = sw.PAD
    u64 = ti.u64
    u32 = ti.u32
    u8 = ti.u8
    i32 = ti.i32
    i64 = ti.i64
    nd2 = ti.types.ndarray(dtype=u64, ndim=2)  # (H, W64 / 8) output words
    px2 = ti.types.ndarray(dtype=ti.types.vector(L, u8), ndim=2)  # (H, W64 / L) grey elements
    runs_t = ti.types.ndarray(dtype=ti.types.vector(8, i32), ndim=1)  # the labelling's scratch
    i32_2d = ti.types.ndarray(dtype=i32, ndim=2)  # the labelling's output

    fb = ti.FieldsBuilder()
    vf = ti.Vector.field(L, u8)  # grey rows: 4 regions + a row buffer per band
    fb.dense(ti.i, vcap).place(vf)
    v16 = ti.Vector.field(L, ti.u16)  # box-filter sums, 3 * NE + 2 * PAD elements per band
    fb.dense(ti.i, vcap // 4).place(v16)
    hist = ti.field(i32)  # 8 interleaved sub-histograms per band (breaks store-to-load chains)
    fb.dense(ti.ij, (_MAX_BANDS * 8, 256)).place(hist)
    hm = ti.field(i64)  # merged histogram of each segment (integer atomics: independent of the thread count)
    fb.dense(ti.i, MAX_SEGMENTS * 256).place(hm)
    total = ti.field(i64)  # sum of D, per segment
    fb.dense(ti.i, MAX_SEGMENTS).place(total)
    tie = ti.field(i32)  # "some segment's Otsu level is a near tie" (the t's are in seg[:, 263])
    fb.dense(ti.i, 1).place(tie)
    bf = ti.field(u64)  # bit rows (64 pixels a word): 2 regions + a row buffer per band
    fb.dense(ti.i, vcap).place(bf)
    fb.finalize()

    @ti.kernel
    def read_hist(out: ti.types.ndarray(dtype=i64, ndim=1)):
        for v in range(out.shape[0]):
            out[v] = hm[v]

    @_macro
    def fld(c, shift, bits):
        """Bits shift .. shift + bits - 1 of the i64 c, as i32 (plain Python: runs at compile time)."""
        return ti.cast((c >> shift) & ((1 << bits) - 1), i32)

    # the chain's grey morphology ops on band regions: (source region, destination region, is max),
    # packed as src | dst << 2 | max << 4; op 7 is D = |A - B| -> 1 (see make_fused)
    OPS = ti.Vector([s | d << 2 | m << 4 for s, d, m in [
        (0, 1, 0), (1, 0, 1), (0, 1, 0),  # S = E(D(E(x))) by (sr, sc), the two dilations merged
        (1, 2, 0), (1, 3, 1), (2, 0, 1), (3, 2, 0),  # A1 = E(S), B1 = D(S), A = D(A1), B = E(B1)
        (0, 0, 0)]], dt=i32)  # (D)
    ONES = 0xFFFFFFFFFFFFFFFF

    @_macro
    def bop(a, v, is_and):
        """a & v (is_and) or a | v, on u64 bit words."""
        return ti.select(is_and != 0, a & v, a | v)

    @_macro
    def pack_bits(g):
        """u64 word with 0x80 in each selected byte lane -> its 8 lane bits (bit k = byte k)."""
        return ((g >> sw.k64(7)) * sw.k64(0x0102040810204080)) >> sw.k64(56)

    @_macro
    def spread_bits(b):
        """8 bits (u64 < 256) -> u64 word with 0xFF in byte k where bit k is set."""
        x = (b * sw.k64(0x0101010101010101)) & sw.k64(0x8040201008040201)
        h = (((x & sw.k64(LO7)) + sw.k64(LO7)) | x) & sw.k64(HI)
        return (h << sw.k64(1)) - (h >> sw.k64(7))

    @_macro
    def funnel(lo, hi, sh):
        """The 64 bits starting at bit sh (0..63, u64) of the 128-bit hi:lo."""
        return (lo >> sh) | ((hi << sw.k64(1)) << (sw.k64(63) - sh))

    @ti.func
    def bit_shift_op(base, n, s, is_and):
        """M(x) = op(M(x), M(x + s)) on the bit row bf[base:base + n], in place (left to right:
        each word reads words at or after itself, not yet updated); bits past the row are the
        identity of op."""
        q = s >> 6
        sh = ti.cast(s & 63, u64)
        ident = ti.select(is_and != 0, u64(ONES), u64(0))
        for i in range(n):
            lo = ident
            hi = ident
            if i + q < n:
                lo = bf[base + i + q]
            if i + q + 1 < n:
                hi = bf[base + i + q + 1]
            bf[base + i] = bop(bf[base + i], funnel(lo, hi, sh), is_and)

    @ti.func
    def bit_rows(sb, db, NW, r0, r1, H, W, kr, kc, ar, ac, is_and, pb):
        """Rows r0..r1-1 of the binary dilation (OR) or erosion (AND, ``is_and``) by a kr x kc
        rectangle anchored at (ac, ar), the window clipped to the image (what grey morphology
        with replicated borders does to a 0/1 image).  Bit row y of the source is at
        ``bf[sb + y * NW:]`` (NW 64-pixel words, bits past W ignored), output row r goes to
        ``bf[db + r * NW:]``; ``bf[pb:]`` is a row buffer of NW + 10 words.

        Per row: op over the window's rows into the buffer (framed by identity words, bits
        past W set to the identity), then M(x) = op over [x, x + kc - 1] by doubling spans
        (ceil(log2 kc) shifted passes), and out(x) = M(x - ac), read at a bit offset.
        (One call site each for this and bit_shift_op: Taichi transforms a ti.func again at
        every call site, which costs first-call time.)
        """
        ident = ti.select(is_and != 0, u64(ONES), u64(0))
        PL = (ac + 63) >> 6  # identity words before the row: out(x) reads M from x - ac
        n = PL + NW + ((kc - 1 - ac + 63) >> 6) + 1
        vb = ti.cast(W - 64 * (NW - 1), u64)  # valid bits of the last word, 1..64
        tail = ((u64(1) << (vb - u64(1))) << u64(1)) - u64(1)
        off = PL * 64 - ac
        q = off >> 6
        sh = ti.cast(off & 63, u64)
        for r in range(r0, r1):
            ya = ti.max(r - ar, 0)
            yb = ti.min(r - ar + kr - 1, H - 1)
            for i in range(n):
                bf[pb + i] = ident
            for e in range(NW):
                bf[pb + PL + e] = bf[sb + ya * NW + e]
            for y in range(ya + 1, yb + 1):
                for e in range(NW):
                    bf[pb + PL + e] = bop(bf[pb + PL + e], bf[sb + y * NW + e], is_and)
            last = bf[pb + PL + NW - 1]
            bf[pb + PL + NW - 1] = ti.select(is_and != 0, last | ~tail, last & tail)
            span = 1  # M covers [x, x + span - 1]; doubling, the last step only what is missing
            while span < kc:
                step = ti.min(span, kc - span)
                bit_shift_op(pb, n, step, is_and)
                span += step
            for e in range(NW):
                bf[db + r * NW + e] = funnel(bf[pb + q + e], bf[pb + q + e + 1], sh)

    @_macro
    def band_rows(seg, b, NS, NB, BAND, sr, er, smooth, box):
        """``s, Y, H, W, cr, NE, HALO, RB, y0, y1, org, m0, m1, g0, g1`` of band b: its segment and
        that segment's row, size and closing height, its rows y0..y1 - 1, the rows m0..m1 - 1 of
        the dilated D and g0..g1 - 1 of D it needs, its scratch layout (both passes)."""
        s = b % NS  # (thread k's chunk: bands k * NS .. k * NS + NS - 1, band k of each segment)
        bl = b // NS

        def par(k):  # Y, H, W, cr of segment s (seg[s, 256 + k], as the AST transform writes it)
            return ti.cast(subscript(None, seg, s, 256 + k), i32)

        H = par(1)
        W = par(2)
        cr = par(3)
        NE = sw.elems(W)
        HALO = 2 * (er - 1) + 2 * (cr - 1) + 1
        HALO = HALO + (sr - 1 if box else ti.select(smooth == 1, 4 * (sr - 1), 0))
        y0 = bl * H // NB
        y1 = (bl + 1) * H // NB
        cu = cr // 2
        m0 = ti.max(y0 - cu, 0)
        m1 = ti.min(y1 + cr - 1 - cu, H)
        return (s, par(0), H, W, cr, NE, HALO, (H + NB - 1) // NB + 2 * HALO, y0, y1, b * BAND - (y0 - HALO) * NE,
                m0, m1, ti.max(m0 - cu, 0), ti.min(m1 + cr - 1 - cu, H))

    def make_fused(BOX, MODE, LABEL, PACKED):
        """The fused kernel for smoothing "box" (BOX) or "morph"/"none", threshold mode MODE (0, 1, 2),
        (LABEL) the labelling of the whole output after the maps, and (PACKED) the masks written one
        bit per pixel (``dst`` words of 64 pixels, as pass 2 makes them) instead of one byte.

        Each combination is its own compiled kernel carrying only its code: a
        process's first call pays Python's AST transform and LLVM's code
        generation (the offline cache holds LLVM IR) for that variant only.
        """

        label_all = _label_kernels(PACKED).label_all if LABEL else None
        DW = 64 // _pixels_per_word(PACKED)  # dst words per 64 pixels

        @ti.kernel
        def fused(src: px2, dst: nd2, seg: ti.types.ndarray(dtype=i64, ndim=2), runs: runs_t, out: i32_2d,
                  c0: i64, c1: i64) -> i32:
            # c0: NB[0:4] NS[4:8] smooth[8:10] phase[10:12] d[12:13] RBX[16:32] NEX[32:48]
            # c1: sr[0:8] sc[8:16] er[16:24] ec[24:32] box_magic(sr * sc)[32:53]
            # seg[s]: the threshold table (256), then Y, H, W, cr, cc, t given (fixed, or the second
            # launch's), wsimd, t used (written)
            NB = fld(c0, 0, 4)
            NS = fld(c0, 4, 4)
            smooth = fld(c0, 8, 2)
            phase = fld(c0, 10, 2)
            RBX = fld(c0, 16, 16)
            NEX = fld(c0, 32, 16)
            sr = fld(c1, 0, 8)
            er = fld(c1, 16, 8)
            # uniform band strides (every segment's band layout fits in them; mirrors _run)
            BAND = 4 * RBX * NEX + NEX + PAD
            NWX = (NEX * L + 63) >> 6
            BB = 2 * RBX * NWX + NWX + 10  # bit words per band
            tie[0] = 0
            if (phase & 1) != 0:
                if ti.static(MODE != 0):
                    for q in range(NS * 256):
                        hm[q] = 0
                    for s in range(NS):
                        total[s] = 0

            # ---------------------------------------------------------- pass 1
            for it in range(NS * NB * 512):
                if it % 512 == 0 and (phase & 1) != 0:
                    b = it // 512
                    s, Y, H, W, cr, NE, HALO, RB, y0, y1, org, m0, m1, g0, g1 = band_rows(
                        seg, b, NS, NB, BAND, sr, er, smooth, BOX)  # region k row r at org + k * RB * NE + r * NE
                    sc = fld(c1, 8, 8)
                    ec = fld(c1, 24, 8)
                    # rows each step must produce, from the end of the chain backwards (clipped)
                    ae = er // 2
                    a0 = ti.max(g0 - ae, 0)  # A1 = E(S), B1 = D(S)
                    a1 = ti.min(g1 + er - 1 - ae, H)
                    s0 = ti.max(a0 - ae, 0)  # S
                    s1 = ti.min(a1 + er - 1 - ae, H)
                    au = sr // 2
                    ad = sr - 1 - au
                    p0 = ti.max(s0 - au, 0)  # smoothing op 1 (the merged dilation)
                    p1 = ti.min(s1 + ad, H)
                    q0 = ti.max(p0 - 2 * au, 0)  # smoothing op 0
                    q1 = ti.min(p1 + 2 * ad, H)
                    first = 3
                    if ti.static(BOX):
                        wsimd = ti.cast(seg[s, 262], i32)
                        sw.box_rows(src, Y, s0, s1, H, W, sr, sc, wsimd, c1 >> 32, v16, b * (3 * NEX + 2 * PAD),
                                    vf, org + RB * NE, NE)
                    else:
                        c0r = s0
                        c1r = s1
                        creg = 1
                        if smooth == 1:
                            c0r = ti.max(q0 - au, 0)  # input rows for op 0
                            c1r = ti.min(q1 + ad, H)
                            creg = 0
                            first = 0
                        for r in range(c0r, c1r):
                            for e in range(NE):
                                vf[org + creg * RB * NE + r * NE + e] = src[Y + r, e]
                    # per-op rectangle, anchor and output rows (op 1 is the merged dilation)
                    KR = ti.Vector([sr, 2 * sr - 1, sr, er, er, er, er, 1])
                    KC = ti.Vector([sc, 2 * sc - 1, sc, ec, ec, ec, ec, 1])
                    AR = ti.Vector([au, 2 * au, au, ae, ae, ae, ae, 0])
                    bs = sc // 2
                    be = ec // 2
                    AC = ti.Vector([bs, 2 * bs, bs, be, be, be, be, 0])
                    R0 = ti.Vector([q0, p0, s0, a0, a0, g0, g0, g0])
                    R1 = ti.Vector([q1, p1, s1, a1, a1, g1, g1, g1])
                    ops = OPS
                    for op in range(first, 8):
                        if op != 7:
                            o = ops[op]
                            sw.morph_rows(vf, org + (o & 3) * RB * NE, NE, org + ((o >> 2) & 3) * RB * NE, NE,
                                          R0[op], R1[op], H, W, KR[op], KC[op], AR[op], AC[op], o >> 4,
                                          b * BAND + 4 * RB * NE)
                        else:
                            # D = |A - B| (eq. 5) -> region 1, and the band's statistics of D
                            lastn = W - L * (NE - 1)
                            if ti.static(MODE == 2):
                                for q in range(8):
                                    for v in range(256):
                                        hist[8 * b + q, v] = 0
                            tot = i64(0)
                            for r in range(g0, g1):
                                acc = sw.zeros(i32)
                                for e in range(NE):
                                    x = vf[org + r * NE + e]
                                    y = vf[org + 2 * RB * NE + r * NE + e]
                                    d = ti.select(x > y, x - y, y - x)
                                    if e == NE - 1:
                                        d = ti.select(sw.lanes() < lastn, d, sw.zeros(u8))
                                    vf[org + RB * NE + r * NE + e] = d
                                    if ti.static(MODE != 0):
                                        acc += ti.cast(d, i32)
                                    if ti.static(MODE == 2):
                                        if r >= y0 and r < y1:
                                            if e < NE - 1:  # a whole element: unrolled (~3 % faster map)
                                                for k in ti.static(range(L)):
                                                    v = ti.cast(d[k], i32)
                                                    hist[8 * b + (k & 7), v] = hist[8 * b + (k & 7), v] + 1
                                            else:
                                                for k in range(ti.min(L, W - L * e)):
                                                    v = ti.cast(d[k], i32)
                                                    hist[8 * b + (k & 7), v] = hist[8 * b + (k & 7), v] + 1
                                if ti.static(MODE != 0):
                                    if r >= y0 and r < y1:
                                        tot += i64(sw.sum_lanes(acc))
                            if ti.static(MODE != 0):
                                ti.atomic_add(total[s], tot)
                            if ti.static(MODE == 2):
                                for v in range(256):
                                    c = 0
                                    for q in range(8):
                                        c += hist[8 * b + q, v]
                                    if c != 0:
                                        ti.atomic_add(hm[s * 256 + v], i64(c))

            # ------------------------------------- thresholds (serial, once per segment)
            ti.loop_config(serialize=True)
            for s in range(NS):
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

            # ---------------- pass 2: mask = closing(D, close) > t = binary closing of (D > t)
            for it in range(NS * NB * 512):
                if it % 512 == 0 and tie[0] == 0:  # (a near tie: Python relaunches with the t)
                    b = it // 512
                    s, Y, H, W, cr, NE, HALO, RB, y0, y1, org, m0, m1, g0, g1 = band_rows(
                        seg, b, NS, NB, BAND, sr, er, smooth, BOX)
                    tb = ti.cast(seg[s, 263], i32)
                    cc = ti.cast(seg[s, 260], i32)
                    cu = cr // 2
                    NW = (W + 63) >> 6  # bit words per row
                    borg = b * BB - (y0 - HALO) * NW  # bit region k row r at borg + k * RB * NW + r * NW
                    T1 = ti.cast(ti.min(tb + 1, 255), u64) * u64(0x0101010101010101)
                    on = u64(0) - ti.cast(tb < 255, u64)
                    for r in range(g0, g1):
                        for k in range(NW):
                            bits = u64(0)
                            for h in ti.static(range(2)):  # the word's two L-pixel elements
                                e = 2 * k + h
                                if e < NE:
                                    w = sw.to64(vf[org + RB * NE + r * NE + e])
                                    for j in ti.static(range(LW)):
                                        bits |= pack_bits(sw.ge_hi(w[j], T1) & on) << sw.k64(8 * (LW * h + j))
                            bf[borg + r * NW + k] = bits
                    for op in range(2):  # dilation of region 0 rows m0..m1 -> 1, erosion of those -> 0
                        bit_rows(borg + op * RB * NW, borg + (1 - op) * RB * NW, NW, ti.select(op == 0, m0, y0),
                                 ti.select(op == 0, m1, y1), H, W, cr, cc, cu, cc // 2, op, b * BB + 2 * RB * NW)
                    vb = ti.cast(W - 64 * (NW - 1), u64)  # valid bits of the last word, 1..64
                    tail = ((u64(1) << (vb - u64(1))) << u64(1)) - u64(1)
                    for r in range(y0, y1):
                        # (words past the segment's width: background)
                        for k in range(dst.shape[1] // DW):
                            bits = u64(0)
                            if k < NW - 1:
                                bits = bf[borg + r * NW + k]
                            elif k == NW - 1:
                                bits = bf[borg + r * NW + k] & tail
                            if ti.static(PACKED):
                                dst[Y + r, k] = bits
                            else:
                                for j in ti.static(range(8)):
                                    dst[Y + r, 8 * k + j] = spread_bits((bits >> sw.k64(8 * j)) & sw.k64(0xFF))

            ret = 0  # the component count (with LABEL), -1 on a near tie
            if ti.static(LABEL):
                label_all(dst, runs, out, out, fld(c0, 12, 1), False)
                ret = out[0, 0]
            if tie[0] != 0:
                ret = -1
            return ret

        return fused

    @functools.lru_cache(maxsize=None)
    def fused(box: bool, mode: int, label: bool, packed: bool = False):
        return make_fused(box, mode, label, packed)

    return types.SimpleNamespace(fused=fused, read_hist=read_hist)


_STATE = {"cap": 0, "kernels": None}


def _kernels_for(need: int):
    """Kernels whose scratch holds ``need`` grey elements (capacity grows by doubling; call under LOCK)."""
    cap = max(_STATE["cap"], _MIN_CAPACITY)
    while cap < need:
        cap *= 2
    if _STATE["kernels"] is None or cap != _STATE["cap"]:
        _STATE["cap"] = cap
        _STATE["kernels"] = _kernels(cap)
    return _STATE["kernels"]


# ------------------------------------------------------------------ public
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


@functools.lru_cache(maxsize=256)
def _plan(shapes, closes, rows, opts, label_d, nthreads):
    """``(seg, need, c0 without the phase, c1)`` of a launch (see :func:`_run`); ``seg`` is the
    template of the kernel's per-segment argument: per row the 256-entry threshold table, then
    ``Y, H, W, cr, cc, t given, wsimd, t used``."""
    sm, sr, sc, er, ec, mode, factor, tfix = opts
    ns = len(shapes)
    nb = max(1, min(nthreads, _MAX_BANDS // ns))
    seg = np.zeros((ns, 256 + 8), np.int64)
    rbx = nex = 0
    for s, ((h, w), (cr, cc), y) in enumerate(zip(shapes, closes, rows)):
        wsimd = w - w % _blur_simd_block() if sm == 2 else 0
        seg[s, :256] = _mean_table(factor, h * w) if mode == 1 else _otsu_table(factor) if mode == 2 else 0
        seg[s, 256:] = (y, h, w, cr, cc, tfix, wsimd, 0)
        rbx = max(rbx, (h + nb - 1) // nb + 2 * _halo(sm, sr, er, cr))
        nex = max(nex, _elems(w))
    bands = ns * nb
    need = max(bands * (4 * rbx * nex + nex + _pad()), 4 * bands * (3 * nex + 2 * _pad()))
    c0 = nb | ns << 4 | sm << 8 | (label_d or 0) << 12 | rbx << 16 | nex << 32
    seg.flags.writeable = False
    magic = box_magic(sr * sc) if sm == 2 else 0
    return seg, need, c0, sr | sc << 8 | er << 16 | ec << 24 | magic << 32


def _run(src, dst, shapes, closes, rows, opts, label_d, packed=False):
    """One launch of the fused kernel over the segments ``shapes`` (``(h, w)`` at rows ``rows`` of
    ``src`` / ``dst``), closing sizes ``closes``; then, on an Otsu near tie, the exact levels and a
    second launch.  ``label_d``: None (no labelling) or the labelling's ``d`` (1: 8-connected).
    ``packed``: ``dst`` words hold 64 pixels (one bit each), else 8 (a byte each).
    Returns ``(ts, count)``: the thresholds used and the component count (0 without labelling);
    call under LOCK."""
    template, need, c0, c1 = _plan(tuple(shapes), tuple(closes), tuple(rows), opts, label_d, _nbands())
    seg = _SEG.get(len(shapes))
    if seg is None:  # (one buffer per segment count, reused: the launch then keeps its address)
        seg = _SEG[len(shapes)] = np.empty_like(template)
    np.copyto(seg, template)
    k = _kernels_for(need)
    fused = k.fused(opts[0] == 2, opts[5], label_d is not None, packed)
    if label_d is None:
        runs, out = _NO_RUNS, _NO_OUT
    else:
        sc = _LabelScratch.fit(dst.shape[0], dst.shape[1] * _pixels_per_word(packed))
        runs, out = sc.runs, sc.out
    count = int(launch(fused, src, dst, seg, runs, out, c0 | 3 << 10, c1))
    if count < 0:  # an Otsu near tie: decide those levels exactly, then make the masks with them
        hist = np.empty(len(shapes) * 256, np.int64)
        launch(k.read_hist, hist)
        factor = opts[6]
        for s in range(len(shapes)):
            if seg[s, 263] < 0:
                seg[s, 263] = min(max(math.floor(factor * otsu_level(hist[256 * s : 256 * (s + 1)])), 0), 255)
        seg[:, 261] = seg[:, 263]
        count = int(launch(fused, src, dst, seg, runs, out, c0 | 2 << 10, c1))
    return seg[:, 263].tolist(), count


def _pixels_per_word(packed: bool) -> int:
    """Pixels in one uint64 word of the kernel's output: 64 bits with ``packed``, else 8 bytes."""
    return 64 if packed else 8


_SEG = {}  # segment count -> the kernel's per-segment argument (filled from _plan's template; use under LOCK)
_NO_RUNS = np.zeros((1, 8), np.int32)  # the labelling's arguments when it is not compiled in
_NO_OUT = np.zeros((1, 5), np.int32)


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
        64 pixels a word (in ``detect()`` at 640, kernel profiler means: pass 2 0.250 instead of
        0.314 ms, the labelling 0.181 instead of 0.230).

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


class PackedMask:
    """A binary mask stored one bit per pixel, as :func:`candidate_regions` with ``packed=True``
    returns it.

    The mask is rows ``y0 .. y0 + h - 1`` and columns ``x0 .. x0 + w - 1`` (``shape = (h, w)``)
    of ``words``, a 2-D uint64 array in which bit ``k`` of word ``j`` of a row is pixel ``64 j +
    k``.  ``mask[r0:r1, c0:c1]`` is the sub-mask (no copy, as for an ndarray) and
    ``np.asarray(mask)`` the (h, w) uint8 0 / 255 image (:meth:`bits` the 0 / 1 one), unpacked on
    demand: unpack only the crops you need.

    Examples
    --------
    >>> import numpy as np
    >>> words = np.array([[0b1011], [1 << 63]], np.uint64)
    >>> m = PackedMask(words, 0, 0, (2, 64))
    >>> np.asarray(m[:, :4]).tolist(), np.asarray(m[1:, 62:]).tolist(), m[:1, :3].bits().tolist()
    ([[255, 255, 0, 255], [0, 0, 0, 0]], [[0, 255]], [[1, 1, 0]])
    """

    __slots__ = ("words", "y0", "x0", "shape")

    def __init__(self, words: np.ndarray, y0: int, x0: int, shape):
        self.words, self.y0, self.x0, self.shape = words, y0, x0, (int(shape[0]), int(shape[1]))

    def __getitem__(self, key) -> "PackedMask":
        try:
            rows, cols = key
            r0, r1, rstep = rows.indices(self.shape[0])
            c0, c1, cstep = cols.indices(self.shape[1])
        except (TypeError, ValueError, AttributeError):
            rstep = None
        if rstep != 1 or cstep != 1:
            raise TypeError(f"a PackedMask takes [rows, cols] slices with step 1, got {key!r}")
        return PackedMask(self.words, self.y0 + r0, self.x0 + c0, (max(r1 - r0, 0), max(c1 - c0, 0)))

    def bits(self) -> np.ndarray:
        """The (h, w) uint8 mask of 0 / 1 (a view into a fresh array): what a mask is for OpenCV
        (``findContours`` takes any nonzero value), without :meth:`__array__`'s scaling to 255."""
        h, w = self.shape
        if h == 0 or w == 0:
            return np.zeros((h, w), np.uint8)
        j0, j1 = self.x0 // 64, -(-(self.x0 + w) // 64)
        # little-endian words: byte k of a word holds pixels 8 k .. 8 k + 7, lowest bit first
        b = np.unpackbits(self.words[self.y0 : self.y0 + h, j0:j1].view(np.uint8), axis=1, bitorder="little")
        return b[:, self.x0 - 64 * j0 : self.x0 - 64 * j0 + w]

    def __array__(self, dtype=None, copy=None):
        out = self.bits()
        out *= 255
        return out if dtype is None else out.astype(dtype)

    def __repr__(self) -> str:
        return f"PackedMask(shape={self.shape})"
