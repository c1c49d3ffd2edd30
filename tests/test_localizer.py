"""End-to-end: the localizer on synthetic scenes, the bundled example and real training images."""

import concurrent.futures
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import textloc
from textloc import Config, SVMModel, TextLocalizer, TextRegion
from _synth import blank, found, grille, noise, stripes, text_scene

REPO = Path(__file__).resolve().parents[1]
BACKENDS = ["taichi", "reference"]


@pytest.fixture(scope="module", params=[pytest.param(b, marks=pytest.mark.slow) if b == "taichi" else b for b in BACKENDS])
def loc(request):  # (on taichi: slow, it loads the default kernel set; the kernels have quick tests of their own)
    return TextLocalizer(backend=request.param)


@pytest.fixture(scope="module")
def taichi_loc():
    return TextLocalizer()


@pytest.mark.slow
@pytest.mark.parametrize("dark_text", [True, False], ids=["dark-on-light", "light-on-dark"])
def test_text_lines_are_found_in_both_polarities(loc, dark_text):
    hits = total = false_alarms = 0
    for seed in range(8):
        img, boxes = text_scene(seed, dark_text=dark_text)
        regions = loc.detect(img)
        hits += sum(found(regions, b) for b in boxes)
        total += len(boxes)
        false_alarms += sum(not any(found([r], b, min_cover=0.0) for b in boxes) for r in regions)
    assert hits >= 0.9 * total, f"found {hits} of {total} text lines"
    assert false_alarms <= 2, f"{false_alarms} detections away from any text"


@pytest.mark.parametrize(
    "make",
    [
        lambda: blank(),
        lambda: blank(value=0),
        lambda: blank(value=255),
        lambda: noise(1),
        lambda: stripes(4),
        lambda: stripes(10),
        lambda: stripes(8, vertical=False),
        lambda: grille(),
    ],
    ids=["grey", "black", "white", "noise", "stripes4", "stripes10", "hstripes8", "grille"],
)
def test_nothing_in_text_free_images(loc, make):
    assert loc.detect(make()) == []


def test_backends_agree(taichi_loc):
    ref = TextLocalizer(backend="reference")
    for seed in range(4):
        img, _ = text_scene(100 + seed, dark_text=bool(seed % 2))
        a = [r.to_dict() for r in taichi_loc.detect(img)]
        b = [r.to_dict() for r in ref.detect(img)]
        assert len(a) == len(b)
        for ra, rb in zip(a, b):
            assert {k: ra[k] for k in "xywh"} == {k: rb[k] for k in "xywh"}
            assert ra["score"] == pytest.approx(rb["score"], rel=1e-7, abs=1e-9)


def test_backends_agree_without_stroke_features():
    a_loc, r_loc = (TextLocalizer(preset="fast", backend=b) for b in BACKENDS)
    for seed in range(3):
        img, _ = text_scene(200 + seed, dark_text=bool(seed % 2))
        a, r = a_loc.detect(img), r_loc.detect(img)
        assert a and [(x.x, x.y, x.w, x.h) for x in a] == [(x.x, x.y, x.w, x.h) for x in r]
        np.testing.assert_allclose([x.score for x in a], [x.score for x in r], rtol=1e-7, atol=1e-9)


def test_bundled_example(taichi_loc):
    img = cv2.imread(str(REPO / "examples" / "doorplate.png"))
    regions = taichi_loc.detect(img)
    signs = [(398, 128, 516, 156), (64, 108, 240, 136), (405, 168, 505, 188)]  # drawn in make_example.py
    assert sum(found(regions, b) for b in signs) >= 2
    assert all(r.y < 250 for r in regions), "nothing but the signs should be found"


def test_regions_are_json_ready(taichi_loc):
    img, _ = text_scene(3, dark_text=True)
    regions = taichi_loc.detect(img)
    assert regions and all(isinstance(r, TextRegion) for r in regions)
    for r in regions:
        d = r.to_dict()
        assert set(d) == {"x", "y", "w", "h", "score", "polygon", "words"}
        assert d["words"] and all(set(w) == set("xywh") and all(type(v) is int for v in w.values()) for w in d["words"])
        assert all(type(d[k]) is int for k in "xywh") and type(d["score"]) is float
        assert len(d["polygon"]) == 4 and all(type(v) is float for p in d["polygon"] for v in p)
        json.dumps(d)
        assert 0 <= r.x and 0 <= r.y and r.x + r.w <= img.shape[1] and r.y + r.h <= img.shape[0]
        poly = np.array(d["polygon"])
        # the oriented box lies around the axis-aligned one (it is drawn from the same pixels)
        assert poly[:, 0].min() >= r.x - 2 and poly[:, 0].max() <= r.x + r.w + 2
        assert poly[:, 1].min() >= r.y - 2 and poly[:, 1].max() <= r.y + r.h + 2
    with pytest.raises(Exception):
        regions[0].x = 5


