"""Why candidates miss ground truth: every uncovered ground-truth box of the validation split, by cause.

Usage::

    nice .venv/bin/python -m bench.studies.candidate_misses [--config-json '{"split_close": [1, 9]}']
        [--out bench/out/candidate_misses.md] [--list]

The validation images (``textloc.training.validation_split`` of MSRA-TD500 ``train``, 60 images,
and AU-MSTR latin ``train``, 25; MSRA-TD500 ``test`` is never read), grey at longest side 640 as
``bench/studies/_common.load_grays`` makes them, with ``Config()`` (or the given overrides).
No SVM is involved.

**Covered.**  A box ``G`` (MSRA-TD500: a text line; AU-MSTR: a word) is *covered* by a box ``C``
when DetEval would match them one to one: area recall ``|G ∩ C| / |G| >= 0.8`` and area
precision ``|G ∩ C| / |C| >= 0.4`` (axis-aligned boxes, 640-px pixels).  Every component box
``C`` is first padded as ``detect`` pads a region (``Config.box_pad``: 0.25 of its height at both
ends, 0.05 above and below): a component hugs the strokes, an annotator's box has a margin.  For AU-MSTR a word also
counts as covered when a box covers its *line* the same way: the words are grouped into lines by
``textloc.boxes.group_lines`` (gap 1.0 x height; the output stage cuts a line into its words, so a
candidate of the whole line is what a word needs).  Every test below that names ``G`` is, for
AU-MSTR, passed when it passes for the word or for its line.

**Components.**  The candidate stage is recomputed here with the plain references of
``tikernels.reference``, pass by pass as ``textloc.candidates.extract_candidates`` runs it
(levels, packing, closings, one threshold ``t = floor(0.8 Otsu(D))`` per pass): for every level
its closed difference image ``cD`` (the closing of D), its mask ``cD > t`` and its raw
components (every labelled component, before any rule).  The candidates are the raw components
that pass ``textloc.candidates.region_rules``; the script checks that they equal
``extract_candidates``'s on every image.  Component boxes are mapped to 640-px pixels.

**Causes**, the first that applies, in this order:

1. ``too small``: ``G``'s oriented height (the short side of its quadrilateral) is below
   ``min_height`` or its length below ``min_width`` at 640 px: at scale 1 the size rule drops
   any component of it alone, and the coarser levels shrink it further.
2. ``size rule`` / ``eq. 8`` / ``eq. 9``: a raw component covers ``G`` but fails the region
   rules: the size rule (``min_height``, ``min_width``, ``max_height_fraction``), else W/H >
   ``min_aspect`` (eq. 8), else density > ``min_density`` (eq. 9) (of the covering components,
   the one with the highest IoU with ``G``).
3. ``merged with ...``: a raw component holds >= 0.8 of ``G`` but is too large to cover it
   (precision < 0.4): the closing joined it to more.  Of those components the smallest is taken;
   when it also holds >= 0.8 of another ground-truth box (for AU-MSTR: one outside ``G``'s line),
   *a line above or below* if one such box overlaps ``G`` vertically by less than half the smaller
   height, else *text beside it*; when it holds no other box, *clutter*.
4. ``broken into pieces`` (flat) / ``rotated`` (tilted): the raw components of one level that lie
   mostly inside ``G`` (precision >= 0.4 each) together cover >= 0.8 of it (the union of their
   boxes), but no closing joined them.  *Rotated* when ``G``'s long side is tilted more than 10
   degrees from the horizontal (``docs/studies/orientation.md``'s flat / tilted boundary): the
   horizontal S(1,5) / 3x15 / 5x15 elements did not join its characters; else *broken*.
5. ``low contrast``: the mask ``cD > t`` fills less than half of ``G``'s quadrilateral at every
   level (pixels of the quadrilateral rasterised at each level): the line's difference image
   stays under the pass's Otsu fraction.  The column ``t/2`` counts those whose quadrilateral
   would be at least half filled at some level with the threshold halved (what a local threshold
   could recover).
6. ``partly covered``: the rest: some component holds part of ``G`` (its best recall is given)
   and runs outside it, or pieces cover less than 0.8.

Each cause is counted with the number of its boxes that are tilted more than 10 degrees; the
candidate recall (DetEval one-to-one test above) and candidates per image are given per source.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import sys

import cv2
import numpy as np

from bench.studies._common import OUT, emit, load_data
from textloc import Config
from textloc._ops import get_ops
from textloc.boxes import group_lines
from textloc.candidates import MIN_LEVEL_SIDE, _group_image, _pack_gap, _size_rules, extract_candidates, \
    level_image, region_rules
from tikernels import reference as ref

CAUSES = ("too small", "size rule", "eq. 8", "eq. 9", "merged with a line above or below", "merged with text beside it",
          "merged with clutter",
          "broken into pieces", "rotated", "low contrast", "partly covered")
TILT = 10.0  # degrees
RECALL, PRECISION = 0.8, 0.4
SOURCES = (("msra", "MSRA-TD500 lines"), ("au", "AU-MSTR words"))
_PAD = Config().box_pad


def no_rules(config):
    """``config`` with the region rules (eqs. 8-9 and the size rule) off: every component is a candidate."""
    return dataclasses.replace(config, min_aspect=0.0, min_density=0.0, min_height=1, min_width=1,
                               max_height_fraction=1.0, oriented_rules=False)


@dataclasses.dataclass
class LevelMap:
    """One level of the candidate stage: scale factors, threshold, closed D, mask and raw components."""

    sx: float
    sy: float
    t: int
    cd: np.ndarray  # closed D of the level (uint8, level pixels)
    stats: np.ndarray  # x, y, w, h, area of its raw components (level pixels)
    height: int  # the level image's height (for max_height_fraction)


def level_maps(gray, config, extra=()) -> "list[LevelMap]":
    """The candidate stage of ``extract_candidates`` by the references, level by level (see module doc).

    ``extra``: more passes ``(which, close)`` of a variant, ``which`` "fine" (scale 1) or "coarse" (the
    packed coarser levels), each closing D with ``close`` and thresholded as its level's main pass."""
    cache = {1.0: (gray, 1.0, 1.0)}
    made = [level_image(gray, s, cache) for s in config.scales]
    usable = [i for i, (g, _, _) in enumerate(made) if i == 0 or min(g.shape) >= MIN_LEVEL_SIDE]
    groups = [[i] for i in usable]
    if config.pack_levels and len(usable) > 2:
        groups = [usable[:1], usable[1:]]
    first = config.close_size if config.first_close_size is None else config.first_close_size
    passes = [(group, first if gi == 0 else config.close_size) for gi, group in enumerate(groups)]
    if config.split_close is not None:
        passes.append(([0], config.split_close))
    splits = [e for e in extra if e[0] == "rowsplit"]
    for e in extra:
        if e[0] in ("fine", "coarse"):
            passes.append((usable[:1] if e[0] == "fine" else usable[1:], tuple(e[1])))
    out = []
    for group, close in passes:
        img, offsets = _group_image([made[i][0] for i in group], _pack_gap(config))
        if config.smooth == "box":
            s = ref.box_filter(img, config.smooth_size)
        elif config.smooth == "morph":
            s = ref.closing(ref.opening(img, config.smooth_size), config.smooth_size)
        else:
            s = img
        d = ref.absdiff(ref.opening(s, config.se_size), ref.closing(s, config.se_size))
        t = ref.candidate_threshold(d, mode=config.threshold_mode, factor=config.threshold_factor,
                                    value=config.threshold_value)
        cd = ref.closing(d, close)
        st = ref.label(cd > t, connectivity=config.connectivity)[0]
        for li, ox in zip(group, offsets):
            g, sx, sy = made[li]
            hs, ws = g.shape
            inside = (st[:, 0] >= ox) & (st[:, 0] + st[:, 2] <= ox + ws) & (st[:, 1] + st[:, 3] <= hs)
            sl = st[inside].copy()
            sl[:, 0] -= ox
            out.append(LevelMap(sx, sy, int(t), np.ascontiguousarray(cd[:hs, ox : ox + ws]), sl, hs))
    for _, frac in splits:
        for lm in list(out):
            st = row_split(lm.cd > lm.t, lm.stats, config, frac)
            if len(st):
                out.append(LevelMap(lm.sx, lm.sy, lm.t, lm.cd, st, lm.height))
    return out


