"""What the ``textloc`` commands share: argparse value types and the reservation of stdout.

Used by :mod:`textloc.cli` and the live demo (:mod:`textloc.live`); imports nothing of textloc,
so that ``textloc --help`` stays quick.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys

__all__ = ["fraction", "int_at_least", "max_side_arg", "printable", "stdout_reserved", "stdout_closed",
           "keep_fd1_taken", "silence_stdout", "keep_freed_memory", "EXIT_BROKEN_PIPE"]

#: Exit status when stdout is a pipe whose reader went away (128 + SIGPIPE, as a shell reports a process
#: killed by SIGPIPE); the run stops quietly.
EXIT_BROKEN_PIPE = 141


#: glibc's allocator settings for the commands' processes (``mallopt``): blocks of up to 32 MiB come from
#: the heap instead of their own ``mmap``, and up to 64 MiB of freed heap is kept: a photo's buffers
#: are otherwise mapped, faulted in page by page and unmapped for every image.  Chosen by
#: docs/studies/batch.md (addendum 6).
MALLOC_SETTINGS = {-3: 32 << 20, -1: 64 << 20}  # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD


def keep_freed_memory() -> bool:
    """Apply :data:`MALLOC_SETTINGS` to this process (glibc only, and not when a ``MALLOC_*`` variable
    or ``GLIBC_TUNABLES`` already says what the user wants); returns whether they were applied.  For
    the commands only: the library leaves the allocator of the user's process alone."""
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc"):
            return False
    except (AttributeError, ValueError, OSError):  # (not a glibc system)
        return False
    if "GLIBC_TUNABLES" in os.environ or any(k.startswith("MALLOC_") for k in os.environ):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        return all(libc.mallopt(k, v) == 1 for k, v in MALLOC_SETTINGS.items())
    except (OSError, AttributeError):
        return False


def fraction(text):
    """An argparse type: a number in [0, 1].

    >>> fraction("0.25")
    0.25
    """
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return value


def max_side_arg(text):
    """``--max-side N``: an int >= 16, or 0 for no limit (returned as 0).

    >>> max_side_arg("640"), max_side_arg("0")
    (640, 0)
    """
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 16 or 0, got {text!r}") from None
    if v != 0 and v < 16:
        raise argparse.ArgumentTypeError(f"expected an integer >= 16 or 0 (no limit), got {v}")
    return v


def int_at_least(lo: int):
    """An argparse type: an int >= ``lo``.

    >>> int_at_least(2)("5")
    5
    """

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}")
        return v

    return parse


def printable(text) -> str:
    """``text`` for a one-line message: characters that are not printable (a newline, an escape
    sequence, a byte of a file name that is not UTF-8) escaped as ``repr`` escapes them.

    >>> print(printable("a\\nb\\x1b[0m.png"), printable("caf\\udce9.png"), printable("é ok.png"))
    a\\nb\\x1b[0m.png caf\\udce9.png é ok.png
    """
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def keep_fd1_taken() -> None:
    """If file descriptor 1 is closed (``1>&-``), open ``os.devnull`` on it.

    Else the next file opened (a JSON output, a temporary file) would get
    descriptor 1 and receive whatever a library prints to "stdout".  Python
    has already set ``sys.stdout`` to None in that case: :func:`stdout_closed`.
    """
    try:
        os.fstat(1)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
        if fd != 1:
            os.dup2(fd, 1)
            os.close(fd)


def stdout_closed() -> bool:
    """Whether the process started with stdout closed (Python then sets ``sys.stdout`` to None)."""
    return sys.stdout is None


def silence_stdout() -> None:
    """After a broken pipe: point fd 1 at ``os.devnull``, so that the interpreter's last flush of
    ``sys.stdout`` does not fail again ("Exception ignored ... BrokenPipeError")."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    os.dup2(fd, 1)
    os.close(fd)


@contextlib.contextmanager
def stdout_reserved(option: str = "--json -", instead: str = "--json OUT.jsonl"):
    """Yield a text stream on the real stdout while fd 1 and ``sys.stdout`` go to stderr.

    With ``--json -`` / ``--jsonl -`` the results are the only bytes on stdout: whatever else
    prints (Taichi, a library, our own progress) reaches stderr instead.  A closed stdout raises
    ``OSError`` naming ``option`` (and ``instead``, what to give instead); a broken pipe raises
    ``BrokenPipeError`` from the write that met it (see :data:`EXIT_BROKEN_PIPE`).
    """
    if stdout_closed():
        raise OSError(f"stdout is closed: cannot write {option} there; give {instead}")
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    real = os.fdopen(saved, "w", buffering=1, encoding="utf-8")
    old = sys.stdout
    sys.stdout = sys.stderr
    try:
        yield real
    finally:
        sys.stdout = old
        failed = None
        try:
            real.flush()
        except OSError as exc:  # the reader went away
            failed = exc
        os.dup2(real.fileno(), 1)
        try:
            real.close()
        except OSError:
            pass  # (the flush above failed already; the descriptor is closed all the same)
        if failed is not None and sys.exc_info()[0] is None:
            raise failed
