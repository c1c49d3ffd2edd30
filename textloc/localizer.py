"""The two-step text localizer: candidates (§III-A), then SVM verification (§III-B)."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math

import numpy as np

from ._image import fit_max_side, to_gray
from ._ops import BACKENDS, default_backend, get_ops, loader_for, serving
from . import boxes as _boxes
from .boxes import enclosing_rect, group_lines, nesting_mask, nms, pad_corners, pad_quad
from .candidates import extract_candidates, oriented_box, oriented_corners
from .config import Config
from .errors import TextlocError
from .layout import reading_order, resolve_lines, split_words
from .model import ModelError, SVMModel

__all__ = ["TextRegion", "TextLocalizer", "contains_text", "nms", "group_lines", "pad_quad"]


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
        top-left corner, in continuous coordinates (a pixel is a unit square),
        each corner clipped to ``[0, W] x [0, H]`` as the box is.
    probability : float
        Calibrated probability that the region is text
        (:meth:`textloc.model.SVMModel.probability` of ``score``; NaN with a
        model that has no calibration).  Not in :meth:`to_dict`, whose keys
        are the CLI's JSON schema.
    words : tuple of (x, y, w, h) int tuples
        The word boxes of the line, left to right, in the same pixels
        (:func:`textloc.layout.split_words`, padded by ``Config.word_pad``).
    text, text_score : str or None, float or None
        What a recognizer read in the line and its confidence in [0, 1]
        (:class:`textloc.reader.TextReader`); None when not read.
    word_texts : tuple of str
        The text of each word when the line's text splits into as many words
        as it has boxes; empty otherwise.
    """

    x: int
    y: int
    w: int
    h: int
    score: float
    polygon: tuple
    probability: float = math.nan
    words: tuple = ()
    text: "str | None" = None
    text_score: "float | None" = None
    word_texts: tuple = ()

    def to_dict(self) -> dict:
        """JSON-ready built-in types.

        Examples
        --------
        >>> r = TextRegion(1, 2, 3, 4, 0.5, ((1.0, 2.0), (4.0, 2.0), (4.0, 6.0), (1.0, 6.0)), words=((1, 2, 3, 4),))
        >>> r.to_dict()["polygon"][1], r.to_dict()["words"]
        ([4.0, 2.0], [{'x': 1, 'y': 2, 'w': 3, 'h': 4}])
        """
        out = {
            "x": int(self.x), "y": int(self.y), "w": int(self.w), "h": int(self.h),
            "score": float(self.score),
            "polygon": [[float(px), float(py)] for px, py in self.polygon],
            "words": [{"x": int(x), "y": int(y), "w": int(w), "h": int(h)} for x, y, w, h in self.words],
        }
        if self.word_texts and len(self.word_texts) == len(self.words):
            for word, text in zip(out["words"], self.word_texts):
                word["text"] = str(text)
        if self.text is not None:
            out["text"] = str(self.text)
            out["text_score"] = None if self.text_score is None else float(self.text_score)
        return out


