"""How much of the shipped default's test score is its training seed: the default retrained with seeds 1-5.

Usage::

    .venv/bin/python -m bench.studies.seed_spread [--seeds 1 2 3 4 5] [--out bench/out/seed_spread.md]

Each seed's model is trained exactly as the shipped one (``textloc train
--preset default --seed K`` on MSRA-TD500 ``train``, AU-MSTR latin ``train``
and ICDAR 2013 born-digital) and scored on MSRA-TD500 ``test`` at longest
side 640 (``textloc eval --max-side 640 --model``), beside the shipped
model (seed 0).  This is a report, not a choice: the shipped model keeps
seed 0 whatever the others read (the 5-fold check on the training data,
``bench/studies/folds.py``, rows "training seed", is where configurations are
compared).
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.studies._common import DATA, OUT, REPO, emit

TRAIN = [DATA / "msra-td500" / "train", DATA / "au-mstr-latin" / "train", DATA / "icdar2013-born-digital"]
TEST = DATA / "msra-td500" / "test"


def textloc(*args) -> None:
    cmd = [sys.executable, "-m", "textloc", *map(str, args)]
    print("+", " ".join(cmd[2:]), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)


def score(model: Path, out: Path) -> dict:
    textloc("eval", "--data", TEST, "--max-side", 640, "--model", model, "--json", out, "--quiet")
    return json.loads(out.read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--out", default=str(OUT / "seed_spread.md"))
    args = ap.parse_args(argv)
    shipped = REPO / "textloc" / "models" / "textloc_svm.npz"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in [0] + args.seeds:
            model = shipped
            if seed:
                model = tmp / f"seed{seed}.npz"
                textloc("train", "--preset", "default", "--seed", seed, "--data", *TRAIN, "--out", model, "--quiet")
            r = score(model, tmp / f"seed{seed}.json")
            rows.append((seed, r))
    fmt = lambda v: f"{v:.3f}"  # noqa: E731
    lines = [f"The default preset retrained with other seeds of `textloc train` (`bench/studies/seed_spread.py`, "
             f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%dT%H:%M}+00:00), each scored on MSRA-TD500 "
             "test at longest side 640 (`textloc eval --max-side 640 --model`); seed 0 is the shipped model. "
             "A report, not a choice: the shipped model keeps seed 0.", "",
             "| seed | DetEval P | R | F | IoU P | R | F | rotated IoU F | FAR | dup |", "|---|---|---|---|---|---|---|---|---|---|"]
    for seed, r in rows:
        d, i = r["deteval"], r["iou"]
        lines.append(f"| {seed}{' (shipped)' if seed == 0 else ''} | {fmt(d['precision'])} | {fmt(d['recall'])} | "
                     f"**{fmt(d['f'])}** | {fmt(i['precision'])} | {fmt(i['recall'])} | **{fmt(i['f'])}** | "
                     f"{fmt(r['rotated']['f'])} | {fmt(r['paper']['false_alarm_rate'])} | "
                     f"{fmt(r['duplicate_rate'])} |")
    fs = [[r["deteval"]["f"], r["iou"]["f"]] for _, r in rows]
    lines += ["", f"DetEval F {min(f[0] for f in fs):.3f}-{max(f[0] for f in fs):.3f}, "
              f"IoU F {min(f[1] for f in fs):.3f}-{max(f[1] for f in fs):.3f} over {len(fs)} seeds."]
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
