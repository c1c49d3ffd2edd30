"""How training labels candidates (textloc.training.label_candidates), against counts worked out by hand."""

import argparse

import cv2
import numpy as np
import pytest

from _synth import write_icdar_dataset
from textloc import Config
from textloc._image import fit_max_side
from textloc._ops import get_ops
from textloc.candidates import extract_candidates
from textloc._cmdline import fraction
from textloc.datasets import Sample, read_dataset
from textloc.training import MIN_EXTENT, _masks, collect, gt_cover, label_candidates


def test_masks_hold_each_texts_height():
    # a 40x10 horizontal word and a line rotated by 90 degrees (8 wide, 30 tall): short sides 10 and 8
    quads = [[[10, 10], [50, 10], [50, 20], [10, 20]], [[70, 5], [78, 5], [78, 35], [70, 35]]]
    s = Sample(image=None, boxes=[[10, 10, 40, 10], [70, 5, 8, 30]], quads=quads)
    text, dc, height = _masks(s, (50, 100), 1.0)
    assert dc.sum() == 0 and height.shape == (2, 50, 100)
    assert set(np.unique(height[0][text == 1])) == {8.0, 10.0}
    assert height[0][15, 30] == 10 and height[0][20, 74] == 8  # short side of each quadrilateral
    assert height[1][15, 30] == 10 and height[1][20, 74] == 30  # height of its axis-aligned box
    assert (height[:, text == 0] == 0).all()
    # at scale 0.5 the heights halve
    _, _, h2 = _masks(s, (25, 50), 0.5)
    assert h2[0][7, 15] == 5 and h2[1][10, 37] == 15


def test_min_extent_makes_fragments_non_text():
    text = np.zeros((40, 100), np.uint8)
    text[10:30, 10:90] = 1  # one line, 20 px high
    height = np.stack([20.0 * text, 20.0 * text]).astype(np.float32)
    boxes = np.array([
        [10, 10, 90, 30],  # the whole line: text
        [20, 12, 60, 20],  # 40 x 8 inside it: short side 8 = 0.4 x 20, not below: text
        [20, 12, 60, 19],  # 40 x 7: 0.35 x 20: a fragment
        [30, 15, 35, 25],  # 5 x 10: a piece of a character
        [0, 0, 8, 8],      # off the text: non-text under any rule
    ], float)
    plain = label_candidates(boxes, text, 0 * text)
    assert plain.tolist() == [1, 1, 1, 1, 0]
    assert label_candidates(boxes, text, 0 * text, height=height, min_extent=0.4).tolist() == [1, 1, 0, 0, 0]
    assert label_candidates(boxes, text, 0 * text, height=height, min_extent=0.0).tolist() == plain.tolist()
    assert MIN_EXTENT == 0.4


def test_max_extent_makes_boxes_across_lines_non_text():
    text = np.zeros((60, 100), np.uint8)
    text[5:15, 10:90] = 1  # two lines 10 px high, 10 px apart
    text[25:35, 10:90] = 1
    height = np.stack([10.0 * text, 10.0 * text]).astype(np.float32)
    boxes = np.array([[10, 5, 90, 15], [10, 5, 90, 35]], float)  # one line; both lines and the gap (30 px)
    # covers: 1 and 1600 / 2400 = 0.67
    assert label_candidates(boxes, text, 0 * text, height=height).tolist() == [1, 1]
    assert label_candidates(boxes, text, 0 * text, height=height, max_extent=2.0).tolist() == [1, 0]
    assert label_candidates(boxes, text, 0 * text, height=height, max_extent=3.0).tolist() == [1, 1]


def test_min_complete_makes_pieces_of_a_box_non_text():
    text = np.zeros((40, 200), np.uint8)
    text[10:30, 10:170] = 1  # one line, 160 x 20
    gt = np.array([[10, 10, 160, 20]], float)  # x, y, w, h
    boxes = np.array([
        [10, 10, 170, 30],  # the whole line: covers 1
        [10, 10, 50, 30],   # one word, 40 of 160 px: 0.25
        [10, 10, 60, 30],   # 50 of 160: 0.3125
        [0, 0, 8, 8],       # off the text
    ], float)
    args = dict(gt_boxes=gt, min_complete=0.3)
    assert label_candidates(boxes, text, 0 * text).tolist() == [1, 1, 1, 0]
    assert label_candidates(boxes, text, 0 * text, **args).tolist() == [1, 0, 1, 0]
    # grown at both ends by 0.5 x its height (20), as detect pads it: x 0..60, of which 10..60 on the line
    assert label_candidates(boxes, text, 0 * text, pad=(0.5, 0.0), **args).tolist() == [1, 1, 1, 0]
    assert label_candidates(boxes, text, 0 * text, pad=(0.25, 0.0), **args).tolist() == [1, 0, 1, 0]  # 45 / 160
    assert label_candidates(boxes, text, 0 * text, gt_boxes=gt, min_complete=0.0).tolist() == [1, 1, 1, 0]
    assert label_candidates(boxes, text, 0 * text, gt_boxes=gt[:0], min_complete=0.3).tolist() == [0, 0, 0, 0]


def test_collect_makes_pieces_non_text_at_the_detection_scale(tmp_path):
    # 320 x 240 scenes read at max_side 160: boxes and ground truth meet at scale 0.5.  Each line's
    # ground truth is made 1, 2 or 3 times as long as its ink, so a candidate on the ink covers about
    # all, half or a third of it; the unchanged box is added as don't care, which must not count.
    write_icdar_dataset(tmp_path, 3, 700, h=240, w=320, lines=3)
    samples = []
    for s in read_dataset(tmp_path):
        long = s.boxes * [1, 1, 0, 1] + s.boxes[:, 2:3] * np.c_[[1, 2, 3][: len(s.boxes)]] * [0, 0, 1, 0]
        samples.append(Sample(image=s.image, boxes=np.r_[long, s.boxes],
                              dont_care=[False] * len(s.boxes) + [True] * len(s.boxes)))
    config = Config()
    plain = collect(samples, config, max_side=160, show_progress=False)
    pieces = collect(samples, config, max_side=160, min_complete=0.6, show_progress=False)
    np.testing.assert_array_equal(plain.X, pieces.X)  # the same candidates are used, only labels change
    np.testing.assert_array_equal(plain.groups, pieces.groups)
    want = []
    for s in samples:  # the plain labels, then the piece rule by hand at scale 0.5
        gray = fit_max_side(cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE), 160)
        cands = extract_candidates(gray, config, get_ops("taichi"), keep_masks=False)
        text, dc, height = _masks(s, gray.shape, 0.5)
        lab = label_candidates(cands.boxes, text, dc, height=height, min_extent=MIN_EXTENT)
        lab[(lab == 1) & (gt_cover(cands.boxes, s.boxes[~s.dont_care] * 0.5, config.box_pad) < 0.6)] = 0
        want.append(lab[lab >= 0])
    np.testing.assert_array_equal(pieces.y, np.concatenate(want))
    assert 0 < pieces.y.sum() < plain.y.sum()  # some pieces, and some complete lines


@pytest.mark.parametrize("bad", ["-0.1", "1.5", "abc", "nan"])
def test_cli_min_extent_must_be_a_fraction(bad):
    with pytest.raises(argparse.ArgumentTypeError, match=f"expected a number in \\[0, 1\\], got '{bad}'"):
        fraction(bad)
