"""textloc.layout: nested regions -> text lines, lines -> words, reading order; and detect()'s contract."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from textloc import TextLocalizer
from textloc.boxes import nesting_mask
from textloc.layout import reading_order, rows, split_words
from textloc.layout import resolve_lines as _resolve


def resolve_lines(boxes, **kw):
    return [list(line.members) for line in _resolve(boxes, **kw)]


def _xywh(b):
    b = np.asarray(b, np.float64)
    return np.c_[b[:, :2], b[:, 2:] - b[:, :2]]


def test_resolve_lines_by_hand():
    line, word1, word2 = [0, 0, 100, 20], [2, 2, 40, 18], [50, 2, 98, 18]
    assert resolve_lines(np.array([line, word1, word2], float)) == [[0]]  # the line, its words dropped
    # a plate (60 tall) around one row (16 tall, 0.9 of its width) of two words: the union of the words
    plate = [0, 0, 100, 60]
    assert resolve_lines(np.array([plate, [5, 20, 45, 36], [50, 20, 95, 36]], float)) == [[1, 2]]
    # ... but not when the row spans less than 0.6 of the plate (a piece: the plate is kept)
    assert resolve_lines(np.array([plate, [5, 20, 45, 36]], float)) == [[0]]
    # ... nor when the region is not much taller than the row (1.5 x): a line with a word inside
    assert resolve_lines(np.array([[0, 0, 100, 22], [5, 3, 95, 19]], float)) == [[0]]
    # a block of two rows each spanning >= 0.5 of it: its lines; a row of 0.3: the block stays whole
    block = [0, 0, 100, 50]
    assert resolve_lines(np.array([block, [0, 0, 90, 20], [5, 28, 100, 48]], float)) == [[1], [2]]
    assert resolve_lines(np.array([block, [0, 0, 90, 20], [5, 28, 35, 48]], float), bands=False) == [[0]]
    # ... or, by default, cut into bands as wide as the block at each row's height
    cut = _resolve(np.array([block, [0, 0, 90, 20], [5, 28, 35, 48]], float))
    assert [(line.members, line.box, line.band) for line in cut] == [((0, 1), (0.0, 0.0, 100.0, 20.0), True),
                                                                     ((0, 2), (0.0, 28.0, 100.0, 48.0), True)]
    # disjoint regions are lines each; nothing in, nothing out
    assert resolve_lines(np.array([[0, 0, 10, 5], [20, 0, 30, 5]], float)) == [[0], [1]]
    assert resolve_lines(np.zeros((0, 4))) == []
    # thresholds are parameters
    assert resolve_lines(np.array([block, [0, 0, 90, 20], [5, 28, 35, 48]], float), block_cover=0.3) == [[1], [2]]


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 60), st.integers(0, 60), st.integers(1, 50), st.integers(1, 30)),
                min_size=1, max_size=10))
@example([(0, 0, 1, 1), (0, 0, 5, 2), (1, 0, 4, 3)])  # (inside one inside a root, not inside the root: found in CI)
def test_lines_never_nest_and_use_each_region_once(raw):
    b = np.array([(x, y, x + w, y + h) for x, y, w, h in raw], float)
    lines = resolve_lines(b, bands=False)
    assert lines and all(lines)
    flat = [i for line in lines for i in line]
    assert len(flat) == len(set(flat)) and set(flat) <= set(range(len(b)))
    union = np.array([[b[line, 0].min(), b[line, 1].min(), b[line, 2].max(), b[line, 3].max()] for line in lines])
    assert not nesting_mask(_xywh(union)).any()
    # every region is covered by a line or lies inside one (nothing is lost)
    for i in range(len(b)):
        x0, y0, x1, y1 = b[i]
        cover = [max(0, min(x1, u[2]) - max(x0, u[0])) * max(0, min(y1, u[3]) - max(y0, u[1])) for u in union]
        assert max(cover) > 0


@pytest.mark.parametrize("kind", ["int", "float"])
def test_layout_of_a_few_boxes_equals_the_array_path(monkeypatch, kind):
    import textloc.boxes as boxes_mod
    import textloc.layout as layout

    rng = np.random.default_rng(13)
    sets = []
    for n in range(1, 9):
        for _ in range(150):
            if kind == "int":
                xy, wh = rng.integers(0, 40, (n, 2)), rng.integers(1, 30, (n, 2))
            else:
                xy, wh = np.round(rng.random((n, 2)) * 50, 1), np.round(rng.random((n, 2)) * 30, 1) + 0.1
            sets.append(np.concatenate([xy, xy + wh], axis=1).astype(np.float64))

    def everything():
        return [(layout._inside_lists(b, 0.8), rows(b), reading_order(b).tolist(),
                 [(line.members, line.box, line.band) for line in _resolve(b)]) for b in sets]

    few = everything()
    monkeypatch.setattr(boxes_mod, "SMALL", -1)
    assert few == everything()
    assert sum(len(r) > 1 for _, r, _, _ in few) > 100 and sum(any(map(any, m)) for m, _, _, _ in few) > 100


def test_rows_and_reading_order():
    # two rows; the second row's boxes given right to left; a box half in row 1 joins it
    b = np.array([[60, 0, 100, 10], [0, 1, 50, 11], [70, 30, 90, 40], [0, 31, 40, 41], [105, 5, 130, 14]], float)
    assert rows(b) == [[0, 1, 4], [2, 3]]
    assert reading_order(b).tolist() == [1, 0, 4, 3, 2]
    assert reading_order(np.zeros((0, 4))).tolist() == []


def _rendered(words=("ROOM", "214", "EAST"), scale=1.0, gap_px=14):
    """A line of words rendered at known places: the image and each word's ink columns [x0, x1)."""
    font, thick = cv2.FONT_HERSHEY_SIMPLEX, 2
    h = cv2.getTextSize("ROOM", font, scale, thick)[0][1]
    img = np.full((h + 30, 40 + sum(cv2.getTextSize(w, font, scale, thick)[0][0] + gap_px for w in words)), 215,
                  np.uint8)
    x, spans = 20, []
    for w in words:
        one = np.full_like(img, 215)
        cv2.putText(one, w, (x, 15 + h), font, scale, 30, thick, cv2.LINE_AA)
        cols = np.flatnonzero((one < 150).any(axis=0))
        spans.append((cols[0], cols[-1] + 1))
        img = np.minimum(img, one)
        x += cv2.getTextSize(w, font, scale, thick)[0][0] + gap_px
    return img, spans, (0, 10, img.shape[1], 20 + h)


