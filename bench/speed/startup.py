"""Start-up as users see it, in fresh processes: import, first result, and the CLI's wall time.

Usage (from the repository root)::

    python -m bench.speed.startup [--runs 5] [--image examples/doorplate.png] [--json OUT.json]

Three measures, each ``--runs`` times in a new process, with a **warm** kernel cache (a folder
filled by one run before) and with an **empty** one (``TEXTLOC_CACHE_DIR`` pointing to a new
folder every run):

* ``import``: ``python -c "import textloc"``, from before the import to after it;
* ``first result``: ``import textloc``, ``cv2.imread(image)``, ``TextLocalizer()``, ``detect(image)``
  returned;
* ``textloc detect``: the wall time of ``python -m textloc detect IMAGE --json /dev/null``, as a
  shell loop over images pays it.

and, with the warm cache, the **first calls** of one process (:data:`FIRSTS`): the first
``detect()`` after ``TextLocalizer()``, then at a new image size, then of a new preset, both while
the kernels load and once ``warmup()`` has returned (each a different image).

Each row gives the median, min and max over the runs, the median wall time of the whole process
(start to exit) and the peak RSS of the measured process
(``ru_maxrss`` of its children, reported by a small wrapper process that starts it: a child forked
from this script would count the pages of this script's own process).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench._repo import REPO
from bench.speed._harness import machine_info

IMPORT = "import time; t0 = time.perf_counter(); import textloc; print(time.perf_counter() - t0)"
FIRST = ("import sys, time; t0 = time.perf_counter(); import textloc, cv2; img = cv2.imread(sys.argv[1]); "
         "r = textloc.TextLocalizer().detect(img); print(time.perf_counter() - t0, len(r))")
# ms of the first detect() after construction, at a new size, of a new preset: while loading, then loaded
FIRSTS = ("import json, sys, time, cv2, textloc; img = cv2.imread(sys.argv[1]); out = {}\n"
          "def ms(key, loc, im):\n"
          "    t = time.perf_counter(); loc.detect(im); out[key] = 1e3 * (time.perf_counter() - t)\n"
          "loc = textloc.TextLocalizer(); ms('first detect()', loc, img)\n"
          "ms('new size (2x)', loc, cv2.resize(img, None, fx=2, fy=2))\n"
          "ms('new preset (fast)', textloc.TextLocalizer(preset='fast'), cv2.flip(img, 1))\n"
          "loc.warmup(); fast = textloc.TextLocalizer(preset='fast').warmup()\n"
          "ms('loaded: new size (3x)', loc, cv2.resize(img, None, fx=3, fy=3))\n"
          "ms('loaded: new size (0.7x)', fast, cv2.resize(img, None, fx=0.7, fy=0.7))\n"
          "ms('loaded: new preset (paper)', textloc.TextLocalizer(preset='paper').warmup(), cv2.flip(img, 0))\n"
          "print(json.dumps(out))")
# runs argv[1:], prints its wall seconds, its peak RSS (KiB) and then its own stdout
WRAP = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); w = time.perf_counter() - t; "
        "print(w, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); print(p.stdout); "
        "sys.stderr.write(p.stderr); sys.exit(p.returncode)")


def _run(cmd, env):
    """``(seconds printed or wall seconds, peak RSS MiB)`` of one fresh process."""
    p = subprocess.run([sys.executable, "-c", WRAP, *cmd], capture_output=True, text=True, env=env, cwd=REPO)
    if p.returncode != 0:
        raise RuntimeError(f"{cmd} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    wall, rss, *printed = p.stdout.split()
    return (float(printed[0]) if printed and cmd[1] == "-c" else float(wall)), float(wall), int(rss) / 1024.0


def measure(runs: int, image: Path) -> list:
    py = sys.executable
    kinds = (("import textloc", [py, "-c", IMPORT]),
             ("first result (import, TextLocalizer(), detect())", [py, "-c", FIRST, str(image)]),
             ("textloc detect ONE.png (wall)", [py, "-m", "textloc", "detect", str(image), "--json", os.devnull]))
    rows = []
    with tempfile.TemporaryDirectory(prefix="textloc-startup-") as tmp:
        warm = os.path.join(tmp, "warm")
        env = dict(os.environ, TEXTLOC_CACHE_DIR=warm, PYTHONPATH=str(REPO))
        _run(kinds[2][1], env)  # fill the warm cache
        for cache in ("warm", "empty"):
            for name, cmd in kinds:
                secs, walls, rss = [], [], []
                for k in range(runs):
                    c = warm if cache == "warm" else os.path.join(tmp, f"empty-{name[:5]}-{k}")
                    s, w, m = _run(cmd, dict(env, TEXTLOC_CACHE_DIR=c))
                    secs.append(s)
                    walls.append(w)
                    rss.append(m)
                rows.append({"measure": name, "cache": cache, "runs": runs, "median_s": statistics.median(secs),
                             "min_s": min(secs), "max_s": max(secs), "process_wall_median_s": statistics.median(walls),
                             "peak_rss_mib": max(rss), "seconds": secs})
                print(f"{name:<52} {cache:<5} median {statistics.median(secs):6.2f} s  ({min(secs):.2f}-"
                      f"{max(secs):.2f})  process wall {statistics.median(walls):5.2f} s  peak RSS {max(rss):5.0f} MiB",
                      flush=True)
        firsts = []
        for _ in range(runs):
            p = subprocess.run([py, "-c", FIRSTS, str(image)], capture_output=True, text=True, env=env, cwd=REPO)
            if p.returncode != 0:
                raise RuntimeError(f"first calls failed ({p.returncode}): {p.stderr.strip()[-400:]}")
            firsts.append(json.loads(p.stdout.strip().splitlines()[-1]))
        print(f"first calls in one process (warm cache, {runs} processes; ms: median (min-max)):")
        for key in firsts[0]:
            v = [f[key] for f in firsts]
            rows.append({"measure": f"first call: {key}", "cache": "warm", "runs": runs,
                         "median_ms": statistics.median(v), "min_ms": min(v), "max_ms": max(v), "ms": v})
            print(f"  {key:<50} median {statistics.median(v):7.1f} ms  ({min(v):.1f}-{max(v):.1f})", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--image", type=Path, default=REPO / "examples" / "doorplate.png")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"# {info['date']}  {info.get('cpu')} x{info['cpu_count']}  python {info.get('python')}  "
          f"load {info.get('loadavg')}  image {args.image}")
    rows = measure(args.runs, args.image)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "image": str(args.image), "machine": info}, indent=1,
                                              default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
