"""How far ``backend="taichi"`` can outrun ``backend="reference"``: the time both backends share.

Usage::

    python -m bench.studies.speedup_ceiling [--data DIR] [--max-side 640] [--passes 6]

The two backends run the same driver; only the three kernel calls of ``textloc._ops``
(``candidate_regions``, ``dwt_moments``, ``stroke_stats``) differ.  Each call is timed inside
``detect()`` on the stream protocol of ``bench/speed/pipeline.py`` (each call a new image, passes
alternating between the backends, decoding and resizing excluded).  Per backend: the median
``detect()``, the mean time inside the kernel calls, and the rest (the shared driver: grey
conversion, pyramid, region rules, SVM, NMS, lines, words, polygons).  The ceiling is
``reference / shared``: the speed-up if the kernels took no time at all; and the kernel time a
target speed-up leaves (``reference / target - shared``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from bench.speed._harness import machine_info, time_calls
from bench.speed.pipeline import DEFAULT_DATA, load_images

OPS = ("candidate_regions", "dwt_moments", "stroke_stats")


def timed_ops(loc, spent):
    """Wrap ``loc``'s kernel calls so that each adds its wall time to ``spent[name]``."""
    ns = type(loc._fixed)(**vars(loc._fixed))
    time_calls(ns, OPS, spent)
    loc._fixed = ns  # (the calls of a localizer of a fixed backend)


def main(argv=None) -> int:
    import textloc

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=str, default=str(DEFAULT_DATA))
    ap.add_argument("--max-side", type=int, default=640)
    ap.add_argument("--passes", type=int, default=6)
    ap.add_argument("--target", type=float, default=4.0, help="speed-up whose kernel budget to print")
    args = ap.parse_args(argv)
    imgs, where = load_images(Path(args.data), args.max_side)
    locs, spent, calls = {}, {}, {}
    for b in ("taichi", "reference"):
        locs[b] = textloc.TextLocalizer(backend=b).warmup()
        for im in imgs[:20]:
            locs[b].detect(im)
        spent[b], calls[b] = dict.fromkeys(OPS, 0.0), []
        timed_ops(locs[b], spent[b])
    order = [("taichi", "reference")[(p + p // 2) % 2] for p in range(args.passes * 2)]  # t r r t t r ...
    for b in order:
        for im in imgs:
            t = time.perf_counter()
            locs[b].detect(im)
            calls[b].append(time.perf_counter() - t)
    print(f"# {machine_info()}")
    print(f"# {len(imgs)} images from {where}, longest side {args.max_side}, {args.passes} stream passes per backend, "
          f"alternating (`python -m bench.studies.speedup_ceiling`)")
    print("| backend | detect() median ms | mean ms | kernel calls, mean ms | "
          + " | ".join(f"{n}, mean ms" for n in OPS) + " | shared driver, mean ms |")
    print("|---|---:|---:|---:|" + "---:|" * len(OPS) + "---:|")
    rows = {}
    for b in ("taichi", "reference"):
        n = len(calls[b])
        mean = 1e3 * float(np.mean(calls[b]))
        k = {name: 1e3 * spent[b][name] / n for name in OPS}
        ktot = sum(k.values())
        rows[b] = (1e3 * statistics.median(calls[b]), mean, ktot, mean - ktot)
        print(f"| {b} | {rows[b][0]:.3f} | {mean:.3f} | {ktot:.3f} | " + " | ".join(f"{k[name]:.3f}" for name in OPS)
              + f" | {rows[b][3]:.3f} |")
    ref_mean, shared = rows["reference"][1], rows["taichi"][3]
    print(f"\nspeed-up of the means: {ref_mean / rows['taichi'][1]:.2f}x (medians {rows['reference'][0] / rows['taichi'][0]:.2f}x)")
    print(f"ceiling with kernels that take no time: reference / shared = {ref_mean:.3f} / {shared:.3f} = "
          f"{ref_mean / shared:.2f}x")
    budget = ref_mean / args.target - shared
    if budget > 0:
        print(f"kernel time a {args.target:g}x speed-up leaves: {ref_mean:.3f} / {args.target:g} - {shared:.3f} = "
              f"{budget:.3f} ms (today {rows['taichi'][2]:.3f} ms: {rows['taichi'][2] / budget:.1f}x too long)")
    else:
        print(f"a {args.target:g}x speed-up is out of reach even with kernels that take no time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
