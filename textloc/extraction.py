"""Text extraction (the paper's Fig. 5, step 3): a detected line as a clean crop for a recognizer.

:func:`extract` turns the region's polygon upright (an affine warp that maps the polygon's long
side to the crop's rows), pads it, scales it to a fixed height, and normalises its polarity to
dark text on a light background by the region's Otsu binarisation: the minority class of the
crop's pixels is the ink (strokes cover less of a line's box than the paper around them).
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import cv2
import numpy as np

from ._image import to_gray

__all__ = ["TextCrop", "extract"]


@dataclasses.dataclass(frozen=True, eq=False)
class TextCrop:
    """One text line, upright, at a fixed height.

    Attributes
    ----------
    image : (height, w, 3) uint8
        The line in colour (BGR; a grey input is repeated), as it looks in the input.
    gray : (height, w) uint8
        The line in grey, dark text on light (inverted when the text was light on dark).
    binary : (height, w) uint8
        Otsu binarisation of ``gray``: 0 ink, 255 background; ink touching the crop's left or
        right edge and lines along its top or bottom edge (a sign's frame) are cleared.
    inverted : bool
        Whether the text was light on dark (``gray`` is then the inverse of the input's grey).
    transform : (2, 3) float64
        Affine map from the input to the crop, in continuous coordinates (a pixel is a unit
        square, as for the region's polygon): ``crop_xy = transform @ (x, y, 1)``.
    words : tuple of (float, float)
        The region's word boxes as column spans ``(x0, x1)`` of the crop, left to right (empty
        when the region has no words): where a recognizer's text may be cut into words.
    """

    image: np.ndarray
    gray: np.ndarray
    binary: np.ndarray
    inverted: bool
    transform: np.ndarray
    words: tuple = ()

    def to_dict(self) -> dict:
        """JSON-ready summary (the arrays are not included)."""
        return {"width": int(self.gray.shape[1]), "height": int(self.gray.shape[0]), "inverted": bool(self.inverted),
                "transform": [[float(v) for v in row] for row in self.transform]}


def _reading_frame(polygon):
    """Start, along and across unit vectors and lengths of a rectangle's reading frame.

    The text runs along the long side, left to right (the along vector points right, within
    90 degrees of +x; upside-down text is not undone); across points down."""
    p = np.asarray(polygon, np.float64).reshape(4, 2)
    e1, e2 = p[1] - p[0], p[3] - p[0]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    along, across = (e1, e2) if l1 >= l2 else (e2, e1)
    length, thick = max(l1, l2), min(l1, l2)
    if along[0] < 0 or (along[0] == 0 and along[1] > 0):
        along = -along
    u = along / length if length > 0 else np.array([1.0, 0.0])
    v = np.array([-u[1], u[0]])  # (u rotated by +90 degrees on screen: down when u points right)
    centre = p.mean(axis=0)
    start = centre - u * length / 2 - v * thick / 2
    return start, u, v, length, thick


def extract(image, region, *, height: int = 32, pad: float = 0.1) -> TextCrop:
    """The line ``region`` of ``image`` as an upright crop ``height`` pixels high.

    Parameters
    ----------
    image : uint8 array
        The image given to ``detect`` (grey, BGR or BGRA).
    region : TextRegion or sequence of 4 (x, y) corners
        A detected region (its ``polygon`` is used) or a rectangle's corners in input pixels.
    height : int
        Crop height in pixels (default 32: the input height of common line recognizers).
    pad : float
        Margin added on every side, as a fraction of the line's height (default 0.1: detection
        boxes already carry ``Config.box_pad``).

    Examples
    --------
    >>> img = np.full((40, 120), 200, np.uint8); img[15:25, 20:100] = 30
    >>> c = extract(img, [(10, 10), (110, 10), (110, 30), (10, 30)], height=24)
    >>> c.gray.shape, c.inverted, int(c.binary[12, 60]), int(c.binary[1, 60])
    ((24, 104), False, 0, 255)
    """
    if isinstance(height, bool) or not isinstance(height, numbers.Integral) or not 8 <= height <= 1024:
        raise ValueError(f"height must be an int in [8, 1024], got {height!r}")
    if isinstance(pad, bool) or not isinstance(pad, numbers.Real) or not 0 <= pad <= 2:
        raise ValueError(f"pad must be a number in [0, 2], got {pad!r}")
    polygon = getattr(region, "polygon", region)
    try:
        poly = np.asarray(polygon, np.float64).reshape(4, 2)
    except (TypeError, ValueError):
        raise ValueError(f"region must be a TextRegion or 4 (x, y) corners, got {region!r:.80}") from None
    if not np.isfinite(poly).all():
        raise ValueError(f"region corners must be finite, got {poly.tolist()}")
    gray_in = to_gray(image)
    colour = image if image.ndim == 3 and image.shape[2] == 3 else cv2.cvtColor(
        gray_in if image.ndim == 2 or image.shape[2] == 1 else image,
        cv2.COLOR_GRAY2BGR if image.ndim == 2 or image.shape[2] == 1 else cv2.COLOR_BGRA2BGR)
    start, u, v, length, thick = _reading_frame(poly)
    thick = max(thick, 1.0)
    margin = pad * thick
    scale = height / (thick + 2 * margin)
    width = max(1, int(math.ceil((length + 2 * margin) * scale)))
    origin = start - u * margin - v * margin
    # crop point = A (p - origin), both in continuous coordinates; OpenCV's warp works on pixel
    # indices (a pixel's centre is at its index): shift by half a pixel on both sides
    A = scale * np.array([u, v])
    M = np.concatenate([A, (-A @ origin)[:, None]], axis=1)
    Mi = M.copy()
    Mi[:, 2] += A @ np.array([0.5, 0.5]) - 0.5
    warp = dict(dsize=(width, height), flags=cv2.INTER_LINEAR if scale >= 1 else cv2.INTER_AREA,
                borderMode=cv2.BORDER_REPLICATE)
    crop = cv2.warpAffine(np.ascontiguousarray(colour), Mi, **warp)
    g = cv2.warpAffine(gray_in, Mi, **warp)
    t, dark_low = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)  # 255 where g > t
    n_high = int(np.count_nonzero(dark_low))
    inverted = n_high < g.size - n_high  # fewer bright pixels: the bright ones are the ink
    if inverted:
        g = 255 - g
    binary = dark_low if not inverted else 255 - dark_low  # 0 ink, 255 background
    spans = []
    for x, y, w, h in getattr(region, "words", ()):  # (a TextRegion's words, in input pixels)
        xs = (M @ np.array([[x, y, 1.0], [x + w, y, 1.0], [x, y + h, 1.0], [x + w, y + h, 1.0]]).T)[0]
        spans.append((float(max(0.0, xs.min())), float(min(width, xs.max()))))
    return TextCrop(image=crop, gray=g, binary=_without_frames(binary), inverted=bool(inverted), transform=M,
                    words=tuple(sorted(spans)))


def _without_frames(binary: np.ndarray) -> np.ndarray:
    """``binary`` (0 ink) without the ink that is not text: components touching the crop's left or
    right edge (a sign's frame, the wall beside it, a cut neighbour) and lines along its top or
    bottom edge (wider than half the crop).  The padding keeps the text itself off the edges."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats((binary == 0).view(np.uint8), connectivity=8)
    if n <= 1:
        return binary
    h, w = binary.shape
    x, y, bw, bh = stats[1:, 0], stats[1:, 1], stats[1:, 2], stats[1:, 3]
    side = (x == 0) | (x + bw == w)
    rule = ((y == 0) | (y + bh == h)) & (bw > w / 2)
    drop = np.flatnonzero(side | rule) + 1
    if drop.size == 0:
        return binary
    out = binary.copy()
    out[np.isin(labels, drop)] = 255
    return out
