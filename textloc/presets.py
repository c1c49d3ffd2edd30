"""Named configurations, each with the SVM model trained for it.

``"paper"``
    The method as the paper describes it (Qazanfari & Shiri, arXiv
    1709.09634): :meth:`textloc.Config.paper` — smoothing with S(3,4),
    opening/closing with S(1,5), D = |A - B| (eq. 5), a closing of D, one
    threshold, W/H > 1.5 (eq. 8), density > 0.1 (eq. 9), one scale, the 9
    Haar-DWT moment features (eqs. 10-12) and an RBF SVM.  Where the paper is
    silent the choices of :class:`~textloc.config.Config` apply (documented
    there, measured in docs/studies/candidates.md): the smoothing operator (a 3x4 mean),
    the threshold T = floor(0.8 * Otsu level of D) of the closed D, the
    closing size.  Model: ``textloc/models/textloc_paper_svm.npz``, trained
    with this configuration (``textloc train --preset paper``).
``"default"``
    The most accurate configuration on the training data: ``Config()`` = the
    paper's chain at three scales (1, 1/2, 1/4, packed), a 3x15 closing of D
    at full resolution and 5x15 at the coarser scales, the size rule (h >= 7,
    w >= 14, h <= 0.8 H), 25 features (the 9 + moments of |coefficients| +
    shape + 4 stroke-width and stroke-run statistics, ``features="stroke"``),
    NMS at IoU 0.5 without the containment rule, output boxes grown by 0.25 /
    0.05 of their height along / across the text (``Config.box_pad``), and
    photos larger than 800 px downscaled to 800 first (``Config.max_side``);
    its SVM is trained with fragments of characters and lines labelled
    non-text (``textloc.training.MIN_EXTENT``), pieces of words and lines too
    (``min_complete`` 0.2, ``textloc.training.label_candidates``), and on all
    text candidates (``TRAINING_OPTIONS``).  Chosen by docs/studies/ablation.md
    and docs/studies/folds.md (the choices: docs/studies/candidates.md,
    features.md, output-stage.md, training-labels.md, working-side.md).
    Model: ``textloc/models/textloc_svm.npz`` (``textloc train --preset
    default``).
``"fast"``
    ``"default"`` without the 4 stroke statistics
    (``Config(features="extended")``, 21 features: the default until
    2026-12-14), its SVM trained as the default's: about 0.5 ms less per
    640-px image (no ``tikernels.stroke_stats`` launch), for a lower F on the training data (see
    docs/studies/features.md).  Model: ``textloc/models/textloc_fast_svm.npz``
    (``textloc train --preset fast``).

Examples
--------
>>> config, path = get_preset("paper")
>>> config.scales, path.name
((1.0,), 'textloc_paper_svm.npz')
>>> get_preset("x")
Traceback (most recent call last):
...
textloc.errors.ConfigError: unsupported preset, got 'x' (accepted: 'default', 'paper', 'fast')
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import resources
from pathlib import Path

from .config import Config
from .errors import ConfigError

__all__ = ["PRESETS", "PRESET_NAMES", "TRAINING_OPTIONS", "POSITIVE_COVER", "NEGATIVE_COVER", "MIN_EXTENT",
           "config_for", "get_preset", "load_preset_model", "training_options"]

#: name -> (Config, model file name inside ``textloc/models``)
PRESETS = {
    "default": (Config(), "textloc_svm.npz"),
    "paper": (Config.paper(), "textloc_paper_svm.npz"),
    "fast": (Config(features="extended"), "textloc_fast_svm.npz"),
}

#: The preset names, in the order the command line lists them.
PRESET_NAMES = tuple(PRESETS)

#: Labelling rule of ``textloc.training.label_candidates``: a candidate is text when at least
#: POSITIVE_COVER of its box lies on annotated text, non-text when less than NEGATIVE_COVER does.
POSITIVE_COVER = 0.5
NEGATIVE_COVER = 0.25
#: A candidate on text whose short side is < MIN_EXTENT x that text's height is a fragment: non-text.
MIN_EXTENT = 0.4

#: name -> options of ``textloc.training.collect`` and ``train`` its shipped model was trained with
#: (``textloc train --preset``), where they differ from their defaults: the paper model keeps the
#: plain cover labels (no fragment rule); the labels of the default and fast models make pieces of
#: a word or line non-text too (``min_complete``), and their SVMs learn from all text candidates
#: (4000 per class at most; the training data holds 2801): docs/studies/training-labels.md.
TRAINING_OPTIONS = {"default": {"min_complete": 0.2, "max_per_class": 4000}, "paper": {"min_extent": 0.0},
                    "fast": {"min_complete": 0.2, "max_per_class": 4000}}


def _check(name) -> str:
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"unsupported preset, got {name!r} (accepted: {', '.join(map(repr, PRESETS))})")
    return name


def get_preset(name: str):
    """``(Config, model path)`` of preset ``name`` (``"default"``, ``"paper"`` or ``"fast"``)."""
    config, fname = PRESETS[_check(name)]
    return config, Path(str(resources.files("textloc") / "models" / fname))


def training_options(name: str) -> dict:
    """How preset ``name``'s shipped model was trained: ``min_extent``, ``min_complete`` (of
    ``textloc.training.collect``) and ``max_per_class`` (of ``textloc.training.train``).

    Examples
    --------
    >>> training_options("paper")
    {'min_extent': 0.0, 'min_complete': 0.0, 'max_per_class': 1000}
    """
    return {"min_extent": MIN_EXTENT, "min_complete": 0.0, "max_per_class": 1000, **TRAINING_OPTIONS[_check(name)]}


def config_for(name: str, max_side=None, *, score_threshold=None) -> Config:
    """The :class:`~textloc.Config` of preset ``name``, with the command line's overrides applied.

    ``max_side``: ``None`` keeps the preset's own, ``0`` means no limit, else the longest side
    detection works at; ``score_threshold``: ``None`` keeps the preset's.

    Examples
    --------
    >>> config_for("default").max_side, config_for("default", 0).max_side, config_for("paper", 640).max_side
    (800, None, 640)
    >>> config_for("fast", score_threshold=0.5).score_threshold
    0.5
    """
    config = get_preset(name)[0]
    changes = {}
    if max_side is not None:
        changes["max_side"] = max_side or None
    if score_threshold is not None:
        changes["score_threshold"] = score_threshold
    return dataclasses.replace(config, **changes) if changes else config


def load_preset_model(name: str):
    """The shipped :class:`~textloc.model.SVMModel` of preset ``name`` (loaded once per process)."""
    return _load(_check(name))


@functools.lru_cache(maxsize=None)
def _load(name):
    from .model import SVMModel, load_default_model

    if name == "default":
        return load_default_model()
    return SVMModel.load(get_preset(name)[1])
