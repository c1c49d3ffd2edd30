"""Buffers, planning and launching of the fused candidate kernel, and :class:`PackedMask`.

:func:`_run` makes one launch of :func:`tikernels._candidates_kernel.kernels`' fused kernel
over stacked images ("segments") and, on an Otsu near tie, decides those levels exactly and
launches again.  :func:`_plan` (cached per shapes and options) lays the segments out: each
band's scratch strides, the kernel's packed parameters
(:data:`tikernels._candidates_params.PARAMS`) and the per-segment rows of its ``seg``
argument.  Scratch grows by doubling (:func:`_kernels_for`); the ``seg`` buffer of
each segment count is reused, so the launch keeps its address (an argument set again costs
launch time).
"""

import functools
import math

import numpy as np

from ._candidates_kernel import _MAX_BANDS, _halo, _pixels_per_word
from ._candidates_kernel import kernels as _kernels
from ._candidates_params import pack_params
from ._candidates_thresholds import _mean_table, _otsu_table, otsu_level
from ._labeling import _Scratch as _LabelScratch
from ._morphology import _blur_simd_block, _elems, _nbands, _pad
from ._runtime import launch
from ._swar import LANES, box_magic

__all__ = ["PackedMask"]

_MIN_CAPACITY = (16 << 20) // LANES  # grey scratch elements (16 MiB): enough for 1920x1080; grows by doubling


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


@functools.lru_cache(maxsize=256)
def _plan(shapes, closes, rows, opts, label_d, nthreads):
    """``(seg, need, first, second)`` of a launch (see :func:`_run`): ``seg`` is the template of the
    kernel's per-segment argument (per row the 256-entry threshold table, then ``Y, H, W, cr, cc, t
    given, wsimd, t used``), ``need`` its grey scratch elements, ``first`` / ``second`` its packed
    parameters ``(c0, c1)`` for the first launch and for the second after a near tie."""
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
    seg.flags.writeable = False
    params = dict(NB=nb, NS=ns, smooth=sm, d=label_d or 0, RBX=rbx, NEX=nex, sr=sr, sc=sc, er=er, ec=ec,
                  magic=box_magic(sr * sc) if sm == 2 else 0)
    return seg, need, pack_params(phase=1, **params), pack_params(phase=0, **params)


def _run(src, dst, shapes, closes, rows, opts, label_d, packed=False):
    """One launch of the fused kernel over the segments ``shapes`` (``(h, w)`` at rows ``rows`` of
    ``src`` / ``dst``), closing sizes ``closes``; then, on an Otsu near tie, the exact levels and a
    second launch.  ``label_d``: None (no labelling) or the labelling's ``d`` (1: 8-connected).
    ``packed``: ``dst`` words hold 64 pixels (one bit each), else 8 (a byte each).
    Returns ``(ts, count)``: the thresholds used and the component count (0 without labelling);
    call under LOCK."""
    template, need, first, second = _plan(tuple(shapes), tuple(closes), tuple(rows), opts, label_d, _nbands())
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
    count = int(launch(fused, src, dst, seg, runs, out, *first))
    if count < 0:  # an Otsu near tie: decide those levels exactly, then make the masks with them
        hist = np.empty(len(shapes) * 256, np.int64)
        launch(k.read_hist, hist)
        factor = opts[6]
        for s in range(len(shapes)):
            if seg[s, 263] < 0:
                seg[s, 263] = min(max(math.floor(factor * otsu_level(hist[256 * s : 256 * (s + 1)])), 0), 255)
        seg[:, 261] = seg[:, 263]
        count = int(launch(fused, src, dst, seg, runs, out, *second))
    return seg[:, 263].tolist(), count


_SEG = {}  # segment count -> the kernel's per-segment argument (filled from _plan's template; use under LOCK)
_NO_RUNS = np.zeros((1, 8), np.int32)  # the labelling's arguments when it is not compiled in
_NO_OUT = np.zeros((1, 5), np.int32)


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
