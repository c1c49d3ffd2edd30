"""What the studies share: the training data at 640 px, the fixed validation split, the cached
training sets, the shipped default's SVM, validation scoring and the report writer.

The split (``textloc.training.validation_split``): every 5th image (sorted index % 5 == 0) of
MSRA-TD500 ``train`` (60 of 300) and AU-MSTR latin ``train`` (25 of 121) is the validation set;
the other 240 + 96 images and all 410 ICDAR 2013 born-digital images train the SVM.  MSRA-TD500
``test`` is never read here.

Grey images, candidates, features and labels are cached per candidate configuration in
``/tmp/textloc_ablation`` (delete it after changing feature or candidate code).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import cv2
import numpy as np

from bench._repo import DATA, OUT, REPO
from textloc import Config, training
from textloc._image import fit_max_side
from textloc.datasets import read_dataset
from textloc.evaluate import ImageDetections
from textloc.features import FEATURE_VERSION, feature_names
from textloc.presets import training_options

__all__ = ["REPO", "DATA", "OUT", "CACHE", "MAX_SIDE", "SHIPPED_TRAINING", "LATER_FIELDS", "Row", "cache_dict",
           "load_grays", "load_data",
           "training_items", "training_set", "synthetic_set", "train_options", "shipped_model", "validate", "emit"]

#: How the shipped default's SVM is trained (``textloc train --preset default``): labels and samples per class.
SHIPPED_TRAINING = training_options("default")

CACHE = Path("/tmp/textloc_ablation")
MAX_SIDE = 640


@dataclasses.dataclass
class Row:
    """One measured configuration: ``config``, the row it changes (``vs``), how its SVM is trained
    (``train``: overrides of :func:`train_options`) and the level its detections are scored at
    (``level``: None, the regions as they are; ``"auto"``, each source at its ground truth's level,
    MSRA-TD500 lines and AU-MSTR words, :func:`textloc.evaluate.evaluate`'s ``level``)."""

    name: str
    config: Config
    vs: str = ""
    train: dict = dataclasses.field(default_factory=dict)
    note: str = ""
    level: "str | None" = None


# -- data ------------------------------------------------------------------------------------------

def load_grays(name, samples):
    """``(grey image at MAX_SIDE, its scale)`` of each of ``samples``, cached as ``grays_<name>_640.npz``."""
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"grays_{name}_{MAX_SIDE}.npz"
    if path.exists():
        with np.load(path) as z:
            return [(z[f"g{i}"], float(z[f"s{i}"][0])) for i in range(len(samples))]
    out = []
    for s in samples:
        img = cv2.imread(str(s.image), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
        g = fit_max_side(img, MAX_SIDE)
        out.append((g, g.shape[1] / img.shape[1]))
    np.savez(path, **{f"g{i}": g for i, (g, _) in enumerate(out)}, **{f"s{i}": np.array([s]) for i, (_, s) in enumerate(out)})
    return out


def load_data():
    """``{"msra" | "au" | "icdar": (train items, validation items)}``, an item ``(sample, (grey, scale))``."""
    sets = {}
    for name, rel in (("msra", "msra-td500/train"), ("au", "au-mstr-latin/train"), ("icdar", "icdar2013-born-digital")):
        samples = read_dataset(DATA / rel)
        grays = load_grays(name, samples)
        by_name = {s.name: g for s, g in zip(samples, grays)}
        if name == "icdar":
            tr, va = samples, []
        else:
            tr, va = training.validation_split(samples)
        sets[name] = ([(s, by_name[s.name]) for s in tr], [(s, by_name[s.name]) for s in va])
    return sets


def training_items(sets):
    """The training part of the split: MSRA-TD500 and AU-MSTR minus validation, and all ICDAR 2013."""
    return [it for name in ("msra", "au", "icdar") for it in sets[name][0]]


# -- training --------------------------------------------------------------------------------------

#: ``Config`` fields added after the caches existed: left out of the cache keys while off (None), so
#: that a configuration that does not use them keeps its cached training sets and fold models.
LATER_FIELDS = ("mser_scale",)


def cache_dict(config) -> dict:
    """``config.training_dict()`` without the :data:`LATER_FIELDS` that are None: the cache keys' part."""
    return {k: v for k, v in config.training_dict().items() if not (k in LATER_FIELDS and v is None)}


def _key(config, extra):
    """Cache key of a training set: what training depends on (:func:`cache_dict`), the feature
    columns and ``extra``."""
    blob = json.dumps([cache_dict(config), list(feature_names(config.features)), extra, FEATURE_VERSION],
                      sort_keys=True).encode()
    return hashlib.sha1(blob).hexdigest()[:16]


def training_set(config, train_items, positive, negative, ops, min_extent=0.0, max_extent=0.0, *, tag="",
                 min_complete=0.0):
    """Labelled candidates of ``train_items`` (groups = index into them), cached per configuration; ``tag``
    names an item list other than the split's training part (``bench/studies/folds.py``: all the images)."""
    extra = ([tag] if tag else []) + [positive, negative] + ([min_extent] if min_extent else []) + \
        ([max_extent] if max_extent else []) + ([["complete", min_complete]] if min_complete else [])
    path = CACHE / f"ts_{_key(config, extra)}.npz"
    if path.exists():
        with np.load(path) as z:
            return training.TrainingSet(z["X"], z["y"], z["groups"], int(z["n"][0]), int(z["n"][1]))
    samples = [s for s, _ in train_items]
    ts = training.collect_images(samples, (g for _, g in train_items), config, ops, positive=positive,
                                 negative=negative, min_extent=min_extent,
                                 max_extent=max_extent, min_complete=min_complete)
    np.savez(path, X=ts.X, y=ts.y, groups=ts.groups, n=np.array([ts.n_images, ts.n_ambiguous]))
    return ts


def synthetic_set(config, n, ops):
    """``n`` synthetic negatives' features for ``config`` (None for 0), cached."""
    if n == 0:
        return None
    path = CACHE / f"syn_{_key(config, n)}.npy"
    if path.exists():
        return np.load(path)
    X = training.collect_synthetic(n, config, seed=1, backend=ops.name)
    np.save(path, X)
    return X


def train_options(row):
    """How a row's SVM is trained: ``textloc train``'s defaults (plain cover labels) updated by ``row.train``."""
    t = dict(positive=training.POSITIVE_COVER, negative=training.NEGATIVE_COVER, max_per_class=1000,
             synthetic=400, synthetic_share=0.2, hard_negative_share=0.0, min_extent=0.0, max_extent=0.0, min_complete=0.0,
             c_grid=training.C_GRID, gamma_grid=training.GAMMA_GRID)
    t.update(row.train)
    return t


def shipped_model(config, sets, ops):
    """The SVM for ``config`` trained as the shipped default is (its labelling rule, synthetic
    negatives, CV grid) on the training part of the split."""
    train_items = training_items(sets)
    ts = training_set(config, train_items, training.POSITIVE_COVER, training.NEGATIVE_COVER, ops,
                      SHIPPED_TRAINING["min_extent"], min_complete=SHIPPED_TRAINING["min_complete"])
    return training.train(ts, synthetic=synthetic_set(config, 400, ops), show_progress=False,
                          max_per_class=SHIPPED_TRAINING["max_per_class"], metadata={"config": config.to_dict()})[0]


# -- scoring and reports ---------------------------------------------------------------------------

def validate(loc, val_items):
    """``(samples, detections)`` of ``loc.detect`` on ``val_items``, boxes and words in the original image's
    pixels and ``ms`` the time of each call."""
    dets, samples = [], []
    loc.warmup()
    for s, (g, scale) in val_items:
        t0 = time.perf_counter()
        regions = loc.detect(g)
        ms = (time.perf_counter() - t0) * 1e3
        f = 1.0 / scale
        dets.append(ImageDetections(image=str(s.image), boxes=[[r.x * f, r.y * f, r.w * f, r.h * f] for r in regions],
                                    scores=[r.score for r in regions], ms=ms,
                                    words=[[[x * f, y * f, w * f, h * f] for x, y, w, h in r.words] for r in regions]))
        samples.append(s)
    return samples, dets


def emit(lines, out):
    """Print the report ``lines`` and write them to the file ``out``."""
    text = "\n".join(lines)
    print(text)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text + "\n")
