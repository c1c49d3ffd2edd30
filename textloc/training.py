"""Training the verification SVM on annotated datasets (``textloc train``).

1. Every training image is read, downscaled to ``max_side`` (the resolution
   ``detect`` runs at) and its candidates are extracted with the detection
   :class:`~textloc.config.Config`, so the SVM sees exactly what it will judge.
2. Each candidate is labelled by its overlap with the ground truth (the rule
   of :func:`label_candidates`): text if at least ``POSITIVE_COVER`` of its box
   lies inside annotated text, non-text if less than ``NEGATIVE_COVER`` lies
   inside text or don't-care regions, otherwise (ambiguous) it is not used.
   Annotations are rasterised as their polygons (MSRA-TD500 lines are
   rotated), so "inside" is counted in pixels.  A box with little text in
   much background is a false alarm under both protocols (DetEval wants
   40 % of a detection on text), so it is learnt as non-text.  A text box
   whose short side is less than ``MIN_EXTENT`` (0.4) times the height of the
   text it covers (a piece of a character or line) is non-text too.  For the
   default and fast presets a text box that, padded as ``detect`` pads it,
   covers less than 0.2 of every ground-truth box (a piece of a word or line)
   is non-text as well (``--min-complete``).  ``textloc train --preset
   paper`` uses the plain cover rule (``--min-extent 0``), as its shipped
   model was trained (``textloc.presets.TRAINING_OPTIONS``).
3. Classes are balanced by sampling the larger class down to the smaller one
   (seeded), capped at ``max_per_class`` samples each: the number of support
   vectors grows with the training set.  The default and fast presets' cap
   (4000) is above their 2801 text candidates, so all of them are used.
   Synthetic hard negatives (:func:`synthetic_negatives`: grilles, stripes,
   gratings, checkerboards, dot and window grids on textured walls; no text)
   fill up to ``synthetic_share`` of the non-text quota: regular man-made
   patterns pass the region rules and look like text to DWT moments, and the
   photographs hold too few of them.
4. ``C`` and ``gamma`` are chosen by grouped, stratified k-fold
   cross-validation (folds never split an image's candidates) on F1, and the
   best setting is refitted on all balanced samples.
5. A calibrated score: Platt scaling (:func:`platt_scaling`) of the
   out-of-fold decision values of the balanced samples (the same folds),
   its intercept then moved from their prior (one half) to the text share
   of the real labelled candidates (``(n_text + 1) / (n + 2)``), is stored in the model
   (:meth:`textloc.model.SVMModel.probability`, ``TextRegion.probability``).

Measurements: the labels, sampling, training data, C / gamma and
hard-negative mining (``hard_negative_share`` stays 0) in
docs/studies/training-labels.md; the training seed in
docs/studies/seed-spread.md; the calibration in docs/studies/calibration.md.
"""

from __future__ import annotations

import dataclasses
import math
import time

import cv2
import numpy as np

from ._image import fit_max_side
from ._ops import get_ops
from ._progress import progress
from .candidates import extract_candidates
from .config import Config
from .datasets import natural_key
from .features import FEATURE_SETS, FEATURE_VERSION, feature_names
from .classifier import TextClassifier
from .model import logistic
from .presets import MIN_EXTENT, NEGATIVE_COVER, POSITIVE_COVER  # (the labelling rule's defaults)

__all__ = ["gt_cover", "POSITIVE_COVER", "NEGATIVE_COVER", "MIN_EXTENT", "VALIDATION_EVERY", "TrainingSet", "TrainingSummary",
           "label_candidates", "validation_split", "collect", "collect_images", "synthetic_negatives",
           "collect_synthetic", "platt_scaling", "train"]


#: Every ``VALIDATION_EVERY``-th image of a training split is held out by :func:`validation_split`.
VALIDATION_EVERY = 5

C_GRID = (0.3, 1.0, 3.0, 10.0)
GAMMA_GRID = (0.03, 0.1, 0.3, 1.0)