def test_regions_carry_the_calibrated_probability_of_their_score(taichi_loc):
    img, _ = text_scene(3, dark_text=True)
    regions = taichi_loc.detect(img)
    assert regions
    probs = [r.probability for r in regions]
    np.testing.assert_allclose(probs, taichi_loc.model.probability([r.score for r in regions]), rtol=0, atol=0)
    assert all(0.0 < p < 1.0 for p in probs)
    assert [p for _, p in sorted(zip([r.score for r in regions], probs))] == sorted(probs)  # monotone in the score
    uncal = SVMModel(**{k: getattr(taichi_loc.model, k) for k in ("scaler_mean", "scaler_scale", "support_vectors",
                                                                 "dual_coef", "intercept", "gamma")},
                     metadata={k: v for k, v in taichi_loc.model.metadata.items() if k != "calibration"})
    plain = TextLocalizer(taichi_loc.config, uncal).detect(img)
    assert [r.score for r in plain] == [r.score for r in regions]
    assert all(math.isnan(r.probability) for r in plain)


def test_oriented_box_follows_rotated_text(taichi_loc):
    img = np.full((400, 400), 200, np.uint8)
    cv2.putText(img, "ROTATED LINE", (60, 215), cv2.FONT_HERSHEY_DUPLEX, 1.1, 20, 2, cv2.LINE_AA)
    m = cv2.getRotationMatrix2D((200, 200), 12, 1.0)
    img = cv2.warpAffine(img, m, (400, 400), borderValue=200)
    regions = taichi_loc.detect(img)
    assert regions
    p = np.array(regions[0].polygon)
    angle = np.degrees(np.arctan2(p[1, 1] - p[0, 1], p[1, 0] - p[0, 0]))
    assert -20 < angle < -5, f"top edge at {angle:.1f} deg"


@pytest.mark.slow
def test_box_corner_order_equals_the_sorting_rule():
    """The oriented box orders cv2.boxPoints' corners without sorting; the result must be that of
    clockwise_corners (sort by angle around the centre, start at the smallest x + y), ties included."""
    from textloc.boxes import clockwise_corners, cyclic_clockwise as _cyclic_clockwise

    rng = np.random.default_rng(5)
    angles = [0.0, 90.0, -90.0, 45.0, -45.0, 30.0]
    for _ in range(3000):
        centre = (float(rng.uniform(0, 600)), float(rng.uniform(0, 400)))
        size = (float(rng.integers(1, 200)), float(rng.integers(1, 60)))
        angle = float(rng.choice(angles)) if rng.random() < 0.5 else float(rng.uniform(-90, 90))
        s = float(rng.choice([1.0, 0.5, 0.25, 0.37]))
        pts = [(px / s, py / s) for px, py in cv2.boxPoints((centre, size, angle)).tolist()]
        for k in range(4):  # any start, either way round
            for cyc in (pts[k:] + pts[:k], (pts[k:] + pts[:k])[::-1]):
                assert np.array(_cyclic_clockwise(cyc), np.float64).tobytes() == clockwise_corners(cyc).tobytes(), cyc


def test_color_inputs_equal_grey(taichi_loc):
    img, _ = text_scene(5, dark_text=False)
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    bgra = cv2.cvtColor(img, cv2.COLOR_GRAY2BGRA)
    a = taichi_loc.detect(img)
    assert taichi_loc.detect(bgr) == a
    assert taichi_loc.detect(bgra) == a
    assert taichi_loc.detect(np.asfortranarray(img)) == a  # non-contiguous input is copied


def test_max_side_reports_input_pixels():
    img, boxes = text_scene(7, dark_text=True)
    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    loc = TextLocalizer(Config(max_side=640))
    regions = loc.detect(big)
    assert sum(found(regions, b * 2) for b in boxes) >= len(boxes) - 1
    assert all(r.x + r.w <= big.shape[1] and r.y + r.h <= big.shape[0] for r in regions)


