"""Row-level building blocks shared by the morphology and candidate kernels.

Layout
------
Grey rows live in a ``ti.Vector.field(LANES, u8)``: one *element* = ``LANES``
consecutive pixels of a row.  Max of two elements is ``ti.select(a < b, b,
a)`` on ``u8`` lanes, which LLVM's SLP vectoriser turns into one SSE byte max
(``ti.max``/``ti.min`` on u8 would abort the process).  Images enter kernels
as ``(H, W64 / LANES)`` ndarrays of ``vector(LANES, u8)`` (zero-copy views of a
uint8 image padded to ``W64 = 64 * ceil(W / 64)`` columns) and leave them as
``u64`` words (:func:`to64`; stores of u8 vectors into ndarrays measured 5x
slower).

Compile time
------------
A process's first call of a kernel pays two costs that grow with the code,
even when Taichi's offline cache is warm (the cache holds LLVM IR, not machine
code): Taichi's Python AST transform (per AST node visited, each
``ti.static`` unroll and each ``ti.func`` *call site* again, plus reading the
source of every called ``ti.func``) and LLVM's instruction selection and
register allocation.  So:

* 32 lanes, not 64: Taichi scalarises vector ops, and a vector load from a
  field becomes 32 scalar loads that the instruction selector fuses back into
  two ``movdqu``; 64 lanes doubled that (first call 4.2 s with a warm cache)
  for no measurable speed-up.  16 lanes compile faster still (7.5 s instead of
  15 s cold) but the fused map at 640x480 ran 1.9-2.0x OpenCV's chain against
  1.5-1.6x for 32 lanes (alternating runs, ``bench/kernels.py``); warm first
  calls are alike (1.3 s).
* Leaf helpers (:func:`funcs` ``.fwd``, ``.to64``, ``.ge_mask``, ...) are
  plain Python functions called from kernel code: Taichi runs them at compile
  time on its expressions, with no AST transform and no source lookup.  Only
  :func:`morph_rows` and :func:`box_rows`, which hold run-time loops, are
  ``ti.func``.  (They use ``taichi.lang.impl.subscript``, ``matrix.make_matrix`` and
  ``expr.make_constant_expr``, what the AST transform itself emits for
  ``v[k]``, ``ti.Vector([...])`` and typed literals; taichi 1.7.4 is the
  final release.)
* Inner loops whose trip count is tiny at run time (the rows of a window) are
  not innermost: LLVM's loop vectoriser turned ``for y in rows: v = max(v,
  V[y])`` into 32-row gathers, 8,000 instructions of dead weight.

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
windows used here beats a logarithmic scheme needing more shuffle variants.
The paper's S(1,5) (reach 2 each way) has a one-pass path instead: each output
element is the max of its element and four shifts of it and its neighbours
(fused map at 640x480 0.82-0.84 ms against 0.90 with the steps; first call
+30 ms).  The same path for the 3x4 box sum was slower and is not used.

Nothing here imports taichi at module import time: :func:`funcs` builds
everything on first use.
"""

# (no "from __future__ import annotations": Taichi reads the annotations at run time)

import functools
import types

from ._runtime import ti_module

__all__ = ["funcs", "LANES"]

#: Pixels per grey vector element (see the module docstring).
LANES = 32

HI = 0x8080808080808080
LO7 = 0x7F7F7F7F7F7F7F7F


@functools.lru_cache(maxsize=None)
def box_magic(n: int) -> int:
    """``M | k << 16 | delta << 21`` for :func:`box_rows` with a box of ``n`` pixels (``1 <= n <=
    256``).

    OpenCV 5.1's uint8 box mean is ``(sum + delta) * scale >> 23`` with ``scale = floor(2^23 / n)``
    and ``delta = n // 2``, then ``delta + 1`` if ``frac(2^23 / n) < 0.5`` (decided exactly as ``2 *
    (2^23 mod n) < n``: the double OpenCV computes cannot land on the other side of 0.5) else
    ``scale + 1``.  ``(x * M) >> k`` equals ``(x * scale) >> 23`` for every ``x = sum + delta``,
    ``sum <= 255 n``: one 32-bit multiply and a shift instead of a 39-bit product.  Searched and
    checked for all ``x`` here; one exists for every ``n`` in 1..256.

    Examples
    --------
    >>> m = box_magic(12)
    >>> m & 0xFFFF, (m >> 16) & 31, m >> 21
    (2731, 15, 6)
    """
    import numpy as np

    if not 1 <= n <= 256:
        raise ValueError(f"n must be in [1, 256], got {n!r}")
    scale, delta = (1 << 23) // n, n // 2
    if 2 * ((1 << 23) % n) < n:
        delta += 1
    else:
        scale += 1
    x = np.arange(delta, 255 * n + delta + 1, dtype=np.int64)
    want = (x * scale) >> 23
    for k in range(8, 32):
        exact = scale << k  # M = scale * 2^k / 2^23, rounded each way
        for m in sorted({exact >> 23, -(-exact >> 23)}):
            if 0 < m < 1 << 16 and np.array_equal((x * m) >> k, want):
                return m | k << 16 | delta << 21
    raise AssertionError(f"no 16-bit multiplier for a box of {n} pixels")  # (none: checked for 1..256)


