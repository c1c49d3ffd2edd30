"""The ``textloc`` command: ``detect``, ``train`` and ``eval``.

Stdout carries only results.  With ``--json -`` it carries exactly one JSON
object per image and nothing else: file descriptor 1 is pointed at stderr for
the whole run (Taichi and any library that prints go there), and the JSON is
written to the original stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import sys
import time
from pathlib import Path

__all__ = ["main", "expand_paths"]

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".gif")


def expand_paths(paths):
    """Files, folders (their images, recursively, sorted) and globs -> list of ``(shown, path)``.

    A pattern or path that matches nothing is kept, so that it is reported as
    an error in the output rather than silently dropped.
    """
    out = []
    for p in paths:
        if os.path.isdir(p):
            found = sorted(
                str(f) for f in Path(p).rglob("*") if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS
            )
            out.extend((f, f) for f in found)
        elif os.path.exists(p):
            out.append((p, p))
        elif glob.has_magic(p):
            found = sorted(glob.glob(p, recursive=True))
            out.extend((f, f) for f in found if os.path.isfile(f)) if found else out.append((p, p))
        else:
            out.append((p, p))
    return out


@contextlib.contextmanager
def _stdout_reserved():
    """Yield a text stream on the real stdout while fd 1 and ``sys.stdout`` go to stderr."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    real = os.fdopen(saved, "w", buffering=1, encoding="utf-8")
    old = sys.stdout
    sys.stdout = sys.stderr
    try:
        yield real
    finally:
        sys.stdout = old
        real.flush()
        os.dup2(real.fileno(), 1)
        real.close()


def _read_image(path):
    """Decode as stored (EXIF orientation ignored: coordinates refer to the stored pixel grid, as ground truth does)."""
    import cv2
    import numpy as np

    data = np.fromfile(path, np.uint8) if os.path.isfile(path) else None
    if data is None:
        raise OSError("no such file" if not os.path.exists(path) else "not a regular file")
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError("cannot decode image (unsupported or corrupt file)")
    if img.dtype != np.uint8:  # 16-bit PNG/TIFF: keep the top byte
        img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else cv2.convertScaleAbs(img)
    return img


def _draw(img, regions, path_out):
    import cv2
    import numpy as np

    vis = img if img.ndim == 3 and img.shape[2] == 3 else cv2.cvtColor(
        img, cv2.COLOR_GRAY2BGR if img.ndim == 2 else cv2.COLOR_BGRA2BGR
    )
    vis = vis.copy()
    t = max(1, round(max(vis.shape[:2]) / 640))
    for r in regions:
        cv2.rectangle(vis, (r.x, r.y), (r.x + r.w - 1, r.y + r.h - 1), (0, 0, 255), t)
        cv2.polylines(vis, [np.round(np.array(r.polygon)).astype(np.int32)], True, (0, 255, 0), t)
    if not cv2.imwrite(str(path_out), vis):
        raise OSError(f"cannot write {path_out}")


def _cmd_detect(args) -> int:
    from .config import Config
    from .localizer import TextLocalizer

    config = Config(max_side=args.max_side)
    loc = TextLocalizer(config, model=args.model)
    items = expand_paths(args.paths)
    if args.draw:
        os.makedirs(args.draw, exist_ok=True)
    status = 0
    json_file = None
    used_names = set()
    with contextlib.ExitStack() as stack:
        if args.json == "-":
            json_file = stack.enter_context(_stdout_reserved())
        elif args.json:
            json_file = stack.enter_context(open(args.json, "w", encoding="utf-8"))
        for shown, path in items:
            try:
                img = _read_image(path)
                t0 = time.perf_counter()
                regions = loc.detect(img)
                ms = (time.perf_counter() - t0) * 1e3
            except Exception as exc:  # one bad file must not stop the others
                status = 1
                msg = str(exc) or type(exc).__name__
                print(f"textloc: error: {shown}: {msg}", file=sys.stderr)
                if json_file is not None:
                    json_file.write(json.dumps({"image": shown, "error": msg}) + "\n")
                continue
            rec = {"image": shown, "width": int(img.shape[1]), "height": int(img.shape[0]), "ms": round(ms, 3),
                   "regions": [r.to_dict() for r in regions]}
            if json_file is not None:
                json_file.write(json.dumps(rec) + "\n")
            if args.json != "-":
                print(f"{shown}: {len(regions)} region(s) in {ms:.1f} ms")
            if args.draw:
                name = Path(path).name
                stem, suf = os.path.splitext(name)
                k = 1
                while name in used_names:
                    name = f"{stem}_{k}{suf}"
                    k += 1
                used_names.add(name)
                try:
                    _draw(img, regions, Path(args.draw) / name)
                except Exception as exc:
                    status = 1
                    print(f"textloc: error: {shown}: drawing failed: {exc}", file=sys.stderr)
    return status