@pytest.mark.parametrize(
    "image, exc, match",
    [
        (np.zeros((20, 20), np.float32), TypeError, r"got float32 array of shape \(20, 20\)"),
        (np.zeros((20, 20), np.uint16), TypeError, r"got uint16 array"),
        (np.zeros((20, 20, 2), np.uint8), ValueError, r"got uint8 array of shape \(20, 20, 2\)"),
        (np.zeros((2, 20, 20, 3), np.uint8), ValueError, r"got uint8 array of shape \(2, 20, 20, 3\)"),
        (np.zeros((0, 20), np.uint8), ValueError, r"must not be empty"),
        ([[0, 1], [2, 3]], TypeError, r"image must be a uint8 array .* got list"),
        (None, TypeError, r"got NoneType"),
    ],
)
def test_bad_images_are_refused(taichi_loc, image, exc, match):
    with pytest.raises(exc, match=match):
        taichi_loc.detect(image)


def test_tiny_images(taichi_loc):
    for shape in [(1, 1), (1, 50), (50, 1), (7, 9)]:
        assert taichi_loc.detect(np.zeros(shape, np.uint8)) == []


def test_bad_arguments():
    with pytest.raises(TypeError, match=r"config must be a textloc.Config, got dict"):
        TextLocalizer(config={})
    with pytest.raises(ValueError, match=r"unsupported backend, got 'cuda'"):
        TextLocalizer(backend="cuda")
    with pytest.raises(textloc.ModelError, match=r"model file not found"):
        TextLocalizer(model="/nonexistent/model.npz")


def test_contains_text():
    img, _ = text_scene(11, dark_text=True)
    assert textloc.contains_text(img) is True
    assert textloc.contains_text(blank()) is False
    assert textloc.contains_text(noise(4)) is False


@pytest.mark.slow
def test_threads_get_the_serial_results(taichi_loc):
    images = [text_scene(20 + i, dark_text=bool(i % 2))[0] for i in range(6)]
    serial = [taichi_loc.detect(im) for im in images]
    with concurrent.futures.ThreadPoolExecutor(max_workers=6) as ex:
        parallel = list(ex.map(taichi_loc.detect, images * 2))
    assert parallel == serial * 2


@pytest.mark.slow
@pytest.mark.data
def test_smoke_on_real_training_images(data_dir, taichi_loc):
    from textloc.datasets import read_dataset
    from textloc.evaluate import ImageDetections, evaluate

    samples = read_dataset(data_dir / "au-mstr-latin" / "train")[:15]
    loc = TextLocalizer(Config(max_side=640))
    dets = []
    for s in samples:
        img = cv2.imread(str(s.image))
        regions = loc.detect(img)
        dets.append(ImageDetections(image=str(s.image), boxes=[[r.x, r.y, r.w, r.h] for r in regions],
                                    scores=[r.score for r in regions]))
    res = evaluate(samples, dets)
    # door plates and shop signs: a working localizer finds a fair share of the words (on these
    # images: DetEval recall ~0.3-0.4, precision ~0.2-0.35); broken geometry would give ~0
    assert res.deteval.recall > 0.2 and res.deteval.precision > 0.12, res.to_dict()


def test_extended_features_equal_a_direct_computation(rng):
    import pywt

    import tikernels
    from tikernels.reference import band_rect
    from textloc.features import extra_features

    img = rng.integers(0, 256, (37, 52), dtype=np.uint8)
    _, (lh, hl, hh) = pywt.dwt2(img.astype(np.float64), "haar", mode="symmetric")
    rects = np.array([[0, 0, 52, 37], [3, 5, 10, 4], [51, 36, 1, 1], [10, 2, 21, 9]])
    stats = np.array([[0, 0, 40, 10, 123], [1, 2, 8, 3, 11], [0, 0, 1, 1, 1], [4, 4, 30, 6, 100]])
    heights = np.array([37.0, 20.0, 10.0, 37.0])
    got = extra_features(tikernels.dwt_moments(img, rects, magnitudes=True), stats, heights)
    for i, rect in enumerate(rects):
        r0, r1, c0, c1 = band_rect(rect, lh.shape)
        want = []
        for band in (lh, hl, hh):
            a = np.abs(band[r0:r1, c0:c1]).ravel()
            want += [a.mean(), a.std(), np.cbrt(np.mean((a - a.mean()) ** 3))]
        x, y, w, h, area = stats[i]
        want += [np.log(w / h), area / (w * h), h / heights[i]]
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-6)
    # written into a view of a wider array (what extract_candidates does): the same bits, nothing else touched
    wide = np.full((4, 21), np.nan)
    extra_features(tikernels.dwt_moments(img, rects, magnitudes=True), stats, heights, out=wide[:, 9:])
    np.testing.assert_array_equal(wide[:, 9:], got)
    assert np.isnan(wide[:, :9]).all()


