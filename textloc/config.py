"""Every parameter of the localizer in one frozen dataclass.

The defaults are the paper's values where the paper gives one (Qazanfari &
Shiri, arXiv 1709.09634, Fig. 6 and eqs. 8-9).  Where it is silent or vague
we chose, on the training splits only (never a test split); each parameter
names the study in ``docs/studies/`` that holds the measurements.
``Config()`` is the ``"default"`` preset; ``Config.paper()`` the ``"paper"``
preset: one scale, the 9 features, nothing added to the paper; the
``"fast"`` preset is ``Config(features="extended")`` (:mod:`textloc.presets`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers

from .errors import ConfigError

__all__ = ["Config", "OUTPUT_FIELDS"]

#: Fields that act only after verification (score threshold, NMS, line grouping, box padding,
#: lines and words) or before the whole pipeline (``max_side``): they do not change what the SVM
#: is trained on, so a model trained under one value serves any other.
OUTPUT_FIELDS = ("score_threshold", "nms", "nms_iou", "nms_contain", "group_lines", "group_gap", "box_pad",
                 "lines", "line_plate_ratio", "line_plate_cover", "line_block_cover", "line_bands", "word_gap", "word_min_gap", "word_pad",
                 "max_side")

_SMOOTH = ("box", "morph", "none")
_MODES = ("otsu", "mean", "fixed")
_FEATURES = ("paper", "extended", "stroke")
_CONTAIN = ("larger", "score", "off")


def _pair(value, name, *, none_ok=False):
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) and 1 <= v <= 255 for v in value)
    )
    if not ok:
        raise ConfigError(f"{name} must be {'None or ' if none_ok else ''}a tuple (rows, cols) of ints in [1, 255], "
                          f"got {value!r}")


def _number(value, name, lo, hi=math.inf, *, lo_open=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value < lo or (lo_open and value == lo) or value > hi:
        bound = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
        raise ConfigError(f"{name} must be in {bound}, got {value!r}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Config:
    """Parameters of candidate extraction (§III-A) and verification (§III-B).

    Parameters
    ----------
    smooth : {"box", "morph", "none"}
        The paper's "smoothing with S(3,4)" (Fig. 6), operator unspecified.
        Default ``"box"`` (a 3x4 mean): a grey opening then closing
        (``"morph"``) erases every stroke narrower than 4 px before the S(1,5)
        difference can see it.  Chosen by docs/studies/candidates.md.
    smooth_size, se_size : (rows, cols)
        S(3,4) and S(1,5) (Fig. 6), the paper's sizes; other sizes were lower.
        See docs/studies/candidates.md.
    close_size : (rows, cols)
        The closing of D "to fill gaps between characters" (size not in the
        paper), at every scale, or at every scale after the first when
        ``first_close_size`` is set.  Default 5x15: with the SVM the larger closing pays (regions
        become words and lines, not characters); the paper preset keeps 3x9.
        Chosen by docs/studies/candidates.md.
    first_close_size : (rows, cols) or None
        The closing of D at the first of ``scales`` (full resolution), if not
        ``close_size``.  Default 3x15: at full resolution 5x15 merges small
        text lines with the lines above and below; the paper preset: None.
        Chosen by docs/studies/candidates.md.
    threshold_mode, threshold_factor : str, float
        The paper thresholds the closed D at "a value between 0.8 and 1.2"
        without saying of what.  ``"otsu"`` (default): ``t = floor(factor *
        otsu(D))``, mask = closed D > t; ``"mean"``: a factor of the mean of D
        (D is sparse, so a factor near 1 keeps almost every pixel);
        ``"fixed"``: ``threshold_value``.  Default factor 0.8, the best of the
        paper's range.  Chosen by docs/studies/candidates.md.
    threshold_value : int or None
        The threshold when ``threshold_mode="fixed"`` (0..255).
    scales : tuple of float
        Image scales searched (1.0 = the input after ``max_side``).  Default
        (1, 1/2, 1/4): the S(1,5) difference only sees strokes narrower than
        5 px, so one scale misses larger text; the paper preset: (1,).
        Chosen by docs/studies/candidates.md (vertical text and tilted lines:
        docs/studies/orientation.md).
    pack_levels : bool
        Pack the levels after the first side by side into one image that gets
        one candidate map (one threshold) and one labelling: one segment of
        ``tikernels.candidate_regions`` instead of two (less fixed work per
        image).  Default True, also the more accurate.  See
        docs/studies/candidates.md.
    split_close : (rows, cols) or None
        A second, smaller closing of D at scale 1 (the same threshold ``t``:
        thresholding commutes with the closing), whose components are added
        to the candidates: lines the main closing merged with their
        neighbours.  Default None: it raises candidate recall but the SVM
        keeps pieces and blobs alike.  See docs/studies/candidates.md.
    mser_scale : float or None
        A second candidate source: maximally stable extremal regions (MSER,
        both polarities) of the input at this scale, grouped into text lines
        by height and spacing (:func:`textloc.candidates.mser_lines`), added
        to the morphological candidates before the region rules and the SVM.
        They do not depend on the global threshold, so they separate lines
        the closing merges with their neighbours or with clutter.  Default
        None (off): retrained for it, 0.5 gains +0.021 DetEval F and +0.026
        IoU F (5-fold, pooled; up on each source), as 1.0 does, but MSER
        alone takes 3.5-7.6 ms at 0.5 (14-19 ms at 1.0), beyond the time
        budget; the shipped SVM is trained without it.  See
        docs/studies/mser-candidates.md.
    min_aspect : float
        Keep a region if W/H > ``min_aspect`` (eq. 8, default 1.5, the
        paper's); relaxing it loses.  See docs/studies/candidates.md.
    min_density : float
        Keep a region if area / (W H) > ``min_density`` (eq. 9, default 0.1,
        the paper's).  See docs/studies/candidates.md.
    oriented_rules : bool
        Also keep a component that fails eq. 8 or 9 on its axis-aligned box
        but passes both on its minimum-area rectangle (a tilted line: its
        axis-aligned box is nearly square and mostly empty).  Default False:
        the components it admits are mostly not text.  See
        docs/studies/candidates.md.
    min_height, min_width : int
        Size rule any user needs (not in the paper): components smaller than
        this (in pixels of the scale they were found at) are noise.  Default
        7, 14; the paper preset: 1, 1.  Chosen by docs/studies/folds.md (see
        docs/studies/candidates.md).
    max_height_fraction : float
        Drop regions taller than this fraction of the image height.  Default
        0.8: lower values also drop large text.  See
        docs/studies/candidates.md.
    connectivity : {4, 8}
        Connected-component connectivity for labelling.  Default 8 (4 was
        lower).  See docs/studies/candidates.md.
    features : {"paper", "extended", "stroke"}
        The verification features (:mod:`textloc.features`): the paper's 9
        DWT moments; those plus moments of the coefficient magnitudes and the
        component's shape (21, the ``fast`` preset); or those plus 4 stroke
        statistics (25, the default: the most accurate on the training data,
        for ~0.5 ms more per 640-px image).  Chosen by docs/studies/features.md.
    score_threshold : float
        A verified region needs SVM decision value > ``score_threshold``.
        Default 0 (other values were not better).  See
        docs/studies/output-stage.md.
    nms : bool
        Apply :func:`textloc.localizer.nms` to the verified regions (default
        True: regions found at several scales duplicate without it).
    nms_iou : float
        Regions that overlap at IoU >= ``nms_iou`` keep only the
        highest-scoring one.  Default 0.5 (0.4 gains only on AU-MSTR's
        DetEval F).  Chosen by docs/studies/output-stage.md.
    nms_contain : {"larger", "score", "off"}
        The containment rule of :func:`textloc.localizer.nms`.  ``"larger"``
        keeps a line found at a coarse scale and drops the words inside it,
        which costs IoU F on word-level ground truth.  Default ``"off"``.
        Chosen by docs/studies/output-stage.md.
    group_lines : bool
        Merge verified regions into text lines (:func:`textloc.localizer.group_lines`):
        regions that overlap vertically by half the smaller height, with
        heights within a factor 2 and a horizontal gap of at most
        ``group_gap`` times the taller height, become one region.  Default
        False: it gains on line-level ground truth (MSRA-TD500) less than it
        loses on word-level (AU-MSTR).  See docs/studies/output-stage.md.
    group_gap : float
        See ``group_lines``.
    box_pad : (float, float)
        Each returned region grows by ``box_pad[0]`` times its height at
        both ends along the text and by ``box_pad[1]`` times its height above
        and below (box and polygon, clipped to the image): a component's box
        hugs the strokes while annotators box text with a margin.  Acts after
        verification, so it does not change the SVM.  Default (0.25, 0.05);
        the paper preset: (0, 0).  Chosen by docs/studies/output-stage.md.
    lines : bool
        Resolve nested verified regions into text lines
        (:func:`textloc.layout.resolve_lines`: a word inside its line, a plate
        around a line, a block of full lines), so that no region lies inside
        another and a reader sees each text once.  Default True; the paper
        preset: False (its one scale gives disjoint components).  Chosen by
        docs/studies/lines-and-words.md.
    line_plate_ratio, line_plate_cover, line_block_cover : float
        The rules of ``lines`` (:func:`textloc.layout.resolve_lines`'s
        ``blob_ratio``, ``cover`` and ``block_cover``): a region more than
        ``line_plate_ratio`` times as tall as the one row of regions inside
        it, which spans ``line_plate_cover`` of its width, is a plate around
        that line; a region holding two or more rows that each span
        ``line_block_cover`` of its width is a block of lines.  Default 1.5,
        0.6, 0.5.  Chosen by docs/studies/lines-and-words.md.
    line_bands : bool
        A block whose rows do not all span ``line_block_cover`` of it (a door
        plate's lines of unequal length) is cut into rows, each as wide as the
        ink of its words, instead of being one line that a recognizer cannot
        read.  Default True.  Chosen by docs/studies/lines-and-words.md.
    word_gap, word_min_gap : float
        A line's words (:func:`textloc.layout.split_words`) are cut at gaps
        of its binarised column profile wider than ``word_gap`` times the
        line's median gap and ``word_min_gap`` times its height.  Default
        2.0, 0.1.  Chosen by docs/studies/lines-and-words.md.
    word_pad : (float, float)
        Each word box grows by ``word_pad[0]`` times the line's height at both
        ends and ``word_pad[1]`` times it above and below, as ``box_pad`` does
        for lines.  Default (0.1, 0.05).  Chosen by
        docs/studies/lines-and-words.md.
    max_side : int or None
        Images whose longest side exceeds it are downscaled before detection
        (boxes are returned in input pixels; ``None``: never).  Default 800:
        more accurate than full resolution on the training photos, and two to
        three times faster; inputs of at most 800 px (a 640x480 camera frame)
        are unchanged.  The paper preset: ``None`` (the paper does not
        resize).  Chosen by docs/studies/working-side.md.

    Examples
    --------
    >>> Config().se_size
    (1, 5)
    >>> Config(threshold_mode="x")
    Traceback (most recent call last):
    ...
    textloc.errors.ConfigError: unsupported threshold_mode, got 'x' (accepted: 'otsu', 'mean', 'fixed')
    """

    smooth: str = "box"
    smooth_size: tuple = (3, 4)
    se_size: tuple = (1, 5)
    close_size: tuple = (5, 15)
    first_close_size: "tuple | None" = (3, 15)
    threshold_mode: str = "otsu"
    threshold_factor: float = 0.8
    threshold_value: "int | None" = None
    scales: tuple = (1.0, 0.5, 0.25)
    pack_levels: bool = True
    split_close: "tuple | None" = None
    mser_scale: "float | None" = None
    min_aspect: float = 1.5
    min_density: float = 0.1
    oriented_rules: bool = False
    min_height: int = 7
    min_width: int = 14
    max_height_fraction: float = 0.8
    connectivity: int = 8
    features: str = "stroke"
    score_threshold: float = 0.0
    nms: bool = True
    nms_iou: float = 0.5
    nms_contain: str = "off"
    group_lines: bool = False
    group_gap: float = 1.0
    box_pad: tuple = (0.25, 0.05)
    lines: bool = True
    line_plate_ratio: float = 1.5
    line_plate_cover: float = 0.6
    line_block_cover: float = 0.5
    line_bands: bool = True
    word_gap: float = 2.0
    word_min_gap: float = 0.1
    word_pad: tuple = (0.1, 0.05)
    max_side: "int | None" = 800

    def __post_init__(self):
        if self.smooth not in _SMOOTH:
            raise ConfigError(f"unsupported smooth, got {self.smooth!r} (accepted: {', '.join(map(repr, _SMOOTH))})")
        for name in ("smooth_size", "se_size", "close_size"):
            _pair(getattr(self, name), name)
        if self.threshold_mode not in _MODES:
            raise ConfigError(
                f"unsupported threshold_mode, got {self.threshold_mode!r} (accepted: {', '.join(map(repr, _MODES))})"
            )
        _number(self.threshold_factor, "threshold_factor", 0.0, 64.0)
        if self.threshold_mode == "fixed":
            tv = self.threshold_value
            if isinstance(tv, bool) or not isinstance(tv, numbers.Integral) or not 0 <= tv <= 255:
                raise ConfigError(f"threshold_value must be an int in [0, 255] when threshold_mode='fixed', got {tv!r}")
        elif self.threshold_value is not None:
            raise ConfigError(
                f"threshold_value is only used with threshold_mode='fixed', got {self.threshold_value!r} "
                f"with threshold_mode={self.threshold_mode!r}"
            )
        if not isinstance(self.scales, tuple) or not self.scales:
            raise ConfigError(f"scales must be a non-empty tuple of numbers in (0, 1], got {self.scales!r}")
        for s in self.scales:
            _number(s, "scales", 0.0, 1.0, lo_open=True)
        for name in ("first_close_size", "split_close"):
            if getattr(self, name) is not None:
                _pair(getattr(self, name), name, none_ok=True)
        if self.mser_scale is not None:
            _number(self.mser_scale, "mser_scale", 0.0, 1.0, lo_open=True)
        if not isinstance(self.pack_levels, bool):
            raise ConfigError(f"pack_levels must be a bool, got {self.pack_levels!r}")
        _number(self.min_aspect, "min_aspect", 0.0)
        if not isinstance(self.oriented_rules, bool):
            raise ConfigError(f"oriented_rules must be a bool, got {self.oriented_rules!r}")
        _number(self.min_density, "min_density", 0.0, 1.0)
        for name in ("min_height", "min_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
                raise ConfigError(f"{name} must be an int >= 1, got {v!r}")
        _number(self.max_height_fraction, "max_height_fraction", 0.0, 1.0, lo_open=True)
        if self.connectivity not in (4, 8) or isinstance(self.connectivity, bool):
            raise ConfigError(f"connectivity must be 4 or 8, got {self.connectivity!r}")
        if self.features not in _FEATURES:
            raise ConfigError(
                f"unsupported features, got {self.features!r} (accepted: {', '.join(map(repr, _FEATURES))})"
            )
        _number(self.score_threshold, "score_threshold", -math.inf)
        if not isinstance(self.nms, bool):
            raise ConfigError(f"nms must be a bool, got {self.nms!r}")
        _number(self.nms_iou, "nms_iou", 0.0, 1.0, lo_open=True)
        if self.nms_contain not in _CONTAIN:
            raise ConfigError(
                f"unsupported nms_contain, got {self.nms_contain!r} (accepted: {', '.join(map(repr, _CONTAIN))})"
            )
        if not isinstance(self.group_lines, bool):
            raise ConfigError(f"group_lines must be a bool, got {self.group_lines!r}")
        _number(self.group_gap, "group_gap", 0.0, 100.0)
        if not isinstance(self.box_pad, tuple) or len(self.box_pad) != 2:
            raise ConfigError(f"box_pad must be a tuple (along, across) of numbers in [0, 2], got {self.box_pad!r}")
        for v in self.box_pad:
            _number(v, "box_pad", 0.0, 2.0)
        if not isinstance(self.lines, bool):
            raise ConfigError(f"lines must be a bool, got {self.lines!r}")
        _number(self.line_plate_ratio, "line_plate_ratio", 1.0, 100.0)
        _number(self.line_plate_cover, "line_plate_cover", 0.0, 1.0)
        _number(self.line_block_cover, "line_block_cover", 0.0, 2.0)
        if not isinstance(self.line_bands, bool):
            raise ConfigError(f"line_bands must be a bool, got {self.line_bands!r}")
        _number(self.word_gap, "word_gap", 0.0, 100.0)
        _number(self.word_min_gap, "word_min_gap", 0.0, 100.0)
        if not isinstance(self.word_pad, tuple) or len(self.word_pad) != 2:
            raise ConfigError(f"word_pad must be a tuple (along, across) of numbers in [0, 2], got {self.word_pad!r}")
        for v in self.word_pad:
            _number(v, "word_pad", 0.0, 2.0)
        if self.max_side is not None:
            if isinstance(self.max_side, bool) or not isinstance(self.max_side, numbers.Integral) or self.max_side < 16:
                raise ConfigError(f"max_side must be None or an int >= 16, got {self.max_side!r}")

    @classmethod
    def paper(cls, **overrides) -> "Config":
        """The paper's method with nothing added (the ``"paper"`` preset).

        One scale, the 9 DWT moment features, no size rule beyond 1 px, no
        NMS (one scale gives disjoint components), no box padding, no
        downscaling of large inputs (``max_side=None``), the closing 3x9 chosen
        by candidate recall before the SVM (see ``close_size``).  Where the
        paper is silent it keeps our reading: a 3x4 box mean for "smoothing
        with S(3,4)" and ``T = floor(0.8 * Otsu(D))`` for "a value between
        0.8 and 1.2" (see ``smooth`` and ``threshold_mode``).
        """
        base = dict(scales=(1.0,), min_height=1, min_width=1, max_height_fraction=1.0, close_size=(3, 9),
                    first_close_size=None, features="paper", nms=False, box_pad=(0.0, 0.0), lines=False,
                    max_side=None)
        base.update(overrides)
        return cls(**base)

    def training_dict(self) -> dict:
        """:meth:`to_dict` without :data:`OUTPUT_FIELDS`: what a model's training depends on.

        >>> Config().training_dict() == Config(box_pad=(0.0, 0.0), nms=False).training_dict()
        True
        """
        return {k: v for k, v in self.to_dict().items() if k not in OUTPUT_FIELDS}

    def to_dict(self) -> dict:
        """JSON-ready dict (tuples become lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown Config keys {unknown}; accepted: {sorted(names)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
