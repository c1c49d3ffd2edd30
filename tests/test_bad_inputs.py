"""A corpus of bad inputs, each with its expected outcome.

Every case either works (with the result checked) or raises the documented
:mod:`textloc.errors` class; none may crash the interpreter.  Arrays go
through ``TextLocalizer.detect`` and ``contains_text``; files (made here, at
run time, in ``tmp_path``) through :func:`textloc.read_image` and through the
``textloc detect`` command in a subprocess (exit status, one stderr line per
bad file, a JSON error record).
"""

import json
import os
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

import textloc
from textloc import TextLocalizer, read_image
from textloc._image import MAX_ARRAY_PIXELS, MAX_FILE_PIXELS, MAX_SIDE, decode_image, image_size
from textloc import _files
from textloc.errors import ImageError, ImageFileError, ImageTooLargeError, ImageTypeError, TextlocError
from _synth import text_scene

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ crafted image files
def _chunk(kind, payload):
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload) & 0xFFFFFFFF)


def png_bytes(width, height, color_type, depth, raw, *, idat=None):
    """A PNG written by hand (``raw``: filter byte + samples per row), so any header can be claimed."""
    ihdr = struct.pack(">IIBBBBB", width, height, depth, color_type, 0, 0, 0)
    data = zlib.compress(raw) if idat is None else idat
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")


def _seg(marker, payload):
    return b"\xff" + bytes([marker]) + struct.pack(">H", len(payload) + 2) + payload


def cmyk_jpeg(values=(200, 40, 20, 230)):
    """An 8x8 baseline JPEG with 4 components (Adobe marker: CMYK, no transform), each constant.

    DC-only blocks: with a DC quantiser of 8 the DC coefficient is ``v - 128``;
    every ``|v - 128|`` is in Huffman category 7, so one 1-bit DC code and one
    1-bit AC code (end of block) encode the whole scan.
    """
    assert all(64 <= abs(v - 128) <= 127 for v in values)
    dqt = _seg(0xDB, b"\x00" + bytes([8] * 64))
    sof = _seg(0xC0, struct.pack(">BHHB", 8, 8, 8, 4) + b"".join(bytes([i + 1, 0x11, 0]) for i in range(4)))
    dht = _seg(0xC4, b"\x00" + bytes([1] + [0] * 15) + b"\x07" + b"\x10" + bytes([1] + [0] * 15) + b"\x00")
    adobe = _seg(0xEE, b"Adobe" + struct.pack(">HHHB", 100, 0, 0, 0))
    sos = _seg(0xDA, bytes([4]) + b"".join(bytes([i + 1, 0x00]) for i in range(4)) + b"\x00\x3f\x00")
    bits = "".join("0" + format(v - 128 if v > 128 else v - 128 + 127, "07b") + "0" for v in values)
    bits += "1" * (-len(bits) % 8)
    scan = bytes(int(bits[i : i + 8], 2) for i in range(0, len(bits), 8)).replace(b"\xff", b"\xff\x00")
    return b"\xff\xd8" + adobe + dqt + sof + dht + sos + scan + b"\xff\xd9"


def exif_jpeg(img, orientation=6):
    """``img`` as JPEG with an EXIF orientation tag (6: the viewer must rotate 90 degrees clockwise)."""
    raw = cv2.imencode(".jpg", img)[1].tobytes()
    ifd = struct.pack(">H", 1) + struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    return raw[:2] + _seg(0xE1, b"Exif\x00\x00" + b"MM\x00\x2a" + struct.pack(">I", 8) + ifd) + raw[2:]


def animated_gif(values=(0, 128, 255), shape=(10, 12)):
    an = cv2.Animation()
    an.frames = [np.full(shape + (3,), v, np.uint8) for v in values]
    an.durations = [100] * len(values)
    ok, buf = cv2.imencodeanimation(".gif", an)
    assert ok
    return buf.tobytes()


def _enc(ext, img):
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def _small():
    rng = np.random.default_rng(7)
    return rng.integers(0, 256, (24, 40, 3), dtype=np.uint8)


