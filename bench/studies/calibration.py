"""How well the calibrated score (``TextRegion.probability``) is calibrated, on the validation split.

Usage::

    nice .venv/bin/python -m bench.studies.calibration [--out bench/out/calibration.md]

The default preset's SVM is trained as in ``bench/studies/ablation.py`` (the shipped
default's labelling rule) on the training part of the fixed validation split
(``textloc.training.validation_split``) and all ICDAR 2013 born-digital
images; its calibration is what ``textloc train`` stores.  On the 85
validation images:

1. candidates: every candidate of the validation images labelled as for
   training (text / non-text; ambiguous ones left out), and its probability
   from three mappings of the SVM score: the stored calibration (Platt on
   out-of-fold decisions, prior moved to the real candidates' text share),
   the same without the prior move, and a plain ``1 / (1 + exp(-score))``.
   Expected calibration error (ECE, 10 equal-width bins, weighted by
   count), Brier score and the reliability table of the stored one.
2. detections: ``detect``'s regions by probability bin, with the share of
   them that match a ground-truth box at IoU >= 0.5 (``textloc.evaluate``)
   and the share whose DetEval precision credit is positive (a box is
   text to DetEval when 40 % of it lies on text).  A candidate labelled
   text need not match a whole annotated line, so this share is lower than
   the probability: the table says how far.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from bench.studies._common import OUT, emit, load_data, shipped_model
from textloc import Config, TextLocalizer, training
from textloc._ops import get_ops
from textloc.evaluate import deteval, match_iou
from textloc.model import logistic

BINS = np.linspace(0.0, 1.0, 11)


def bin_of(p):
    return np.minimum((np.asarray(p) * 10).astype(int), 9)


def ece(p, y):
    b = bin_of(p)
    return float(sum(np.sum(b == k) / len(p) * abs(p[b == k].mean() - y[b == k].mean())
                     for k in range(10) if np.any(b == k)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(OUT / "calibration.md"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    sets = load_data()
    config = Config()
    model = shipped_model(config, sets, ops)
    cal = model.metadata["calibration"]
    val = sets["msra"][1] + sets["au"][1]

    # 1. candidates
    vs = training.collect_images([s for s, _ in val], (g for _, g in val), config, ops)
    s, y = model.decision_function(vs.X), vs.y.astype(np.float64)
    shift = math.log(cal["prior"] / (1 - cal["prior"]))  # the balanced samples' prior is one half
    maps = {"stored (Platt, prior moved)": model.probability(s),
            "Platt, prior not moved": logistic(cal["a"] * s + cal["b"] - shift),
            "plain 1 / (1 + exp(-score))": logistic(s)}
    lines = [f"Calibration of the default preset's score on the validation split (`bench/studies/calibration.py`): "
             f"SVM trained on the rest of the training data, calibration a = {cal['a']:.4f}, b = {cal['b']:.4f}, "
             f"text prior {cal['prior']:.3f}.", "",
             f"Candidates of the {len(val)} validation images labelled as for training: {len(y)} "
             f"({int(y.sum())} text).", "", "| mapping of the SVM score | ECE (10 bins) | Brier |", "|---|---|---|"]
    lines += [f"| {k} | {ece(p, y):.3f} | {np.mean((p - y) ** 2):.3f} |" for k, p in maps.items()]
    p = maps["stored (Platt, prior moved)"]
    b = bin_of(p)
    lines += ["", "| probability | candidates | mean probability | share labelled text |", "|---|---|---|---|"]
    lines += [f"| {BINS[k]:.1f}-{BINS[k + 1]:.1f} | {int(np.sum(b == k))} | {p[b == k].mean():.3f} | "
              f"{y[b == k].mean():.3f} |" for k in range(10) if np.any(b == k)]

    # 2. detections: they pass score > 0 (Config.score_threshold), so their probability exceeds 1 / (1 + exp(-b))
    loc = TextLocalizer(config, model, backend=ops.name)
    probs, iou_hit, det_hit = [], [], []
    for smp, (g, scale) in val:
        regions = loc.detect(g)
        if not regions:
            continue
        det = np.array([[r.x, r.y, r.w, r.h] for r in regions], np.float64) / scale
        m = match_iou(smp.boxes, det, dont_care=smp.dont_care)
        d = deteval(smp.boxes, det, dont_care=smp.dont_care)
        keep = ~m.det_ignored
        probs += [r.probability for r, k in zip(regions, keep) if k]
        iou_hit += list(m.det_matched[keep])
        det_hit += list(d.det_credit[keep] > 0)
    probs, iou_hit, det_hit = np.array(probs), np.array(iou_hit, float), np.array(det_hit, float)
    b = bin_of(probs)
    lines += ["", f"Detections of `detect` on the validation images: {len(probs)} (don't-care ones left out); "
              f"{iou_hit.mean():.3f} match at IoU >= 0.5, {det_hit.mean():.3f} have DetEval precision credit.", "",
              "| probability | detections | mean probability | share matching at IoU >= 0.5 | share with DetEval "
              "credit |", "|---|---|---|---|---|"]
    lines += [f"| {BINS[k]:.1f}-{BINS[k + 1]:.1f} | {int(np.sum(b == k))} | {probs[b == k].mean():.3f} | "
              f"{iou_hit[b == k].mean():.3f} | {det_hit[b == k].mean():.3f} |" for k in range(10) if np.any(b == k)]
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
