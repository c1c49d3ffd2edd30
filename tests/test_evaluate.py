"""Evaluation protocols: hand-worked cases, brute-force cross-checks, JSON Lines, PR curves."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from textloc.datasets import Sample
from textloc.evaluate import (EvalConfig, ImageDetections, deteval, duplicate_mask, evaluate,
                              iou_matrix, level_for, load_detections_jsonl, match_iou, nesting_mask, pr_curve,
                              save_detections_jsonl)


def _strict_json(obj):
    """json.dumps that refuses numpy scalars and other non-builtin types."""
    def refuse(o):
        raise TypeError(f"not JSON-ready: {type(o).__name__}")
    return json.dumps(obj, default=refuse)


# ============================================================================ IoU protocol
def test_perfect():
    gt = [[0, 0, 10, 10], [20, 0, 10, 10]]
    r = match_iou(gt, gt)
    assert (r.hits, r.misses, r.false_alarms) == (2, 0, 0)
    assert (r.precision, r.recall, r.f) == (1.0, 1.0, 1.0)
    d = deteval(gt, gt)
    assert [m[0] for m in d.matches] == ["one-to-one", "one-to-one"]
    assert (d.precision, d.recall) == (1.0, 1.0)


@pytest.mark.parametrize("gt, det, p, r, f", [
    ([], [], 1.0, 1.0, 1.0),                    # nothing to find, nothing found: vacuously perfect
    ([[0, 0, 5, 5]], [], 1.0, 0.0, 0.0),        # nothing found: no false alarm (P = 1), all missed
    ([], [[0, 0, 5, 5]], 0.0, 1.0, 0.0),        # nothing to find: every detection is false
])
def test_empty_conventions(gt, det, p, r, f):
    m = match_iou(gt, det)
    assert (m.precision, m.recall, m.f) == (p, r, f)
    d = deteval(gt, det)
    assert (d.precision, d.recall, d.f) == (p, r, f)


def test_empty_dataset_level():
    s = [Sample(image="a.png", boxes=np.zeros((0, 4)))]
    res = evaluate(s, [ImageDetections(image="a.png")])
    assert (res.recall, res.false_alarm_rate, res.iou.f, res.deteval.f) == (1.0, 0.0, 1.0, 1.0)
    assert res.images_per_second is None and res.ms_median is None and res.duplicate_rate == 0.0
    res = evaluate(s, [ImageDetections(image="a.png", boxes=[[0, 0, 1, 1]])])
    assert (res.recall, res.false_alarm_rate, res.iou.precision) == (1.0, 1.0, 0.0)


def test_iou_threshold_edges():
    gt = [[0, 0, 10, 10]]  # area 100
    # 10 x 5 inside: IoU = 50 / 100 = 0.5 exactly -> a hit (>=)
    assert match_iou(gt, [[0, 0, 10, 5]]).hits == 1
    # 10 x 4.99: IoU = 49.9 / 100 < 0.5 -> miss and false alarm
    r = match_iou(gt, [[0, 0, 10, 4.99]])
    assert (r.hits, r.misses, r.false_alarms) == (0, 1, 1)
    # 20 x 10 containing it: IoU = 100 / 200 = 0.5 -> hit; 20.01 wide: 100 / 200.1 -> miss
    assert match_iou(gt, [[0, 0, 20, 10]]).hits == 1
    assert match_iou(gt, [[0, 0, 20.01, 10]]).hits == 0
    assert iou_matrix(gt, [[0, 0, 10, 5]])[0, 0] == 0.5


def test_one_to_one_duplicates_are_false_alarms():
    # the same box twice: one hit, the copy is a false alarm
    r = match_iou([[0, 0, 10, 10]], [[0, 0, 10, 10], [0, 0, 10, 10]])
    assert (r.hits, r.false_alarms, r.precision, r.recall) == (1, 1, 0.5, 1.0)


def test_maximum_matching_beats_greedy():
    # gt A = [0,0,10,10], gt B = [4,0,10,10]; det 0 = [2,0,10,10] has IoU 80/120 = 0.667 with
    # both, det 1 = [0,0,10,10] has IoU 1 with A and 60/140 = 0.43 with B.
    # Greedy in det order gives det0->A (tie broken to the first), then det1 has nothing: 1 hit.
    # The maximum matching is det0->B, det1->A: 2 hits.
    r = match_iou([[0, 0, 10, 10], [4, 0, 10, 10]], [[2, 0, 10, 10], [0, 0, 10, 10]])
    assert r.hits == 2 and set(r.pairs) == {(0, 1), (1, 0)}


def test_iou_dont_care():
    gt = [[0, 0, 10, 10], [100, 0, 20, 20]]
    dc = [False, True]
    det = [[0, 0, 10, 10],      # hit
           [105, 5, 10, 10],    # 100 % inside the don't-care box -> ignored
           [115, 0, 10, 10],    # 5 x 10 = 50 % inside: not > 50 % -> false alarm
           [200, 0, 10, 10]]    # false alarm
    r = match_iou(gt, det, dont_care=dc)
    assert r.det_ignored.tolist() == [False, True, False, False]
    assert (r.n_gt, r.n_det, r.hits, r.false_alarms, r.misses) == (1, 3, 1, 2, 0)
    assert r.recall == 1.0 and r.precision == pytest.approx(1 / 3)
    # a detection matching the don't-care box itself (IoU 1) is ignored, not a hit
    r = match_iou(gt, [[100, 0, 20, 20]], dont_care=dc)
    assert (r.hits, r.n_det, r.misses) == (0, 0, 1)
    # the don't-care box inside a detection twice its size: IoU = 0.5 (would match) but only
    # 50 % of the detection is inside (not > 50 %): ignored by the IoU part of the rule
    r = match_iou([[0, 0, 10, 10]], [[0, 0, 20, 10]], dont_care=[True])
    assert r.det_ignored.tolist() == [True] and r.n_det == 0
    # DetEval ignores with its own rule, area precision > tp = 0.4: det 2 (0.5) is ignored too
    d = deteval(gt, det, dont_care=dc)
    assert d.det_ignored.tolist() == [False, True, True, False]
    # counted: det 0 (one-to-one with box 0, credit 1) and det 3 (nothing): P = 1/2, R = 1/1
    assert (d.n_gt, d.n_det, d.recall, d.precision) == (1, 2, 1.0, 0.5)


def test_duplicate_rate():
    # IoU([0,0,10,10], [1,0,10,10]) = 90 / 110 = 0.818 >= 0.8 -> duplicate
    # IoU([0,0,10,10], [2,0,10,10]) = 80 / 120 = 0.667; with [1,0,..]: 90 / 110 -> duplicate
    # [50,0,10,10] overlaps nothing
    boxes = [[0, 0, 10, 10], [1, 0, 10, 10], [2, 0, 10, 10], [50, 0, 10, 10]]
    assert duplicate_mask(boxes).tolist() == [False, True, True, False]
    assert duplicate_mask(boxes, iou_threshold=0.85).tolist() == [False, False, False, False]
    s = [Sample(image="a.png", boxes=[[0, 0, 10, 10]])]
    res = evaluate(s, [ImageDetections(image="a.png", boxes=boxes)])
    assert res.n_duplicates == 2 and res.duplicate_rate == 0.5


def test_nesting_rate_by_hand():
    # line [0,0,100,20] (area 2000); word [10,2,30,16] (480, all inside: nested); [90,0,20,20] (400, half
    # inside: not); [0,0,100,20] again (same area: a duplicate, not nested); [0,0,0,0] (no area: never nested)
    boxes = [[0, 0, 100, 20], [10, 2, 30, 16], [90, 0, 20, 20], [0, 0, 100, 20], [5, 5, 0, 0]]
    assert nesting_mask(boxes).tolist() == [False, True, False, False, False]
    # [90,0,20,20] lies 10*20 / 400 = 0.5 inside the line
    assert nesting_mask(boxes, inside=0.5).tolist() == [False, True, True, False, False]
    s = [Sample(image="a.png", boxes=[[0, 0, 100, 20]])]
    res = evaluate(s, [ImageDetections(image="a.png", boxes=boxes)])
    assert res.n_nested == 2 - 1 and res.nesting_rate == 1 / 5
    assert res.to_dict()["nesting_rate"] == 0.2 and res.images[0].to_dict()["nested"] == 1


@pytest.mark.parametrize("inside", [0.8, 0.5, 1.0, 0.0, -0.1])
def test_nesting_mask_of_a_few_boxes_equals_the_array_path(monkeypatch, inside):
    import textloc.boxes as boxes_mod

    rng = np.random.default_rng(7)
    sets = [rng.integers(0, 30, (n, 4)).astype(float) for n in range(8) for _ in range(300)]
    sets += [np.round(rng.random((n, 4)) * 40, 1) for n in range(1, 8) for _ in range(300)]
    few = [nesting_mask(b, inside=inside).tolist() for b in sets]
    monkeypatch.setattr(boxes_mod, "SMALL", -1)  # every set through the arrays
    assert few == [nesting_mask(b, inside=inside).tolist() for b in sets]
    assert sum(map(any, few)) > 100  # (nested boxes do occur)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 40), st.integers(0, 40), st.integers(0, 30), st.integers(0, 30)),
                max_size=8))
def test_nesting_mask_matches_a_loop(boxes):
    want = []
    for i, (x, y, w, h) in enumerate(boxes):
        hit = False
        for j, (x2, y2, w2, h2) in enumerate(boxes):
            iw = max(0, min(x + w, x2 + w2) - max(x, x2))
            ih = max(0, min(y + h, y2 + h2) - max(y, y2))
            # (in integers: 0.8 * 30 is 24.000000000000004 in floats, and 24 of 30 is 80% inside)
            hit |= j != i and w * h > 0 and w2 * h2 > w * h and 5 * iw * ih >= 4 * w * h
        want.append(hit)
    assert nesting_mask(np.array(boxes, float).reshape(-1, 4)).tolist() == want


def test_levels():
    line = ImageDetections(image="img_1.png", boxes=[[0, 0, 50, 10], [0, 20, 30, 10]], scores=[0.9, 0.5],
                           words=[[[0, 0, 20, 10], [25, 0, 25, 10]], []])
    words = line.at_level("word")
    assert words.boxes.tolist() == [[0, 0, 20, 10], [25, 0, 25, 10], [0, 20, 30, 10]]  # a line without words: itself
    assert words.scores.tolist() == [0.9, 0.9, 0.5] and words.words is None
    assert line.at_level("line").words is None and line.at_level("line").boxes.tolist() == line.boxes.tolist()
    assert line.above(0.6).words[0].tolist() == [[0, 0, 20, 10], [25, 0, 25, 10]] and len(line.above(0.6).words) == 1
    assert level_for("msra-td500") == "line" and level_for("au-mstr") == level_for("icdar2013") == "word"
    with pytest.raises(ValueError, match="unsupported level, got 'page'"):
        line.at_level("page")
    with pytest.raises(ValueError, match=r"words must hold one list of word boxes per region \(2\), got 1"):
        ImageDetections(image="a.png", boxes=[[0, 0, 5, 5], [9, 9, 1, 1]], words=[[]])
    # scored at the ground truth's level: two word boxes -> both words hit; one line box -> the line hits
    w_gt = Sample(image="img_1.png", boxes=[[0, 0, 20, 10], [25, 0, 25, 10]], format="au-mstr")
    l_gt = Sample(image="img_1.png", boxes=[[0, 0, 60, 10]], format="msra-td500")
    one = ImageDetections(image="img_1.png", boxes=[[0, 0, 60, 10]], words=[[[0, 0, 20, 10], [25, 0, 25, 10]]])
    assert evaluate([w_gt], [one], level="auto").iou.hits == 2 == evaluate([w_gt], [one], level="word").iou.hits
    assert evaluate([w_gt], [one]).iou.hits == 0  # (the region itself: IoU 250 / 600 with the larger word)
    assert evaluate([l_gt], [one], level="auto").iou.hits == 1
    with pytest.raises(ValueError, match="unsupported level"):
        evaluate([l_gt], [one], level="lines")


def test_jsonl_words_round_trip(tmp_path):
    p = tmp_path / "det.jsonl"
    p.write_text('{"image": "img_1.png", "regions": [{"x": 0, "y": 0, "w": 50, "h": 10, "text": "EXIT NOW", '
                 '"words": [{"x": 0, "y": 0, "w": 20, "h": 10}, {"x": 25, "y": 0, "w": 25, "h": 10}]}]}\n')
    d = load_detections_jsonl(p)
    assert d[0].words[0].tolist() == [[0, 0, 20, 10], [25, 0, 25, 10]]
    save_detections_jsonl(tmp_path / "again.jsonl", d)
    again = load_detections_jsonl(tmp_path / "again.jsonl")
    assert again[0].to_dict() == d[0].to_dict() and again[0].to_dict()["regions"][0]["words"][1]["w"] == 25


# ============================================================================ DetEval
GT100 = [[0, 0, 100, 20]]  # area 2000


@pytest.mark.parametrize("rule", ["union", "sum"])
def test_split_into_two_halves(rule):
    # each half: area recall 0.5, area precision 1; union = sum = 1.0 >= 0.8, and the box
    # overlaps 2 detections -> one-to-many: recall credit 0.8, each half 0.8 -> P = 1.6 / 2
    d = deteval(GT100, [[0, 0, 50, 20], [50, 0, 50, 20]], split_rule=rule)
    assert d.matches == (("one-to-many", (0,), (0, 1)),)
    assert d.gt_credit.tolist() == [0.8] and d.det_credit.tolist() == [0.8, 0.8]
    assert (d.recall, d.precision) == (0.8, 0.8)


def test_split_overlapping_pieces_union_vs_sum():
    # pieces x 0..45 and x 30..75: recalls 0.45 + 0.45 = 0.9 >= 0.8 (sum rule matches),
    # but their union x 0..75 covers only 0.75 < 0.8 (union rule: no split).  Each piece has
    # recall 0.45 < 0.8, so no many-to-one either: union rule R = 0, P = 0 / 2.
    det = [[0, 0, 45, 20], [30, 0, 45, 20]]
    u = deteval(GT100, det)
    assert (u.recall, u.precision, u.matches) == (0.0, 0.0, ())
    s = deteval(GT100, det, split_rule="sum")
    assert (s.recall, s.precision) == (0.8, 0.8)
    # overlapping pieces that still cover enough: x 0..50 and x 40..90 -> union 0.9: both rules
    det = [[0, 0, 50, 20], [40, 0, 50, 20]]
    assert deteval(GT100, det).recall == deteval(GT100, det, split_rule="sum").recall == 0.8


def test_split_duplicated_half():
    # the same half twice: sum rule 0.5 + 0.5 = 1.0 counts as a split (R = 0.8);
    # union rule: the union is still the half, 0.5 < 0.8 -> nothing
    det = [[0, 0, 50, 20], [0, 0, 50, 20]]
    assert deteval(GT100, det, split_rule="sum").recall == 0.8
    assert deteval(GT100, det).recall == 0.0
    # the official semantics credit a duplicated full box as a split (0.8) under both rules
    det = [[0, 0, 100, 20], [0, 0, 100, 20]]
    for rule in ("union", "sum"):
        d = deteval(GT100, det, split_rule=rule)
        assert (d.recall, d.precision) == (0.8, 0.8)


def test_single_piece_through_split_step_gets_full_credit():
    # det 0 covers the box (r = 1, p = 1); det 1 touches it (r = 0.05, p = 0.1 < tp).
    # Not one-to-one (the box overlaps 2 detections), but the split step takes det 0 alone:
    # credit 1 (the script's MTYPE_OO_O when one detection), det 1 stays unmatched.
    d = deteval(GT100, [[0, 0, 100, 20], [95, 0, 50, 20]])
    assert d.matches == (("one-to-one", (0,), (0,)),)
    assert (d.recall, d.precision) == (1.0, 0.5)


def test_merge():
    # two words [0,0,40,20], [50,0,40,20] in one detection [0,0,90,20] (area 1800):
    # each word r = 1, p = 800 / 1800 = 0.444; the detection meets both thresholds with two
    # boxes -> not one-to-one; each box overlaps one detection -> no split; many-to-one:
    # summed p = 0.889 >= 0.4 and the detection overlaps 2 boxes -> credit 1 each (MTYPE_OM_M).
    gt = [[0, 0, 40, 20], [50, 0, 40, 20]]
    d = deteval(gt, [[0, 0, 90, 20]])
    assert d.matches == (("many-to-one", (0, 1), (0,)),)
    assert (d.recall, d.precision) == (1.0, 1.0)
    d = deteval(gt, [[0, 0, 90, 20]], merge_credit=0.8)
    assert (d.recall, d.precision) == (0.8, 0.8)
    # the IoU protocol: IoU = 800 / 1800 < 0.5 for both words -> no hit, one false alarm
    r = match_iou(gt, [[0, 0, 90, 20]])
    assert (r.hits, r.false_alarms, r.misses) == (0, 1, 2)


def test_centre_distance_rejection():
    # box [0,0,10,10] inside det [0,0,15,15]: r = 1, p = 100 / 225 = 0.444 -> both thresholds.
    # centres (5, 5) and (7.5, 7.5): d = 2.5 sqrt2; diagonals 10 sqrt2 + 15 sqrt2
    # -> normalised distance 2 d / (diag_G + diag_D) = 5 / 25 = 0.2.
    gt, det = [[0, 0, 10, 10]], [[0, 0, 15, 15]]
    assert deteval(gt, det).recall == 1.0
    assert deteval(gt, det, center_threshold=0.21).recall == 1.0
    d = deteval(gt, det, center_threshold=0.19)  # rejected; single overlaps: no split/merge
    assert (d.recall, d.precision, d.matches) == (0.0, 0.0, ())


def test_centre_check_inert_at_default_thresholds(rng):
    # with tr = 0.8, tp = 0.4 every pair passing both area tests has normalised centre
    # distance < diag_D / (diag_G + diag_D) < 1 (|dx| <= w_D/2 - 0.3 w_G, same for y),
    # so the script's check (threshold 1) never rejects; see test_centre_distance_rejection
    from textloc.evaluate import _DetEvalPre
    g = np.c_[rng.uniform(0, 50, (400, 2)), rng.uniform(1, 60, (400, 2))]
    d = np.c_[rng.uniform(0, 50, (400, 2)), rng.uniform(1, 60, (400, 2))]
    pre = _DetEvalPre(g, d, np.zeros(400, bool))
    ok = (pre.R >= 0.8) & (pre.P >= 0.4)
    assert ok.sum() > 100 and pre.norm_dist[ok].max() < 1


# ============================================================================ brute force
def _mask(b, size=64):
    m = np.zeros((size, size), bool)
    x, y, w, h = (int(v) for v in b)
    m[y:y + h, x:x + w] = True
    return m


def _brute_iou_protocol(gt, dc, det):
    """Pixel masks for areas, exhaustive search for the best one-to-one assignment."""
    gm, dm = [_mask(b) for b in gt], [_mask(b) for b in det]
    ignored = []
    for j in range(len(det)):
        a = dm[j].sum()
        ignored.append(any(dc[i] and a > 0 and ((gm[i] & dm[j]).sum() / a > 0.5
                                                 or (gm[i] & dm[j]).sum() / (gm[i] | dm[j]).sum() >= 0.5)
                           for i in range(len(gt))))
    ok = {}
    for i, j in itertools.product(range(len(gt)), range(len(det))):
        union = (gm[i] | dm[j]).sum()
        ok[i, j] = (not dc[i] and not ignored[j] and union > 0
                    and (gm[i] & dm[j]).sum() / union >= 0.5)
    best = 0
    for assign in itertools.product(*[[None] + list(range(len(gt)))] * len(det)):
        used = [g for g in assign if g is not None]
        if len(used) == len(set(used)) and all(ok[g, j] for j, g in enumerate(assign) if g is not None):
            best = max(best, len(used))
    n_gt = sum(not v for v in dc)
    n_det = sum(not v for v in ignored)
    p = best / n_det if n_det else 1.0
    r = best / n_gt if n_gt else 1.0
    return p, r, 0.0 if p + r == 0 else 2 * p * r / (p + r)


box = st.tuples(st.integers(0, 20), st.integers(0, 20), st.integers(0, 10), st.integers(0, 10))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(gt=st.lists(st.tuples(box, st.booleans()), max_size=4), det=st.lists(box, max_size=4),
       scores=st.lists(st.floats(0, 1), min_size=4, max_size=4))
def test_iou_protocol_matches_brute_force(gt, det, scores):
    g = [b for b, _ in gt]
    dc = [c for _, c in gt]
    r = match_iou(np.array(g, float).reshape(-1, 4), np.array(det, float).reshape(-1, 4),
                  dont_care=np.array(dc, bool), scores=scores[:len(det)])
    assert (r.precision, r.recall, r.f) == pytest.approx(_brute_iou_protocol(g, dc, det))


def _reference_deteval(gt, dc, det, rule, tr=0.8, tp=0.4):
    """Loop-by-loop DetEval in the official script's order, areas from pixel masks."""
    gm, dm = [_mask(b) for b in gt], [_mask(b) for b in det]
    n, m = len(gt), len(det)

    inter = {(i, j): (gm[i] & dm[j]).sum() for i in range(n) for j in range(m)}

    def rec(i, j):
        a = gm[i].sum()
        return inter[i, j] / a if a else 0.0

    def prec(i, j):
        a = dm[j].sum()
        return inter[i, j] / a if a else 0.0

    ign = [any(dc[i] and prec(i, j) > tp for i in range(n)) for j in range(m)]
    ok = lambda i, j: rec(i, j) >= tr and prec(i, j) >= tp  # noqa: E731
    ov_g = lambda i: sum(1 for j in range(m) if not ign[j] and rec(i, j) > 0)  # noqa: E731
    ov_d = lambda j: sum(1 for i in range(n) if not dc[i] and rec(i, j) > 0)  # noqa: E731
    gdone, ddone = [False] * n, [False] * m
    rc = pc = 0.0
    for i in range(n):
        for j in range(m):
            if gdone[i] or ddone[j] or dc[i] or ign[j] or not ok(i, j):
                continue
            if sum(ok(i, k) for k in range(m)) != 1 or sum(ok(k, j) for k in range(n)) != 1:
                continue
            if ov_g(i) != 1 or ov_d(j) != 1:
                continue
            cg = np.array(gt[i][:2]) + np.array(gt[i][2:]) / 2
            cd = np.array(det[j][:2]) + np.array(det[j][2:]) / 2
            diag = np.hypot(*gt[i][2:]) + np.hypot(*det[j][2:])
            if 2 * np.hypot(*(cg - cd)) / diag < 1:
                gdone[i] = ddone[j] = True
                rc += 1
                pc += 1
    for i in range(n):
        if dc[i] or gdone[i]:
            continue
        js = [j for j in range(m) if not ddone[j] and not ign[j] and prec(i, j) >= tp]
        if not js:
            continue
        if rule == "sum":
            cover = sum(rec(i, j) for j in js)
        else:
            u = np.zeros_like(gm[i])
            for j in js:
                u |= dm[j]
            cover = (u & gm[i]).sum() / gm[i].sum()
        if round(cover, 4) >= tr and ov_g(i) >= 2:
            gdone[i] = True
            for j in js:
                ddone[j] = True
            rc += 1.0 if len(js) == 1 else 0.8
            pc += 1.0 if len(js) == 1 else 0.8 * len(js)
    for j in range(m):
        if ign[j] or ddone[j]:
            continue
        is_ = [i for i in range(n) if not gdone[i] and not dc[i] and rec(i, j) >= tr]
        if is_ and round(sum(prec(i, j) for i in is_), 4) >= tp and ov_d(j) >= 2:
            ddone[j] = True
            for i in is_:
                gdone[i] = True
            rc += len(is_)
            pc += 1.0
    return rc, pc, sum(not v for v in dc), sum(not v for v in ign)