def bomb(fmt, w=100_000, h=100_000):
    """A small file of format ``fmt`` whose header claims ``w`` x ``h`` pixels."""
    if fmt == "PNG":
        return png_bytes(w, h, 0, 8, b"\x00" * 64)
    if fmt == "JPEG":
        raw = bytearray(_enc(".jpg", _small()))
        i = raw.find(b"\xff\xc0")
        raw[i + 5 : i + 9] = struct.pack(">HH", min(h, 65535), min(w, 65535))
        return bytes(raw)
    if fmt == "GIF":  # small screen, huge frame
        raw = bytearray(_enc(".gif", _small()))
        i = raw.find(b"\x2c", 13)
        raw[i + 5 : i + 9] = struct.pack("<HH", min(w, 65535), min(h, 65535))
        return bytes(raw)
    if fmt == "BMP":
        raw = bytearray(_enc(".bmp", _small()))
        raw[18:26] = struct.pack("<ii", w, h)
        return bytes(raw)
    if fmt == "TIFF":
        raw = bytearray(_enc(".tiff", _small()))
        e = "<" if raw[:2] == b"II" else ">"
        (ifd,) = struct.unpack_from(e + "I", raw, 4)
        (n,) = struct.unpack_from(e + "H", raw, ifd)
        for k in range(n):
            off = ifd + 2 + 12 * k
            tag, typ = struct.unpack_from(e + "HH", raw, off)
            if tag in (256, 257):
                struct.pack_into(e + "HII", raw, off + 2, 4, 1, w if tag == 256 else h)
        return bytes(raw)
    if fmt == "WebP":
        raw = bytearray(_enc(".webp", _small()))
        assert raw[12:16] in (b"VP8 ", b"VP8L")
        return bytes(raw[:12] + b"VP8X" + struct.pack("<I", 10) + bytes(4) + (w - 1).to_bytes(3, "little")
                     + (h - 1).to_bytes(3, "little"))
    if fmt == "PNM":
        return f"P5\n# a comment\n{w} {h}\n255\n".encode() + bytes(1000)
    raise AssertionError(fmt)


def _png_grey_alpha():
    w, h = 5, 3
    grey = np.arange(15, dtype=np.uint8).reshape(3, 5) * 10
    alpha = 255 - np.arange(15, dtype=np.uint8).reshape(3, 5)
    rows = b"".join(b"\x00" + np.stack([grey[y], alpha[y]], axis=1).tobytes() for y in range(h))
    return png_bytes(w, h, 4, 8, rows), grey, alpha


def _png16():
    v = (np.arange(12, dtype=np.uint16).reshape(3, 4) * 5461 + 7)
    return _enc(".png", v), v