def test_first_close_size_closes_the_first_level_only():
    """Config.first_close_size: the first level's mask and threshold are the reference map's with that
    closing; the packed coarse levels keep close_size (their candidates equal those of a config that
    only differs in close_size at the first level)."""
    import dataclasses

    from tikernels import reference as ref
    from textloc._ops import get_ops
    from textloc.candidates import extract_candidates

    ops = get_ops("taichi")
    gray = text_scene(5, dark_text=True)[0]
    base = Config()
    assert base.first_close_size == (3, 15) and base.close_size == (5, 15) and Config.paper().first_close_size is None
    got = extract_candidates(gray, base, ops)
    same = extract_candidates(gray, dataclasses.replace(base, first_close_size=None), ops)
    for c, size in ((got, (3, 15)), (same, (5, 15))):
        mask, t = ref.candidate_map(gray, smooth=base.smooth, smooth_size=base.smooth_size, se_size=base.se_size,
                                    close_size=size, threshold_mode=base.threshold_mode,
                                    threshold_factor=base.threshold_factor)
        assert c.levels[0].threshold == t
        np.testing.assert_array_equal(c.levels[0].mask, mask)
    for k in (1, 2):  # the coarse levels do not depend on first_close_size
        np.testing.assert_array_equal(got.levels[k].mask, same.levels[k].mask)
        np.testing.assert_array_equal(got.boxes[got.level == k], same.boxes[same.level == k])
    assert not np.array_equal(got.levels[0].mask, same.levels[0].mask)  # 3-row and 5-row closings differ here


def test_split_close_adds_the_smaller_closing_at_scale_one():
    """Config.split_close: the candidates are those of the config plus those of one scale-1 pass with
    the smaller closing (same features), and that pass's mask is the reference map's."""
    import dataclasses

    from tikernels import reference as ref
    from textloc._ops import get_ops
    from textloc.candidates import extract_candidates

    ops = get_ops("taichi")
    gray = text_scene(3, dark_text=True)[0]
    base = Config()
    split = dataclasses.replace(base, split_close=(1, 9))
    one = dataclasses.replace(base, scales=(1.0,), close_size=(1, 9), first_close_size=None)
    got, a, b = (extract_candidates(gray, c, ops) for c in (split, base, one))
    assert len(b) > 0
    np.testing.assert_array_equal(got.boxes, np.concatenate([a.boxes, b.boxes]))
    np.testing.assert_array_equal(got.features, np.concatenate([a.features, b.features]))
    np.testing.assert_array_equal(got.level, np.concatenate([a.level, np.full(len(b), len(base.scales))]))
    assert len(got.levels) == len(base.scales) + 1
    mask, t = ref.candidate_map(gray, smooth=base.smooth, smooth_size=base.smooth_size, se_size=base.se_size,
                                close_size=(1, 9), threshold_mode=base.threshold_mode,
                                threshold_factor=base.threshold_factor)
    extra = got.levels[-1]
    assert (extra.scale_x, extra.scale_y, extra.threshold) == (1.0, 1.0, t)
    np.testing.assert_array_equal(extra.mask, mask)
    regions = TextLocalizer(split, textloc.presets.load_preset_model("default")).detect(gray)
    assert all(r.w > 0 and r.h > 0 for r in regions)


def test_group_lines_links_neighbours_of_one_line_only():
    from textloc.localizer import group_lines

    boxes = np.array([
        [0, 0, 30, 10], [34, 1, 60, 11], [64, 0, 90, 10],  # one line, gaps < 1 height
        [0, 40, 30, 50],  # the line below
        [140, 0, 170, 10],  # too far right (gap 50 > 10)
        [92, -20, 110, 30],  # beside the line but 5x taller
    ], float)
    groups = [g.tolist() for g in group_lines(boxes, gap=1.0)]
    assert groups == [[0, 1, 2], [3], [4], [5]]
    assert [g.tolist() for g in group_lines(boxes, gap=6.0)] == [[0, 1, 2, 4], [3], [5]]
    assert [g.tolist() for g in group_lines(boxes[:1])] == [[0]]


