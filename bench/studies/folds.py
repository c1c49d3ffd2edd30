"""5-fold check of ablation rows over all the training data, where the fixed validation split is too small.

Usage::

    nice .venv/bin/python -m bench.studies.folds [--rows NAME ...] [--out bench/out/folds.md]

``bench/studies/ablation.py`` scores each row on one fixed validation split (85
images), so its F differences below ~0.02 are noise.  Here a row is
cross-validated over the 421 images of MSRA-TD500 ``train`` and AU-MSTR
latin ``train``: fold k holds out the images whose sorted index % 5 == k in
each (fold 0 is ``textloc.training.validation_split``), the SVM is trained
exactly as in ``bench/studies/ablation.py`` on the other four folds and all ICDAR
2013 born-digital images, and the held-out detections of the five folds are
pooled and scored with :func:`textloc.evaluate.evaluate` (the regions as they are, or, for the rows
with ``level="auto"``, MSRA-TD500 at line level and AU-MSTR at word level).  The spread is
the standard deviation of the five folds' own F.  MSRA-TD500 ``test`` is
never read.  Rows that change only :data:`textloc.config.OUTPUT_FIELDS`
reuse the fold models of the row they change.  Two training options exist
only here: ``icdar=False`` leaves the ICDAR 2013 images out of every fold's
training, and ``augment`` adds training-only copies of every image
(:func:`augmented`), each in its image's fold.  ``seed`` is the seed of
``textloc.training.train`` (the class balancing's sampling and the folds of
its C / gamma search; 0 in every other row): the rows with seeds 1-5 measure
how much of a row's F is that draw.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench.studies._common import (CACHE, DATA, OUT, Row, cache_dict, load_grays, synthetic_set, train_options,
                                   training_set, validate)
from textloc import Config, SVMModel, TextLocalizer, training
from textloc._ops import get_ops
from textloc.datasets import natural_key, read_dataset
from textloc.evaluate import evaluate

FOLDS = training.VALIDATION_EVERY
FL = {"min_extent": training.MIN_EXTENT}  # the labelling rule of the defaults until 2026-12-15 (fragments)


def rows():
    S = Config(min_height=6, min_width=12, features="extended")  # the shipped default of stop 12 (spelled out: defaults change)
    r = dataclasses.replace
    base = "stop-12 default (h>=6, w>=12)"
    out = [Row(base, S, "", FL)]
    fast_note = " = fast (the default until 2026-12-14, the fast preset until 2026-12-15)"
    out += [Row(f"size rule h>={h}, w>={w}" + (fast_note if (h, w) == (7, 14) else ""),
                  r(S, min_height=h, min_width=w), base, FL) for h, w in ((8, 16), (8, 12), (7, 14), (8, 20), (10, 20))]
    out += [Row(name, r(S, **kw), base, {**FL, **tr}) for name, kw, tr in (
        ("box padding 0.3 along, 0.05 across", {"box_pad": (0.3, 0.05)}, {}),
        ("box padding 0.2 along, 0.1 across", {"box_pad": (0.2, 0.1)}, {}),
        ("no synthetic negatives", {}, {"synthetic": 0}),
        ("2000 samples per class", {}, {"max_per_class": 2000}),
        ("NMS IoU 0.4", {"nms_iou": 0.4}, {}))]
    D = r(S, min_height=7, min_width=14)
    shipped = "size rule h>=7, w>=14 = fast (the default until 2026-12-14, the fast preset until 2026-12-15)"
    out += [Row(f"fast + max height fraction {f:g}", r(D, max_height_fraction=f), shipped, FL)
            for f in (0.5, 0.3)]
    out += [Row(f"fast, labels: pieces (cover < {k:g} of every GT box) non-text", D, shipped,
                  {**FL, "min_complete": k}) for k in (0.2, 0.3, 0.5)]
    DS, ds = r(D, features="stroke"), "fast + stroke features = stroke default (shipped until 2026-12-15)"
    out += [Row(ds, DS, shipped, FL)]
    out += [Row(f"stroke default, {name}", r(DS, **kw), ds, FL) for name, kw in (
        ("score > -0.3", {"score_threshold": -0.3}),
        ("score > -0.15", {"score_threshold": -0.15}),
        ("score > 0.15", {"score_threshold": 0.15}),
        ("NMS IoU 0.4", {"nms_iou": 0.4}),
        ("NMS IoU 0.6", {"nms_iou": 0.6}),
        ("box padding 0.3 along, 0.05 across", {"box_pad": (0.3, 0.05)}),
        ("box padding 0.2 along, 0.05 across", {"box_pad": (0.2, 0.05)}),
        ("box padding 0.25 along, 0.1 across", {"box_pad": (0.25, 0.1)}))]
    out += [Row(name, r(D, **kw), shipped, FL) for name, kw in (
        ("fast, opening / closing element S(1,3)", {"se_size": (1, 3)}),
        ("fast, opening / closing element S(1,7)", {"se_size": (1, 7)}),
        ("fast, smoothing S(3,3)", {"smooth_size": (3, 3)}),
        ("fast, smoothing S(2,3)", {"smooth_size": (2, 3)}),
        ("fast, 4-connected labelling", {"connectivity": 4}))]
    # 2026-12-14, second session: candidate-stage and training variants on the stroke-feature default
    out += [Row(f"stroke default, {name}", r(DS, **kw), ds, {**FL, **tr}) for name, kw, tr in (
        ("W/H > 1.2 (eq. 8 relaxed)", {"min_aspect": 1.2}, {}),
        ("W/H > 1.0", {"min_aspect": 1.0}, {}),
        ("T = 0.7 Otsu(D)", {"threshold_factor": 0.7}, {}),
        ("T = 0.9 Otsu(D)", {"threshold_factor": 0.9}, {}),
        ("coarse levels not packed (a threshold each)", {"pack_levels": False}, {}),
        ("split closing 1x9 at scale 1", {"split_close": (1, 9)}, {}),
        ("split closing 1x15 at scale 1", {"split_close": (1, 15)}, {}),
        ("labels: pieces (cover < 0.2 of every GT box) non-text", {}, {"min_complete": 0.2}),
        ("labels: pieces (cover < 0.3 of every GT box) non-text", {}, {"min_complete": 0.3}),
        ("SVM C = 3, gamma = 0.03 (fixed)", {}, {"c_grid": (3.0,), "gamma_grid": (0.03,)}),
        ("SVM C = 10, gamma = 0.01 (fixed)", {}, {"c_grid": (10.0,), "gamma_grid": (0.01,)}),
        ("SVM C = 30, gamma = 0.03 (fixed)", {}, {"c_grid": (30.0,), "gamma_grid": (0.03,)}),
        ("SVM C = 10, gamma = 0.1 (fixed)", {}, {"c_grid": (10.0,), "gamma_grid": (0.1,)}),
        ("trained without ICDAR 2013", {}, {"icdar": False}),
        ("trained on the images and their blurred copies (Gaussian, sigma 1)", {}, {"augment": ("blur",)}),
        ("trained on the images and their 3/4-scale copies", {}, {"augment": ("scale0.75",)}))]
    # the noise of training: the same rows with other seeds of textloc.training.train (seed 0 above)
    out += [Row(f"stroke default, training seed {k}", DS, ds, {**FL, "seed": k}) for k in range(1, 6)]
    out += [Row(f"fast, training seed {k}", D, shipped, {**FL, "seed": k}) for k in range(1, 6)]
    out += [Row(f"stroke default, {n} samples per class, training seed {k}", DS, ds,
                  {**FL, "max_per_class": n, "seed": k}) for n, seeds in ((2000, 3), (4000, 2)) for k in range(seeds)]
    out += [Row(f"stroke default, labels: pieces (cover < 0.2 of every GT box) non-text, training seed {k}", DS, ds,
                  {**FL, "min_complete": 0.2, "seed": k}) for k in range(1, 6)]
    # 2026-12-15: on the piece labels (1000 samples per class): output settings (the same fold models),
    # more samples per class; the shipped default and fast preset are the rows "... 4000 ..., training seed 0"
    pl = "stroke default, labels: pieces (cover < 0.2 of every GT box) non-text"
    PL = {**FL, "min_complete": 0.2}
    seeded = lambda base, k: f"{base}, training seed {k}" if k else base  # noqa: E731
    out += [Row(f"piece labels, {name}", r(DS, **kw), pl, PL) for name, kw in (
        ("score > -0.15", {"score_threshold": -0.15}),
        ("score > 0.15", {"score_threshold": 0.15}),
        ("NMS IoU 0.4", {"nms_iou": 0.4}),
        ("NMS IoU 0.6", {"nms_iou": 0.6}),
        ("box padding 0.3 along, 0.05 across", {"box_pad": (0.3, 0.05)}))]
    out += [Row(f"piece labels, NMS IoU 0.4, training seed {k}", r(DS, nms_iou=0.4), seeded(pl, k),
                  {**PL, "seed": k}) for k in range(1, 6)]
    fp = "fast, labels: pieces (cover < 0.2 of every GT box) non-text"
    out += [Row(f"{fp}, training seed {k}", D, f"fast, training seed {k}", {**PL, "seed": k}) for k in range(1, 6)]
    for name, cfg, base in (("piece labels", DS, pl), (fp, D, fp)):
        out += [Row(f"{name}, 2000 samples per class, training seed {k}", cfg, seeded(base, k),
                      {**PL, "max_per_class": 2000, "seed": k}) for k in range(6)]
        out += [Row(f"{name}, 4000 samples per class (all text candidates), training seed {k}"
                      + (" = " + ("shipped default" if cfg is DS else "fast preset") if k == 0 else ""), cfg,
                      seeded(base, k), {**PL, "max_per_class": 4000, "seed": k}) for k in range(6)]
    # 2026-12-15, issue 29: other candidate sources on the shipped default, scored at the level each
    # source is annotated at (level="auto": MSRA-TD500 lines, AU-MSTR each line's words), as
    # bench/studies/lines_words.py scores them; their base row is the shipped default scored so
    SH = {"min_extent": training.MIN_EXTENT, "min_complete": 0.2, "max_per_class": 4000}
    lw = "shipped default (lines and words), scored at the annotated levels"
    out += [Row(lw, Config(), "", SH, level="auto")]
    out += [Row(f"shipped default + MSER lines at scale {f:g}, annotated levels", r(Config(), mser_scale=f), lw, SH,
                level="auto") for f in (1.0, 0.5, 0.25)]
    return out


def augmented(items, kind: str) -> list:
    """Training-only copies of ``items`` (each ``(sample, (grey, scale))``): ``"blur"``, a Gaussian blur of
    sigma 1 px; ``"scale0.75"``, the grey image resized to 3/4 (area average)."""
    out = []
    for s, (g, scale) in items:
        if kind == "blur":
            out.append((s, (cv2.GaussianBlur(g, (0, 0), 1.0), scale)))
        elif kind == "scale0.75":
            g2 = cv2.resize(g, (round(g.shape[1] * 0.75), round(g.shape[0] * 0.75)), interpolation=cv2.INTER_AREA)
            out.append((s, (g2, scale * g2.shape[1] / g.shape[1])))
        else:
            raise ValueError(f"unsupported augmentation, got {kind!r} (accepted: 'blur', 'scale0.75')")
    return out


def load_all():
    """``(items, fold, source)``: (sample, (grey, scale)) of MSRA-TD500 train, AU-MSTR train and ICDAR
    2013, each item's fold (-1 = ICDAR, training only) and its source's name."""
    items, fold, source = [], [], []
    for name, rel in (("msra", "msra-td500/train"), ("au", "au-mstr-latin/train"),
                      ("icdar", "icdar2013-born-digital")):
        samples = read_dataset(DATA / rel)
        grays = load_grays(name, samples)
        by_name = {s.name: g for s, g in zip(samples, grays)}
        for i, s in enumerate(sorted(samples, key=lambda s: natural_key(s.name))):
            items.append((s, by_name[s.name]))
            fold.append(-1 if name == "icdar" else i % FOLDS)
            source.append(name)
    return items, np.array(fold), np.array(source)


_MODELS = {}


def fold_models(row, items, fold, ops):
    """The row's five SVMs (fold k's trained without fold k), cached per training configuration."""
    t = train_options(row)
    key = json.dumps([cache_dict(row.config), {k: list(v) if isinstance(v, tuple) else v for k, v in t.items()}],
                     sort_keys=True)
    disk = [CACHE / f"fold_{hashlib.sha1(key.encode()).hexdigest()[:16]}_{k}.npz" for k in range(FOLDS)]
    if key not in _MODELS and all(p.exists() for p in disk):  # (trained by an earlier run: minutes saved)
        _MODELS[key] = [SVMModel.load(p) for p in disk]
    if key not in _MODELS:
        kinds = tuple(t.get("augment", ()))  # (training-only copies of every image, in its image's fold)
        all_items = list(items) + [it for kind in kinds for it in augmented(items, kind)]
        all_fold = np.tile(fold, 1 + len(kinds))
        ts = training_set(row.config, all_items, t["positive"], t["negative"], ops, t["min_extent"],
                            t["max_extent"], tag=" + ".join(("all folds",) + kinds), min_complete=t["min_complete"])
        syn = synthetic_set(row.config, t["synthetic"], ops)
        models, meta = [], {"config": row.config.to_dict()}
        for k in range(FOLDS):
            keep = (all_fold[ts.groups] != k) & (t.get("icdar", True) | (all_fold[ts.groups] >= 0))
            sub = training.TrainingSet(ts.X[keep], ts.y[keep], ts.groups[keep], int(np.sum(all_fold != k)), 0)
            model, _ = training.train(sub, synthetic=syn, max_per_class=t["max_per_class"], metadata=meta,
                                      synthetic_share=t["synthetic_share"], c_grid=t["c_grid"],
                                      gamma_grid=t["gamma_grid"], show_progress=False, seed=t.get("seed", 0),
                                      hard_negative_share=t["hard_negative_share"])
            models.append(model)
            model.save(disk[k])
        _MODELS[key] = models
    return _MODELS[key]


def run_row(row, items, fold, source, ops):
    t0 = time.monotonic()
    models = fold_models(row, items, fold, ops)
    per = {"msra": ([], []), "au": ([], [])}
    fold_f = []
    for k, model in enumerate(models):
        loc = TextLocalizer(row.config, model, backend=ops.name)
        ks, kd = [], []
        for name in per:
            held = [items[i] for i in np.flatnonzero((fold == k) & (source == name))]
            s, d = validate(loc, held)
            per[name][0].extend(s)
            per[name][1].extend(d)
            ks += s
            kd += d
        e = evaluate(ks, kd, level=row.level)
        fold_f.append((e.deteval.f, e.iou.f))
    res = {name: evaluate(*v, level=row.level) for name, v in per.items()}
    res["all"] = evaluate(per["msra"][0] + per["au"][0], per["msra"][1] + per["au"][1], level=row.level)
    ff = np.array(fold_f)
    return {
        "name": row.name, "vs": row.vs,
        "deteval_f": res["all"].deteval.f, "iou_f": res["all"].iou.f,
        "deteval_f_std": float(ff[:, 0].std()), "iou_f_std": float(ff[:, 1].std()),
        "msra_deteval_f": res["msra"].deteval.f, "msra_iou_f": res["msra"].iou.f,
        "au_deteval_f": res["au"].deteval.f, "au_iou_f": res["au"].iou.f,
        "det_per_image": res["all"].n_det / res["all"].n_images, "ms_median": res["all"].ms_median,
        "msra_nested": res["msra"].nesting_rate, "au_nested": res["au"].nesting_rate,
        "fold_f": fold_f, "seconds": time.monotonic() - t0,
    }


HEADER = ("| change | vs | DetEval F (fold std) | IoU F (fold std) | folds up vs `vs` (DetEval, IoU) | MSRA DetEval F "
          "| MSRA IoU F | AU DetEval F | AU IoU F | det/img | ms/img | nested MSRA, AU |")


def fmt(r, base=None):
    """A table row; ``base`` is the result of the row ``r`` changes (for the count of folds it beats)."""
    up = ""
    if base is not None:
        d = np.array(r["fold_f"]) - np.array(base["fold_f"])
        up = f"{int(np.sum(d[:, 0] > 0))}, {int(np.sum(d[:, 1] > 0))} of {len(d)}"
    return (f"| {r['name']} | {r['vs']} | {r['deteval_f']:.3f} ({r['deteval_f_std']:.3f}) | {r['iou_f']:.3f} "
            f"({r['iou_f_std']:.3f}) | {up} | {r['msra_deteval_f']:.3f} | {r['msra_iou_f']:.3f} | "
            f"{r['au_deteval_f']:.3f} | {r['au_iou_f']:.3f} | {r['det_per_image']:.1f} | {r['ms_median']:.1f} | "
            + (f"{100 * r['msra_nested']:.1f}%, {100 * r['au_nested']:.1f}% |" if "msra_nested" in r else "- |"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", nargs="*", help="substrings of row names to run (default: all)")
    ap.add_argument("--out", default=str(OUT / "folds.md"))
    ap.add_argument("--json", default=str(OUT / "folds.json"))
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    items, fold, source = load_all()
    chosen = [r for r in rows() if not args.rows or any(k in r.name for k in args.rows)]
    jp = Path(args.json)
    prev = {r["name"]: r for r in json.loads(jp.read_text())} if jp.exists() else {}
    print(HEADER)
    print("|" + "---|" * (HEADER.count("|") - 1))
    for row in chosen:
        r = run_row(row, items, fold, source, ops)
        prev[row.name] = r
        print(fmt(r, prev.get(row.vs)), flush=True)
    results = [prev[r.name] for r in rows() if r.name in prev]
    jp.parent.mkdir(parents=True, exist_ok=True)
    jp.write_text(json.dumps(results, indent=1))
    n = int(np.sum(fold >= 0))
    lines = [f"{FOLDS}-fold cross-validation over the {n} MSRA-TD500 + AU-MSTR training images "
             f"(`bench/studies/folds.py`; fold k = sorted index % {FOLDS} == k of each, fold 0 = the fixed validation "
             "split; each fold's SVM trained on the other folds + ICDAR 2013 born-digital; held-out detections "
             "pooled; fold std = standard deviation of the folds' own F). MSRA-TD500 test is never used.", "",
             HEADER, "|" + "---|" * (HEADER.count("|") - 1)] + [fmt(r, prev.get(r["vs"])) for r in results]
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
