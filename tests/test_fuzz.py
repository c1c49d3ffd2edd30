"""Property-based fuzzing of the public API, of every tikernels entry point, and of the image-file reader.

Each target gets random shapes, dtypes, contents and options (valid and not).
The property is the same everywhere: a call either returns the right result
(checked against the reference: OpenCV / NumPy / PyWavelets, or the
``"reference"`` backend) or raises the documented error class; anything else
(another exception, a crash, a hang) fails.  Sized to run in ~20 s here
(``derandomize=True``: CI sees the same cases each run); ``bench/fuzz.py``
runs the same targets with >= 10,000 random cases.
"""

import collections
import dataclasses
import io
import json
import math
import os

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import tikernels
from textloc import Config, TextLocalizer
from textloc._image import decode_image, to_gray
from textloc.errors import ConfigError, ImageError
from textloc.model import load_default_model
from tikernels import reference

#: Cases run per target (``bench/fuzz.py`` reads it).
CASES = collections.Counter()

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])

#: name -> (strategies, body) of every fuzz target, for ``bench/fuzz.py``.
TARGETS = {}


def target(*strategies, max_examples=40):
    """Register ``fn`` as a fuzz target and make it a hypothesis test with the CI settings."""

    def wrap(fn):
        TARGETS[fn.__name__] = (strategies, fn)
        return settings(FUZZ, max_examples=max_examples)(given(*strategies)(fn))

    return wrap


# ------------------------------------------------------------------ strategies
DTYPES = [np.uint8, np.uint8, np.uint8, np.bool_, np.int8, np.int16, np.uint16, np.int64, np.float32,
          np.float64, np.complex64]


@st.composite
def arrays(draw, *, min_dims=0, max_dims=4, max_side=48, dtypes=DTYPES):
    """Arrays of any dtype/shape; integer and float arrays often hold whole values in 0..255 (convertible)."""
    dt = np.dtype(draw(st.sampled_from(dtypes)))
    if draw(st.integers(0, 4)) == 0:
        shape = draw(hnp.array_shapes(min_dims=min_dims, max_dims=max_dims, min_side=0, max_side=5))
    else:
        shape = (draw(st.integers(1, max_side)), draw(st.integers(1, max_side)))
        if max_dims >= 3 and draw(st.booleans()):
            shape += (draw(st.sampled_from([1, 2, 3, 4])),)
    if dt.kind in "iuf" and dt != np.uint8 and draw(st.booleans()):
        elements = st.integers(0, 127 if dt == np.int8 else 255)
    elif dt.kind == "f":
        elements = st.floats(allow_nan=True, allow_infinity=True, width=dt.itemsize * 8)
    else:
        elements = None
    fill = st.nothing() if draw(st.booleans()) else None
    a = draw(hnp.arrays(dt, shape, elements=elements, fill=fill))
    view = draw(st.sampled_from(["plain", "plain", "reversed", "fortran", "readonly", "strided"]))
    if view == "reversed" and a.ndim >= 1:
        a = a[::-1]
    elif view == "fortran":
        a = np.asfortranarray(a)
    elif view == "readonly":
        a.flags.writeable = False
    elif view == "strided" and a.ndim >= 2:
        big = np.zeros((a.shape[0] * 2,) + a.shape[1:], a.dtype)
        big[::2] = a
        a = big[::2]
    return a


def lossless_u8(a):
    """``a`` as uint8 when it is a non-empty 2-D array whose values convert exactly (else None), independently
    of ``tikernels._validate``."""
    a = np.asarray(a)
    if a.ndim != 2 or a.size == 0 or a.dtype.kind not in "buif":
        return None
    if a.dtype.kind == "b":
        return a.astype(np.uint8)
    with np.errstate(invalid="ignore"):
        ok = np.all((a >= 0) & (a <= 255) & (a == np.floor(a))) if a.dtype.kind == "f" else np.all((a >= 0) & (a <= 255))
    return a.astype(np.uint8) if ok else None


JUNK = [None, "3", b"3", 3.5, float("nan"), -1, 0, True, (), (3,), (3, 3, 3), [3, 3], (1.5, 2), (True, 2), (0, 3),
        (3, 0), (256, 1), (2**40, 1), {"a": 1}, object()]
