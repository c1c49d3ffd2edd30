"""The fused candidate kernel's launch parameters: one layout, its packing and its reading.

The kernel takes its twelve scalar parameters bit-packed into two i64 arguments ``c0``,
``c1`` rather than as named kernel arguments: each argument costs Python time at every
launch (12 scalars instead of 2: +1.7-2.7 us a launch, docs/studies/kernel-params.md).
:data:`PARAMS` is the layout, :func:`pack_params` packs it (Python side, in
:func:`tikernels._candidates_plan._plan`) and :func:`param` reads it (kernel side, at compile
time).
"""

# (no "from __future__ import annotations": Taichi reads the annotations at run time)

from ._runtime import ti_module
from ._swar import _macro

__all__ = ["PARAMS", "pack_params", "param"]


#: name -> (argument 0 (``c0``) or 1 (``c1``), first bit, width in bits; 0: the rest of the
#: word, read as i64).  Values must fit their widths; nothing checks that (``RBX`` overflows for
#: images taller than about 65,000 rows per band).
PARAMS = {
    "NB": (0, 0, 4),  # bands per segment
    "NS": (0, 4, 4),  # segments (1 .. MAX_SEGMENTS)
    "smooth": (0, 8, 2),  # 0 none, 1 morph, 2 box
    "phase": (0, 10, 2),  # 1: pass 1, thresholds from its statistics, pass 2; 0: pass 2 with seg's t
    "d": (0, 12, 1),  # the labelling's d (1: 8-connected)
    "RBX": (0, 16, 16),  # rows of a band's scratch region, the largest over the segments
    "NEX": (0, 32, 16),  # grey elements per row, the largest over the segments
    "sr": (1, 0, 8),  # smoothing rectangle rows
    "sc": (1, 8, 8),  # and columns
    "er": (1, 16, 8),  # structuring element of A and B: rows
    "ec": (1, 24, 8),  # and columns
    "magic": (1, 32, 0),  # box_magic(sr * sc) with smooth="box", else 0
}


def pack_params(**values) -> tuple:
    """``(c0, c1)``: the fused kernel's launch parameters ``values`` (one per name of
    :data:`PARAMS`) at their places.

    Examples
    --------
    >>> c0, c1 = pack_params(NB=2, NS=1, smooth=2, phase=1, d=1, RBX=300, NEX=20, sr=3, sc=4, er=1,
    ...                      ec=5, magic=7)
    >>> (c0 >> 16) & 0xFFFF, c1 >> 32
    (300, 7)
    >>> spans = sorted((w, s, s + (b or 63 - s)) for w, s, b in PARAMS.values())  # no overlaps
    >>> all(a[0] != b[0] or a[2] <= b[1] for a, b in zip(spans, spans[1:])), max(e for _, _, e in spans)
    (True, 63)
    """
    words = [0, 0]
    for name, (word, shift, _) in PARAMS.items():
        words[word] |= values[name] << shift
    return words[0], words[1]


@_macro
def param(c0, c1, name):
    """Kernel side of :data:`PARAMS`: the launch parameter ``name`` from ``c0`` / ``c1``, as i32
    (the rest of the word, for a width of 0, as i64)."""
    ti = ti_module()
    word, shift, bits = PARAMS[name]
    c = c1 if word else c0
    if bits == 0:
        return c >> shift
    return ti.cast((c >> shift) & ((1 << bits) - 1), ti.i32)
