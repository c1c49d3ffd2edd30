"""Reading: TextReader's wiring (with a recognizer written here) and the two real recognizers."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest
from conftest import REPO

from textloc import TextLocalizer
from textloc import recognizers as R
from textloc.extraction import TextCrop
from textloc.reader import TextReader

DOORPLATE = REPO / "examples" / "doorplate.png"


class Widths(R.Recognizer):
    """Reads each crop as 'w<width> h<height>' with score 0.5; remembers what it was given."""

    name = "widths"
    height = 40

    def __init__(self):
        self.calls = []

    def recognize(self, crops):
        self.calls.append(list(crops))
        return [(f"w{c.gray.shape[1]} h{c.gray.shape[0]}", 0.5) for c in crops]


def _norm(text):
    return re.sub(r"[^A-Z0-9]", "", text.upper()).replace("O", "0")


def test_reader_hands_every_line_crop_to_the_recognizer_once():
    img = cv2.imread(str(DOORPLATE))
    rec = Widths()
    res = TextReader(recognizer=rec).read(img)
    lines = TextLocalizer().detect(img)
    assert len(rec.calls) == 1 and len(rec.calls[0]) == len(lines) == len(res.regions) > 0  # one batch
    assert all(isinstance(c, TextCrop) and c.gray.shape[0] == 40 for c in rec.calls[0])
    for r, line, crop in zip(res.regions, lines, rec.calls[0]):
        assert (r.x, r.y, r.w, r.h, r.words) == (line.x, line.y, line.w, line.h, line.words)  # the same lines
        assert r.text == f"w{crop.gray.shape[1]} h40" and r.text_score == 0.5
        # two tokens: word texts only where the line has two word boxes
        assert r.word_texts == (tuple(r.text.split()) if len(r.words) == 2 else ())
    d = res.to_dict()
    assert d["read_ms"] >= d["ms"] > 0 and d["read_ms"] == pytest.approx(d["ms"] + d["extract_ms"] + d["recognize_ms"],
                                                                        abs=2e-3)
    assert all(reg["text"] and reg["text_score"] == 0.5 for reg in d["regions"])
    json.dumps(d, allow_nan=False)
    assert res.text.count("\n") == len(lines) - 1


def test_recognizer_errors(monkeypatch):
    with pytest.raises(ValueError, match="unsupported recognizer, got 'x'"):
        R.get_recognizer("x")
    monkeypatch.setattr(R.importlib.util, "find_spec", lambda name: None)
    R.get_recognizer.cache_clear()
    try:
        with pytest.raises(R.RecognizerUnavailable, match=r"no text recognizer is installed: pip install"):
            R.get_recognizer("auto")
        with pytest.raises(R.RecognizerUnavailable, match=r"pip install 'textloc\[ocr\]'"):
            R.PPOCRRecognizer()
    finally:
        R.get_recognizer.cache_clear()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ppocr", "tesseract"])
def test_real_recognizers_read_the_bundled_door_plates(name):
    if name not in R.available_recognizers():
        pytest.skip(f"{name} is not installed ({R.INSTALL})")
    img = cv2.imread(str(DOORPLATE))
    res = TextReader(recognizer=name).read(img)
    read = {_norm(r.text) for r in res.regions}
    assert {"EXITSTAIRS", "R00M214", "R0B0TICSLAB"} <= read, read  # (O and 0 count as one)
    assert all(0.0 <= r.text_score <= 1.0 for r in res.regions)
    # each line's text split at its two word boxes (PP-OCRv5 runs "ROOM 214" together: the space is put
    # back where the word boxes have their gap)
    assert all(len(r.word_texts) == len(r.words) == 2 for r in res.regions), [(r.text, r.words) for r in res.regions]


@pytest.mark.slow
def test_ppocr_batches_give_the_unbatched_result():
    if "ppocr" not in R.available_recognizers():
        pytest.skip(f"ppocr is not installed ({R.INSTALL})")
    img = cv2.imread(str(DOORPLATE))
    from textloc.extraction import extract

    rec = R.get_recognizer("ppocr")
    crops = [extract(img, r, height=rec.height) for r in TextLocalizer().detect(img)]
    together = rec.recognize(crops)
    alone = [rec.recognize([c])[0] for c in crops]
    assert [t for t, _ in together] == [t for t, _ in alone]
    assert np.allclose([s for _, s in together], [s for _, s in alone], atol=0.02)
