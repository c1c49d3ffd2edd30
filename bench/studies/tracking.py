"""Tracking benchmark: false alarms per frame and recall, with and without ``textloc.tracking``.

Usage::

    python -m bench.studies.tracking [--data DIR ...] [--images 8] [--frames 90] [--json OUT.json]

Videos are made from real annotated *training* photographs (default:
MSRA-TD500 train and AU-MSTR Latin train in ``../shared/data``; never a test
split): a 640x480 virtual camera pans slowly across each photo while zooming
in (its window shrinks from 85% to 55% of the photo's width and slides from
its left edge to its right edge over ``--frames`` frames), with camera-like
noise (Gaussian sigma 3 and a JPEG round trip at quality 85, seeded).  The
ground-truth quadrilaterals are moved with the frames (the same crop and
scale); a box less than half inside the frame, and every box the dataset marks
difficult, is *don't care*.

Images: the first ``--images`` per dataset (in name order) with at least two
care boxes at least 16 px tall in the first frame: chosen from the ground
truth only, never from the detector's results.

Each frame is detected once (default preset, longest side 640); the same
detections are then scored raw and after each tracker setting (the reported
boxes are the confirmed tracks' smoothed boxes, coasting ones included).
Scoring is the IoU >= 0.5 protocol of ``textloc.evaluate.match_iou``, per frame:
recall = hits / care boxes; false alarms per frame = unmatched counted
boxes / frames; precision = hits / counted boxes.  The table goes to stdout
(Markdown) and ``bench/out/tracking.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench.speed._harness import machine_info
from bench.studies._common import DATA, OUT, emit
from textloc.datasets import read_dataset
from textloc.evaluate import match_iou
from textloc.live import make_localizer
from textloc.tracking import Tracker

DEFAULT_DATA = [DATA / "msra-td500" / "train", DATA / "au-mstr-latin" / "train"]
W, H = 640, 480
SETTINGS = [  # (label, Tracker kwargs)
    ("tracking k/n = 2/3, EMA 0.5", dict(confirm_hits=2, confirm_window=3, max_missed=3, alpha=0.5)),
    ("tracking k/n = 3/5, EMA 0.5 (demo default)", dict(confirm_hits=3, confirm_window=5, alpha=0.5)),
    ("tracking k/n = 3/5, no smoothing", dict(confirm_hits=3, confirm_window=5, alpha=1.0)),
    ("tracking k/n = 5/8, EMA 0.5", dict(confirm_hits=5, confirm_window=8, max_missed=8, alpha=0.5)),
]


def camera_path(img_w, img_h, n):
    """Integer crop windows (x0, y0, w, h) of a slow pan + zoom, 4:3."""
    out = []
    for i in range(n):
        u = i / max(1, n - 1)
        cw = min(img_w * (0.85 - 0.30 * u), img_h * 4 / 3)
        ch = cw * 3 / 4
        x0 = (img_w - cw) * u
        y0 = (img_h - ch) * (0.5 + 0.2 * np.sin(2 * np.pi * u))
        out.append((int(round(x0)), int(round(y0)), int(round(cw)), int(round(ch))))
    return out


def frame_and_truth(img, sample, crop, rng):
    x0, y0, cw, ch = crop
    frame = cv2.resize(img[y0:y0 + ch, x0:x0 + cw], (W, H), interpolation=cv2.INTER_AREA)
    noisy = np.clip(frame + rng.normal(0, 3, frame.shape), 0, 255).astype(np.uint8)
    frame = cv2.imdecode(cv2.imencode(".jpg", noisy, [cv2.IMWRITE_JPEG_QUALITY, 85])[1], cv2.IMREAD_COLOR)
    sx, sy = W / cw, H / ch
    q = (sample.quads - (x0, y0)) * (sx, sy)
    lo, hi = q.min(axis=1), q.max(axis=1)
    full = np.concatenate([lo, hi - lo], axis=1)
    clo, chi = np.clip(lo, 0, (W, H)), np.clip(hi, 0, (W, H))
    vis = np.prod(np.clip(chi - clo, 0, None), axis=1) / np.maximum(np.prod(hi - lo, axis=1), 1e-9)
    keep = vis > 0
    boxes = np.concatenate([clo, chi - clo], axis=1)[keep]
    dont_care = (np.asarray(sample.dont_care) | (vis < 0.5))[keep]
    return frame, boxes, dont_care, full[keep]


def pick_images(data_dirs, per_dataset, n_frames):
    picked = []
    for d in data_dirs:
        samples = sorted(read_dataset(d), key=lambda s: str(s.image))
        got = 0
        for s in samples:
            img = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
            if img is None:
                continue
            crop = camera_path(img.shape[1], img.shape[0], n_frames)[0]
            _, boxes, dc, _ = frame_and_truth(img, s, crop, np.random.default_rng(0))
            if int(np.sum(~dc & (boxes[:, 3] >= 16))) >= 2:
                picked.append((s, img))
                got += 1
                if got >= per_dataset:
                    break
    return picked


def score(frames, key):
    hits = gt = det = fa = 0
    for f in frames:
        boxes = f[key]
        r = match_iou(f["gt"], np.asarray(boxes, float).reshape(-1, 4), dont_care=f["dc"])
        hits, gt, det, fa = hits + r.hits, gt + r.n_gt, det + r.n_det, fa + r.false_alarms
    n = len(frames)
    return {"frames": n, "recall": hits / gt if gt else 1.0, "false_alarms_per_frame": fa / n,
            "precision": hits / det if det else 1.0, "boxes_per_frame": det / n, "care_boxes": gt}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", type=Path, default=DEFAULT_DATA, help="training-split dataset folders")
    ap.add_argument("--images", type=int, default=8, help="images per dataset (default 8)")
    ap.add_argument("--frames", type=int, default=90, help="frames per video (default 90)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    for d in args.data:
        if "test" in Path(d).parts:
            raise SystemExit(f"refusing a test split: {d} (tune and measure tracking on training images)")
        if not Path(d).is_dir():
            raise SystemExit(f"no dataset folder {d} (needs ../shared/data)")
    loc = make_localizer("default", max_side=640).warmup()
    picked = pick_images(args.data, args.images, args.frames)
    rng = np.random.default_rng(args.seed)
    videos = []
    t0 = time.perf_counter()
    for s, img in picked:
        frames = []
        for crop in camera_path(img.shape[1], img.shape[0], args.frames):
            frame, boxes, dc, _ = frame_and_truth(img, s, crop, rng)
            regions = loc.detect(frame)
            frames.append({"gt": boxes, "dc": dc, "raw": [[r.x, r.y, r.w, r.h] for r in regions], "regions": regions})
        videos.append((s, frames))
    seconds = time.perf_counter() - t0
    rows = [("no tracking (raw detections)", None)] + SETTINGS
    results = []
    for label, kw in rows:
        allf = []
        for _, frames in videos:
            tr = Tracker(**kw) if kw is not None else None
            for f in frames:
                f = dict(f)
                f["boxes"] = f["raw"] if tr is None else [t.box for t in tr.update(f["regions"])]
                allf.append(f)
        results.append((label, score(allf, "boxes")))
    n_frames = sum(len(f) for _, f in videos)
    lines = [
        f"Tracking on {len(videos)} videos ({n_frames} frames of {W}x{H}, {args.frames} per video): a slow pan + zoom "
        f"across MSRA-TD500 / AU-MSTR *training* photos, ground truth moved with the frames "
        f"(`bench/studies/tracking.py`, IoU >= 0.5 per frame, default preset at longest side 640).",
        "",
        "| boxes scored | recall | false alarms / frame | precision | boxes / frame |",
        "|---|---:|---:|---:|---:|",
    ]
    for label, r in results:
        lines.append(f"| {label} | {r['recall']:.3f} | {r['false_alarms_per_frame']:.2f} | {r['precision']:.3f} "
                     f"| {r['boxes_per_frame']:.2f} |")
    base = results[0][1]
    lines += ["", f"Care boxes (frame x box): {base['care_boxes']}; images: "
              + ", ".join(Path(str(s.image)).name for s, _ in videos)
              + f"; detection {seconds / max(1, n_frames) * 1e3:.1f} ms/frame incl. making the frame."]
    emit(lines, OUT / "tracking.md")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine_info(), "results": dict(results),
                                         "images": [str(s.image) for s, _ in videos]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