ksizes = st.one_of(st.tuples(st.integers(1, 9), st.integers(1, 13)), st.tuples(st.integers(1, 255), st.integers(1, 3)),
                   st.sampled_from(JUNK))


def _valid_ksize(k, limit=255):
    """A pair (tuple, list...) of two ints (not bools) in [1, limit]."""
    return (isinstance(k, (tuple, list)) and len(k) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= limit for v in k))


def _refuses(exc, *allowed):
    assert isinstance(exc, allowed), f"undocumented {type(exc).__name__}: {exc}"
    assert str(exc), "an error must say what is wrong"


# ------------------------------------------------------------------ tikernels entry points
MORPH = ["erode", "dilate", "opening", "closing"]


@pytest.mark.slow
@target(st.sampled_from(MORPH + ["box_filter"]), arrays(max_dims=3), ksizes)
def test_fuzz_morphology(name, image, ksize):
    CASES["tikernels." + name] += 1
    u8 = lossless_u8(image)
    try:
        got = getattr(tikernels, name)(image, ksize)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        valid = u8 is not None and _valid_ksize(ksize) and (name != "box_filter" or ksize[0] * ksize[1] <= 256)
        assert not valid, f"valid input refused: {exc}"
        return
    assert u8 is not None and _valid_ksize(ksize)
    np.testing.assert_array_equal(got, getattr(reference, name)(u8, ksize))


@pytest.mark.slow
@target(arrays(max_dims=3), st.one_of(st.integers(-300, 600), st.sampled_from(JUNK)),
       st.one_of(st.integers(-2, 300), st.sampled_from([None, 1.0, True])))
def test_fuzz_threshold(image, thresh, maxval):
    CASES["tikernels.threshold"] += 1
    u8 = lossless_u8(image)
    try:
        got = tikernels.threshold(image, thresh, maxval=maxval)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (thresh, maxval))
        assert not (u8 is not None and ints and 0 <= maxval <= 255), f"valid input refused: {exc}"
        return
    np.testing.assert_array_equal(got, np.where(u8 > thresh, maxval, 0).astype(np.uint8))


@pytest.mark.slow
@target(arrays(max_dims=3, max_side=20), arrays(max_dims=3, max_side=20), st.booleans())
def test_fuzz_absdiff(a, b, same_shape):
    CASES["tikernels.absdiff"] += 1
    if same_shape and a.ndim == 2 and a.size:
        b = np.asarray(b).ravel()[: a.size]
        b = np.resize(b, a.shape) if b.size else np.zeros(a.shape, a.dtype)
    ua, ub = lossless_u8(a), lossless_u8(b)
    try:
        got = tikernels.absdiff(a, b)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        assert not (ua is not None and ub is not None and ua.shape == ub.shape), f"valid input refused: {exc}"
        return
    np.testing.assert_array_equal(got, cv2.absdiff(ua, ub))


@pytest.mark.slow
@target(st.sampled_from(["erode", "threshold", "absdiff"]), st.data())
def test_fuzz_out_argument(name, data):
    CASES["tikernels.out="] += 1
    img = data.draw(hnp.arrays(np.uint8, (data.draw(st.integers(1, 20)), data.draw(st.integers(1, 70)))))
    kind = data.draw(st.sampled_from(["good", "fortran", "strided", "readonly", "wrong-dtype", "wrong-shape",
                                      "the-input", "list"]))
    h, w = img.shape
    out = {"good": lambda: np.empty((h, w), np.uint8), "fortran": lambda: np.asfortranarray(np.empty((h, w), np.uint8)),
           "strided": lambda: np.empty((h, 2 * w), np.uint8)[:, ::2], "readonly": lambda: np.zeros((h, w), np.uint8),
           "wrong-dtype": lambda: np.empty((h, w), np.int16), "wrong-shape": lambda: np.empty((h + 1, w), np.uint8),
           "the-input": lambda: img, "list": lambda: [[0] * w] * h}[kind]()
    if kind == "readonly":
        out.flags.writeable = False
    src = img.copy()
    expected = {"erode": lambda: reference.erode(src, (3, 3)), "threshold": lambda: reference.threshold(src, 100),
                "absdiff": lambda: cv2.absdiff(src, src[::-1].copy())}[name]()
    try:
        got = {"erode": lambda: tikernels.erode(img, (3, 3), out=out),
               "threshold": lambda: tikernels.threshold(img, 100, out=out),
               "absdiff": lambda: tikernels.absdiff(img, src[::-1].copy(), out=out)}[name]()
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        assert kind in ("readonly", "wrong-dtype", "wrong-shape", "list"), f"valid out refused: {exc}"
        np.testing.assert_array_equal(img, src)  # nothing written on a refusal
        return
    assert kind in ("good", "fortran", "strided", "the-input")
    assert got is out
    np.testing.assert_array_equal(got, expected)


