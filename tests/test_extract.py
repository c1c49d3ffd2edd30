"""textloc.extract: an upright, padded, fixed-height crop of a text line, dark text on light."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from textloc.extraction import extract


def _line(text="ROOM 214", scale=1.2, thick=2):
    """A dark text line on a light ground, its tight box ``x, y, w, h``."""
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    img = np.full((th + base + 40, tw + 40), 210, np.uint8)
    cv2.putText(img, text, (20, 20 + th), cv2.FONT_HERSHEY_SIMPLEX, scale, 40, thick, cv2.LINE_AA)
    return img, (20, 20 - 2, tw, th + base + 4)


def _corners(x, y, w, h):
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], np.float64)


@pytest.mark.parametrize("angle", [0.0, 12.0, -25.0, 40.0, 170.0])
def test_a_rotated_line_comes_back_upright(angle):
    """The crop of a rotated line equals the crop of the same line unrotated (the reference: no warp at
    angle 0 but the scaling), within interpolation noise; a line turned by 170 degrees is read
    left to right, i.e. as the 10-degree one: text is not assumed to be upside down."""
    img, (x, y, w, h) = _line()
    ref = extract(img, _corners(x, y, w, h), height=32)
    H, W = img.shape
    big = cv2.copyMakeBorder(img, 100, 100, 100, 100, cv2.BORDER_CONSTANT, value=210)
    R = cv2.getRotationMatrix2D((W / 2 + 100, H / 2 + 100), angle, 1.0)
    rot = cv2.warpAffine(big, R, big.shape[::-1], flags=cv2.INTER_LINEAR, borderValue=210)
    quad = ((_corners(x + 100, y + 100, w, h) - 0.5) @ R[:, :2].T) + R[:, 2] + 0.5  # (R works on pixel indices)
    crop = extract(rot, quad, height=32)
    want = ref.gray if abs(angle) < 90 else ref.gray[::-1, ::-1]
    assert crop.gray.shape == ref.gray.shape and not crop.inverted
    # (a turned-round crop may sit up to a pixel off along the line: its width is rounded at the other end)
    diff = min((np.abs(np.roll(crop.gray.astype(int), dx, axis=1) - want.astype(int))[:, 2:-2]
                for dx in (-1, 0, 1)), key=np.mean)
    assert np.median(diff) <= 3 and np.mean(diff) < 6, (angle, np.mean(diff))
    ink = crop.binary == 0
    assert 0.05 < ink.mean() < 0.5  # strokes, not the whole box
    assert ink[:2].mean() < 0.02 and ink[-2:].mean() < 0.02  # the padding is paper


def test_light_text_on_dark_is_inverted_to_dark_on_light():
    img, box = _line()
    dark = extract(img, _corners(*box))
    light = extract(255 - img, _corners(*box))
    assert light.inverted and not dark.inverted
    # the same crop but for the interpolation's rounding of 255 - g
    assert np.abs(light.gray.astype(int) - dark.gray.astype(int)).max() <= 1
    assert np.mean(light.binary == dark.binary) > 0.99


def test_colour_input_and_region_objects():
    img, box = _line()
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    bgr[..., 2] = 255  # a red tint: the colour crop keeps it, the grey crop is the input's grey
    from textloc import TextRegion

    region = TextRegion(*box, 1.0, tuple(map(tuple, _corners(*box))))
    c = extract(bgr, region, height=48)
    assert c.image.shape == c.gray.shape + (3,) and c.gray.shape[0] == 48
    assert int(np.median(c.image[..., 2])) == 255
    assert c.to_dict()["height"] == 48 and len(c.to_dict()["transform"]) == 2
    # the transform maps the line's top-left corner to (margin, margin): pad 0.1 of the height, scaled
    x, y, w, h = box
    p = c.transform @ np.array([x, y, 1.0])
    assert np.allclose(p, [0.1 * 48 / 1.2, 0.1 * 48 / 1.2])


@pytest.mark.parametrize("kwargs, region, message", [
    ({"height": 4}, None, r"height must be an int in \[8, 1024\], got 4"),
    ({"height": 32.0}, None, r"height must be an int in \[8, 1024\], got 32.0"),
    ({"pad": -1}, None, r"pad must be a number in \[0, 2\], got -1"),
    ({}, [(0, 0), (1, 1)], "region must be a TextRegion or 4 \\(x, y\\) corners"),
    ({}, [(0, 0), (1, 0), (1, np.nan), (0, 1)], "region corners must be finite"),
])
def test_bad_arguments(kwargs, region, message):
    img, box = _line()
    with pytest.raises(ValueError, match=message):
        extract(img, _corners(*box) if region is None else region, **kwargs)
