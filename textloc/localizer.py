"""The two-step text localizer: candidates (§III-A), then SVM verification (§III-B)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._image import fit_max_side, to_gray
from ._ops import get_ops
from .candidates import extract_candidates, oriented_box
from .config import Config
from .model import SVMModel, load_default_model

__all__ = ["TextRegion", "TextLocalizer", "contains_text", "nms"]


@dataclasses.dataclass(frozen=True)
class TextRegion:
    """A detected text region, in pixels of the image given to ``detect``.

    Attributes
    ----------
    x, y, w, h : int
        Axis-aligned box: columns ``x .. x + w - 1``, rows ``y .. y + h - 1``.
    score : float
        SVM decision value (> ``Config.score_threshold``; larger = more text-like).
    polygon : tuple of 4 (x, y) float pairs
        Minimum-area rectangle of the component's pixels, clockwise from the
        top-left corner, in continuous coordinates (a pixel is a unit square).
    """

    x: int
    y: int
    w: int
    h: int
    score: float
    polygon: tuple

    def to_dict(self) -> dict:
        """JSON-ready built-in types.

        Examples
        --------
        >>> TextRegion(1, 2, 3, 4, 0.5, ((1.0, 2.0), (4.0, 2.0), (4.0, 6.0), (1.0, 6.0))).to_dict()["polygon"][1]
        [4.0, 2.0]
        """
        return {
            "x": int(self.x), "y": int(self.y), "w": int(self.w), "h": int(self.h),
            "score": float(self.score),
            "polygon": [[float(px), float(py)] for px, py in self.polygon],
        }


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float, *, inside: float = 0.8) -> np.ndarray:
    """Indices kept (best score first) after removing duplicates found at several scales.

    1. Greedy non-maximum suppression: a box whose IoU with a better-scoring
       kept box is >= ``iou`` is dropped.
    2. Containment: a kept box lying for >= ``inside`` of its area inside a
       larger kept box is dropped (a word found alone at a fine scale and
       within its whole line at a coarser one: the line is kept).

    Examples
    --------
    >>> b = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 60, 30], [30, 21, 40, 29]], float)
    >>> nms(b, np.array([0.9, 0.8, 0.6, 0.7]), 0.5).tolist()
    [0, 2]
    """
    n = len(boxes)
    order = np.argsort(-scores, kind="stable")
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    iw = np.clip(np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1]), 0, None)
    inter = iw * ih
    overlap = (inter >= iou * (area[:, None] + area[None, :] - inter)).tolist()
    # contained[i][k]: box i lies for >= `inside` of its area in the larger box k
    contained = ((inter >= inside * area[:, None]) & (area[None, :] > area[:, None])).tolist()
    keep = []
    for i in order.tolist():
        if not any(overlap[i][k] for k in keep):
            keep.append(i)
    final = [i for i in keep if not any(contained[i][k] for k in keep if k != i)]
    return np.asarray(final, np.int64).reshape(-1)


class TextLocalizer:
    """Find text regions in an image (Qazanfari & Shiri, arXiv 1709.09634).

    Parameters
    ----------
    config : Config, optional
        Parameters (default ``Config()``).
    model : SVMModel or path-like, optional
        The verification SVM (default: the model shipped in the package).
    backend : {"taichi", "reference"}
        ``"taichi"`` runs the tikernels kernels; ``"reference"`` the same
        pipeline as OpenCV / NumPy / PyWavelets calls (for comparison).

    Notes
    -----
    Safe to call from several threads: kernel launches are serialised.

    Examples
    --------
    >>> import numpy as np
    >>> TextLocalizer().detect(np.zeros((48, 64), np.uint8))
    []
    """

    def __init__(self, config: "Config | None" = None, model=None, *, backend: str = "taichi"):
        if config is None:
            config = Config()
        if not isinstance(config, Config):
            raise TypeError(f"config must be a textloc.Config, got {type(config).__name__}")
        if model is None:
            model = load_default_model()
        elif not isinstance(model, SVMModel):
            model = SVMModel.load(model)
        self.config = config
        self.model = model
        self.backend = backend
        self._ops = get_ops(backend)

    def candidates(self, image):
        """Step 1 only: the :class:`~textloc.candidates.Candidates` of ``image`` (after ``max_side``)."""
        gray = fit_max_side(to_gray(image), self.config.max_side)
        return extract_candidates(gray, self.config, self._ops), gray.shape

    def detect(self, image) -> "list[TextRegion]":
        """Text regions of ``image`` (uint8 grey HxW, BGR HxWx3 or BGRA HxWx4), best first."""
        gray0 = to_gray(image)
        H0, W0 = gray0.shape
        gray = fit_max_side(gray0, self.config.max_side)
        cands = extract_candidates(gray, self.config, self._ops)
        if len(cands) == 0:
            return []
        scores = self.model.decision_function(cands.features)
        ok = np.flatnonzero(scores > self.config.score_threshold)
        if ok.size == 0:
            return []
        keep = ok[nms(cands.boxes[ok], scores[ok], self.config.nms_iou)]
        fx, fy = W0 / gray.shape[1], H0 / gray.shape[0]
        out = []
        for i in keep:
            x0, y0, x1, y1 = cands.boxes[i]
            x = max(0, int(np.floor(x0 * fx + 1e-9)))
            y = max(0, int(np.floor(y0 * fy + 1e-9)))
            x2 = min(W0, int(np.ceil(x1 * fx - 1e-9)))
            y2 = min(H0, int(np.ceil(y1 * fy - 1e-9)))
            poly = np.round(oriented_box(cands, i) * (fx, fy), 2)
            out.append(TextRegion(x, y, x2 - x, y2 - y, float(scores[i]), tuple(map(tuple, poly.tolist()))))
        return out

    def contains_text(self, image) -> bool:
        """Whether any text region is found (the paper's detection step, Fig. 5)."""
        return bool(self.detect(image))

    def warmup(self) -> "TextLocalizer":
        """Compile (or load from the offline cache) every kernel once."""
        rng = np.random.default_rng(0)
        self.detect(rng.integers(0, 256, (64, 96), dtype=np.uint8))
        return self


_DEFAULT_LOCALIZER = None


def contains_text(image) -> bool:
    """Whether ``image`` contains text, with the default localizer (paper Fig. 5).

    Examples
    --------
    >>> import numpy as np
    >>> contains_text(np.full((48, 64), 128, np.uint8))
    False
    """
    global _DEFAULT_LOCALIZER
    if _DEFAULT_LOCALIZER is None:
        _DEFAULT_LOCALIZER = TextLocalizer()
    return _DEFAULT_LOCALIZER.contains_text(image)