@dataclasses.dataclass(frozen=True)
class TrainingSet:
    """Labelled candidate features: ``X`` (n, k) of the config's feature set, ``y`` (n,) 0/1, ``groups`` image index."""

    X: np.ndarray
    y: np.ndarray
    groups: np.ndarray
    n_images: int
    n_ambiguous: int


@dataclasses.dataclass(frozen=True)
class TrainingSummary:
    n_images: int
    n_positive: int
    n_negative: int
    n_synthetic: int
    n_ambiguous: int
    n_used_per_class: int
    best_C: float
    best_gamma: float
    cv_f1_mean: float
    cv_f1_std: float
    cv_results: tuple
    n_support: int
    train_accuracy: float
    seconds: float
    calibration: "dict | None" = None

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["cv_results"] = [dict(r) for r in self.cv_results]
        return d


def validation_split(samples, *, every: int = VALIDATION_EVERY):
    """The fixed validation split of one dataset's training samples: ``(train, validation)``.

    The samples are put in natural order of their image names (the order
    :func:`textloc.datasets.read_dataset` returns) and every image whose index
    ``% every == 0`` is held out for validation; the rest is for training.
    ``bench/studies/ablation.py`` applies it to MSRA-TD500 ``train`` (300 images ->
    240 train / 60 validation) and AU-MSTR latin ``train`` (121 -> 96 / 25);
    ICDAR 2013 born-digital (caption text, not the robot's case) is used for
    training only.  No test split is ever used for tuning.

    Examples
    --------
    >>> from textloc.datasets import Sample
    >>> s = [Sample(image=f"img_{i}.jpg", boxes=[]) for i in (10, 2, 1, 3, 4, 5)]
    >>> tr, va = validation_split(s)
    >>> [x.name for x in va], len(tr)
    (['img_1.jpg', 'img_10.jpg'], 4)
    """
    if isinstance(every, bool) or not isinstance(every, int) or every < 2:
        raise ValueError(f"every must be an int >= 2, got {every!r}")
    ordered = sorted(samples, key=lambda s: natural_key(s.name))
    val = [s for i, s in enumerate(ordered) if i % every == 0]
    train = [s for i, s in enumerate(ordered) if i % every != 0]
    return train, val


def _masks(sample, shape, scale):
    """Rasterised text and don't-care masks of one sample at ``scale``, and the text height maps.

    ``height[0]`` holds, on each text pixel, the height of the annotated text
    there: the short side of its quadrilateral (the larger one where two
    overlap), 0 elsewhere; ``height[1]`` the height of its axis-aligned box.
    """
    text = np.zeros(shape, np.uint8)
    dc = np.zeros(shape, np.uint8)
    height = np.zeros((2,) + tuple(shape), np.float32)
    polys = []
    for quad, care in zip(sample.quads, sample.dont_care):
        q = np.asarray(quad, np.float64) * scale
        pts = np.round(q).astype(np.int32)
        cv2.fillPoly(dc if care else text, [pts], 1)
        if not care:
            e = np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)
            polys.append((pts, float(np.float32(min(e[0] + e[2], e[1] + e[3]) / 2)),
                          float(np.float32(q[:, 1].max() - q[:, 1].min()))))
    for k in (0, 1):  # painted in increasing height: where quads overlap the larger height stays
        for pts, *hs in sorted(polys, key=lambda p: p[1 + k]):
            cv2.fillPoly(height[k], [pts], hs[k])
    return text, dc, height


