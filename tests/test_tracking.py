"""textloc.tracking: assignment against brute force, tracker rules on hand-worked sequences."""

import itertools

import numpy as np
import pytest

from textloc.localizer import TextRegion
from textloc.tracking import Track, Tracker, box_iou, linear_assignment


def brute_force_min(cost):
    n, m = cost.shape
    if n <= m:
        return min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(m), n))
    return brute_force_min(cost.T)


@pytest.mark.parametrize("seed", range(40))
def test_linear_assignment_is_optimal(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 6, 2)
    cost = rng.integers(0, 10, (n, m)).astype(float) + rng.random((n, m)) * (seed % 2)
    rows, cols = linear_assignment(cost)
    assert len(rows) == len(cols) == min(n, m)
    assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)
    assert rows.tolist() == sorted(rows.tolist())
    assert cost[rows, cols].sum() == pytest.approx(brute_force_min(cost))


def test_linear_assignment_matches_scipy():
    scipy_opt = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(7)
    for _ in range(50):
        cost = rng.random((rng.integers(1, 12), rng.integers(1, 12)))
        rows, cols = linear_assignment(cost)
        r2, c2 = scipy_opt.linear_sum_assignment(cost)
        assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum())


def test_linear_assignment_hand_worked():
    # Greedy takes the global minimum (0,0)=1 first and then must pay 100 for (1,1): total 101.
    # The optimum is (0,1) + (1,0) = 2 + 2 = 4.
    rows, cols = linear_assignment([[1, 2], [2, 100]])
    assert (rows.tolist(), cols.tolist()) == ([0, 1], [1, 0])
    assert linear_assignment(np.zeros((0, 3)))[0].shape == (0,)


@pytest.mark.parametrize("bad, msg", [(np.zeros(3), "2-dimensional"), ([[1, np.inf]], "finite"),
                                      ([[np.nan]], "finite")])
def test_linear_assignment_errors(bad, msg):
    with pytest.raises(ValueError, match=msg):
        linear_assignment(bad)


def test_box_iou_hand_worked():
    # [0,10]x[0,10] vs [5,15]x[0,10]: 50 / 150; disjoint: 0; zero-area pair: 0 (no division by zero)
    got = box_iou([[0, 0, 10, 10]], [[5, 0, 10, 10], [20, 0, 5, 5], [0, 0, 10, 10]])
    np.testing.assert_allclose(got, [[1 / 3, 0.0, 1.0]])
    assert box_iou([[0, 0, 0, 0]], [[0, 0, 0, 0]]).tolist() == [[0.0]]


def test_confirmed_only_after_k_hits():
    tr = Tracker(confirm_hits=3, confirm_window=5)
    box = [[100, 50, 80, 20]]
    assert tr.update(box) == []
    assert tr.update(box) == []
    out = tr.update(box)
    assert [(t.track_id, t.hits, t.age, t.missed, t.detection) for t in out] == [(1, 3, 3, 0, 0)]


def test_k_of_n_with_gaps():
    box = [[100, 50, 80, 20]]
    # seen in frames 1, 3, 5 -> 3 hits within the last 5 frames at frame 5
    tr = Tracker(confirm_hits=3, confirm_window=5)
    got = [len(tr.update(box if f % 2 == 1 else [])) for f in range(1, 6)]
    assert got == [0, 0, 0, 0, 1]
    # seen in frames 1, 4, 7, 10: never 3 in any 5 consecutive frames
    tr = Tracker(confirm_hits=3, confirm_window=5)
    got = [len(tr.update(box if f % 3 == 1 else [])) for f in range(1, 11)]
    assert got == [0] * 10
    assert tr.n_live == 1  # the same tentative track all along (gaps of 2 < max_missed)


def test_ema_smoothing_hand_worked():
    tr = Tracker(confirm_hits=1, confirm_window=1, alpha=0.5)
    xs = [t[0].x for t in (tr.update([[x, 0, 40, 10]]) for x in (10, 12, 16))]
    assert xs == [10.0, 11.0, 13.5]  # 10; (10+12)/2; (11+16)/2
    tr = Tracker(confirm_hits=1, confirm_window=1, alpha=1.0)
    assert [tr.update([[x, 0, 40, 10]])[0].x for x in (10, 12, 16)] == [10.0, 12.0, 16.0]