# ------------------------------------------------------------------ file corpus
def _truncated_jpeg():
    raw = _enc(".jpg", _small())
    return raw[: len(raw) * 2 // 3]


def _truncated_png():
    raw = _enc(".png", _small())
    return raw[: len(raw) // 2]


# name -> (file name, bytes or None for special cases, expected exception or None, message pattern)
FILE_CASES = {
    "zero-byte": ("empty.png", b"", ImageFileError, r"empty"),
    "text-named-jpg": ("notes.jpg", b"this is a text file, not a JPEG\n", ImageFileError,
                       r"unsupported or unrecognised image format"),
    "truncated-jpeg": ("cut.jpg", None, ImageFileError, r"cannot decode JPEG data"),
    "truncated-jpeg-header": ("cut2.jpg", None, ImageFileError, r"truncated or corrupt JPEG header"),
    "truncated-png": ("cut.png", None, ImageFileError, r"cannot decode PNG data"),
    "png-bomb-100000x100000": ("bomb.png", None, ImageTooLargeError,
                               r"PNG header says 100000 x 100000 = 10000000000 pixels, more than max_pixels"),
    "directory": ("adir.png", None, ImageFileError, r"it is a directory"),
    "missing": ("missing.png", None, ImageFileError, r"No such file"),
    # issue 28: what `textloc demo --input FOLDER` read with cv2.imread (2.5 GB), links that lead nowhere
    "png-bomb-20000x20000": ("bomb20k.png", None, ImageTooLargeError,
                             r"PNG header says 20000 x 20000 = 400000000 pixels, more than max_pixels"),
    "dangling-symlink": ("dangling.png", None, ImageFileError, r"cannot read: No such file or directory"),
    "symlink-loop": ("loop.png", None, ImageFileError, r"cannot read: Too many levels of symbolic links"),
    "fifo": ("pipe.png", None, ImageFileError, r"cannot read: it is not a regular file"),
}


def _make(tmp_path, case):
    name, data, _, _ = FILE_CASES[case]
    p = tmp_path / name
    if case == "truncated-jpeg":
        data = _truncated_jpeg()
    elif case == "truncated-jpeg-header":
        data = _enc(".jpg", _small())[:40]
    elif case == "truncated-png":
        data = _truncated_png()
    elif case == "png-bomb-100000x100000":
        data = bomb("PNG")
    elif case == "png-bomb-20000x20000":
        data = bomb("PNG", 20_000, 20_000)
    if case == "directory":
        p.mkdir()
    elif case == "dangling-symlink":
        os.symlink(tmp_path / "nowhere.png", p)
    elif case == "symlink-loop":
        os.symlink(p.name, p)
    elif case == "fifo":
        os.mkfifo(p)  # (opening it would block: it must be refused from its stat)
    elif case != "missing":
        p.write_bytes(data)
    return p


@pytest.mark.parametrize("case", list(FILE_CASES))
def test_bad_files_raise_the_documented_error(tmp_path, case):
    p = _make(tmp_path, case)
    _, _, exc, match = FILE_CASES[case]
    with pytest.raises(exc, match=match) as info:
        read_image(p)
    assert str(p) in str(info.value)  # the message names the file
    assert isinstance(info.value, TextlocError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("fmt", ["PNG", "JPEG", "GIF", "BMP", "TIFF", "WebP", "PNM"])
def test_decompression_bombs_are_refused_before_decoding(monkeypatch, fmt):
    data = bomb(fmt)
    name, w, h = image_size(data)
    assert name == fmt and w * h > MAX_FILE_PIXELS

    def no_decoding(*a, **k):
        raise AssertionError("the decoder was called")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    with pytest.raises(ImageTooLargeError, match=rf"{fmt} header says {w} x {h} = {w * h} pixels"):
        decode_image(data)


def test_pixel_limit_is_configurable_and_below_opencvs(tmp_path):
    # 30000 x 30000 is below OpenCV's own limit (2**30 pixels) yet 900 MB: our limit refuses it
    data = bomb("PNG", 30_000, 30_000)
    assert 30_000 * 30_000 < 2**30
    with pytest.raises(ImageTooLargeError):
        decode_image(data)
    img = np.zeros((40, 50), np.uint8)
    p = tmp_path / "ok.png"
    cv2.imwrite(str(p), img)
    assert read_image(p, max_pixels=2000).shape == (40, 50)
    with pytest.raises(ImageTooLargeError, match=r"50 x 40 = 2000 pixels, more than max_pixels = 1999"):
        read_image(p, max_pixels=1999)
    for bad in (0, -5, 1.5, True, "10"):
        with pytest.raises(ValueError, match=r"max_pixels must be an int >= 1"):
            read_image(p, max_pixels=bad)


def test_valid_formats_decode_like_opencv():
    img = _small()
    for ext in (".png", ".jpg", ".bmp", ".tiff", ".webp", ".ppm"):
        data = _enc(ext, img)
        ref = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(decode_image(data), ref, err_msg=ext)
    grey = img[:, :, 1].copy()
    np.testing.assert_array_equal(decode_image(_enc(".pgm", grey)), grey)
    np.testing.assert_array_equal(decode_image(_enc(".png", grey)), grey)


def test_16_bit_png_keeps_the_top_byte(tmp_path):
    data, v = _png16()
    p = tmp_path / "deep.png"
    p.write_bytes(data)
    out = read_image(p)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, (v >> 8).astype(np.uint8))


def test_grey_alpha_png_is_bgra(tmp_path):
    data, grey, alpha = _png_grey_alpha()
    p = tmp_path / "ga.png"
    p.write_bytes(data)
    out = read_image(p)
    assert out.shape == (3, 5, 4)
    for c in range(3):
        np.testing.assert_array_equal(out[:, :, c], grey)
    np.testing.assert_array_equal(out[:, :, 3], alpha)
    assert TextLocalizer().detect(out) == []


def test_cmyk_jpeg_is_bgr(tmp_path):
    p = tmp_path / "cmyk.jpg"
    c, m, y, k = 200, 40, 20, 230
    p.write_bytes(cmyk_jpeg((c, m, y, k)))
    out = read_image(p)
    assert out.shape == (8, 8, 3) and out.dtype == np.uint8
    # Adobe (inverted) CMYK: R = C K / 255, G = M K / 255, B = Y K / 255
    expected = np.array([y * k, m * k, c * k]) / 255
    assert np.abs(out.reshape(-1, 3) - expected).max() <= 1.5
    assert TextLocalizer().detect(out) == []


def test_exif_orientation_is_ignored(tmp_path):
    img = np.zeros((20, 40, 3), np.uint8)
    img[:, :10] = 255
    p = tmp_path / "rotated.jpg"
    p.write_bytes(exif_jpeg(img, orientation=6))
    assert cv2.imread(str(p), cv2.IMREAD_COLOR).shape == (40, 20, 3)  # the tag is there: OpenCV would rotate
    out = read_image(p)
    assert out.shape == (20, 40, 3)  # the stored grid, as the ground truth and `textloc eval` use
    np.testing.assert_array_equal(out, cv2.imread(str(p), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION))


def test_animated_gif_gives_its_first_frame(tmp_path):
    p = tmp_path / "anim.gif"
    p.write_bytes(animated_gif((0, 128, 255)))
    ok, anim = cv2.imdecodeanimation(np.fromfile(p, np.uint8))
    assert ok and len(anim.frames) == 3
    out = read_image(p)
    assert out.shape[:2] == (10, 12) and out.dtype == np.uint8
    assert int(out.max()) <= 2  # frame 0 is black; frames 1 and 2 are not


def test_unreadable_file_cannot_be_read(tmp_path):
    """chmod 000 stops a non-root reader; as root (our CI) the check runs as user ``nobody`` in a subprocess."""
    p = tmp_path / "secret.png"
    cv2.imwrite(str(p), np.zeros((8, 8), np.uint8))
    os.chmod(p, 0)
    if os.geteuid() != 0:
        with pytest.raises(ImageFileError, match=r"cannot read: Permission denied"):
            read_image(p)
        return
    os.chmod(tmp_path, 0o755)
    code = ("import sys, textloc\ntry:\n    textloc.read_image(sys.argv[1])\nexcept textloc.ImageFileError as e:\n"
            "    print(type(e).__name__, isinstance(e, OSError), e)\n")

    def become_nobody():
        os.setgid(65534)
        os.setuid(65534)

    env = dict(os.environ, PYTHONPATH=str(REPO), HOME=str(tmp_path))
    try:
        r = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, timeout=120,
                           preexec_fn=become_nobody, env=env, cwd=str(tmp_path))
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot run a subprocess as user nobody: {exc}")
    if "ModuleNotFoundError" in r.stderr or "Permission denied" in r.stderr and not r.stdout:
        pytest.skip(f"user nobody cannot run this Python/textloc: {r.stderr.strip().splitlines()[-1:]}")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ImageFileError True ") and "cannot read: Permission denied" in r.stdout


def test_unreadable_file_simulated(tmp_path, monkeypatch):
    """The same refusal when ``open`` fails with EACCES (simulated: root reads any file, and user nobody
    may not be able to run this interpreter)."""
    import textloc._image as image_module

    p = tmp_path / "secret.png"
    cv2.imwrite(str(p), np.zeros((8, 8), np.uint8))

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(p))

    monkeypatch.setattr(image_module, "open", denied, raising=False)
    with pytest.raises(ImageFileError, match=r"secret\.png': cannot read: Permission denied") as info:
        read_image(p)
    assert isinstance(info.value, OSError)