def row_split(mask, stats, config, frac):
    """Pieces of the components ``stats`` of ``mask`` cut at the rows of their box where the mask fills
    less than ``frac`` of the fullest row: each run of rows at least ``min_height`` tall, its columns the
    extent of its mask pixels (prototype)."""
    out = []
    for x, y, w, h, _ in stats.tolist():
        if h < 2 * config.min_height:
            continue
        crop = mask[y : y + h, x : x + w]
        occ = crop.sum(1)
        keep = occ >= frac * occ.max()
        if keep.all():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, keep.astype(np.int8), 0]))
        runs = list(zip(edges[::2], edges[1::2]))
        if len(runs) < 2:
            runs = runs  # (one run, shorter than the box: trimmed rows)
        for a, b in runs:
            if b - a < config.min_height:
                continue
            cols = np.flatnonzero(crop[a:b].any(0))
            out.append((x + cols[0], y + a, cols[-1] - cols[0] + 1, b - a, int(crop[a:b].sum())))
    return np.array(out, np.int32).reshape(-1, 5)


def _boxes(lm, pad=_PAD):
    """A level's component boxes ``x, y, w, h`` in 640-px pixels, padded as ``detect`` pads its regions
    (``Config.box_pad``: ``pad[0]`` times the height at both ends, ``pad[1]`` above and below; clipped to
    the image)."""
    b = lm.stats[:, :4].astype(np.float64) / np.array([lm.sx, lm.sy, lm.sx, lm.sy])
    if pad[0] or pad[1]:
        W, H = lm.cd.shape[1] / lm.sx, lm.cd.shape[0] / lm.sy
        x0 = np.maximum(b[:, 0] - pad[0] * b[:, 3], 0)
        x1 = np.minimum(b[:, 0] + b[:, 2] + pad[0] * b[:, 3], W)
        y0 = np.maximum(b[:, 1] - pad[1] * b[:, 3], 0)
        y1 = np.minimum(b[:, 1] + b[:, 3] + pad[1] * b[:, 3], H)
        b = np.c_[x0, y0, x1 - x0, y1 - y0]
    return b


