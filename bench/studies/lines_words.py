"""Lines and words instead of nested regions: the rules of ``Config.lines`` and the word split, 5-fold.

Usage (from the repository root)::

    nice .venv/bin/python -m bench.studies.lines_words [--rows NAME ...] [--out bench/out/lines_words.md]

The shipped default's fold SVMs (``bench/studies/folds.py``: fold k held out, the SVM trained on the
other folds and ICDAR 2013) detect on their held-out MSRA-TD500 and AU-MSTR training images at
longest side 640; each row changes only output fields (:data:`textloc.config.OUTPUT_FIELDS`), so
all rows share those five SVMs.  MSRA-TD500 is scored at line level (its ground truth are lines),
AU-MSTR at word level (each region's words), both with the nesting rate beside the score: the
share of detections lying >= 0.8 inside a larger one of the same image and level; and, for
MSRA-TD500, the merge rate: the share of detections DetEval credits as covering two or more lines
(a block given as one line, which DetEval pays in full and a line recognizer cannot read).  The row
"nested regions" is what ``detect()`` returned before lines (``lines=False``, every region its own
word).  MSRA-TD500 ``test`` is never read.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from bench.studies._common import OUT, Row, emit, validate
from bench.studies.folds import FOLDS, fold_models, load_all
from textloc import Config, TextLocalizer
from textloc._ops import get_ops
from textloc.evaluate import evaluate

SHIPPED = Row("shipped default", Config(), "", {"min_extent": 0.4, "min_complete": 0.2, "max_per_class": 4000})


def rows():
    r = dataclasses.replace
    D = Config()
    out = [("nested regions (lines off; a region is its own word)", r(D, lines=False), None),
           ("lines off, words split", r(D, lines=False), "auto"),
           ("lines (shipped)", D, "auto"),
           ("lines, blocks of unequal rows kept whole (bands off)", r(D, line_bands=False), "auto")]
    out += [(f"plate ratio {v:g}", r(D, line_plate_ratio=v), "auto") for v in (1.2, 1.8, 2.5)]
    out += [(f"plate cover {v:g}", r(D, line_plate_cover=v), "auto") for v in (0.4, 0.8)]
    out += [(f"block cover {v:g}", r(D, line_block_cover=v), "auto") for v in (0.0, 0.3, 0.7, 2.0)]
    out += [(f"word gap {g:g} x median, >= {m:g} h", r(D, word_gap=g, word_min_gap=m), "auto")
            for g, m in ((1.5, 0.1), (3.0, 0.1), (2.0, 0.2), (2.0, 0.05), (0.0, 0.2), (0.0, 0.3))]
    out += [(f"word padding {a:g} along, {c:g} across", r(D, word_pad=(a, c)), "auto")
            for a, c in ((0.0, 0.0), (0.25, 0.05), (0.1, 0.1))]
    # the output settings chosen when regions nested (docs/studies/output-stage.md), again with lines
    out += [(f"lines, box padding {a:g} along, {c:g} across", r(D, box_pad=(a, c)), "auto")
            for a, c in ((0.2, 0.05), (0.3, 0.05), (0.25, 0.0), (0.25, 0.1))]
    out += [(f"lines, NMS IoU {v:g}", r(D, nms_iou=v), "auto") for v in (0.4, 0.6)]
    out += [(f"lines, score > {v:g}", r(D, score_threshold=v), "auto") for v in (-0.15, 0.15)]
    out += [(f"lines, aligned regions grouped first (group_lines, gap {g:g} x height)",
             r(D, group_lines=True, group_gap=g), "auto") for g in (0.5, 1.0, 2.0)]
    return out


def run(config, level, items, fold, source, models):
    per = {"msra": ([], []), "au": ([], [])}
    for k, model in enumerate(models):
        loc = TextLocalizer(config, model)
        for name in per:
            s, d = validate(loc, [items[i] for i in np.flatnonzero((fold == k) & (source == name))])
            per[name][0].extend(s)
            per[name][1].extend(d)
    if level is None:  # the regions as they are, at both sources
        m = evaluate(*per["msra"])
        a = evaluate(*per["au"])
        a_line = a
    else:
        m = evaluate(*per["msra"], level="line")
        a = evaluate(*per["au"], level="word")
        a_line = evaluate(*per["au"], level="line")
    return m, a, a_line


HEADER = ("| change | MSRA line DetEval F | MSRA line IoU F | MSRA nested | MSRA merged | AU word DetEval F "
          "| AU word IoU F | AU words nested | AU lines nested | lines/img | words/img |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", nargs="*", help="substrings of row names to run (default: all)")
    ap.add_argument("--out", default=str(OUT / "lines_words.md"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    items, fold, source = load_all()
    models = fold_models(SHIPPED, items, fold, ops)
    lines = [__doc__.split("\n\n")[0], "", f"{FOLDS}-fold, held-out training images at 640 "
             "(`python -m bench.studies.lines_words`).", "", HEADER, "|" + "---|" * (HEADER.count("|") - 1)]
    print("\n".join(lines), flush=True)
    for name, config, level in rows():
        if args.rows and not any(k in name for k in args.rows):
            continue
        t0 = time.monotonic()
        m, a, al = run(config, level, items, fold, source, models)
        row = (f"| {name} | {m.deteval.f:.3f} | {m.iou.f:.3f} | {100 * m.nesting_rate:.1f}% | "
               f"{100 * m.merge_rate:.1f}% | {a.deteval.f:.3f} | "
               f"{a.iou.f:.3f} | {100 * a.nesting_rate:.1f}% | {100 * al.nesting_rate:.1f}% | "
               f"{(m.n_det + al.n_det) / (m.n_images + al.n_images):.1f} | {a.n_det / a.n_images:.1f} |")
        print(row, f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
        lines.append(row)
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