class TextLocalizer:
    """Find text regions in an image (Qazanfari & Shiri, arXiv 1709.09634).

    Parameters
    ----------
    config : Config, optional
        Parameters (default: the configuration of ``preset``).
    model : SVMModel or path-like, optional
        The verification SVM (default: the model shipped for ``preset``).
    preset : {"default", "paper", "fast"}
        Supplies ``config`` and/or ``model`` when they are not given
        (:mod:`textloc.presets`; default ``"default"``).
    backend : {"auto", "taichi", "reference"}
        ``"taichi"`` runs the tikernels kernels; ``"reference"`` the same
        pipeline as OpenCV / NumPy calls, with the same results;
        ``"auto"`` answers with the reference calls while the kernels this
        configuration needs load on a thread of their own (started here,
        once per process and kernel set), then with the kernels
        (:mod:`textloc._ops`): no call waits for Taichi.  Default:
        ``$TEXTLOC_BACKEND``, else ``"auto"``.

    Notes
    -----
    Threading model: one instance may be shared by any number of threads
    and gives each call exactly the serial result.  ``detect`` keeps no
    per-call state on the instance (``config`` and ``model`` are read-only
    after construction); every Taichi kernel launch holds one process-wide
    lock (``tikernels._runtime.LOCK``: Taichi's runtime is not thread-safe),
    and each launch is itself parallel on Taichi's thread pool
    (``TEXTLOC_NUM_THREADS``; on Linux its threads are pinned one per CPU,
    ``TEXTLOC_PIN_THREADS=0`` to leave them free).  Kernels from several threads therefore run
    one at a time; only the NumPy / OpenCV / SVM work between launches
    overlaps, so threads add little throughput.  For more throughput run
    processes (``multiprocessing`` with the ``"spawn"`` or ``"forkserver"``
    start method; each process starts its own runtime: do not fork a process
    that has already run a kernel).  Errors are raised per call and leave the
    instance usable.  Any thread may make the first call: the Taichi runtime
    lives on a thread of its own (``tikernels._runtime``), which builds every
    field Taichi allows only there.

    Examples
    --------
    >>> import numpy as np
    >>> TextLocalizer().detect(np.zeros((48, 64), np.uint8))
    []
    """

    def __init__(self, config: "Config | None" = None, model=None, *, preset: str = "default",
                 backend: "str | None" = None):
        from .presets import get_preset, load_preset_model

        if config is None or model is None:
            preset_config, _ = get_preset(preset)
            if config is None:
                config = preset_config
            if model is None:
                model = load_preset_model(preset)
        if not isinstance(config, Config):
            raise TypeError(f"config must be a textloc.Config, got {type(config).__name__}")
        if not isinstance(model, SVMModel):
            model = SVMModel.load(model)
        if model.feature_set != config.features:
            raise ModelError(f"the model was trained on features {model.feature_set!r} but config.features is "
                             f"{config.features!r}; use a model trained with this config")
        if backend is None:
            backend = default_backend()
        if backend not in BACKENDS:
            raise ValueError(f"unsupported backend, got {backend!r} (accepted: {', '.join(map(repr, BACKENDS))})")
        self.config = config
        self.model = model
        self.backend = backend
        self._loader = None
        if backend != "reference":
            import tikernels

            tikernels.check_environment()  # (a bad TEXTLOC_NUM_THREADS is said now, not in a loader thread)
        if backend == "auto":
            self._loader = loader_for(_kernel_key(config), functools.partial(_warm_kernels, config=config))
        self._fixed = get_ops("reference" if backend == "auto" else backend)

    @property
    def _ops(self):
        """The kernel calls of this call: Taichi's once loaded (``"auto"``), else the fixed backend's.

        In a process forked after the runtime started (Taichi's threads do not survive ``fork()``),
        ``"auto"`` keeps to the reference calls, saying so once, and ``"taichi"`` raises
        :class:`~textloc.errors.TextlocError` naming the start methods that work."""
        if self._loader is not None and self._loader.ready.is_set():
            if not _forked():
                return get_ops("taichi")
            _say_forked()
        elif self.backend == "taichi" and _forked():
            raise TextlocError("this process was forked after the Taichi runtime had started, and Taichi's threads "
                               "do not survive fork(): use the 'spawn' or 'forkserver' start method of "
                               "multiprocessing, or backend='auto' / 'reference'")
        return self._fixed

    def _called(self) -> None:
        """A call returned: an ``"auto"`` loader waiting for it may start (:class:`textloc._ops.KernelLoader`)."""
        if self._loader is not None and not self._loader.ready.is_set():
            self._loader.go()

    def _working_gray(self, image) -> np.ndarray:
        """``image`` in grey at the size detection works at (``Config.max_side``)."""
        return fit_max_side(to_gray(image), self.config.max_side)

    def candidates(self, image):
        """Step 1 only: the :class:`~textloc.candidates.Candidates` of ``image`` (after ``max_side``)."""
        gray = self._working_gray(image)
        return extract_candidates(gray, self.config, self._ops), gray.shape

    def detect(self, image) -> "list[TextRegion]":
        """Text lines of ``image`` (uint8 grey HxW, BGR HxWx3 or BGRA HxWx4) with their words, in
        reading order (:func:`textloc.layout.reading_order`: top to bottom, then left to right)."""
        with self._serving():
            gray0 = to_gray(image)
            H0, W0 = gray0.shape
            return self._detect(fit_max_side(gray0, self.config.max_side), W0, H0)

    def _serving(self):
        """Around a call: while an ``"auto"`` loader loads, :func:`textloc._ops.serving` (it steps aside)."""
        if self._loader is not None and not self._loader.ready.is_set():
            return serving()
        return contextlib.nullcontext()

    def detect_reduced(self, image, size) -> "list[TextRegion]":
        """:meth:`detect` of an image given as a smaller copy (``image``) of one of ``size = (width,
        height)`` pixels, such as :func:`textloc._image.read_reduced` decodes: the regions are in the
        pixels of the full image.  ``image`` is brought to ``Config.max_side`` as :meth:`detect` brings
        its input (a copy at most that large is used as it is).

        Examples
        --------
        >>> TextLocalizer().detect_reduced(np.zeros((48, 64), np.uint8), (128, 96))
        []
        """
        gray = to_gray(image)
        W0, H0 = (int(v) for v in size)
        if W0 < gray.shape[1] or H0 < gray.shape[0]:
            raise ValueError(f"size must be at least the image's, got {size!r} for an image of shape {gray.shape}")
        with self._serving():
            return self._detect(fit_max_side(gray, self.config.max_side), W0, H0)

    def _detect(self, gray, W0, H0) -> "list[TextRegion]":
        """:meth:`detect` of ``gray`` at its working size, for an input of ``W0 x H0`` pixels."""
        cands, scores, groups, bands = self._lines(gray)
        if not groups:
            self._called()
            return []
        Hw, Ww = gray.shape
        fx, fy = W0 / Ww, H0 / Hw
        along, across = self.config.box_pad
        prob = self.model.probability(scores) if self.model.calibrated else None
        boxes, polys, best, words = [], [], [], []
        for members, band in zip(groups, bands):
            if band is not None:  # a row cut out of a block: as wide as the ink of its words
                x0, y0, x1, y1 = band
                quads = split_words(gray, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)], gap=self.config.word_gap,
                                    min_gap=self.config.word_min_gap)
                x0 = max(x0, min(px for q in quads for px, _ in q))
                x1 = min(x1, max(px for q in quads for px, _ in q))
                corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
                row = members[1:]  # (members[0] is the block)
                best.append(row[int(np.argmax(scores[row]))])
            elif len(members) == 1:
                x0, y0, x1, y1 = cands.boxes[members[0]].tolist()
                corners = oriented_corners(cands, int(members[0]))
                best.append(members[0])
            else:
                x0, y0 = cands.boxes[members, :2].min(axis=0).tolist()
                x1, y1 = cands.boxes[members, 2:].max(axis=0).tolist()
                corners = enclosing_rect(np.concatenate([oriented_box(cands, int(i)) for i in members])).tolist()
                best.append(members[int(np.argmax(scores[members]))])
            if along or across:  # Config.box_pad
                h = y1 - y0
                x0, x1 = max(0.0, x0 - along * h), min(float(Ww), x1 + along * h)
                y0, y1 = max(0.0, y0 - across * h), min(float(Hw), y1 + across * h)
            x = max(0, math.floor(x0 * fx + 1e-9))
            y = max(0, math.floor(y0 * fy + 1e-9))
            boxes.append((x, y, min(W0, math.ceil(x1 * fx - 1e-9)) - x, min(H0, math.ceil(y1 * fy - 1e-9)) - y))
            if along or across:  # (pad_corners clips to the image)
                polys.append(pad_corners(corners, along, across, Ww, Hw))
            else:  # a rotated rectangle around a component at the border pokes out of the image: clip it too
                polys.append([(min(max(px, 0.0), float(Ww)), min(max(py, 0.0), float(Hw))) for px, py in corners])
            words.append(self._words(gray, corners, (fx, fy), boxes[-1]))
        polys = np.round(np.asarray(polys, np.float64) * (fx, fy), 2).tolist()  # (all regions at once)
        if self.config.lines:
            keep, words = _not_nested(boxes, words)
        else:
            keep = range(len(boxes))
        order = [keep[k] for k in reading_order(np.array([boxes[i] for i in keep], np.float64).reshape(-1, 4)
                                                 @ _XYWH_TO_XYXY).tolist()]
        out = []
        for k in order:
            (x, y, w, h), poly, b = boxes[k], polys[k], best[k]
            p = math.nan if prob is None else float(prob[b])
            out.append(TextRegion(x, y, w, h, float(scores[b]), tuple(map(tuple, poly)), p, words=words[k]))
        self._called()
        return out

    def _words(self, gray, corners, f, line) -> tuple:
        """The word boxes of the line ``corners`` (working pixels) in input pixels, padded by
        ``Config.word_pad`` and clipped to the ``line``'s box ``x, y, w, h`` (input pixels)."""
        cfg = self.config
        quads = split_words(gray, corners, gap=cfg.word_gap, min_gap=cfg.word_min_gap)
        (fx, fy), (a, c), (lx, ly, lw, lh) = f, cfg.word_pad, line
        Hw, Ww = gray.shape
        out = []
        for q in quads:
            q = pad_corners(q, a, c, Ww, Hw) if a or c else q
            xs, ys = [float(px) * fx for px, _ in q], [float(py) * fy for _, py in q]  # (Python floats: as the arrays)
            x, y = max(lx, math.floor(min(xs) + 1e-9)), max(ly, math.floor(min(ys) + 1e-9))
            x1, y1 = min(lx + lw, math.ceil(max(xs) - 1e-9)), min(ly + lh, math.ceil(max(ys) - 1e-9))
            out.append((x, y, max(0, x1 - x), max(0, y1 - y)))
        return tuple(out)

    def verified(self, gray: np.ndarray):
        """Steps 1 and 2 on a grey image already at its working size: ``(candidates, scores, groups)``.

        ``scores`` holds the SVM decision value of every candidate; ``groups``
        the candidate indices (an int array) of each verified region, best
        first: one candidate each, or a text line's candidates with
        ``Config.group_lines`` (:meth:`detect` then resolves them into lines).
        """
        cands = extract_candidates(gray, self.config, self._ops)
        if len(cands) == 0:
            return cands, np.zeros(0), []
        scores = self.model.decision_function(cands.features)
        ok = np.flatnonzero(scores > self.config.score_threshold)
        if ok.size == 0:
            return cands, scores, []
        if self.config.nms:
            keep = ok[nms(cands.boxes[ok], scores[ok], self.config.nms_iou, contain=self.config.nms_contain)]
        else:
            keep = ok[np.argsort(-scores[ok], kind="stable")]
        if not self.config.group_lines or keep.size < 2:
            groups = [keep[i : i + 1] for i in range(keep.size)]
        else:
            groups = [keep[g] for g in group_lines(cands.boxes[keep], gap=self.config.group_gap)]
            groups.sort(key=lambda g: -scores[g].max())
        return cands, scores, groups

    def _lines(self, gray: np.ndarray):
        """:meth:`verified`, its groups resolved into text lines (``Config.lines``, :mod:`textloc.layout`):
        ``(candidates, scores, groups, bands)``, ``bands[k]`` the box ``x0, y0, x1, y1`` of line ``k`` when it
        is a row cut out of a block (its group: the block's candidates, then the row's), else None."""
        cands, scores, groups = self.verified(gray)
        cfg = self.config
        if not cfg.lines or len(groups) < 2:
            return cands, scores, groups, [None] * len(groups)
        union = np.array([np.concatenate([cands.boxes[g, :2].min(axis=0), cands.boxes[g, 2:].max(axis=0)])
                          for g in groups])
        lines = resolve_lines(union, blob_ratio=cfg.line_plate_ratio, cover=cfg.line_plate_cover,
                              block_cover=cfg.line_block_cover, bands=cfg.line_bands)
        out = [(np.concatenate([groups[k] for k in line.members]), line.box if line.band else None) for line in lines]
        out.sort(key=lambda gb: -scores[gb[0]].max())
        return cands, scores, [g for g, _ in out], [b for _, b in out]

    def contains_text(self, image) -> bool:
        """Whether any text region is found (the paper's detection step, Fig. 5).

        ``detect`` returns one region per group of :meth:`verified`, so this is
        ``bool(verified(...)[2])``, computed without the output stage: a group exists as soon as one
        candidate scores above ``Config.score_threshold``, since NMS keeps the best of what scores
        above it, line grouping puts every kept box in a group, and the text lines of
        :func:`textloc.layout.resolve_lines` keep at least the outermost of their regions (the
        "inside" relation asks for a strictly larger box, so one is outermost).  No boxes, polygons,
        words, NMS or layout are computed.
        """
        with self._serving():
            cands = extract_candidates(self._working_gray(image), self.config, self._ops)
            found = len(cands) > 0 and bool((self.model.decision_function(cands.features) > self.config.score_threshold).any())
        self._called()
        return found

    def warmup(self) -> "TextLocalizer":
        """Compile (or load from the offline cache) every kernel this configuration uses, and return
        once they are ready (``"auto"``: wait for its loader; an error loading them is raised)."""
        if self._loader is not None:
            self._loader.wait()
        elif self.backend == "taichi":
            _warm_kernels(self._fixed, config=self.config)
        return self