def _rp(g, b):
    """Area recall and precision of each box ``b`` (x, y, w, h) against the box ``g``."""
    if len(b) == 0:
        return np.zeros(0), np.zeros(0)
    iw = np.clip(np.minimum(b[:, 0] + b[:, 2], g[0] + g[2]) - np.maximum(b[:, 0], g[0]), 0, None)
    ih = np.clip(np.minimum(b[:, 1] + b[:, 3], g[1] + g[3]) - np.maximum(b[:, 1], g[1]), 0, None)
    inter = iw * ih
    return inter / max(g[2] * g[3], 1e-9), inter / np.maximum(b[:, 2] * b[:, 3], 1e-9)


def _union_cover(g, b):
    """Share of the box ``g`` covered by the union of the boxes ``b`` (exact, coordinate compression)."""
    from textloc.evaluate import _union_cover as uc

    return uc(np.asarray(g, np.float64), np.asarray(b, np.float64)) / max(g[2] * g[3], 1e-9) if len(b) else 0.0


def _quad_geometry(q):
    """``(height, length, tilt in degrees)`` of a quadrilateral (4 corners, clockwise from top-left)."""
    e = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)
    along, across = (e[0] + e[2]) / 2, (e[1] + e[3]) / 2
    v = q[1] - q[0] if along >= across else q[2] - q[1]
    tilt = abs(math.degrees(math.atan2(v[1], v[0])))
    tilt = min(tilt, 180 - tilt)
    return min(along, across), max(along, across), tilt