# ------------------------------------------------------------------ the command on the corpus
@pytest.mark.slow
def test_cli_reports_each_bad_file_on_one_line(tmp_path):
    bad = {case: _make(tmp_path, case) for case in FILE_CASES}
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), text_scene(3, dark_text=True)[0])
    extra = {}
    for name, data in [("deep.png", _png16()[0]), ("ga.png", _png_grey_alpha()[0]), ("cmyk.jpg", cmyk_jpeg()),
                       ("anim.gif", animated_gif()),
                       ("rotated.jpg", exif_jpeg(np.zeros((20, 40, 3), np.uint8)))]:
        extra[name] = tmp_path / name
        extra[name].write_bytes(data)
    paths = [str(p) for p in bad.values()] + [str(good)] + [str(p) for p in extra.values()]
    out = tmp_path / "out.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", *paths, "--json", str(out)], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 1, r.stderr  # some inputs failed, the others were processed
    assert "Traceback" not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("textloc: error: ")]
    assert len(errors) == len(bad), r.stderr
    for case, p in bad.items():
        line = [ln for ln in errors if ln.startswith(f"textloc: error: {p}: ")]
        assert len(line) == 1, (case, r.stderr)
        pattern = r"a folder with no image files" if case == "directory" else FILE_CASES[case][3]
        assert re.search(pattern, line[0]), (case, line[0])
        assert line[0].count(str(p)) == 1  # named once
    recs = {rec["image"]: rec for rec in map(json.loads, out.read_text().splitlines())}
    assert list(recs) == paths
    for p in bad.values():
        assert set(recs[str(p)]) == {"image", "error"}
    for p in [good, *extra.values()]:
        assert "error" not in recs[str(p)], recs[str(p)]
    assert recs[str(good)]["regions"]
    assert (recs[str(extra["rotated.jpg"])]["width"], recs[str(extra["rotated.jpg"])]["height"]) == (40, 20)
    assert (recs[str(extra["cmyk.jpg"])]["width"], recs[str(extra["anim.gif"])]["height"]) == (8, 10)


@pytest.mark.slow
def test_cli_debug_shows_the_traceback(tmp_path):
    p = tmp_path / "empty.jpg"
    p.write_bytes(b"")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", str(p), "--debug"], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 1
    assert "Traceback" in r.stderr and "ImageFileError" in r.stderr
    assert f"textloc: error: {p}: " in r.stderr


