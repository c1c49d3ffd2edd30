"""Ablation of the localizer on the fixed validation split of the training data.

Usage::

    nice .venv/bin/python -m bench.studies.ablation [--rows NAME ...] [--out bench/out/ablation.md]

Split (``textloc.training.validation_split``, as in :mod:`bench.studies._common`):
every 5th image (sorted index % 5 == 0) of MSRA-TD500 ``train`` (60 of 300) and
AU-MSTR latin ``train`` (25 of 121) is the validation set; the other 240 + 96
images and all 410 ICDAR 2013 born-digital images train the SVM.  MSRA-TD500
``test`` is never read.

Each row is one change to the row it names as its base (``vs``): candidates
are extracted with the row's :class:`textloc.Config` on the training part,
labelled, balanced and an SVM is trained exactly as ``textloc train`` does
(synthetic negatives, grouped CV over C x gamma, refit), then
``TextLocalizer.detect`` runs on the validation images at longest side 640
and is scored with :func:`textloc.evaluate.evaluate` (DetEval F with the
union split rule, IoU >= 0.5 F, duplicate rate).  ms/image is the median
time of ``detect`` on the 640-px grey validation image (decoding and the
initial downscale excluded), one run each, on a shared 2-core machine: a
rough figure, compare rows of the same run only.

Candidates, features and labels are cached per candidate configuration in
``/tmp/textloc_ablation`` (delete it after changing feature or candidate code).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from bench.studies._common import (OUT, Row, load_data, synthetic_set, train_options, training_items, training_set,
                                   validate)
from textloc import Config, TextLocalizer, training
from textloc._ops import get_ops
from textloc.evaluate import evaluate

# Spelled out (not Config() / Config.paper()) so that the rows keep meaning what was measured when the
# defaults change.  PAPER is the paper preset with NMS on (row "NMS off" is the paper preset itself);
# CURRENT is the default before this ablation.
PAPER = Config(scales=(1.0,), min_height=1, min_width=1, max_height_fraction=1.0, close_size=(3, 9),
               first_close_size=None, features="paper", nms=True, nms_contain="larger", group_lines=False,
               box_pad=(0.0, 0.0))
CURRENT = Config(scales=(1.0, 0.5, 0.25), min_height=6, min_width=12, close_size=(3, 9), first_close_size=None,
                 features="paper", nms=True, nms_contain="larger", group_lines=False, box_pad=(0.0, 0.0))


def rows():
    p = PAPER
    r = dataclasses.replace
    out = [
        Row("paper: box 3x4, T=0.8 Otsu(D), close 3x9, 1 scale, 9 features", p),
        Row("smoothing: open-close S(3,4) (literal)", r(p, smooth="morph"), "paper"),
        Row("smoothing: none", r(p, smooth="none"), "paper"),
        Row("T = 1.2 mean(D) (literal)", r(p, threshold_mode="mean", threshold_factor=1.2), "paper"),
        Row("T = 1.2 mean(D) + open-close (paper literally)", r(p, smooth="morph", threshold_mode="mean",
                                                                 threshold_factor=1.2), "paper"),
        Row("T = 1.0 Otsu(D)", r(p, threshold_factor=1.0), "paper"),
        Row("T = 1.2 Otsu(D)", r(p, threshold_factor=1.2), "paper"),
        Row("close 1x15", r(p, close_size=(1, 15)), "paper"),
        Row("close 5x15", r(p, close_size=(5, 15)), "paper"),
        Row("rules: no aspect rule (eq. 8 off)", r(p, min_aspect=0.0), "paper"),
        Row("rules: no density rule (eq. 9 off)", r(p, min_density=0.0), "paper"),
        Row("rules: + size rule h>=6, w>=12, h<=0.8 H", r(p, min_height=6, min_width=12, max_height_fraction=0.8),
            "paper"),
        Row("SVM: fixed C=1, gamma=0.1 (no CV)", p, "paper", {"c_grid": (1.0,), "gamma_grid": (0.1,)}),
        Row("labels: positive cover 0.3", p, "paper", {"positive": 0.3}),
        Row("labels: negative cover 0.1", p, "paper", {"negative": 0.1}),
        Row("balance: 2000 per class", p, "paper", {"max_per_class": 2000}),
        Row("balance: no synthetic negatives", p, "paper", {"synthetic": 0}),
        Row("NMS off (= the paper preset)", r(p, nms=False), "paper"),
        Row("pyramid 1, 1/2, 1/4 (packed) = current default", CURRENT, "paper"),
        Row("pyramid, close 5x15", r(CURRENT, close_size=(5, 15)), "current default"),
        Row("pyramid, NMS off", r(CURRENT, nms=False), "current default"),
        Row("pyramid, NMS containment by score only", r(CURRENT, nms_contain="score"), "current default"),
        Row("pyramid, NMS IoU only (no containment)", r(CURRENT, nms_contain="off"), "current default"),
        # beyond the paper
        Row("features: extended (21: + |c| moments, shape)", r(p, features="extended"), "paper"),
        Row("pyramid + extended features", r(CURRENT, features="extended"), "current default"),
        Row("pyramid + extended + close 5x15", r(CURRENT, features="extended", close_size=(5, 15)),
            "pyramid + extended features"),
        Row("pyramid + extended + group lines (gap 1.0 h)", r(CURRENT, features="extended", group_lines=True),
            "pyramid + extended features"),
        Row("pyramid + extended + group lines (gap 0.5 h)", r(CURRENT, features="extended", group_lines=True,
                                                               group_gap=0.5), "pyramid + extended features"),
        Row("pyramid + extended + group lines (gap 2.0 h)", r(CURRENT, features="extended", group_lines=True,
                                                               group_gap=2.0), "pyramid + extended features"),
        Row("pyramid + extended + hard negatives 50%", r(CURRENT, features="extended"),
            "pyramid + extended features", {"hard_negative_share": 0.5}),
    ]
    B = r(CURRENT, features="extended", close_size=(5, 15))
    vb = "pyramid + extended + close 5x15"
    out += [
        Row("B + NMS IoU only (no containment)", r(B, nms_contain="off"), vb),
        Row("B + NMS containment by score only", r(B, nms_contain="score"), vb),
        Row("B + no containment + group lines", r(B, nms_contain="off", group_lines=True), vb),
        Row("B + close 5x21", r(B, close_size=(5, 21)), vb),
        Row("B + close 7x15", r(B, close_size=(7, 15)), vb),
        Row("B + close 3x15", r(B, close_size=(3, 15)), vb),
        Row("B + close 5x11", r(B, close_size=(5, 11)), vb),
        Row("B + T = 0.6 Otsu(D)", r(B, threshold_factor=0.6), vb),
        Row("B + T = 1.0 Otsu(D)", r(B, threshold_factor=1.0), vb),
        Row("B + scales 1, 1/2", r(B, scales=(1.0, 0.5)), vb),
        Row("B + scales 1, 1/2, 1/4, 1/8", r(B, scales=(1.0, 0.5, 0.25, 0.125)), vb),
        Row("B + SVM score > -0.3", r(B, score_threshold=-0.3), vb),
        Row("B + SVM score > 0.3", r(B, score_threshold=0.3), vb),
    ]
    D = r(B, nms_contain="off")
    vd = "default"
    out += [
        Row("default = pyramid + extended + close 5x15 + NMS IoU only", D, "paper"),
        Row("default with the paper's 9 features", r(D, features="paper"), vd),
        Row("default with one scale", r(D, scales=(1.0,)), vd),
        Row("default with close 3x9", r(D, close_size=(3, 9)), vd),
        Row("default + hard negatives 50%", D, vd, {"hard_negative_share": 0.5}),
        Row("default + size rule h>=8, w>=16", r(D, min_height=8, min_width=16), vd),
        Row("default + size rule h>=4, w>=8", r(D, min_height=4, min_width=8), vd),
        Row("default + aspect W/H > 1.0", r(D, min_aspect=1.0), vd),
        Row("default + density > 0.2", r(D, min_density=0.2), vd),
        Row("default, no synthetic negatives", D, vd, {"synthetic": 0}),
        Row("default, SVM grid widened (C to 100, gamma from 0.01)", D, vd,
            {"c_grid": (0.3, 1.0, 3.0, 10.0, 30.0, 100.0), "gamma_grid": (0.01, 0.03, 0.1, 0.3, 1.0)}),
        Row("default, labels: negative cover 0.1", D, vd, {"negative": 0.1}),
        Row("default + oriented rules (eqs. 8-9 on the min-area rectangle too)", r(D, oriented_rules=True), vd),
    ]
    # Config.box_pad: output boxes grown along / across the text by a fraction of their height
    out += [Row(f"default + box padding {a:g} along, {b:g} across" + (" = padded default" if (a, b) == (0.25, 0.05)
                                                                       else ""), r(D, box_pad=(a, b)), vd)
            for a, b in ((0.1, 0.05), (0.2, 0.1), (0.25, 0.05), (0.3, 0.05))]
    # Config.split_close: a second, smaller closing at scale 1 splits lines the 5x15 closing merged
    P = r(D, box_pad=(0.25, 0.05))
    vp = "default + box padding 0.25 along, 0.05 across = padded default"
    out += [Row(f"padded default + split closing {a}x{b} at scale 1", r(P, split_close=(a, b)), vp)
            for a, b in ((1, 9), (1, 15), (3, 15))]
    out += [Row(f"padded default + group lines (gap {g:g} h)", r(P, group_lines=True, group_gap=g), vp) for g in (0.5, 1.0)]
    # training.label_candidates(min_extent=): fragments of a line (short side < k x its height) are non-text
    out += [Row(f"padded default, labels: fragments (< {k:g} x text height) non-text", P, vp, {"min_extent": k})
            for k in (0.4, 0.6, 0.8)]
    out += [Row(f"padded default, labels: fragments < 0.4, merged (h > {m:g} x text box height) non-text", P, vp,
                {"min_extent": 0.4, "max_extent": m}) for m in (1.5, 2.0, 3.0)]
    vf = "padded default, labels: fragments (< 0.4 x text height) non-text"
    out += [Row(f"fragment labels + {name}", r(P, **kw), vf, {"min_extent": 0.4}) for name, kw in (
        ("SVM score > 0.3", {"score_threshold": 0.3}), ("SVM score > -0.3", {"score_threshold": -0.3}),
        ("NMS containment by score", {"nms_contain": "score"}),
        ("group lines (gap 0.5 h)", {"group_lines": True, "group_gap": 0.5}),
        ("split closing 1x9 at scale 1", {"split_close": (1, 9)}),
        ("split closing 1x15 at scale 1", {"split_close": (1, 15)}))]
    out += [Row(f"fragment labels + positive cover {p:g}, negative cover {q:g}", P, vf,
                {"min_extent": 0.4, "positive": p, "negative": q}) for p, q in ((0.5, 0.5), (0.6, 0.25), (0.6, 0.6))]
    # Config.first_close_size: a smaller closing at full resolution (the coarse levels keep 5x15)
    out += [Row(f"fragment labels + full-resolution closing {a}x{b}" + (" = shipped default" if (a, b) == (3, 15) else ""),
                r(P, first_close_size=(a, b)), vf, {"min_extent": 0.4}) for a, b in ((3, 15), (3, 11), (1, 15), (3, 19))]
    S = r(P, first_close_size=(3, 15))
    vs = "fragment labels + full-resolution closing 3x15 = shipped default"
    fl = {"min_extent": 0.4}
    out += [Row(f"shipped default + {name}", r(S, **kw), vs, {**fl, **tr}) for name, kw, tr in (
        ("NMS IoU 0.3", {"nms_iou": 0.3}, {}), ("NMS IoU 0.4", {"nms_iou": 0.4}, {}),
        ("2000 samples per class", {}, {"max_per_class": 2000}),
        ("box padding 0.3 along, 0.05 across", {"box_pad": (0.3, 0.05)}, {}),
        ("box padding 0.2 along, 0.1 across", {"box_pad": (0.2, 0.1)}, {}),
        ("group overlapping regions (group lines, gap 0)", {"group_lines": True, "group_gap": 0.0}, {}),
        ("no synthetic negatives", {}, {"synthetic": 0}),
        ("SVM grid widened (C to 100, gamma from 0.01)", {},
         {"c_grid": (0.3, 1.0, 3.0, 10.0, 30.0, 100.0), "gamma_grid": (0.01, 0.03, 0.1, 0.3, 1.0)}),
        ("T = 0.7 Otsu(D)", {"threshold_factor": 0.7}, {}), ("T = 0.9 Otsu(D)", {"threshold_factor": 0.9}, {}),
        ("size rule h>=8, w>=16", {"min_height": 8, "min_width": 16}, {}),
        ("size rule h>=8, w>=12", {"min_height": 8, "min_width": 12}, {}),
        ("size rule h>=10, w>=20", {"min_height": 10, "min_width": 20}, {}),
        ("coarse-level closing 4x15", {"close_size": (4, 15)}, {}),
        ("coarse-level closing 5x21", {"close_size": (5, 21)}, {}),
        ("hard negatives 50%", {}, {"hard_negative_share": 0.5}),
        ("labels: negative cover 0.1", {}, {"negative": 0.1}))]
    # chosen by the 5-fold check of bench/studies/folds.py
    out += [Row("shipped default + size rule h>=7, w>=14 = new shipped default", r(S, min_height=7, min_width=14), vs, fl)]
    # training.label_candidates(min_complete=): a text box that covers < k of every ground-truth box is non-text
    N = r(S, min_height=7, min_width=14)
    vn = "shipped default + size rule h>=7, w>=14 = new shipped default"
    out += [Row(f"stop-16 default, labels: pieces (cover < {k:g} of every GT box) non-text", N, vn,
                {**fl, "min_complete": k}) for k in (0.3, 0.5, 0.7)]
    return out


# -- one row ---------------------------------------------------------------------------------------

def run_row(row, sets, ops):
    t = train_options(row)
    train_items = training_items(sets)
    t0 = time.monotonic()
    ts = training_set(row.config, train_items, t["positive"], t["negative"], ops, t["min_extent"],
                      t["max_extent"], min_complete=t["min_complete"])
    syn = synthetic_set(row.config, t["synthetic"], ops)
    model, summary = training.train(ts, synthetic=syn, max_per_class=t["max_per_class"],
                                    metadata={"config": row.config.to_dict()},
                                    synthetic_share=t["synthetic_share"], c_grid=t["c_grid"],
                                    gamma_grid=t["gamma_grid"], show_progress=False,
                                    hard_negative_share=t["hard_negative_share"])
    t_train = time.monotonic() - t0
    loc = TextLocalizer(row.config, model, backend=ops.name)
    res = {}
    all_s, all_d = [], []
    for name in ("msra", "au"):
        s, d = validate(loc, sets[name][1])
        res[name] = evaluate(s, d)
        all_s += s
        all_d += d
    res["all"] = evaluate(all_s, all_d)
    return {
        "name": row.name, "vs": row.vs, "note": row.note,
        "msra_deteval_f": res["msra"].deteval.f, "msra_iou_f": res["msra"].iou.f,
        "au_deteval_f": res["au"].deteval.f, "au_iou_f": res["au"].iou.f,
        "deteval_f": res["all"].deteval.f, "iou_f": res["all"].iou.f,
        "deteval_p": res["all"].deteval.precision, "deteval_r": res["all"].deteval.recall,
        "duplicate_rate": res["all"].duplicate_rate, "ms_median": res["all"].ms_median,
        "det_per_image": res["all"].n_det / res["all"].n_images,
        "C": summary.best_C, "gamma": summary.best_gamma, "cv_f1": summary.cv_f1_mean,
        "n_support": summary.n_support, "train_s": t_train,
    }


def importance(row, sets, ops, repeats=5):
    """Permutation importance of each feature on the validation candidates (drop of F1 of text vs non-text)."""
    from textloc.features import feature_names

    t = dict(synthetic=400)
    t.update(row.train)
    train_items = training_items(sets)
    ts = training_set(row.config, train_items, training.POSITIVE_COVER, training.NEGATIVE_COVER, ops)
    model, _ = training.train(ts, synthetic=synthetic_set(row.config, t["synthetic"], ops), show_progress=False,
                              metadata={"config": row.config.to_dict()})
    val_items = sets["msra"][1] + sets["au"][1]
    vs = training.collect_images([s for s, _ in val_items], (g for _, g in val_items), row.config, ops)
    X, y = vs.X, vs.y

    def f1(Xp):
        p = model.decision_function(Xp) > 0
        tp = np.sum(p & (y == 1))
        return 2 * tp / max(p.sum() + (y == 1).sum(), 1)

    base = f1(X)
    rng = np.random.default_rng(0)
    out = []
    for j, name in enumerate(feature_names(row.config.features)):
        drops = []
        for _ in range(repeats):
            Xp = X.copy()
            Xp[:, j] = X[rng.permutation(len(X)), j]
            drops.append(base - f1(Xp))
        out.append((name, float(np.mean(drops)), float(np.std(drops))))
    lines = [f"Permutation importance, row '{row.name}': validation candidates {len(y)} "
             f"({int(y.sum())} text), F1 {base:.3f}; drop of F1 when the feature is shuffled (mean +- std of "
             f"{repeats})", "", "| feature | F1 drop |", "|---|---|"]
    lines += [f"| {n} | {m:.3f} +- {sd:.3f} |" for n, m, sd in sorted(out, key=lambda r: -r[1])]
    return "\n".join(lines)


def timing(names, sets, ops, repeats=5):
    """Median ms/image of ``detect`` for the rows ``names`` (shipped-style models trained on the train part),
    alternating rows image by image, ``repeats`` runs each; an image's time is its median."""
    locs = []
    train_items = training_items(sets)
    for n in names:
        row = next(r for r in rows() if r.name == n)
        ts = training_set(row.config, train_items, training.POSITIVE_COVER, training.NEGATIVE_COVER, ops)
        model, _ = training.train(ts, synthetic=synthetic_set(row.config, 400, ops), show_progress=False,
                                  metadata={"config": row.config.to_dict()})
        locs.append(TextLocalizer(row.config, model, backend=ops.name).warmup())
    val = [g for _, (g, _) in sets["msra"][1] + sets["au"][1]]
    per = [[] for _ in locs]
    for g in val:
        t = [[] for _ in locs]
        for _ in range(repeats):
            for k, loc in enumerate(locs):
                t0 = time.perf_counter()
                loc.detect(g)
                t[k].append((time.perf_counter() - t0) * 1e3)
        for k in range(len(locs)):
            per[k].append(float(np.median(t[k])))
    lines = [f"ms/image of detect on the {len(val)} validation images at 640 px (median of {repeats} runs "
             f"per image, rows alternated)", "", "| row | median | p25 | p75 | p95 |", "|---|---|---|---|---|"]
    for n, p in zip(names, per):
        q = np.percentile(p, [50, 25, 75, 95])
        lines.append(f"| {n} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | {q[3]:.2f} |")
    return "\n".join(lines)