def label_candidates(boxes: np.ndarray, text: np.ndarray, dont_care: np.ndarray, *,
                     positive: float = POSITIVE_COVER, negative: float = NEGATIVE_COVER,
                     height: "np.ndarray | None" = None, min_extent: float = 0.0,
                     max_extent: float = 0.0, gt_boxes: "np.ndarray | None" = None,
                     min_complete: float = 0.0, pad=(0.0, 0.0)) -> np.ndarray:
    """1 (text), 0 (non-text) or -1 (ambiguous) per candidate box ``x0, y0, x1, y1``.

    Text if >= ``positive`` of the box's pixels are annotated text;
    non-text if < ``negative`` are text or don't care.  ``height`` (2, H, W)
    holds the height of the text on each text pixel (``height[0]``: the short
    side of its annotated quadrilateral; ``height[1]``: the height of its
    axis-aligned box; see ``_masks``).  With it, a text box is non-text when

    * ``min_extent`` > 0 and its short side is less than ``min_extent`` times
      the mean ``height[0]`` of the text it covers: a fragment of a character
      or line, a false alarm under both protocols that the plain cover rule
      taught the SVM to accept (:data:`MIN_EXTENT`, 0.4: chosen by
      docs/studies/training-labels.md).
    * ``max_extent`` > 0 and its height is more than ``max_extent`` times the
      mean ``height[1]``: lines merged across (not used: it did not pay, see
      docs/studies/training-labels.md).

    With ``gt_boxes`` (``x, y, w, h`` of the ground-truth boxes that are not
    don't care), a text box is non-text when ``min_complete`` > 0 and, grown
    as ``detect`` grows it (``pad``: ``Config.box_pad``), it covers less than
    ``min_complete`` of every ground-truth box: a piece of a word or line,
    which matches nothing under the IoU protocol and is a split at best under
    DetEval.  The default and fast presets use 0.2
    (``textloc train --min-complete``, ``textloc.presets.TRAINING_OPTIONS``),
    chosen over six training seeds by docs/studies/training-labels.md (a
    perfect verifier with these labels: docs/studies/oracle.md).

    Examples
    --------
    >>> t = np.zeros((10, 20), np.uint8); t[:, :10] = 1
    >>> label_candidates(np.array([[0, 0, 8, 5], [12, 0, 20, 5], [6, 0, 16, 5]]), t, 0 * t).tolist()
    [1, 0, -1]
    >>> hgt = np.stack([10.0 * t, 10.0 * t]).astype(np.float32)  # text 10 px high
    >>> label_candidates(np.array([[0, 0, 8, 5], [0, 0, 3, 3]]), t, 0 * t, height=hgt, min_extent=0.4).tolist()
    [1, 0]
    """
    it = cv2.integral(text, sdepth=cv2.CV_64F)
    idc = cv2.integral(np.maximum(text, dont_care), sdepth=cv2.CV_64F)
    b = np.round(boxes).astype(np.int64)
    H, W = text.shape
    x0 = np.clip(b[:, 0], 0, W)
    x1 = np.clip(b[:, 2], 0, W)
    y0 = np.clip(b[:, 1], 0, H)
    y1 = np.clip(b[:, 3], 0, H)
    area = np.maximum((x1 - x0) * (y1 - y0), 1)

    def box_sum(ii):
        return ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]

    n_text = box_sum(it)
    cover = n_text / area
    any_cover = box_sum(idc) / area
    out = np.full(len(boxes), -1, np.int64)
    out[cover >= positive] = 1
    out[any_cover < negative] = 0
    if min_extent > 0 and height is not None:
        text_h = box_sum(cv2.integral(height[0], sdepth=cv2.CV_64F)) / np.maximum(n_text, 1)
        short = np.minimum(x1 - x0, y1 - y0)
        out[(out == 1) & (short < min_extent * text_h)] = 0
    if max_extent > 0 and height is not None:
        box_h = box_sum(cv2.integral(height[1], sdepth=cv2.CV_64F)) / np.maximum(n_text, 1)
        out[(out == 1) & (y1 - y0 > max_extent * box_h)] = 0
    if min_complete > 0 and gt_boxes is not None:
        out[(out == 1) & (gt_cover(boxes, gt_boxes, pad) < min_complete)] = 0
    return out


