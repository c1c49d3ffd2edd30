"""Recall by text-line angle on MSRA-TD500's validation split: does tilted text need tilted elements?

Usage::

    nice .venv/bin/python -m bench.studies.orientation [--out bench/out/orientation.md]

MSRA-TD500 is multi-oriented: its lines are rotated rectangles.  Each
non-don't-care line of the fixed validation split (60 MSRA-TD500 training
images, ``textloc.training.validation_split``) is put in a class by the
angle of its long side to the horizontal: flat (<= 10 degrees), tilted
(10-60) or vertical (> 60).  Per class: candidate recall (some candidate of
the default preset, after the region rules, at IoU >= 0.5 with the line's
axis-aligned box) and detection recall (a region of ``detect`` with the
default SVM trained as in ``bench/studies/ablation.py`` on the rest of the training
data, IoU >= 0.5).  If tilted lines are found about as often as flat ones,
structuring elements at other angles have little to add for them;
vertical lines are the case of ``Config.scales``' transposed-level study.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from bench.studies._common import OUT, emit, load_data, shipped_model
from textloc import Config, TextLocalizer
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc.evaluate import iou_matrix

CLASSES = (("flat (<= 10 deg)", 0, 10), ("tilted (10-60 deg)", 10, 60), ("vertical (> 60 deg)", 60, 91))


def line_angle(quad) -> float:
    """Angle in degrees (0..90) between a quadrilateral's longer side and the horizontal."""
    q = np.asarray(quad, np.float64)
    e1, e2 = q[1] - q[0], q[3] - q[0]
    e = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    a = abs(math.degrees(math.atan2(e[1], e[0])))
    return min(a, 180.0 - a)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(OUT / "orientation.md"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    sets = load_data()
    config = Config()
    model = shipped_model(config, sets, ops)
    loc = TextLocalizer(config, model, backend=ops.name)
    count = {c[0]: [0, 0, 0] for c in CLASSES}  # lines, candidate hits, detection hits
    for s, (g, scale) in sets["msra"][1]:
        care = ~s.dont_care
        gt, quads = s.boxes[care] * scale, s.quads[care]
        if len(gt) == 0:
            continue
        cb = extract_candidates(g, config, ops, keep_masks=False).boxes
        cand = np.c_[cb[:, :2], cb[:, 2:] - cb[:, :2]]
        det = np.array([[r.x, r.y, r.w, r.h] for r in loc.detect(g)], np.float64).reshape(-1, 4)
        hit_c = iou_matrix(gt, cand).max(1) >= 0.5 if len(cand) else np.zeros(len(gt), bool)
        hit_d = iou_matrix(gt, det).max(1) >= 0.5 if len(det) else np.zeros(len(gt), bool)
        for j, q in enumerate(quads):
            a = line_angle(q)
            name = next(n for n, lo, hi in CLASSES if lo <= a < hi or (lo == 0 and a == 0))
            count[name][0] += 1
            count[name][1] += int(hit_c[j])
            count[name][2] += int(hit_d[j])
    lines = [f"Recall by line angle, MSRA-TD500 validation split ({len(sets['msra'][1])} training images, "
             "default preset, SVM trained on the rest; `bench/studies/orientation.py`)", "",
             "| lines | n | candidate recall (IoU >= 0.5) | detection recall (IoU >= 0.5) |", "|---|---|---|---|"]
    for name, (n, c, d) in count.items():
        lines.append(f"| {name} | {n} | {c / max(n, 1):.3f} | {d / max(n, 1):.3f} |")
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
