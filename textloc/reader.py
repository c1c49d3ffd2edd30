"""Reading (the paper's Fig. 5, all four steps): detect, extract each line, recognize it.

>>> import numpy as np
>>> from textloc.recognizers import Recognizer
>>> class Blank(Recognizer):
...     name = "blank"
...     def recognize(self, crops):
...         return [("", 0.0) for _ in crops]
>>> TextReader(recognizer=Blank()).read(np.zeros((48, 64), np.uint8)).regions
()
"""

from __future__ import annotations

import dataclasses
import time

from .extraction import extract
from .localizer import TextLocalizer
from .recognizers import Recognizer, get_recognizer

__all__ = ["ReadResult", "TextReader"]


@dataclasses.dataclass(frozen=True)
class ReadResult:
    """The lines of one image with what was read in them, and where the time went.

    Attributes
    ----------
    regions : tuple of TextRegion
        :meth:`TextLocalizer.detect`'s lines, in reading order, with ``text`` and ``text_score``
        set (and ``word_texts`` when the text splits into as many words as the line has boxes).
    detect_ms, extract_ms, recognize_ms : float
        Milliseconds in each step; their sum is :attr:`read_ms`.
    """

    regions: tuple
    detect_ms: float
    extract_ms: float
    recognize_ms: float

    @property
    def read_ms(self) -> float:
        return self.detect_ms + self.extract_ms + self.recognize_ms

    @property
    def text(self) -> str:
        """The lines' texts in reading order, one line each (empty readings left out)."""
        return "\n".join(r.text for r in self.regions if r.text)

    def to_dict(self) -> dict:
        return {"regions": [r.to_dict() for r in self.regions], "ms": round(self.detect_ms, 3),
                "read_ms": round(self.read_ms, 3), "extract_ms": round(self.extract_ms, 3),
                "recognize_ms": round(self.recognize_ms, 3)}


class TextReader:
    """Detect text lines, extract each as an upright crop, and hand the crops to a recognizer.

    Parameters
    ----------
    localizer : TextLocalizer, optional
        Default: ``TextLocalizer(preset=preset)``.
    recognizer : str or Recognizer
        A :class:`~textloc.recognizers.Recognizer` or its name (``"auto"``: PP-OCRv5 when
        installed, else Tesseract; :func:`textloc.recognizers.get_recognizer`).
    preset : str
        The localizer's preset when ``localizer`` is not given.

    Recognition runs on the line crops only, never on the whole image, all lines of an image in
    one call (the recognizer batches them).
    """

    def __init__(self, localizer: "TextLocalizer | None" = None, recognizer="auto", *, preset: str = "default"):
        self.localizer = TextLocalizer(preset=preset) if localizer is None else localizer
        self.recognizer = recognizer if isinstance(recognizer, Recognizer) else get_recognizer(recognizer)

    def read(self, image) -> ReadResult:
        """Read ``image`` (uint8 grey, BGR or BGRA): its lines with their text."""
        t0 = time.perf_counter()
        regions = self.localizer.detect(image)
        t1 = time.perf_counter()
        crops = [extract(image, r, height=self.recognizer.height) for r in regions]
        t2 = time.perf_counter()
        read = self.recognizer.recognize(crops) if crops else []
        t3 = time.perf_counter()
        out = []
        for r, (text, score) in zip(regions, read):
            tokens = text.split()
            words = tuple(tokens) if len(tokens) == len(r.words) else ()
            out.append(dataclasses.replace(r, text=text, text_score=float(score), word_texts=words))
        return ReadResult(tuple(out), (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3)

    def warmup(self, *, kernels: bool = True) -> "TextReader":
        """Run the recognizer once (it loads its model), and with ``kernels`` the localizer's
        :meth:`~textloc.TextLocalizer.warmup`."""
        import numpy as np

        if kernels:
            self.localizer.warmup()
        img = np.full((48, 160), 230, np.uint8)
        img[16:32, 20:140:8] = 20
        self.recognizer.recognize([extract(img, [(10, 8), (150, 8), (150, 40), (10, 40)],
                                           height=self.recognizer.height)])
        return self
