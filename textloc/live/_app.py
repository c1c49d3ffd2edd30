"""Command line of the live demo (``textloc demo`` and ``examples/live_demo.py``)."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading

from ..batch import ExtraUnavailable
from .._cmdline import EXIT_BROKEN_PIPE, keep_fd1_taken, max_side_arg, printable, silence_stdout, stdout_reserved
from ..presets import PRESET_NAMES

__all__ = ["build_parser", "main", "make_localizer"]

USAGE = """\
Live text localization on a camera, a video file, a folder of images, a synthetic scene or a ROS bag.

Usage:
    textloc demo [--input 0 | video.mp4 | folder/ | synth:[WxH][@FPS] | bag:PATH[:TOPIC][@FPS]]
                 [--realtime] [--bag-out OUT [--bag-topic T] [--bag-annotated [T]]]
                 [--preset default|paper|fast] [--max-side 640] [--score-threshold X]
                 [--output annotated.mp4] [--jsonl FILE|-] [--serve [HOST:]PORT]
                 [--frames N] [--no-tracking] [--read [RECOGNIZER]] [--quiet]

    textloc demo --input synth: --serve 8000     # then open http://127.0.0.1:8000/
    textloc demo --input 0 --output run.mp4 --jsonl run.jsonl
    textloc demo --input video.mp4 --jsonl - > regions.jsonl
    textloc demo --input bag:run.bag:/camera/image_raw --bag-out run_text.bag --jsonl run.jsonl

Keys:
    Ctrl-C    stop: every output is flushed and closed (the video stays playable)
              (there is no window: opencv-python-headless has none; the live
              view is the web page of --serve)