# words on a line, and detections made from them, so that one-to-one matches, splits,
# merges, duplicates and don't-care overlaps all happen often
word = st.tuples(st.integers(0, 3), st.integers(3, 9), st.integers(0, 2), st.integers(4, 8))


@st.composite
def deteval_case(draw):
    words, x = [], 0
    for gap, w, y, h in draw(st.lists(word, min_size=1, max_size=4)):
        words.append((x + gap, y, w, h))
        x += gap + w
    dc = draw(st.lists(st.sampled_from([False, False, False, True]), min_size=len(words), max_size=len(words)))
    dets = []
    for _ in range(draw(st.integers(1, 5))):
        kind = draw(st.sampled_from(["copy", "piece", "merge", "random"]))
        j = st.integers(-1, 1)
        if words and kind == "copy":
            x, y, w, h = draw(st.sampled_from(words))
            dets.append((max(0, x + draw(j)), max(0, y + draw(j)), max(1, w + draw(j)), max(1, h + draw(j))))
        elif words and kind == "piece":
            x, y, w, h = draw(st.sampled_from(words))
            a = draw(st.integers(0, w - 1))
            dets.append((x + a, y, draw(st.integers(1, w - a)), h))
        elif len(words) >= 2 and kind == "merge":
            i = draw(st.integers(0, len(words) - 2))
            x0, y0, _, h0 = words[i]
            x1, _, w1, _ = words[i + 1]
            dets.append((x0, y0, x1 + w1 - x0, h0 + draw(st.integers(0, 2))))
        else:
            dets.append(draw(st.tuples(st.integers(0, 20), st.integers(0, 8), st.integers(1, 12), st.integers(1, 8))))
    return words, dc, dets


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(case=deteval_case(), rule=st.sampled_from(["union", "sum"]))
def test_deteval_matches_loop_reference(case, rule):
    g, dc, det = case
    d = deteval(np.array(g, float).reshape(-1, 4), np.array(det, float).reshape(-1, 4),
                dont_care=np.array(dc, bool), split_rule=rule)
    rc, pc, n_gt, n_det = _reference_deteval(g, dc, det, rule)
    assert (d.n_gt, d.n_det) == (n_gt, n_det)
    assert d.recall_credit == pytest.approx(rc) and d.precision_credit == pytest.approx(pc)


