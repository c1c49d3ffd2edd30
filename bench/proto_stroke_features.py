"""Prototype (not in the package): binarisation and stroke-width features added to ``"extended"``.

Usage::

    nice .venv/bin/python bench/proto_stroke_features.py --subset 0156           # validation split
    nice .venv/bin/python bench/proto_stroke_features.py --subset 0156 --folds   # 5-fold (bench/folds.py)
    nice .venv/bin/python bench/proto_stroke_features.py --subset 01569 --split --folds

Inside each candidate's box on the input grey image: Otsu binarisation, the
minority side taken as the strokes, then (by index for ``--subset``)

0. ``sw_cv``: std / mean of the stroke widths (twice the L2 distance
   transform on its ridge: pixels equal to their 3x3 maximum), 1. ``sw_rel``:
   their mean / box height, 2. ``fg_frac``: stroke pixels / box area,
   3. ``cc_rate``: connected strokes (>= 3 px) per box height of width,
   4. ``cc_h_cv``: std / mean of their heights, 5. ``rl_cv``: std / mean of
   the horizontal stroke runs, 6. ``rl_rel``: their mean / box height,
   7. ``mr_cv`` and 8. ``mr_rel``: the same of the per-pixel shorter of the
   horizontal and vertical runs (a stroke width without a distance transform),
   9. ``row_valley``, a. ``ink_rows``, b. ``row_bands``: the row profile of
   the strokes (:func:`row_profile`; is the box one line of text or stacked
   lines, the commonest merge: 55 of the 81 merged misses of the MSRA-TD500
   validation part, 88 of 158 on AU-MSTR's).

``--split`` also adds candidates: each candidate's row bands when it has two
or more (:func:`split_children`), so that stacked lines merged by the
closing are offered one by one as well.

The features are computed by patching ``textloc.candidates.extract_candidates``
(a feature set named ``stroke<subset>``), per box in NumPy / OpenCV, far too
slow to ship as is: features 0, 1, 5 and 6 alone took 2.66 ms per image at
longest side 640 (median over the MSRA-TD500 test images, 10 candidates per
image: ~270 us a candidate); ``--time`` measures all nine on the input image
(+10.1 ms per image) or with ``--at-level`` on each candidate's level (+7.9 ms).
The cost is per call, not per pixel: crops resized to a height of 16-32 px
first took 315-321 us a candidate against 361 (NumPy's small-array overhead:
``np.pad``, ``std`` and ``mean`` dominate).  ``--batched``
(:func:`stroke_features_batched`: all boxes in one canvas, one distance
transform and ``bincount`` sums; the same runs, stroke widths correlated 0.85-0.90
with the per-box ones) still costs +1.32 ms per image (``--time --batched``):
the boxes hold a median 82,000 pixels per image (the canvas 144,000), and the
distance transform (0.48 ms) and ridge test (0.63 ms) are per pixel; features
on box crops scaled to a fixed height would cut the pixels, not the ~20 us of
per-box calls.  Shipped since as the kernel ``tikernels.stroke_stats`` (the batched
definition, features 0, 1, 5, 6: feature set ``"stroke"``; 5-fold 0.515 (0.031) / 0.350
(0.021), 5 of 5 folds up on both, 0.43 ms median per test image), the default since
2026-12-14 (``detect()`` stays within its 3 ms target with it).  SVMs are trained
and scored exactly as ``bench/ablation.py`` / ``bench/folds.py`` do; the
shipped default of the time (21 features, now the ``fast`` preset) is the baseline.
Results (2026-12-14, DetEval F / IoU F):

========  ==============  ===========================  ==========  ==============  ==============
subset    validation      5-fold (std of the folds)    folds up    MSRA 5-fold     AU-MSTR 5-fold
========  ==============  ===========================  ==========  ==============  ==============
(none)    0.493 / 0.326   0.497 (0.030) / 0.333 (0.020)            0.471 / 0.411   0.521 / 0.222
01234     0.504 / 0.346   0.498 (0.040) / 0.344 (0.019)  2, 4 of 5   0.469 / 0.430   0.526 / 0.225
01        0.503 / 0.340   0.499 (0.031) / 0.341 (0.013)  3, 4 of 5   0.468 / 0.423   0.527 / 0.228
56        0.521 / 0.347   0.500 (0.043) / 0.341 (0.019)  3, 4 of 5   0.472 / 0.423   0.527 / 0.224
0156                      0.512 (0.031) / 0.349 (0.019)  4, 4 of 5   0.483 / 0.433   0.538 / 0.231
5678      0.516 / 0.339   0.504 (0.031) / 0.342 (0.026)  4, 4 of 5   0.478 / 0.423   0.531 / 0.227
2         0.491 / 0.323
34        0.490 / 0.326
234       0.498 / 0.327
01569                     0.503 (0.035) / 0.341 (0.020)  2, 4 of 5   0.469 / 0.421   0.536 / 0.230
01569ab                   0.493 (0.039) / 0.339 (0.017)  2, 3 of 5   0.458 / 0.421   0.527 / 0.225
01569 S                   0.441 (0.028) / 0.339 (0.015)  0, 4 of 5   0.407 / 0.413   0.473 / 0.235
0156 S                    0.441 (0.028) / 0.335 (0.018)  0, 3 of 5   0.414 / 0.407   0.463 / 0.234
========  ==============  ===========================  ==========  ==============  ==============

(S: ``--split``.)  The row profile does not help the verifier: with it the
5-fold F is lower than with 0156 alone (0.512 / 0.349, per-box).  The row-band
children free stacked lines but split many single lines too, and DetEval F
falls by 0.06: nothing of either is kept.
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
from textloc import Config, training  # noqa: E402
from textloc._ops import get_ops  # noqa: E402

NAMES = ("sw_cv", "sw_rel", "fg_frac", "cc_rate", "cc_h_cv", "rl_cv", "rl_rel", "mr_cv", "mr_rel",
         "row_valley", "ink_rows", "row_bands")
_K3 = np.ones((3, 3), np.uint8)


def _runs(f: np.ndarray) -> np.ndarray:
    """Length of the horizontal run of True holding each pixel of ``f`` (0 elsewhere)."""
    h, w = f.shape
    pad = np.zeros((h, w + 2), np.int8)
    pad[:, 1:-1] = f
    d = np.diff(pad, axis=1)
    starts = np.flatnonzero(d.ravel() == 1)
    lengths = np.flatnonzero(d.ravel() == -1) - starts
    first = np.concatenate([[0], np.cumsum(np.bincount(starts // (w + 1), minlength=h))[:-1]])
    run = first[:, None] + np.cumsum(d == 1, axis=1)[:, :w] - 1
    out = np.zeros((h, w), np.int64)
    out[f] = lengths[run[f]]
    return out


def _strokes(gray: np.ndarray, x: int, y: int, w: int, h: int) -> np.ndarray:
    """The box's Otsu binarisation (0 / 255), the minority side as strokes (255)."""
    _, bw = cv2.threshold(gray[y : y + h, x : x + w], 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return cv2.bitwise_not(bw) if 2 * cv2.countNonZero(bw) > w * h else bw


def stroke_features(gray: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """The 9 features (module docstring) of each ``x, y, w, h`` rectangle of ``gray``."""
    out = np.zeros((len(rects), len(NAMES)))
    for i, (x, y, w, h) in enumerate(rects.tolist()):
        if w < 3 or h < 3:
            continue
        bw = _strokes(gray, x, y, w, h)
        fg = bw > 0
        dt = cv2.distanceTransform(bw, cv2.DIST_L2, 3)
        sw = 2 * dt[fg & (dt >= cv2.dilate(dt, _K3) - 1e-6) & (dt > 0)]
        if sw.size >= 2:
            out[i, 0:2] = sw.std() / (sw.mean() + 1e-6), sw.mean() / h
        out[i, 2] = fg.mean()
        _, _, st, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
        st = st[1:][st[1:, 4] >= 3]
        out[i, 3] = len(st) / (w / h)
        if len(st) >= 2:
            out[i, 4] = st[:, 3].std() / (st[:, 3].mean() + 1e-6)
        d = np.diff(np.pad(fg, ((0, 0), (1, 1))).astype(np.int8), axis=1).ravel()
        runs = np.flatnonzero(d == -1) - np.flatnonzero(d == 1)  # horizontal stroke runs
        if runs.size >= 2:
            out[i, 5:7] = runs.std() / (runs.mean() + 1e-6), runs.mean() / h
        m = np.minimum(_runs(fg), _runs(fg.T.copy()).T)[fg].astype(np.float64)
        if m.size >= 2:
            out[i, 7:9] = m.std() / (m.mean() + 1e-6), m.mean() / h
        out[i, 9:12] = row_profile(fg)
    return out


def _profile(fg: np.ndarray) -> np.ndarray:
    """The row profile of the strokes: their share of each row, 3-row mean."""
    return np.convolve(fg.mean(axis=1), np.ones(3) / 3, mode="same")


def row_profile(fg: np.ndarray) -> tuple:
    """9-11 from the row profile (:func:`_profile`): the deepest valley between the top half's and
    the bottom half's peaks over the lower peak (~1 for one line of text, ~0 for two stacked lines),
    the share of rows above half the highest peak, and the number of :func:`row_bands`."""
    h = fg.shape[0]
    p = _profile(fg)
    top = int(np.argmax(p[: h // 2])) if h >= 2 else 0
    bot = h // 2 + int(np.argmax(p[h // 2 :]))
    peak = min(p[top], p[bot])
    valley = p[top : bot + 1].min() / (peak + 1e-6) if peak > 0 else 1.0
    mx = p.max()
    if mx <= 0:
        return valley, 0.0, 0.0
    return valley, float(np.mean(p > 0.5 * mx)), float(len(row_bands(p)))


def stroke_features_batched(gray: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Features 0, 1, 5 and 6 of :func:`stroke_features` (the others 0) with a few calls per image.

    Each box's Otsu binarisation (minority side as strokes) goes into one canvas, the boxes
    stacked with a zero row between them and a zero column on each side; one distance
    transform, one dilation and ``bincount`` sums per box give the stroke widths, one
    ``diff`` over the flattened canvas the horizontal runs.  Unlike the per-box version the
    canvas border around each box counts as background for the distance transform.
    """
    r = np.asarray(rects, np.int64).reshape(-1, 4)
    n = len(r)
    out = np.zeros((n, len(NAMES)))
    ok = np.flatnonzero((r[:, 2] >= 3) & (r[:, 3] >= 3))
    if ok.size == 0:
        return out
    wc = int(r[ok, 2].max()) + 2
    tops = np.concatenate([[1], 1 + np.cumsum(r[ok, 3] + 1)[:-1]])
    canvas = np.zeros((int(tops[-1] + r[ok[-1], 3] + 1), wc), np.uint8)
    row_box = np.full(canvas.shape[0], n, np.int64)  # n: no box (the zero rows)
    for k, t in zip(ok.tolist(), tops.tolist()):
        x, y, w, h = r[k].tolist()
        v = canvas[t : t + h, 1 : 1 + w]
        cv2.threshold(gray[y : y + h, x : x + w], 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU, dst=v)
        if 2 * cv2.countNonZero(v) > w * h:
            cv2.bitwise_not(v, dst=v)
        row_box[t : t + h] = k
    hgt = r[:, 3].astype(np.float64)

    def moments(box, val):
        cnt = np.bincount(box, minlength=n + 1)[:n]
        s1 = np.bincount(box, val, minlength=n + 1)[:n]
        s2 = np.bincount(box, val * val, minlength=n + 1)[:n]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = s1 / cnt
            std = np.sqrt(np.maximum(s2 / cnt - mean * mean, 0.0))
        use = cnt >= 2
        return use, std / (mean + 1e-6), mean / hgt

    dt = cv2.distanceTransform(canvas, cv2.DIST_L2, 3)
    ridge = np.flatnonzero(((dt > 0) & (dt >= cv2.dilate(dt, _K3) - 1e-6)).ravel())
    use, cv_, rel = moments(row_box[ridge // wc], 2.0 * dt.ravel()[ridge])
    out[use, 0], out[use, 1] = cv_[use], rel[use]
    d = np.diff((canvas.ravel() > 0).view(np.int8))  # rows end in a zero column: runs never wrap
    starts = np.flatnonzero(d == 1) + 1
    lengths = (np.flatnonzero(d == -1) + 1 - starts).astype(np.float64)
    use, cv_, rel = moments(row_box[starts // wc], lengths)
    out[use, 5], out[use, 6] = cv_[use], rel[use]
    return out


def row_bands(p: np.ndarray, frac: float = 0.3) -> list:
    """``(r0, r1)`` row ranges where the row profile ``p`` (:func:`_profile`) is above ``frac`` x its maximum."""
    if p.max() <= 0:
        return []
    d = np.diff(np.r_[False, p > frac * p.max(), False].astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def split_children(gray, c, config, ops, name):
    """Extra candidates: the row bands (:func:`row_bands`) of each candidate that has two or more, each
    cut to its strokes' columns, kept when it passes the size and aspect rules; features as for the
    candidates (the component's density taken as the parent's)."""
    H, W = gray.shape
    rects = C.pixel_rects(c.boxes, W, H)
    boxes, parent = [], []
    for i, (x, y, w, h) in enumerate(rects.tolist()):
        if h < 2 * config.min_height or w < 3:
            continue
        fg = _strokes(gray, x, y, w, h) > 0
        bands = row_bands(_profile(fg))
        if len(bands) < 2:
            continue
        for r0, r1 in bands:
            cols = np.flatnonzero(fg[r0:r1].any(axis=0))
            if r1 - r0 < config.min_height or len(cols) == 0:
                continue
            bx0, bx1 = x + int(cols[0]), x + int(cols[-1]) + 1
            if bx1 - bx0 < config.min_width or bx1 - bx0 <= config.min_aspect * (r1 - r0):
                continue
            boxes.append((bx0, y + r0, bx1, y + r1))
            parent.append(i)
    if not boxes:
        return c
    b = np.array(boxes, np.float64)
    parent = np.array(parent)
    lev = c.level[parent]
    sx = np.array([c.levels[k].scale_x for k in lev])
    sy = np.array([c.levels[k].scale_y for k in lev])
    st = np.zeros((len(b), 5), np.int32)
    st[:, 0], st[:, 1] = np.floor(b[:, 0] * sx), np.floor(b[:, 1] * sy)
    st[:, 2] = np.maximum(1, np.round((b[:, 2] - b[:, 0]) * sx))
    st[:, 3] = np.maximum(1, np.round((b[:, 3] - b[:, 1]) * sy))
    pst = c.stats[parent].astype(np.float64)
    st[:, 4] = np.maximum(1, np.round(pst[:, 4] / (pst[:, 2] * pst[:, 3]) * st[:, 2] * st[:, 3]))
    r = C.pixel_rects(b, W, H)
    mom = ops.dwt_moments(gray, r, magnitudes=True)
    heights = np.array([H >> round(-np.log2(c.levels[k].scale_y)) for k in lev])  # (levels halve exactly)
    f = np.empty((len(b), c.features.shape[1]))
    f[:, :9] = mom[:, :9]
    F.extra_features(mom, st, heights, out=f[:, 9:21])
    f[:, 21:-1] = stroke_features(gray, r)[:, SEL[name]]
    f[:, -1] = 1.0
    return C.Candidates(np.concatenate([c.boxes, b]), np.concatenate([c.features, f]),
                        np.concatenate([c.level, lev]), np.concatenate([c.stats, st]), c.levels)


SEL = {}  # feature-set name -> the feature indices it adds
SPLIT = set()  # feature-set names whose candidates get the row-band children


def install(subset: str, at_level: bool = False, split: bool = False):
    """Patch textloc so that ``Config(features=name)`` adds the features of ``subset`` (``at_level``:
    computed on each candidate's pyramid level instead of the input image); returns ``(name, the
    unpatched extract_candidates)``."""
    sel = [int(c, 36) for c in subset]  # (9, a = 10, b = 11)
    name = "stroke" + subset + ("L" if at_level else "") + ("S" if split else "")
    SEL[name] = sel
    if split:
        SPLIT.add(name)
    CF._FEATURES = CF._FEATURES + (name,)
    # (a split variant gets a constant column too: models name their feature set by the column count)
    F.FEATURE_SETS[name] = F.FEATURE_SETS["extended"] + tuple(NAMES[i] for i in sel) + (("const",) if split else ())
    orig = C.extract_candidates

    def extract(gray, config, ops, *, keep_masks=True):
        if config.features != name:
            return orig(gray, config, ops, keep_masks=keep_masks)
        c = orig(gray, dataclasses.replace(config, features="extended"), ops, keep_masks=keep_masks)
        if len(c) == 0:
            return C.Candidates(c.boxes, np.zeros((0, len(F.FEATURE_SETS[name]))), c.level, c.stats, c.levels)
        if at_level:  # each box on its own pyramid level's image (smaller crops, strokes at the searched scale)
            extra = np.zeros((len(c), len(NAMES)))
            cache = {1.0: (gray, 1.0, 1.0)}
            for li in np.unique(c.level).tolist():
                rows = np.flatnonzero(c.level == li)
                img = C.level_image(gray, config.scales[li] if li < len(config.scales) else 1.0, cache)[0]
                extra[rows] = stroke_features(img, c.stats[rows, :4])
            extra = extra[:, sel]
        else:
            extra = stroke_features(gray, C.pixel_rects(c.boxes, gray.shape[1], gray.shape[0]))[:, sel]
        if name in SPLIT:
            extra = np.c_[extra, np.ones(len(extra))]
        c = C.Candidates(c.boxes, np.concatenate([c.features, extra], axis=1), c.level, c.stats, c.levels)
        return split_children(gray, c, config, ops, name) if name in SPLIT else c

    C.extract_candidates = T.extract_candidates = L.extract_candidates = extract
    return name, orig


def time_features(name: str, orig) -> int:
    """Median ms per image of the added features (timing only: the test split's images, no scores)."""
    import statistics
    import time

    from pipeline import DEFAULT_DATA, load_images

    ops = get_ops("taichi")
    cfg = Config(features=name)
    base = dataclasses.replace(cfg, features="extended")
    ts, ns = [], []
    for img in load_images(DEFAULT_DATA, 640)[0]:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        t0 = time.perf_counter()
        n = len(orig(gray, base, ops, keep_masks=False))
        t1 = time.perf_counter()
        C.extract_candidates(gray, cfg, ops, keep_masks=False)
        t2 = time.perf_counter()
        ts.append(((t2 - t1) - (t1 - t0)) * 1e3)
        ns.append(n)
    print(f"{name}: +{statistics.median(ts):.3f} ms per image (median over {len(ts)} images, "
          f"{statistics.median(ns):.0f} candidates per image)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--subset", default="0156", help="feature indices (module docstring), e.g. 0156")
    ap.add_argument("--folds", action="store_true", help="5-fold check (bench/folds.py) instead of the validation split")
    ap.add_argument("--at-level", action="store_true", help="on each candidate's pyramid level, not the input image")
    ap.add_argument("--split", action="store_true",
                    help="add the row bands of candidates with two or more as candidates (split_children)")
    ap.add_argument("--time", action="store_true", help="only time the nine features on MSRA-TD500 test candidates")
    ap.add_argument("--batched", action="store_true",
                    help="stroke_features_batched (features 0, 1, 5, 6 only) instead of the per-box version")
    args = ap.parse_args(argv)
    if args.batched:
        global stroke_features
        if set(args.subset) - set("0156"):
            ap.error(f"--batched computes features 0, 1, 5 and 6 only, got --subset {args.subset}")
        stroke_features = stroke_features_batched
    name, orig = install(args.subset, args.at_level, args.split)
    if args.time:
        return time_features(name, orig)
    ops = get_ops("taichi")
    fl = {"min_extent": training.MIN_EXTENT}
    base = A.Row("fast preset (21 features)", Config(features="extended"), "", fl)  # what the variants build on
    row = A.Row(f"+ stroke features {args.subset}" + (", row-band children" if args.split else ""),
                Config(features=name), base.name, fl)
    if args.folds:
        import folds as FO

        items, fold, source = FO.load_all()
        rb = FO.run_row(base, items, fold, source, ops)
        print(FO.fmt(rb))
        print(FO.fmt(FO.run_row(row, items, fold, source, ops), rb))
    else:
        sets = A.load_data()
        for r in (base, row):
            res = A.run_row(r, sets, ops)
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()
                              if k in ("name", "deteval_f", "iou_f", "msra_deteval_f", "msra_iou_f", "au_deteval_f",
                                       "au_iou_f", "det_per_image", "cv_f1")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