# ------------------------------------------------------------------ arrays through the API
@pytest.fixture(scope="module")
def loc():
    return TextLocalizer()


BAD_ARRAYS = {
    "empty-0x0": (np.zeros((0, 0), np.uint8), ImageError, r"must not be empty, got shape \(0, 0\)"),
    "empty-0xN": (np.zeros((0, 7), np.uint8), ImageError, r"must not be empty, got shape \(0, 7\)"),
    "empty-Nx0": (np.zeros((7, 0), np.uint8), ImageError, r"must not be empty"),
    "empty-0xNx3": (np.zeros((0, 7, 3), np.uint8), ImageError, r"must not be empty"),
    "0-d": (np.array(3, np.uint8), ImageError, r"got uint8 array of shape \(\)"),
    "1-d": (np.zeros(10, np.uint8), ImageError, r"got uint8 array of shape \(10,\)"),
    "2-channels": (np.zeros((5, 5, 2), np.uint8), ImageError, r"shape \(5, 5, 2\)"),
    "5-channels": (np.zeros((5, 5, 5), np.uint8), ImageError, r"shape \(5, 5, 5\)"),
    "4-d": (np.zeros((1, 5, 5, 3), np.uint8), ImageError, r"shape \(1, 5, 5, 3\)"),
    "float32": (np.zeros((9, 9), np.float32), ImageTypeError, r"got float32 array of shape \(9, 9\)"),
    "float64-nan": (np.full((9, 9), np.nan), ImageTypeError, r"got float64 array"),
    "bool": (np.ones((9, 9), bool), ImageTypeError, r"got bool array"),
    "int64": (np.zeros((9, 9), np.int64), ImageTypeError, r"got int64 array"),
    "uint16": (np.zeros((9, 9), np.uint16), ImageTypeError, r"got uint16 array"),
    "int8": (np.zeros((9, 9), np.int8), ImageTypeError, r"got int8 array"),
    "complex": (np.zeros((9, 9), np.complex64), ImageTypeError, r"got complex64 array"),
    "object": (np.zeros((9, 9), object), ImageTypeError, r"got object array"),
    "list": ([[0, 1], [2, 3]], ImageTypeError, r"got list"),
    "None": (None, ImageTypeError, r"got NoneType"),
    "bytes": (b"\x89PNG", ImageTypeError, r"got bytes"),
    "str-path": ("image.png", ImageTypeError, r"got str"),
    "huge-broadcast": (np.broadcast_to(np.uint8(0), (20_000, 20_000)), ImageTooLargeError,
                       rf"too large, got shape \(20000, 20000\) \(400000000 pixels\); accepted: sides <= {MAX_SIDE} "
                       rf"and at most {MAX_ARRAY_PIXELS} pixels"),
    "too-wide": (np.zeros((1, MAX_SIDE + 1), np.uint8), ImageTooLargeError, r"too large"),
}


@pytest.mark.parametrize("case", list(BAD_ARRAYS))
def test_bad_arrays_raise_the_documented_error(loc, case):
    image, exc, match = BAD_ARRAYS[case]
    with pytest.raises(exc, match=match) as info:
        loc.detect(image)
    assert isinstance(info.value, ImageError) and isinstance(info.value, ValueError)
    if exc is ImageTypeError:
        assert isinstance(info.value, TypeError)
    with pytest.raises(exc, match=match):
        loc.contains_text(image)
    with pytest.raises(exc, match=match):
        textloc.contains_text(image)


@pytest.mark.parametrize("shape", [(1, 1), (1, 1, 3), (1, 1, 4), (1, 1, 1), (2, 2), (1, 300), (300, 1), (3, 5000),
                                   (1, 100_000)])
def test_tiny_and_thin_images_work(loc, shape):
    img = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    regions = loc.detect(img)
    assert regions == TextLocalizer(backend="reference").detect(img)  # the OpenCV / NumPy pipeline agrees
    h, w = shape[:2]
    assert all(0 <= r.x and 0 <= r.y and r.x + r.w <= w and r.y + r.h <= h for r in regions)
    assert loc.contains_text(img) is bool(regions)


@pytest.mark.slow
def test_large_image_works(loc):
    img, boxes = text_scene(4, dark_text=True, h=1500, w=2000)
    regions = loc.detect(img)
    assert regions and all(r.x + r.w <= 2000 and r.y + r.h <= 1500 for r in regions)