# ============================================================================ dataset level
def _random_case(rng, n_images=6):
    samples, dets = [], []
    for k in range(n_images):
        n = int(rng.integers(0, 6))
        gt = np.c_[rng.integers(0, 200, (n, 2)), rng.integers(5, 60, (n, 2))].astype(float)
        dc = rng.random(n) < 0.2
        # detections: jittered copies, halves, and random boxes
        parts = [gt + rng.normal(0, 3, gt.shape).clip(-5, 5)]
        if n:
            h = gt[rng.integers(0, n, 2)].copy()
            h[:, 2] /= 2
            parts.append(h)
        parts.append(np.c_[rng.integers(0, 200, (3, 2)), rng.integers(5, 60, (3, 2))].astype(float))
        det = np.concatenate(parts)
        det[:, 2:] = np.abs(det[:, 2:])
        scores = np.round(rng.random(len(det)), 1)  # rounded: ties happen
        samples.append(Sample(image=f"dir/img_{k}.png", boxes=gt, dont_care=dc))
        dets.append(ImageDetections(image=f"other/img_{k}.png", boxes=det, scores=scores,
                                    ms=float(rng.uniform(10, 100))))
    return samples, dets


@pytest.mark.parametrize("rule", ["union", "sum"])
def test_pr_curve_equals_evaluate_at_each_threshold(rng, rule):
    samples, dets = _random_case(rng)
    cfg = EvalConfig(split_rule=rule)
    curve = pr_curve(samples, dets, config=cfg)
    ts = [p.threshold for p in curve.points]
    assert ts == sorted(set(np.concatenate([d.scores for d in dets]).tolist()), reverse=True)
    for p in curve.points:
        e = evaluate(samples, dets, config=cfg, score_threshold=p.threshold)
        assert p.n_det == e.n_det
        assert (p.iou_precision, p.iou_recall) == pytest.approx((e.iou.precision, e.iou.recall))
        assert (p.deteval_precision, p.deteval_recall) == pytest.approx((e.deteval.precision, e.deteval.recall))
    # explicit thresholds, including ones between and beyond the scores
    sub = pr_curve(samples, dets, config=cfg, thresholds=[2.0, 0.55, 0.0, -1])
    for p in sub.points:
        e = evaluate(samples, dets, config=cfg, score_threshold=p.threshold)
        assert (p.iou_recall, p.deteval_recall, p.n_det) == pytest.approx(
            (e.iou.recall, e.deteval.recall, e.n_det))
    assert sub.points[0].n_det == 0 and sub.points[0].iou_precision == 1.0
    assert curve.as_tuples("deteval")[0][0] == ts[0]
    _strict_json(curve.to_dict())


