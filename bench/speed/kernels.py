"""Kernel benchmark: every tikernels kernel against its OpenCV / NumPy / PyWavelets reference.

Usage::

    python -m bench.speed.kernels [--sizes 640x480,1920x1080] [--runs 30] [--json OUT.json]
                                  [--only GROUP] [--image PATH]

For each input size, each case first checks that the Taichi kernel and its
reference (``tikernels.reference``) agree, then times both alternately,
``--runs`` times after warm-up, and prints median, inter-quartile range, the
ratio ours / reference and the first-call (JIT or offline-cache) time.  Losses
are printed like wins.  The cases live in ``bench/speed/_cases_*.py``; each module
has ``cases(gray, size_name) -> list[Case]``.

The input is a real photograph when ``../shared/data`` is present (the first
MSRA-TD500 training image), else the bundled example, resized to each size.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import cv2
import numpy as np

from bench._repo import DATA, REPO
from bench.speed._harness import machine_info, print_table, run_case, write_json

HERE = Path(__file__).resolve().parent

GROUPS = sorted(p.stem[len("_cases_"):] for p in HERE.glob("_cases_*.py"))


def default_image() -> Path:
    shared = DATA / "msra-td500" / "train" / "images"
    if shared.is_dir():
        imgs = sorted(shared.iterdir())
        if imgs:
            return imgs[0]
    return REPO / "examples" / "doorplate.png"


def load_gray(path: Path, width: int, height: int) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"cannot read image {path}")
    return np.ascontiguousarray(cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="640x480,1920x1080", help="comma-separated WxH list")
    ap.add_argument("--runs", type=int, default=30, help="timed runs per case (at least 20)")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--only", choices=GROUPS, action="append", help="run only these case groups")
    ap.add_argument("--image", type=Path, help="input photograph (default: see module docstring)")
    args = ap.parse_args(argv)
    if args.runs < 20:
        ap.error(f"--runs must be at least 20, got {args.runs}")
    image = args.image or default_image()
    print(f"input: {image}", file=sys.stderr)
    rows = []
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.lower().split("x"))
        gray = load_gray(image, w, h)
        for group in args.only or GROUPS:
            mod = importlib.import_module(f"bench.speed._cases_{group}")
            for case in mod.cases(gray, f"{w}x{h}"):
                rows.append(run_case(case, runs=args.runs, warmup=args.warmup))
    info = machine_info()
    print(f"# {info['date']}  {info.get('cpu')}  x{info['cpu_count']}  python {info['python']}  "
          f"taichi {info.get('taichi')} ({info.get('taichi_threads')} threads)  cv2 {info['cv2']}  "
          f"pywt {info['pywt']}  numpy {info['numpy']}  load {info.get('loadavg')}")
    print(f"# input {image}; {args.runs} timed runs after {args.warmup} warm-up; ratio = ours / reference (<1 is a win)")
    print_table(rows)
    if args.json:
        write_json(args.json, rows, {"input": str(image), "runs": args.runs})
    return 0 if all(r.equal for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
