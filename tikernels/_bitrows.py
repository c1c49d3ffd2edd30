"""Binary morphology on bit rows (64 pixels a ``u64`` word) for the candidate kernel's pass 2.

Thresholding commutes with flat min/max (``max > t`` iff some pixel ``> t``), so
``closing(D) > t`` is the binary closing of ``D > t``: pass 2 of the fused kernel
(:mod:`tikernels._candidates_kernel`) packs ``D > t`` into bit rows and closes them
with ``|`` and ``&`` over windows grown by doubling spans instead of grey min/max
(faster: docs/studies/kernel-candidates.md).  :func:`funcs` builds the helpers on one
bit-row field; nothing here imports taichi at module import time.
"""

# (no "from __future__ import annotations": Taichi reads the annotations at run time)

import types

from ._runtime import ti_module
from ._swar import HI, LANES, LO7, _macro
from ._swar import funcs as _swar_funcs

__all__ = ["funcs"]

ONES = 0xFFFFFFFFFFFFFFFF


def funcs(bf) -> types.SimpleNamespace:
    """``bit_rows`` (a ``ti.func`` on the ``u64`` field ``bf``), ``pack_bits`` and ``spread_bits``.

    ``bit_rows`` and the ``bit_shift_op`` it calls have one call site each: Taichi transforms a
    ``ti.func`` again at every call site, which costs first-call time.
    """
    ti = ti_module()
    sw = _swar_funcs(LANES)
    u64 = ti.u64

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

    return types.SimpleNamespace(bit_rows=bit_rows, pack_bits=pack_bits, spread_bits=spread_bits)