def test_evaluate_totals_pool_counts(rng):
    samples, dets = _random_case(rng)
    e = evaluate(samples, dets)
    assert e.n_images == 6 and len(e.images) == 6
    assert e.iou.hits == sum(r.iou.hits for r in e.images)
    assert e.iou.recall == pytest.approx(e.iou.hits / sum(s.n_care for s in samples))
    assert e.false_alarm_rate == pytest.approx(1 - e.iou.precision)
    ms = [d.ms for d in dets]
    assert e.images_per_second == pytest.approx(6 / (sum(ms) / 1000))
    assert e.ms_median == pytest.approx(np.median(ms)) and e.ms_p95 == pytest.approx(np.percentile(ms, 95))
    _strict_json(e.to_dict(images=True))


def test_evaluate_matching_by_name_and_missing():
    s = [Sample(image="x/a.png", boxes=[[0, 0, 10, 10]]), Sample(image="x/b.png", boxes=[[0, 0, 10, 10]])]
    d = [ImageDetections(image="C:\\runs\\a.png", boxes=[[0, 0, 10, 10]]),
         ImageDetections(image="unrelated.png", boxes=[[0, 0, 10, 10]])]
    with pytest.raises(ValueError, match=r"no detections for 1 of 2 images, e.g. \['b.png'\]"):
        evaluate(s, d)
    e = evaluate(s, d, missing="empty")
    assert (e.n_images, e.iou.hits, e.iou.misses, e.n_det) == (2, 1, 1, 1)
    e = evaluate(s, d, missing="skip")
    assert (e.n_images, e.iou.recall) == (1, 1.0)
    with pytest.raises(ValueError, match="missing must be one of"):
        evaluate(s, d, missing="ignore")
    with pytest.raises(ValueError, match="image name 'a.png' twice"):
        evaluate(s, d + [ImageDetections(image="a.png")])
    with pytest.raises(TypeError, match="detections must be ImageDetections records, got dict"):
        evaluate(s, [{"image": "a.png"}])


