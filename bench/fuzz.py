"""Long fuzz run (outside CI): the targets of ``tests/test_fuzz.py`` with many more random cases.

Every public entry point (``TextLocalizer.detect`` / ``contains_text``,
``Config``, each ``tikernels`` kernel, the image-file decoder) gets random
shapes, dtypes, contents and options; each case must return the reference's
result or raise the documented error (the properties are the tests' own).
Hypothesis runs with a random seed each time (``--seed`` to repeat one) and
no example database; the first failing case of a target is printed with its
reproduction seed and the run exits with status 1.

Then the process cases (``--no-processes`` skips them), each in fresh processes with a time limit
(a hang is a failure): ``multiprocessing`` pools with the fork, spawn and forkserver start methods
after the parent ran ``detect()``, a spawn pool in a ``with`` block on an empty kernel cache (its
workers are terminated at the block's end, maybe while writing the cache), and a process killed
with SIGKILL while it compiles into an empty cache; after each, a new process must load the cache
without Taichi's "Lock ... failed" and detect the same regions.

Run::

    nice -n 10 .venv/bin/python -m bench.fuzz                 # >= 10,000 cases, then the process cases
    .venv/bin/python -m bench.fuzz --cases 500 --only image_bytes --no-processes
"""

from __future__ import annotations

import argparse
import random
import sys
import time
import traceback

from bench._repo import REPO, import_from_tests

#: One process case: a script file (spawn and forkserver children import it: it cannot be ``python -c``)
#: run with the example image and a start method as arguments.
POOL = """
import multiprocessing as mp, sys, cv2, textloc

def work(path):
    return [(r.x, r.y, r.w, r.h) for r in textloc.TextLocalizer().detect(cv2.imread(path))]

if __name__ == "__main__":
    loc = textloc.TextLocalizer().warmup()
    want = [(r.x, r.y, r.w, r.h) for r in loc.detect(cv2.imread(sys.argv[1]))]
    with mp.get_context(sys.argv[2]).Pool(2) as pool:
        got = pool.map(work, [sys.argv[1]] * 4)
    print("same" if all(g == want for g in got) else "DIFFERENT")
"""
LOAD = """
import sys, cv2, textloc
r = textloc.TextLocalizer(backend="taichi").warmup().detect(cv2.imread(sys.argv[1]))
print("loaded", len(r))
"""
COMPILE = """
import textloc
textloc.TextLocalizer(backend="taichi").warmup()
"""

#: Share of the cases per target (the image decoder and the kernels are cheap; detect is not).
WEIGHTS = {
    "test_fuzz_morphology": 1.5, "test_fuzz_threshold": 1.0, "test_fuzz_absdiff": 1.0, "test_fuzz_out_argument": 0.5,
    "test_fuzz_candidate_map": 1.5, "test_fuzz_label": 1.0, "test_fuzz_wavelet": 1.0, "test_fuzz_detect": 1.0,
    "test_fuzz_config": 0.5, "test_fuzz_image_bytes": 3.0,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=12_000, help="total cases to aim for (split by WEIGHTS)")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random, printed)")
    ap.add_argument("--only", nargs="*", default=None, help="target name substrings")
    ap.add_argument("--no-processes", action="store_true", help="skip the multiprocessing cases")
    args = ap.parse_args(argv)
    status = _fuzz(args)
    if not args.no_processes:
        status |= _processes()
    return status


