"""Pipeline benchmark: ``TextLocalizer.detect`` with Taichi kernels vs the same pipeline in OpenCV + NumPy.

Usage::

    python -m bench.speed.pipeline [--data DIR] [--max-side 640] [--passes 5] [--repeats 3] [--json OUT.json]

The reference is the identical driver (same region rules, NMS and SVM) with
the three kernel calls done by ``tikernels.reference`` (OpenCV morphology and
connected components, NumPy Haar sub-bands and moments): ``backend="reference"``.
Images (default: the 200 MSRA-TD500 test images) are decoded and resized to
the longest side first (excluded from the timing), and both backends must
return the same regions on every image.  Then two protocols:

* **stream** (the headline: what a camera or a folder gives): each call a
  different image, the whole set in one pass, ``--passes`` passes per backend
  with the backends alternating pass by pass (taichi, reference, reference,
  taichi, ...); the median, quartiles and p95 are over every call, the spread
  is the range of the passes' medians;
* **repeat**: each image ``--repeats`` times in a row per backend
  (alternating), an image's time being its median: hot caches, a flattering
  number kept beside the stream one for comparison with earlier reports.

Start-up is measured in fresh processes by ``bench/speed/startup.py``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench._repo import DATA, import_from_tests
from bench.speed._harness import _pinned, machine_info

DEFAULT_DATA = DATA / "msra-td500" / "test"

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
    ap.add_argument("--passes", type=int, default=5, help="stream passes over the images per backend")
    ap.add_argument("--repeats", type=int, default=3, help="detect() calls in a row per image and backend (repeat "
                    "protocol; 0 = skip it)")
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
    # stream: each call a new image; passes alternate the backends (ABBA...)
    stream = {"taichi": [], "reference": []}
    pass_medians = {"taichi": [], "reference": []}
    cpu = {"taichi": 0.0, "reference": 0.0}  # process CPU seconds over the passes
    n_regions = []
    for p in range(args.passes):
        for name in (("taichi", "reference") if p % 2 == 0 else ("reference", "taichi")):
            loc = ours if name == "taichi" else ref
            times = []
            c = time.process_time()
            for img in imgs:
                t = time.perf_counter()
                n = len(loc.detect(img))
                times.append((time.perf_counter() - t) * 1e3)
                if name == "taichi" and p == 0:
                    n_regions.append(n)
            cpu[name] += time.process_time() - c
            stream[name] += times
            pass_medians[name].append(statistics.median(times))
    t_ours, t_ref = [], []  # repeat protocol: an image's median of --repeats calls in a row
    for img in imgs if args.repeats else []:
        to, tr = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            ours.detect(img)
            to.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            ref.detect(img)
            tr.append((time.perf_counter() - t) * 1e3)
        t_ours.append(statistics.median(to))
        t_ref.append(statistics.median(tr))

    info = machine_info()
    def stats(t):
        return {"median": statistics.median(t), "p25": q(t, 25), "p75": q(t, 75), "p95": q(t, 95)} if t else None

    st, sr = stream["taichi"], stream["reference"]
    res = {
        "source": source,
        "images": len(imgs),
        "max_side": args.max_side,
        "passes": args.passes,
        "repeats": args.repeats,
        "region_mismatches": mismatches,
        # the stream protocol (the headline)
        "taichi_ms": stats(st),
        "reference_ms": stats(sr),
        "ratio_median": statistics.median(st) / statistics.median(sr),
        "pass_medians_ms": pass_medians,
        "cpu_ms_per_call": {k: v * 1e3 / max(1, len(stream[k])) for k, v in cpu.items()},
        # the repeat protocol
        "repeat": {"taichi_ms": stats(t_ours), "reference_ms": stats(t_ref),
                   "ratio_median": statistics.median(t_ours) / statistics.median(t_ref) if t_ours else None},
        "regions_per_image": statistics.mean(n_regions),
        "machine": info,
    }
    print(f"# {info['date']}  {info.get('cpu')} x{info['cpu_count']}  taichi {info.get('taichi')} "
          f"({info.get('taichi_threads')} threads{_pinned(info)})  cv2 {info['cv2']}  pywt {info['pywt']}  load {info.get('loadavg')}")
    print(f"# {len(imgs)} images from {source}, longest side {args.max_side}, decoding and resizing excluded")
    print(f"regions differing between backends: {mismatches} of {len(imgs)} images")
    print(f"stream protocol (each call a new image; {args.passes} passes per backend, alternating; "
          f"{len(st)} calls each):")
    print(f"{'backend':<30} {'median ms':>10} {'p25':>8} {'p75':>8} {'p95':>8} {'cpu ms/call':>12}  pass medians")
    for name, key, t in (("taichi (textloc)", "taichi", st), ("reference (OpenCV+NumPy)", "reference", sr)):
        pm = pass_medians[key]
        print(f"{name:<30} {statistics.median(t):10.3f} {q(t, 25):8.3f} {q(t, 75):8.3f} {q(t, 95):8.3f} "
              f"{res['cpu_ms_per_call'][key]:12.3f}  {min(pm):.3f}-{max(pm):.3f}")
    print(f"ratio taichi / reference (median): {res['ratio_median']:.3f}  "
          f"(speed-up {1 / res['ratio_median']:.2f}x); {res['regions_per_image']:.2f} regions per image")
    if t_ours:
        print(f"repeat protocol (each image {args.repeats} times in a row, an image's median): taichi "
              f"{statistics.median(t_ours):.3f} ms, reference {statistics.median(t_ref):.3f} ms, ratio "
              f"{res['repeat']['ratio_median']:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2, default=float)
    return 0 if mismatches == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