def test_nms_containment_modes():
    from textloc.localizer import nms

    b = np.array([[0, 0, 100, 20], [10, 2, 40, 18], [0, 0, 100, 21]], float)
    s = np.array([0.5, 0.9, 0.4])
    assert nms(b, s, 0.5).tolist() == [0]  # the word inside the line goes, the near-copy of the line too
    assert nms(b, s, 0.5, contain="score").tolist() == [1, 0]  # the word scores higher than its line
    assert nms(b, s, 0.5, contain="off").tolist() == [1, 0]
    assert nms(b, np.array([0.9, 0.5, 0.4]), 0.5, contain="score").tolist() == [0]


def test_not_nested_flags_equal_nesting_mask():
    from textloc.boxes import nesting_mask
    from textloc.localizer import _nested

    rng = np.random.default_rng(17)
    sets = [[tuple(int(v) for v in r) for r in np.c_[rng.integers(0, 40, (n, 2)), rng.integers(0, 30, (n, 2))]]
            for n in range(0, 12) for _ in range(200)]
    got = [_nested(b) for b in sets]
    assert got == [nesting_mask(np.array(b, np.float64).reshape(-1, 4)).tolist() for b in sets]
    assert sum(map(any, got)) > 500


def _random_x0y0x1y1(rng, n, kind):
    if kind == "int":
        xy, wh = rng.integers(0, 40, (n, 2)), rng.integers(0, 30, (n, 2))
    else:
        xy, wh = np.round(rng.random((n, 2)) * 50, 1), np.round(rng.random((n, 2)) * 30, 1)
    return np.concatenate([xy, xy + wh], axis=1).astype(np.float64)


@pytest.mark.parametrize("kind", ["int", "float"])
@pytest.mark.parametrize("contain", ["larger", "score", "off"])
def test_nms_of_a_few_boxes_equals_the_array_path(monkeypatch, kind, contain):
    import textloc.boxes as boxes_mod
    from textloc.localizer import nms

    rng = np.random.default_rng(11)
    cases = [(_random_x0y0x1y1(rng, n, kind), rng.integers(0, 3, n).astype(float), iou)
             for n in range(2, 9) for iou in (0.5, 0.3, 0.0) for _ in range(60)]
    few = [nms(b, s, iou, contain=contain).tolist() for b, s, iou in cases]
    monkeypatch.setattr(boxes_mod, "SMALL", -1)
    assert few == [nms(b, s, iou, contain=contain).tolist() for b, s, iou in cases]
    assert sum(len(k) < len(b) for k, (b, _, _) in zip(few, cases)) > 100  # (boxes are dropped)


@pytest.mark.parametrize("pad", [(0.25, 0.05), (0.5, 0.3), (2.0, 2.0)])
def test_box_padding_grows_each_region_as_documented(pad):
    """Config.box_pad: each box grows by pad[0] * h left and right and pad[1] * h above and below
    (clipped to the image), each polygon likewise in its own frame; nothing else changes."""
    import dataclasses

    from textloc.localizer import pad_quad

    base = TextLocalizer(dataclasses.replace(Config(), box_pad=(0.0, 0.0)))
    padded = TextLocalizer(dataclasses.replace(Config(), box_pad=pad), base.model)
    checked = 0
    for seed in range(4):
        img, _ = text_scene(40 + seed, dark_text=bool(seed % 2))
        H, W = img.shape[:2]
        r0, r1 = base.detect(img), padded.detect(img)
        assert [r.score for r in r0] == [r.score for r in r1]
        for a, b in zip(r0, r1):
            # the unpadded box is the floor/ceil of a continuous box; padding acts before rounding
            grow_x, grow_y = pad[0] * a.h, pad[1] * a.h
            assert abs(b.x - max(0.0, a.x - grow_x)) <= 1.0 and abs(b.y - max(0.0, a.y - grow_y)) <= 1.0
            assert abs((b.x + b.w) - min(W, a.x + a.w + grow_x)) <= 1.0
            assert abs((b.y + b.h) - min(H, a.y + a.h + grow_y)) <= 1.0
            assert 0 <= b.x and 0 <= b.y and b.x + b.w <= W and b.y + b.h <= H
            want = pad_quad(np.array(a.polygon), pad[0], pad[1], W, H)
            # a.polygon is rounded to 0.01 px; padding scales that error by up to 1 + 4 * pad
            np.testing.assert_allclose(np.array(b.polygon), want, atol=0.01 * (1 + 4 * max(pad)))
            checked += 1
    assert checked >= 4