def test_error_records_count_as_empty_and_untimed():
    s = [Sample(image="a.png", boxes=[[0, 0, 10, 10]]), Sample(image="b.png", boxes=[[0, 0, 10, 10]])]
    d = [ImageDetections(image="a.png", boxes=[[0, 0, 10, 10]], ms=100.0),
         ImageDetections(image="b.png", error="could not decode")]
    e = evaluate(s, d)
    assert (e.n_errors, e.iou.recall, e.images_per_second, e.ms_median) == (1, 0.5, 10.0, 100.0)


def test_score_threshold():
    s = [Sample(image="a.png", boxes=[[0, 0, 10, 10]])]
    d = [ImageDetections(image="a.png", boxes=[[0, 0, 10, 10], [50, 50, 5, 5]], scores=[0.4, 0.9])]
    assert evaluate(s, d, score_threshold=0.5).iou.to_dict()["hits"] == 0
    e = evaluate(s, d, score_threshold=0.4)
    assert (e.iou.hits, e.iou.false_alarms, e.score_threshold) == (1, 1, 0.4)


@pytest.mark.parametrize("kwargs, message", [
    ({"split_rule": "max"}, "split_rule must be one of"),
    ({"iou_threshold": 0}, r"iou_threshold must be a number in \(0, 1\], got 0"),
    ({"area_recall": 1.5}, r"area_recall must be a number in \[0, 1\], got 1.5"),
    ({"center_threshold": -1}, "center_threshold must be a number > 0"),
    ({"merge_credit": True}, "merge_credit must be a number"),
])
def test_config_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EvalConfig(**kwargs)


