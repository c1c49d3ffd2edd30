"""Prototype (not in the package): judging a candidate by the other candidates of its image.

Usage::

    nice .venv/bin/python bench/proto_rescore.py [--study both|features|second]   # 5-fold (bench/folds.py)

Two ways to tell a whole line from a piece or a merge by how a candidate
relates to the others (other pyramid levels find the same line again; a piece
lies inside a better box):

1. **Agreement features** added to the SVM's 21 (``"extended"``): per
   candidate, over the candidates of the other levels, the largest IoU, the
   number with IoU > 0.5, the largest share of the candidate another covers
   and the largest share of another it covers.  The SVM is trained with them
   as ``textloc train`` trains.
2. **A second stage** after the SVM, trained on what the protocols count: a
   candidate is positive when its padded box has IoU >= 0.5 with a
   ground-truth box.  Its inputs are the SVM score, the level, the best score
   of a box containing it and of a box inside it, the number of positive
   boxes inside it and containing it, the best score and number of boxes at
   IoU >= 0.5, the score minus the image's best, the log of the number of
   candidates, log aspect and relative height.  Out of fold twice: the SVM
   scores of each image come from the fold model that did not see it, and the
   second stage of fold k is fit on the other folds' images.  It replaces
   the SVM score for the threshold and NMS (thresholds 0, -0.5, -1).

Results (2026-12-14; 5-fold DetEval F / IoU F pooled, the shipped default of the
time (21 features, now the ``fast`` preset) 0.497 / 0.333, MSRA-TD500 0.471 /
0.411, AU-MSTR 0.521 / 0.222):

====================================================  ==============  ==============  ==============
change                                                 all             MSRA-TD500      AU-MSTR
====================================================  ==============  ==============  ==============
agreement features (validation split: 0.505 / 0.332)   0.490 / 0.328   0.453 / 0.404   0.528 / 0.221
second stage, logistic regression, threshold -1        0.479 / 0.323   0.440 / 0.421   0.518 / 0.192
second stage, RBF SVM, threshold -1                    0.487 / 0.331   0.461 / 0.418   0.522 / 0.210
second stage, gradient boosting, threshold -1          0.466 / 0.322   0.424 / 0.414   0.510 / 0.200
only score, level and shape, logistic regr., -1        0.495 / 0.333   0.458 / 0.427   0.533 / 0.205
====================================================  ==============  ==============  ==============

At thresholds 0 and -0.5 every second stage is lower still (0.35-0.45 DetEval
F).  Neither is kept: what separates a line from its pieces is not in how the
boxes of one image overlap, any more than in the features of each box
(``bench/oracle.py``: a perfect verifier on the same candidates would reach
0.637 / 0.613 on the MSRA-TD500 validation part).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import ablation as A  # noqa: E402  (also puts the repository on sys.path)
import folds as FO  # noqa: E402

import textloc.candidates as C  # noqa: E402
import textloc.config as CF  # noqa: E402
import textloc.features as F  # noqa: E402
import textloc.localizer as L  # noqa: E402
import textloc.training as T  # noqa: E402
from textloc import Config, training  # noqa: E402
from textloc._ops import get_ops  # noqa: E402
from textloc.evaluate import ImageDetections, evaluate, iou_matrix  # noqa: E402
from textloc.localizer import nms  # noqa: E402

AGREE = ("agree_iou", "agree_n", "agree_inside", "agree_holds")
_ORIG_EXTRACT = C.extract_candidates


def _overlaps(boxes):
    """Intersection, IoU, share of i inside j and share of j inside i, for all pairs (diagonal 0)."""
    b = boxes
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    iw = np.clip(np.minimum(b[:, None, 2], b[None, :, 2]) - np.maximum(b[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(b[:, None, 3], b[None, :, 3]) - np.maximum(b[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    np.fill_diagonal(inter, 0.0)
    iou = inter / (area[:, None] + area[None, :] - inter)
    return area, iou, inter / area[:, None], inter / area[None, :]


def agreement(boxes, level):
    """The 4 agreement features (module docstring) of each candidate."""
    out = np.zeros((len(boxes), 4))
    if len(boxes) < 2:
        return out
    _, iou, inside, holds = _overlaps(boxes)
    other = level[:, None] != level[None, :]
    iou, inside, holds = (np.where(other, m, 0.0) for m in (iou, inside, holds))
    out[:, 0], out[:, 1] = iou.max(1), (iou > 0.5).sum(1)
    out[:, 2], out[:, 3] = inside.max(1), holds.max(1)
    return out


def _extract(gray, config, ops, *, keep_masks=True):
    if config.features != "agree":
        return _ORIG_EXTRACT(gray, config, ops, keep_masks=keep_masks)
    c = _ORIG_EXTRACT(gray, dataclasses.replace(config, features="extended"), ops, keep_masks=keep_masks)
    return C.Candidates(c.boxes, np.concatenate([c.features, agreement(c.boxes, c.level)], axis=1), c.level,
                        c.stats, c.levels)


def relations(boxes, scores, level, features):
    """The second stage's 12 inputs (module docstring) of each candidate."""
    n = len(boxes)
    if n == 0:
        return np.zeros((0, 12))
    area, iou, inside, _ = _overlaps(boxes)
    S = np.broadcast_to(scores[None, :], (n, n))

    def best(mask):
        return np.where(mask.any(1), np.where(mask, S, -np.inf).max(1), -2.0)

    holder = (inside >= 0.8) & (area[None, :] > area[:, None])  # j contains i
    piece = (inside.T >= 0.8) & (area[None, :] < area[:, None])  # j inside i
    same = iou >= 0.5
    return np.stack([scores, level.astype(float), best(holder), best(piece), (piece & (S > 0)).sum(1), best(same),
                     same.sum(1), scores - scores.max(), np.full(n, np.log1p(n)), features[:, 18], features[:, 20],
                     (holder & (S > 0)).sum(1)], axis=1)


