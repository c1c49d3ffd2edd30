"""How good could verification be? The shipped default's candidates with a perfect verifier.

Usage::

    nice .venv/bin/python -m bench.studies.oracle [--out bench/out/oracle.md]

On the training images only (MSRA-TD500 ``train``, AU-MSTR latin ``train``,
longest side 640), ``TextLocalizer.detect`` of the default preset runs with
its SVM replaced by an oracle that knows the ground truth; everything after
the SVM (score threshold, NMS, box padding) is unchanged.  The oracles:

* ``labels``: a candidate is text when the training rule labels it text
  (:func:`textloc.training.label_candidates`: >= ``POSITIVE_COVER`` of its
  box annotated text, fragments < ``MIN_EXTENT`` of the text height not):
  what the SVM is trained to reproduce;
* ``labels@R``: the same with ``min_complete=R``: a box that, padded as
  ``detect`` pads it, covers less than ``R`` of every ground-truth box (a
  piece of a word or line) is not text;
* ``IoU``: a candidate is text when its box has IoU >= 0.5 with a
  ground-truth box (the IoU protocol's own test).

The shipped SVM's row is the fixed validation split (the SVM trained on the
rest, as ``bench/studies/ablation.py`` does) next to the oracles on the same images,
and the oracles on all the training images.  If the oracles score little
more than the SVM, the loss is in the candidates, not the verifier.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from bench.studies._common import OUT, emit, load_data, shipped_model
from textloc import Config, TextLocalizer, training
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc.evaluate import ImageDetections, evaluate, iou_matrix


class _Oracle:
    """Stands in for the SVM: ``decision_function`` returns the scores set for the current image."""

    calibrated = False

    def __init__(self, feature_set):
        self.feature_set = feature_set
        self.scores = np.zeros(0)

    def decision_function(self, X):
        assert len(X) == len(self.scores)
        return self.scores


def oracle_scores(kind, sample, gray, scale, config, ops):
    """+1 (text) / -1 per candidate of ``gray`` by the oracle ``kind`` ("labels", "labels@R" or "IoU").

    (The candidates are extracted here and again by ``detect``: twice per image, to leave
    ``detect`` itself untouched.)"""
    cands = extract_candidates(gray, config, ops, keep_masks=False)
    if len(cands) == 0:
        return np.zeros(0)
    gt = sample.boxes[~sample.dont_care] * scale
    if kind.startswith("labels"):  # "labels@R": and min_complete=R
        text, dc, height = training._masks(sample, gray.shape, scale)
        lab = training.label_candidates(cands.boxes, text, dc, height=height, min_extent=training.MIN_EXTENT,
                                        gt_boxes=gt, min_complete=float(kind.partition("@")[2] or 0),
                                        pad=config.box_pad)
        return np.where(lab == 1, 1.0, -1.0)
    if len(gt) == 0:
        return np.full(len(cands), -1.0)
    b = cands.boxes
    iou = iou_matrix(np.c_[b[:, :2], b[:, 2:] - b[:, :2]], gt)
    return np.where(iou.max(axis=1) >= 0.5, 1.0, -1.0)


def run(loc, items, kind, config, ops):
    """Detections of ``loc`` on ``items`` (``(sample, (gray, scale))``), its model an oracle of ``kind``
    (None: the model it has); the :class:`textloc.evaluate.EvaluationResult`."""
    model = loc.model
    if kind is not None:
        loc.model = _Oracle(config.features)
    samples, dets = [], []
    try:
        for s, (g, scale) in items:
            if kind is not None:
                loc.model.scores = oracle_scores(kind, s, g, scale, config, ops)
            f = 1.0 / scale
            regions = loc.detect(g)
            dets.append(ImageDetections(image=str(s.image), boxes=[[r.x * f, r.y * f, r.w * f, r.h * f] for r in regions],
                                        scores=[r.score for r in regions], ms=0.0))
            samples.append(s)
    finally:
        loc.model = model
    return evaluate(samples, dets)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(OUT / "oracle.md"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    sets = load_data()
    config = Config()
    loc = TextLocalizer(config, shipped_model(config, sets, ops), backend=ops.name)
    lines = ["| images | verifier | MSRA-TD500 DetEval P / R / F | IoU P / R / F | AU-MSTR DetEval P / R / F | "
             "IoU P / R / F |", "|---|---|---|---|---|---|"]
    for part, pick in (("validation split", lambda tr, va: va), ("all training images", lambda tr, va: tr + va)):
        kinds = ("labels", "labels@0.3", "labels@0.5", "IoU")
        for kind in ((None,) + kinds if part == "validation split" else kinds):
            cells = []
            for name in ("msra", "au"):
                r = run(loc, pick(*sets[name]), kind, config, ops)
                cells += [f"{r.deteval.precision:.3f} / {r.deteval.recall:.3f} / **{r.deteval.f:.3f}**",
                          f"{r.iou.precision:.3f} / {r.iou.recall:.3f} / **{r.iou.f:.3f}**"]
            who = "shipped SVM (trained on the rest)" if kind is None else f"oracle: {kind}"
            lines.append(f"| {part} | {who} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    text = "\n".join(["`.venv/bin/python -m bench.studies.oracle` (default preset, longest side 640; the validation "
                      "split is `textloc.training.validation_split`, 60 + 25 images; all: 300 + 121)", ""] + lines)
    emit([text], args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