def test_pad_quad_by_hand():
    from textloc.localizer import pad_quad

    # a 40 x 10 rectangle rotated by 90 degrees: the long axis is vertical
    q = np.array([[10.0, 10.0], [20.0, 10.0], [20.0, 50.0], [10.0, 50.0]])
    np.testing.assert_allclose(pad_quad(q, 0.5, 0.1, 100, 100), [[9, 5], [21, 5], [21, 55], [9, 55]])
    # rotated 45 degrees, long side 20 * sqrt(2), short side 10 * sqrt(2): centre and shape kept
    s2 = np.sqrt(2.0)
    q = np.array([[40.0, 30.0], [60.0, 50.0], [50.0, 60.0], [30.0, 40.0]])
    out = pad_quad(q, 0.25, 0.0, 100, 100)
    np.testing.assert_allclose(out.mean(axis=0), q.mean(axis=0))
    np.testing.assert_allclose(np.hypot(*(out[1] - out[0])), 20 * s2 + 2 * 0.25 * 10 * s2)
    np.testing.assert_allclose(np.hypot(*(out[3] - out[0])), 10 * s2)
    np.testing.assert_array_equal(pad_quad(np.zeros((4, 2)), 0.3, 0.3, 10, 10), np.zeros((4, 2)))


@pytest.mark.parametrize("changes", [{}, {"oriented_rules": True}, {"split_close": (1, 9)}, {"pack_levels": False},
                                     {"scales": (1.0, 0.5, 0.25, 0.125), "min_height": 3, "min_width": 6}])
def test_candidates_equal_the_level_by_level_rules(changes):
    """extract_candidates applies the region rules to all levels at once; the result must be that of
    taking each level's components from its pass (the packed ones by the columns that hold them),
    applying the rules level by level and mapping the boxes to the input's pixels, in that order."""
    import dataclasses

    from textloc._ops import get_ops
    from textloc.candidates import (_group_image, _pack_gap, extract_candidates, level_image, oriented_rules, pixel_rects,
                                    region_rules)

    ops = get_ops("taichi")
    config = dataclasses.replace(Config(), **changes)
    rng = np.random.default_rng(0)
    bars = np.full((240, 320), 200, np.uint8)  # rows of strokes up to the right edge: components meet the gap
    for y in range(10, 230, 14):
        for x in range(int(rng.integers(150, 300)), 320, 4):
            bars[y : y + 8, x : x + 2] = 30
    for gray in [cv2.resize(text_scene(s, dark_text=d)[0], None, fx=2, fy=2) for s, d in ((3, True), (4, False))] + [
            cv2.resize(bars, None, fx=2, fy=2)]:
        got = extract_candidates(gray, config, ops)
        cache = {1.0: (gray, 1.0, 1.0)}
        made = [level_image(gray, s, cache) for s in config.scales]
        groups = [[0], list(range(1, len(made)))] if config.pack_levels else [[i] for i in range(len(made))]
        closes = [config.first_close_size] + [config.close_size] * (len(groups) - 1)
        if config.split_close is not None:
            groups, closes = groups + [[0]], closes + [config.split_close]
        packed = [_group_image([made[i][0] for i in g], _pack_gap(config)) for g in groups]
        maps = ops.candidate_regions([p for p, _ in packed], close_sizes=closes, smooth=config.smooth,
                                     smooth_size=config.smooth_size, se_size=config.se_size,
                                     threshold_mode=config.threshold_mode, threshold_factor=config.threshold_factor)
        boxes, stats = [], []
        for group, (_, offsets), (mask, _, st) in zip(groups, packed, maps):
            for li, ox in zip(group, offsets):
                g, sx, sy = made[li]
                hs, ws = g.shape
                sl = st[(st[:, 0] >= ox) & (st[:, 0] + st[:, 2] <= ox + ws) & (st[:, 1] + st[:, 3] <= hs)].copy()
                sl[:, 0] -= ox
                keep = region_rules(sl, config, hs)
                if config.oriented_rules:
                    keep |= oriented_rules(mask[:hs, ox : ox + ws], sl, keep, config, hs)
                for x, y, w, h, a in sl[keep].tolist():
                    boxes.append([x / sx, y / sy, (x + w) / sx, (y + h) / sy])
                    stats.append([x, y, w, h, a])
        assert len(boxes) > 3
        np.testing.assert_array_equal(got.boxes, np.array(boxes))
        np.testing.assert_array_equal(got.stats, np.array(stats))
        np.testing.assert_array_equal(got.features[:, :9], ops.dwt_moments(gray, pixel_rects(got.boxes, *gray.shape[::-1])))


