"""Start-up as users see it, in fresh processes: import, first result, and the CLI's wall time.

Usage (from the repository root)::

    python -m bench.speed.startup [--runs 5] [--image examples/doorplate.png] [--json OUT.json]

Three measures, each ``--runs`` times in a new process, with a **warm** kernel cache (a folder
filled by one run before) and with an **empty** one (``TEXTLOC_CACHE_DIR`` pointing to a new
folder every run):

* ``import``: ``python -c "import textloc"``, from before the import to after it;
* ``first result``: ``import textloc``, ``TextLocalizer()``, ``detect(image)`` returned (the image
  read before the clock starts);
* ``textloc detect``: the wall time of ``python -m textloc detect IMAGE --json /dev/null``, as a
  shell loop over images pays it.

Each row gives the median, min and max over the runs and the peak RSS (``ru_maxrss`` of the
process, from ``os.wait4``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench._repo import REPO
from bench.speed._harness import machine_info

IMPORT = "import time; t0 = time.perf_counter(); import textloc; print(time.perf_counter() - t0)"
FIRST = ("import sys, time, cv2; img = cv2.imread(sys.argv[1]); t0 = time.perf_counter(); import textloc; "
         "r = textloc.TextLocalizer().detect(img); print(time.perf_counter() - t0, len(r))")


def _run(cmd, env):
    """``(seconds printed or wall seconds, peak RSS MiB)`` of one fresh process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=REPO)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    out, err = p.stdout.read().decode(), p.stderr.read().decode()
    p.stdout.close()
    p.stderr.close()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise RuntimeError(f"{cmd} failed ({p.returncode}): {err.strip()[-400:]}")
    printed = out.split()
    return (float(printed[0]) if printed and cmd[1] == "-c" else wall), usage.ru_maxrss / 1024.0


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
                secs, rss = [], []
                for k in range(runs):
                    c = warm if cache == "warm" else os.path.join(tmp, f"empty-{name[:5]}-{k}")
                    s, m = _run(cmd, dict(env, TEXTLOC_CACHE_DIR=c))
                    secs.append(s)
                    rss.append(m)
                rows.append({"measure": name, "cache": cache, "runs": runs, "median_s": statistics.median(secs),
                             "min_s": min(secs), "max_s": max(secs), "peak_rss_mib": max(rss), "seconds": secs})
                print(f"{name:<52} {cache:<5} median {statistics.median(secs):6.2f} s  ({min(secs):.2f}-"
                      f"{max(secs):.2f})  peak RSS {max(rss):5.0f} MiB", flush=True)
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
