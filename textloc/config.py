"""Every parameter of the localizer in one frozen dataclass.

The defaults are the paper's values where the paper gives one (Qazanfari &
Shiri, arXiv 1709.09634, Fig. 6 and eqs. 8-9).  Where it is silent or vague we
chose, and each choice below quotes the measurement behind it: candidate
recall (every candidate passing the region rules counted as a detection, no
SVM) at IoU >= 0.5 and DetEval recall, on the training splits (MSRA-TD500
train + AU-MSTR latin train, 421 images at longest side 640), never on a test
split; ``bench/tune_candidates.py`` prints them.  Choices about the whole detector (SVM included)
quote DetEval F / IoU F on the validation split of the training data
(``textloc.training.validation_split``: 60 MSRA-TD500 + 25 AU-MSTR training
images held out, the rest + ICDAR 2013 born-digital train the SVM), from
``bench/ablation.py`` (table: ``bench/out/ablation.md``; 85 images, so
differences below ~0.02 are noise).  ``Config()`` is the ``"default"``
preset; ``Config.paper()`` the ``"paper"`` preset: one scale, the 9
features, nothing added to the paper.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

from .errors import ConfigError

__all__ = ["Config", "OUTPUT_FIELDS"]

#: Fields that act only after verification (score threshold, NMS, line grouping, box padding)
#: or before the whole pipeline (``max_side``): they do not change what the SVM is trained on,
#: so a model trained under one value serves any other.
OUTPUT_FIELDS = ("score_threshold", "nms", "nms_iou", "nms_contain", "group_lines", "group_gap", "box_pad",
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
        ``"box"`` (a 3x4 mean) keeps thin strokes; ``"morph"`` (grey opening
        then closing with S(3,4)) erases every stroke narrower than 4 px before
        the S(1,5) difference can see it.  Candidate recall at IoU >= 0.5 /
        DetEval recall (one scale): box 0.242 / 0.303, none 0.249 / 0.288,
        morph 0.038 / 0.010.  We keep the smoothing step, as a box mean.
    smooth_size, se_size : (rows, cols)
        S(3,4) and S(1,5) (Fig. 6).  5-fold check (``bench/folds.py``,
        DetEval F / IoU F, with the 21 features: 0.497 / 0.333): S(1,3) 0.470 /
        0.321, S(1,7) 0.475 / 0.311; smoothing S(3,3) 0.480 / 0.306, S(2,3)
        0.490 / 0.324.  The paper's sizes stay.
    close_size : (rows, cols)
        The closing of D "to fill gaps between characters"; size not given in
        the paper.  3x9: 0.242 / 0.303 with 12.5 candidates per image; 1x15
        0.255 / 0.331 (16.3); 3x15 0.247 / 0.337 (11.2); with the three
        scales 3x9 gives 0.378 / 0.414 (19.2) and 3x15 0.368 / 0.414 (17.3).
        With the SVM (validation DetEval F / IoU F) the larger closing pays
        (regions become words and lines rather than characters): one scale,
        9 features: 3x9 0.144 / 0.151, 5x15 0.220 / 0.198; three scales, 21
        features: 3x9 0.354 / 0.244, 5x15 0.390 / 0.242, 5x11 0.371 / 0.244,
        5x21 0.325 / 0.217, 3x15 0.316 / 0.255, 7x15 0.373 / 0.224.  Default
        5x15; the paper preset keeps 3x9 (chosen before the SVM existed).
    first_close_size : (rows, cols) or None
        The closing of D at the first of ``scales`` (full resolution), if
        not ``close_size``.  At full resolution the 5x15 closing merges
        small text lines with the lines above and below (a gap < 5 px);
        the coarser levels need it to join the letters of large text.
        Validation DetEval F / IoU F (with fragment labels, ablation rows
        65 and 80-83): None (5x15) 0.478 / 0.319 (MSRA-TD500 0.453 / 0.398,
        AU-MSTR 0.508 / 0.206); 3x15 0.487 / 0.333 (0.478 / 0.416, 0.496 /
        0.211); 3x11 0.486 / 0.320; 1x15 0.486 / 0.308; 3x19 0.462 / 0.280.
        Default 3x15; the paper preset: None (one closing).
    threshold_mode, threshold_factor : str, float
        The paper thresholds the closed D at "a value between 0.8 and 1.2"
        without saying of what.  We read it as a factor on Otsu's level of D
        (``threshold_mode="otsu"``; ``t = floor(factor * otsu(D))``, mask =
        closed D > t).  ``"mean"`` uses the mean of D instead; D is sparse
        (its mean is 0.1-1.7 on training images) so a factor near 1 keeps
        almost every pixel (0.108 / 0.227, 38 candidates per image); ``"fixed"``
        uses ``threshold_value``.  Otsu factors 0.8, 1.0, 1.2 gave 0.242 / 0.303,
        0.223 / 0.246, 0.212 / 0.220: we use 0.8.  Re-checked 5-fold with the
        stroke-feature default (``bench/folds.py``; 0.515 / 0.350): 0.7
        0.498 / 0.330, 0.9 0.510 / 0.349.
    threshold_value : int or None
        The threshold when ``threshold_mode="fixed"`` (0..255).
    scales : tuple of float
        Image scales searched (1.0 = the input after ``max_side``).  The
        paper uses one scale; its S(1,5) difference only sees strokes
        narrower than 5 px, so larger text is missed.  Adding 1/2 and 1/4
        raised candidate recall from 0.242 / 0.303 to 0.344 / 0.372 and
        0.378 / 0.414 (candidates per image 12.5 -> 17.5 -> 19.2) for 1/3
        more pixels; validation DetEval F / IoU F 0.144 / 0.151 -> 0.295 /
        0.222 (9 features, 3x9).  With 21 features and 5x15: 1, 1/2 gives
        0.324 / 0.270, 1, 1/2, 1/4 0.390 / 0.242, adding 1/8 0.359 / 0.249.
        Tried and not kept: searching the transpose of the image at 1/4 or
        1/2 too (packed with the coarse levels, LH and HL features swapped),
        for MSRA-TD500's vertical Chinese columns (24 of its 233 validation
        boxes, none found): they were found at 1/2 but seldom (detection
        recall on them 0.17), and validation DetEval F / IoU F fell from
        0.487 / 0.333 to 0.467 / 0.318 (1/4) and 0.479 / 0.324 (1/2).
        Structuring elements at other angles were not built: tilted lines
        (10-60 degrees) are found as often as flat ones (MSRA-TD500
        validation, ``bench/orientation.py``: candidate recall 0.545 for 66
        tilted lines against 0.538 for 143 flat ones, detection recall
        0.439 against 0.448, 0.455 and 0.455 with the SVM of 2026-12-15;
        the 1x5 element still sees their strokes and the closing still
        joins their characters); only vertical columns
        are missed (the transposed-level study above).
    pack_levels : bool
        Pack the levels after the first side by side into one image that
        gets one candidate map (one threshold) and one labelling: one
        segment of ``tikernels.candidate_regions`` instead of two (less
        fixed work per image; all passes share one launch either way).
        Candidate recall 0.378 / 0.414 packed vs 0.386 / 0.414 separate;
        5-fold with the stroke-feature default (``bench/folds.py``) packed
        0.515 / 0.350, separate 0.495 / 0.339 (lower in every fold).
    split_close : (rows, cols) or None
        A second, smaller closing of D at scale 1 (the same threshold ``t``:
        thresholding commutes with the closing), whose components are added
        to the candidates.  The main closing merges small text lines with
        their neighbours (lines above and below, a sign's frame): of the
        validation boxes that no component matches at IoU >= 0.5, 92 of 112
        (MSRA-TD500 lines) and 164 of 168 (AU-MSTR words) lie inside a larger
        component (``bench/candidate_misses.py``).  With it,
        candidate recall at IoU >= 0.5 on validation rose (1x9: MSRA 0.442 ->
        0.532, AU 0.173 -> 0.274, candidates per image 12.8 -> 36.3 and
        16.8 -> 39.2) but the SVM and NMS keep pieces
        and blobs alike: validation DetEval F / IoU F (padded default, rows
        58 and 60-62) none 0.456 / 0.281, 1x9 0.452 / 0.268, 1x15 0.449 /
        0.253, 3x15 0.412 / 0.258 (8.1 / 6.8 / 5.1 detections per image
        against 4.0); adding only pieces inside components the region rules
        rejected was worse (1x9 0.391 / 0.243).  5-fold with the
        stroke-feature default (``bench/folds.py``; 0.515 / 0.350): 1x9
        0.489 / 0.340, 1x15 0.467 / 0.317.  Off (None) by default.
        Also tried and not kept: splitting a component (taller than twice
        ``min_height``) at the rows whose mean grey gradient (|dx| + |dy|
        over its mask pixels) is below a factor of the median over its
        rows, each run of text rows >= ``min_height`` becoming a candidate.
        MSRA-TD500 validation candidate recall rose from 0.498 to 0.549
        (factor 0.4; 15.6 -> 18.6 candidates per image) and the SVM of the
        shipped default matched 103 lines instead of 96, but the pieces of
        plates, frames and two-line blocks added false detections (4.7
        instead of 4.0 per image): validation DetEval F / IoU F with the
        SVM retrained, the default then (``min_height`` 6) 0.487 / 0.333, factor 0.3 0.469 /
        0.316, 0.4 0.475 / 0.315, 0.5 0.479 / 0.320.  Splitting only the
        verified regions that way (same SVM) was no better: 0.484 / 0.334
        (factor 0.3), 0.480 / 0.329 (0.4), 0.473 / 0.324 (0.5).
    min_aspect : float
        Keep a region if W/H > ``min_aspect`` (eq. 8, 1.5).  Of the 967
        MSRA-TD500 training lines, 147 have no candidate covering more than
        0.3 of them (the default's candidates, 2026-12-14, scratch count);
        for 27 the best raw component matches the line at IoU >= 0.5 but
        fails this rule (W/H 0.7-1.5: short words), and 83 lie in larger
        components that fail it (text merged with its surroundings).
        Relaxing it still loses (5-fold, ``bench/folds.py``, against 0.515 /
        0.350): 1.2 0.492 / 0.329, 1.0 0.492 / 0.327
        (3.7 and 4.2 detections per image against 3.1); so does adding the
        sub-components of the rejected components above their own Otsu level
        of the closed D (``bench/proto_candidate_variants.py --folds
        rethresh:1.0 rethresh:0.8``, 21 features, against 0.497 / 0.333:
        0.455 / 0.302 and 0.463 / 0.314, lower in every fold).
    min_density : float
        Keep a region if area / (W H) > ``min_density`` (eq. 9, 0.1).
    oriented_rules : bool
        Also keep a component that fails eq. 8 or 9 on its axis-aligned box
        but passes both on its minimum-area rectangle (a tilted line: its
        axis-aligned box is nearly square and mostly empty).  Did not pay on
        validation (default config, DetEval F / IoU F): 0.382 / 0.286 off,
        0.348 / 0.246 on (MSRA part 0.341 -> 0.328; 6.6 instead of 4.0
        detections per image: the components it admits are mostly not
        text); off by default.
    min_height, min_width : int
        Size rule any user needs (not in the paper): components smaller than
        this (in pixels of the scale they were found at) are noise.  Chosen
        by 5-fold cross-validation over the 421 MSRA-TD500 + AU-MSTR
        training images (``bench/folds.py``; the fixed validation split
        alone cannot tell differences below ~0.02): DetEval F / IoU F,
        pooled (std of the five folds' own F ~0.03 / 0.02): h >= 6, w >= 12
        0.484 / 0.319; 7, 14 0.497 / 0.333 (MSRA-TD500 0.467 -> 0.471 /
        0.398 -> 0.411, AU-MSTR 0.494 -> 0.521 / 0.206 -> 0.222; DetEval F
        higher in all five folds, IoU F in four); 8, 12 0.487 / 0.327; 8, 16
        0.491 / 0.334; 8, 20 0.487 / 0.329; 10, 20 0.493 / 0.333.  Default
        7, 14 (3.5 instead of 3.7 detections per image); the paper preset:
        1, 1.  The final report on MSRA-TD500 test, which did not take part
        in the choice, measured 7, 14 at 0.419 / 0.374 against 0.437 /
        0.381 for 6, 12 (``bench/RESULTS.md`` of 2026-12-14T04:32 and
        T05:33, each with its own retrained SVM): on MSRA-TD500 the folds'
        gain was within their noise (+0.004 / +0.013), most of it came from
        AU-MSTR, the training source closest to the robot's door and name
        plates (``../shared/data/README.md``); kept.
    max_height_fraction : float
        Drop regions taller than this fraction of the image height.  5-fold
        check (``bench/folds.py``, DetEval F / IoU F): 0.8 0.497 / 0.333,
        0.5 0.479 / 0.320, 0.3 0.475 / 0.321 (tall components are also
        large text: both lower in every fold for 0.5).  Default 0.8.
    connectivity : {4, 8}
        Connected-component connectivity for labelling.  4-connected: 5-fold
        0.492 / 0.322 against 0.497 / 0.333 (21 features; IoU F higher in
        none of the folds).
    features : {"paper", "extended", "stroke"}
        The verification features (:mod:`textloc.features`): the paper's 9
        DWT moments, or those plus moments of the coefficient magnitudes and
        the component's shape (21, the ``fast`` preset), or those plus 4
        stroke statistics (25, the default: 5-fold DetEval F / IoU F 0.515 /
        0.350 against 0.497 / 0.333 with the 21, higher in 5 of 5 folds on
        both, for ~0.5 ms more per 640-px image).  Validation DetEval F / IoU F, three
        scales: 0.295 / 0.222 -> 0.354 / 0.244 (CV F1 of the SVM 0.800 ->
        0.847); one scale 0.144 / 0.151 -> 0.150 / 0.151.  Every added
        feature has a positive permutation importance (``bench/out/importance.md``).
        The magnitudes' moments come from the same ``dwt_moments`` launch
        (``magnitudes=True``), so the cost over the 9 is small.
    score_threshold : float
        A verified region needs SVM decision value > ``score_threshold``.
        5-fold (``bench/folds.py``, the stroke-feature default's SVM,
        DetEval F / IoU F 0.515 / 0.350 at 0): -0.3 0.497 / 0.335, -0.15
        0.508 / 0.344, 0.15 0.516 / 0.348; with an SVM of the piece labels
        (``textloc.training.label_candidates``, 1000 samples per class;
        0.514 / 0.352 at 0): -0.15 0.515 / 0.352, 0.15 0.515 / 0.352.
    nms : bool
        Apply :func:`textloc.localizer.nms` to the verified regions.
    nms_iou : float
        Regions found at several scales that overlap at IoU >= ``nms_iou``
        keep only the highest-scoring one.  5-fold, as for
        ``score_threshold``: 0.4 0.518 / 0.348, 0.5 0.515 / 0.350, 0.6
        0.513 / 0.347; with the piece-label SVM of 1000 per class 0.4 0.519
        / 0.352, 0.5 0.514 / 0.352, 0.6 0.511 / 0.349.  Over six training
        seeds 0.4 is, paired by seed, +0.004 DetEval F (up at 6 of 6, all of
        it on AU-MSTR: +0.009, MSRA-TD500 0.000) and -0.001 IoU F (down at 5
        of 6): 0.5 stays.
    nms_contain : {"larger", "score", "off"}
        The containment rule of :func:`textloc.localizer.nms`.  ``"larger"``
        keeps a line found at a coarse scale and drops the words inside it,
        which costs IoU F on word-level ground truth (AU-MSTR).  Validation
        DetEval F / IoU F (three scales, 21 features, 5x15): larger 0.390 /
        0.242, score 0.388 / 0.274, off 0.382 / 0.286; duplicate rate 0 for
        all three (NMS at IoU 0.5 alone removes them; without any NMS it is
        0.074).  Default ``"off"``.  Measured again with the shipped default
        and its SVM trained on the training part (validation, DetEval F /
        IoU F, MSRA-TD500 part / AU-MSTR part): off 0.485 / 0.407, 0.496 /
        0.211; larger 0.472 / 0.380, 0.405 / 0.113; score 0.485 / 0.419,
        0.441 / 0.149.  A third of the unmatched MSRA-TD500 detections are
        pieces of a line lying inside another detection, but a rule that
        drops a box inside a larger one only when it is also shorter (< 0.5-0.9
        of that one's height: a fragment, not a word of a line) still lost on
        both sources (0.466-0.471 / 0.367-0.378, 0.408-0.441 / 0.119-0.156),
        and with a higher score required too on AU-MSTR (0.443-0.446 /
        0.155-0.161): the larger box is as often a blob around the line.
    group_lines : bool
        Merge verified regions into text lines (:func:`textloc.localizer.group_lines`):
        regions that overlap vertically by half the smaller height, with
        heights within a factor 2 and a horizontal gap of at most
        ``group_gap`` times the taller height, become one region.  Did not
        pay on validation (three scales, 21 features, 5x15, no containment:
        0.382 / 0.286 without, 0.381 / 0.259 with; gap 0.5, 1, 2 within
        0.01 of each other); with the box padding (rows 58, 63, 64) 0.456 /
        0.281 without, 0.438 / 0.257 (gap 0.5) and 0.437 / 0.248 (gap 1.0)
        with: MSRA-TD500 (line-level ground truth) gains 0.005-0.010 on both,
        AU-MSTR (word-level) loses 0.06 / 0.07-0.08.  Off by default.
    group_gap : float
        See ``group_lines``.
    box_pad : (float, float)
        Each returned region grows by ``box_pad[0]`` times its height at
        both ends along the text and by ``box_pad[1]`` times its height above
        and below (box and polygon, clipped to the image).  A component's box
        hugs the strokes while annotators box text with a margin (DB-style
        detectors "unclip" their regions for the same reason); it acts after
        verification, so it does not change the SVM.  Validation DetEval F /
        IoU F (default config, ablation rows 43 and 56-59): none 0.382 /
        0.286; (0.1, 0.05) 0.442 / 0.278; (0.2, 0.1) 0.461 / 0.273; (0.25,
        0.05) 0.456 / 0.281 (MSRA part 0.341 -> 0.422 / 0.333 -> 0.337, AU
        part 0.432 -> 0.495 / 0.214 -> 0.195); (0.3, 0.05) 0.465 / 0.273.
        Chosen (0.25, 0.05): DetEval F +0.07 on both sources for IoU F
        -0.005.  Re-checked 5-fold with the stroke-feature default (0.515 /
        0.350): (0.3, 0.05) 0.519 / 0.346, (0.2, 0.05) 0.515 / 0.351,
        (0.25, 0.1) 0.526 / 0.343 (DetEval F up, IoU F down in every fold);
        with the piece-label SVM of 1000 per class (0.514 / 0.352) (0.3,
        0.05) 0.516 / 0.348.
        Nor is a learned box worth it: a ridge regression of the four edge
        offsets (relative to the height) from the 25 features, the level,
        the log height and aspect and the vertical position, fitted per fold
        on the candidates within IoU 0.3 of a ground-truth box (scratch
        prototype, 2026-12-14), explained 0.2-17% of the offsets' variance
        per edge and read 0.459-0.476 / 0.352-0.356 in place of the padding
        (0.486-0.494 / 0.346-0.349 with 0.15 along added): the median ideal
        offsets are what the padding already adds across the text
        (0.05 h) and half of it along (0.1 h).
        The paper preset: (0, 0).
    max_side : int or None
        Images whose longest side exceeds it are downscaled before detection
        (boxes are returned in input pixels; ``None``: never).  The default
        preset's 800 was chosen by a 5-fold check over the native training
        photos (421 MSRA-TD500 + AU-MSTR ``train`` images, longest side
        510-2340 px, median 1600; SVMs trained at 640 as shipped; pooled
        DetEval F / IoU F; ``bench/working_side.py``):
        native 0.477 / 0.318 (MSRA-TD500 0.440 / 0.354, AU-MSTR 0.525 /
        0.256), 640 0.495 / 0.333 (0.469 / 0.408, 0.519 / 0.225), 720 0.499 /
        0.344, 800 0.504 / 0.343 (0.478 / 0.400, 0.528 / 0.257; above native
        in 4 folds of 5 on both measures), 960 0.499 / 0.341, 1280 0.491 /
        0.330, 480 0.459 / 0.279; at full resolution a photo also takes two
        to three times as long.  Re-run with the SVMs of 2026-12-15 (piece
        labels, all text candidates): native 0.507 / 0.352, 480 0.476 /
        0.291, 640 0.525 / 0.352, 720 0.535 / 0.364, 800 0.519 / 0.365, 960
        0.532 / 0.374, 1280 0.518 / 0.363: 640-1280 within 0.02 of each
        other with no trend (one draw of the fold SVMs), so 800 stays.
        Inputs of at most 800 px (a 640x480 camera frame, MSRA-TD500 at 640)
        are unchanged.  The paper preset: ``None``
        (the paper does not resize).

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
                    first_close_size=None, features="paper", nms=False, box_pad=(0.0, 0.0), max_side=None)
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
