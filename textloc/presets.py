"""Named configurations, each with the SVM model trained for it.

``"paper"``
    The method as the paper describes it (Qazanfari & Shiri, arXiv
    1709.09634): :meth:`textloc.Config.paper` — smoothing with S(3,4),
    opening/closing with S(1,5), D = |A - B| (eq. 5), a closing of D, one
    threshold, W/H > 1.5 (eq. 8), density > 0.1 (eq. 9), one scale, the 9
    Haar-DWT moment features (eqs. 10-12) and an RBF SVM.  Where the paper is
    silent the choices of :class:`~textloc.config.Config` apply (documented
    there with their measurements): the smoothing operator (a 3x4 mean),
    the threshold T = floor(0.8 * Otsu level of D) of the closed D, the
    closing size.  Model: ``textloc/models/textloc_paper_svm.npz``, trained
    with this configuration (``textloc train --preset paper``).
``"default"``
    The best configuration the validation measurements justify
    (``bench/ablation.py``, table in ``bench/out/ablation.md``): ``Config()``
    = the paper's chain at three scales (1, 1/2, 1/4, packed), a 3x15
    closing of D at full resolution and 5x15 at the coarser scales, the
    size rule (h >= 7, w >= 14, h <= 0.8 H), 21 features (the 9 + moments
    of |coefficients| + shape), NMS at IoU 0.5 without the containment
    rule, output boxes grown by 0.25 / 0.05 of their height along /
    across the text (``Config.box_pad``), and photos larger than 800 px
    downscaled to 800 first (``Config.max_side``); its SVM is trained with
    fragments of characters and lines labelled non-text
    (``textloc.training.MIN_EXTENT``).  Validation DetEval F / IoU F 0.487
    / 0.333 (0.478 / 0.319 with one 5x15 closing, 0.456 / 0.281 with the
    plain labels too, 0.382 / 0.286 without the padding either) vs 0.146
    / 0.147 for ``"paper"`` (duplicate rate 0 for both).  Model:
    ``textloc/models/textloc_svm.npz`` (``textloc train
    --preset default``).
``"accurate"``
    ``"default"`` with 4 stroke-width and stroke-run features added
    (``Config(features="stroke")``, :mod:`textloc.features`): 5-fold
    DetEval F / IoU F 0.515 / 0.350 against the default's 0.497 / 0.333
    (higher in every fold, on both training sources), for ~0.2-0.4 ms more
    per 640-px image.  Model: ``textloc/models/textloc_accurate_svm.npz``
    (``textloc train --preset accurate``).

Examples
--------
>>> config, path = get_preset("paper")
>>> config.scales, path.name
((1.0,), 'textloc_paper_svm.npz')
>>> get_preset("x")
Traceback (most recent call last):
...
textloc.errors.ConfigError: unsupported preset, got 'x' (accepted: 'default', 'paper', 'accurate')
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

from .config import Config
from .errors import ConfigError

__all__ = ["PRESETS", "TRAINING_OPTIONS", "get_preset", "load_preset_model"]

#: name -> (Config, model file name inside ``textloc/models``)
PRESETS = {
    "default": (Config(), "textloc_svm.npz"),
    "paper": (Config.paper(), "textloc_paper_svm.npz"),
    "accurate": (Config(features="stroke"), "textloc_accurate_svm.npz"),
}

#: name -> options of ``textloc.training.collect`` its shipped model was trained with, where they
#: differ from the defaults: the paper model keeps the plain cover labels (no fragment rule).
TRAINING_OPTIONS = {"default": {}, "paper": {"min_extent": 0.0}, "accurate": {}}


def _check(name) -> str:
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"unsupported preset, got {name!r} (accepted: {', '.join(map(repr, PRESETS))})")
    return name


def get_preset(name: str):
    """``(Config, model path)`` of preset ``name`` (``"default"``, ``"paper"`` or ``"accurate"``)."""
    config, fname = PRESETS[_check(name)]
    return config, Path(str(resources.files("textloc") / "models" / fname))


def load_preset_model(name: str):
    """The shipped :class:`~textloc.model.SVMModel` of preset ``name`` (loaded once per process)."""
    return _load(_check(name))


@functools.lru_cache(maxsize=None)
def _load(name):
    from .model import SVMModel, load_default_model

    if name == "default":
        return load_default_model()
    return SVMModel.load(get_preset(name)[1])
