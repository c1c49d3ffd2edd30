"""What ``Config.mser_scale`` costs ``detect()``: the stream protocol on the training images.

Usage::

    nice .venv/bin/python -m bench.studies.mser_cost [--passes 3] [--images 150] [--out bench/out/mser_cost.md]

The grey MSRA-TD500 ``train`` and AU-MSTR latin ``train`` images at longest side 640 (the cache of
``bench/studies/_common.py``; MSRA-TD500 ``test`` is not read), every ``len // images``-th one, are
run through ``TextLocalizer.detect`` (taichi, the shipped ``default`` SVM) for the shipped default
and for ``mser_scale`` 1, 0.5 and 0.25: each call a different image, ``--passes`` passes per
configuration, the configurations alternating pass by pass.  Beside ``detect()``'s median and p95
over every call: the median time of :func:`textloc.candidates.mser_lines` alone on the same images
and of its ``cv2.MSER_create(...).detectRegions`` call alone (the rest of
``mser_lines`` is the grouping), and the candidates per image.  On a shared machine the times
are an upper bound; the ratio to the default's in the same run is the number to read.
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np

from bench.studies._common import OUT, emit, load_data
from textloc import Config, TextLocalizer
from textloc._ops import get_ops
from textloc.candidates import (MSER_DELTA, MSER_MAX_AREA, MSER_MIN_AREA, extract_candidates, level_image,
                                mser_lines)
from textloc.presets import load_preset_model

CONFIGS = (("shipped default", Config()), ("+ MSER lines at scale 1", Config(mser_scale=1.0)),
           ("+ MSER lines at scale 0.5", Config(mser_scale=0.5)), ("+ MSER lines at scale 0.25", Config(mser_scale=0.25)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--images", type=int, default=150, help="about this many images (every k-th)")
    ap.add_argument("--out", default=str(OUT / "mser_cost.md"))
    args = ap.parse_args(argv)
    sets = load_data()
    grays = [g for name in ("msra", "au") for part in sets[name] for _, (g, _) in part]
    grays = grays[:: max(1, len(grays) // args.images)]
    model = load_preset_model("default")
    locs = [TextLocalizer(c, model, backend="taichi").warmup() for _, c in CONFIGS]
    for loc in locs:
        loc.detect(grays[0])
    times = [[] for _ in CONFIGS]
    for p in range(args.passes):
        order = range(len(CONFIGS)) if p % 2 == 0 else reversed(range(len(CONFIGS)))
        for i in order:
            for g in grays:
                t0 = time.perf_counter()
                locs[i].detect(g)
                times[i].append((time.perf_counter() - t0) * 1e3)
    ops = get_ops("taichi")
    lines = [f"`python -m bench.studies.mser_cost --passes {args.passes} --images {args.images}`: {len(grays)} "
             "MSRA-TD500 + AU-MSTR train images at 640, taichi, the shipped default SVM, stream protocol", "",
             "| configuration | detect() ms median | p95 | x default | mser_lines ms median | of it cv2 MSER ms median "
             "| candidates / image |", "|---|---|---|---|---|---|---|"]
    base = float(np.median(times[0]))
    for (name, config), ts in zip(CONFIGS, times):
        m = float(np.median(ts))
        mt = " | "
        if config.mser_scale is not None:
            per, cv = [], []
            f = config.mser_scale
            for g in grays:
                img = level_image(g, f, {1.0: (g, 1.0, 1.0)})[0]
                t0 = time.perf_counter()
                mser_lines(img, f)
                per.append((time.perf_counter() - t0) * 1e3)
                mser = cv2.MSER_create(MSER_DELTA, max(4, round(MSER_MIN_AREA * f * f)),
                                       max(5, int(MSER_MAX_AREA * img.size)))
                t0 = time.perf_counter()
                mser.detectRegions(img)
                cv.append((time.perf_counter() - t0) * 1e3)
            mt = f"{np.median(per):.1f} | {np.median(cv):.1f}"
        n = np.mean([len(extract_candidates(g, config, ops, keep_masks=False)) for g in grays])
        lines.append(f"| {name} | {m:.2f} | {np.percentile(ts, 95):.2f} | {m / base:.2f} | {mt} | {n:.1f} |")
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