PREAMBLE = [
    "# Ablation on the validation split of the training data (`bench/studies/ablation.py`)",
    "",
    "Validation: every 5th image (sorted index % 5 == 0) of MSRA-TD500 train (60) and AU-MSTR latin train (25),",
    "`textloc.training.validation_split`; the SVM of each row is trained as `textloc train` does on the other",
    "240 + 96 images and all 410 ICDAR 2013 born-digital images. MSRA-TD500 test is never used. Longest side 640.",
    "DetEval F: axis-aligned, union split rule; IoU F: IoU >= 0.5 one-to-one (both `textloc.evaluate`); dup rate:",
    "detections with IoU >= 0.8 to an earlier one. `val` = MSRA + AU pooled. Each row changes the row named in `vs`",
    "(`paper` = row 0; `current default` = the default before this study; `B` = pyramid + extended + close 5x15;",
    "`default` = row 43, the shipped default before box padding; row 58 the padded default, shipped before",
    "fragment labels; row 65 adds those; row 80 the default of stop 12; row 101 the shipped default, chosen by",
    "the 5-fold check of `bench/studies/folds.py`). ms/img: median time",
    "of `detect` on the 640-px grey image, one run per image",
    "on a shared 2-core machine while other jobs ran: rough (see timing.md for a careful measurement).",
    "With 85 images, F differences below ~0.02 are noise.",
    "",
]


