"""MSER line candidates (``Config.mser_scale``, :func:`textloc.candidates.mser_lines`).

The lines are checked against boxes worked out by hand on drawn "characters" (solid rectangles on a
flat ground, each one maximally stable region), and ``extract_candidates`` with the option against
the candidates without it plus those rows through the region rules.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _synth import text_scene

from textloc import Config, TextLocalizer
from textloc._ops import get_ops
from textloc.candidates import extract_candidates, level_image, mser_lines, pixel_rects, region_rules
from textloc.errors import ConfigError


def chars(img, x0, y0, n, *, w=12, h=20, step=20, value=30):
    for k in range(n):
        img[y0 : y0 + h, x0 + k * step : x0 + k * step + w] = value
    return (x0, y0, (n - 1) * step + w, h)  # the line's box x, y, w, h


def test_lines_of_drawn_characters_both_polarities():
    img = np.full((200, 300), 200, np.uint8)
    a = chars(img, 10, 20, 4)  # dark on light
    b = chars(img, 10, 70, 6, w=10, h=16, step=16)
    img[120:180, 100:290] = 40  # a dark plate with light characters
    c = chars(img, 110, 130, 5, w=14, h=24, step=30, value=230)
    img[20:40, 200:212] = 30  # a lone character: no line
    got = sorted(tuple(r) for r in mser_lines(img, 1.0)[:, :4].tolist())
    assert got == sorted([a, b, c])


def test_heights_beyond_1_5x_are_not_one_line():
    img = np.full((120, 300), 200, np.uint8)
    chars(img, 10, 30, 2, h=20)
    chars(img, 50, 25, 2, h=32)  # 1.6x as tall, right beside them
    got = sorted(tuple(r) for r in mser_lines(img, 1.0)[:, :4].tolist())
    assert got == [(10, 30, 32, 20), (50, 25, 32, 32)]


def test_area_is_the_regions_pixels():
    img = np.full((80, 120), 200, np.uint8)
    chars(img, 10, 20, 4)
    (row,) = mser_lines(img, 1.0).tolist()
    assert row == [10, 20, 72, 20, 4 * 12 * 20]


def test_a_coarser_level_gives_boxes_in_input_pixels():
    img = np.full((200, 300), 200, np.uint8)
    box = chars(img, 20, 40, 4, w=24, h=40, step=40)
    half = level_image(img, 0.5, {1.0: (img, 1.0, 1.0)})[0]
    (row,) = mser_lines(half, 0.5).tolist()
    assert row[:4] == list(box) and row[4] == 4 * 24 * 40


def test_nothing_on_flat_or_tiny_images():
    assert mser_lines(np.full((50, 60), 128, np.uint8), 1.0).shape == (0, 5)
    assert mser_lines(np.zeros((4, 4), np.uint8), 1.0).shape == (0, 5)


@pytest.mark.parametrize("backend", ["reference", "taichi"])
@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_candidates_are_the_default_ones_then_the_mser_rows(backend, scale):
    ops = get_ops(backend)
    gray = text_scene(5, dark_text=False)[0]
    base = Config()
    on = dataclasses.replace(base, mser_scale=scale)
    got, a = extract_candidates(gray, on, ops), extract_candidates(gray, base, ops)
    rows = mser_lines(level_image(gray, scale, {1.0: (gray, 1.0, 1.0)})[0], scale)
    rows = rows[region_rules(rows, on, gray.shape[0])]
    assert len(rows) > 0
    boxes = rows[:, :4].astype(np.float64)
    boxes[:, 2:] += boxes[:, :2]
    np.testing.assert_array_equal(got.boxes, np.concatenate([a.boxes, boxes]))
    np.testing.assert_array_equal(got.stats, np.concatenate([a.stats, rows]))
    np.testing.assert_array_equal(got.features[: len(a)], a.features)
    ref = extract_candidates(gray, dataclasses.replace(on, mser_scale=None), ops)  # (the same config otherwise)
    np.testing.assert_array_equal(ref.boxes, a.boxes)
    np.testing.assert_array_equal(got.features[len(a):, :9],
                                  ops.dwt_moments(gray, pixel_rects(boxes, gray.shape[1], gray.shape[0]))[:, :9])
    assert got.levels[-1].mask is None and (got.level[len(a):] == len(got.levels) - 1).all()


def test_detect_with_mser_lines():
    from textloc.presets import load_preset_model

    gray, truth = text_scene(5, dark_text=False)
    loc = TextLocalizer(Config(mser_scale=1.0), load_preset_model("default"), backend="reference")
    regions = loc.detect(gray)
    assert regions and all(r.w > 0 and r.h > 0 for r in regions)
    taichi = TextLocalizer(Config(mser_scale=1.0), load_preset_model("default"), backend="taichi").warmup()
    assert [(r.x, r.y, r.w, r.h) for r in taichi.detect(gray)] == [(r.x, r.y, r.w, r.h) for r in regions]


@pytest.mark.parametrize("value, match", [(0, r"mser_scale must be in \(0.0, 1.0\], got 0"),
                                          (1.5, r"mser_scale must be in \(0.0, 1.0\], got 1.5"),
                                          ("1", r"mser_scale must be a finite number, got '1'"),
                                          (True, r"mser_scale must be a finite number, got True")])
def test_mser_scale_errors(value, match):
    with pytest.raises(ConfigError, match=match):
        Config(mser_scale=value)


def _reference_lines(img, scale):
    """:func:`mser_lines` written out plainly from ``cv2.MSER_create`` itself: every filter, link and
    union a Python loop over the regions (no ``group_lines``, no numpy grouping), the area a set of
    pixels."""
    import cv2

    h, w = img.shape
    f = float(scale)
    mser = cv2.MSER_create(5, max(4, round(20 * f * f)), max(5, int(0.1 * h * w)))
    regions, bb = mser.detectRegions(img)
    kept, seen = [], set()
    for pts, (x, y, bw, bh) in zip(regions, [tuple(int(v) for v in b) for b in bb]):
        if bh >= 5 * f and 2 * bh <= h and bw <= 3 * bh and 10 * bw >= bh and (x, y, bw, bh) not in seen:
            seen.add((x, y, bw, bh))
            kept.append(((x, y, x + bw, y + bh), pts))
    n = len(kept)
    group = list(range(n))  # each region's line: relabelled to the smaller label on every link
    for i in range(n):
        for j in range(i + 1, n):
            (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = kept[i][0], kept[j][0]
            ha, hb = ay1 - ay0, by1 - by0
            overlap = min(ay1, by1) - max(ay0, by0)
            gap = max(ax0, bx0) - min(ax1, bx1)
            if overlap >= 0.5 * min(ha, hb) and max(ha, hb) <= 1.5 * min(ha, hb) and gap <= max(ha, hb):
                a, b = group[i], group[j]
                if a != b:
                    lo, hi = min(a, b), max(a, b)
                    group = [lo if g == hi else g for g in group]
    out = []
    for g in sorted(set(group)):
        members = [kept[i] for i in range(n) if group[i] == g]
        if len(members) < 2 or n < 2:
            continue
        x0 = min(m[0][0] for m in members)
        y0 = min(m[0][1] for m in members)
        x1 = max(m[0][2] for m in members)
        y1 = max(m[0][3] for m in members)
        px = {(int(p[0]), int(p[1])) for m in members for p in m[1]}
        X0, Y0, X1, Y1 = math.floor(x0 / f), math.floor(y0 / f), math.ceil(x1 / f), math.ceil(y1 / f)
        out.append((X0, Y0, X1 - X0, Y1 - Y0, min(round(len(px) / (f * f)), (X1 - X0) * (Y1 - Y0))))
    return out


@pytest.mark.parametrize("seed, dark", [(1, True), (2, False), (7, True), (11, False)])
@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_lines_equal_a_plain_reference_on_scenes(seed, dark, scale):
    gray = text_scene(seed, dark_text=dark, lines=4)[0]
    img = level_image(gray, scale, {1.0: (gray, 1.0, 1.0)})[0]
    got = mser_lines(img, scale)
    want = _reference_lines(img, scale)
    assert len(want) >= 2  # (the scenes give lines and clutter both)
    assert sorted(map(tuple, got.tolist())) == sorted(want)


def test_lines_cover_the_drawn_text_lines():
    gray, truth = text_scene(3, dark_text=True, lines=4)
    rows = mser_lines(gray, 1.0)
    boxes = rows[:, :4].astype(float)
    boxes[:, 2:] += boxes[:, :2]
    for t in truth:  # each drawn line lies inside a row of about its size
        ix = np.clip(np.minimum(boxes[:, 2], t[2]) - np.maximum(boxes[:, 0], t[0]), 0, None)
        iy = np.clip(np.minimum(boxes[:, 3], t[3]) - np.maximum(boxes[:, 1], t[1]), 0, None)
        inter = ix * iy
        union = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) + (t[2] - t[0]) * (t[3] - t[1]) - inter
        assert (inter / union).max() >= 0.5, t