def _padded(boxes, shape, pad):
    b = boxes.copy()
    h = b[:, 3] - b[:, 1]
    H, W = shape
    b[:, 0], b[:, 2] = np.maximum(0, b[:, 0] - pad[0] * h), np.minimum(W, b[:, 2] + pad[0] * h)
    b[:, 1], b[:, 3] = np.maximum(0, b[:, 1] - pad[1] * h), np.minimum(H, b[:, 3] + pad[1] * h)
    return b


def _score(recs, scores, config, threshold=0.0):
    """Pooled and per-fold evaluation of ``detect``'s steps after the SVM (threshold, NMS, padding) on
    ``scores``: ``(pooled, {source: result}, per-fold (DetEval F, IoU F))``."""
    dets = []
    for r, sc in zip(recs, scores):
        ok = np.flatnonzero(sc > threshold)
        keep = ok[nms(r["boxes"][ok], sc[ok], config.nms_iou, contain=config.nms_contain)] if ok.size else ok
        b = _padded(r["boxes"][keep], r["shape"], config.box_pad)
        lo, hi = np.floor(b[:, :2] + 1e-9), np.ceil(b[:, 2:] - 1e-9)
        dets.append(ImageDetections(image=str(r["sample"].image), boxes=np.c_[lo, hi - lo] / r["scale"],
                                    scores=sc[keep]))

    def ev(idx):
        return evaluate([recs[i]["sample"] for i in idx], [dets[i] for i in idx])

    n = range(len(recs))
    by = {s: ev([i for i in n if recs[i]["source"] == s]) for s in ("msra", "au")}
    folds = [ev([i for i in n if recs[i]["fold"] == k]) for k in range(FO.FOLDS)]
    return ev(list(n)), by, [(e.deteval.f, e.iou.f) for e in folds]


def _line(name, res):
    pooled, by, _ = res
    return (f"| {name} | {pooled.deteval.f:.3f} / {pooled.iou.f:.3f} | {by['msra'].deteval.f:.3f} / "
            f"{by['msra'].iou.f:.3f} | {by['au'].deteval.f:.3f} / {by['au'].iou.f:.3f} |")