def _views(img):
    bgr = np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))
    ro = img.copy()
    ro.flags.writeable = False
    wide = np.zeros((img.shape[0] * 2, img.shape[1] * 2), np.uint8)
    wide[::2, ::2] = img
    return {
        "every-other-pixel": (wide[::2, ::2], img),
        "negative-strides": (img[::-1, ::-1], np.ascontiguousarray(img[::-1, ::-1])),
        "fortran-order": (np.asfortranarray(img), img),
        "transposed": (img.T, np.ascontiguousarray(img.T)),
        "read-only": (ro, img),
        "bgr-channel-view": (bgr[:, :, ::-1], bgr),  # a BGR image viewed with reversed channels (grey: same)
        "broadcast-grey": (np.broadcast_to(img[:1], img.shape), np.ascontiguousarray(np.broadcast_to(img[:1], img.shape))),
    }


@pytest.mark.parametrize("case", ["every-other-pixel", "negative-strides", "fortran-order", "transposed", "read-only",
                                  "bgr-channel-view", "broadcast-grey"])
def test_views_give_the_results_of_a_contiguous_copy(loc, case):
    img, _ = text_scene(9, dark_text=False)
    view, same = _views(img)[case]
    before = view.copy()
    expected = loc.detect(same)
    if case not in ("broadcast-grey",):
        assert expected, "the scene has text: the comparison must not be vacuous"
    assert loc.detect(view) == expected
    np.testing.assert_array_equal(view, before)  # inputs are never written


def test_errors_leave_the_localizer_usable(loc):
    img, _ = text_scene(1, dark_text=True)
    before = loc.detect(img)
    for image, exc, _ in BAD_ARRAYS.values():
        with pytest.raises(exc):
            loc.detect(image)
    assert loc.detect(img) == before


@pytest.mark.slow
def test_kernels_refuse_rows_wider_than_their_20_bit_width_field():
    import tikernels
    from tikernels import reference
    from tikernels._validate import MAX_WIDTH

    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (2, MAX_WIDTH), dtype=np.uint8)  # the widest accepted: still exact
    np.testing.assert_array_equal(tikernels.erode(img, (1, 3)), reference.erode(img, (1, 3)))
    np.testing.assert_array_equal(tikernels.candidate_map(img)[0], reference.candidate_map(img)[0])
    wide = np.zeros((2, MAX_WIDTH + 64), np.uint8)  # (this width used to give wrong results silently)
    for call in (lambda: tikernels.erode(wide, (1, 3)), lambda: tikernels.box_filter(wide, (3, 3)),
                 lambda: tikernels.candidate_map(wide), lambda: tikernels.threshold(wide, 3),
                 lambda: tikernels.absdiff(wide, wide), lambda: tikernels.label(wide)):
        with pytest.raises(ValueError, match=rf"is too wide, got shape \(2, {MAX_WIDTH + 64}\); the width must be <= "
                                             rf"{MAX_WIDTH}"):
            call()


@pytest.mark.slow
def test_cli_escapes_control_characters_in_names(tmp_path):
    """A newline (or an escape sequence, or bytes that are not UTF-8) in a file name must not split or garble
    the one-line messages: names are shown with such characters escaped as in ``repr``; the JSON keeps them."""
    d = tmp_path / "names"
    d.mkdir()
    good = cv2.imencode(".png", text_scene(3, dark_text=True, h=120, w=200)[0])[1].tobytes()
    files = {"a\nb.png": good, "bad\nname.png": b"not an image", "esc\x1b[31mred.png": b"nor this",
             os.fsdecode(b"latin\xe9.png"): good}
    for name, data in files.items():
        with open(os.path.join(os.fsencode(d), os.fsencode(name)), "wb") as f:
            f.write(data)
    out = tmp_path / "out.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONIOENCODING="utf-8")
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", str(d), "--json", str(out)], capture_output=True,
                       env=env, timeout=300)
    stdout, stderr = r.stdout.decode("utf-8"), r.stderr.decode("utf-8")
    assert r.returncode == 1, stderr
    assert "\x1b" not in stdout + stderr and "Traceback" not in stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("textloc: error: ")]
    assert errors == [f"textloc: error: {d}/bad\\nname.png: unsupported or unrecognised image format (first bytes "
                      "b'not an i'); accepted: PNG, JPEG, GIF, BMP, TIFF, WebP, PNM",
                      f"textloc: error: {d}/esc\\x1b[31mred.png: unsupported or unrecognised image format (first "
                      "bytes b'nor this'); accepted: PNG, JPEG, GIF, BMP, TIFF, WebP, PNM"], stderr
    summary = stdout.splitlines()
    assert len(summary) == 2, stdout
    assert summary[0].startswith(f"{d}/a\\nb.png: ") and summary[1].startswith(f"{d}/latin\\udce9.png: ")
    assert all(re.fullmatch(r".*: \d+ region\(s\) in [0-9.]+ ms", ln) for ln in summary), summary
    recs = [json.loads(ln) for ln in out.read_text().splitlines()]
    assert sorted(rec["image"] for rec in recs) == sorted(str(d / n) for n in files)  # the JSON: the names as they are


