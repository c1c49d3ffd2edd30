"""Prototype (not in the package): threshold and mask variants of the candidate stage.

Usage::

    nice .venv/bin/python bench/proto_candidate_variants.py VARIANT...            # validation split
    nice .venv/bin/python bench/proto_candidate_variants.py --folds VARIANT... [--out F.md]  # 5-fold (bench/folds.py)
    nice .venv/bin/python bench/proto_candidate_variants.py --misses VARIANT...   # bench/candidate_misses.py

A variant replaces ``t`` and the candidate mask ``closing(D, close) > t`` of
every pass (reference backend, ``tikernels.reference``; the SVM is trained for
it as ``bench/ablation.py`` trains a row, the ``fast`` preset's chain otherwise):

* ``floor:K``: ``t = max(floor(0.8 Otsu(D)), K)``;
* ``local:A:W``: a per-pixel threshold ``max(t, A x mean of D over a W x W
  window)`` (higher in textured surroundings);
* ``vline:L``: runs of ``D > t`` at least ``L`` rows tall (vertical edges of
  windows, poles, frames) removed before the closing: ``closing(m & ~open(m,
  L x 1))`` with ``m = D > t``, which equals the shipped mask when nothing is
  removed (thresholding commutes with flat closings);
* ``union:F``: the candidates of ``T = 0.8 Otsu`` and of ``T = F Otsu`` together;
* ``polarity:dark`` / ``polarity:light``: one polarity only, ``D`` replaced by
  one of the two top-hats it is the sum of (``B - S``: dark strokes on a
  light ground; ``S - A``: light on dark; ``S`` the smoothed image), with its
  own threshold by the same rule; ``polarity:split``: the candidates of both
  maps together (each polarity thresholded and closed on its own);
* ``rethresh:F``: the shipped candidates plus, inside each component the
  region rules reject (at least twice the minimum height and width: text
  merged with its surroundings into a blob, eq. 8 failing), the components of
  its pixels whose closed D is above ``max(t, F x Otsu of its closed D
  values)`` that pass the rules (:func:`_rethresh`).

Results (2026-12-14, the shipped default of the time, 21 features, now the ``fast``
preset, as the baseline: validation DetEval F /
IoU F 0.493 / 0.326, MSRA-TD500 part 0.485 / 0.407; candidate recall at IoU
>= 0.5 on the MSRA-TD500 validation part 0.481 with 13.8 candidates per image,
``--misses``):

=================  ==============  ==========================  ==========================
variant            validation      MSRA-TD500 part             candidates (recall, per image)
=================  ==============  ==========================  ==========================
floor:6            0.489 / 0.318   0.469 / 0.390
floor:8            0.461 / 0.318   0.440 / 0.387
floor:12           0.440 / 0.317   0.380 / 0.363
local:1:31         0.488 / 0.318   0.451 / 0.386
local:1.5:31       0.499 / 0.325   0.467 / 0.404
local:2:31         0.506 / 0.332   0.482 / 0.393
local:1.5:61       0.505 / 0.340   0.493 / 0.419               0.481, 13.9
local:1.5:121      0.496 / 0.327   0.469 / 0.406
local:2:61         0.487 / 0.339   0.472 / 0.414
local:2:121        0.495 / 0.338   0.471 / 0.414
local:3:61                                                     0.511, 22.6
vline:15           0.490 / 0.331   0.466 / 0.393               0.511, 16.4
vline:31           0.496 / 0.337   0.479 / 0.418               0.498, 14.2
vline:41           0.477 / 0.327   0.469 / 0.403               0.498, 14.0
union:1.6          0.438 / 0.307   0.405 / 0.346
=================  ==============  ==========================  ==========================

Polarity, 5-fold (``--folds``; DetEval F / IoU F, fold std in brackets; the
21-feature chain (``fast``), whose ``D = B - A`` holds both: 0.497 (0.030) / 0.333 (0.020)):

=================  ==============================  ==========  ===============  ===============
variant            5-fold                          folds up    MSRA-TD500       AU-MSTR
=================  ==============================  ==========  ===============  ===============
polarity:dark      0.440 (0.021) / 0.320 (0.010)   0, 1 of 5   0.395 / 0.372    0.494 / 0.243
polarity:light     0.435 (0.019) / 0.321 (0.013)   0, 1 of 5   0.371 / 0.353    0.517 / 0.271
polarity:split     0.444 (0.008) / 0.313 (0.013)   0, 1 of 5   0.404 / 0.337    0.485 / 0.274
rethresh:1.0       0.455 (0.028) / 0.302 (0.012)   0, 0 of 5   0.422 / 0.351    0.501 / 0.222
rethresh:0.8       0.463 (0.030) / 0.314 (0.015)   0, 0 of 5   0.421 / 0.363    0.518 / 0.236
=================  ==============================  ==========  ===============  ===============

Either polarity alone loses 0.06 DetEval F and 0.01 IoU F, lower in every
fold on DetEval (MSRA-TD500 has both: light signs on dark, dark print on
light).  The two maps thresholded and labelled apart give 6.4 detections per
image (3.5 shipped, 4.0 / 4.3 for one polarity) and lose as much: ``D`` as
their sum, one map, stays.  (Only AU-MSTR's IoU F, scored on words, rises with
one map, 0.222 -> 0.24-0.27: fewer words merge into lines.)  Re-thresholding
the blobs the region rules reject (2026-12-14, second session) adds 1.1-1.5
detections per image (5.0 / 4.6 against 3.5) and loses on both measures in
every fold: the blobs' sub-components are mostly not text.

None of the threshold and mask variants is kept.  Low thresholds are what MSRA-TD500 needs (the Otsu level of D
is 3-12 on its training photos); a floor only loses.  The local threshold
barely changes the candidates at A = 1.5 (13.8 -> 13.9 per image), so its
+0.012 on validation is the split's noise (about 0.02), and a higher A buys
recall with many more candidates.  Removing tall vertical runs frees a few
lines merged with window frames (merged misses 81 -> 75 of 233) without a
gain after the SVM.  Two thresholds give more candidates, and more false
alarms, than lines.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import ablation as A  # noqa: E402  (also puts the repository on sys.path)

import textloc.candidates as C  # noqa: E402
import textloc.config as CF  # noqa: E402
import textloc.features as F  # noqa: E402
import textloc.localizer as L  # noqa: E402
import textloc.training as T  # noqa: E402
import tikernels.reference as R  # noqa: E402
from textloc import Config, training  # noqa: E402
from textloc._ops import get_ops  # noqa: E402

VARIANTS = {}  # feature-set name -> variant spec
_CURRENT = [""]  # the variant of the extract_candidates call in progress
_ORIG_REGIONS = R.candidate_regions
_ORIG_EXTRACT = C.extract_candidates


def _mask(img, close_size, options):
    """``(mask, t)`` of one pass under the current variant (the reference chain otherwise)."""
    kind, _, arg = _CURRENT[0].partition(":")
    s = R.box_filter(img, options["smooth_size"])
    if kind == "polarity":  # one top-hat: B - S (dark strokes) or S - A (light strokes); D is their sum
        d = R.absdiff(R.closing(s, options["se_size"]) if arg == "dark" else R.opening(s, options["se_size"]), s)
    else:
        d = R.absdiff(R.opening(s, options["se_size"]), R.closing(s, options["se_size"]))
    t = R.candidate_threshold(d, mode=options["threshold_mode"], factor=options["threshold_factor"],
                              value=options["threshold_value"])
    if kind == "polarity":
        return R.threshold(R.closing(d, close_size), t), t
    if kind == "floor":
        t = max(t, int(arg))
        return R.threshold(R.closing(d, close_size), t), t
    if kind == "local":
        a, w = (float(v) for v in arg.split(":"))
        local = cv2.blur(d.astype(np.float32), (int(w), int(w)), borderType=cv2.BORDER_REFLECT)
        tl = np.maximum(float(t), a * local)
        return ((R.closing(d, close_size).astype(np.float32) > tl) * 255).astype(np.uint8), t
    m = ((d > t) * 255).astype(np.uint8)
    tall = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((int(arg), 1), np.uint8), borderType=cv2.BORDER_CONSTANT,
                            borderValue=0)
    return ((R.closing(m & ~tall, close_size) > 0) * 255).astype(np.uint8), t


def _rethresh(img, close_size, connectivity, options, factor):
    """``(mask, t, stats)`` of the shipped pass plus, for each component the region rules reject (at least
    twice the minimum size), the components of its pixels above ``max(t, factor x Otsu level of its closed
    D values)`` that pass the rules (``rethresh:F``; the rules are the default's, with the packed image's
    height for the height rule)."""
    s = R.box_filter(img, options["smooth_size"])
    d = R.absdiff(R.opening(s, options["se_size"]), R.closing(s, options["se_size"]))
    t = R.candidate_threshold(d, mode=options["threshold_mode"], factor=options["threshold_factor"],
                              value=options["threshold_value"])
    cd = R.closing(d, close_size)
    mask = R.threshold(cd, t)
    stats, labels = R.label(mask, connectivity=connectivity, return_labels=True)
    cfg = Config()
    ok = C.region_rules(stats, cfg, img.shape[0])
    parts = [stats]
    for k in np.flatnonzero(~ok & (stats[:, 3] >= 2 * cfg.min_height) & (stats[:, 2] >= 2 * cfg.min_width)):
        x, y, w, h, _ = stats[k].tolist()
        mine = labels[y : y + h, x : x + w] == k + 1
        vals = cd[y : y + h, x : x + w][mine].reshape(1, -1)
        level, _ = cv2.threshold(vals, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        sub = (mine & (cd[y : y + h, x : x + w] > max(int(level * factor), int(t)))).astype(np.uint8)
        st = R.label(sub, connectivity=connectivity)[0]
        st[:, 0] += x
        st[:, 1] += y
        parts.append(st[C.region_rules(st, cfg, img.shape[0])])
    return mask, t, np.ascontiguousarray(np.concatenate(parts), dtype=np.int32)


def _regions(images, *, close_sizes, connectivity=8, **options):
    if not _CURRENT[0] or options.get("smooth") != "box":
        return _ORIG_REGIONS(images, close_sizes=close_sizes, connectivity=connectivity, **options)
    out = []
    kind, _, arg = _CURRENT[0].partition(":")
    for img, close_size in zip(images, close_sizes, strict=True):
        if kind == "rethresh":
            out.append(_rethresh(img, close_size, connectivity, options, float(arg)))
            continue
        mask, t = _mask(img, close_size, options)
        out.append((mask, t, R.label(mask, connectivity=connectivity)[0]))
    return out


def _extract(gray, config, ops, *, keep_masks=True):
    if config.features not in VARIANTS:
        return _ORIG_EXTRACT(gray, config, ops, keep_masks=keep_masks)
    spec = VARIANTS[config.features]
    width = len(F.FEATURE_SETS[config.features])
    base = dataclasses.replace(config, features="extended")
    runs = [("", base.threshold_factor)]  # (variant of the pass, its threshold factor)
    if spec.startswith("union:"):
        runs.append(("", float(spec.partition(":")[2])))
    elif spec == "polarity:split":
        runs = [("polarity:dark", base.threshold_factor), ("polarity:light", base.threshold_factor)]
    else:
        runs = [(spec, base.threshold_factor)]
    parts = []
    try:
        for variant, f in runs:
            _CURRENT[0] = variant
            parts.append(_ORIG_EXTRACT(gray, dataclasses.replace(base, threshold_factor=f), ops, keep_masks=keep_masks))
    finally:
        _CURRENT[0] = ""
    level, levels, off = [], [], 0
    for c in parts:
        level.append(c.level + off)
        off += len(c.levels)
        levels += list(c.levels)
    feats = [np.concatenate([c.features, np.ones((len(c), width - c.features.shape[1]))], axis=1) for c in parts]
    return C.Candidates(np.concatenate([c.boxes for c in parts]), np.concatenate(feats), np.concatenate(level),
                        np.concatenate([c.stats for c in parts]), tuple(levels))


def install(spec: str) -> str:
    """Register ``spec`` as a feature-set name (the 21 features and a constant column, which the SVM's
    scaling zeroes; the models are told their set by the row's config) and patch textloc; returns the name."""
    name = "var_" + spec.replace(":", "_").replace(".", "p")
    CF._FEATURES = CF._FEATURES + (name,)
    F.FEATURE_SETS[name] = F.FEATURE_SETS["extended"] + ("const0",)
    VARIANTS[name] = spec
    R.candidate_regions = _regions
    C.extract_candidates = T.extract_candidates = L.extract_candidates = _extract
    return name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("variants", nargs="+",
                    help="floor:K, local:A:W, vline:L, union:F, polarity:dark|light|split or rethresh:F "
                         "(module docstring)")
    ap.add_argument("--folds", action="store_true", help="5-fold check (bench/folds.py) instead of the validation split")
    ap.add_argument("--out", help="with --folds: also write the table (markdown) here, e.g. "
                                  "bench/out/candidate_variants.md")
    ap.add_argument("--misses", action="store_true", help="only the candidate misses (bench/candidate_misses.py)")
    args = ap.parse_args(argv)
    for v in args.variants:
        kind, _, arg = v.partition(":")
        if kind not in ("floor", "local", "vline", "union", "polarity", "rethresh") or not arg or (
                kind == "polarity" and arg not in ("dark", "light", "split")):
            ap.error(f"unsupported variant, got {v!r} (accepted: floor:K, local:A:W, vline:L, union:F, "
                     "polarity:dark|light|split, rethresh:F)")
    names = [install(v) for v in args.variants]
    ops = get_ops("reference")
    if args.misses:
        import candidate_misses as CM

        for v, name in zip(args.variants, names):
            print(v)
            CM.get_ops = lambda backend: ops
            CM.extract_candidates = _extract
            CM.main(["--config-json", json.dumps({"features": name})])
        return 0
    fl = {"min_extent": training.MIN_EXTENT}
    rows = [A.Row(v, Config(features=name), "fast preset (21 features)", fl) for v, name in zip(args.variants, names)]
    if args.folds:
        import folds as FO

        items, fold, source = FO.load_all()
        base = FO.run_row(A.Row("fast preset (21 features)", Config(features="extended"), "", fl), items, fold, source,
                          get_ops("taichi"))  # (what the variants build on)
        lines = [f"5-fold check (`bench/folds.py`'s folds and scoring) of candidate-stage variants, prototypes "
                 f"not in the package (`bench/proto_candidate_variants.py --folds {' '.join(args.variants)}`; "
                 "module docstring): each variant's SVM is trained for it, on the reference backend.", "",
                 FO.HEADER, "|" + "---|" * (FO.HEADER.count("|") - 1), FO.fmt(base)]
        print("\n".join(lines), flush=True)
        for r in rows:
            lines.append(FO.fmt(FO.run_row(r, items, fold, source, ops), base))
            print(lines[-1], flush=True)
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text("\n".join(lines) + "\n")
        return 0
    sets = A.load_data()
    for r in rows:
        res = A.run_row(r, sets, ops)
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()
                          if k in ("name", "deteval_f", "iou_f", "msra_deteval_f", "msra_iou_f", "au_deteval_f",
                                   "au_iou_f", "det_per_image")}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
