"""Write a short demo video: the synthetic corridor scene, annotated by the live demo.

Usage:
    python examples/make_demo_video.py [--out examples/demo.mp4] [--frames 150] [--fps 30] [--raw]

The frames come from ``textloc.live.SynthSource`` (a slow pan along a wall with
door plates and a moving sign), go through the same loop as ``textloc demo``
(detection, tracking, drawing) and are written with the mp4v codec.  With
``--raw`` the unannotated frames are written instead: an input for
``textloc demo --input examples/demo.mp4``.  The file is checked by reading it
back.  Do not commit it if it is over 2 MB (the script says so).

Keys:
    Ctrl-C    stop early (the file written so far stays playable)
"""

import argparse
import os
import sys
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a source checkout too

from textloc.live import SynthSource, VideoOutput, make_localizer, run  # noqa: E402
from textloc.tracking import Tracker  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "demo.mp4"))
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--size", default="640x480", help="WxH (default 640x480)")
    ap.add_argument("--raw", action="store_true", help="write the input frames, not annotated")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    src = SynthSource(w, h, frames=args.frames)
    video = VideoOutput(args.out, args.fps)
    if args.raw:
        try:
            while True:
                ok, img = src.read()
                if not ok:
                    break
                video.write(img)
        finally:
            video.close()
        n = video.frames
    else:
        loc = make_localizer("default", max_side=640).warmup()
        n = run(src, loc, tracker=Tracker(), video=video).frames
    cap = cv2.VideoCapture(args.out)
    back = 0
    while cap.read()[0]:
        back += 1
    cap.release()
    size = os.path.getsize(args.out)
    print(f"wrote {args.out}: {n} frames ({back} read back), {size / 1e6:.2f} MB"
          + ("  -- over 2 MB: do not commit it" if size > 2e6 else ""))
    return 0 if back == n else 1


if __name__ == "__main__":
    sys.exit(main())