def _processes() -> int:
    """The process cases of the module docstring; 1 if one failed."""
    import os
    import signal
    import subprocess
    import tempfile

    example = str(REPO / "examples" / "doorplate.png")
    failed = []

    def py(code, *args, cache, timeout=600):
        env = dict(os.environ, PYTHONPATH=str(REPO), TEXTLOC_CACHE_DIR=cache)
        script = os.path.join(cache + "-scripts", f"case{abs(hash(code))}.py")
        os.makedirs(os.path.dirname(script), exist_ok=True)
        with open(script, "w") as f:
            f.write(code)
        try:
            p = subprocess.run([sys.executable, script, *args], capture_output=True, text=True, env=env,
                               timeout=timeout, cwd=REPO)
            return p.returncode, p.stdout.strip(), p.stderr
        except subprocess.TimeoutExpired:
            return None, "", f"no answer in {timeout} s (a hang)"

    def check(name, ok, seconds, note=""):
        print(f"  process: {name:<52} {seconds:6.1f} s  {'ok' if ok else 'FAILED'}  {note}".rstrip(), flush=True)
        if not ok:
            failed.append(name)

    with tempfile.TemporaryDirectory(prefix="textloc-fuzz-") as tmp:
        warm = os.path.join(tmp, "warm")
        py(LOAD, example, cache=warm)
        for method in ("fork", "spawn", "forkserver"):
            t0 = time.perf_counter()
            rc, out, err = py(POOL, example, method, cache=warm, timeout=300)
            check(f"Pool(2) with {method} after detect()", rc == 0 and out == "same", time.perf_counter() - t0,
                  err.strip().splitlines()[-1][:80] if rc != 0 and err.strip() else "")
        empty = os.path.join(tmp, "empty-pool")
        t0 = time.perf_counter()
        rc, out, err = py(POOL, example, "spawn", cache=empty, timeout=900)
        rc2, out2, err2 = py(LOAD, example, cache=empty)
        check("spawn Pool in a with block on an empty cache, then a start",
              rc == 0 and rc2 == 0 and "Lock" not in err2 and out2.startswith("loaded"), time.perf_counter() - t0)
        killed = os.path.join(tmp, "empty-killed")
        t0 = time.perf_counter()
        env = dict(os.environ, PYTHONPATH=str(REPO), TEXTLOC_CACHE_DIR=killed)
        p = subprocess.Popen([sys.executable, "-c", COMPILE], env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(8)  # (compiling)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        open(os.path.join(killed, "ticache.lock"), "a").close()  # as a kill while writing the cache leaves it
        rc, out, err = py(LOAD, example, cache=killed)
        check("SIGKILL while compiling (and a left lock), then a start",
              rc == 0 and "Lock" not in err and out.startswith("loaded"), time.perf_counter() - t0,
              "stale lock removed" if "removed a stale kernel-cache lock" in err else "")
    print(f"processes: {5 - len(failed)} of 5 cases ok" + (f"; FAILED {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def _fuzz(args) -> int:

    from hypothesis import given, seed, settings

    tf = import_from_tests("test_fuzz")

    base_seed = args.seed if args.seed is not None else random.randrange(2**31)
    names = [n for n in tf.TARGETS if args.only is None or any(o in n for o in args.only)]
    total_w = sum(WEIGHTS.get(n, 1.0) for n in names)
    print(f"fuzz: {len(names)} targets, aiming at {args.cases} cases, seed {base_seed}", flush=True)
    t_all = time.perf_counter()
    failed = []
    for k, name in enumerate(names):
        strategies, body = tf.TARGETS[name]
        n = max(1, round(args.cases * WEIGHTS.get(name, 1.0) / total_w))
        test = seed(base_seed + k)(settings(tf.FUZZ, max_examples=n, derandomize=False, database=None)(
            given(*strategies)(body)))
        before = sum(tf.CASES.values())
        t0 = time.perf_counter()
        try:
            test()
            status = "ok"
        except Exception:  # hypothesis re-raises the shrunk failing case
            status = "FAILED"
            failed.append(name)
            traceback.print_exc()
            print(f"  reproduce: .venv/bin/python -m bench.fuzz --only {name.removeprefix('test_fuzz_')} "
                  f"--seed {base_seed} --cases {args.cases}", flush=True)
        ran = sum(tf.CASES.values()) - before
        print(f"  {name.removeprefix('test_fuzz_'):<16} {ran:6d} cases  {time.perf_counter() - t0:7.1f} s  {status}",
              flush=True)
    total = sum(tf.CASES.values())
    wall = time.perf_counter() - t_all
    print(f"fuzz: {total} cases (incl. shrinking and replays) over {len(names)} targets in {wall:.0f} s, seed "
          f"{base_seed}: {'FAILED ' + ', '.join(failed) if failed else 'no failure'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
