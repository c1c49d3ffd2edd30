"""Benchmark cases: connected-component labelling with stats vs OpenCV.

The reference is ``cv2.connectedComponentsWithStats(mask, connectivity, ltype=CV_32S)``
called directly on the 0/255 mask (no conversion), which always writes a
label image as well; ours is ``tikernels.label``:

* ``label stats``: stats only (``return_labels=False``, no label image written);
* ``label +labels``: stats and label image, the same work as OpenCV;
* ``4-conn``: the same with 4-connectivity;
* ``noise 50%``: a seeded uniform random mask, half the pixels set: about one
  run per 4 pixels and, in 8-connectivity, one huge winding component (the
  hard case for union-find, published even when it loses).

The candidate mask is ``reference.candidate_map(gray)[0]`` of the benchmark
photograph: what ``textloc`` labels.  Check: both give the same set of
components (stats rows equal after sorting) and, where ours returns a label
image, it equals OpenCV's up to a bijection of the labels.
"""

import cv2
import numpy as np

import tikernels
from tikernels import reference
from bench.speed._harness import Case


def _sorted_rows(stats):
    return stats[np.lexsort(stats.T[::-1])] if len(stats) else stats


def _check(ours, ref):
    stats, labels = ours
    n, ref_labels, ref_stats, _ = ref
    ref_stats = np.ascontiguousarray(ref_stats[1:, :5], dtype=np.int32)
    if stats.shape != ref_stats.shape:
        return f"{len(stats)} components, OpenCV {len(ref_stats)}"
    if not np.array_equal(_sorted_rows(stats), _sorted_rows(ref_stats)):
        return "stats rows differ"
    if labels is not None:
        if not np.array_equal(labels == 0, ref_labels == 0):
            return "label images differ on the background"
        fg = labels != 0
        pairs = np.unique(labels[fg].astype(np.int64) * (n + 1) + ref_labels[fg])
        if len(pairs) != len(stats):
            return "label images are not equal up to a bijection"
    return None


def _case(name, size_name, mask, connectivity, return_labels, ref_name):
    return Case(
        "label",
        f"{name} {size_name}",
        lambda: tikernels.label(mask, connectivity=connectivity, return_labels=return_labels),
        lambda: cv2.connectedComponentsWithStats(mask, connectivity=connectivity, ltype=cv2.CV_32S),
        ref_name,
        _check,
    )


def cases(gray: np.ndarray, size_name: str) -> list[Case]:
    mask = np.ascontiguousarray(reference.candidate_map(gray)[0])
    noise = (np.random.default_rng(20240611).random(gray.shape) < 0.5).astype(np.uint8) * 255
    cc = "cv2.connectedComponentsWithStats"
    return [
        _case("label stats", size_name, mask, 8, False, f"{cc} 8-conn"),
        _case("label +labels", size_name, mask, 8, True, f"{cc} 8-conn"),
        _case("label stats 4-conn", size_name, mask, 4, False, f"{cc} 4-conn"),
        _case("noise 50% stats", size_name, noise, 8, False, f"{cc} 8-conn"),
        _case("noise 50% +labels", size_name, noise, 8, True, f"{cc} 8-conn"),
    ]