def test_records_copy_their_inputs():
    boxes = np.array([[0.0, 0, 10, 10]])
    d = ImageDetections(image="a.png", boxes=boxes)
    boxes[0, 0] = 5  # the caller's array stays writable and the record does not change
    assert d.boxes[0, 0] == 0 and not d.boxes.flags.writeable


def test_box_errors():
    with pytest.raises(ValueError, match=r"gt must have shape \(n, 4\) as x, y, w, h, got shape \(1, 3\)"):
        match_iou([[1, 2, 3]], [])
    with pytest.raises(ValueError, match="det must be finite with w >= 0"):
        deteval([], [[0, 0, -1, 2]])
    with pytest.raises(ValueError, match="dont_care must be 1 booleans"):
        match_iou([[0, 0, 1, 1]], [], dont_care=[True, True])
    with pytest.raises(ValueError, match="scores must be 1 finite numbers"):
        ImageDetections(image="a.png", boxes=[[0, 0, 1, 1]], scores=[1, 2])


# ============================================================================ JSON Lines
def test_jsonl_round_trip(tmp_path):
    p = tmp_path / "det.jsonl"
    p.write_text(
        '{"image": "/data/img_1.png", "width": 640, "height": 480, "ms": 12.5, "regions": ['
        '{"x": 1, "y": 2, "w": 30, "h": 10, "score": 0.9, "polygon": [[1,2],[31,2],[31,12],[1,12]]}]}\n'
        "\n"
        '{"image": "img_2.png", "error": "cannot read"}\n'
        '{"image": "img_3.png", "regions": []}\n', encoding="utf-8")
    d = load_detections_jsonl(p)
    assert [x.name for x in d] == ["img_1.png", "img_2.png", "img_3.png"]
    assert d[0].boxes.tolist() == [[1, 2, 30, 10]] and d[0].scores.tolist() == [0.9]
    assert d[0].polygons.shape == (1, 4, 2) and (d[0].width, d[0].height, d[0].ms) == (640, 480, 12.5)
    assert d[1].error == "cannot read" and len(d[1]) == 0 and len(d[2]) == 0 and d[2].ms is None
    q = tmp_path / "again.jsonl"
    save_detections_jsonl(q, d)
    again = load_detections_jsonl(q)
    assert [x.to_dict() for x in again] == [x.to_dict() for x in d]
    _strict_json([x.to_dict() for x in d])