def gt_cover(boxes: np.ndarray, gt_boxes: np.ndarray, pad=(0.0, 0.0)) -> np.ndarray:
    """Per box ``x0, y0, x1, y1``, grown by ``pad = (along, across)`` times its height as
    ``Config.box_pad`` grows a region, the largest share of a ground-truth box
    (``x, y, w, h``) it covers; 0 without ground truth.

    Examples
    --------
    >>> gt_cover(np.array([[0.0, 0, 10, 10], [0, 0, 40, 10]]), np.array([[0.0, 0, 20, 10]])).tolist()
    [0.5, 1.0]
    >>> gt_cover(np.array([[0.0, 0, 10, 10]]), np.array([[0.0, 0, 20, 10]]), pad=(0.5, 0.0)).tolist()
    [0.75]
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    g = np.asarray(gt_boxes, np.float64).reshape(-1, 4)
    if len(g) == 0 or len(b) == 0:
        return np.zeros(len(b))
    along, across = pad
    h = b[:, 3] - b[:, 1]
    x0, x1 = b[:, 0] - along * h, b[:, 2] + along * h
    y0, y1 = b[:, 1] - across * h, b[:, 3] + across * h
    iw = np.clip(np.minimum(x1[:, None], g[None, :, 0] + g[None, :, 2]) - np.maximum(x0[:, None], g[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(y1[:, None], g[None, :, 1] + g[None, :, 3]) - np.maximum(y0[:, None], g[None, :, 1]), 0, None)
    return (iw * ih / np.maximum(g[None, :, 2] * g[None, :, 3], 1e-12)).max(axis=1)


def collect(samples, config: Config, *, max_side: int = 640, backend: str = "taichi",
            min_extent: float = MIN_EXTENT, min_complete: float = 0.0, show_progress: bool = True) -> TrainingSet:
    """Candidates, features and labels of every sample (see module docstring).

    ``min_extent`` and ``min_complete`` are those of :func:`label_candidates`;
    ``textloc train`` takes them from ``textloc.presets.TRAINING_OPTIONS``.
    """
    ops = get_ops(backend)

    def grays():
        for s in samples:
            img = cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
            if img is None:
                raise OSError(f"cannot read image {str(s.image)!r}")
            gray = fit_max_side(img, max_side)
            yield gray, gray.shape[1] / img.shape[1]

    return collect_images(samples, grays(), config, ops, min_extent=min_extent, min_complete=min_complete,
                          show_progress=show_progress)


def collect_images(samples, grays, config: Config, ops, *, positive: float = POSITIVE_COVER,
                   negative: float = NEGATIVE_COVER, min_extent: float = MIN_EXTENT, max_extent: float = 0.0,
                   min_complete: float = 0.0, show_progress: bool = False) -> TrainingSet:
    """:func:`collect` on images already read: ``grays`` yields ``(gray, scale)`` per sample.

    ``scale`` maps the sample's ground-truth coordinates to ``gray``'s pixels.
    """
    X, y, groups = [], [], []
    n_amb = 0
    for gi, (s, (gray, scale)) in enumerate(progress(zip(samples, grays), desc="candidates",
                                                     enabled=show_progress, total=len(samples))):
        cands = extract_candidates(gray, config, ops, keep_masks=False)
        if len(cands) == 0:
            continue
        text, dc, height = _masks(s, gray.shape, scale)
        lab = label_candidates(cands.boxes, text, dc, positive=positive, negative=negative, height=height,
                               min_extent=min_extent, max_extent=max_extent,
                               gt_boxes=(np.asarray(s.boxes, np.float64)[~np.asarray(s.dont_care, bool)] * scale
                                         if min_complete > 0 else None),
                               min_complete=min_complete, pad=config.box_pad)
        n_amb += int(np.sum(lab < 0))
        use = lab >= 0
        X.append(cands.features[use])
        y.append(lab[use])
        groups.append(np.full(int(use.sum()), gi))
    if not X:
        raise ValueError("no candidates found in the training images")
    return TrainingSet(np.concatenate(X), np.concatenate(y), np.concatenate(groups), len(samples), n_amb)


def synthetic_negatives(n: int, *, seed: int = 0, shape=(240, 320)):
    """Yield ``n`` grey images of text-free regular patterns on textured walls.

    Each image has 1-3 patches of one of: vertical bars (grilles, railings),
    horizontal bars (blinds), diagonal stripes, checkerboards, dot grids,
    window grids; random size, period, thickness, contrast and polarity.
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(n):
        base = rng.uniform(60, 200) + rng.uniform(-40, 40) * xx / w + rng.uniform(-30, 30) * yy / h
        tex = cv2.GaussianBlur(rng.normal(0, rng.uniform(2, 12), (h, w)), (0, 0), rng.uniform(0.5, 3))
        img = base + tex
        for _ in range(rng.integers(1, 4)):
            pw, ph = int(rng.integers(40, w * 3 // 4)), int(rng.integers(16, h // 2))
            x0, y0 = int(rng.integers(0, w - pw)), int(rng.integers(0, h - ph))
            period = int(rng.integers(4, 22))
            thick = int(rng.integers(1, max(2, period // 2)))
            val = float(np.clip(img[y0:y0 + ph, x0:x0 + pw].mean() + rng.choice([-1, 1]) * rng.uniform(30, 110), 0, 255))
            kind = rng.integers(0, 6)
            py, px = yy[y0:y0 + ph, x0:x0 + pw] - y0, xx[y0:y0 + ph, x0:x0 + pw] - x0
            if kind == 0:
                m = (px % period) < thick
            elif kind == 1:
                m = (py % period) < thick
            elif kind == 2:
                m = ((px + py * rng.choice([-1, 1])) % period) < thick
            elif kind == 3:
                m = ((px // period + py // period) % 2) == 0
            elif kind == 4:
                m = ((px % period) < thick) & ((py % period) < thick)
            else:
                m = ((px % period) < thick) | ((py % (2 * period)) < thick)
            patch = img[y0:y0 + ph, x0:x0 + pw]
            patch[m] = val
        img = img + rng.normal(0, rng.uniform(1, 5), (h, w))
        yield np.clip(img, 0, 255).astype(np.uint8)


def collect_synthetic(n: int, config: Config, *, seed: int = 0, backend: str = "taichi") -> np.ndarray:
    """Features of every candidate found in ``n`` :func:`synthetic_negatives` images."""
    ops = get_ops(backend)
    feats = [extract_candidates(g, config, ops, keep_masks=False).features for g in synthetic_negatives(n, seed=seed)]
    return np.concatenate(feats) if feats else np.zeros((0, len(feature_names(config.features))))


def _balance(ts: TrainingSet, max_per_class: int, rng, synthetic_share: float):
    pos = np.flatnonzero(ts.y == 1)
    neg = np.flatnonzero((ts.y == 0) & (ts.groups >= 0))
    syn = np.flatnonzero(ts.groups < 0)
    if len(pos) == 0 or len(neg) + len(syn) == 0:
        raise ValueError(f"need both classes to train, got {len(pos)} text and {len(neg) + len(syn)} non-text candidates")
    n = min(len(pos), len(neg) + len(syn), max_per_class)
    n_syn = min(len(syn), int(round(synthetic_share * n)))
    n_real = min(len(neg), n - n_syn)
    n_syn = n - n_real
    idx = np.concatenate([
        rng.choice(pos, n, replace=False),
        rng.choice(neg, n_real, replace=False),
        rng.choice(syn, n_syn, replace=False),
    ])
    return np.sort(idx), n


def platt_scaling(decision, y, *, max_iter: int = 100) -> "tuple[float, float]":
    """Platt's sigmoid ``P(text | s) = 1 / (1 + exp(-(a s + b)))`` fitted to decision values ``s``.

    Maximum likelihood with Platt's smoothed targets (``(N+ + 1) / (N+ + 2)``
    for text, ``1 / (N- + 2)`` for non-text) by Newton's method with a
    backtracking line search (Lin, Lin & Weng 2007), started at ``a = 0``
    and ``b`` = the log prior odds.  Returns ``(a, b)``.

    Examples
    --------
    >>> a, b = platt_scaling(np.array([-2.0, -1.0, -0.5, 0.5, 1.0, 2.0]), np.array([0, 0, 1, 0, 1, 1]))
    >>> round(a, 3), round(b, 3)
    (0.63, 0.0)
    """
    s = np.asarray(decision, np.float64).reshape(-1)
    y = np.asarray(y).reshape(-1)
    if len(s) != len(y) or len(s) == 0 or not np.all(np.isfinite(s)):
        raise ValueError(f"decision and y must be non-empty and of one length with finite decisions, got {len(s)} "
                         f"and {len(y)}")
    n1 = float(np.sum(y == 1))
    n0 = float(len(y) - n1)
    t = np.where(y == 1, (n1 + 1.0) / (n1 + 2.0), 1.0 / (n0 + 2.0))

    def loss(a, b):
        z = a * s + b
        return float(np.sum(np.logaddexp(0.0, z) - t * z))

    a, b = 0.0, math.log((n1 + 1.0) / (n0 + 1.0))
    f = loss(a, b)
    for _ in range(max_iter):
        p = logistic(a * s + b)
        r = p - t
        ga, gb = float(r @ s), float(r.sum())
        w = p * (1.0 - p)
        haa, hab, hbb = float(w @ (s * s)) + 1e-12, float(w @ s), float(w.sum()) + 1e-12
        det = haa * hbb - hab * hab
        da, db = -(hbb * ga - hab * gb) / det, -(haa * gb - hab * ga) / det
        step = 1.0
        while step > 1e-10:
            fn = loss(a + step * da, b + step * db)
            if fn <= f + 1e-4 * step * (ga * da + gb * db):
                break
            step /= 2.0
        else:
            break
        a, b, f = a + step * da, b + step * db, fn
        if abs(step * da) < 1e-10 and abs(step * db) < 1e-10:
            break
    return float(a), float(b)


def train(ts: TrainingSet, *, synthetic: "np.ndarray | None" = None, seed: int = 0, folds: int = 5,
          max_per_class: int = 1000, synthetic_share: float = 0.2, c_grid=C_GRID, gamma_grid=GAMMA_GRID,
          metadata: "dict | None" = None, show_progress: bool = True, n_jobs: int = 1,
          hard_negative_share: float = 0.0):
    """Balance, cross-validate C and gamma, refit; returns ``(SVMModel, TrainingSummary)``.

    ``synthetic`` holds features of synthetic negatives (:func:`collect_synthetic`);
    they get group ids < 0 (so each synthetic image's candidates form one fold group).
    With ``hard_negative_share`` > 0 (hard-negative mining), that share of
    the non-text samples is then replaced by the highest-scoring non-text
    candidates not yet used, and the SVM refitted with the same C and gamma.
    The model's feature set is ``metadata["config"]["features"]``, or without
    it the one set with as many features as ``ts.X`` has columns.
    """
    meta = dict(metadata or {})
    feature_set = (meta.get("config") or {}).get("features")
    if feature_set is None:  # by the number of columns, when that names one set
        fits = [k for k, v in FEATURE_SETS.items() if len(v) == ts.X.shape[1]]
        if len(fits) != 1:
            raise ValueError(f"cannot tell the feature set of X with {ts.X.shape[1]} columns (sets of that size: "
                             f"{fits or 'none'}); pass metadata={{'config': config.to_dict()}}")
        feature_set = fits[0]
    if len(feature_names(feature_set)) != ts.X.shape[1]:
        raise ValueError(f"features {feature_set!r} have {len(feature_names(feature_set))} columns, "
                         f"got X with {ts.X.shape[1]}")
    if synthetic is not None and len(synthetic):
        syn_groups = -1 - (np.arange(len(synthetic)) % 97)
        ts = dataclasses.replace(
            ts,
            X=np.concatenate([ts.X, synthetic]),
            y=np.concatenate([ts.y, np.zeros(len(synthetic), ts.y.dtype)]),
            groups=np.concatenate([ts.groups, syn_groups]),
        )
    from sklearn.model_selection import StratifiedGroupKFold, cross_val_predict, cross_val_score

    t0 = time.monotonic()
    rng = np.random.default_rng(seed)
    idx, n = _balance(ts, max_per_class, rng, synthetic_share)
    X, y, g = ts.X[idx], ts.y[idx], ts.groups[idx]
    cv = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed)
    results = []
    grid = [(c, gm) for c in c_grid for gm in gamma_grid]
    for c, gm in progress(grid, desc="cross-validation", enabled=show_progress):
        s = cross_val_score(TextClassifier(C=c, gamma=gm), X, y, groups=g, cv=cv, scoring="f1", n_jobs=n_jobs)
        results.append({"C": c, "gamma": gm, "f1_mean": float(s.mean()), "f1_std": float(s.std())})
    best = max(results, key=lambda r: (r["f1_mean"], -r["C"]))
    clf = TextClassifier(C=best["C"], gamma=best["gamma"]).fit(X, y)
    if hard_negative_share > 0:
        negs = np.flatnonzero(ts.y == 0)
        unused = np.setdiff1d(negs, idx)
        n_hard = min(len(unused), int(round(hard_negative_share * n)))
        if n_hard:
            hard = unused[np.argsort(-clf.decision_function(ts.X[unused]), kind="stable")[:n_hard]]
            used_neg = idx[ts.y[idx] == 0]
            drop = rng.choice(used_neg, n_hard, replace=False)
            idx = np.sort(np.concatenate([np.setdiff1d(idx, drop), hard]))
            X, y, g = ts.X[idx], ts.y[idx], ts.groups[idx]
            clf = TextClassifier(C=best["C"], gamma=best["gamma"]).fit(X, y)
    # calibrated score (module docstring, step 5): Platt on out-of-fold decisions, prior moved to the
    # text share of the real labelled candidates
    oof = cross_val_predict(TextClassifier(C=best["C"], gamma=best["gamma"]), X, y, groups=g, cv=cv,
                            method="decision_function", n_jobs=n_jobs)
    pa, pb = platt_scaling(oof, y)
    real = ts.groups >= 0
    prior = (float(np.sum(ts.y[real] == 1)) + 1.0) / (float(np.sum(real)) + 2.0)  # (smoothed: never 0 or 1)
    sample_prior = float(np.mean(y == 1))
    pb += math.log(prior / (1.0 - prior)) - math.log(sample_prior / (1.0 - sample_prior))
    calibration = {"method": "platt", "a": pa, "b": pb, "prior": prior}
    meta.update(
        feature_version=FEATURE_VERSION,
        feature_set=feature_set,
        feature_names=list(feature_names(feature_set)),
        seed=seed,
        C=best["C"],
        gamma_param=best["gamma"],
        cv_f1_mean=best["f1_mean"],
        n_per_class=int(n),
        calibration=calibration,
    )
    model = clf.to_model(meta)
    summary = TrainingSummary(
        n_images=ts.n_images,
        n_positive=int(np.sum(ts.y == 1)),
        n_negative=int(np.sum((ts.y == 0) & (ts.groups >= 0))),
        n_synthetic=int(np.sum(ts.groups < 0)),
        n_ambiguous=ts.n_ambiguous,
        n_used_per_class=int(n),
        best_C=best["C"],
        best_gamma=best["gamma"],
        cv_f1_mean=best["f1_mean"],
        cv_f1_std=best["f1_std"],
        cv_results=tuple(results),
        n_support=model.n_support,
        train_accuracy=float(clf.score(X, y)),
        seconds=time.monotonic() - t0,
        calibration=calibration,
    )
    return model, summary
