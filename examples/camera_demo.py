"""Live text localization on a camera, a video file or a synthetic scene.

Usage::

    python examples/camera_demo.py [--input 0 | --input video.mp4 | --input synthetic]
                                   [--max-side 640] [--frames N] [--output out.avi] [--no-window]

``--input`` is a camera index (default 0), a video file, or ``synthetic``: a
moving door-plate scene drawn on the fly, so the loop runs on a machine with
no camera and no screen.  With ``opencv-python-headless`` (textloc's
dependency) there is no window: the demo then prints one line per frame and
can write the annotated frames with ``--output``.

Keys (when a window is shown):
    q / Esc   quit
    space     pause / resume
    s         save the current annotated frame as textloc_frame_<n>.png
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from textloc import Config, TextLocalizer  # noqa: E402


class SyntheticSource:
    """Frames of a corridor wall with two signs drifting across the view."""

    def __init__(self, width=640, height=480, seed=0):
        self.w, self.h = width, height
        self.rng = np.random.default_rng(seed)
        self.k = 0
        yy, xx = np.mgrid[0:height, 0:width]
        self.wall = np.clip(140 + 30 * xx / width + 10 * np.sin(yy / 29.0), 0, 255).astype(np.uint8)

    def read(self):
        img = cv2.cvtColor(self.wall, cv2.COLOR_GRAY2BGR)
        dx = int(120 * np.sin(self.k / 25.0))
        cv2.rectangle(img, (200 + dx, 150), (420 + dx, 220), (235, 235, 230), -1)
        cv2.putText(img, "ROOM 101", (215 + dx, 198), cv2.FONT_HERSHEY_DUPLEX, 1.1, (30, 30, 30), 2, cv2.LINE_AA)
        cv2.rectangle(img, (60 - dx // 2, 330), (300 - dx // 2, 380), (30, 60, 30), -1)
        cv2.putText(img, "EXIT ->", (80 - dx // 2, 367), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (230, 240, 230), 2,
                    cv2.LINE_AA)
        noise = self.rng.normal(0, 4, img.shape)
        self.k += 1
        return True, np.clip(img + noise, 0, 255).astype(np.uint8)

    def release(self):
        pass


def open_source(spec: str):
    if spec == "synthetic":
        return SyntheticSource()
    cap = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
    if not cap.isOpened():
        raise SystemExit(f"cannot open input {spec!r} (a camera index, a video file or 'synthetic')")
    return cap


def has_gui() -> bool:
    try:
        cv2.namedWindow("textloc")
        return True
    except cv2.error:
        return False


def draw(frame, regions, fps):
    for r in regions:
        cv2.polylines(frame, [np.round(np.array(r.polygon)).astype(np.int32)], True, (0, 255, 0), 2)
        cv2.putText(frame, f"{r.score:.1f}", (r.x, max(12, r.y - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 255, 0), 1)
    cv2.putText(frame, f"{fps:5.1f} fps  {len(regions)} regions", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                (0, 0, 255), 2)
    return frame


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--input", default="0", help="camera index, video file, or 'synthetic'")
    ap.add_argument("--max-side", type=int, default=640, help="detect at this longest side (default 640)")
    ap.add_argument("--frames", type=int, default=0, help="stop after N frames (0 = until the input ends)")
    ap.add_argument("--output", help="write annotated frames to this video file")
    ap.add_argument("--no-window", action="store_true", help="never open a window")
    args = ap.parse_args(argv)

    loc = TextLocalizer(Config(max_side=args.max_side)).warmup()
    src = open_source(args.input)
    gui = not args.no_window and has_gui()
    writer = None
    n, paused, fps = 0, False, 0.0
    try:
        while args.frames <= 0 or n < args.frames:
            if not paused:
                ok, frame = src.read()
                if not ok:
                    break
                t0 = time.perf_counter()
                regions = loc.detect(frame)
                dt = time.perf_counter() - t0
                fps = 0.9 * fps + 0.1 / max(dt, 1e-6) if n else 1.0 / max(dt, 1e-6)
                vis = draw(frame.copy(), regions, fps)
                n += 1
                if writer is None and args.output:
                    h, w = vis.shape[:2]
                    writer = cv2.VideoWriter(args.output, cv2.VideoWriter_fourcc(*"MJPG"), 15, (w, h))
                if writer is not None:
                    writer.write(vis)
                if not gui:
                    print(f"frame {n}: {len(regions)} regions, detect {dt * 1e3:.2f} ms")
            if gui:
                cv2.imshow("textloc", vis)
                key = cv2.waitKey(1) & 0xFF
                if key in (ord("q"), 27):
                    break
                if key == ord(" "):
                    paused = not paused
                if key == ord("s"):
                    cv2.imwrite(f"textloc_frame_{n}.png", vis)
    finally:
        src.release()
        if writer is not None:
            writer.release()
        if gui:
            cv2.destroyAllWindows()
    return 0


if __name__ == "__main__":
    sys.exit(main())