HEADER = ("| # | change | vs | val DetEval F | val IoU F | MSRA DetEval F | MSRA IoU F | AU DetEval F | AU IoU F "
          "| dup rate | det/img | ms/img | C, gamma (CV F1) |")


def fmt(i, r):
    name, vs = (r[k].replace("|", "\\|") for k in ("name", "vs"))
    return (f"| {i} | {name} | {vs} | {r['deteval_f']:.3f} | {r['iou_f']:.3f} | {r['msra_deteval_f']:.3f} | "
            f"{r['msra_iou_f']:.3f} | {r['au_deteval_f']:.3f} | {r['au_iou_f']:.3f} | {r['duplicate_rate']:.3f} | "
            f"{r['det_per_image']:.1f} | {r['ms_median']:.1f} | {r['C']:g}, {r['gamma']:g} ({r['cv_f1']:.3f}) |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", nargs="*", help="substrings of row names to run (default: all)")
    ap.add_argument("--out", default=str(OUT / "ablation.md"))
    ap.add_argument("--json", default=str(OUT / "ablation.json"))
    ap.add_argument("--backend", default="taichi", choices=("taichi", "reference"))
    ap.add_argument("--importance", metavar="ROW", help="permutation importance study for the row named ROW")
    ap.add_argument("--timing", nargs="+", metavar="ROW", help="careful ms/image of the rows named ROW")
    args = ap.parse_args(argv)
    ops = get_ops(args.backend)
    sets = load_data()
    print(f"train: {sum(len(v[0]) for v in sets.values())} images; validation: MSRA {len(sets['msra'][1])}, "
          f"AU {len(sets['au'][1])}", file=sys.stderr)
    if args.timing:
        text = timing(args.timing, sets, ops)
        print(text)
        (OUT / "timing.md").write_text(text + "\n")
        return 0
    if args.importance:
        row = next(r for r in rows() if r.name == args.importance)
        text = importance(row, sets, ops)
        print(text)
        (OUT / "importance.md").write_text(text + "\n")
        return 0
    chosen = [r for r in rows() if not args.rows or any(k in r.name for k in args.rows)]
    prev = {}
    jp = Path(args.json)
    if jp.exists():
        prev = {r["name"]: r for r in json.loads(jp.read_text())}
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1))
    for i, row in enumerate(chosen):
        r = run_row(row, sets, ops)
        prev[row.name] = r
        print(fmt(i, r), flush=True)
    order = [r.name for r in rows()]
    results = [prev[n] for n in order if n in prev] + [v for n, v in prev.items() if n not in order]
    jp.parent.mkdir(parents=True, exist_ok=True)
    jp.write_text(json.dumps(results, indent=1))
    lines = PREAMBLE + [HEADER, "|" + "---|" * (HEADER.count("|") - 1)] + [fmt(i, r) for i, r in enumerate(results)]
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
