"""Files the ``textloc`` commands read and write, shared by :mod:`textloc.cli` and :mod:`textloc.batch`.

Inputs: :func:`expand_paths` (files, folders, globs that do not follow folder links) and
:func:`read_image_file` (the guarded :func:`textloc.read_image`, the decoder's complaint added).
Outputs: drawings and crops written inside their folder through a temporary file
(:func:`write_inside`: never through an existing link), their names (:func:`output_name`), and
JSON lines that refuse NaN and infinity (:func:`json_line`).  Messages to stderr go through
:func:`say`, which waits while a decoder's output is being captured.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import sys
import threading

from ._cmdline import printable
from .errors import ImageFileError, TextlocError

__all__ = ["expand_paths", "glob_paths", "folder_error", "say", "STDERR_LOCK", "stderr_captured", "read_image_file",
           "draw_regions", "write_image", "write_crops", "output_name", "write_inside", "json_line", "one_line",
           "JSON_NOT_FINITE", "DRAW_EXTENSIONS"]

JSON_NOT_FINITE = ("the result holds a number that is not finite (NaN or infinity), which JSON cannot hold; "
                   "the model is unusable")


def expand_paths(paths):
    """Files, folders (their images, recursively, sorted) and globs -> list of ``(shown, path)``.

    A pattern or path that matches nothing is kept, so that it is reported as
    an error in the output rather than silently dropped; so is a folder that
    cannot be listed.  Neither a folder nor ``**`` in a pattern descends into
    symbolic links to folders (a link to ``..`` would repeat the same files
    without end); a link to a file is taken like a file.
    """
    from ._image import list_images

    out = []
    for p in paths:
        problems = []
        if os.path.isdir(p):
            found = sorted(list_images(p, errors=problems) + [path for path, _ in problems])
            out.extend((f, f) for f in found) if found else out.append((p, p))  # an empty folder is reported
        elif os.path.exists(p):
            out.append((p, p))
        elif glob.has_magic(p):
            found = sorted(set(glob_paths(p, problems)))
            matched = [f for f in found if not os.path.isdir(f)] + [path for path, _ in problems]
            out.extend((f, f) for f in sorted(matched)) if found else out.append((p, p))
        else:
            out.append((p, p))
    return out


def glob_paths(pattern: str, problems: list) -> "list[str]":
    """``glob.glob(pattern, recursive=True)``, except that ``**`` does not descend into symbolic links to
    folders (``glob`` follows them, into cycles); folders ``**`` cannot list go to ``problems`` as
    ``(path, OSError)``."""
    import re

    seps = re.escape(os.sep + (os.altsep or ""))
    parts = re.split(f"[{seps}]", pattern)
    if "**" not in parts:
        return glob.glob(pattern)  # each component lists one folder: no recursion
    i = parts.index("**")
    head, rest = os.sep.join(parts[:i]), os.sep.join(parts[i + 1 :])
    if i == 1 and parts[0] == "":  # "/**/..."
        head = os.sep
    bases = glob.glob(head) if glob.has_magic(head) else [head]
    out = []
    for base in bases:
        if not os.path.isdir(base or os.curdir):
            continue
        errors = []
        for top, dirs, _files in os.walk(base or os.curdir, onerror=errors.append):  # (followlinks=False)
            dirs[:] = [d for d in dirs if not d.startswith(".")]  # as glob: "**" skips hidden folders
            if not base:  # a relative "**/...": names without "./", as glob gives them
                top = "" if top == os.curdir else top[len(os.curdir + os.sep) :]
            if rest:
                out.extend(glob_paths(os.path.join(glob.escape(top), rest), problems))
            else:  # "x/**": the folders and everything in them
                out.extend([top] * bool(top) + glob.glob(os.path.join(glob.escape(top), "*")))
        problems.extend((e.filename if base else os.path.normpath(e.filename), e) for e in errors)
    return out


def folder_error(path) -> ImageFileError:
    """Why a folder gives no image: it cannot be listed, or it holds none."""
    try:
        with os.scandir(path):
            pass
    except OSError as exc:
        return ImageFileError(f"cannot read folder: {exc.strerror or exc}")
    from ._image import IMAGE_EXTENSIONS

    return ImageFileError(f"a folder with no image files ({', '.join(IMAGE_EXTENSIONS)})")


#: Held while fd 2 is captured (:func:`_stderr_captured`) and while a message is written to stderr: the
#: capture points the process's fd 2 at a file, so two at once (decoding threads) would restore the wrong
#: descriptor, and a message written meanwhile would land in the file.
STDERR_LOCK = threading.RLock()


def say(*parts, file=None) -> None:
    """``print(*parts, file=sys.stderr)`` while no decoder's output is being captured (:data:`STDERR_LOCK`)."""
    with STDERR_LOCK:
        print(*parts, file=file or sys.stderr)