def second_stage(items, fold, source, ops):
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    config = Config(features="extended")  # the chain these studies measured (now the fast preset)
    row = A.Row("fast preset (21 features)", config, "", {"min_extent": training.MIN_EXTENT})
    models = FO.fold_models(row, items, fold, ops)
    recs = []
    for i in np.flatnonzero(fold >= 0).tolist():
        s, (g, scale) = items[i]
        c = C.extract_candidates(g, config, ops, keep_masks=False)
        sc = models[fold[i]].decision_function(c.features) if len(c) else np.zeros(0)
        gt = np.asarray(s.boxes, np.float64) * scale
        dc = np.asarray(s.dont_care, bool)
        b = _padded(c.boxes, g.shape, config.box_pad)
        b = np.c_[b[:, :2], b[:, 2:] - b[:, :2]]
        y = (iou_matrix(b, gt[~dc]).max(1) >= 0.5) if (~dc).any() and len(b) else np.zeros(len(b), bool)
        use = ~((iou_matrix(b, gt[dc]).max(1) >= 0.5) & ~y) if dc.any() and len(b) else np.ones(len(b), bool)
        recs.append(dict(sample=s, shape=g.shape, scale=scale, fold=int(fold[i]), source=str(source[i]),
                         boxes=c.boxes, scores=sc, X=relations(c.boxes, sc, c.level, c.features), y=y, use=use))
    print(_line("shipped SVM", _score(recs, [r["scores"] for r in recs], config)), flush=True)
    learners = {"logistic regression": lambda: LogisticRegression(C=1.0, max_iter=2000),
                "RBF SVM": lambda: SVC(C=1.0, gamma="scale"),
                "gradient boosting": lambda: HistGradientBoostingClassifier(max_iter=200, learning_rate=0.05,
                                                                           max_leaf_nodes=15)}
    for cols_name, cols in (("", list(range(12))), (" without the relations", [0, 1, 7, 8, 9, 10])):
        for lname, make in learners.items():
            new = [None] * len(recs)
            for k in range(FO.FOLDS):
                tr = [r for r in recs if r["fold"] != k]
                X = np.concatenate([r["X"][r["use"]][:, cols] for r in tr])
                y = np.concatenate([r["y"][r["use"]] for r in tr])
                scaler = StandardScaler().fit(X)
                clf = make().fit(scaler.transform(X), y)
                for j, r in enumerate(recs):
                    if r["fold"] == k and len(r["X"]) == 0:
                        new[j] = np.zeros(0)
                    elif r["fold"] == k:
                        Xi = scaler.transform(r["X"][:, cols])
                        if hasattr(clf, "decision_function"):
                            new[j] = clf.decision_function(Xi)
                        else:
                            p = np.clip(clf.predict_proba(Xi)[:, 1], 1e-9, 1 - 1e-9)
                            new[j] = np.log(p / (1 - p))
            for t in (0.0, -0.5, -1.0):
                print(_line(f"second stage{cols_name}, {lname}, threshold {t:g}", _score(recs, new, config, t)),
                      flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", choices=("both", "features", "second"), default="both",
                    help="the agreement features (1), the second stage (2) or both")
    args = ap.parse_args(argv)
    ops = get_ops("taichi")
    items, fold, source = FO.load_all()
    print("| change | all | MSRA-TD500 | AU-MSTR |\n|---|---|---|---|")
    if args.study == "second":
        second_stage(items, fold, source, ops)
        return 0
    CF._FEATURES = CF._FEATURES + ("agree",)
    F.FEATURE_SETS["agree"] = F.FEATURE_SETS["extended"] + AGREE
    C.extract_candidates = T.extract_candidates = L.extract_candidates = _extract
    fl = {"min_extent": training.MIN_EXTENT}
    r = FO.run_row(A.Row("agreement features", Config(features="agree"), "fast preset (21 features)", fl), items, fold, source, ops)
    print(f"| agreement features | {r['deteval_f']:.3f} / {r['iou_f']:.3f} | {r['msra_deteval_f']:.3f} / "
          f"{r['msra_iou_f']:.3f} | {r['au_deteval_f']:.3f} / {r['au_iou_f']:.3f} |", flush=True)
    if args.study == "both":
        C.extract_candidates = T.extract_candidates = L.extract_candidates = _ORIG_EXTRACT
        second_stage(items, fold, source, ops)
    return 0


if __name__ == "__main__":
    sys.exit(main())