"""


def make_localizer(preset: str = "default", *, max_side=None, score_threshold=None):
    """The ``TextLocalizer`` of ``--preset`` with ``--max-side`` / ``--score-threshold`` applied
    (``None``: the preset's; ``max_side=0``: no downscaling).

    The configuration is :func:`textloc.presets.config_for`, the model the preset's shipped one.

    Examples
    --------
    >>> make_localizer("paper", max_side=320).config.scales
    (1.0,)
    >>> make_localizer().config.max_side, make_localizer(max_side=0).config.max_side is None
    (800, True)
    """
    from ..localizer import TextLocalizer
    from ..presets import config_for, load_preset_model

    config = config_for(preset, max_side, score_threshold=score_threshold)  # (refuses an unknown preset)
    return TextLocalizer(config, model=load_preset_model(preset))


def _nonneg_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def _kn(text):
    k, sep, n = text.partition("/")
    if not (sep and k.isdigit() and n.isdigit() and 1 <= int(k) <= int(n)):
        raise argparse.ArgumentTypeError(f"expected K/N with 1 <= K <= N, got {text!r}")
    return int(k), int(n)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="textloc demo", description=USAGE.split("\n\n")[0],
                                 epilog=USAGE.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--input", default="synth:", metavar="SRC",
                    help="camera index, video file, folder of images, synth:[WxH][@FPS] (default synth:), or "
                         "bag:PATH[:TOPIC][@FPS]: the image topic of a ROS 1 / ROS 2 bag (pip install '.[ros]'), "
                         "as fast as detection goes unless @FPS or --realtime")
    ap.add_argument("--realtime", action="store_true",
                    help="bag input: hand out each frame at its recorded time (never dropping one)")
    ap.add_argument("--bag-out", metavar="OUT",
                    help="bag input: write a bag of its format to OUT (a .bag file for ROS 1, a folder for ROS 2) "
                         "holding the image topic as it was and the detections (vision_msgs/Detection2DArray)")
    ap.add_argument("--bag-topic", default=None, metavar="TOPIC",
                    help="--bag-out: the detections' topic (default /textloc/detections)")
    ap.add_argument("--bag-annotated", nargs="?", const="/textloc/annotated/compressed", default=None,
                    metavar="TOPIC", help="--bag-out: also the annotated frames as JPEG CompressedImage on TOPIC "
                                          "(default /textloc/annotated/compressed)")
    ap.add_argument("--preset", default="default", choices=PRESET_NAMES, help="detector settings")
    ap.add_argument("--max-side", type=max_side_arg, default=640, metavar="N",
                    help="detect at this longest side (default 640; 0 = full size)")
    ap.add_argument("--score-threshold", type=float, metavar="X", help="SVM decision threshold (default: preset's)")
    ap.add_argument("--output", metavar="FILE.mp4", help="write the annotated video (.mp4/.mov/.mkv mp4v, .avi MJPG)")
    ap.add_argument("--output-fps", type=_nonneg_float, default=0.0, metavar="F",
                    help="frame rate stored in --output (default: the input's, else 30)")
    ap.add_argument("--jsonl", metavar="FILE|-", help="one JSON object per frame; '-' = stdout (nothing else there)")
    ap.add_argument("--serve", metavar="[HOST:]PORT", help="live view on http://HOST:PORT/ (HOST default 127.0.0.1)")
    ap.add_argument("--stream-fps", type=_nonneg_float, default=30.0, metavar="F",
                    help="at most F MJPEG frames/s to the browser (default 30; 0 = every frame)")
    ap.add_argument("--jpeg-quality", type=int, default=75, choices=range(10, 101), metavar="Q",
                    help="MJPEG quality 10..100 (default 75)")
    ap.add_argument("--frames", type=int, default=0, metavar="N", help="stop after N processed frames (0 = never)")
    ap.add_argument("--confirm", type=_kn, default=(3, 5), metavar="K/N",
                    help="a track is shown once seen in K of the last N frames (default 3/5)")
    ap.add_argument("--no-tracking", action="store_true", help="show raw detections, no track ids")
    ap.add_argument("--read", nargs="?", const="auto", choices=("auto", "ppocr", "tesseract"), metavar="RECOGNIZER",
                    help="read each track's text once it is confirmed, on a worker thread (pip install '.[ocr]'; "
                         "RECOGNIZER: auto, ppocr or tesseract)")
    ap.add_argument("--quiet", action="store_true", help="no per-second numbers")
    return ap


def _report(stats):
    print(f"{stats['fps']:6.1f} fps  latency {stats['latency_ms']:5.1f} ms  detect {stats['detect_ms']:5.1f} ms  "
          f"{stats['regions']} regions  {stats['tracks']} tracks  frames {stats['frames']}  "
          f"dropped {stats['dropped']}", flush=True)


def main(argv=None) -> int:
    """Run the demo; returns the exit status (0; 1 when the input failed; 2 on a usage or I/O error, a
    closed stdout with ``--jsonl -`` included; 141 when the reader of stdout went away)."""
    keep_fd1_taken()
    try:
        args = build_parser().parse_args(argv)
        return _main(args)
    except BrokenPipeError:  # `textloc demo --jsonl - | head`: the reader went away; the outputs are closed
        silence_stdout()
        print("textloc demo: stopped: the JSON Lines reader closed the pipe", file=sys.stderr)
        return EXIT_BROKEN_PIPE
    except (ValueError, OSError, ExtraUnavailable) as exc:  # (an extra not installed: its install command)
        print(f"textloc demo: error: {exc}", file=sys.stderr)
        return 2


def _main(args) -> int:
    if args.frames < 0:
        raise ValueError(f"--frames must be >= 0, got {args.frames}")
    if args.read and args.no_tracking:
        raise ValueError("--read reads tracks: it needs tracking (drop --no-tracking)")
    if not args.bag_out and (args.bag_topic or args.bag_annotated):
        raise ValueError("--bag-topic / --bag-annotated name topics of --bag-out: give --bag-out OUT")
    from ..tracking import Tracker
    from ._loop import VideoOutput, run
    from ._server import LiveServer, parse_serve
    from ._sources import open_source

    serve = parse_serve(args.serve) if args.serve else None
    stop = threading.Event()
    signals = []
    with contextlib.ExitStack() as stack:

        def on_signal(signum, _frame):
            if stop.is_set():  # a second Ctrl-C: stop waiting for a clean end
                raise KeyboardInterrupt
            signals.append(signal.Signals(signum).name)
            stop.set()

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                stack.callback(signal.signal, sig, signal.signal(sig, on_signal))
        jsonl = None
        if args.jsonl == "-":
            jsonl = stack.enter_context(stdout_reserved("--jsonl -", "--jsonl FILE"))
        elif args.jsonl:
            jsonl = stack.enter_context(open(args.jsonl, "w", encoding="utf-8"))
        source = open_source(args.input, realtime=args.realtime)
        stack.callback(source.release)
        bag_out = None
        if args.bag_out:
            from ..bags import DEFAULT_RESULT_TOPIC, BagSource, BagWriter

            if not isinstance(source, BagSource):
                raise ValueError(f"--bag-out writes the results next to a bag's image topic: it needs --input "
                                 f"bag:PATH[:TOPIC], got {args.input!r}")
            bag_out = BagWriter(args.bag_out, source, result_topic=args.bag_topic or DEFAULT_RESULT_TOPIC,
                                annotated_topic=args.bag_annotated, jpeg_quality=args.jpeg_quality)

            def finish_bag(exc_type, _exc, _tb):  # complete: renamed to OUT; an error: nothing in OUT
                if exc_type is None:
                    bag_out.close()
                else:
                    bag_out.abort()
                return False

            stack.push(finish_bag)
        tracker = None if args.no_tracking else Tracker(confirm_hits=args.confirm[0], confirm_window=args.confirm[1])
        video = None
        if args.output:
            video = VideoOutput(args.output, args.output_fps or getattr(source, "fps", None) or 30.0)
            stack.callback(video.close)
        server = None
        if serve:
            server = LiveServer(*serve).start()
            stack.callback(server.close)
            print(f"live view: {server.url}", file=sys.stderr, flush=True)
            if not server.loopback_only:
                print("textloc demo: warning: the live view is open to the network (no authentication)",
                      file=sys.stderr, flush=True)
        print(f"input: {printable(source.name)}", file=sys.stderr, flush=True)
        reader = None
        if args.read:
            from ..recognizers import RecognizerUnavailable, get_recognizer
            from ._reading import TrackReader

            try:
                recognizer = get_recognizer(args.read, threads=1)  # (detection keeps the other core)
            except RecognizerUnavailable as exc:
                raise ValueError(str(exc)) from None
            reader = TrackReader(recognizer)
            stack.callback(reader.close)
        # (backend "auto": the first frames are answered by the reference calls while the kernels load)
        localizer = make_localizer(args.preset, max_side=args.max_side, score_threshold=args.score_threshold)
        summary = run(source, localizer, tracker=tracker, video=video, jsonl=jsonl, server=server,
                      max_frames=args.frames, stop=stop, stream_fps=args.stream_fps, jpeg_quality=args.jpeg_quality,
                      report=None if args.quiet else _report, reader=reader, bag_out=bag_out)
    names = {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM"}
    reason = summary.end_reason
    if reason == "stopped" and signals:
        reason = f"stopped ({names.get(signals[0], signals[0])})"
    print(f"textloc demo: {reason}: {summary.frames} frames in {summary.seconds:.1f} s ({summary.fps:.1f} fps), "
          f"median latency {summary.latency_ms:.1f} ms, detect {summary.detect_ms:.1f} ms, "
          f"dropped {summary.dropped} of {summary.captured} captured"
          + (f"; {summary.reads} lines read" if args.read else "")
          + (f"; wrote {args.output}" if args.output else "")
          + (f"; wrote {args.bag_out} ({bag_out.counts['images']} images, {bag_out.counts['detections']} "
             f"detection messages)" if bag_out is not None else "")
          + (f"; skipped {source.skipped} unusable messages" if getattr(source, "skipped", 0) else ""),
          file=sys.stderr)
    return 1 if summary.end_reason.startswith("input failed") else 0
