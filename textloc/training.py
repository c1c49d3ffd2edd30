"""Training the verification SVM on annotated datasets (``textloc train``).

1. Every training image is read, downscaled to ``max_side`` (the resolution
   ``detect`` runs at) and its candidates are extracted with the detection
   :class:`~textloc.config.Config`, so the SVM sees exactly what it will judge.
2. Each candidate is labelled by its overlap with the ground truth (the rule
   of :func:`label_candidates`): text if at least ``POSITIVE_COVER`` of its box
   lies inside annotated text, non-text if less than ``NEGATIVE_COVER`` lies
   inside text or don't-care regions, otherwise (ambiguous) it is not used.
   Annotations are rasterised as their polygons (MSRA-TD500 lines are
   rotated), so "inside" is counted in pixels.
3. Classes are balanced by sampling the larger class down to the smaller one
   (seeded), capped at ``max_per_class`` samples each: the number of support
   vectors, hence the cost of ``detect``, grows with the training set.
4. ``C`` and ``gamma`` are chosen by grouped, stratified k-fold
   cross-validation (folds never split an image's candidates) on F1, and the
   best setting is refitted on all balanced samples.
"""

from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from ._image import fit_max_side
from ._ops import get_ops
from ._progress import progress
from .candidates import extract_candidates
from .config import Config
from .features import FEATURE_NAMES, FEATURE_VERSION
from .model import SVMModel, TextClassifier

__all__ = ["POSITIVE_COVER", "NEGATIVE_COVER", "TrainingSet", "TrainingSummary", "label_candidates",
           "collect", "train"]

POSITIVE_COVER = 0.5
NEGATIVE_COVER = 0.1

C_GRID = (0.3, 1.0, 3.0, 10.0)
GAMMA_GRID = (0.03, 0.1, 0.3, 1.0)


@dataclasses.dataclass(frozen=True)
class TrainingSet:
    """Labelled candidate features: ``X`` (n, 9), ``y`` (n,) 0/1, ``groups`` image index."""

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

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["cv_results"] = [dict(r) for r in self.cv_results]
        return d


def _masks(sample, shape, scale):
    """Rasterised text and don't-care masks of one sample at ``scale``."""
    text = np.zeros(shape, np.uint8)
    dc = np.zeros(shape, np.uint8)
    for quad, care in zip(sample.quads, sample.dont_care):
        pts = np.round(np.asarray(quad) * scale).astype(np.int32)
        cv2.fillPoly(dc if care else text, [pts], 1)
    return text, dc


def label_candidates(boxes: np.ndarray, text: np.ndarray, dont_care: np.ndarray) -> np.ndarray:
    """1 (text), 0 (non-text) or -1 (ambiguous) per candidate box ``x0, y0, x1, y1``.

    Text if >= ``POSITIVE_COVER`` of the box's pixels are annotated text;
    non-text if < ``NEGATIVE_COVER`` are text or don't care.

    Examples
    --------
    >>> t = np.zeros((10, 20), np.uint8); t[:, :10] = 1
    >>> label_candidates(np.array([[0, 0, 8, 5], [12, 0, 20, 5], [5, 0, 15, 5]]), t, 0 * t).tolist()
    [1, 0, -1]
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

    cover = box_sum(it) / area
    any_cover = box_sum(idc) / area
    out = np.full(len(boxes), -1, np.int64)
    out[cover >= POSITIVE_COVER] = 1
    out[any_cover < NEGATIVE_COVER] = 0
    return out


def collect(samples, config: Config, *, max_side: int = 640, backend: str = "taichi",
            show_progress: bool = True) -> TrainingSet:
    """Candidates, features and labels of every sample (see module docstring)."""
    ops = get_ops(backend)
    X, y, groups = [], [], []
    n_amb = 0
    for gi, s in enumerate(progress(samples, desc="candidates", enabled=show_progress)):
        img = cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise OSError(f"cannot read image {str(s.image)!r}")
        gray = fit_max_side(img, max_side)
        scale = gray.shape[1] / img.shape[1]
        cands = extract_candidates(gray, config, ops, keep_labels=False)
        if len(cands) == 0:
            continue
        text, dc = _masks(s, gray.shape, scale)
        lab = label_candidates(cands.boxes, text, dc)
        n_amb += int(np.sum(lab < 0))
        use = lab >= 0
        X.append(cands.features[use])
        y.append(lab[use])
        groups.append(np.full(int(use.sum()), gi))
    if not X:
        raise ValueError("no candidates found in the training images")
    return TrainingSet(np.concatenate(X), np.concatenate(y), np.concatenate(groups), len(samples), n_amb)


def _balance(ts: TrainingSet, max_per_class: int, rng):
    pos = np.flatnonzero(ts.y == 1)
    neg = np.flatnonzero(ts.y == 0)
    if len(pos) == 0 or len(neg) == 0:
        raise ValueError(f"need both classes to train, got {len(pos)} text and {len(neg)} non-text candidates")
    n = min(len(pos), len(neg), max_per_class)
    idx = np.sort(np.concatenate([rng.choice(pos, n, replace=False), rng.choice(neg, n, replace=False)]))
    return idx, n


def train(ts: TrainingSet, *, seed: int = 0, folds: int = 5, max_per_class: int = 1000,
          c_grid=C_GRID, gamma_grid=GAMMA_GRID, metadata: "dict | None" = None,
          show_progress: bool = True, n_jobs: int = 1):
    """Balance, cross-validate C and gamma, refit; returns ``(SVMModel, TrainingSummary)``."""
    from sklearn.model_selection import StratifiedGroupKFold, cross_val_score

    t0 = time.monotonic()
    rng = np.random.default_rng(seed)
    idx, n = _balance(ts, max_per_class, rng)
    X, y, g = ts.X[idx], ts.y[idx], ts.groups[idx]
    cv = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed)
    results = []
    grid = [(c, gm) for c in c_grid for gm in gamma_grid]
    for c, gm in progress(grid, desc="cross-validation", enabled=show_progress):
        s = cross_val_score(TextClassifier(C=c, gamma=gm), X, y, groups=g, cv=cv, scoring="f1", n_jobs=n_jobs)
        results.append({"C": c, "gamma": gm, "f1_mean": float(s.mean()), "f1_std": float(s.std())})
    best = max(results, key=lambda r: (r["f1_mean"], -r["C"]))
    clf = TextClassifier(C=best["C"], gamma=best["gamma"]).fit(X, y)
    meta = dict(metadata or {})
    meta.update(
        feature_version=FEATURE_VERSION,
        feature_names=list(FEATURE_NAMES),
        seed=seed,
        C=best["C"],
        gamma_param=best["gamma"],
        cv_f1_mean=best["f1_mean"],
        n_per_class=int(n),
    )
    model = clf.to_model(meta)
    summary = TrainingSummary(
        n_images=ts.n_images,
        n_positive=int(np.sum(ts.y == 1)),
        n_negative=int(np.sum(ts.y == 0)),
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
    )
    return model, summary
