"""Live text localization on a camera, a video file, a folder of images or a synthetic scene.

The same program as ``textloc demo`` (the machinery lives in ``textloc.live``,
so it also works from an installed package).  ``opencv-python-headless`` has no
windows: the live view is a web page (``--serve``), the other outputs are an
annotated video (``--output``) and JSON Lines (``--jsonl``).

Usage:
    python examples/live_demo.py [--input 0 | video.mp4 | folder/ | synth:[WxH][@FPS]]
                                 [--preset default|paper] [--max-side 640] [--score-threshold X]
                                 [--output annotated.mp4] [--jsonl FILE|-] [--serve [HOST:]PORT]
                                 [--frames N] [--confirm K/N] [--no-tracking] [--quiet]

    python examples/live_demo.py --input synth: --serve 8000    # open http://127.0.0.1:8000/
    python examples/live_demo.py --input 0 --output run.mp4 --jsonl run.jsonl
    python examples/live_demo.py --input video.mp4 --jsonl - > regions.jsonl

    --input synth: draws a corridor with signs on the fly (no camera needed);
    synth:@30 paces it like a 30 frames/s camera (frames the loop is too slow
    for are then dropped and counted, as with a real camera).

Keys:
    Ctrl-C    stop; the video file, the JSON Lines and the server are closed
              properly (the partial video is playable)
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a source checkout too

from textloc.live import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
