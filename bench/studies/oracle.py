"""How good could verification be? The shipped default's candidates with a perfect verifier.

Usage::

    nice .venv/bin/python -m bench.studies.oracle [--config-json '{...}'] [--validation-only]
        [--out bench/out/oracle.md]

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
  ground-truth box (the IoU protocol's own test);
* ``IoU+lines``: the same, and for AU-MSTR (annotated in words) also when
  it has IoU >= 0.5 with a line of words (``textloc.boxes.group_lines`` of
  the word boxes, gap 1.0 x height): the output stage cuts lines into words,
  so a line candidate is what the words need (MSRA-TD500: as ``IoU``).

Two output stages (``STAGES``): what ``detect`` returns today, text lines with their words
(``Config.lines``, ``line_bands``), scored at the level of each source's ground truth (MSRA-TD500
lines, AU-MSTR the words of each line: ``evaluate(..., level="auto")``); and the nested regions of
before (``lines=False``), scored as they are, as runs 1 and 2 of ``docs/studies/oracle.md`` were.
``--config-json`` changes the candidate stage (the SVM is trained for it).

The shipped SVM's row is the fixed validation split (the SVM trained on the
rest, as ``bench/studies/ablation.py`` does) next to the oracles on the same images,
and the oracles on all the training images.  If the oracles score little
more than the SVM, the loss is in the candidates, not the verifier.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np

from bench.studies._common import OUT, emit, load_data, shipped_model
from textloc import Config, TextLocalizer, training
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc.boxes import group_lines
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
    """+1 (text) / -1 per candidate of ``gray`` by the oracle ``kind`` ("labels", "labels@R", "IoU" or "IoU+lines").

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
    if kind == "IoU+lines" and sample.format == "au-mstr":  # the words' lines too (the output splits words)
        xyxy = np.c_[gt[:, :2], gt[:, :2] + gt[:, 2:]]
        lines = np.array([np.r_[xyxy[g, :2].min(0), xyxy[g, 2:].max(0)] for g in group_lines(xyxy, gap=1.0)])
        gt = np.r_[gt, np.c_[lines[:, :2], lines[:, 2:] - lines[:, :2]]]
    b = cands.boxes
    iou = iou_matrix(np.c_[b[:, :2], b[:, 2:] - b[:, :2]], gt)
    return np.where(iou.max(axis=1) >= 0.5, 1.0, -1.0)


def run(loc, items, kind, config, ops, level=None):
    """Detections of ``loc`` on ``items`` (``(sample, (gray, scale))``), its model an oracle of ``kind``
    (None: the model it has); the :class:`textloc.evaluate.EvaluationResult`, scored at ``level``
    (:func:`textloc.evaluate.evaluate`'s: None, the regions as they are; "auto", each source at the
    level of its ground truth: MSRA-TD500 lines, AU-MSTR each line's words)."""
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
                                        scores=[r.score for r in regions], ms=0.0,
                                        words=[[[x * f, y * f, w * f, h * f] for x, y, w, h in r.words]
                                               for r in regions]))
            samples.append(s)
    finally:
        loc.model = model
    return evaluate(samples, dets, level=level)


#: The output stages the oracle runs through: (name, Config overrides, scoring level of ``run``).
STAGES = (("lines and words (shipped), MSRA-TD500 lines / AU-MSTR words", {}, "auto"),
          ("nested regions (lines off, as before 2026-12-15), regions", {"lines": False}, None))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(OUT / "oracle.md"))
    ap.add_argument("--config-json", default="{}", help="Config overrides as JSON (lists for tuples): other candidates")
    ap.add_argument("--validation-only", action="store_true", help="skip the rows on all the training images")
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    sets = load_data()
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(args.config_json).items()}
    config = dataclasses.replace(Config(), **over)
    model = shipped_model(config, sets, ops)
    lines = ["| output stage, scored at | images | verifier | MSRA-TD500 DetEval P / R / F | IoU P / R / F | "
             "AU-MSTR DetEval P / R / F | IoU P / R / F |", "|---|---|---|---|---|---|---|"]
    parts = (("validation split", lambda tr, va: va), ("all training images", lambda tr, va: tr + va))
    for stage, stage_over, level in STAGES:
        cfg = dataclasses.replace(config, **stage_over)
        loc = TextLocalizer(cfg, model, backend=ops.name)
        for part, pick in parts[: 1 if args.validation_only else 2]:
            kinds = ("labels", "labels@0.3", "labels@0.5", "IoU", "IoU+lines")
            for kind in ((None,) + kinds if part == "validation split" else kinds):
                cells = []
                for name in ("msra", "au"):
                    r = run(loc, pick(*sets[name]), kind, cfg, ops, level)
                    cells += [f"{r.deteval.precision:.3f} / {r.deteval.recall:.3f} / **{r.deteval.f:.3f}**",
                              f"{r.iou.precision:.3f} / {r.iou.recall:.3f} / **{r.iou.f:.3f}**"]
                who = "shipped SVM (trained on the rest)" if kind is None else f"oracle: {kind}"
                lines.append(f"| {stage} | {part} | {who} | " + " | ".join(cells) + " |")
                print(lines[-1], flush=True)
    text = "\n".join([f"`python -m bench.studies.oracle --config-json '{args.config_json}'` (default preset "
                      "with these overrides, longest side 640; the validation split is "
                      "`textloc.training.validation_split`, 60 + 25 images; all: 300 + 121)", ""] + lines)
    emit([text], args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