def _fill(q, lm, thresholds):
    """Share of the quadrilateral ``q`` (640-px) rasterised at level ``lm`` where ``cD > t``, per ``t``."""
    h, w = lm.cd.shape
    pts = np.round(q * (lm.sx, lm.sy)).astype(np.int32)
    x0, y0 = np.clip(pts.min(0), 0, [w - 1, h - 1])
    x1, y1 = np.clip(pts.max(0) + 1, 1, [w, h])
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillPoly(canvas, [pts - (x0, y0)], 1)
    m = canvas.astype(bool)
    if not m.any():
        return [0.0] * len(thresholds)
    v = lm.cd[y0:y1, x0:x1][m]
    return [float(np.mean(v > t)) for t in thresholds]


def classify(k, gt, quads, line_of, maps, cand, config):
    """The cause (one of ``CAUSES``) of the uncovered box ``k``, and details (best recall, t/2 fill)."""
    g_self = gt[k]
    targets = [g_self] if line_of is None else [g_self, line_of[k]]
    height, length, tilt = _quad_geometry(quads[k])
    det = {"tilt": tilt, "height": height}
    if height < config.min_height or length < config.min_width:
        return "too small", det
    # 2. a raw component covers it but the rules reject it
    best = None
    for lm in maps:
        b = _boxes(lm)
        for g in targets:
            r, p = _rp(g, b)
            ok = np.flatnonzero((r >= RECALL) & (p >= PRECISION))
            for i in ok.tolist():
                iou = (r[i] * g[2] * g[3]) / (g[2] * g[3] + b[i, 2] * b[i, 3] - r[i] * g[2] * g[3])
                if best is None or iou > best[0]:
                    best = (iou, lm, i)
    if best is not None:
        _, lm, i = best
        st = lm.stats[i : i + 1]
        if not _size_rules(st[:, 2], st[:, 3], config, lm.height)[0]:
            return "size rule", det
        if not (st[0, 2] > config.min_aspect * st[0, 3]):
            return "eq. 8", det
        if not (st[0, 4] > config.min_density * st[0, 2] * st[0, 3]):
            return "eq. 9", det
        raise AssertionError("a raw component covering the box passes the rules but is no candidate")
    # 3. merged: a component holds >= 0.8 of it but is too large
    merged = None
    for lm in maps:
        b = _boxes(lm)
        r, p = _rp(g_self, b)
        for i in np.flatnonzero(r >= RECALL).tolist():
            if merged is None or b[i, 2] * b[i, 3] < merged[2] * merged[3]:
                merged = b[i]
                det["level"], det["component"] = maps.index(lm), [round(v, 1) for v in b[i].tolist()]
    if merged is not None:
        mine = set() if line_of is None else {j for j in range(len(gt)) if np.array_equal(line_of[j], line_of[k])}
        others = [j for j in range(len(gt)) if j != k and j not in mine]
        frac = _rp(merged, gt[others])[1] if others else np.zeros(0)  # (the share of each other box inside it)
        held = gt[np.asarray(others, np.int64)[frac >= RECALL]] if others else np.zeros((0, 4))
        if len(held) == 0:
            return "merged with clutter", det
        ov = np.minimum(held[:, 1] + held[:, 3], g_self[1] + g_self[3]) - np.maximum(held[:, 1], g_self[1])
        beside = ov >= 0.5 * np.minimum(held[:, 3], g_self[3])
        return ("merged with a line above or below" if (~beside).any() else "merged with text beside it"), det
    # 4. pieces of one level cover it
    for lm in maps:
        b = _boxes(lm)
        for g in targets:
            r, p = _rp(g, b)
            pieces = b[(p >= PRECISION) & (r > 0)]
            if len(pieces) >= 2 and _union_cover(g, pieces) >= RECALL:
                return ("rotated" if tilt > TILT else "broken into pieces"), det
    # 5. low contrast: the mask fills less than half of its quadrilateral at every level
    fills = [_fill(quads[k], lm, (lm.t, lm.t // 2)) for lm in maps]
    det["t/2"] = max(f[1] for f in fills) >= 0.5
    if max(f[0] for f in fills) < 0.5:
        return "low contrast", det
    det["best recall"] = max(float(_rp(g_self, _boxes(lm))[0].max(initial=0.0)) for lm in maps)
    return "partly covered", det


def study(name, items, config, ops):
    """Counts per cause of one source's validation items; also checks the recomputed candidates."""
    count, tilted, half = collections.Counter(), collections.Counter(), 0
    n_box = n_cov = n_cand = 0
    listing = []
    by_tilt = {c: [0, 0] for c in ("flat", "tilted", "vertical")}  # boxes, covered
    for s, (gray, scale) in items:
        maps = level_maps(gray, config)
        raw_cand = np.concatenate([_boxes(lm, (0, 0))[region_rules(lm.stats, config, lm.height)] for lm in maps])
        cand = _cands(maps, config)
        real = extract_candidates(gray, config, ops, keep_masks=False).boxes
        real = np.c_[real[:, :2], real[:, 2:] - real[:, :2]]
        if sorted(map(tuple, np.round(raw_cand, 6).tolist())) != sorted(map(tuple, np.round(real, 6).tolist())):
            raise AssertionError(f"{s.name}: the recomputed candidates differ from extract_candidates'")
        n_cand += len(cand)
        care = ~s.dont_care
        gt = s.boxes[care] * scale
        quads = s.quads[care] * scale
        if len(gt) == 0:
            continue
        line_of = _lines_of(s, gt)
        for k in range(len(gt)):
            n_box += 1
            tilt = _quad_geometry(quads[k])[2]
            cls = "flat" if tilt <= TILT else "tilted" if tilt <= 60 else "vertical"
            by_tilt[cls][0] += 1
            targets = [gt[k]] if line_of is None else [gt[k], line_of[k]]
            if any(((r >= RECALL) & (p >= PRECISION)).any() for r, p in (_rp(g, cand) for g in targets)):
                n_cov += 1
                by_tilt[cls][1] += 1
                continue
            cause, det = classify(k, gt, quads, line_of, maps, cand, config)
            count[cause] += 1
            tilted[cause] += det["tilt"] > TILT
            half += cause == "low contrast" and det.get("t/2", False)
            listing.append((s.name, k, cause, det))
    return {"name": name, "images": len(items), "boxes": n_box, "covered": n_cov, "count": count,
            "tilted": tilted, "half": half, "by_tilt": by_tilt, "cand_per_image": n_cand / len(items), "listing": listing}


#: Variants whose candidates, added to the default's, may recover the misses: (name, Config overrides,
#: extra passes of :func:`level_maps`).
VARIANTS = (
    ("split closing 1x9 at scale 1", {"split_close": (1, 9)}, ()),
    ("split closing 1x15 at scale 1", {"split_close": (1, 15)}, ()),
    ("split closing 1x15 at 1/2, 1/4", {}, (("coarse", (1, 15)),)),
    ("split closing 3x15 at 1/2, 1/4", {}, (("coarse", (3, 15)),)),
    ("split closing 1x15 at every level", {}, (("fine", (1, 15)), ("coarse", (1, 15)))),
    ("T = 0.5 Otsu(D)", {"threshold_factor": 0.5}, ()),
    ("W/H > 1.0", {"min_aspect": 1.0}, ()),
    ("scale 1/8 added", {"scales": (1.0, 0.5, 0.25, 0.125)}, ()),
    ("row split 0.1", {}, (("rowsplit", 0.1),)),
    ("row split 0.2", {}, (("rowsplit", 0.2),)),
    ("row split 0.35", {}, (("rowsplit", 0.35),)),
    ("rotated passes at +-20 degrees", {}, (("rotate", (20.0, -20.0)),)),
    ("rotated passes at +-15, +-30 degrees", {}, (("rotate", (15.0, -15.0, 30.0, -30.0)),)),
    ("D-stroke lines: unclosed D > t components at scale 1 grouped", {}, (("dlines", (("fine", (1, 1)),)),)),
    ("D-stroke lines: 1x3-closed D > t at scale 1 grouped", {}, (("dlines", (("fine", (1, 3)),)),)),
    ("D-stroke lines: unclosed D > t at 1/2, 1/4 grouped", {}, (("dlines", (("coarse", (1, 1)),)),)),
    ("MSER lines (>= 2 regions)", {}, (("mser", 2),)),
    ("MSER lines (>= 3 regions)", {}, (("mser", 3),)),
    ("MSER lines at 1/2 (>= 2 regions)", {}, (("mser", 2, 0.5),)),
    ("MSER lines, delta 10", {}, (("mser", 2, 1.0, 10),)),
    ("MSER lines at 1/2, delta 10", {}, (("mser", 2, 0.5, 10),)),
)


def recovered(name, items, config, misses):
    """Per variant: the default's misses (``misses``: (image, box) -> cause) that its candidates, added to
    the default's, cover; and the candidates it adds per image."""
    out = {v: collections.Counter() for v, _, _ in VARIANTS}
    added = collections.Counter()
    for s, (gray, scale) in items:
        keys = [k for (n, k) in misses if n == s.name]
        base = {tuple(b) for b in np.round(_cands(level_maps(gray, config), config), 6).tolist()}
        care = ~s.dont_care
        gt = s.boxes[care] * scale
        line_of = _lines_of(s, gt)
        for v, over, extra in VARIANTS:
            cfg = dataclasses.replace(config, **over)
            cand = _cands(level_maps(gray, cfg, extra), cfg)
            more = [b for e in extra if e[0] in ("rotate", "mser", "dlines") for b in [_special(gray, cfg, e)]]
            cand = np.concatenate([cand] + more)
            added[v] += sum(tuple(b) not in base for b in np.round(cand, 6).tolist())
            for k in keys:
                targets = [gt[k]] if line_of is None else [gt[k], line_of[k]]
                if any(((r >= RECALL) & (p >= PRECISION)).any() for r, p in (_rp(g, cand) for g in targets)):
                    out[v][misses[(s.name, k)]] += 1
    return out, {v: added[v] / len(items) for v in added}


def _pad_xyxy(b, pad):
    h = b[:, 3] - b[:, 1]
    return np.c_[b[:, 0] - pad[0] * h, b[:, 1] - pad[1] * h, b[:, 2] + pad[0] * h, b[:, 3] + pad[1] * h]


def _special(gray, config, spec):
    """Prototype candidate boxes (x, y, w, h, padded as ``detect`` pads) of a variant that is not a pass of
    the candidate stage: ``("rotate", angles)``, the default's candidates of the image rotated by each angle
    (degrees), mapped back (their rotated boxes' bounding boxes); ``("mser", min_members)``, MSER regions of
    both polarities grouped into lines by ``textloc.boxes.group_lines``."""
    H, W = gray.shape
    out = []
    if spec[0] == "rotate":
        for a in spec[1]:
            M = cv2.getRotationMatrix2D((W / 2, H / 2), a, 1.0)
            c, s_ = abs(M[0, 0]), abs(M[0, 1])
            nw, nh = int(math.ceil(W * c + H * s_)), int(math.ceil(W * s_ + H * c))
            M[0, 2] += nw / 2 - W / 2
            M[1, 2] += nh / 2 - H / 2
            rot = cv2.warpAffine(gray, M, (nw, nh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            Mi = cv2.invertAffineTransform(M)
            for lm in level_maps(rot, config):
                b = _boxes(lm, (0, 0))[region_rules(lm.stats, config, lm.height)]
                if not len(b):
                    continue
                xy = _pad_xyxy(np.c_[b[:, :2], b[:, :2] + b[:, 2:]], config.box_pad)
                corners = np.stack([xy[:, [0, 1]], xy[:, [2, 1]], xy[:, [2, 3]], xy[:, [0, 3]]], 1)
                back = corners @ Mi[:, :2].T + Mi[:, 2]
                lo = np.clip(back.min(1), 0, [W, H])
                hi = np.clip(back.max(1), 0, [W, H])
                out.append(np.c_[lo, hi - lo])
    elif spec[0] == "dlines":
        for lm in level_maps(gray, config, tuple(spec[1]))[-len(spec[1]) * (2 if spec[1][0][0] == "coarse" else 1):]:
            st = lm.stats
            ok = (st[:, 3] >= 4) & (st[:, 2] <= 3 * st[:, 3]) & (st[:, 3] <= 0.5 * lm.height)
            bb = _boxes(lm, (0, 0))[ok]
            out.append(_group(bb, 2, config, W, H))
    elif spec[0] == "mser":
        f = spec[2] if len(spec) > 2 else 1.0
        g = gray if f == 1.0 else level_image(gray, f, {1.0: (gray, 1.0, 1.0)})[0]
        mser = cv2.MSER_create(spec[3] if len(spec) > 3 else 5, max(4, int(20 * f * f)), int(0.1 * g.size))
        _, bb = mser.detectRegions(g)
        bb = np.asarray(bb, np.float64).reshape(-1, 4) / f
        ok = (bb[:, 3] >= 5) & (bb[:, 2] <= 3 * bb[:, 3]) & (bb[:, 2] >= 0.1 * bb[:, 3]) & (bb[:, 3] <= 0.5 * H)
        bb = bb[ok]
        out.append(_group(bb, spec[1], config, W, H))
    return np.concatenate(out) if out else np.zeros((0, 4))


def _group(bb, min_members, config, W, H):
    """Character boxes ``bb`` (x, y, w, h) grouped into lines of >= ``min_members`` by ``group_lines``
    (gap 1.0 x height, heights within 1.5x), W/H > ``min_aspect``, padded as ``detect`` pads."""
    if len(bb) < min_members:
        return np.zeros((0, 4))
    xyxy = np.c_[bb[:, :2], bb[:, :2] + bb[:, 2:]]
    lines = [np.r_[xyxy[grp, :2].min(0), xyxy[grp, 2:].max(0)]
             for grp in group_lines(xyxy, gap=1.0, max_height_ratio=1.5) if len(grp) >= min_members]
    if not lines:
        return np.zeros((0, 4))
    L = np.array(lines)
    L = L[(L[:, 2] - L[:, 0]) > config.min_aspect * (L[:, 3] - L[:, 1])]
    L = _pad_xyxy(L, config.box_pad)
    L[:, :2] = np.maximum(L[:, :2], 0)
    L[:, 2:] = np.minimum(L[:, 2:], [W, H])
    return np.c_[L[:, :2], L[:, 2:] - L[:, :2]]


def _cands(maps, config):
    """The candidate boxes (x, y, w, h, 640-px) of ``maps``: the components that pass the region rules."""
    return np.concatenate([_boxes(lm)[region_rules(lm.stats, config, lm.height)] for lm in maps])


def _lines_of(s, gt):
    """For AU-MSTR, each word's line box (``group_lines`` of the words), else None."""
    if s.format != "au-mstr" or len(gt) == 0:
        return None
    xyxy = np.c_[gt[:, :2], gt[:, :2] + gt[:, 2:]]
    line_of = np.empty_like(gt)
    for grp in group_lines(xyxy, gap=1.0):
        lo, hi = xyxy[grp, :2].min(0), xyxy[grp, 2:].max(0)
        line_of[grp] = np.r_[lo, hi - lo]
    return line_of


def table(results):
    head = "| cause | " + " | ".join(f"{r['name']} (tilted > {TILT:g} deg)" for r in results) + " |"
    lines = [head, "|---|" + "---|" * len(results)]
    lines.append("| ground-truth boxes | " + " | ".join(str(r["boxes"]) for r in results) + " |")
    lines.append("| covered by a candidate | " + " | ".join(
        f"{r['covered']} ({r['covered'] / r['boxes']:.3f})" for r in results) + " |")
    for c, what in (("flat", "<= 10 deg"), ("tilted", "10-60 deg"), ("vertical", "> 60 deg")):
        lines.append(f"| covered, {c} lines ({what}) | " + " | ".join(
            f"{r['by_tilt'][c][1]} of {r['by_tilt'][c][0]}" for r in results) + " |")
    lines.append("| not covered | " + " | ".join(str(r["boxes"] - r["covered"]) for r in results) + " |")
    for c in CAUSES:
        lines.append(f"| {c} | " + " | ".join(f"{r['count'][c]} ({r['tilted'][c]})" for r in results) + " |")
    lines.append("| low contrast, half filled at t/2 | " + " | ".join(str(r["half"]) for r in results) + " |")
    lines.append("| candidates per image | " + " | ".join(f"{r['cand_per_image']:.1f}" for r in results) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config-json", default="{}", help="Config overrides as JSON (lists for tuples)")
    ap.add_argument("--out", default=str(OUT / "candidate_misses.md"))
    ap.add_argument("--list", action="store_true", help="also list every missed box with its cause")
    ap.add_argument("--variants", action="store_true", help="also count the misses each of VARIANTS recovers")
    args = ap.parse_args(argv)
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(args.config_json).items()}
    config = dataclasses.replace(Config(), **over)
    if config.oriented_rules:
        raise SystemExit("oriented_rules is not modelled by this study")
    ops = get_ops("taichi")
    sets = load_data()
    results = [study(label, sets[key][1], config, ops) for key, label in SOURCES]
    lines = [f"`python -m bench.studies.candidate_misses --config-json '{args.config_json}'` (validation split, "
             "longest side 640; count of boxes, in brackets those tilted > 10 degrees)", ""] + table(results)
    if args.variants:
        groups = {"merged": [c for c in CAUSES if c.startswith("merged")], "low contrast": ["low contrast"],
                  "pieces": ["broken into pieces", "rotated"], "rules": ["size rule", "eq. 8", "eq. 9"]}
        head = "| variant (its candidates added to the default's) |"
        for r in results:
            head += f" {r['name']}: misses covered (merged, low contrast, pieces, rules) | added / image |"
        lines += ["", head, "|---|" + "---|---|" * len(results)]
        rec = []
        for r, (key, _) in zip(results, SOURCES):
            misses = {(n, k): c for n, k, c, _ in r["listing"]}
            rec.append(recovered(r["name"], sets[key][1], config, misses))
        for v, _, _ in VARIANTS:
            row = f"| {v} |"
            for r, (cnt, added) in zip(results, rec):
                c = cnt[v]
                parts = ", ".join(str(sum(c[x] for x in groups[g])) for g in groups)
                row += f" {sum(c.values())} of {r['boxes'] - r['covered']} ({parts}) | {added[v]:.1f} |"
            lines.append(row)
    if args.list:
        lines += ["", "| image | box | cause | details |", "|---|---|---|---|"]
        lines += [f"| {n} | {k} | {c} | {json.dumps({a: round(v, 2) if isinstance(v, float) else v for a, v in d.items()})} |"
                  for r in results for n, k, c, d in r["listing"]]
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