def _macro(fn):
    """Mark a plain Python helper that builds Taichi expressions when kernel code calls it.

    Taichi runs any plain function called from kernel code at compile time, as
    it runs its own Python-level ops (``ti.select``, ``ti.cast``); but taichi
    1.7.4 warns "Calling non-taichi function" (a ``SyntaxWarning``, an error
    under our pytest settings) unless the function's ``__module__`` starts with
    ``taichi.``, which is how it recognises its own.  Our helpers are meant to
    run exactly like those, so they are marked the same way.
    """
    fn.__module__ = "taichi._tikernels_macro"
    return fn


@functools.lru_cache(maxsize=None)
def funcs(n_lanes: int = LANES):
    """Build (once per lane count) and return a namespace of the kernel building blocks."""
    if n_lanes not in (8, 16, 32, 64):
        raise ValueError(f"n_lanes must be one of 8, 16, 32, 64, got {n_lanes!r}")
    ti = ti_module()
    from taichi.lang.expr import make_constant_expr
    from taichi.lang.impl import subscript
    from taichi.lang.matrix import make_matrix

    u64 = ti.u64
    u8 = ti.u8
    u16 = ti.u16
    i32 = ti.i32
    L = n_lanes
    SH = L.bit_length() - 1  # log2(L)
    LW = L // 8  # u64 words per element
    PAD = 2 * ((255 + L - 1) // L) + 4  # row-buffer elements beyond elems(W) (see morph_rows / box_rows)
    FAST = 2  # morph_rows' one-pass path: windows reaching this far each way (S(1,5), anchor centred)

    # ------------------------------------------- compile-time helpers (plain Python)
    @_macro
    def at(v, k):
        """Lane k (a Python int) of a vector expression."""
        return subscript(None, v, k)

    @_macro
    def k64(c):
        """The u64 constant c."""
        return make_constant_expr(c, u64)

    @_macro
    def zeros(dt):
        """The zero L-lane vector of type dt (a Python-scope vector read by a kernel would be i32)."""
        return make_matrix([0] * L, dt)

    @_macro
    def lanes():
        """The i32 vector 0, 1, .., L - 1."""
        return make_matrix(list(range(L)), i32)

    @_macro
    def elems(W):
        """Elements covering W pixels."""
        return (W + (L - 1)) >> SH

    @_macro
    def vmax(a, b):
        return ti.select(a < b, b, a)

    @_macro
    def fwd(a, n, j):
        """Element a seen j pixels to the right (lane k = pixel k + j; j a Python int, 1 <= j < L);
        n = next element."""
        return make_matrix([at(a, k) for k in range(j, L)] + [at(n, k) for k in range(j)])

    @_macro
    def bwd(a, p, j):
        """Element a seen j pixels to the left (lane k = pixel k - j; j a Python int, 1 <= j < L);
        p = previous element."""
        return make_matrix([at(p, k) for k in range(L - j, L)] + [at(a, k) for k in range(L - j)])

    @_macro
    def to64(v):
        """vector(L, u8) -> list of L / 8 u64 words, pixel k = byte k % 8 of word k // 8.

        Cheap on a vector just loaded from memory (LLVM sees a reinterpretation).
        """
        words = []
        for j in range(LW):
            w = ti.cast(at(v, 8 * j), u64)
            for k in range(1, 8):
                w = w | (ti.cast(at(v, 8 * j + k), u64) << k64(8 * k))
            words.append(w)
        return words

    @_macro
    def ge_hi(x, y):
        """0x80 in each byte lane of u64 words where x >= y (unsigned), else 0; no borrows across lanes."""
        t = (x | k64(HI)) - (y & k64(LO7))
        return ((x & ~y) | (~(x ^ y) & t)) & k64(HI)

    @_macro
    def hi_to_mask(g):
        """0x80 per lane -> 0xFF per lane."""
        return (g << k64(1)) - (g >> k64(7))

    @_macro
    def ge_mask(x, y):
        """0xFF in each byte lane of u64 words where x >= y (unsigned), else 0."""
        return hi_to_mask(ge_hi(x, y))

    @_macro
    def sum_lanes(v):
        """Sum of the lanes of an integer vector (a pairwise tree)."""
        xs = [at(v, k) for k in range(L)]
        while len(xs) > 1:
            xs = [xs[k] + xs[k + len(xs) // 2] for k in range(len(xs) // 2)]
        return xs[0]

    # ------------------------------------------------- run-time loops (ti.func)
    @ti.func
    def morph_rows(V: ti.template(), sb, srs, db, drs, r0, r1, H, W, kr, kc, ar, ac, is_max, pb):
        """Rows r0..r1-1 of erode / dilate (is_max) by a kr x kc rectangle anchored at (ac, ar).

        The window of output pixel (r, x) is rows ``r - ar .. r - ar + kr - 1``,
        columns ``x - ac .. x - ac + kc - 1``, clipped to the image (OpenCV's
        ``BORDER_REPLICATE``; OpenCV's own anchor is ``(kc // 2, kr // 2)``).
        Source row y element e is ``V[sb + y * srs + e]``, output row r goes to
        ``V[db + r * drs:]``; ``V[pb:]`` is the row buffer (``elems(W) + PAD``
        elements; ``ac`` and ``kc - 1 - ac`` are at most 254).
        """
        xm = ti.select(is_max != 0, u8(0), u8(255))
        NE = elems(W)
        lastn = W - L * (NE - 1)
        PL = ti.max((ac + L - 1) >> SH, 1)
        fw = kc - 1 - ac
        PR = ti.max((fw + L - 1) >> SH, 1)
        I0 = pb + 1 + PL  # [pb]: zero, left padding, interior, right padding, zero
        e0 = pb + 1
        e1 = I0 + NE
        for r in range(r0, r1):
            ya = ti.max(r - ar, 0)
            yb = ti.min(r - ar + kr - 1, H - 1)
            for e in range(pb, I0):
                V[e] = zeros(u8)
            # vertical max row by row (an inner loop over the few rows would be "vectorised")
            for e in range(NE):
                V[I0 + e] = V[sb + ya * srs + e] ^ xm
            for y in range(ya + 1, yb + 1):
                for e in range(NE):
                    V[I0 + e] = vmax(V[I0 + e], V[sb + y * srs + e] ^ xm)
            V[I0 + NE - 1] = ti.select(lanes() < lastn, V[I0 + NE - 1], zeros(u8))
            for e in range(I0 + NE, I0 + NE + PR + 1):
                V[e] = zeros(u8)
            if fw == FAST and ac == FAST:
                # each output element from its row element and its two neighbours, the window's
                # shifts unrolled: one pass (the zero padding frames the row)
                for e in range(NE):
                    a = V[I0 + e]
                    nx = V[I0 + e + 1]
                    pv = V[I0 + e - 1]
                    m = a
                    for j in ti.static(range(1, FAST + 1)):
                        m = vmax(vmax(m, fwd(a, nx, j)), bwd(a, pv, j))
                    V[db + r * drs + e] = m ^ xm
            else:
                # forward steps (window grows to the right), left to right, in place; the right
                # padding stays zero (it only sees padding), the left padding element is needed by
                # later backward steps and is updated too
                for _ in range(fw):
                    for e in range(e0, e1):
                        a = V[e]
                        V[e] = vmax(a, fwd(a, V[e + 1], 1))
                # backward steps (window grows to the left), right to left, in place
                for _ in range(ac):
                    for i in range(e1 - e0):
                        e = e1 - 1 - i
                        a = V[e]
                        V[e] = vmax(a, bwd(a, V[e - 1], 1))
                for e in range(NE):
                    V[db + r * drs + e] = V[I0 + e] ^ xm

    @ti.func
    def box_rows(src: ti.template(), sy, r0, r1, H, W, kr, kc, wsimd, magic, T: ti.template(), tb,
                 dst: ti.template(), db, drs):
        """Rows r0..r1-1 of OpenCV's uint8 box mean (``cv2.blur``, BORDER_REPLICATE), rows*cols <= 256,
        of the H x W image in rows ``sy .. sy + H - 1`` of ``src``.

        OpenCV 5.1 ``ColumnSum<ushort, uchar>`` (box_filter.simd.hpp), used for
        ``n = kr * kc <= 256``: the fixed-point mean described at
        :func:`box_magic`, whose value for ``n`` is ``magic``.  The only overflow
        (``n = 2``, sum 510, value 256) is saturated to 255 by OpenCV's SIMD
        body but wraps to 0 in its scalar tail, the pixels ``x >= wsimd``.

        Sums are L-lane u16 vectors: the vertical sum over the replicated rows
        goes to a row framed by replicated elements; the horizontal sum adds
        the row shifted by one pixel at a time (``kc - 1`` shifts, replicated
        border pixels counted as often as OpenCV counts them).  ``src`` is an
        (H, >= elems(W)) ndarray of L-pixel u8 elements; ``T[tb:]`` is a u16
        element field with ``3 * elems(W) + 2 * PAD`` elements of room; output
        row r goes to ``dst[db + r * drs:]`` (u8 element field).
        """
        NE = elems(W)
        ar = kr // 2
        ac = kc // 2
        fw = kc - 1 - ac
        n = kr * kc
        lastn = W - L * (NE - 1)
        PL = ti.max((ac + L - 1) >> SH, 1)
        PR = ti.max((fw + L - 1) >> SH, 1)
        V0 = tb + PL  # original row with PL / PR replicated elements around it
        X0 = tb + PL + NE + PR + PL  # working copy, same framing
        S0 = X0 + NE + PR  # accumulated sums (NE elements)
        mul = ti.cast(magic & 0xFFFF, ti.u32)  # box_magic(n)
        shift = ti.cast((magic >> 16) & 31, ti.u32)
        de32 = ti.cast(magic >> 21, ti.u32)
        for r in range(r0, r1):
            for e in range(NE):
                acc = zeros(u16)
                for i in range(kr):
                    acc += ti.cast(src[sy + ti.min(ti.max(r - ar + i, 0), H - 1), e], u16)
                T[V0 + e] = acc
                T[S0 + e] = acc
            first = T[V0][0]
            lastel = T[V0 + NE - 1]
            lastv = lastel[lastn - 1]  # run-time lane index
            T[V0 + NE - 1] = ti.select(lanes() < lastn, lastel, zeros(u16) + lastv)
            for e in range(PL):
                T[V0 - 1 - e] = zeros(u16) + first
            for e in range(PR):
                T[V0 + NE + e] = zeros(u16) + lastv
            for d in range(2):
                steps = fw
                if d == 1:
                    steps = ac
                for e in range(-PL, NE + PR):
                    T[X0 + e] = T[V0 + e]
                for _ in range(steps):
                    if d == 0:
                        for e in range(NE):
                            sft = fwd(T[X0 + e], T[X0 + e + 1], 1)
                            T[X0 + e] = sft
                            T[S0 + e] = T[S0 + e] + sft  # not +=: that would be an atomic add
                    else:
                        for i in range(NE):
                            e = NE - 1 - i
                            sft = bwd(T[X0 + e], T[X0 + e - 1], 1)
                            T[X0 + e] = sft
                            T[S0 + e] = T[S0 + e] + sft  # not +=: that would be an atomic add
            for e in range(NE):
                # (sum + delta) * scale >> 23 needs 39 bits; (sum + delta) * mul >> shift, the same
                # for every sum, needs 32 (box_magic)
                xs = ti.cast(T[S0 + e], ti.u32) + de32
                v = (xs * mul) >> shift
                if n == 1:
                    v = ti.cast(T[S0 + e], ti.u32)
                x = lanes() + L * e
                v = ti.select(v > ti.u32(255), ti.select(x < wsimd, ti.u32(255), ti.u32(0)), v)
                dst[db + r * drs + e] = ti.cast(v, u8)

    return types.SimpleNamespace(**{k: v for k, v in locals().items()
                                    if k not in ("ti", "n_lanes", "subscript", "make_constant_expr", "make_matrix")})