# ------------------------------------------------------------------ folders, globs, links
def _tree(root):
    """``root/a.png``, ``root/sub/b.png``, ``root/.hidden/h.png``, ``root/sub/.h.png``, ``root/sub/notes.txt``."""
    (root / "sub").mkdir(parents=True)
    (root / ".hidden").mkdir()
    img = cv2.imencode(".png", text_scene(5, dark_text=True, h=96, w=160)[0])[1].tobytes()
    for rel in ("a.png", "sub/b.png", ".hidden/h.png", "sub/.h.png"):
        (root / rel).write_bytes(img)
    (root / "sub" / "notes.txt").write_text("not an image")
    return root


def _expand(*args, cwd=None):
    """``textloc.cli.expand_paths(args)`` in a subprocess (a hang fails after 60 s instead of stalling the run)."""
    code = "import json, sys\nfrom textloc.cli import expand_paths\nprint(json.dumps(expand_paths(sys.argv[1:])))\n"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env,
                       timeout=60, cwd=cwd)
    assert r.returncode == 0, r.stderr
    return [tuple(x) for x in json.loads(r.stdout)]


@pytest.mark.parametrize("pattern", ["**/*.png", "**", "*/**/*.png", "**/sub/*", "sub/**/*.txt", "**/*.[pP][nN]*"])
def test_recursive_globs_match_glob_on_a_tree_without_links(tmp_path, pattern):
    """Without links the expansion is the standard library's (hidden names skipped, only files kept)."""
    import glob

    from textloc.cli import expand_paths

    root = _tree(tmp_path / "t")
    want = sorted(f for f in glob.glob(str(root / pattern), recursive=True) if os.path.isfile(f))
    assert want, "the pattern must match something"
    assert expand_paths([str(root / pattern)]) == [(f, f) for f in want]
    cwd = os.getcwd()
    try:  # a relative pattern keeps relative names
        os.chdir(root)
        want = sorted(f for f in glob.glob(pattern, recursive=True) if os.path.isfile(f))
        assert expand_paths([pattern]) == [(f, f) for f in want]
    finally:
        os.chdir(cwd)


@pytest.mark.slow
@pytest.mark.parametrize("links", [1, 2])
def test_recursive_glob_does_not_follow_links_into_cycles(tmp_path, links):
    """``**`` does not descend into symbolic links to folders: two links to ``..`` made the old expansion
    (glob.glob) run for minutes, one gave the same file 41 times.  A link to a file is matched like a file."""
    root = _tree(tmp_path / "t")
    os.symlink("..", root / "up")
    if links == 2:
        os.symlink("..", root / "sub" / "up2")
    os.symlink("a.png", root / "sub" / "c.png")  # a link to a file
    want = [str(root / "a.png"), str(root / "sub" / "b.png"), str(root / "sub" / "c.png")]
    assert _expand(root / "**" / "*.png") == [(f, f) for f in want]
    rel = ["a.png", os.path.join("sub", "b.png"), os.path.join("sub", "c.png")]
    assert _expand(os.path.join("**", "*.png"), cwd=root) == [(f, f) for f in rel]
    # folder mode: the same decision (links to folders inside are not followed); hidden names are kept there
    assert _expand(root) == [(f, f) for f in sorted(want + [str(root / ".hidden" / "h.png"),
                                                          str(root / "sub" / ".h.png")])]


@pytest.mark.slow
def test_folder_mode_reports_broken_links_and_survives_loops(tmp_path):
    """A folder with links to ``.`` and ``..``, a link to a file, a dangling link and a link to itself: every
    real image once, the linked file under its own name, and the two links that cannot be read reported
    (they used to vanish silently)."""
    root = _tree(tmp_path / "t")
    os.symlink(".", root / "self")
    os.symlink("..", root / "sub" / "up")
    os.symlink("a.png", root / "c.png")
    os.symlink("missing.png", root / "gone.png")
    os.symlink("loop.png", root / "loop.png")
    out = tmp_path / "out.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", str(root), str(root / "**" / "*.png"), "--json",
                        str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 1, r.stderr
    recs = [json.loads(ln) for ln in out.read_text().splitlines()]
    names = [os.path.relpath(rec["image"], root) for rec in recs]
    folder = [".hidden/h.png", "a.png", "c.png", "gone.png", "loop.png", "sub/.h.png", "sub/b.png"]
    pattern = ["a.png", "c.png", "gone.png", "loop.png", "sub/b.png"]
    assert names == folder + pattern, names
    errors = {os.path.relpath(rec["image"], root): rec["error"] for rec in recs if "error" in rec}
    assert errors == {"gone.png": "cannot read: No such file or directory",
                      "loop.png": "cannot read: Too many levels of symbolic links"}, errors
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("textloc: error: ")]) == 4
    by_name = {os.path.relpath(rec["image"], root): rec for rec in recs}
    assert by_name["c.png"]["regions"] == by_name["a.png"]["regions"]  # the link is read as its target


