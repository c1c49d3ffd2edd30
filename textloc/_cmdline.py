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

__all__ = ["fraction", "int_at_least", "max_side_arg", "printable", "stdout_reserved"]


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


@contextlib.contextmanager
def stdout_reserved():
    """Yield a text stream on the real stdout while fd 1 and ``sys.stdout`` go to stderr.

    With ``--json -`` / ``--jsonl -`` the results are the only bytes on stdout: whatever else
    prints (Taichi, a library, our own progress) reaches stderr instead.
    """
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
        real.flush()
        os.dup2(real.fileno(), 1)
        real.close()
