"""Soak test: many frames through one TextLocalizer while the resident memory is sampled.

A robot runs the localizer for days: memory must not grow with the number of
frames, nor with the number of distinct frame sizes seen.  This script runs
``--frames`` frames (default 10,000) through one :class:`textloc.TextLocalizer`:

* synthetic scenes (text on textured walls, noise, blank frames) and real
  photographs from the training splits in ``../shared/data`` (MSRA-TD500
  train, AU-MSTR latin train; never a test split), decoded once up front;
* every frame has a random size: a random crop (64 px .. the whole image) of
  a pool image, grey or BGR, so the kernels see thousands of distinct shapes
  (per-shape caches that never evict would show up here);
* the largest pool images are run first, during warm-up, so that scratch
  buffers that grow to the largest shape do so before the measurement.

``VmRSS`` is read from ``/proc/self/status`` every ``--every`` frames.  The
result line reports RSS at the end of warm-up, the maximum and final RSS
after it and the growth (max after warm-up - RSS at the end of warm-up);
the run fails (exit status 1) when the growth is >= ``--limit-mb`` (5 MB).

Run (low priority; the machine is shared)::

    nice -n 10 .venv/bin/python -m bench.speed.soak            # 10,000 frames
    .venv/bin/python -m bench.speed.soak --frames 500 --warmup 100   # quick check
"""

from __future__ import annotations

import argparse
import gc
import glob
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench import _repo

DATA = Path(os.environ.get("TEXTLOC_DATA", _repo.DATA))
SPLITS = ("msra-td500/train/images", "au-mstr-latin/train/images")


def rss_kb() -> int:
    """Resident set size of this process in kB (``VmRSS`` of ``/proc/self/status``)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("VmRSS not found in /proc/self/status")


def real_pool(n: int, rng) -> list:
    files = []
    for s in SPLITS:
        files += sorted(glob.glob(str(DATA / s / "*")))
    if not files:
        return []
    pick = rng.choice(len(files), size=min(n, len(files)), replace=False)
    pool = []
    for i in sorted(pick.tolist()):
        img = cv2.imread(files[i], cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        if img is None:
            continue
        side = int(rng.choice([480, 640, 800, 1024]))  # camera-like sizes; native MSRA is ~1900 px
        s = side / max(img.shape[:2])
        if s < 1:
            img = cv2.resize(img, (max(1, round(img.shape[1] * s)), max(1, round(img.shape[0] * s))),
                             interpolation=cv2.INTER_AREA)
        pool.append(img)
    return pool


def synthetic_pool(n: int, rng) -> list:
    synth = _repo.import_from_tests("_synth")
    blank, grille, noise, stripes, text_scene = synth.blank, synth.grille, synth.noise, synth.stripes, synth.text_scene
    pool = []
    for k in range(n):
        h, w = int(rng.integers(120, 721)), int(rng.integers(160, 961))
        kind = k % 6
        if kind <= 2:
            img = text_scene(1000 + k, dark_text=bool(k % 2), h=max(h, 200), w=max(w, 320))[0]
        elif kind == 3:
            img = noise(k, h, w)
        elif kind == 4:
            img = stripes(int(rng.integers(3, 12)), vertical=bool(k % 2), h=h, w=w)
        else:
            img = grille(max(h, 360), max(w, 540)) if k % 2 else blank(h, w, int(rng.integers(0, 256)))
        pool.append(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if rng.random() < 0.3 else img)
    return pool


def frame(pool, rng):
    img = pool[int(rng.integers(len(pool)))]
    H, W = img.shape[:2]
    h = int(rng.integers(min(64, H), H + 1))
    w = int(rng.integers(min(64, W), W + 1))
    y, x = int(rng.integers(0, H - h + 1)), int(rng.integers(0, W - w + 1))
    return img[y : y + h, x : x + w]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--warmup", type=int, default=1_000, help="frames before the reference RSS sample")
    ap.add_argument("--every", type=int, default=100, help="sample RSS every N frames")
    ap.add_argument("--real", type=int, default=60, help="real training images in the pool")
    ap.add_argument("--synthetic", type=int, default=60, help="synthetic images in the pool")
    ap.add_argument("--limit-mb", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from textloc import ModelError, TextLocalizer

    rng = np.random.default_rng(args.seed)
    real = real_pool(args.real, rng)
    syn = synthetic_pool(args.synthetic, rng)
    pools = [p for p in (real, syn) if p]
    print(f"pool: {len(real)} real training images (from {DATA}), {len(syn)} synthetic", flush=True)
    try:
        loc = TextLocalizer()
    except ModelError as exc:  # the default config and the shipped model disagree (a work-in-progress tree)
        import dataclasses

        from textloc import Config
        from textloc.model import load_default_model

        model = load_default_model()
        print(f"note: {exc}; using Config(features={model.feature_set!r}) with the shipped model", flush=True)
        loc = TextLocalizer(dataclasses.replace(Config(), features=model.feature_set), model=model)
    loc.warmup()
    # the largest frames first, so buffers sized to the largest shape are made during warm-up
    biggest = sorted(real + syn, key=lambda im: -im.shape[0] * im.shape[1])
    t0 = time.perf_counter()
    samples = []  # (frames done, rss kB)
    n_regions = 0
    # allocated up front: a growing set of 10,000 shape tuples alone would add ~1 MB to the measurement
    shapes = np.full((args.frames, 3), -1, np.int32)  # written now: calloc pages would be counted later
    for i in range(args.frames):
        if i < len(biggest) and i < args.warmup:
            img = biggest[i]
        else:
            img = frame(pools[i % len(pools)], rng)
        shapes[i, : img.ndim] = img.shape
        n_regions += len(loc.detect(img))
        if (i + 1) % args.every == 0 or i + 1 == args.warmup:
            gc.collect()
            samples.append((i + 1, rss_kb()))
            if (i + 1) % (10 * args.every) == 0:
                print(f"  {i + 1:6d} frames  RSS {samples[-1][1] / 1024:7.1f} MB  "
                      f"{time.perf_counter() - t0:6.1f} s", flush=True)
    total = time.perf_counter() - t0
    ref = [r for n, r in samples if n == args.warmup]
    after = [(n, r) for n, r in samples if n > args.warmup]
    if not ref or not after:
        print("not enough frames after warm-up to measure growth")
        return 2
    base = ref[0]
    peak = max(r for _, r in after)
    final = after[-1][1]
    growth = (peak - base) / 1024
    ns = np.array([n for n, _ in after], float)
    rs = np.array([r for _, r in after], float)
    slope = np.polyfit(ns, rs, 1)[0] * 1000 / 1024 if len(after) > 1 else 0.0
    ok = growth < args.limit_mb
    print(f"soak: {args.frames} frames ({len(np.unique(shapes, axis=0))} distinct shapes, {n_regions} regions) in {total:.0f} s "
          f"({args.frames / total:.1f} frames/s), RSS after {args.warmup} warm-up frames {base / 1024:.1f} MB, "
          f"max after {peak / 1024:.1f} MB, final {final / 1024:.1f} MB: growth {growth:+.2f} MB "
          f"(limit {args.limit_mb:g} MB), trend {slope:+.3f} MB / 1000 frames -> {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