@contextlib.contextmanager
def stderr_captured(enabled=True):
    """Send fd 2 to a temporary file (decoders such as libpng print there); yield a function returning it.

    Holds :data:`STDERR_LOCK` meanwhile (one capture at a time in the process; a message written by
    :func:`say` in another thread waits for its end)."""
    if not enabled:
        yield lambda: ""
        return
    import tempfile

    with STDERR_LOCK, tempfile.TemporaryFile(mode="w+b") as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield lambda: (tmp.seek(0), tmp.read().decode("utf-8", "replace"))[1]
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def read_image_file(path, *, quiet=True, reduce_to=None):
    """:func:`textloc.read_image`, with a decoder's own complaint (if any) added to the error message.

    ``reduce_to``: read as :func:`textloc._image.read_reduced` reads for that working side, and
    return ``(image, (width, height))``."""
    from ._image import read_image, read_reduced

    with stderr_captured(quiet) as captured:
        try:
            return read_reduced(path, reduce_to) if reduce_to else read_image(path)
        except ImageFileError as exc:
            said = [ln.strip() for ln in captured().splitlines() if ln.strip()]
            if said and said[-1] not in str(exc):
                raise ImageFileError(f"{exc} [decoder: {said[-1][:200]}]") from None
            raise


def draw_regions(img, regions, path_out):
    import cv2
    import numpy as np

    vis = img if img.ndim == 3 and img.shape[2] == 3 else cv2.cvtColor(
        img, cv2.COLOR_GRAY2BGR if img.ndim == 2 else cv2.COLOR_BGRA2BGR
    )
    vis = vis.copy()
    t = max(1, round(max(vis.shape[:2]) / 640))
    for r in regions:
        for x, y, w, h in r.words:
            cv2.rectangle(vis, (x, y), (x + w - 1, y + h - 1), (255, 160, 0), t)
        cv2.rectangle(vis, (r.x, r.y), (r.x + r.w - 1, r.y + r.h - 1), (0, 0, 255), t)
        cv2.polylines(vis, [np.round(np.array(r.polygon)).astype(np.int32)], True, (0, 255, 0), t)
        if r.text:  # (textloc read) the text above the line, ASCII only: OpenCV's fonts have no others
            label = r.text.encode("ascii", "replace").decode()
            cv2.putText(vis, label, (r.x, max(12 * t, r.y - 3 * t)), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * t,
                        (0, 0, 255), t, cv2.LINE_AA)
    write_image(path_out, vis, "the drawing")


def write_image(path_out, img, what):
    import cv2

    ext = os.path.splitext(path_out)[1].lower()
    try:
        ok, buf = cv2.imencode(ext, img)
    except cv2.error:
        ok = False
    if not ok:
        raise OSError(f"cannot encode {what} as {ext or 'an image'}")
    write_inside(path_out, buf.tobytes())


def write_crops(img, regions, folder, stem, height) -> int:
    """``--crops``: each line upright (:func:`textloc.extract.extract`) as ``<stem>_<k>.png`` and its
    binarisation as ``<stem>_<k>_bin.png``, k from 0 in reading order; returns the files written."""
    from .extraction import extract

    for k, r in enumerate(regions):
        crop = extract(img, r, height=height)
        write_image(os.path.join(folder, f"{stem}_{k}.png"), crop.image, "a crop")
        write_image(os.path.join(folder, f"{stem}_{k}_bin.png"), crop.binary, "a crop")
    return 2 * len(regions)


DRAW_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


def output_name(path, used: set) -> str:
    """A file name for ``--draw``: the input's base name, never a path, ``.`` or ``..``, unique among ``used``."""
    name = os.path.basename(os.path.normpath(str(path)).replace("\\", "/").rstrip("/")) or "image"
    name = "".join(c if c.isprintable() and c not in "/\\" else "_" for c in name)
    if name in (".", ".."):
        name = "image"
    stem, suf = os.path.splitext(name)
    if suf.lower() not in DRAW_EXTENSIONS:  # a format we cannot write a colour drawing in: PNG
        stem, suf = name, ".png"
    out, k = stem + suf, 1
    while out.lower() in used:
        out = f"{stem}_{k}{suf}"
        k += 1
    used.add(out.lower())
    return out


def write_inside(path_out, data: bytes) -> None:
    """Write ``data`` to ``path_out`` through a temporary file in the same folder, then rename.

    The rename replaces whatever ``path_out`` was (a symbolic link too) instead
    of writing through it, so nothing outside the folder is touched.  The file
    is created as ``open()`` creates one (mode 0o666 less the umask; mkstemp's
    0600 made drawings unreadable to the group when the JSON file was not).
    """
    import secrets

    folder = os.path.dirname(os.path.abspath(path_out))
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    while True:  # a fresh name (O_EXCL: never an existing file or link)
        tmp = os.path.join(folder, f".textloc-{secrets.token_hex(8)}.tmp")
        try:
            fd = os.open(tmp, flags, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path_out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def json_line(rec) -> str:
    """``rec`` as one line of JSON; a NaN or infinity (not JSON, though json.dumps writes it) is refused."""
    try:
        return json.dumps(rec, allow_nan=False) + "\n"
    except ValueError:
        raise TextlocError(JSON_NOT_FINITE) from None


def one_line(exc) -> str:
    msg = printable(" ".join(str(exc).split())) or type(exc).__name__
    return msg if len(msg) <= 1000 else msg[:997] + "..."
