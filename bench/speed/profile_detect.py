"""Where the time of ``TextLocalizer.detect`` goes, and what a kernel launch costs.

Usage::

    python -m bench.speed.profile_detect [--data DIR] [--max-side 640] [--repeats 3]

1. Launch overhead: a trivial kernel with two NumPy arrays and two ints,
   launched through Taichi's own ``kernel(*args)`` and through
   ``tikernels._runtime.launch`` (the fast path after the first call);
   median of 3000 launches each, after warm-up.
2. detect(): the images (default: MSRA-TD500 test at longest side 640, decoding
   and resizing excluded, as in ``bench/speed/pipeline.py``) are detected
   ``--repeats`` times; per image (mean), the time inside each kernel family's
   launches (the compiled C++ launch), the host-side Python around those
   launches (validation, buffers), and everything else (grey conversion,
   pyramid, region rules, SVM, NMS, polygons).

With ``--tasks`` instead: Taichi's kernel profiler (``ti.init(kernel_profiler=True)``)
times each offloaded task of the kernels (the fused kernel's pass 1, pass 2
and labelling loops, the moments loop), mean per call, (a) inside
``detect()`` and (b) for ``tikernels.candidate_regions`` called three times
back to back on each image's inputs (caches and threads warm): the difference
is what the host work between launches costs the kernels.
"""

# (no "from __future__ import annotations": Taichi reads the kernel annotations at run time)

import argparse
import collections
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.speed.pipeline import DEFAULT_DATA, load_images
import tikernels
from tikernels import _runtime


def launch_overhead(n=3000):
    ti = _runtime.ti_module()
    tikernels.init()

    @ti.kernel
    def k(a: ti.types.ndarray(dtype=ti.u8, ndim=2), b: ti.types.ndarray(dtype=ti.u64, ndim=2), c0: ti.i64,
          c1: ti.i64) -> ti.i32:
        b[0, 0] = ti.cast(a[0, 0], ti.u64) + ti.cast(c0 + c1, ti.u64)
        return 3

    a = np.zeros((480, 640), np.uint8)
    b = np.zeros((480, 10), np.uint64)
    out = {}
    for name, f in (("taichi kernel(*args)", lambda: k(a, b, 1, 2)),
                    ("tikernels launch (fast path)", lambda: _runtime.launch(k, a, b, 1, 2))):
        for _ in range(50):
            f()
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        out[name] = statistics.median(ts) * 1e6
    return out


def detect_breakdown(imgs, repeats):
    import textloc

    loc = textloc.TextLocalizer().warmup()
    t_launch = collections.defaultdict(float)
    t_call = collections.defaultdict(float)
    current = [None]
    from tikernels._launch import _FastLaunch

    fast_call = _FastLaunch.__call__

    def timed_launch(self, args):
        t0 = time.perf_counter()
        try:
            return fast_call(self, args)
        finally:
            t_launch[current[0]] += time.perf_counter() - t0

    def wrap(name, f):
        def g(*a, **kw):
            current[0] = name
            t0 = time.perf_counter()
            try:
                return f(*a, **kw)
            finally:
                t_call[name] += time.perf_counter() - t0
        return g

    names = ("candidate_regions", "dwt_moments")
    for name in names:
        setattr(loc._ops, name, wrap(name, getattr(loc._ops, name)))
    _FastLaunch.__call__ = timed_launch
    try:
        for img in imgs:
            loc.detect(img)
        t_launch.clear()
        t_call.clear()
        t0 = time.perf_counter()
        for _ in range(repeats):
            for img in imgs:
                loc.detect(img)
        total = time.perf_counter() - t0
    finally:
        _FastLaunch.__call__ = fast_call
    n = repeats * len(imgs)
    rows = [(f"{name}: inside launches", t_launch[name] / n) for name in names]
    rows += [(f"{name}: host side", (t_call[name] - t_launch[name]) / n) for name in names]
    rows.append(("everything else", (total - sum(t_call.values())) / n))
    return total / n, n, rows


def task_breakdown(imgs, repeats):
    """Mean time per call of each offloaded task: ``{task: (in detect, back to back)}`` (ms)."""
    import contextlib
    import io

    import cv2

    import textloc
    from textloc.candidates import _group_image, _pack_gap, level_image

    ti = _runtime.ti_module()
    loc = textloc.TextLocalizer().warmup()
    cfg = loc.config
    gap = _pack_gap(cfg)
    inputs = []
    for img in imgs:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        cache = {1.0: (gray, 1.0, 1.0)}
        made = [level_image(gray, s, cache)[0] for s in cfg.scales]
        inputs.append([gray, _group_image(made[1:], gap)[0]])

    def table():
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            ti.profiler.print_kernel_profiler_info("count")
        res = {}
        for line in out.getvalue().splitlines():  # [ %  total  count | min avg max ] name
            if line.startswith("[") and "|" in line and "ms]" in line:
                name = line.rsplit("]", 1)[1].strip()
                res[name] = float(line.split("|")[1].split()[1])
        return res

    for img in imgs:
        loc.detect(img)
    ti.profiler.clear_kernel_profiler_info()
    for _ in range(repeats):
        for img in imgs:
            loc.detect(img)
    in_detect = table()
    ti.profiler.clear_kernel_profiler_info()
    for ims in inputs:
        for _ in range(3):
            tikernels.candidate_regions(ims, close_sizes=[cfg.first_close_size, cfg.close_size], smooth=cfg.smooth,
                                        smooth_size=cfg.smooth_size, se_size=cfg.se_size,
                                        threshold_mode=cfg.threshold_mode, threshold_factor=cfg.threshold_factor,
                                        packed=True)  # (as detect calls it)
    hot = table()
    return {k: (v, hot.get(k, float("nan"))) for k, v in in_detect.items() if v >= 0.005}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--max-side", type=int, default=640)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tasks", action="store_true", help="per-task times with Taichi's kernel profiler instead")
    args = ap.parse_args(argv)
    if args.tasks:
        ti = _runtime.ti_module()
        ti_init = ti.init
        ti.init = lambda **kw: ti_init(**kw, kernel_profiler=True)  # (before tikernels starts the runtime)
        imgs, source = load_images(args.data, args.max_side)
        print(f"mean ms per call of each offloaded task ({len(imgs)} images from {source}); the kernel profiler's "
              f"own cost is included")
        print(f"{'task':42s} {'in detect()':>12s} {'back to back':>13s}")
        for name, (a, b) in task_breakdown(imgs, args.repeats).items():
            print(f"{name:42s} {a:12.3f} {b:13.3f}")
        return 0
    for name, us in launch_overhead().items():
        print(f"launch overhead, {name:30s} {us:7.1f} us (median of 3000)")
    imgs, source = load_images(args.data, args.max_side)
    mean, n, rows = detect_breakdown(imgs, args.repeats)
    print(f"detect(): {mean * 1e3:.3f} ms per image, mean of {n} calls ({len(imgs)} images from {source})")
    for name, t in rows:
        print(f"  {name:34s} {t * 1e3:7.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