def _no_dac_prefix(tmp_path):
    """A command prefix under which ``chmod 000`` stops a reader: none for a normal user; as root (our CI),
    ``setpriv`` dropping CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the bounding set (same uid, so the
    interpreter and the kernel cache stay usable).  Skips when neither is possible."""
    if os.geteuid() != 0:
        return []
    import shutil

    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv (util-linux): chmod 000 cannot stop a root reader here")
    probe = tmp_path / "probe"
    probe.mkdir()
    os.chmod(probe, 0)
    prefix = [setpriv, "--bounding-set", "-dac_override,-dac_read_search"]
    try:
        r = subprocess.run(prefix + [sys.executable, "-c", "import os, sys; os.listdir(sys.argv[1])", str(probe)],
                           capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"running as root and setpriv fails ({exc}): chmod 000 cannot stop a root reader here")
    finally:
        os.chmod(probe, 0o755)
    if "PermissionError" not in r.stderr:
        pytest.skip(f"running as root and cannot drop CAP_DAC_OVERRIDE (setpriv: {r.stderr.strip()[-200:]!r}): "
                    "chmod 000 cannot stop a root reader here")
    return prefix


@pytest.mark.slow
def test_unreadable_folder_is_reported_not_skipped(tmp_path):
    """A subfolder that cannot be listed is reported like an unreadable file ("cannot read folder: Permission
    denied"), inside a folder and given directly; it used to be skipped silently, and given directly was
    called "a folder with no image files".  Real permissions (chmod 000), as root without DAC override."""
    prefix = _no_dac_prefix(tmp_path)
    root = _tree(tmp_path / "t")
    locked = root / "locked"
    locked.mkdir()
    (locked / "x.png").write_bytes((root / "a.png").read_bytes())
    out = tmp_path / "out.jsonl"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    os.chmod(locked, 0)
    try:
        r = subprocess.run(prefix + [sys.executable, "-m", "textloc", "detect", str(root), str(locked),
                                     str(root / "**" / "*.png"), "--json", str(out)],
                           capture_output=True, text=True, env=env, timeout=300)
    finally:
        os.chmod(locked, 0o755)
    assert r.returncode == 1, r.stderr
    recs = [json.loads(ln) for ln in out.read_text().splitlines()]
    got = [(os.path.relpath(rec["image"], root), rec.get("error")) for rec in recs]
    denied = "cannot read folder: Permission denied"
    assert got == [(".hidden/h.png", None), ("a.png", None), ("locked", denied), ("sub/.h.png", None),
                   ("sub/b.png", None), ("locked", denied), ("a.png", None), ("locked", denied),
                   ("sub/b.png", None)], got
    assert r.stderr.count(f"textloc: error: {locked}: {denied}\n") == 3, r.stderr


def test_unreadable_folder_simulated(tmp_path, monkeypatch):
    """The same, in this process, with listing the folder failing with EACCES (simulated: runs as any user)."""
    from textloc import cli
    from textloc._image import list_images

    root = _tree(tmp_path / "t")
    (root / "locked").mkdir()
    (root / "locked" / "x.png").write_bytes(b"")
    real = os.scandir

    def scandir(path="."):
        if os.path.basename(os.fspath(path)) == "locked":
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", scandir)
    locked = str(root / "locked")
    problems = []
    assert list_images(root, errors=problems) == [str(root / n) for n in (".hidden/h.png", "a.png", "sub/.h.png",
                                                                           "sub/b.png")]
    assert [(p, e.strerror) for p, e in problems] == [(locked, "Permission denied")]
    with pytest.raises(ImageFileError, match=r"'.*locked': cannot read folder: Permission denied"):
        list_images(root)
    items = cli.expand_paths([str(root), locked])
    assert [os.path.relpath(p, root) for _, p in items] == [".hidden/h.png", "a.png", "locked", "sub/.h.png",
                                                            "sub/b.png", "locked"]
    assert str(_files.folder_error(locked)) == "cannot read folder: Permission denied"
    (tmp_path / "empty").mkdir()
    assert str(_files.folder_error(str(tmp_path / "empty"))).startswith("a folder with no image files (.jpg, ")
