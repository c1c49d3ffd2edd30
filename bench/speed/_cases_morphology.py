"""Benchmark cases: morphology, box mean, absdiff, threshold, the fused candidate map and
``candidate_regions`` (maps and labelling of detect's two passes in one launch).

Each case runs ``tikernels.<op>`` against the OpenCV chain of
:mod:`tikernels.reference` on the same input; ``check`` compares the outputs
bit-exactly (and the threshold ``t`` for the candidate map; the component
stats as sets, OpenCV numbering them differently).  One more case compares
``candidate_regions`` with the same work as four tikernels launches, and one
times it with ``packed=True`` (the masks one bit per pixel), as ``detect()``
calls it.
"""

from __future__ import annotations

import cv2
import numpy as np

import tikernels
from tikernels import reference as ref
from bench.speed._harness import Case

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
    # detect's two passes with the default Config: the image (closing 3x15) and its 1/2 and 1/4
    # levels packed side by side, 46 grey columns apart (closing 5x15)
    h, w = g.shape
    l1 = cv2.resize(g, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    l2 = cv2.resize(l1, (w // 4, h // 4), interpolation=cv2.INTER_AREA)
    packed = np.full((l1.shape[0], l1.shape[1] + 46 + l2.shape[1]), int(g.mean()), np.uint8)
    packed[:, : l1.shape[1]] = l1
    packed[: l2.shape[0], l1.shape[1] + 46 :] = l2
    images, closes = [g, packed], [(3, 15), (5, 15)]
    opts = dict(smooth="box", smooth_size=(3, 4), se_size=(1, 5), threshold_mode="otsu", threshold_factor=0.8)

    def separate():
        res = []
        for img, c in zip(images, closes):
            m, t = tikernels.candidate_map(img, close_size=c, **opts)
            res.append((m, t, tikernels.label(m)[0]))
        return res

    regions = lambda: tikernels.candidate_regions(images, close_sizes=closes, **opts)  # noqa: E731
    add("maps + labels, 2 passes", regions,
        lambda: ref.candidate_regions(images, close_sizes=closes, **opts), "OpenCV chain + CCL", _same_regions)
    add("maps + labels, 2 passes", regions, separate, "tikernels, 4 launches", _same_regions)
    # as detect() calls it: the masks left one bit per pixel (tikernels.PackedMask)
    as_detect = lambda: tikernels.candidate_regions(images, close_sizes=closes, packed=True, **opts)  # noqa: E731
    add("maps + labels, 2 passes, packed", as_detect,
        lambda: ref.candidate_regions(images, close_sizes=closes, **opts), "OpenCV chain + CCL",
        lambda a, b: _same_regions([(np.asarray(m), t, s) for m, t, s in a], b))
    return out


def _same_regions(a, b) -> "str | None":
    for i, ((ma, ta, sa), (mb, tb, sb)) in enumerate(zip(a, b, strict=True)):
        bad = _same_map((ma, ta), (mb, tb))
        if bad:
            return f"pass {i}: {bad}"
        if sorted(map(tuple, sa.tolist())) != sorted(map(tuple, sb.tolist())):
            return f"pass {i}: component stats differ ({len(sa)} vs {len(sb)} components)"
    return None