@pytest.mark.slow
@target(arrays(max_dims=3), st.data())
def test_fuzz_candidate_map(image, data):
    CASES["tikernels.candidate_map"] += 1
    kw = {}
    for key, strat in [
        ("smooth", st.sampled_from(["morph", "box", "none", "MORPH", "", None, 1])),
        ("smooth_size", ksizes), ("se_size", ksizes), ("close_size", ksizes),
        ("threshold_mode", st.sampled_from(["mean", "otsu", "fixed", "Otsu", None])),
        ("threshold_factor", st.one_of(st.floats(-1, 3), st.sampled_from([float("nan"), float("inf"), True, "1", None, 0, 64]))),
        ("threshold_value", st.one_of(st.none(), st.integers(-2, 300), st.sampled_from([1.0, True, "5"]))),
    ]:
        if data.draw(st.booleans()):
            kw[key] = data.draw(strat)
    u8 = lossless_u8(image)
    try:
        mask, t = tikernels.candidate_map(image, **kw)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        return
    assert u8 is not None
    ref_mask, ref_t = reference.candidate_map(u8, **kw)
    assert t == ref_t
    np.testing.assert_array_equal(mask, ref_mask)


_grey = st.builds(lambda h, w, seed: np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8),
                  st.integers(1, 40), st.integers(1, 70), st.integers(0, 2**16))


@pytest.mark.slow
@target(st.lists(st.one_of(_grey, _grey, _grey, arrays(max_dims=3, max_side=40)), min_size=1, max_size=3), st.data(),
        max_examples=60)
def test_fuzz_candidate_regions(images, data):
    CASES["tikernels.candidate_regions"] += 1
    good = st.lists(st.tuples(st.integers(1, 9), st.integers(1, 13)), min_size=len(images), max_size=len(images))
    closes = data.draw(st.one_of(good, good, st.lists(ksizes, min_size=len(images), max_size=len(images)),
                                 st.sampled_from([None, [(3, 9)], "3x9"])))
    connectivity = data.draw(st.sampled_from([8, 4, 8, 6, True, None]))
    kw = {"threshold_mode": data.draw(st.sampled_from(["otsu", "mean", "fixed", "x"]))}
    if kw["threshold_mode"] == "fixed" and data.draw(st.booleans()):
        kw["threshold_value"] = data.draw(st.integers(-1, 256))
    as_list = data.draw(st.sampled_from([list, tuple, list, list, list, np.array]))
    packed = data.draw(st.sampled_from([False, True, True, "yes", 1, None]))
    try:
        arg = as_list(images) if as_list is not np.array else np.zeros((2, 4, 4), np.uint8)
        got = tikernels.candidate_regions(arg, close_sizes=closes, connectivity=connectivity, packed=packed, **kw)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        return
    u8s = [lossless_u8(g) for g in images]
    assert all(u is not None for u in u8s) and connectivity in (4, 8) and connectivity is not True
    assert isinstance(packed, bool)
    for u8, cs, (mask, t, stats) in zip(u8s, closes, got):
        ref_mask, ref_t = reference.candidate_map(u8, close_size=cs, **kw)
        assert t == ref_t
        if packed:  # a tikernels.PackedMask: unpacked whole and as a slice of any bounds
            assert isinstance(mask, tikernels.PackedMask) and mask.shape == ref_mask.shape
            rows = slice(*data.draw(st.tuples(st.integers(-50, 50) | st.none(), st.integers(-50, 50) | st.none())))
            cols = slice(*data.draw(st.tuples(st.integers(-80, 80) | st.none(), st.integers(-80, 80) | st.none())))
            np.testing.assert_array_equal(np.asarray(mask[rows, cols]), ref_mask[rows, cols])
            mask = np.asarray(mask)
        np.testing.assert_array_equal(mask, ref_mask)
        np.testing.assert_array_equal(stats, tikernels.label(ref_mask, connectivity=connectivity)[0])