@pytest.mark.parametrize("line, message", [
    ("{not json", "line 1: not valid JSON"),
    ('["img_1.png"]', "line 1: expected an object with a string 'image'"),
    ('{"image": "a.png"}', "line 1: expected 'regions' to be a list"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3}]}', "line 1, region 0: h must be a finite number, got None"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": -3, "h": 1}]}', "line 1, region 0: w and h must be >= 0"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3, "h": 1, "score": "hi"}]}', "line 1, region 0: score must be a finite number"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3, "h": 1, "polygon": [[1, 2]]}]}', "line 1, region 0: polygon must be 4"),
    ('{"image": "a.png", "width": 0, "regions": []}', "line 1: width must be a positive integer, got 0"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3, "h": 1, "words": 5}]}', "line 1, region 0: words must be a list"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3, "h": 1, "words": [{"x": 1}]}]}',
     "line 1, region 0, word 0: y must be a finite number"),
    ('{"image": "a.png", "regions": [{"x": 1, "y": 2, "w": 3, "h": 1, "words": []}, {"x": 1, "y": 2, "w": 3, "h": 1}]}',
     "line 1: either every region has words or none does"),
])
def test_jsonl_errors(tmp_path, line, message):
    p = tmp_path / "bad.jsonl"
    p.write_text(line + "\n", encoding="utf-8")
    with pytest.raises(ValueError, match=f"bad.jsonl, {message}".replace("(", r"\(").replace("[", r"\[")):
        load_detections_jsonl(p)


