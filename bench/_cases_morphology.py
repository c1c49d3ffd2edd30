"""Benchmark cases: morphology, box mean, absdiff, threshold and the fused candidate map.

Each case runs ``tikernels.<op>`` against the OpenCV chain of
:mod:`tikernels.reference` on the same input; ``check`` compares the outputs
bit-exactly (and the threshold ``t`` for the candidate map).
"""

from __future__ import annotations

import numpy as np

import tikernels
from tikernels import reference as ref
from _harness import Case

GROUP = "morph"


def _same(a, b) -> "str | None":
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return f"shape/dtype {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
    bad = int(np.count_nonzero(a != b))
    if bad:
        first = tuple(int(v) for v in np.argwhere(a != b)[0])
        return f"{bad} pixels differ, first at {first}: {int(a[first])} vs {int(b[first])}"
    return None


def _same_map(a, b) -> "str | None":
    (ma, ta), (mb, tb) = a, b
    if ta != tb:
        return f"threshold t {ta} vs {tb}"
    return _same(ma, mb)


def cases(gray: np.ndarray, size_name: str) -> list:
    g = np.ascontiguousarray(gray)
    g2 = np.ascontiguousarray(np.roll(g, 3, axis=1))
    out = []

    def add(name, ours, reference, refname, check=_same):
        out.append(Case(GROUP, f"{name} {size_name}", ours, reference, refname, check))

    for k in [(3, 4), (1, 5)]:
        add(f"erode {k[0]}x{k[1]}", lambda k=k: tikernels.erode(g, k), lambda k=k: ref.erode(g, k), "cv2.erode")
        add(f"dilate {k[0]}x{k[1]}", lambda k=k: tikernels.dilate(g, k), lambda k=k: ref.dilate(g, k), "cv2.dilate")
    add("opening 1x5", lambda: tikernels.opening(g, (1, 5)), lambda: ref.opening(g, (1, 5)), "cv2.morphologyEx")
    add("closing 1x5", lambda: tikernels.closing(g, (1, 5)), lambda: ref.closing(g, (1, 5)), "cv2.morphologyEx")
    add("box 3x4", lambda: tikernels.box_filter(g, (3, 4)), lambda: ref.box_filter(g, (3, 4)), "cv2.blur")
    add("absdiff", lambda: tikernels.absdiff(g, g2), lambda: ref.absdiff(g, g2), "cv2.absdiff")
    add("threshold", lambda: tikernels.threshold(g, 100), lambda: ref.threshold(g, 100), "cv2.threshold")
    for smooth in ["morph", "box"]:
        add(
            f"fused map ({smooth})",
            lambda s=smooth: tikernels.candidate_map(g, smooth=s),
            lambda s=smooth: ref.candidate_map(g, smooth=s),
            "OpenCV chain",
            _same_map,
        )
    add(
        "fused map (morph, otsu)",
        lambda: tikernels.candidate_map(g, threshold_mode="otsu"),
        lambda: ref.candidate_map(g, threshold_mode="otsu"),
        "OpenCV chain",
        _same_map,
    )
    return out