def _same_partition(a, b):
    pairs = set(zip(a.ravel().tolist(), b.ravel().tolist()))
    fwd, bwd = {}, {}
    for x, y in pairs:
        assert fwd.setdefault(x, y) == y and bwd.setdefault(y, x) == x, "labelings differ"
    assert fwd.get(0, 0) == 0


@pytest.mark.slow
@target(arrays(max_dims=3, max_side=64), st.sampled_from([8, 4, 8, 6, 0, True, "8", 8.0, None]),
       st.sampled_from([False, True, True, 1, None, "yes"]))
def test_fuzz_label(mask, connectivity, return_labels):
    CASES["tikernels.label"] += 1
    u8 = lossless_u8(mask)
    try:
        stats, labels = tikernels.label(mask, connectivity=connectivity, return_labels=return_labels)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        valid = (u8 is not None and connectivity in (4, 8) and type(connectivity) is int
                 and type(return_labels) is bool)
        assert not valid, f"valid input refused: {exc}"
        return
    ref_stats, ref_labels = reference.label(u8, connectivity=connectivity, return_labels=True)
    assert sorted(map(tuple, stats.tolist())) == sorted(map(tuple, ref_stats.tolist()))
    if return_labels:
        _same_partition(labels, ref_labels)
    else:
        assert labels is None


@pytest.mark.slow
@target(arrays(max_dims=3, max_side=40), st.data())
def test_fuzz_wavelet(image, data):
    CASES["tikernels.haar_dwt+dwt_moments"] += 1
    u8 = lossless_u8(image)
    try:
        got = tikernels.haar_dwt(image)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        assert u8 is None, f"valid input refused: {exc}"
        return
    for g, r in zip(got, reference.haar_dwt(u8)):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-9)
    h, w = u8.shape
    kind = data.draw(st.sampled_from(["inside", "inside", "any", "float", "empty", "junk"]))
    if kind == "inside":
        n = data.draw(st.integers(1, 6))
        rects = []
        for _ in range(n):
            x, y = data.draw(st.integers(0, w - 1)), data.draw(st.integers(0, h - 1))
            rects.append((x, y, data.draw(st.integers(1, w - x)), data.draw(st.integers(1, h - y))))
    elif kind == "any":
        rects = data.draw(hnp.arrays(np.int64, (data.draw(st.integers(0, 4)), 4), elements=st.integers(-3, 60)))
    elif kind == "float":
        rects = data.draw(hnp.arrays(np.float64, (2, 4), elements=st.floats(-2, 50)))
    elif kind == "empty":
        rects = np.zeros((0, 4), np.int64)
    else:
        rects = data.draw(st.sampled_from(JUNK + [[(0, 0, 1)], np.zeros((2, 5)), [[0, 0, 1, 1]] * 2]))
    try:
        moments = tikernels.dwt_moments(image, rects)
    except Exception as exc:
        _refuses(exc, TypeError, ValueError)
        assert kind not in ("inside", "empty"), f"valid rects refused: {exc}"
        return
    ref = reference.dwt_moments(u8, np.asarray(rects, np.int64).reshape(-1, 4))
    scale = np.maximum(np.abs(ref), 1.0)
    # a 3rd central moment is a difference of terms of the size m2^1.5: the float reference's cancellation
    # error scales with them, not with the (possibly zero) result (the kernel sums exactly in integers)
    scale[:, 2::3] = np.maximum(scale[:, 2::3], np.abs(ref[:, 1::3]) ** 1.5)
    assert np.all(np.abs(moments - ref) <= 1e-9 * scale)
    # the same image and rectangles (validated by the same code) for the stroke statistics
    r = np.asarray(rects, np.int64).reshape(-1, 4)
    got = tikernels.stroke_stats(image, rects)
    want = reference.stroke_stats(u8, r)
    np.testing.assert_array_equal(got[:, :6], want[:, :6])
    np.testing.assert_allclose(got[:, 6:], want[:, 6:], rtol=1e-12, atol=0)


# ------------------------------------------------------------------ the public API
_LOC = {}


