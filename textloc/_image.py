"""Input images: validation, grey conversion, resizing, and reading image files safely.

Arrays (:func:`to_gray`, used by ``TextLocalizer.detect``) must be ``uint8``
``(H, W)`` grey, ``(H, W, 1)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, with
``1 <= H, W <= MAX_SIDE`` and at most ``MAX_ARRAY_PIXELS`` pixels.  Any
memory layout is accepted (non-contiguous, negative-stride, broadcast and
read-only views are copied to a C-contiguous array when needed; the input is
never written).  Anything else raises :class:`~textloc.errors.ImageTypeError`
(wrong type or dtype: also a ``TypeError``),
:class:`~textloc.errors.ImageTooLargeError` or
:class:`~textloc.errors.ImageError` (both also ``ValueError``).

Files (:func:`read_image`, used by the ``textloc`` command) are read only
when their format is one we can size from the header (PNG, JPEG, GIF, BMP,
TIFF, WebP, PBM/PGM/PPM) and the header's width x height is at most
``max_pixels`` (default ``MAX_FILE_PIXELS``): a decompression bomb (a small
file claiming 100000 x 100000 pixels) is refused before any pixel is decoded.
"""

from __future__ import annotations

import os
import stat
import struct

import cv2
import numpy as np

from tikernels._validate import MAX_WIDTH

from .errors import ImageError, ImageFileError, ImageTooLargeError, ImageTypeError

__all__ = ["to_gray", "resize_to", "fit_max_side", "read_image", "read_reduced", "reduction_factor", "image_size", "list_images", "IMAGE_EXTENSIONS",
           "MAX_FILE_PIXELS", "MAX_ARRAY_PIXELS", "MAX_SIDE"]

ACCEPTED = "a uint8 array of shape (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA"

#: Default pixel limit of :func:`read_image` (8192 x 8192; a decoded BGR image of that size takes 192 MiB).
MAX_FILE_PIXELS = 1 << 26
#: Pixel limit of arrays given to ``detect`` (16384 x 16384).
MAX_ARRAY_PIXELS = 1 << 28
#: Longest side accepted for arrays (the kernels pack the row width in 20 bits).
MAX_SIDE = MAX_WIDTH
#: File name extensions (lower case) that folder inputs of ``textloc detect`` and the demo take as images.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".gif")


def list_images(folder, *, errors=None) -> "list[str]":
    """The image files (by :data:`IMAGE_EXTENSIONS`) under ``folder``, recursively, sorted as strings.

    Symbolic links to files are listed under their own names (a dangling one
    too: reading it says why it fails); links to folders inside ``folder``
    are not followed (a link to ``..`` would list the same files again and
    again, without end).  A folder that cannot be listed (permission denied)
    raises :class:`~textloc.errors.ImageFileError`; with ``errors`` (a list)
    it is appended to it as ``(path, OSError)`` instead, and skipped.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     for name in ("b.PNG", "a/c.jpg", "notes.txt"):
    ...         (pathlib.Path(d) / name).parent.mkdir(exist_ok=True)
    ...         (pathlib.Path(d) / name).touch()
    ...     os.symlink("..", os.path.join(d, "a", "up"))  # not followed
    ...     [os.path.relpath(f, d) for f in list_images(d)]
    ['a/c.jpg', 'b.PNG']
    """
    from pathlib import Path

    found, problems = [], []
    for top, _dirs, files in os.walk(folder, onerror=problems.append):  # (followlinks=False)
        found.extend(str(Path(top, f)) for f in files if os.path.splitext(f)[1].lower() in IMAGE_EXTENSIONS)
    failed = [(str(Path(exc.filename if exc.filename is not None else folder)), exc) for exc in problems]
    if failed and errors is None:
        path, exc = failed[0]
        raise ImageFileError(f"{path!r}: cannot read folder: {exc.strerror or exc}")
    if errors is not None:
        errors.extend(failed)
    return sorted(found)