@pytest.mark.slow
def test_auto_backend_switch_is_invisible():
    """backend='auto' answers with the reference calls, then (loaded) with the kernels: the same regions
    before, during and after the switch, for every preset's kernel set."""
    from _synth import text_scene

    scenes = [text_scene(seed, dark_text=bool(seed % 2))[0] for seed in range(4)]
    for preset in ("default", "paper"):
        auto = TextLocalizer(preset=preset, backend="auto")
        ref = TextLocalizer(preset=preset, backend="reference")
        first = [auto.detect(img) for img in scenes]  # (at once: before or while the kernels load)
        assert auto.warmup()._ops.name == "taichi" and auto._loader.ready.is_set()
        after = [auto.detect(img) for img in scenes]
        want = [ref.detect(img) for img in scenes]

        def geometry(rs):  # (scores: the float features' last bits differ, as between the two backends)
            return [[(r.x, r.y, r.w, r.h, r.polygon, r.words) for r in regions] for regions in rs]

        assert geometry(first) == geometry(want) == geometry(after), preset
        for a, b in zip(after, want):
            np.testing.assert_allclose([r.score for r in a], [r.score for r in b], rtol=1e-9)
        assert any(want)
    # one loader per kernel set, shared by every localizer that needs it (the tests' default backend is
    # $TEXTLOC_BACKEND=reference, see conftest.py: ask for auto on both)
    loader = TextLocalizer(backend="auto")._loader
    assert loader is not None and loader is TextLocalizer(preset="default", backend="auto")._loader


def test_loader_steps_aside_for_calls_answered_while_it_loads(monkeypatch):
    """A loader waits (at the next call or return of its Python) while a call is being served, and a
    call that lasts does not keep it waiting: its pauses stay within PAUSE_CREDIT + PAUSE_SHARE of
    its time (+ one MAX_PAUSE)."""
    import threading
    import time

    from textloc import _ops

    monkeypatch.setattr(_ops, "MAX_PAUSE", 0.05)
    monkeypatch.setattr(_ops, "PAUSE_CREDIT", 0.05)
    progress, stop = [], threading.Event()

    def step():
        progress.append(None)

    def warm(ops):  # (a stand-in for the kernels' loading: Python calls)
        while not stop.is_set():
            step()

    loader = _ops.KernelLoader(warm)
    loader.go()
    try:
        while len(progress) < 1000:
            time.sleep(0.01)
        with _ops.serving():
            a = len(progress)
            time.sleep(0.03)  # (within MAX_PAUSE and the credit: the loader waits throughout)
            b = len(progress)
        time.sleep(0.05)
        c = len(progress)
        t = time.perf_counter()
        with _ops.serving():  # a long call: the loader goes on once its share of pauses is spent
            d = len(progress)
            time.sleep(0.6)
            e = len(progress)
        elapsed = time.perf_counter() - loader._t0
    finally:
        stop.set()
        loader.wait(5)
    assert b - a <= 2, (a, b)
    assert c - b > 100, (b, c)
    assert e - d > 100, (d, e)
    assert loader._paused <= _ops.PAUSE_CREDIT + _ops.PAUSE_SHARE * elapsed + _ops.MAX_PAUSE
    assert loader.ready.is_set() and loader.error is None and time.perf_counter() - t < 5


def test_backend_errors():
    with pytest.raises(ValueError, match=r"unsupported backend, got 'gpu' \(accepted: 'auto', 'taichi', 'reference'\)"):
        TextLocalizer(backend="gpu")