def _loc(backend="taichi"):
    if backend not in _LOC:
        _LOC[backend] = TextLocalizer(backend=backend)
    return _LOC[backend]


@pytest.mark.slow
@target(arrays(max_dims=4, max_side=96), max_examples=60)
def test_fuzz_detect(image):
    CASES["TextLocalizer.detect"] += 1
    try:
        regions = _loc().detect(image)
    except Exception as exc:
        _refuses(exc, ImageError)
        assert not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.size
                    and (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3, 4)))), f"refused: {exc}"
        return
    h, w = image.shape[:2]
    assert all(0 <= r.x and 0 <= r.y and 1 <= r.w and 1 <= r.h and r.x + r.w <= w and r.y + r.h <= h
               for r in regions)
    ref = _loc("reference").detect(image)
    assert [(r.x, r.y, r.w, r.h) for r in regions] == [(r.x, r.y, r.w, r.h) for r in ref]
    assert [r.score for r in regions] == pytest.approx([r.score for r in ref], rel=1e-7, abs=1e-9)
    assert _loc().contains_text(image) is bool(regions)


_JUNK_VALUES = [None, "x", "", -1, 0, 1, 2, 3, 0.0, 0.5, 1.5, 16, 255, 256, 10**9, float("nan"), float("inf"),
                True, False, (), (1,), (3, 3), (1, 5), (0, 3), (3, 9), (1.0, 0.5), (0.5,), [3, 3], "otsu", "mean",
                "fixed", "box", "morph", "none", 4, 8, 640]


