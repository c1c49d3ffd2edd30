"""Every parameter of the localizer in one frozen dataclass.

The defaults are the paper's values where the paper gives one (Qazanfari &
Shiri, arXiv 1709.09634, Fig. 6 and eqs. 8-9).  Where it is silent or vague we
chose, and each choice below quotes the measurement behind it: candidate
recall (every candidate passing the region rules counted as a detection, no
SVM) at IoU >= 0.5 and DetEval recall, on the training splits (MSRA-TD500
train + AU-MSTR latin train, 421 images at longest side 640), never on a test
split; ``bench/tune_candidates.py`` prints them.  ``Config.paper()`` gives the single-scale variant with
nothing added to the paper.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

__all__ = ["Config"]

_SMOOTH = ("box", "morph", "none")
_MODES = ("otsu", "mean", "fixed")


def _pair(value, name):
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) and 1 <= v <= 255 for v in value)
    )
    if not ok:
        raise ValueError(f"{name} must be a tuple (rows, cols) of ints in [1, 255], got {value!r}")


def _number(value, name, lo, hi=math.inf, *, lo_open=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value < lo or (lo_open and value == lo) or value > hi:
        bound = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
        raise ValueError(f"{name} must be in {bound}, got {value!r}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Config:
    """Parameters of candidate extraction (§III-A) and verification (§III-B).

    Parameters
    ----------
    smooth : {"box", "morph", "none"}
        The paper's "smoothing with S(3,4)" (Fig. 6), operator unspecified.
        ``"box"`` (a 3x4 mean) keeps thin strokes; ``"morph"`` (grey opening
        then closing with S(3,4)) erases every stroke narrower than 4 px before
        the S(1,5) difference can see it.  Candidate recall at IoU >= 0.5 /
        DetEval recall (one scale): box 0.242 / 0.303, none 0.249 / 0.288,
        morph 0.038 / 0.010.  We keep the smoothing step, as a box mean.
    smooth_size, se_size : (rows, cols)
        S(3,4) and S(1,5) (Fig. 6).
    close_size : (rows, cols)
        The closing of D "to fill gaps between characters"; size not given in
        the paper.  3x9: 0.242 / 0.303 with 12.5 candidates per image; 1x15
        0.255 / 0.331 (16.3); 3x15 0.247 / 0.337 (11.2); with the three
        scales 3x9 gives 0.378 / 0.414 (19.2) and 3x15 0.368 / 0.414 (17.3):
        3x9 for the better IoU recall.
    threshold_mode, threshold_factor : str, float
        The paper thresholds the closed D at "a value between 0.8 and 1.2"
        without saying of what.  We read it as a factor on Otsu's level of D
        (``threshold_mode="otsu"``; ``t = floor(factor * otsu(D))``, mask =
        closed D > t).  ``"mean"`` uses the mean of D instead; D is sparse
        (its mean is 0.1-1.7 on training images) so a factor near 1 keeps
        almost every pixel (0.108 / 0.227, 38 candidates per image); ``"fixed"``
        uses ``threshold_value``.  Otsu factors 0.8, 1.0, 1.2 gave 0.242 / 0.303,
        0.223 / 0.246, 0.212 / 0.220: we use 0.8.
    threshold_value : int or None
        The threshold when ``threshold_mode="fixed"`` (0..255).
    scales : tuple of float
        Image scales searched (1.0 = the input after ``max_side``).  The
        paper uses one scale; its S(1,5) difference only sees strokes
        narrower than 5 px, so larger text is missed.  Adding 1/2 and 1/4
        raised candidate recall from 0.242 / 0.303 to 0.344 / 0.372 and
        0.378 / 0.414 (candidates per image 12.5 -> 17.5 -> 19.2) for 1/3
        more pixels.
    pack_levels : bool
        Pack the levels after the first side by side into one image that
        gets one candidate map (one threshold) and one labelling: two kernel
        launches fewer (each costs ~0.2-0.4 ms of Python-side overhead).
        Candidate recall 0.378 / 0.414 packed vs 0.386 / 0.414 separate.
    min_aspect : float
        Keep a region if W/H > ``min_aspect`` (eq. 8, 1.5).
    min_density : float
        Keep a region if area / (W H) > ``min_density`` (eq. 9, 0.1).
    min_height, min_width : int
        Size rule any user needs (not in the paper): components smaller than
        this (in pixels of the scale they were found at) are noise.
    max_height_fraction : float
        Drop regions taller than this fraction of the image height.
    connectivity : {4, 8}
        Connected-component connectivity for labelling.
    score_threshold : float
        A verified region needs SVM decision value > ``score_threshold``.
    nms_iou : float
        Regions found at several scales that overlap at IoU >= ``nms_iou``
        keep only the highest-scoring one.
    max_side : int or None
        If set, images whose longest side exceeds it are downscaled before
        detection (boxes are returned in input pixels).

    Examples
    --------
    >>> Config().se_size
    (1, 5)
    >>> Config(threshold_mode="x")
    Traceback (most recent call last):
    ...
    ValueError: unsupported threshold_mode, got 'x' (accepted: 'otsu', 'mean', 'fixed')
    """

    smooth: str = "box"
    smooth_size: tuple = (3, 4)
    se_size: tuple = (1, 5)
    close_size: tuple = (3, 9)
    threshold_mode: str = "otsu"
    threshold_factor: float = 0.8
    threshold_value: "int | None" = None
    scales: tuple = (1.0, 0.5, 0.25)
    pack_levels: bool = True
    min_aspect: float = 1.5
    min_density: float = 0.1
    min_height: int = 6
    min_width: int = 12
    max_height_fraction: float = 0.8
    connectivity: int = 8
    score_threshold: float = 0.0
    nms_iou: float = 0.5
    max_side: "int | None" = None

    def __post_init__(self):
        if self.smooth not in _SMOOTH:
            raise ValueError(f"unsupported smooth, got {self.smooth!r} (accepted: {', '.join(map(repr, _SMOOTH))})")
        for name in ("smooth_size", "se_size", "close_size"):
            _pair(getattr(self, name), name)
        if self.threshold_mode not in _MODES:
            raise ValueError(
                f"unsupported threshold_mode, got {self.threshold_mode!r} (accepted: {', '.join(map(repr, _MODES))})"
            )
        _number(self.threshold_factor, "threshold_factor", 0.0, 64.0)
        if self.threshold_mode == "fixed":
            tv = self.threshold_value
            if isinstance(tv, bool) or not isinstance(tv, numbers.Integral) or not 0 <= tv <= 255:
                raise ValueError(f"threshold_value must be an int in [0, 255] when threshold_mode='fixed', got {tv!r}")
        elif self.threshold_value is not None:
            raise ValueError(
                f"threshold_value is only used with threshold_mode='fixed', got {self.threshold_value!r} "
                f"with threshold_mode={self.threshold_mode!r}"
            )
        if not isinstance(self.scales, tuple) or not self.scales:
            raise ValueError(f"scales must be a non-empty tuple of numbers in (0, 1], got {self.scales!r}")
        for s in self.scales:
            _number(s, "scales", 0.0, 1.0, lo_open=True)
        if not isinstance(self.pack_levels, bool):
            raise ValueError(f"pack_levels must be a bool, got {self.pack_levels!r}")
        _number(self.min_aspect, "min_aspect", 0.0)
        _number(self.min_density, "min_density", 0.0, 1.0)
        for name in ("min_height", "min_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        _number(self.max_height_fraction, "max_height_fraction", 0.0, 1.0, lo_open=True)
        if self.connectivity not in (4, 8) or isinstance(self.connectivity, bool):
            raise ValueError(f"connectivity must be 4 or 8, got {self.connectivity!r}")
        _number(self.score_threshold, "score_threshold", -math.inf)
        _number(self.nms_iou, "nms_iou", 0.0, 1.0, lo_open=True)
        if self.max_side is not None:
            if isinstance(self.max_side, bool) or not isinstance(self.max_side, numbers.Integral) or self.max_side < 16:
                raise ValueError(f"max_side must be None or an int >= 16, got {self.max_side!r}")

    @classmethod
    def paper(cls, **overrides) -> "Config":
        """The paper's method with nothing added: one scale, no size rules beyond 1 px."""
        base = dict(scales=(1.0,), min_height=1, min_width=1, max_height_fraction=1.0)
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict:
        """JSON-ready dict (tuples become lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown Config keys {unknown}; accepted: {sorted(names)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