def _forked() -> bool:
    import sys

    tk = sys.modules.get("tikernels")  # (never imported: never started, so never forked from a runtime)
    return tk is not None and tk.forked()


_SAID_FORKED = []


def _say_forked() -> None:
    if not _SAID_FORKED:
        _SAID_FORKED.append(True)
        import sys

        print("textloc: this process was forked after the Taichi kernels had loaded: it uses the reference calls "
              "(the same results, slower; the 'spawn' or 'forkserver' start method keeps the kernels)",
              file=sys.stderr, flush=True)


def _kernel_key(config: Config):
    """What decides which Taichi kernels (and variants) a configuration compiles."""
    return (config.smooth, config.threshold_mode, config.features, config.connectivity)


def _warm_kernels(ops, *, config: Config) -> None:
    """Run every kernel ``config`` uses once, on a small image: candidate maps and labelling of all its
    passes, the feature kernels of its feature set (whether or not the image gives a candidate)."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (64, 96), dtype=np.uint8)
    img[20:30, 10:80:6] = 0  # (strokes, so that candidates and the feature path run too)
    extract_candidates(img, config, ops)
    rects = np.array([[0, 0, 16, 8], [10, 20, 40, 12]], np.int32)
    if config.features == "paper":
        ops.dwt_moments(img, rects)
    else:
        ops.dwt_moments(img, rects, magnitudes=True)
    if config.features == "stroke":
        ops.stroke_stats(img, rects)


#: ``(x, y, w, h) @ _XYWH_TO_XYXY`` = ``(x0, y0, x1, y1)``
_XYWH_TO_XYXY = np.array([[1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]], np.float64)


def _not_nested(boxes: list, words: list):
    """``(indices of the lines kept, words)`` once nesting made by the padding is undone.

    The lines of :func:`textloc.layout.resolve_lines` do not nest, but their padded boxes may: a
    short line beside a taller one falls inside the other's margin.  Such a line is dropped (its
    text lies in the other), and so is a word lying inside a larger word of another line."""
    keep = [k for k, n in enumerate(_nested(boxes)) if not n]
    flat = [(k, w) for k in keep for w in words[k]]
    if len(flat) > 1:
        nested = _nested([w for _, w in flat])
        words = list(words)
        for k in keep:
            words[k] = tuple(w for (j, w), n in zip(flat, nested) if j == k and not n)
    return keep, words


def _nested(xywh: list) -> list:
    """:func:`~textloc.boxes.nesting_mask` of the integer ``x, y, w, h`` boxes of one detection, as a
    list (a few boxes: compared in Python without the array checks, the same results)."""
    if len(xywh) <= _boxes.SMALL:
        return _boxes._nested_rows(xywh)
    return nesting_mask(np.asarray(xywh, np.float64).reshape(-1, 4)).tolist()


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