def _plausible(default):
    """Values of the default's kind (mostly valid) for a Config field."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, tuple) and all(isinstance(v, int) for v in default):
        return st.tuples(st.integers(1, 15), st.integers(1, 15))
    if isinstance(default, tuple):
        return st.lists(st.sampled_from([1.0, 0.5, 0.25, 0.75, 0.3]), min_size=1, max_size=3).map(tuple)
    if isinstance(default, int):
        return st.integers(1, 40)
    if isinstance(default, float):
        return st.floats(0.0, 2.0)
    if default is None:
        return st.one_of(st.none(), st.integers(16, 1000))
    return st.sampled_from(_JUNK_VALUES)


@st.composite
def config_kwargs(draw):
    fields = dataclasses.fields(Config)
    chosen = draw(st.lists(st.sampled_from([f.name for f in fields]), min_size=0, max_size=4, unique=True))
    kw = {}
    for f in fields:
        if f.name in chosen:
            junk = draw(st.integers(0, 5)) == 0
            kw[f.name] = draw(st.sampled_from(_JUNK_VALUES) if junk else _plausible(f.default))
    return kw


_SCENE = None


def _scene():
    global _SCENE
    if _SCENE is None:
        from _synth import text_scene

        _SCENE = text_scene(3, dark_text=True, h=96, w=160)[0]
    return _SCENE


@pytest.mark.slow
@target(config_kwargs(), max_examples=60)
def test_fuzz_config(kw):
    CASES["Config"] += 1
    try:
        cfg = Config(**kw)
    except Exception as exc:
        _refuses(exc, ConfigError)
        return
    assert Config.from_dict(cfg.to_dict()) == cfg
    model = load_default_model()
    try:
        loc = TextLocalizer(dataclasses.replace(cfg, features=model.feature_set), model=model, backend="taichi")
    except ConfigError:  # this config's other values do not allow the model's feature set
        return
    scene = _scene()
    regions = loc.detect(scene)
    # the same regions as the OpenCV / NumPy reference of the same pipeline, inside the image
    assert regions == TextLocalizer(loc.config, model=model, backend="reference").detect(scene)
    h, w = scene.shape
    assert all(0 <= r.x and 0 <= r.y and r.x + r.w <= w and r.y + r.h <= h for r in regions)
    assert all(r.score > loc.config.score_threshold for r in regions)


# ------------------------------------------------------------------ image bytes
def _bases():
    rng = np.random.default_rng(1)
    bgr = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    grey = bgr[:, :, 0].copy()
    out = []
    for ext, img in [(".png", bgr), (".png", grey), (".png", (grey.astype(np.uint16) * 257)), (".jpg", bgr),
                     (".jpg", grey), (".bmp", bgr), (".tiff", bgr), (".webp", bgr), (".pgm", grey), (".ppm", bgr),
                     (".gif", bgr)]:
        ok, buf = cv2.imencode(ext, img)
        if ok:
            out.append(buf.tobytes())
    return out


BASES = _bases()


@st.composite
def mutated_images(draw):
    data = bytearray(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "truncate", "insert", "delete", "dims", "header"]))
        n = len(data)
        if n == 0:
            break
        i = draw(st.integers(0, n - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.integers(0, 255))
        elif op == "truncate":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 16))]
        elif op == "dims":  # overwrite 4 bytes of the first 40 with a random size
            j = draw(st.integers(0, min(36, n)))
            data[j : j + 4] = draw(st.integers(0, 2**32 - 1)).to_bytes(4, draw(st.sampled_from(["little", "big"])))
        else:
            data[min(i, 30)] = draw(st.integers(0, 255))
    return bytes(data)


MAX_PIXELS = 1 << 20


@target(st.one_of(mutated_images(), st.binary(max_size=64)), max_examples=80)
def test_fuzz_image_bytes(data):
    CASES["decode_image"] += 1
    try:
        img = decode_image(data, max_pixels=MAX_PIXELS)
    except Exception as exc:
        _refuses(exc, ImageError)
        return
    assert img.dtype == np.uint8 and img.flags.c_contiguous
    assert img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))
    assert 1 <= img.shape[0] * img.shape[1] <= MAX_PIXELS
    gray = to_gray(img)
    assert gray.shape == img.shape[:2]


def test_every_tikernels_entry_point_is_fuzzed():
    fuzzed = set(MORPH) | {"box_filter", "threshold", "absdiff", "candidate_map", "candidate_regions", "label",
                           "haar_dwt", "dwt_moments", "stroke_stats",
                           "PackedMask"}  # (PackedMask: candidate_regions(packed=True))
    runtime = {"RuntimeInfo", "init", "is_initialized", "runtime_info", "MAX_SEGMENTS", "check_environment",
               "forked", "ForkedRuntimeError", "RuntimeSettingError", "STROKE_STATS"}  # not functions of arrays
    assert set(tikernels.__all__) - runtime <= fuzzed, set(tikernels.__all__) - runtime - fuzzed
    info = tikernels.runtime_info()
    for bad in ({"num_threads": 0}, {"num_threads": "2"}, {"num_threads": True}, {"cache_dir": 5}):
        with pytest.raises((TypeError, ValueError, RuntimeError)):
            tikernels.init(**bad)
    # a refused init leaves the running runtime as it was (a second ti.init would invalidate its fields)
    assert tikernels.is_initialized() and tikernels.runtime_info() is info


# ------------------------------------------------------------------ output geometry on scenes with text
_PRESET_LOC = {}


def _preset_loc(preset):
    if preset not in _PRESET_LOC:
        _PRESET_LOC[preset] = TextLocalizer(preset=preset, backend="taichi")
    return _PRESET_LOC[preset]


@st.composite
def text_images(draw):
    """Grey scenes of ``tests/_synth.py`` (text lines on walls, stripes, grilles, noise), often rotated or
    cropped so that text meets the border, and door plates filled by one rotated word."""
    from _synth import grille, noise, stripes, text_scene

    kind = draw(st.sampled_from(["plate", "plate", "scene", "crop", "stripes", "grille", "noise"]))
    seed = draw(st.integers(0, 2**16))
    h, w = draw(st.integers(24, 160)), draw(st.integers(48, 320))
    if kind == "plate":  # one word across a small plate (a 200 x 60 "ROOM 42" at 12 degrees reached y = 65.7)
        h, w = draw(st.integers(40, 90)), draw(st.integers(120, 260))
        img = np.full((h, w), draw(st.integers(170, 235)), np.uint8)
        text = draw(st.sampled_from(["ROOM 42", "EXIT", "Lab 214", "B-112", "STAIRS"]))
        scale = draw(st.floats(0.8, 1.6))
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
        cv2.putText(img, text, ((w - tw) // 2, (h + th) // 2), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    draw(st.integers(0, 70)), 2, cv2.LINE_AA)
    elif kind in ("scene", "crop"):
        img = text_scene(seed, dark_text=draw(st.booleans()), h=480 if kind == "crop" else h,
                         w=640 if kind == "crop" else w)[0]
        if kind == "crop":
            y, x = draw(st.integers(0, 480 - h)), draw(st.integers(0, 640 - w))
            img = np.ascontiguousarray(img[y : y + h, x : x + w])
    elif kind == "stripes":
        img = stripes(draw(st.integers(2, 30)), vertical=draw(st.booleans()), h=h, w=w, seed=seed)
    elif kind == "grille":
        img = cv2.resize(grille(seed=seed), (w, h), interpolation=cv2.INTER_AREA)
    else:
        img = noise(seed, h, w)
    angle = draw(st.floats(-30.0, 30.0)) if kind == "plate" or draw(st.booleans()) else 0.0
    if angle:
        m = cv2.getRotationMatrix2D((img.shape[1] / 2, img.shape[0] / 2), angle, 1.0)
        img = cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REPLICATE)
    return img


@pytest.mark.slow
@target(text_images(), st.sampled_from(["default", "paper", "fast"]), max_examples=120)
def test_fuzz_regions_lie_inside_the_image(image, preset):
    """Every box and every polygon corner lies in [0, W] x [0, H], for every preset (``paper``'s polygons,
    not padded hence not clipped, reached 15.9 px outside)."""
    CASES["detect geometry"] += 1
    h, w = image.shape
    for r in _preset_loc(preset).detect(image):
        assert 0 <= r.x and 0 <= r.y and r.x + r.w <= w and r.y + r.h <= h
        assert all(0.0 <= px <= w and 0.0 <= py <= h for px, py in r.polygon), (preset, r.polygon, (w, h))


# ------------------------------------------------------------------ model files
def _preset_arrays():
    from textloc.presets import PRESETS

    out = []
    for _, name in PRESETS.values():
        from importlib import resources

        with resources.as_file(resources.files("textloc") / "models" / name) as p, np.load(p) as z:
            out.append({k: z[k] for k in z.files})
    return out


MODEL_BASES = _preset_arrays()
_MODEL_DIR = None

#: JSON values of every kind (huge ints, non-finite floats, nesting) for metadata fields
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**30), 10**30), st.sampled_from([10**400, -(10**400), 0, 1, 2]),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
              st.sampled_from(["paper", "stroke", "extended", "platt", "textloc-svm", "scale"])),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12)

MAGNITUDES = st.one_of(st.floats(-330, 330), st.sampled_from([-320.0, -300.0, -15.0, 0.0, 6.0, 20.0, 300.0, 308.0]))


class CraftedModel(bytes):
    """A model file's bytes, shown as the edits that made it (the bytes themselves are ~100 kB)."""

    def __new__(cls, data, edits):
        self = super().__new__(cls, data)
        self.edits = edits
        return self

    def __repr__(self):
        return f"CraftedModel(<{len(self)} bytes>, edits={self.edits!r})"


