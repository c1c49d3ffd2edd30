"""A minimal progress bar on stderr (no dependency)."""

from __future__ import annotations

import sys
import time

__all__ = ["progress"]


def progress(items, *, total=None, desc="", enabled=True, file=None):
    """Yield from ``items`` while drawing ``desc [####....] k/n  elapsed`` on stderr.

    Redraws at most 10 times a second; disabled (a plain pass-through) when
    ``enabled`` is false.
    """
    if not enabled:
        yield from items
        return
    file = file or sys.stderr
    if total is None:
        try:
            total = len(items)
        except TypeError:
            total = None
    start = last = time.monotonic()
    k = 0

    def draw(final=False):
        el = time.monotonic() - start
        if total:
            n = int(30 * k / total)
            eta = el / k * (total - k) if k else 0.0
            msg = f"\r{desc} [{'#' * n}{'.' * (30 - n)}] {k}/{total}  {el:5.1f}s  eta {eta:5.1f}s"
        else:
            msg = f"\r{desc} {k}  {el:5.1f}s"
        file.write(msg + ("\n" if final else ""))
        file.flush()

    for item in items:
        yield item
        k += 1
        now = time.monotonic()
        if now - last >= 0.1:
            last = now
            draw()
    draw(final=True)
