"""Time of the output stage's box geometry inside ``detect()``: ``nms``, ``resolve_lines``,
``reading_order`` and ``_not_nested`` (the pairwise tests of a few boxes).

Usage::

    python -m bench.studies.driver_parts [--data DIR] [--max-side 640] [--passes 6]

The stream protocol of ``bench/speed/pipeline.py`` (the 200 MSRA-TD500 test photos at 640, each call
a new image, ``backend="taichi"``, after ``warmup()`` and 20 calls); each of the four functions is
wrapped in a wall-clock timer.  Prints the mean ``detect()`` and each function's mean time a call of
``detect()``.  Run it in two checkouts alternately to compare them (``docs/studies/python-overhead.md``).
"""

from __future__ import annotations

import argparse
import collections
import time
from pathlib import Path

from bench.speed._harness import time_calls
from bench.speed.pipeline import DEFAULT_DATA, load_images

PARTS = ("nms", "resolve_lines", "reading_order", "_not_nested")


def main(argv=None) -> int:
    import textloc
    import textloc.localizer as L

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=str, default=str(DEFAULT_DATA))
    ap.add_argument("--max-side", type=int, default=640)
    ap.add_argument("--passes", type=int, default=6)
    args = ap.parse_args(argv)
    imgs, where = load_images(Path(args.data), args.max_side)
    loc = textloc.TextLocalizer(backend="taichi").warmup()
    spent = collections.Counter()
    time_calls(L, PARTS, spent)
    for im in imgs[:20]:
        loc.detect(im)
    spent.clear()
    total, n = 0.0, 0
    for _ in range(args.passes):
        for im in imgs:
            t = time.perf_counter()
            loc.detect(im)
            total += time.perf_counter() - t
            n += 1
    print(f"# {len(imgs)} images from {where}, longest side {args.max_side}, {args.passes} passes; ms a detect() call")
    print(f"detect() mean {1e3 * total / n:.3f}; " + " ".join(f"{k} {1e3 * spent[k] / n:.4f}" for k in PARTS)
          + f"; the four {1e3 * sum(spent.values()) / n:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
