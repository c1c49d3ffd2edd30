"""Row-level building blocks (``ti.func``) shared by the morphology and candidate kernels.

Layout
------
Grey rows live in a ``ti.Vector.field(64, u8)``: one *element* = 64
consecutive pixels of a row.  Min/max of two elements is written as
``ti.select(a < b, b, a)`` on 64 ``u8`` lanes, which LLVM's SLP vectoriser
turns into AVX2 byte max instructions (``ti.max``/``ti.min`` on u8 would
abort the process).  Measured on this CPU: 3-8 cycles per element for a
horizontal step, against ~25 for byte-lane SWAR in ``u64`` words and ~35 for
a bit-sliced layout.  Images enter and leave kernels as ``(H, W/64)``
ndarrays (zero-copy views of a uint8 image with ``W % 64 == 0``): read as
``vector(64, u8)`` (fast loads) and written as ``vector(8, u64)`` words via
:func:`to64` (stores into ``vector(64, u8)`` ndarrays were 5x slower).
Binary rows use one ``u64`` per 64 pixels (pixel ``x`` = bit ``x % 64``).

Morphology
----------
A flat ``kr x kc`` rectangle anchored at ``(ac, ar)`` with replicated
borders is the min/max over the window clipped to the image.  Only max is
coded: an erosion is ``255 - dilate(255 - x)`` (an XOR on load and store).
For a max, clipping the window is the same as padding with 0, so each output
row is:

1. *vertical*: the max over the clipped rows ``r - ar .. r - ar + kr - 1``
   into a row buffer framed by zero elements (lanes past ``W`` zeroed too);
2. *horizontal*: ``kc - 1 - ac`` steps ``m = max(m, m shifted left by 1)``
   (processing elements left to right, in place) then ``ac`` steps with
   ``m shifted right by 1`` (right to left), including the padding elements.

Only two shuffles (shift by one pixel each way) are compiled, so every size
shares one kernel; the step count is linear in ``kc``, which for the small
windows used here beats a logarithmic scheme needing more shuffle variants
(each costs ~1 s of cold compile time).  Nothing here imports taichi at module
import time: :func:`funcs` builds the ``ti.func`` objects on first use.
"""

# (no "from __future__ import annotations": Taichi reads the annotations at run time)

import functools
import types

from ._runtime import ti_module

__all__ = ["funcs"]

HI = 0x8080808080808080
LO7 = 0x7F7F7F7F7F7F7F7F