def _cmd_train(args) -> int:
    from .config import Config
    from .datasets import read_dataset
    from .training import collect, collect_synthetic, train

    samples = []
    for d in args.data:
        samples.extend(read_dataset(d))
    print(f"training images: {len(samples)} from {', '.join(args.data)}", file=sys.stderr)
    config = Config()
    t0 = time.monotonic()
    ts = collect(samples, config, max_side=args.max_side, show_progress=not args.quiet)
    syn = collect_synthetic(args.synthetic, config, seed=args.seed + 1)
    meta = {
        "trained_on": [os.path.normpath(d) for d in args.data],
        "n_images": len(samples),
        "max_side": args.max_side,
        "config": config.to_dict(),
        "synthetic_negative_images": args.synthetic,
    }
    model, summary = train(ts, synthetic=syn, seed=args.seed, folds=args.folds, max_per_class=args.max_per_class, metadata=meta,
                           show_progress=not args.quiet)
    model.save(args.out)
    total = time.monotonic() - t0
    print(f"candidates: {summary.n_positive} text, {summary.n_negative} non-text, {summary.n_ambiguous} ambiguous "
          f"(dropped), {summary.n_synthetic} synthetic non-text from {args.synthetic} images; "
          f"used {summary.n_used_per_class} per class")
    print(f"cross-validation ({args.folds}-fold, grouped by image, F1):")
    for r in summary.cv_results:
        mark = "  <- best" if (r["C"], r["gamma"]) == (summary.best_C, summary.best_gamma) else ""
        print(f"  C={r['C']:<6g} gamma={r['gamma']:<6g} F1 {r['f1_mean']:.3f} +- {r['f1_std']:.3f}{mark}")
    print(f"model: {summary.n_support} support vectors, training accuracy {summary.train_accuracy:.3f}, "
          f"written to {args.out}")
    print(f"time: {total:.1f} s (features {total - summary.seconds:.1f} s, SVM {summary.seconds:.1f} s)")
    return 0


def _cmd_eval(args) -> int:
    from .evalrun import run_eval

    return run_eval(args)


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 16:
        raise argparse.ArgumentTypeError(f"expected an integer >= 16, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="textloc", description="Real-time scene-text localization (arXiv 1709.09634).")
    sub = ap.add_subparsers(dest="command", required=True)

    d = sub.add_parser("detect", help="find text regions in images")
    d.add_argument("paths", nargs="+", metavar="PATH", help="image files, folders or glob patterns")
    d.add_argument("--json", metavar="OUT.jsonl", help="write JSON Lines (one object per image); '-' = stdout")
    d.add_argument("--draw", metavar="DIR", help="write each image with its boxes into DIR")
    d.add_argument("--max-side", type=_positive_int, metavar="N", help="downscale so the longest side is <= N")
    d.add_argument("--model", metavar="MODEL.npz", help="SVM model file (default: the shipped model)")
    d.set_defaults(func=_cmd_detect)

    t = sub.add_parser("train", help="train the verification SVM on annotated datasets")
    t.add_argument("--data", nargs="+", required=True, metavar="DIR", help="dataset folders (images/ beside gt/)")
    t.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--folds", type=int, default=5)
    t.add_argument("--max-side", type=_positive_int, default=640, metavar="N",
                   help="images are downscaled to this longest side, as for detection (default 640)")
    t.add_argument("--max-per-class", type=int, default=1000, metavar="N")
    t.add_argument("--synthetic", type=int, default=400, metavar="N",
                   help="text-free synthetic images (grilles, stripes...) whose candidates are hard negatives")
    t.add_argument("--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="evaluate detection on an annotated dataset and write a report")
    e.add_argument("--data", required=True, metavar="DIR", help="dataset folder (images/ beside gt/)")
    e.add_argument("--max-side", type=_positive_int, metavar="N", help="downscale so the longest side is <= N")
    e.add_argument("--report", metavar="DIR", help="write summary.md/.html, pr_curve.png and a gallery here")
    e.add_argument("--detections", metavar="FILE.jsonl",
                   help="score this JSON Lines file (textloc detect --json format) instead of running textloc")
    e.add_argument("--model", metavar="MODEL.npz", help="SVM model file (default: the shipped model)")
    e.add_argument("--json", metavar="OUT.json", help="also write the totals and per-image results as JSON")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_cmd_eval)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, TypeError, OSError) as exc:
        print(f"textloc: error: {exc}", file=sys.stderr)
        return 2