def test_split_words_with_ink_at_both_ends_of_the_line():
    # words of 3 and 2 letters (5 columns each, 2 apart) touching the line's first and last columns
    g = np.full((20, 100), 220, np.uint8)
    for x0 in (0, 7, 14, 88, 95):
        g[5:15, x0 : x0 + 5] = 20
    words = split_words(g, [(0, 0), (100, 0), (100, 20), (0, 20)])
    assert [[round(v, 6) for p in q for v in p] for q in words] == [[0, 0, 19, 0, 19, 20, 0, 20],
                                                                     [88, 0, 100, 0, 100, 20, 88, 20]]


@pytest.mark.parametrize("scale", [0.6, 1.0, 1.8])
def test_split_words_finds_the_rendered_words(scale):
    """The words' ink columns, from rendering each word alone (the reference), within 2 px."""
    img, spans, (x0, y0, x1, y1) = _rendered(scale=scale, gap_px=round(14 * scale))
    got = split_words(img, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    assert len(got) == len(spans)
    for quad, (a, b) in zip(got, spans):
        xs = [p[0] for p in quad]
        assert abs(min(xs) - a) <= 2 and abs(max(xs) - b) <= 2, (xs, (a, b))


def test_split_words_on_a_tilted_line_and_light_text():
    img, spans, (x0, y0, x1, y1) = _rendered()
    corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], float)
    H, W = img.shape
    R = cv2.getRotationMatrix2D((W / 2, H / 2), 15, 1.0)
    big = cv2.warpAffine(img, R, (W, H + 60), borderValue=215)
    quad = (corners - 0.5) @ R[:, :2].T + R[:, 2] + 0.5
    assert len(split_words(big, quad)) == 3
    assert len(split_words(255 - img, corners)) == 3  # light on dark: the minority is still the ink
    blank = np.full((30, 80), 128, np.uint8)  # no ink at all: one word, the line
    assert len(split_words(blank, [(0, 0), (80, 0), (80, 30), (0, 30)])) == 1


def _check_contract(regions):
    boxes = np.array([(r.x, r.y, r.w, r.h) for r in regions], float).reshape(-1, 4)
    assert not nesting_mask(boxes).any()
    words = np.array([w for r in regions for w in r.words], float).reshape(-1, 4)
    assert not nesting_mask(words).any()
    for r in regions:  # each word inside its line (the words' padding is smaller than the line's)
        for x, y, w, h in r.words:
            assert r.x <= x and r.y <= y and x + w <= r.x + r.w and y + h <= r.y + r.h
    order = reading_order(boxes @ np.array([[1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]], float))
    assert order.tolist() == list(range(len(regions)))


def test_detect_returns_non_nested_lines_with_words_in_reading_order():
    from _synth import text_scene

    loc = TextLocalizer()
    for seed in range(6):
        img, _ = text_scene(seed, dark_text=bool(seed % 2), lines=4)
        regions = loc.detect(img)
        assert regions
        _check_contract(regions)


@pytest.mark.slow
@pytest.mark.data
def test_detect_contract_on_real_photos(data_dir):
    loc = TextLocalizer()
    paths = sorted((data_dir / "msra-td500" / "train" / "images").glob("*.JPG"))[:12]
    paths += sorted((data_dir / "au-mstr-latin" / "train" / "images").glob("*.jpg"))[:12]
    n = 0
    for p in paths:
        regions = loc.detect(cv2.imread(str(p)))
        _check_contract(regions)
        n += len(regions)
    assert n > 20


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 60), st.integers(0, 60), st.integers(1, 50), st.integers(1, 30)),
                min_size=1, max_size=10))
@example([(0, 0, 1, 1), (0, 0, 3, 5), (0, 1, 1, 5)])  # (a row's region reaching below its block: found in CI)
def test_bands_never_nest_and_lie_in_their_block(raw):
    b = np.array([(x, y, x + w, y + h) for x, y, w, h in raw], float)
    lines = _resolve(b)
    boxes = np.array([line.box for line in lines])
    assert not nesting_mask(_xywh(boxes)).any()
    for line in lines:
        if line.band:  # inside its block, at its row's height
            x0, y0, x1, y1 = line.box
            block, row = b[line.members[0]], b[list(line.members[1:])]
            assert (x0, x1) == (block[0], block[2]) and block[1] <= y0 < y1 <= block[3]
            assert (y0, y1) == (max(row[:, 1].min(), block[1]), min(row[:, 3].max(), block[3]))
