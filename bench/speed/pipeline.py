"""Pipeline benchmark: ``TextLocalizer.detect`` with Taichi kernels vs the same pipeline in OpenCV + NumPy.

Usage::

    python -m bench.speed.pipeline [--data DIR] [--max-side 640] [--repeats 5] [--json OUT.json] [--startup-runs 5]

The reference is the identical driver (same region rules, NMS and SVM) with
the three kernel calls done by ``tikernels.reference`` (OpenCV morphology and
connected components, PyWavelets + NumPy moments): ``backend="reference"``.
Images (default: the 200 MSRA-TD500 test images) are decoded and resized to
the longest side first (excluded from the timing), both backends must return
the same regions on every image, then each image is detected ``--repeats``
times per backend, alternating; an image's time is its median, and the table
gives the median, quartiles and p95 over images and the ratio
Taichi / reference.

Start-up: a fresh process is timed from before ``import textloc`` to the
return of the first ``detect()`` on the bundled 640x480 example (model loaded, kernels compiled or loaded
from the offline cache), ``--startup-runs`` times; the first run may be a
cold cache, the rest are warm.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench._repo import DATA, REPO, import_from_tests
from bench.speed._harness import _pinned, machine_info

DEFAULT_DATA = DATA / "msra-td500" / "test"

STARTUP = r"""
import time, sys
t0 = time.perf_counter()
import textloc, numpy as np, cv2
img = cv2.imread(sys.argv[1])
t1 = time.perf_counter()
loc = textloc.TextLocalizer()
r = loc.detect(img)
t2 = time.perf_counter()
print(f"{t2 - t0:.4f} {t1 - t0:.4f} {len(r)}")
"""


def load_images(data: Path, max_side: int):
    if data.is_dir():
        paths = sorted(p for p in (data / "images").iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        imgs = []
        for p in paths:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
            s = max_side / max(img.shape[:2])
            if s < 1:
                img = cv2.resize(img, (round(img.shape[1] * s), round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            imgs.append(img)
        return imgs, str(data)
    text_scene = import_from_tests("_synth").text_scene
    return [cv2.cvtColor(text_scene(i, dark_text=bool(i % 2))[0], cv2.COLOR_GRAY2BGR) for i in range(40)], \
        "synthetic scenes (tests/_synth.py), ../shared/data absent"


def q(xs, p):
    return float(np.percentile(xs, p))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="dataset folder with images/ (default MSRA-TD500 test)")
    ap.add_argument("--max-side", type=int, default=640)
    ap.add_argument("--repeats", type=int, default=5, help="detect() calls per image and backend")
    ap.add_argument("--startup-runs", type=int, default=5)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)

    from textloc import TextLocalizer

    imgs, source = load_images(args.data, args.max_side)
    ours = TextLocalizer().warmup()
    ref = TextLocalizer(backend="reference").warmup()

    mismatches = 0
    for img in imgs:
        a = [(r.x, r.y, r.w, r.h) for r in ours.detect(img)]
        b = [(r.x, r.y, r.w, r.h) for r in ref.detect(img)]
        mismatches += a != b
    t_ours, t_ref, n_regions = [], [], []
    for img in imgs:
        to, tr = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            n = len(ours.detect(img))
            to.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            ref.detect(img)
            tr.append((time.perf_counter() - t) * 1e3)
        t_ours.append(statistics.median(to))
        t_ref.append(statistics.median(tr))
        n_regions.append(n)

    startup = []
    probe = REPO / "examples" / "doorplate.png"
    for _ in range(args.startup_runs):
        out = subprocess.run([sys.executable, "-c", STARTUP, str(probe)], capture_output=True, text=True, cwd=REPO,
                             check=True).stdout.split()
        startup.append({"first_detect_s": float(out[0]), "import_s": float(out[1])})

    info = machine_info()
    res = {
        "source": source,
        "images": len(imgs),
        "max_side": args.max_side,
        "repeats": args.repeats,
        "region_mismatches": mismatches,
        "taichi_ms": {"median": statistics.median(t_ours), "p25": q(t_ours, 25), "p75": q(t_ours, 75), "p95": q(t_ours, 95)},
        "reference_ms": {"median": statistics.median(t_ref), "p25": q(t_ref, 25), "p75": q(t_ref, 75), "p95": q(t_ref, 95)},
        "ratio_median": statistics.median(t_ours) / statistics.median(t_ref),
        "regions_per_image": statistics.mean(n_regions),
        "startup": startup,
        "machine": info,
    }
    print(f"# {info['date']}  {info.get('cpu')} x{info['cpu_count']}  taichi {info.get('taichi')} "
          f"({info.get('taichi_threads')} threads{_pinned(info)})  cv2 {info['cv2']}  pywt {info['pywt']}  load {info.get('loadavg')}")
    print(f"# {len(imgs)} images from {source}, longest side {args.max_side}, {args.repeats} runs per image, "
          f"decoding and resizing excluded")
    print(f"regions differing between backends: {mismatches} of {len(imgs)} images")
    print(f"{'backend':<28} {'median ms':>10} {'p25':>8} {'p75':>8} {'p95':>8}")
    for name, t in (("taichi (textloc)", t_ours), ("reference (OpenCV+NumPy+pywt)", t_ref)):
        print(f"{name:<28} {statistics.median(t):10.3f} {q(t, 25):8.3f} {q(t, 75):8.3f} {q(t, 95):8.3f}")
    print(f"ratio taichi / reference (median): {res['ratio_median']:.3f}  "
          f"(speed-up {1 / res['ratio_median']:.2f}x); {res['regions_per_image']:.2f} regions per image")
    if startup:
        print("start-up, import textloc -> first detect() returned (s): "
              + ", ".join(f"{s['first_detect_s']:.2f}" for s in startup)
              + f"  (import alone: {statistics.median(s['import_s'] for s in startup):.2f} s median)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2, default=float)
    return 0 if mismatches == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
