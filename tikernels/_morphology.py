"""Grey morphology, box mean, absolute difference and binary threshold (Taichi, CPU).

Every function here returns exactly what its namesake in
:mod:`tikernels.reference` (OpenCV) returns.  The structuring element is a flat
``ksize = (rows, cols)`` rectangle, anchored like OpenCV at ``(cols // 2,
rows // 2)``, with replicated borders (the min/max over the window clipped to
the image).  Its size is a run-time kernel argument: one compiled kernel serves
every size.

How the kernels work (see :mod:`tikernels._swar`): rows of 16-pixel ``u8``
vectors that LLVM turns into SSE byte max, erosion as the complement of a
dilation, a vertical max over the window's rows then one-pixel shift-and-max
steps along the row.  The image is cut into one band of rows per Taichi
thread (one top-level loop of ``bands * 512`` iterations, because Taichi hands
out chunks of at least 512 iterations); an opening/closing keeps its
intermediate rows in per-band scratch, recomputing the few halo rows a band
needs from its neighbours.  ``absdiff`` and ``threshold`` are byte-lane SWAR
on ``u64`` words.  The box mean sums in ``LANES``-lane ``u16`` vectors and rounds
like OpenCV (see :func:`box_filter`).

Every call costs ~0.2 ms of Taichi launch overhead (Python-side argument
handling), so at 640x480 the single operators lose to OpenCV; the fused
candidate map (:mod:`tikernels._candidates`) is where launches are amortised.
"""

# (no "from __future__ import annotations": Taichi reads the kernel annotations at run time)

import functools
import types

import numpy as np

from ._runtime import LOCK, launch, on_runtime_thread, runtime_info, ti_module
from ._swar import LANES, box_magic, funcs
from ._validate import as_int, as_ksize, as_u8_image

__all__ = ["erode", "dilate", "opening", "closing", "box_filter", "absdiff", "threshold"]

_MIN_CAPACITY = (8 << 20) // LANES  # grey scratch elements (8 MiB; v16 has a quarter as many); doubles when needed


