"""The measurements behind the candidate-stage choices in ``textloc/config.py``: training splits only.

Usage::

    .venv/bin/python -m bench.studies.tune_candidates [--max-side 640] [--backend reference|taichi] [--json OUT.json]

For each variant of the candidate stage (smoothing operator, threshold
definition and factor, closing size, scales) every candidate that passes the
region rules (eqs. 8-9 and the size rule) is scored as a detection, with no
SVM: candidate recall at IoU >= 0.5 (one-to-one), DetEval recall, and
candidates per image.  This bounds what the SVM can keep.  Data: MSRA-TD500
train + AU-MSTR latin train (never a test split), at longest side 640.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import cv2

from bench.studies._common import DATA
from textloc import Config
from textloc._image import fit_max_side
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc.datasets import read_dataset
from textloc.evaluate import ImageDetections, evaluate

# spelled out: the variants below are relative to the defaults these measurements were made with
BASE = Config(scales=(1.0,), close_size=(3, 9), features="paper")
VARIANTS = [
    ("base: box, otsu x0.8, close 3x9, 1 scale", {}),
    ("smooth none", {"smooth": "none"}),
    ("smooth morph (open-close 3x4)", {"smooth": "morph"}),
    ("otsu x1.0", {"threshold_factor": 1.0}),
    ("otsu x1.2", {"threshold_factor": 1.2}),
    ("mean x1.0", {"threshold_mode": "mean", "threshold_factor": 1.0}),
    ("mean x4.0", {"threshold_mode": "mean", "threshold_factor": 4.0}),
    ("close 1x15", {"close_size": (1, 15)}),
    ("close 3x15", {"close_size": (3, 15)}),
    ("close 5x15", {"close_size": (5, 15)}),
    ("close 3x21", {"close_size": (3, 21)}),
    ("scales 1, 1/2", {"scales": (1.0, 0.5)}),
    ("scales 1, 1/2, 1/4", {"scales": (1.0, 0.5, 0.25)}),
    ("scales 1, 1/2, 1/4, levels not packed", {"scales": (1.0, 0.5, 0.25), "pack_levels": False}),
    ("scales 1, 1/2, 1/4 with close 3x15", {"scales": (1.0, 0.5, 0.25), "close_size": (3, 15)}),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-side", type=int, default=640)
    ap.add_argument("--backend", default="reference", choices=("reference", "taichi"))
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    samples = read_dataset(DATA / "msra-td500" / "train") + read_dataset(DATA / "au-mstr-latin" / "train")
    grays = []
    for s in samples:
        img = cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
        grays.append((img.shape, fit_max_side(img, args.max_side)))
    ops = get_ops(args.backend)
    out = []
    print(f"{len(samples)} training images (MSRA-TD500 train + AU-MSTR latin train), longest side {args.max_side}")
    print(f"{'variant':<40} {'IoU recall':>10} {'DetEval R':>10} {'cand/img':>9}")
    for name, change in VARIANTS:
        cfg = dataclasses.replace(BASE, **change)
        dets = []
        for s, (shape, g) in zip(samples, grays):
            c = extract_candidates(g, cfg, ops, keep_masks=False)
            f = shape[1] / g.shape[1]
            b = c.boxes * f
            dets.append(ImageDetections(image=str(s.image), boxes=[[x0, y0, x1 - x0, y1 - y0] for x0, y0, x1, y1 in b]))
        r = evaluate(samples, dets)
        n = sum(len(d) for d in dets) / len(dets)
        print(f"{name:<40} {r.iou.recall:10.3f} {r.deteval.recall:10.3f} {n:9.1f}", flush=True)
        out.append({"variant": name, "config": cfg.to_dict(), "iou_recall": r.iou.recall,
                    "deteval_recall": r.deteval.recall, "candidates_per_image": n})
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
