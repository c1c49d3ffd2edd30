"""Why candidates miss ground truth: a count per cause on the validation split (training data only).

Usage::

    .venv/bin/python -m bench.studies.candidate_misses [--config-json '{"split_close": [1, 9]}']

For every non-don't-care ground-truth box of the validation images
(``textloc.training.validation_split`` of MSRA-TD500 ``train`` and AU-MSTR
latin ``train``, longest side 640), with ``Config()`` (or the given overrides):

* ``candidate``: some candidate (after the region rules) has IoU >= 0.5 with it;
* ``rules``: no candidate, but a raw component (before the rules, any scale) does
  (``extract_candidates`` with the rules off);
* ``merged``: neither, and a raw component contains >= 80% of its area (merged
  with neighbours by the closing);
* ``absent``: none of these.

Also the candidate recall (share of ``candidate``) and candidates per image.
No SVM is involved.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import sys

import cv2
import numpy as np

from bench.studies._common import DATA
from textloc import Config
from textloc._image import fit_max_side, to_gray
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc.datasets import read_dataset
from textloc.evaluate import iou_matrix
from textloc.training import validation_split


def no_rules(config):
    """``config`` with the region rules (eqs. 8-9 and the size rule) off: every component is a candidate."""
    return dataclasses.replace(config, min_aspect=0.0, min_density=0.0, min_height=1, min_width=1,
                               max_height_fraction=1.0, oriented_rules=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config-json", default="{}", help="Config overrides as JSON (lists for tuples)")
    args = ap.parse_args(argv)
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(args.config_json).items()}
    config = dataclasses.replace(Config(), **over)
    ops = get_ops("taichi")
    for name, rel in (("MSRA-TD500", "msra-td500/train"), ("AU-MSTR", "au-mstr-latin/train")):
        _, val = validation_split(read_dataset(DATA / rel))
        count, n_cand = collections.Counter(), 0
        for s in val:
            img = cv2.imread(str(s.image), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
            g0 = to_gray(img)
            gray = fit_max_side(g0, 640)
            gt = s.boxes[~s.dont_care] * (gray.shape[1] / g0.shape[1])
            cb = extract_candidates(gray, config, ops, keep_masks=False).boxes
            cand = np.c_[cb[:, :2], cb[:, 2:] - cb[:, :2]]
            n_cand += len(cand)
            if len(gt) == 0:
                continue
            rb = extract_candidates(gray, no_rules(config), ops, keep_masks=False).boxes
            raw = np.c_[rb[:, :2], rb[:, 2:] - rb[:, :2]]
            best_c = iou_matrix(gt, cand).max(1) if len(cand) else np.zeros(len(gt))
            best_r = iou_matrix(gt, raw).max(1) if len(raw) else np.zeros(len(gt))
            for i, (x, y, w, h) in enumerate(gt.tolist()):
                if best_c[i] >= 0.5:
                    count["candidate"] += 1
                elif best_r[i] >= 0.5:
                    count["rules"] += 1
                else:
                    iw = np.clip(np.minimum(raw[:, 0] + raw[:, 2], x + w) - np.maximum(raw[:, 0], x), 0, None)
                    ih = np.clip(np.minimum(raw[:, 1] + raw[:, 3], y + h) - np.maximum(raw[:, 1], y), 0, None)
                    count["merged" if (iw * ih >= 0.8 * w * h).any() else "absent"] += 1
        n = sum(count.values())
        print(f"{name}: {n} boxes in {len(val)} images; " + ", ".join(f"{k} {count[k]}" for k in
              ("candidate", "rules", "merged", "absent")) + f"; candidate recall {count['candidate'] / n:.3f}, "
              f"{n_cand / len(val):.1f} candidates per image")
    return 0


if __name__ == "__main__":
    sys.exit(main())