def _as_pixels(img: np.ndarray) -> np.ndarray:
    """(H, W) uint8 -> (H, W64 / LANES, LANES) elements, W64 = W rounded up to 64 (zero-copy when W % 64 == 0)."""
    h, w = img.shape
    wp = -(-w // 64) * 64
    if w != wp:
        padded = np.zeros((h, wp), np.uint8)
        padded[:, :w] = img
        img = padded
    return img.reshape(h, wp // LANES, LANES)


def _elems(w: int) -> int:
    """Grey vector elements covering ``w`` pixels (``elems`` in :mod:`tikernels._swar`)."""
    return -(-w // LANES)


def _pad() -> int:
    """Row-buffer elements beyond ``_elems(w)`` (``PAD`` in :mod:`tikernels._swar`)."""
    return 2 * -(-255 // LANES) + 4


# ------------------------------------------------------------------ helpers
def _nbands() -> int:
    return max(1, min(15, runtime_info().num_threads))


def _band_rows(h: int, nb: int) -> int:
    return (h + nb - 1) // nb


def _words(w: int) -> int:
    return (w + 7) // 8


def _as_words(img: np.ndarray) -> np.ndarray:
    """(H, W) uint8 C-contiguous -> (H, ceil(W/8)) uint64 view (zero-copy when W % 8 == 0)."""
    h, w = img.shape
    if w % 8 == 0:
        return img.view(np.uint64)
    padded = np.zeros((h, _words(w) * 8), np.uint8)
    padded[:, :w] = img
    return padded.view(np.uint64)


class _Output:
    """Where a kernel writes: the user's ``out`` (if given), else a fresh array.

    ``words`` ((H, ceil(W/8)) uint64) and, for ``align=64``, ``blocks``
    ((H, ceil(W/64), 8) uint64) are views handed to the kernel; call
    :meth:`result` after the launch.  A padded buffer is used when the width
    is not a multiple of ``align`` or ``out`` is non-contiguous or overlaps an
    input.
    """

    def __init__(self, out, shape, *, sources=(), align=8):
        h, w = shape
        if out is not None:
            if not isinstance(out, np.ndarray):
                raise TypeError(f"out must be a numpy.ndarray, got {type(out).__name__}")
            if out.dtype != np.uint8 or out.shape != (h, w):
                raise ValueError(
                    f"out must be a uint8 array of shape {(h, w)}, got dtype {out.dtype} shape {out.shape}"
                )
            if not out.flags.writeable:
                raise ValueError("out must be writeable")
        self.out = out
        direct = (
            out is not None
            and out.flags.c_contiguous
            and w % align == 0
            and not any(np.shares_memory(out, s) for s in sources)
        )
        wp = -(-w // align) * align
        if direct:
            self.buf = out
        else:
            self.buf = np.empty((h, wp), np.uint8)
        self.words = self.buf.view(np.uint64)
        if align == 64:
            self.blocks = self.words.reshape(h, wp // 64, 8)
        self.w = w

    def result(self) -> np.ndarray:
        if self.out is not None:
            if self.buf is not self.out:
                self.out[...] = self.buf[:, : self.w]
            return self.out
        if self.buf.shape[1] != self.w:
            return np.ascontiguousarray(self.buf[:, : self.w])
        return self.buf


def _ksize(ksize):
    return as_ksize(ksize, "ksize")


# ------------------------------------------------------------------ kernels
@functools.lru_cache(maxsize=None)
@on_runtime_thread  # builds fields: only on the runtime's thread
def _kernels(capacity: int):
    """Compile-once kernels sharing scratch fields sized by ``capacity`` grey elements (see _MIN_CAPACITY)."""
    ti = ti_module()
    sw = funcs(LANES)
    L = LANES
    LW = LANES // 8
    PAD = sw.PAD
    u64 = ti.u64
    i64 = ti.i64
    nd2 = ti.types.ndarray(dtype=u64, ndim=2)  # (H, W64 / 8) words
    px2 = ti.types.ndarray(dtype=ti.types.vector(L, ti.u8), ndim=2)  # (H, W64 / L) grey elements

    fb = ti.FieldsBuilder()
    vf = ti.Vector.field(L, ti.u8)  # grey rows, L pixels per element
    fb.dense(ti.i, capacity).place(vf)
    v16 = ti.Vector.field(L, ti.u16)  # box-filter sums
    fb.dense(ti.i, capacity // 4).place(v16)
    fb.finalize()

    @ti.func
    def store_words(dst: ti.template(), r, NE, ob):
        """Row r of dst (words) = grey elements vf[ob:ob + NE]."""
        for e in range(NE):
            w = sw.to64(vf[ob + e])
            for j in ti.static(range(LW)):
                dst[r, e * LW + j] = w[j]

    @ti.func
    def field(c, shift, bits):
        return ti.cast((c >> i64(shift)) & i64((1 << bits) - 1), ti.i32)

    @ti.kernel
    def morph(src: px2, dst: nd2, c: i64):
        # c: W[0:20] NB[20:24] nops[24:26] max1[26] max2[27] kr1[28:36] kc1[36:44] kr2[44:52] kc2[52:60]
        H = src.shape[0]
        W = field(c, 0, 20)
        NE = sw.elems(W)
        NB = field(c, 20, 4)
        nops = field(c, 24, 2)
        kr2 = field(c, 44, 8)
        halo = field(c, 28, 8) + kr2 - 2
        RB = (H + NB - 1) // NB + 2 * halo
        band = 2 * RB * NE + NE + PAD  # region 0, region 1, row buffer (see _morph)
        for it in range(NB * 512):
            if it % 512 == 0:
                b = it // 512
                y0 = b * H // NB
                y1 = (b + 1) * H // NB
                base = b * band - (y0 - halo) * NE  # region row r at base + r * NE (+ RB * NE: region 1)
                pb = b * band + 2 * RB * NE
                # rows each op must produce: the last op rows [y0, y1), earlier ops widened by later reach
                o0 = y0
                o1 = y1
                if nops == 2:
                    o0 = ti.max(y0 - kr2 // 2, 0)
                    o1 = ti.min(y1 + kr2 - 1 - kr2 // 2, H)
                kr1 = field(c, 28, 8)
                for r in range(ti.max(o0 - kr1 // 2, 0), ti.min(o1 + kr1 - 1 - kr1 // 2, H)):
                    for e in range(NE):
                        vf[base + r * NE + e] = src[r, e]
                for op in range(nops):
                    sh = 28 + 16 * op
                    kr = field(c, sh, 8)
                    kc = field(c, sh + 8, 8)
                    mx = field(c, 26 + op, 1)
                    sb = base + (op % 2) * RB * NE
                    db = base + ((op + 1) % 2) * RB * NE
                    if op == nops - 1:
                        o0 = y0
                        o1 = y1
                    sw.morph_rows(vf, sb, NE, db, NE, o0, o1, H, W, kr, kc, kr // 2, kc // 2, mx, pb)
                ob = base + (nops % 2) * RB * NE
                for r in range(y0, y1):
                    store_words(dst, r, NE, ob + r * NE)

    @ti.kernel
    def box(src: px2, dst: nd2, c: i64, magic: i64):
        # c: W[0:20] NB[20:24] kr[24:32] kc[32:40] wsimd[40:60]; magic: box_magic(kr * kc)
        H = src.shape[0]
        W = field(c, 0, 20)
        NE = sw.elems(W)
        NB = field(c, 20, 4)
        kr = field(c, 24, 8)
        kc = field(c, 32, 8)
        wsimd = field(c, 40, 20)
        for it in range(NB * 512):
            if it % 512 == 0:
                b = it // 512
                y0 = b * H // NB
                y1 = (b + 1) * H // NB
                ob = (b * ((H + NB - 1) // NB + 1) - y0) * NE  # output row r at ob + r * NE in vf
                sw.box_rows(src, 0, y0, y1, H, W, kr, kc, wsimd, magic, v16, b * (3 * NE + 2 * PAD), vf, ob, NE)
                for r in range(y0, y1):
                    store_words(dst, r, NE, ob + r * NE)

    @ti.kernel
    def absdiff(a: nd2, bb: nd2, dst: nd2, NB: ti.i32):
        H = a.shape[0]
        NW = a.shape[1]
        for it in range(NB * 512):
            if it % 512 == 0:
                b = it // 512
                for r in range(b * H // NB, (b + 1) * H // NB):
                    for j in range(NW):
                        x = a[r, j]
                        y = bb[r, j]
                        m = sw.ge_mask(x, y)
                        d = (x ^ y) & m
                        dst[r, j] = (y ^ d) - (x ^ d)  # max - min, no borrows

    @ti.kernel
    def thresh(src: nd2, dst: nd2, c: i64):
        # c: NB[0:4] t1[4:13] (t + 1, 0..256) maxval[13:21]
        H = src.shape[0]
        NW = src.shape[1]
        NB = field(c, 0, 4)
        t1 = field(c, 4, 9)
        mv = ti.cast(field(c, 13, 8), u64) * u64(0x0101010101010101)
        T1 = ti.cast(ti.min(t1, 255), u64) * u64(0x0101010101010101)
        for it in range(NB * 512):
            if it % 512 == 0:
                b = it // 512
                for r in range(b * H // NB, (b + 1) * H // NB):
                    for j in range(NW):
                        m = u64(0)
                        if t1 < 256:
                            m = sw.ge_mask(src[r, j], T1)
                        dst[r, j] = m & mv

    return types.SimpleNamespace(morph=morph, box=box, absdiff=absdiff, thresh=thresh, capacity=capacity)


_CAP = {"cap": 0}


def _kernels_for(need: int):
    """Kernels whose scratch holds ``need`` words (capacity grows by doubling, rebuilt rarely)."""
    with LOCK:
        cap = max(_MIN_CAPACITY, _CAP["cap"])
        while cap < need:
            cap *= 2
        _CAP["cap"] = cap
        return _kernels(cap)


# ---------------------------------------------------------- public functions
def _morph(image, ops, out):
    img = as_u8_image(image, "image")
    h, w = img.shape
    nb = _nbands()
    dst = _Output(out, (h, w), sources=(img,), align=64)
    src = _as_pixels(img)
    (kr1, kc1, mx1) = ops[0]
    (kr2, kc2, mx2) = ops[1] if len(ops) > 1 else (1, 1, 0)
    ne = _elems(w)
    rb = _band_rows(h, nb) + 2 * (kr1 + kr2 - 2)
    need = nb * (2 * rb * ne + ne + _pad())  # mirrors the kernel's band size (grey elements)
    c = (w | nb << 20 | len(ops) << 24 | mx1 << 26 | mx2 << 27 | kr1 << 28 | kc1 << 36
         | kr2 << 44 | kc2 << 52)
    with LOCK:
        k = _kernels_for(need)
        launch(k.morph, src, dst.words, c)
    return dst.result()


def erode(image, ksize, *, out=None):
    """Grey erosion: minimum over a flat ``ksize = (rows, cols)`` rectangle.

    Same result as ``cv2.erode`` with an all-ones kernel and
    ``borderType=cv2.BORDER_REPLICATE`` (:func:`tikernels.reference.erode`).

    Parameters
    ----------
    image : (H, W) array
        uint8, or any array losslessly convertible to uint8.
    ksize : (int, int)
        Rectangle ``(rows, cols)``, each in 1..255; anchor ``(cols // 2, rows // 2)``.
    out : (H, W) uint8 ndarray, optional
        Written in place and returned.

    Returns
    -------
    (H, W) uint8 ndarray

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.erode(np.array([[5, 1, 7, 9]], np.uint8), (1, 3))
    array([[1, 1, 1, 7]], dtype=uint8)
    """
    kr, kc = _ksize(ksize)
    return _morph(image, [(kr, kc, 0)], out)


def dilate(image, ksize, *, out=None):
    """Grey dilation: maximum over a flat ``ksize = (rows, cols)`` rectangle.

    Same result as ``cv2.dilate`` (all-ones kernel, ``BORDER_REPLICATE``); the
    rectangle is not reflected, as in OpenCV. Parameters as :func:`erode`.

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.dilate(np.array([[5, 1, 7, 9]], np.uint8), (1, 2))
    array([[5, 5, 7, 9]], dtype=uint8)
    """
    kr, kc = _ksize(ksize)
    return _morph(image, [(kr, kc, 1)], out)


def opening(image, ksize, *, out=None):
    """``dilate(erode(image))`` with the same rectangle, ``cv2.morphologyEx(MORPH_OPEN)``.

    Parameters as :func:`erode`.

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.opening(np.array([[0, 9, 0, 7, 7, 7]], np.uint8), (1, 3))
    array([[0, 0, 0, 7, 7, 7]], dtype=uint8)
    """
    kr, kc = _ksize(ksize)
    return _morph(image, [(kr, kc, 0), (kr, kc, 1)], out)


def closing(image, ksize, *, out=None):
    """``erode(dilate(image))`` with the same rectangle, ``cv2.morphologyEx(MORPH_CLOSE)``.

    Parameters as :func:`erode`.

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.closing(np.array([[9, 0, 9, 3, 3, 3]], np.uint8), (1, 3))
    array([[9, 9, 9, 3, 3, 3]], dtype=uint8)
    """
    kr, kc = _ksize(ksize)
    return _morph(image, [(kr, kc, 1), (kr, kc, 0)], out)


@functools.lru_cache(maxsize=1)
def _blur_simd_block() -> int:
    """Width of OpenCV's SIMD blocks in ``ColumnSum<ushort, uchar>`` on this machine.

    For a 2-pixel window a sum of 510 gives 256, which OpenCV saturates to 255
    in its SIMD body but wraps to 0 in the scalar tail (pixels ``x >= W - W % B``).
    We probe ``cv2.blur`` once for ``B`` (16 with SSE/AVX2 builds); if OpenCV is
    missing or shows another pattern, we saturate everywhere (``B = 1``).
    """
    try:
        import cv2
    except ImportError:  # pragma: no cover - cv2 is a dependency
        return 1
    for block in (16, 8, 32, 64, 1):
        ok = True
        for w in (1, 7, 15, 17, 31, 33, 63, 65, 100, 129):
            got = cv2.blur(np.full((1, w), 255, np.uint8), (2, 1), borderType=cv2.BORDER_REPLICATE)[0]
            exp = np.where(np.arange(w) < w - w % block, 255, 0)
            if not np.array_equal(got, exp):
                ok = False
                break
        if ok:
            return block
    return 1


def box_filter(image, ksize, *, out=None):
    """Mean over a ``ksize = (rows, cols)`` rectangle, rounded exactly as ``cv2.blur``.

    ``cv2.blur(image, (cols, rows), borderType=cv2.BORDER_REPLICATE)`` with
    OpenCV 5.1's fixed-point rounding for uint8 when ``rows * cols <= 256``:
    with ``n = rows * cols`` and the integer window sum ``s`` (replicated
    border pixels counted as often as they are repeated),
    ``scale = floor(2**23 / n)``, ``delta = n // 2``; if
    ``2 * (2**23 mod n) < n`` then ``delta += 1`` else ``scale += 1``;
    result ``((s + delta) * scale) >> 23``.  This is not round-half-even:
    e.g. a 1x2 window of zeros gives 1 and a 2x2 window with sum 1 gives 1.
    The only overflow, ``n = 2`` with ``s = 510``, gives 255 in OpenCV's SIMD
    body and 0 in its scalar tail (the last ``W % 16`` columns on SSE/AVX2
    builds); we reproduce that too.  Verified against ``cv2.blur`` for every
    possible sum of every size 1x1..15x15 (``tests/test_morphology.py``).

    Parameters
    ----------
    image : (H, W) array
        uint8, or losslessly convertible.
    ksize : (int, int)
        ``(rows, cols)``, each >= 1 and ``rows * cols <= 256`` (larger windows
        take OpenCV's floating-point path, not implemented).
    out : (H, W) uint8 ndarray, optional

    Returns
    -------
    (H, W) uint8 ndarray

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.box_filter(np.array([[0, 3, 6, 9]], np.uint8), (1, 3))
    array([[1, 3, 6, 8]], dtype=uint8)
    """
    kr, kc = _ksize(ksize)
    if kr * kc > 256:
        raise ValueError(f"ksize must have rows * cols <= 256 for box_filter, got {ksize!r}")
    img = as_u8_image(image, "image")
    h, w = img.shape
    nb = _nbands()
    dst = _Output(out, (h, w), sources=(img,), align=64)
    src = _as_pixels(img)
    wsimd = w - w % _blur_simd_block()
    c = w | nb << 20 | kr << 24 | kc << 32 | wsimd << 40
    ne = _elems(w)
    need = max(4 * nb * (3 * ne + 2 * _pad()), nb * (_band_rows(h, nb) + 1) * ne)  # v16: need // 4, vf: need
    with LOCK:
        k = _kernels_for(need)
        launch(k.box, src, dst.words, c, box_magic(kr * kc))
    return dst.result()


def absdiff(a, b, *, out=None):
    """Per-pixel ``|a - b|``, ``cv2.absdiff``.

    Parameters
    ----------
    a, b : (H, W) arrays of the same shape
        uint8, or losslessly convertible.
    out : (H, W) uint8 ndarray, optional

    Returns
    -------
    (H, W) uint8 ndarray

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.absdiff(np.array([[0, 200]], np.uint8), np.array([[10, 50]], np.uint8))
    array([[ 10, 150]], dtype=uint8)
    """
    a8 = as_u8_image(a, "a")
    b8 = as_u8_image(b, "b")
    if a8.shape != b8.shape:
        raise ValueError(f"a and b must have the same shape, got {a8.shape} and {b8.shape}")
    h, w = a8.shape
    dst = _Output(out, (h, w), sources=(a8, b8))
    with LOCK:
        k = _kernels_for(0)
        launch(k.absdiff, _as_words(a8), _as_words(b8), dst.words, _nbands())
    return dst.result()


def threshold(image, thresh, *, maxval=255, out=None):
    """Binary threshold: ``maxval`` where ``image > thresh`` else 0 (``cv2.THRESH_BINARY``).

    Parameters
    ----------
    image : (H, W) array
        uint8, or losslessly convertible.
    thresh : int
        Any integer; below 0 every pixel passes, 255 or more none does.
    maxval : int, optional
        Value 0..255 written where the test passes (default 255).
    out : (H, W) uint8 ndarray, optional

    Returns
    -------
    (H, W) uint8 ndarray

    Examples
    --------
    >>> import numpy as np, tikernels
    >>> tikernels.threshold(np.array([[3, 4, 5]], np.uint8), 4)
    array([[  0,   0, 255]], dtype=uint8)
    """
    t = as_int(thresh, "thresh")
    mv = as_int(maxval, "maxval", lo=0, hi=255)
    img = as_u8_image(image, "image")
    h, w = img.shape
    dst = _Output(out, (h, w), sources=(img,))
    t1 = min(max(t, -1), 255) + 1  # 0..256: pixels >= t1 pass
    c = _nbands() | t1 << 4 | mv << 13
    with LOCK:
        k = _kernels_for(0)
        launch(k.thresh, _as_words(img), dst.words, c)
    return dst.result()