# ============================================================================ real data
@pytest.mark.slow
@pytest.mark.data
def test_ground_truth_scores_perfect_on_real_data(data_dir):
    # the ground truth scored against itself: every protocol perfect, except that DetEval
    # and the IoU rule see overlapping ground-truth boxes; ICDAR words do not overlap much
    from textloc.datasets import read_dataset
    samples = read_dataset(data_dir / "icdar2013-born-digital")
    dets = [ImageDetections(image=str(s.image), boxes=s.boxes) for s in samples]
    e = evaluate(samples, dets)
    assert e.iou.recall == 1.0 and e.iou.precision == 1.0
    assert e.deteval.recall > 0.99 and e.deteval.precision > 0.99


# --------------------------------------------------------------------------- rotated IoU
def _rot_rect(cx, cy, w, h, deg):
    import cv2

    return cv2.boxPoints(((cx, cy), (w, h), deg)).astype(np.float64)


def test_polygon_overlaps_against_a_raster_count():
    import cv2

    from textloc.evaluate import polygon_overlaps

    rng = np.random.default_rng(3)
    for _ in range(20):
        a = _rot_rect(*rng.uniform(40, 60, 2), *rng.uniform(10, 50, 2), rng.uniform(0, 90))
        b = _rot_rect(*rng.uniform(40, 60, 2), *rng.uniform(10, 50, 2), rng.uniform(0, 90))
        inter, aa, ab = polygon_overlaps([a], [b])
        s = 16  # count pixels of both shapes on a grid 16x finer
        ma, mb = (cv2.fillPoly(np.zeros((100 * s, 100 * s), np.uint8), [np.round(q * s).astype(np.int32)], 1)
                  for q in (a, b))
        assert inter[0, 0] == pytest.approx(np.count_nonzero(ma & mb) / s**2, rel=0.03, abs=2)
        assert aa[0] == pytest.approx(cv2.contourArea(a.astype(np.float32)), rel=1e-6)


def test_rotated_iou_by_hand():
    from textloc.evaluate import match_rotated_iou

    diamond = [[[10, 0], [20, 10], [10, 20], [0, 10]]]  # area 200, inside its 20x20 bounding square
    square = [[[0, 0], [20, 0], [20, 20], [0, 20]]]
    assert match_rotated_iou(diamond, square).hits == 1  # IoU exactly 0.5
    assert match_rotated_iou(diamond, square, iou_threshold=0.5001).hits == 0
    far = [[[100, 100], [110, 100], [110, 110], [100, 110]]]
    r = match_rotated_iou(diamond + far, square, dont_care=[False, True])
    assert (r.hits, r.misses, r.false_alarms) == (1, 0, 0)


def test_evaluate_rotated_scores_the_tilt():
    # A 100x10 line at 30 degrees: its bounding box is 91.6 x 58.7 (area 5373), so the box that
    # matches the axis-aligned protocol exactly has rotated IoU 1000 / 5373 = 0.19: a miss.
    q = _rot_rect(100, 100, 100, 10, 30)
    x0, y0 = q.min(0)
    x1, y1 = q.max(0)
    box = [x0, y0, x1 - x0, y1 - y0]
    gt = [Sample(image="a.png", boxes=[box], quads=[q])]
    as_box = evaluate(gt, [ImageDetections(image="a.png", boxes=[box])], rotated=True)
    assert as_box.iou.hits == 1 and as_box.rotated.hits == 0 and as_box.rotated.false_alarms == 1
    as_poly = evaluate(gt, [ImageDetections(image="a.png", boxes=[box], polygons=[q])], rotated=True)
    assert as_poly.iou.hits == 1 and as_poly.rotated.hits == 1 and as_poly.rotated.f == 1.0
    assert evaluate(gt, [ImageDetections(image="a.png", boxes=[box])]).rotated is None
