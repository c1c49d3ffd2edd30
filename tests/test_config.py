import dataclasses
import json

import pytest

from textloc import Config


def test_defaults_are_the_papers_values():
    c = Config()
    assert c.smooth_size == (3, 4)  # S(3,4), Fig. 6
    assert c.se_size == (1, 5)  # S(1,5), Fig. 6
    assert c.min_aspect == 1.5  # eq. 8
    assert c.min_density == 0.1  # eq. 9
    assert 0.8 <= c.threshold_factor <= 1.2  # "a value between 0.8 and 1.2"


def test_paper_variant_is_single_scale():
    p = Config.paper()
    assert p.scales == (1.0,) and p.min_height == 1 and p.min_width == 1
    assert p.features == "paper" and not p.nms and not p.group_lines
    assert Config.paper(threshold_factor=1.2).threshold_factor == 1.2


def test_default_is_the_default_preset():
    from textloc.presets import get_preset

    c = Config()
    assert c == get_preset("default")[0]
    assert c.scales == (1.0, 0.5, 0.25) and c.close_size == (5, 15) and c.features == "stroke"
    assert c.nms and c.nms_contain == "off"


def test_frozen_and_keyword_only():
    c = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.min_aspect = 2.0
    with pytest.raises(TypeError):
        Config("box")


def test_round_trip_json():
    c = Config(scales=(1.0, 0.5), close_size=(1, 15), threshold_mode="fixed", threshold_value=9)
    d = json.loads(json.dumps(c.to_dict()))
    assert Config.from_dict(d) == c


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"smooth": "gauss"}, r"unsupported smooth, got 'gauss'"),
        ({"threshold_mode": "max"}, r"unsupported threshold_mode, got 'max'"),
        ({"se_size": (0, 5)}, r"se_size must be a tuple \(rows, cols\) of ints in \[1, 255\], got \(0, 5\)"),
        ({"close_size": [3, 9]}, r"close_size must be a tuple"),
        ({"split_close": (0, 9)}, r"split_close must be None or a tuple \(rows, cols\) of ints in \[1, 255\], got \(0, 9\)"),
        ({"first_close_size": [3, 15]}, r"first_close_size must be None or a tuple \(rows, cols\) of ints in \[1, 255\], "
                                        r"got \[3, 15\]"),
        ({"smooth_size": (3, 4.0)}, r"smooth_size must be a tuple"),
        ({"threshold_factor": -1}, r"threshold_factor must be in \[0.0, 64.0\], got -1"),
        ({"threshold_factor": float("nan")}, r"threshold_factor must be a finite number"),
        ({"threshold_mode": "fixed"}, r"threshold_value must be an int in \[0, 255\]"),
        ({"threshold_value": 3}, r"threshold_value is only used with threshold_mode='fixed'"),
        ({"scales": ()}, r"scales must be a non-empty tuple"),
        ({"scales": (1.0, 2.0)}, r"scales must be in \(0.0, 1.0\], got 2.0"),
        ({"min_density": 1.5}, r"min_density must be in \[0.0, 1.0\]"),
        ({"min_height": 0}, r"min_height must be an int >= 1, got 0"),
        ({"connectivity": 6}, r"connectivity must be 4 or 8, got 6"),
        ({"max_side": 8}, r"max_side must be None or an int >= 16, got 8"),
        ({"nms_iou": 0}, r"nms_iou must be in \(0.0, 1.0\]"),
        ({"features": "hog"}, r"unsupported features, got 'hog'"),
        ({"nms": 1}, r"nms must be a bool, got 1"),
        ({"nms_contain": "all"}, r"unsupported nms_contain, got 'all'"),
        ({"group_lines": "yes"}, r"group_lines must be a bool, got 'yes'"),
        ({"oriented_rules": 1}, r"oriented_rules must be a bool, got 1"),
        ({"box_pad": (0.1,)}, r"box_pad must be a tuple \(along, across\) of numbers in \[0, 2\], got \(0.1,\)"),
        ({"box_pad": [0.1, 0.1]}, r"box_pad must be a tuple"),
        ({"box_pad": (0.1, -1.0)}, r"box_pad must be in \[0.0, 2.0\], got -1.0"),
        ({"box_pad": (float("nan"), 0.0)}, r"box_pad must be a finite number, got nan"),
        ({"group_gap": -1.0}, r"group_gap must be in \[0.0, 100.0\], got -1.0"),
    ],
)
def test_bad_values_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Config(**kwargs)


def test_from_dict_rejects_unknown_keys():
    with pytest.raises(ValueError, match=r"unknown Config keys \['colour'\]"):
        Config.from_dict({"colour": 1})
