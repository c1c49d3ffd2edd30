"""The fused candidate kernel: the paper's Fig. 6 chain for up to ``MAX_SEGMENTS`` images in
one launch, optionally followed by their labelling.

* The images ("segments") lie in one buffer, one row apart, each with its own
  height, width, closing size and threshold; every band of rows belongs to
  one segment and clips its windows to that segment's rows, so each is
  processed as an image of its own.
* One launch, two top-level loops (Taichi puts a barrier between them), one
  band of rows per thread and segment in each: ``segments * bands * 512``
  iterations, because Taichi cuts a loop into one contiguous chunk per thread
  of at least 512; band ``b`` is band ``b // segments`` of segment ``b %
  segments``, so that every thread's chunk holds one band of each segment
  (segment-major bands left one thread the whole first image:
  docs/studies/kernel-candidates.md).
  Pass 1 (:func:`_band_chain`) takes the band through the grey chain in
  per-band scratch (recomputing the few halo rows it needs from its
  neighbours' rows), writes ``D`` and the band's integer statistic (sum, or
  histogram for Otsu).  Between the passes each segment's ``t`` is computed
  once from its bands' statistics
  (:func:`tikernels._candidates_thresholds._segment_threshold`; and the row
  after the segment is cleared); pass 2 (:func:`_band_mask`) makes the band's
  mask.  With labelling, the passes of :mod:`tikernels._labeling` (one
  parallel loop) follow on the whole buffer: no component crosses a
  background row.  Integer statistics: results do not depend on the thread
  count.
* Grey rows are ``LANES``-pixel ``u8`` vectors whose max LLVM turns into SSE
  byte max; erosions are complemented dilations; windows grow by one-pixel
  shift steps, S(1,5) in one pass (see :mod:`tikernels._swar`).
* ``opening(S) then closing(S)`` is ``E(D(D(E(x))))``; the two dilations merge
  into one with a ``(2r-1) x (2c-1)`` rectangle anchored at twice the anchor
  (exact with replicated borders: composing clipped windows on a rectangle
  clips the summed window).
* Pass 2 works on bit rows, 64 pixels a word (:mod:`tikernels._bitrows`); with
  ``packed`` it leaves the masks as those words (:class:`tikernels.PackedMask`) and the
  labelling reads them directly, instead of spreading each bit to a byte.
* ``t``: mean mode counts the entries of a table of sums it has passed, Otsu
  finds the level in float64 and flags near ties for Python
  (:mod:`tikernels._candidates_thresholds`).
* The launch parameters (bands, segments, strides, element sizes...) are
  bit-packed into two i64 arguments: :mod:`tikernels._candidates_params`.

Each pass is a ``ti.func`` with ``ti.template()`` parameters called at one site:
template arguments are passed by reference, so the kernel Taichi builds is the
one it built when the passes were written inline in the kernel.
"""

# (no "from __future__ import annotations": Taichi reads the kernel annotations at run time)

import functools
import types

from ._bitrows import funcs as _bit_funcs
from ._candidates_params import param
from ._candidates_thresholds import _segment_threshold
from ._labeling import label_kernels as _label_kernels
from ._runtime import on_runtime_thread, ti_module
from ._swar import LANES, _macro, funcs

__all__ = ["MAX_SEGMENTS", "kernels"]

MAX_SEGMENTS = 8  # images per launch of candidate_regions
_MAX_BANDS = 16  # bands per launch, all segments together (rows of the sub-histogram field)

# the chain's grey morphology ops on band regions: (source region, destination region, is max),
# packed as src | dst << 2 | max << 4; op 7 is D = |A - B| -> 1 (see _band_chain)
_OPS = [(0, 1, 0), (1, 0, 1), (0, 1, 0),  # S = E(D(E(x))) by (sr, sc), the two dilations merged
        (1, 2, 0), (1, 3, 1), (2, 0, 1), (3, 2, 0),  # A1 = E(S), B1 = D(S), A = D(A1), B = E(B1)
        (0, 0, 0)]  # (D)


def _halo(smooth, sr, er, cr):
    """Vertical reach (rows, an upper bound for both sides) of pass 1 around a band."""
    reach = 2 * (er - 1) + 2 * (cr - 1)
    if smooth == 1:
        reach += 4 * (sr - 1)
    elif smooth == 2:
        reach += sr - 1
    return reach + 1


def _pixels_per_word(packed: bool) -> int:
    """Pixels in one uint64 word of the kernel's output: 64 bits with ``packed``, else 8 bytes."""
    return 64 if packed else 8