@st.composite
def model_arrays(draw, base, edits=None, name="array"):
    """One array of a model file: the base's, rescaled, refilled, retyped, reshaped or replaced."""
    kind = draw(st.sampled_from(["keep", "keep", "keep", "scale", "scale", "fill", "one", "one", "random", "dtype",
                                 "shape"]))
    if edits is not None and kind != "keep":
        edits.append(f"{name}: {kind}")
    if kind == "keep":
        return base
    if kind == "scale":
        with np.errstate(all="ignore"):
            return base * np.power(10.0, draw(MAGNITUDES))  # (inf beyond 1e308, 0 below 5e-324)
    if kind == "fill":
        return np.full_like(base, draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                 st.sampled_from([1e308, -1e308, 5e-324, 1e-320, 0.0, -0.0]))))
    if kind == "random":
        return draw(hnp.arrays(np.float64, base.shape if base.size < 4096 else (draw(st.integers(1, 40)),) + base.shape[1:],
                               elements=st.floats(allow_nan=False, allow_infinity=False, width=64)))
    if kind == "dtype":
        dt = draw(st.sampled_from([np.float32, np.float16, np.int64, np.int8, np.uint8, np.bool_, np.complex128,
                                   "<U4", "S4"]))
        with np.errstate(all="ignore"):
            return base.astype(dt)
    if kind == "shape":
        shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=30))
        return draw(hnp.arrays(np.float64, shape, elements=st.floats(-1e6, 1e6)))
    i = draw(st.integers(0, base.size - 1)) if base.size else 0  # "one": a single value changed
    out = base.copy().reshape(-1)
    if out.size:
        out[i] = draw(st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e308, 1e-320, 1e30]))
    return out.reshape(base.shape)


