"""textloc: real-time scene-text localization on the CPU.

The two-step method of Qazanfari & Shiri, "Real time text localization for
Indoor Mobile Robot Navigation" (arXiv 1709.09634): morphological candidates
(§III-A), then an SVM on Haar-wavelet moment features (§III-B), with the
pixel work done by Taichi kernels (:mod:`tikernels`); then the text lines are
extracted upright (:func:`extract`) and read by a recognizer (:class:`TextReader`).

>>> import numpy as np, textloc
>>> textloc.TextLocalizer().detect(np.zeros((32, 32), np.uint8))
[]
"""

from .config import Config
from .localizer import TextLocalizer, TextRegion, contains_text
from .model import ModelError, SVMModel
from .errors import ConfigError, ImageError, ImageFileError, ImageTooLargeError, ImageTypeError, TextlocError
from ._image import read_image
from .presets import PRESETS, get_preset
from .extraction import TextCrop, extract
from .reader import ReadResult, TextReader

__version__ = "0.1.0"

__all__ = ["Config", "TextLocalizer", "TextRegion", "contains_text", "SVMModel", "TextClassifier", "ModelError",
           "__version__"]
__all__ += ["TextlocError", "ImageError", "ImageTypeError", "ImageTooLargeError", "ImageFileError", "ConfigError",
            "read_image"]
__all__ += ["PRESETS", "get_preset", "extract", "TextCrop", "TextReader", "ReadResult"]


def __getattr__(name):
    # TextClassifier needs scikit-learn (~1.4 s to import): only load it when asked for.
    if name == "TextClassifier":
        from .classifier import TextClassifier

        return TextClassifier
    raise AttributeError(f"module 'textloc' has no attribute {name!r}")