# ------------------------------------------------- compile-time helpers (plain Python)
@_macro
def band_rows(seg, b, NS, NB, BAND, sr, er, smooth, box):
    """``s, Y, H, W, cr, NE, HALO, RB, y0, y1, org, m0, m1, g0, g1`` of band b: its segment and
    that segment's row, size and closing height, its rows y0..y1 - 1, the rows m0..m1 - 1 of
    the dilated D and g0..g1 - 1 of D it needs, its scratch layout (both passes)."""
    from taichi.lang.impl import subscript

    ti = ti_module()
    sw = funcs(LANES)
    i32 = ti.i32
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


# ------------------------------------------------------------------ scratch fields
def _fields(vcap: int) -> types.SimpleNamespace:
    """The kernels' scratch fields for ``vcap`` grey elements (build on the runtime's thread)."""
    ti = ti_module()
    fb = ti.FieldsBuilder()
    vf = ti.Vector.field(LANES, ti.u8)  # grey rows: 4 regions + a row buffer per band
    fb.dense(ti.i, vcap).place(vf)
    v16 = ti.Vector.field(LANES, ti.u16)  # box-filter sums, 3 * NE + 2 * PAD elements per band
    fb.dense(ti.i, vcap // 4).place(v16)
    hist = ti.field(ti.i32)  # 8 interleaved sub-histograms per band (breaks store-to-load chains)
    fb.dense(ti.ij, (_MAX_BANDS * 8, 256)).place(hist)
    hm = ti.field(ti.i64)  # merged histogram of each segment (integer atomics: independent of the thread count)
    fb.dense(ti.i, MAX_SEGMENTS * 256).place(hm)
    total = ti.field(ti.i64)  # sum of D, per segment
    fb.dense(ti.i, MAX_SEGMENTS).place(total)
    tie = ti.field(ti.i32)  # "some segment's Otsu level is a near tie" (the t's are in seg[:, 263])
    fb.dense(ti.i, 1).place(tie)
    bf = ti.field(ti.u64)  # bit rows (64 pixels a word): 2 regions + a row buffer per band
    fb.dense(ti.i, vcap).place(bf)
    fb.finalize()
    return types.SimpleNamespace(vf=vf, v16=v16, hist=hist, hm=hm, total=total, tie=tie, bf=bf)


# ------------------------------------------------------------------ the passes (ti.func)
def _diff_stats(f, MODE):
    """``D = |A - B|`` (eq. 5) of band b's rows g0..g1 - 1 into region 1, and the band's
    statistics of D (sum, Otsu histogram) from its own rows y0..y1 - 1."""
    ti = ti_module()
    sw = funcs(LANES)
    T = ti.template()
    L = LANES
    i32, i64, u8 = ti.i32, ti.i64, ti.u8
    vf, hist, hm, total = f.vf, f.hist, f.hm, f.total

    @ti.func
    def diff_stats(b: T, s: T, W: T, NE: T, RB: T, org: T, y0: T, y1: T, g0: T, g1: T):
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
                        if e < NE - 1:  # a whole element: unrolled (docs/studies/kernel-candidates.md)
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

    return diff_stats


def _band_chain(f, BOX, MODE):
    """Pass 1 for band b: the grey chain S -> A, B -> D on the band's rows and their halo, the
    rows each step must produce worked out from the end of the chain backwards (clipped)."""
    ti = ti_module()
    sw = funcs(LANES)
    T = ti.template()
    i32 = ti.i32
    PAD = sw.PAD
    vf, v16 = f.vf, f.v16
    OPS = ti.Vector([s | d << 2 | m << 4 for s, d, m in _OPS], dt=i32)
    diff_stats = _diff_stats(f, MODE)

    @ti.func
    def band_chain(b: T, src: T, seg: T, c0: T, c1: T, NS: T, NB: T, BAND: T, NEX: T, sr: T, er: T, smooth: T):
        s, Y, H, W, cr, NE, HALO, RB, y0, y1, org, m0, m1, g0, g1 = band_rows(
            seg, b, NS, NB, BAND, sr, er, smooth, BOX)  # region k row r at org + k * RB * NE + r * NE
        sc = param(c0, c1, "sc")
        ec = param(c0, c1, "ec")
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
            sw.box_rows(src, Y, s0, s1, H, W, sr, sc, wsimd, param(c0, c1, "magic"), v16,
                        b * (3 * NEX + 2 * PAD), vf, org + RB * NE, NE)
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
                diff_stats(b, s, W, NE, RB, org, y0, y1, g0, g1)

    return band_chain


def _band_mask(f, brows, BOX, PACKED):
    """Pass 2 for band b: ``mask = closing(D, close) > t``, the binary closing of ``D > t`` on
    bit rows, written to ``dst`` as bits (``PACKED``) or bytes."""
    ti = ti_module()
    sw = funcs(LANES)
    T = ti.template()
    i32, u64 = ti.i32, ti.u64
    LW = LANES // 8
    DW = 64 // _pixels_per_word(PACKED)  # dst words per 64 pixels
    vf, bf = f.vf, f.bf
    bit_rows, pack_bits, spread_bits = brows.bit_rows, brows.pack_bits, brows.spread_bits

    @ti.func
    def band_mask(b: T, seg: T, dst: T, NS: T, NB: T, BAND: T, BB: T, sr: T, er: T, smooth: T):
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

    return band_mask


# ------------------------------------------------------------------ the kernels
def _make_fused(f, brows, BOX, MODE, LABEL, PACKED):
    """The fused kernel for smoothing "box" (BOX) or "morph"/"none", threshold mode MODE (0, 1, 2),
    (LABEL) the labelling of the whole output after the maps, and (PACKED) the masks written one
    bit per pixel (``dst`` words of 64 pixels, as pass 2 makes them) instead of one byte.

    Each combination is its own compiled kernel carrying only its code: a
    process's first call pays Python's AST transform and LLVM's code
    generation (the offline cache holds LLVM IR) for that variant only.
    """
    ti = ti_module()
    sw = funcs(LANES)
    L = LANES
    PAD = sw.PAD
    u64, u8, i32, i64 = ti.u64, ti.u8, ti.i32, ti.i64
    nd2 = ti.types.ndarray(dtype=u64, ndim=2)  # (H, W64 / 8) output words
    px2 = ti.types.ndarray(dtype=ti.types.vector(L, u8), ndim=2)  # (H, W64 / L) grey elements
    runs_t = ti.types.ndarray(dtype=ti.types.vector(8, i32), ndim=1)  # the labelling's scratch
    i32_2d = ti.types.ndarray(dtype=i32, ndim=2)  # the labelling's output
    hm, total, tie = f.hm, f.total, f.tie
    label_all = _label_kernels(PACKED).label_all if LABEL else None
    band_chain = _band_chain(f, BOX, MODE)
    segment_threshold = _segment_threshold(f, MODE)
    band_mask = _band_mask(f, brows, BOX, PACKED)

    @ti.kernel
    def fused(src: px2, dst: nd2, seg: ti.types.ndarray(dtype=i64, ndim=2), runs: runs_t, out: i32_2d,
              c0: i64, c1: i64) -> i32:
        # c0, c1: the launch parameters (PARAMS); seg[s]: the threshold table (256), then Y, H, W,
        # cr, cc, t given (fixed, or the second launch's), wsimd, t used (written)
        NB = param(c0, c1, "NB")
        NS = param(c0, c1, "NS")
        smooth = param(c0, c1, "smooth")
        phase = param(c0, c1, "phase")
        RBX = param(c0, c1, "RBX")
        NEX = param(c0, c1, "NEX")
        sr = param(c0, c1, "sr")
        er = param(c0, c1, "er")
        # uniform band strides (every segment's band layout fits in them; mirrors _plan)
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
                band_chain(b, src, seg, c0, c1, NS, NB, BAND, NEX, sr, er, smooth)

        # ------------------------------------- thresholds (serial, once per segment)
        ti.loop_config(serialize=True)
        for s in range(NS):
            segment_threshold(s, seg, dst, phase)

        # ---------------- pass 2: mask = closing(D, close) > t = binary closing of (D > t)
        for it in range(NS * NB * 512):
            if it % 512 == 0 and tie[0] == 0:  # (a near tie: Python relaunches with the t)
                b = it // 512
                band_mask(b, seg, dst, NS, NB, BAND, BB, sr, er, smooth)

        ret = 0  # the component count (with LABEL), -1 on a near tie
        if ti.static(LABEL):
            label_all(dst, runs, out, out, param(c0, c1, "d"), False)
            ret = out[0, 0]
        if tie[0] != 0:
            ret = -1
        return ret

    return fused


@functools.lru_cache(maxsize=None)
@on_runtime_thread  # builds fields: only on the runtime's thread
def kernels(vcap: int) -> types.SimpleNamespace:
    """Scratch fields for ``vcap`` grey elements, and the kernels on them: ``fused(box, mode,
    label, packed=False)`` (each variant compiled on first use) and ``read_hist`` (the merged
    histograms, for Otsu near ties)."""
    ti = ti_module()
    f = _fields(vcap)
    brows = _bit_funcs(f.bf)
    hm = f.hm

    @ti.kernel
    def read_hist(out: ti.types.ndarray(dtype=ti.i64, ndim=1)):
        for v in range(out.shape[0]):
            out[v] = hm[v]

    @functools.lru_cache(maxsize=None)
    def fused(box: bool, mode: int, label: bool, packed: bool = False):
        return _make_fused(f, brows, box, mode, label, packed)

    return types.SimpleNamespace(fused=fused, read_hist=read_hist)
