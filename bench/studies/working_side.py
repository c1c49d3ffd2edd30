"""At which size should ``detect`` work on large photos?  ``Config.max_side`` by a 5-fold check.

Usage::

    nice .venv/bin/python -m bench.studies.working_side [--sides 0 480 640 800 960 1280]
                                                         [--out bench/out/working_side.md]

The native training photos (MSRA-TD500 ``train`` and AU-MSTR latin ``train``,
421 images, longest side 510-2340 px) are given to ``TextLocalizer.detect``
of the default preset with each ``max_side`` (0: none, full resolution).
The SVMs are the five fold models of ``bench/studies/folds.py`` (trained at 640 px as
``textloc train`` trains, fold k's without fold k), each run on its held-out
fold; the detections are pooled and scored as in ``bench/studies/folds.py``.
MSRA-TD500 ``test`` is never read.  ms = median time of the ``detect`` call
on the decoded grey photo (the downscale included), one run per image.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import cv2
import numpy as np

from bench.studies._common import OUT, SHIPPED_TRAINING, Row, emit
from bench.studies.folds import FOLDS, fold_models, load_all
from textloc import Config, TextLocalizer
from textloc._ops import get_ops
from textloc.evaluate import ImageDetections, evaluate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sides", type=int, nargs="+", default=[0, 480, 640, 720, 800, 960, 1280])
    ap.add_argument("--out", default=str(OUT / "working_side.md"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    items, fold, source = load_all()
    row = Row("shipped default", Config(), "", SHIPPED_TRAINING)
    models = fold_models(row, items, fold, ops)
    held = np.flatnonzero(fold >= 0)
    photos = {i: cv2.imread(str(items[i][0].image), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
              for i in held.tolist()}
    sides = np.array([max(p.shape) for p in photos.values()])
    results = []
    for side in args.sides:
        dets, ms = {}, []
        for k in range(FOLDS):
            loc = TextLocalizer(dataclasses.replace(Config(), max_side=side or None), models[k]).warmup()
            for i in held[fold[held] == k].tolist():
                t0 = time.perf_counter()
                regions = loc.detect(photos[i])
                ms.append((time.perf_counter() - t0) * 1e3)
                dets[i] = ImageDetections(image=str(items[i][0].image), boxes=[[r.x, r.y, r.w, r.h] for r in regions])

        def score(rows):
            return evaluate([items[i][0] for i in rows], [dets[i] for i in rows])

        res = {name: score(held[source[held] == name].tolist()) for name in ("msra", "au")}
        pooled = score(held.tolist())
        per_fold = [score(held[fold[held] == k].tolist()) for k in range(FOLDS)]
        results.append((side, pooled, res, [(e.deteval.f, e.iou.f) for e in per_fold], float(np.median(ms))))
        print(f"max_side {side or 'none'}: {pooled.deteval.f:.3f} / {pooled.iou.f:.3f}", flush=True)
    base = next((r for r in results if r[0] == 0), None)
    lines = [f"`Config.max_side` on the native training photos ({len(held)} MSRA-TD500 + AU-MSTR `train` images, "
             f"longest side {sides.min()}-{sides.max()} px, median {np.median(sides):.0f}; "
             "`bench/studies/working_side.py`): the default preset's five fold SVMs (trained at 640 px, "
             "`bench/studies/folds.py`), each on its held-out fold, pooled. MSRA-TD500 test is never used.", "",
             "| max_side | DetEval F | IoU F | folds up vs none (DetEval, IoU) | MSRA DetEval F | MSRA IoU F | "
             "AU DetEval F | AU IoU F | ms median |", "|---|---|---|---|---|---|---|---|---|"]
    for side, pooled, res, ff, ms in results:
        up = ""
        if base is not None and side != 0:
            d = np.array(ff) - np.array(base[3])
            up = f"{int(np.sum(d[:, 0] > 0))}, {int(np.sum(d[:, 1] > 0))} of {FOLDS}"
        shipped = " (shipped)" if (side or None) == Config().max_side else ""
        lines.append(f"| {side or 'none'}{shipped} | {pooled.deteval.f:.3f} | {pooled.iou.f:.3f} | {up} | "
                     f"{res['msra'].deteval.f:.3f} | {res['msra'].iou.f:.3f} | {res['au'].deteval.f:.3f} | "
                     f"{res['au'].iou.f:.3f} | {ms:.1f} |")
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
