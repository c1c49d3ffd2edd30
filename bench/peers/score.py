"""Score the peer detectors' JSON Lines outputs against the ground truth.

Run with the PROJECT environment (it imports textloc), not the peer venv::

    .venv/bin/python bench/peers/score.py                 # every bench/out/peers/*.jsonl
    .venv/bin/python bench/peers/score.py bench/out/peers/ppocr_640.jsonl

Both protocols of :mod:`textloc.evaluate` on the axis-aligned boxes:
ICDAR 2013 DetEval (``split_rule='union'`` by default) and one-to-one
IoU >= 0.5 matching; don't-care (``difficult``) lines ignored. The median
ms/image is the detector time recorded by run_peers.py (decoding excluded).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from textloc import datasets, evaluate as ev  # noqa: E402

DEFAULT_DATA = REPO.parent / "shared" / "data" / "msra-td500" / "test"
DEFAULT_OUT = REPO / "bench" / "out" / "peers"
PEER_ORDER = {"mser": 0, "swt": 1, "ppocr": 2}
PEER_LABEL = {"mser": "MSER+grouping", "swt": "SWT", "ppocr": "PP-OCRv5 det"}
# Measured before on this machine, MSRA-TD500 test, longest side 640, axis-aligned boxes.
REFERENCE_640 = {"mser": (0.18, 0.17, 26.0), "swt": (0.09, 0.07, 126.0), "ppocr": (0.81, 0.78, 83.0)}


def _peer_side(path: Path) -> tuple[str, str]:
    stem = path.stem
    peer, _, side = stem.partition("_")
    return peer, side or "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="*", type=Path,
                    help="JSONL files (default: every *.jsonl in bench/out/peers)")
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA,
                    help="dataset dir with images/ and gt/ (default: %(default)s)")
    ap.add_argument("--split-rule", choices=("union", "sum"), default="union",
                    help="DetEval split rule (default union; 'sum' = the official script)")
    ap.add_argument("--partial", action="store_true",
                    help="score only the images present in each file (for --limit runs)")
    ap.add_argument("--json", type=Path, default=None,
                    help="also write the totals as JSON to this file")
    a = ap.parse_args(argv)

    files = a.files or sorted(DEFAULT_OUT.glob("*.jsonl"))
    if not files:
        raise SystemExit(f"no JSONL files given and none in {DEFAULT_OUT}")
    files = sorted(files, key=lambda p: (PEER_ORDER.get(_peer_side(p)[0], 9), _peer_side(p)[1], p.name))
    samples = datasets.read_dataset(a.data)
    cfg = ev.EvalConfig(split_rule=a.split_rule)

    rows, out = [], {}
    for path in files:
        peer, side = _peer_side(path)
        dets = ev.load_detections_jsonl(path)
        r = ev.evaluate(samples, dets, config=cfg, missing="skip" if a.partial else "error")
        rows.append((peer, side, r))
        out[path.name] = {"peer": peer, "side": side, "file": str(path), **r.to_dict()}

    head = (f"{'peer':<14} {'side':<7} {'imgs':>4} {'dets':>5} | {'DetEval P':>9} {'R':>5} {'F':>5} | "
            f"{'IoU P':>5} {'R':>5} {'F':>5} | {'median ms':>9}")
    print(f"MSRA-TD500 test ({a.data}), axis-aligned boxes, DetEval split_rule={a.split_rule}, IoU>=0.5")
    print(head)
    print("-" * len(head))
    for peer, side, r in rows:
        ms = f"{r.ms_median:9.1f}" if r.ms_median is not None else f"{'-':>9}"
        print(f"{PEER_LABEL.get(peer, peer):<14} {side:<7} {r.n_images:>4} {r.n_det:>5} | "
              f"{r.deteval.precision:9.3f} {r.deteval.recall:5.3f} {r.deteval.f:5.3f} | "
              f"{r.iou.precision:5.3f} {r.iou.recall:5.3f} {r.iou.f:5.3f} | {ms}")

    ref_rows = [(p, r) for p, s, r in rows if s == "640" and p in REFERENCE_640]
    if ref_rows and a.split_rule == "union":
        print("\nvs reference (measured before, longest side 640): F DetEval / F IoU / median ms")
        for peer, r in ref_rows:
            d, i, m = REFERENCE_640[peer]
            ms = f"{r.ms_median:6.1f}" if r.ms_median is not None else "     -"
            print(f"{PEER_LABEL[peer]:<14} ours {r.deteval.f:.3f} / {r.iou.f:.3f} / {ms}   "
                  f"reference {d:.2f} / {i:.2f} / {m:6.1f}")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