@functools.lru_cache(maxsize=None)
def funcs():
    """Build (once) and return a namespace of the ``ti.func`` helpers."""
    ti = ti_module()
    u64 = ti.u64

    @ti.func
    def sh(n):
        return ti.cast(n, u64)

    # ------------------------------------------------------- lane arithmetic
    @ti.func
    def ge_hi(x, y):
        """0x80 in each byte lane where x >= y (unsigned), else 0; no borrows across lanes."""
        t = (x | u64(HI)) - (y & u64(LO7))
        return ((x & ~y) | (~(x ^ y) & t)) & u64(HI)

    @ti.func
    def hi_to_mask(g):
        """0x80 per lane -> 0xFF per lane."""
        return (g << u64(1)) - (g >> u64(7))

    # ------------------------------------------------------------ u8 lanes
    u8 = ti.u8

    @ti.func
    def to64(v):
        """vector(64, u8) -> vector(8, u64), pixel k = byte k % 8 of word k // 8.

        Cheap (~7 cycles) when v was just loaded: LLVM sees a reinterpretation.
        On a computed vector it measured ~10x slower, so results are stored
        as u8 elements first and converted on the way out.
        """
        return ti.Vector([
            ti.cast(v[8 * j], u64) | (ti.cast(v[8 * j + 1], u64) << u64(8))
            | (ti.cast(v[8 * j + 2], u64) << u64(16)) | (ti.cast(v[8 * j + 3], u64) << u64(24))
            | (ti.cast(v[8 * j + 4], u64) << u64(32)) | (ti.cast(v[8 * j + 5], u64) << u64(40))
            | (ti.cast(v[8 * j + 6], u64) << u64(48)) | (ti.cast(v[8 * j + 7], u64) << u64(56))
            for j in ti.static(range(8))])

    @ti.func
    def vmax8(a, b):
        return ti.select(a < b, b, a)

    @ti.func
    def fwd1(a, n):
        """Element a seen one pixel to the right (lane k = pixel k + 1); n = next element."""
        return ti.Vector([a[k] for k in ti.static(range(1, 64))] + [n[0]])

    @ti.func
    def bwd1(a, p):
        """Element a seen one pixel to the left (lane k = pixel k - 1); p = previous element."""
        return ti.Vector([p[63]] + [a[k] for k in ti.static(range(63))])

    @ti.func
    def zeros8():
        return ti.Vector.zero(u8, 64)

    @ti.func
    def lanes():
        return ti.Vector([k for k in ti.static(range(64))])

    @ti.func
    def gt_bits(w, T1):
        """Bit k of the result = (pixel k of the element of words w >= T1 byte); T1 = (t + 1) * 0x0101..01.

        Byte-lane SWAR on the 8 words plus a multiply gathering the 8 lane high
        bits of each word (packing u8 compare lanes into bits measured 2.5x slower).
        """
        g = ge_hi(w, T1)
        acc = u64(0)
        for j in ti.static(range(8)):
            acc |= (((g[j] >> u64(7)) * u64(0x0102040810204080)) >> u64(56)) << u64(8 * j)
        return acc

    @ti.func
    def sum8(v):
        """Sum of the 64 lanes."""
        # a pairwise tree (Matrix.sum would unroll a 64-iteration static loop)
        a = ti.Vector([ti.cast(v[k], ti.i32) + ti.cast(v[k + 32], ti.i32) for k in ti.static(range(32))])
        b = ti.Vector([a[k] + a[k + 16] for k in ti.static(range(16))])
        c = ti.Vector([b[k] + b[k + 8] for k in ti.static(range(8))])
        d = ti.Vector([c[k] + c[k + 4] for k in ti.static(range(4))])
        return d[0] + d[1] + d[2] + d[3]

    @ti.func
    def buf_elems(W, kc, ac):
        """Elements of a row buffer for width W, window kc, anchor ac (see :func:`morph_rows`)."""
        return ((W + 63) >> 6) + ti.max((ac + 63) >> 6, 1) + ti.max((kc - 1 - ac + 63) >> 6, 1) + 2

    @ti.func
    def morph_rows(V: ti.template(), sb, srs, db, drs, r0, r1, H, W, kr, kc, ar, ac, is_max, pb):
        """Rows r0..r1-1 of erode / dilate (is_max) by a kr x kc rectangle anchored at (ac, ar).

        The window of output pixel (r, x) is rows ``r - ar .. r - ar + kr - 1``,
        columns ``x - ac .. x - ac + kc - 1``, clipped to the image (OpenCV's
        ``BORDER_REPLICATE``; OpenCV's own anchor is ``(kc // 2, kr // 2)``).
        Source row y element e is ``V[sb + y * srs + e]``, output row r goes to
        ``V[db + r * drs:]``; ``V[pb:]`` is the row buffer (:func:`buf_elems`
        elements).  (Fusing two steps per pass in registers measured no faster:
        the steps are bound by the shuffle and max, not by loads and stores.)
        """
        xm = ti.select(is_max != 0, u8(0), u8(255))
        NE = (W + 63) >> 6
        lane = lanes()
        lastn = W - 64 * (NE - 1)
        PL = ti.max((ac + 63) >> 6, 1)
        fw = kc - 1 - ac
        PR = ti.max((fw + 63) >> 6, 1)
        I0 = pb + 1 + PL  # [pb]: zero, left padding, interior, right padding, zero
        e0 = pb + 1
        e1 = I0 + NE
        zero = zeros8()
        for r in range(r0, r1):
            ya = ti.max(r - ar, 0)
            yb = ti.min(r - ar + kr - 1, H - 1)
            for e in range(pb, I0):
                V[e] = zero
            for e in range(NE):
                v = V[sb + ya * srs + e] ^ xm
                for y in range(ya + 1, yb + 1):
                    v = vmax8(v, V[sb + y * srs + e] ^ xm)
                V[I0 + e] = v
            V[I0 + NE - 1] = ti.select(lane < lastn, V[I0 + NE - 1], zero)
            for e in range(I0 + NE, I0 + NE + PR + 1):
                V[e] = zero
            # forward steps (window grows to the right), left to right, in place; the right padding
            # stays zero (it only sees padding), the left padding element is needed by later
            # backward steps and is updated too
            for _ in range(fw):
                for e in range(e0, e1):
                    a = V[e]
                    V[e] = vmax8(a, fwd1(a, V[e + 1]))
            # backward steps (window grows to the left), right to left, in place
            for _ in range(ac):
                for i in range(e1 - e0):
                    e = e1 - 1 - i
                    a = V[e]
                    V[e] = vmax8(a, bwd1(a, V[e - 1]))
            for e in range(NE):
                V[db + r * drs + e] = V[I0 + e] ^ xm

    u16 = ti.u16

    @ti.func
    def lane_at(v, i):
        """Lane i (run-time, 0..63) of a 64-lane vector (static selects: no dynamic indexing)."""
        x = v[0]
        for k in ti.static(range(1, 32)):
            if i == k:
                x = v[k]
        for k in ti.static(range(32, 64)):
            if i == k:
                x = v[k]
        return x

    @ti.func
    def box_rows(src: ti.template(), r0, r1, H, W, kr, kc, wsimd, T: ti.template(), tb,
                 dst: ti.template(), DND: ti.template(), db, drs):
        """Rows r0..r1-1 of OpenCV's uint8 box mean (``cv2.blur``, BORDER_REPLICATE), rows*cols <= 256.

        OpenCV 5.1 ``ColumnSum<ushort, uchar>`` (box_filter.simd.hpp), used for
        ``n = kr * kc <= 256``: ``scale = floor(2^23 / n)``, ``delta = n // 2``;
        if ``frac(2^23 / n) < 0.5`` then ``delta += 1`` else ``scale += 1``;
        result ``(sum + delta) * scale >> 23``.  ``frac < 0.5`` is decided
        exactly as ``2 * (2^23 mod n) < n`` (the double OpenCV computes cannot
        land on the other side of 0.5).  The only overflow (``n = 2``, sum 510,
        value 256) is saturated to 255 by OpenCV's SIMD body but wraps to 0 in
        its scalar tail, the pixels ``x >= wsimd``.

        Sums are 64-lane u16 vectors: the vertical sum over the replicated rows
        goes to a row framed by replicated elements; the horizontal sum adds
        the row shifted by one pixel at a time (``kc - 1`` shifts, replicated
        border pixels counted as often as OpenCV counts them).  ``src`` is an
        (H, NE) ndarray of 64-pixel u8 elements; ``T[tb:]`` is a u16 element
        field with ``3 * NE + 12`` elements of room; output row r goes to
        ``dst[r, :]`` as words (DND, an ndarray) or ``dst[db + r * drs:]``
        (u8 element field).
        """
        NE = (W + 63) >> 6
        ar = kr // 2
        ac = kc // 2
        fw = kc - 1 - ac
        n = kr * kc
        scale = ti.i64(1 << 23) // n
        delta = ti.i64(n // 2)
        if 2 * (ti.i64(1 << 23) % n) < n:
            delta += 1
        else:
            scale += 1
        lane = lanes()
        lastn = W - 64 * (NE - 1)
        PL = ti.max((ac + 63) >> 6, 1)
        PR = ti.max((fw + 63) >> 6, 1)
        V0 = tb + PL  # original row with PL / PR replicated elements around it
        X0 = tb + PL + NE + PR + PL  # working copy, same framing
        S0 = X0 + NE + PR  # accumulated sums (NE elements)
        sh32 = ti.cast(scale >> 12, ti.u32)
        sl32 = ti.cast(scale & 4095, ti.u32)
        de32 = ti.cast(delta, ti.u32)
        for r in range(r0, r1):
            for e in range(NE):
                acc = ti.Vector.zero(u16, 64)
                for i in range(kr):
                    acc += ti.cast(src[ti.min(ti.max(r - ar + i, 0), H - 1), e], u16)
                T[V0 + e] = acc
                T[S0 + e] = acc
            first = T[V0][0]
            lastv = lane_at(T[V0 + NE - 1], lastn - 1)
            T[V0 + NE - 1] = ti.select(lane < lastn, T[V0 + NE - 1], ti.Vector([lastv for _ in ti.static(range(64))]))
            for e in range(PL):
                T[V0 - 1 - e] = ti.Vector([first for _ in ti.static(range(64))])
            for e in range(PR):
                T[V0 + NE + e] = ti.Vector([lastv for _ in ti.static(range(64))])
            for d in range(2):
                steps = fw
                if d == 1:
                    steps = ac
                for e in range(-PL, NE + PR):
                    T[X0 + e] = T[V0 + e]
                for _ in range(steps):
                    if d == 0:
                        for e in range(NE):
                            a = T[X0 + e]
                            nx = T[X0 + e + 1]
                            sft = ti.Vector([a[k] for k in ti.static(range(1, 64))] + [nx[0]])
                            T[X0 + e] = sft
                            T[S0 + e] = T[S0 + e] + sft  # not +=: that would be an atomic add
                    else:
                        for i in range(NE):
                            e = NE - 1 - i
                            a = T[X0 + e]
                            pv = T[X0 + e - 1]
                            sft = ti.Vector([pv[63]] + [a[k] for k in ti.static(range(63))])
                            T[X0 + e] = sft
                            T[S0 + e] = T[S0 + e] + sft  # not +=: that would be an atomic add
            for e in range(NE):
                # (sum + delta) * scale >> 23 needs 39 bits: split scale = sh * 2^12 + sl so that
                # floor((x * sh * 2^12 + x * sl) / 2^23) = (x * sh + (x * sl >> 12)) >> 11 in u32 lanes
                xs = ti.cast(T[S0 + e], ti.u32) + de32
                v = (xs * sh32 + ((xs * sl32) >> ti.u32(12))) >> ti.u32(11)
                if n == 1:
                    v = ti.cast(T[S0 + e], ti.u32)
                x = lane + 64 * e
                v = ti.select(v > ti.u32(255), ti.select(x < wsimd, ti.u32(255), ti.u32(0)), v)
                o = ti.cast(v, u8)
                if ti.static(DND):
                    dst[r, e] = to64(o)
                else:
                    dst[db + r * drs + e] = o

    # ------------------------------------------------------ binary row ops
    @ti.func
    def bin_vpad(S: ti.template(), sb, srs, ya, yb, P: ti.template(), pb, NBK, W, kc, ac, is_or):
        """Bit row P[pb:] = (OR | AND over rows ya..yb) shifted right by ac pixels, replicated."""
        qa = ac >> 6
        ra = sh(ac & 63)
        shl = u64(63) - ra
        prev = u64(0)
        for j in range(NBK):
            v = S[sb + ya * srs + j]
            for y in range(ya + 1, yb + 1):
                x = S[sb + y * srs + j]
                v = ti.select(is_or != 0, v | x, v & x)
            P[pb + j + qa] = ((prev >> u64(1)) >> shl) | (v << ra)
            prev = v
        P[pb + NBK + qa] = (prev >> u64(1)) >> shl
        if ac > 0:
            rep = u64(0) - ((P[pb + qa] >> ra) & u64(1))
            for w in range(qa):
                P[pb + w] = rep
            lm = (u64(1) << ra) - u64(1)
            P[pb + qa] = (P[pb + qa] & ~lm) | (rep & lm)
        e = W + ac
        npw = (W + kc - 1 + 63) >> 6
        if e < npw * 64:
            s = e - 1
            rep = u64(0) - ((P[pb + (s >> 6)] >> sh(s & 63)) & u64(1))
            we = e >> 6
            lm = (u64(1) << sh(e & 63)) - u64(1)
            P[pb + we] = (P[pb + we] & lm) | (rep & ~lm)
            for w in range(we + 1, npw):
                P[pb + w] = rep

    @ti.func
    def bin_hwindow(P: ti.template(), pb, W, kc, is_or, D: ti.template(), db):
        """D[db + i] = forward window OR/AND over kc bits of the padded bit row P[pb:] (W bits)."""
        NBK = (W + 63) >> 6
        m = 0
        while (2 << m) <= kc:
            m += 1
        nsteps = m
        if (1 << m) < kc:
            nsteps += 1
        if nsteps == 0:
            for i in range(NBK):
                D[db + i] = P[pb + i]
        L = W + kc - 1
        for k in range(nsteps):
            s = 1 << k
            if k == m:
                s = kc - (1 << m)
            L -= s
            nout = (L + 63) >> 6
            q = s >> 6
            r = sh(s & 63)
            shl = u64(63) - r
            cur = P[pb + q]
            last = k == nsteps - 1
            for i in range(nout):
                nxt = P[pb + i + q + 1]
                g = (cur >> r) | ((nxt << u64(1)) << shl)
                x = P[pb + i]
                v = ti.select(is_or != 0, x | g, x & g)
                if last:
                    D[db + i] = v
                else:
                    P[pb + i] = v
                cur = nxt

    @ti.func
    def bin_rows(S: ti.template(), sb, srs, D: ti.template(), db, drs,
                 r0, r1, H, W, kr, kc, is_or, P: ti.template(), pb):
        """Rows r0..r1-1 of binary dilate (is_or) / erode of bit rows (OpenCV anchor, replicate)."""
        NBK = (W + 63) >> 6
        ar = kr // 2
        ac = kc // 2
        for r in range(r0, r1):
            ya = ti.max(r - ar, 0)
            yb = ti.min(r - ar + kr - 1, H - 1)
            bin_vpad(S, sb, srs, ya, yb, P, pb, NBK, W, kc, ac, is_or)
            bin_hwindow(P, pb, W, kc, is_or, D, db + r * drs)

    return types.SimpleNamespace(**{k: v for k, v in locals().items() if k not in ("ti", "u64", "u8", "u16")})