def test_missed_frames_coast_then_expire():
    tr = Tracker(confirm_hits=2, confirm_window=3, max_missed=2)
    box = [[0, 0, 50, 10]]
    tr.update(box)
    assert len(tr.update(box)) == 1
    coast = tr.update([])  # history T,T,F: still 2 of 3
    assert [(t.track_id, t.missed, t.detection) for t in coast] == [(1, 1, None)]
    assert tr.update([]) == []  # missed twice in a row: removed
    assert tr.n_live == 0
    assert [t.track_id for t in tr.update(box)] == []  # a new track, tentative again
    assert [t.track_id for t in tr.update(box)] == [2]  # and a new id


def test_stable_ids_for_moving_regions():
    tr = Tracker(confirm_hits=2, confirm_window=3, alpha=1.0)
    ids = []
    for f in range(10):
        boxes = [[10 + 3 * f, 20, 60, 12], [200 - 4 * f, 100, 80, 16]]
        if f >= 5:
            boxes.append([300, 200, 40, 10])  # appears later
        out = tr.update(boxes)
        ids.append({t.detection: t.track_id for t in out})
    assert ids[0] == {}
    assert all(d[0] == 1 and d[1] == 2 for d in ids[1:])
    assert ids[5] == {0: 1, 1: 2} and all(d[2] == 3 for d in ids[6:])


def test_assignment_where_greedy_loses_a_match():
    # x ranges, all 10 px high. A = [0,40]; B = [24,64].
    # d0 = [8,48]: IoU with A 32/48 = 0.667 (the best pair), with B 24/56 = 0.43.
    # d1 = [-10,30]: IoU with A 30/50 = 0.6, with B 6/74 = 0.08 (not eligible, centre gate off).
    # Greedy takes A-d0 and leaves d1 to start a new track while B is missed; the least-cost
    # assignment with both tracks continued is A-d1, B-d0.
    tr = Tracker(confirm_hits=1, confirm_window=1, alpha=1.0, max_center_shift=0.0)
    tr.update([[0, 0, 40, 10], [24, 0, 40, 10]])
    out = tr.update([[8, 0, 40, 10], [-10, 0, 40, 10]])
    assert {t.track_id: t.detection for t in out} == {1: 1, 2: 0}
    assert tr.n_live == 2


def test_centre_gate_catches_fast_motion():
    # 30 px jump of a 40x10 box: IoU 1/7 < 0.3, centre shift 30 / diag 41.2 = 0.73
    tr = Tracker(confirm_hits=1, confirm_window=1, max_center_shift=0.8)
    tr.update([[0, 0, 40, 10]])
    assert [t.track_id for t in tr.update([[30, 0, 40, 10]])] == [1]
    tr = Tracker(confirm_hits=1, confirm_window=1, max_center_shift=0.25)
    tr.update([[0, 0, 40, 10]])
    assert [t.track_id for t in tr.update([[30, 0, 40, 10]])] == [2]


def test_accepts_text_regions_and_keeps_scores():
    poly = ((0.0, 0.0), (40.0, 0.0), (40.0, 10.0), (0.0, 10.0))
    tr = Tracker(confirm_hits=1, confirm_window=1)
    out = tr.update([TextRegion(0, 0, 40, 10, 1.5, poly)])
    assert out[0].score == 1.5 and out[0].to_dict()["id"] == 1
    assert isinstance(out[0], Track) and out[0].box == (0.0, 0.0, 40.0, 10.0)
    assert tr.reset().n_live == 0 and tr.frames == 0


@pytest.mark.parametrize("kwargs, msg", [
    ({"confirm_hits": 4, "confirm_window": 3}, "confirm_hits must be <= confirm_window"),
    ({"confirm_hits": 0}, "confirm_hits must be an int >= 1"),
    ({"confirm_window": 2.5}, "confirm_window must be an int"),
    ({"alpha": 0}, r"alpha must be a number in \(0.0, 1.0\], got 0"),
    ({"min_iou": 1.5}, "min_iou"),
    ({"max_missed": True}, "max_missed"),
])
def test_tracker_parameter_errors(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        Tracker(**kwargs)


@pytest.mark.parametrize("regions, msg", [(np.zeros((2, 3)), "shape"), ([[0, 0, 0, 5]], "positive"),
                                          ([[0, 0, np.nan, 5]], "finite")])
def test_update_input_errors(regions, msg):
    with pytest.raises(ValueError, match=msg):
        Tracker().update(regions)