@st.composite
def model_files(draw):
    """A model file in a valid .npz container: the shipped models' arrays and metadata with any of them
    rescaled, retyped, reshaped or replaced, metadata fields set to any JSON value; the SHA-256 mostly
    recomputed (so that the content checks are what refuses)."""
    from textloc.model import SVMModel

    which = draw(st.integers(0, len(MODEL_BASES) - 1))
    base = MODEL_BASES[which]
    edits = [f"shipped model {which}"]
    arrays = {k: draw(model_arrays(v, edits, k)) if k != "metadata" else v for k, v in base.items()}
    if draw(st.integers(0, 19)) == 19:  # (hypothesis favours small values: the rare cases are the large ones)
        edits.append(f"dropped {arrays.pop(draw(st.sampled_from(sorted(arrays)))).shape}")
    if draw(st.integers(0, 19)) == 19:
        arrays[draw(st.sampled_from(["extra", "weights"]))] = np.zeros(3)
        edits.append("an extra array")
    meta_kind = draw(st.sampled_from(["edit"] * 8 + ["json", "array"]))
    meta = json.loads(str(base["metadata"]))
    if meta_kind == "edit":
        keys = sorted(meta) + ["calibration.a", "calibration.b", "calibration.prior", "note"]
        for key in draw(st.lists(st.sampled_from(keys), max_size=3, unique=True)):
            value = draw(json_values)
            edits.append(f"metadata {key} = {repr(value)[:60]}")
            if key.startswith("calibration."):
                cal = meta.get("calibration")
                meta["calibration"] = dict(cal if isinstance(cal, dict) else {}, **{key.split(".")[1]: value})
            else:
                meta[key] = value
        if draw(st.integers(0, 7)) < 7:  # mostly a file written by someone else: a valid digest
            edits.append("valid digest")
            try:
                meta["sha256"] = SVMModel._digest({k: v for k, v in arrays.items() if k != "metadata"},
                                                  meta.get("calibration"))
            except Exception:  # arrays missing or not numeric: leave the old digest
                pass
        arrays["metadata"] = np.array(json.dumps(meta))
    elif meta_kind == "json":
        arrays["metadata"] = np.array(draw(st.sampled_from(["", "[]", "{}", "null", "{\"format\": 1}", "[" * 5000,
                                                            json.dumps(draw(json_values))])))
        edits.append(f"metadata {str(arrays['metadata'])[:60]!r}")
    else:
        arrays["metadata"] = draw(model_arrays(np.zeros(3), edits, "metadata"))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return CraftedModel(buf.getvalue(), edits)


@pytest.mark.slow
@target(model_files(), st.integers(0, 2**32 - 1), max_examples=150)
def test_fuzz_model_files(data, seed):
    """Every load either gives a model whose decision values (and probabilities) on random features are
    finite, or raises ModelError naming the file; never another exception, warning or a non-finite score."""
    global _MODEL_DIR
    import tempfile

    from textloc.model import ModelError, SVMModel

    CASES["SVMModel.load"] += 1
    if _MODEL_DIR is None:
        _MODEL_DIR = tempfile.TemporaryDirectory(prefix="textloc-fuzz-")
    path = os.path.join(_MODEL_DIR.name, "fuzzed.npz")
    with open(path, "wb") as f:
        f.write(data)
    try:
        model = SVMModel.load(path)
    except ModelError as exc:
        assert "fuzzed.npz" in str(exc)
        return
    rng = np.random.default_rng(seed)
    d = model.n_features
    X = rng.normal(size=(40, d)) * 10.0 ** rng.uniform(-3, 300, size=(40, 1))
    X[:4] = [np.zeros(d), np.full(d, 1.7e308), np.full(d, -1.7e308), np.full(d, 5e-324)]
    scores = model.decision_function(X)
    assert scores.shape == (40,) and np.isfinite(scores).all(), scores
    if model.calibrated:
        p = model.probability(scores)
        assert np.isfinite(p).all() and ((p >= 0) & (p <= 1)).all()