def to_gray(image, name: str = "image") -> np.ndarray:
    """Return the C-contiguous uint8 grey image of ``image`` or raise.

    Raises
    ------
    ImageTypeError
        ``image`` is not a ``numpy.ndarray`` or its dtype is not ``uint8``
        (float, bool, int64... are refused rather than guessed at: convert
        with e.g. ``np.clip(a, 0, 255).astype(np.uint8)``).
    ImageTooLargeError
        More than ``MAX_ARRAY_PIXELS`` pixels or a side longer than ``MAX_SIDE``.
    ImageError
        Any other shape, or an empty image.

    Examples
    --------
    >>> to_gray(np.zeros((2, 3, 3), np.uint8)).shape
    (2, 3)
    >>> to_gray(np.zeros((2, 3), np.float32))
    Traceback (most recent call last):
    ...
    textloc.errors.ImageTypeError: image must be a uint8 array of shape (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, got float32 array of shape (2, 3)
    """
    if not isinstance(image, np.ndarray):
        raise ImageTypeError(f"{name} must be {ACCEPTED}, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ImageTypeError(f"{name} must be {ACCEPTED}, got {image.dtype} array of shape {image.shape}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise ImageError(f"{name} must be {ACCEPTED}, got uint8 array of shape {image.shape}")
    h, w = image.shape[:2]
    if h < 1 or w < 1:
        raise ImageError(f"{name} must not be empty, got shape {image.shape}")
    if h > MAX_SIDE or w > MAX_SIDE or h * w > MAX_ARRAY_PIXELS:
        raise ImageTooLargeError(
            f"{name} is too large, got shape {image.shape} ({h * w} pixels); accepted: sides <= {MAX_SIDE} "
            f"and at most {MAX_ARRAY_PIXELS} pixels (downscale it first)"
        )
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    return cv2.cvtColor(np.ascontiguousarray(image), code)


def resize_to(gray: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-average resize (identity when the size is unchanged)."""
    if gray.shape[1] == width and gray.shape[0] == height:
        return gray
    return cv2.resize(gray, (width, height), interpolation=cv2.INTER_AREA)


def fit_max_side(gray: np.ndarray, max_side: "int | None") -> np.ndarray:
    """Downscale so that the longest side is at most ``max_side`` (never upscales)."""
    h, w = gray.shape
    if max_side is None or max(h, w) <= max_side:
        return gray
    s = max_side / max(h, w)
    return resize_to(gray, max(1, round(w * s)), max(1, round(h * s)))


# ------------------------------------------------------------------------------------ files
#: libjpeg's scaled decoding (the IDCT computes 1/k of the pixels directly), by factor k
_REDUCED = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def reduction_factor(fmt: str, width: int, height: int, max_side: "int | None") -> int:
    """The factor :func:`read_reduced` decodes a ``fmt`` image of ``width x height`` at: the largest k
    of 8, 4, 2 whose 1/k image (libjpeg rounds its sides up) keeps a side of at least ``max_side``, for
    JPEG only (the other decoders decode in full, then resize: no faster); else 1.

    Examples
    --------
    >>> reduction_factor("JPEG", 1600, 1200, 800), reduction_factor("JPEG", 1296, 864, 800)
    (2, 1)
    >>> reduction_factor("JPEG", 4000, 3000, 800), reduction_factor("PNG", 4000, 3000, 800)
    (4, 1)
    """
    if fmt != "JPEG" or not max_side:
        return 1
    side = max(width, height)
    for k in (8, 4, 2):
        if -(-side // k) >= max_side:
            return k
    return 1


def read_reduced(path, max_side: "int | None", *, max_pixels: int = MAX_FILE_PIXELS):
    """``(image, (width, height))``: a file read for detection at longest side ``max_side``.

    A JPEG of at least twice that side is decoded in grey at 1/2, 1/4 or 1/8 of its size
    (:func:`reduction_factor`; ``cv2.IMREAD_REDUCED_GRAYSCALE_k``, EXIF orientation ignored), never
    below ``max_side``; any other file as :func:`read_image` reads it.  ``(width, height)`` is the
    stored image's size (the header's for a reduced JPEG, else the decoded image's), the pixels a
    detection's coordinates are given in (:meth:`textloc.TextLocalizer.detect_reduced`).  The
    checks, limits and errors are :func:`read_image`'s.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.jpg")
    >>> cv2.imwrite(p, np.full((1200, 1600, 3), 90, np.uint8))
    True
    >>> img, size = read_reduced(p, 800)
    >>> img.shape, size
    ((600, 800), (1600, 1200))
    """
    data, where = _read_file(path, max_pixels)
    img, w, h = _decode(data, max_pixels, where, max_side)
    if img.shape[:2] == (h, w) or reduction_factor("JPEG" if data[:2] == b"\xff\xd8" else "", w, h, max_side) == 1:
        return img, (int(img.shape[1]), int(img.shape[0]))  # decoded in full: its own size, as read_image gives it
    return img, (w, h)

FORMATS = ("PNG", "JPEG", "GIF", "BMP", "TIFF", "WebP", "PNM")
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class _Short(Exception):
    """The header ends early."""


def _u(data: bytes, fmt: str, off: int):
    n = struct.calcsize(fmt)
    if off < 0 or off + n > len(data):
        raise _Short
    return struct.unpack_from(fmt, data, off)


def _png(d):
    if d[12:16] != b"IHDR":
        raise _Short
    w, h = _u(d, ">II", 16)
    return w, h


def _jpeg(d):
    i = 2
    while True:
        (b,) = _u(d, "B", i)
        if b != 0xFF:
            raise _Short  # not at a marker: corrupt
        while True:  # fill bytes
            i += 1
            (m,) = _u(d, "B", i)
            if m != 0xFF:
                break
        i += 1
        if m == 0x01 or 0xD0 <= m <= 0xD7:
            continue
        if m in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            raise _Short
        (length,) = _u(d, ">H", i)
        if length < 2:
            raise _Short
        if m in _JPEG_SOF:
            _, h, w = _u(d, ">BHH", i + 2)
            if h == 0:  # height given later by a DNL marker: not supported
                raise _Short
            return w, h
        i += length


def _gif(d):
    w, h, flags = _u(d, "<HHB", 6)
    i = 13 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0)
    W, H = w, h
    while True:  # every frame must fit the limit too: the decoder allocates the largest
        (b,) = _u(d, "B", i)
        if b == 0x3B:  # trailer
            return W, H
        if b == 0x21:  # extension: label, then sub-blocks
            i += 2
        elif b == 0x2C:
            x, y, fw, fh, f = _u(d, "<HHHHB", i + 1)
            W, H = max(W, x + fw), max(H, y + fh)
            i += 10 + (3 << ((f & 7) + 1) if f & 0x80 else 0) + 1  # descriptor, local table, LZW size
        else:
            raise _Short
        while True:
            (n,) = _u(d, "B", i)
            i += 1 + n
            if n == 0:
                break


def _bmp(d):
    (size,) = _u(d, "<I", 14)
    if size == 12:
        return _u(d, "<HH", 18)
    w, h = _u(d, "<ii", 18)
    return abs(w), abs(h)


def _tiff(d):
    e = "<" if d[:2] == b"II" else ">"
    (ifd,) = _u(d, e + "I", 4)
    (n,) = _u(d, e + "H", ifd)
    size = {}
    for k in range(n):
        tag, typ, _ = _u(d, e + "HHI", ifd + 2 + 12 * k)
        if tag in (256, 257):
            v = _u(d, e + "H", ifd + 10 + 12 * k)[0] if typ == 3 else _u(d, e + "I", ifd + 10 + 12 * k)[0]
            size[tag] = v
    if 256 not in size or 257 not in size:
        raise _Short
    return size[256], size[257]


def _webp(d):
    kind = d[12:16]
    if kind == b"VP8X":
        if len(d) < 30:
            raise _Short
        return int.from_bytes(d[24:27], "little") + 1, int.from_bytes(d[27:30], "little") + 1
    if kind == b"VP8L":
        (sig, bits) = _u(d, "<BI", 20)
        if sig != 0x2F:
            raise _Short
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if kind == b"VP8 ":
        if d[23:26] != b"\x9d\x01\x2a":
            raise _Short
        w, h = _u(d, "<HH", 26)
        return w & 0x3FFF, h & 0x3FFF
    raise _Short


def _pnm(d):
    tokens, i = [], 2
    while len(tokens) < 2:
        if i >= len(d) or i > 4096:
            raise _Short
        c = d[i : i + 1]
        if c == b"#":
            j = d.find(b"\n", i)
            i = len(d) if j < 0 else j + 1
        elif c.isspace():
            i += 1
        else:
            j = i
            while j < len(d) and not d[j : j + 1].isspace() and d[j : j + 1] != b"#":
                j += 1
            tok = d[i:j]
            if not tok.isdigit():
                raise _Short
            tokens.append(int(tok))
            i = j
    return tokens[0], tokens[1]


def _sniff(d: bytes):
    if d[:8] == b"\x89PNG\r\n\x1a\n":
        return "PNG", _png
    if d[:2] == b"\xff\xd8":
        return "JPEG", _jpeg
    if d[:6] in (b"GIF87a", b"GIF89a"):
        return "GIF", _gif
    if d[:2] == b"BM":
        return "BMP", _bmp
    if d[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF", _tiff
    if d[:4] == b"RIFF" and d[8:12] == b"WEBP":
        return "WebP", _webp
    if len(d) >= 3 and d[:1] == b"P" and d[1:2] in b"123456" and d[2:3].isspace():
        return "PNM", _pnm
    return None, None


def image_size(data: bytes):
    """``(format, width, height)`` read from the header of encoded image ``data``, without decoding.

    Raises :class:`~textloc.errors.ImageFileError` when the format is not one
    of ``FORMATS`` or the header is truncated or corrupt.

    Examples
    --------
    >>> ok, png = cv2.imencode(".png", np.zeros((3, 5), np.uint8))
    >>> image_size(png.tobytes())
    ('PNG', 5, 3)
    """
    data = data if isinstance(data, bytes) else bytes(data)
    fmt, parse = _sniff(data)
    if fmt is None:
        head = data[:8]
        raise ImageFileError(
            f"unsupported or unrecognised image format (first bytes {head!r}); accepted: {', '.join(FORMATS)}"
        )
    try:
        w, h = parse(data)
    except (_Short, struct.error):
        raise ImageFileError(f"truncated or corrupt {fmt} header") from None
    return fmt, int(w), int(h)


def read_image(path, *, max_pixels: int = MAX_FILE_PIXELS) -> np.ndarray:
    """Decode an image file as stored: uint8 ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA.

    The header is checked before any pixel is decoded: the format must be one
    of PNG, JPEG, GIF, BMP, TIFF, WebP or PBM/PGM/PPM (sniffed from the bytes,
    not the file name), and ``width * height <= max_pixels``; the file itself
    may not exceed ``8 * max_pixels + 1 MiB`` bytes.

    * EXIF orientation is **ignored**: pixels are returned in the stored
      grid, the coordinates the datasets' ground truth and ``textloc eval``
      use (a camera that tags its frames as rotated gets boxes in the stored
      frame).
    * 16-bit samples keep their top byte (``v >> 8``); grey + alpha is
      returned as BGRA; CMYK JPEG as BGR; an animated GIF gives its first frame;
      a multi-page TIFF its first page.

    Raises
    ------
    ImageFileError
        The path is missing, not a regular file or unreadable (also an
        ``OSError``), or the content is empty, not an image, in an unsupported
        format, truncated, corrupt, or has samples other than 8/16-bit unsigned.
    ImageTooLargeError
        The header (or the file size) exceeds ``max_pixels``.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.png")
    >>> cv2.imwrite(p, np.full((4, 6), 7, np.uint8))
    True
    >>> read_image(p).shape
    (4, 6)
    >>> read_image(p, max_pixels=10)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    textloc.errors.ImageTooLargeError: ...x.png': PNG header says 6 x 4 = 24 pixels, more than max_pixels = 10
    """
    data, where = _read_file(path, max_pixels)
    return _decode(data, max_pixels, where, None)[0]


def _read_file(path, max_pixels):
    """The bytes of the image file ``path`` and its name for messages, after :func:`read_image`'s checks."""
    if isinstance(max_pixels, bool) or not isinstance(max_pixels, (int, np.integer)) or max_pixels < 1:
        raise ValueError(f"max_pixels must be an int >= 1, got {max_pixels!r}")
    path = os.fspath(path)
    where = repr(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ImageFileError(f"{where}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise ImageFileError(f"{where}: cannot read: it is {kind}; expected an image file")
    limit = 8 * int(max_pixels) + (1 << 20)
    if st.st_size > limit:
        raise ImageTooLargeError(f"{where}: {st.st_size} bytes, more than {limit} for max_pixels = {max_pixels}")
    if st.st_size == 0:
        raise ImageFileError(f"{where}: empty file (0 bytes); expected an image file")
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise ImageFileError(f"{where}: cannot read: {exc.strerror or exc}") from None
    return data, where


def decode_image(data: bytes, *, max_pixels: int = MAX_FILE_PIXELS, name: str = "image data") -> np.ndarray:
    """:func:`read_image` for bytes already in memory (same checks and result; ``name`` is used in messages)."""
    return _decode(data, max_pixels, name, None)[0]


def _decode(data, max_pixels, name, reduce_to):
    """``(image, width, height)``: :func:`decode_image`, with the header's size; ``reduce_to``: see
    :func:`read_reduced`."""
    if len(data) == 0:
        raise ImageFileError(f"{name}: empty (0 bytes); expected an image file")
    try:
        fmt, w, h = image_size(data)
    except ImageFileError as exc:
        raise ImageFileError(f"{name}: {exc}") from None
    if w < 1 or h < 1:
        raise ImageFileError(f"{name}: {fmt} header says {w} x {h} pixels; expected a non-empty image")
    if w * h > max_pixels:
        raise ImageTooLargeError(
            f"{name}: {fmt} header says {w} x {h} = {w * h} pixels, more than max_pixels = {max_pixels}"
        )
    flags = cv2.IMREAD_UNCHANGED
    k = reduction_factor(fmt, w, h, reduce_to)
    if k > 1:  # (EXIF orientation ignored, as IMREAD_UNCHANGED ignores it)
        flags = _REDUCED[k] | cv2.IMREAD_IGNORE_ORIENTATION
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as exc:
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else "decoder error"
        raise ImageFileError(f"{name}: cannot decode {fmt} data ({detail})") from None
    if img is None or img.size == 0:
        raise ImageFileError(f"{name}: cannot decode {fmt} data (truncated, corrupt or unsupported variant)")
    if img.shape[0] * img.shape[1] > max_pixels:  # the decoder disagrees with the header
        raise ImageTooLargeError(f"{name}: decoded to shape {img.shape}, more than max_pixels = {max_pixels}")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ImageFileError(f"{name}: {fmt} with {img.dtype} samples is not supported; expected 8- or 16-bit unsigned")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    elif img.ndim == 3 and img.shape[2] == 2:  # grey + alpha, should a decoder return it so: keep the grey
        img = img[:, :, 0]
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (3, 4))):
        raise ImageFileError(f"{name}: decoded to unsupported shape {img.shape}")
    return np.ascontiguousarray(img), w, h
