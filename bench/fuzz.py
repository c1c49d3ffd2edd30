"""Long fuzz run (outside CI): the targets of ``tests/test_fuzz.py`` with many more random cases.

Every public entry point (``TextLocalizer.detect`` / ``contains_text``,
``Config``, each ``tikernels`` kernel, the image-file decoder) gets random
shapes, dtypes, contents and options; each case must return the reference's
result or raise the documented error (the properties are the tests' own).
Hypothesis runs with a random seed each time (``--seed`` to repeat one) and
no example database; the first failing case of a target is printed with its
reproduction seed and the run exits with status 1.

Run::

    nice -n 10 .venv/bin/python -m bench.fuzz                 # >= 10,000 cases
    .venv/bin/python -m bench.fuzz --cases 500 --only image_bytes
"""

from __future__ import annotations

import argparse
import random
import sys
import time
import traceback

from bench._repo import import_from_tests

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
    args = ap.parse_args(argv)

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
