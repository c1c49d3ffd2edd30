"""Throughput of the live demo's whole loop on ``synth:`` at 640x480.

Usage::

    python -m bench.speed.demo_fps [--runs 5] [--frames 600] [--preset default|paper] [--no-browser] [--json OUT.json]

The loop is ``textloc.live.run`` exactly as ``textloc demo`` runs it: capture
thread (synthetic source + grey conversion), detection (default preset,
longest side 640) and tracking, output thread (drawing, encoding).  Modes:

* ``detect+track``   no outputs: the ceiling the outputs are compared with;
* ``--output``       annotated mp4 (mp4v) written to a temporary file (decoded
  afterwards: every processed frame must be in it);
* ``--serve``        live view with one headless Chromium showing the page (the
  browser runs on the same 2 cores), MJPEG at most 30 frames/s (the default);
* ``--serve, every frame``  the same with ``--stream-fps 0``.

Each run processes ``--frames`` frames after a warm-up; frames/s =
(frames - 1) / time from the first to the last processed frame.  Modes
alternate run by run; the table gives the median, min and max over runs.
Targets (issue 6): >= 100 frames/s with ``--output``, >= 60 with ``--serve``.
The machine is shared: the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

from bench.speed._harness import machine_info, write_markdown
from textloc.live import LiveServer, SynthSource, VideoOutput, make_localizer, run
from textloc.tracking import Tracker

TARGETS = {"--output": 100.0, "--serve": 60.0, "--serve, every frame": 60.0}


def open_browser(url, profile):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_AVOID_STATS", "true")
    opts = webdriver.ChromeOptions()
    opts.page_load_strategy = "eager"  # the MJPEG <img> never finishes loading: do not wait for onload
    opts.binary_location = shutil.which("chromium")
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=980,700", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    d = webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=opts)
    try:
        d.get(url)
    except BaseException:
        d.quit()
        raise
    return d


def one_run(mode, loc, frames, tmp, browser_url_cb):
    video = server = None
    stream_fps = 30.0
    if mode == "--output":
        video = VideoOutput(Path(tmp) / "bench.mp4", 30)
    if mode.startswith("--serve"):
        server = LiveServer(port=0).start()
        stream_fps = 0.0 if "every" in mode else 30.0
        browser_url_cb(server.url)
        t_end = time.monotonic() + 20
        while server.viewers < 1 and time.monotonic() < t_end:
            time.sleep(0.05)
        if server.viewers < 1:
            raise RuntimeError("the browser did not connect to the stream")
    try:
        seq0 = server._seq if server else 0
        s = run(SynthSource(640, 480, frames=frames + 1), loc, tracker=Tracker(), video=video, server=server,
                stream_fps=stream_fps)
        sent = (server._seq - seq0) if server else 0
        viewers = server.viewers if server else 0
    finally:
        if server is not None:
            server.close()
    if video is not None:  # every processed frame must be in the file, decodable
        cap = cv2.VideoCapture(video.path)
        written = 0
        while cap.read()[0]:
            written += 1
        cap.release()
        if written != s.frames:
            raise RuntimeError(f"--output: {written} frames decoded from the video, {s.frames} processed")
    return {"fps": s.fps, "detect_ms": s.detect_ms, "latency_ms": s.latency_ms, "frames": s.frames,
            "mjpeg_fps": sent / s.seconds if s.seconds else 0.0, "viewers_at_end": viewers}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--no-browser", action="store_true", help="skip the --serve modes")
    ap.add_argument("--preset", default="default", choices=("default", "paper"))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    have_browser = not args.no_browser and shutil.which("chromium") and shutil.which("chromedriver")
    modes = ["detect+track", "--output"] + (["--serve", "--serve, every frame"] if have_browser else [])
    loc = make_localizer(args.preset, max_side=640).warmup()
    run(SynthSource(640, 480, frames=60), loc, tracker=Tracker())  # warm-up (kernels, caches, page-in)
    results = {m: [] for m in modes}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        browser = None

        def goto(url):
            nonlocal browser
            if browser is None:
                browser = open_browser(url, Path(tmp) / "profile")
            else:
                browser.get(url)

        try:
            for r in range(args.runs):
                for m in modes:
                    res = one_run(m, loc, args.frames, tmp, goto)
                    results[m].append(res)
                    print(f"run {r + 1} {m:22s} {res['fps']:6.1f} frames/s  detect {res['detect_ms']:5.2f} ms  "
                          f"latency {res['latency_ms']:5.1f} ms" + (f"  mjpeg {res['mjpeg_fps']:5.1f}/s"
                                                                     if m.startswith("--serve") else ""),
                          file=sys.stderr, flush=True)
        finally:
            if browser is not None:
                browser.quit()
    load1 = os.getloadavg()
    lines = [f"Live demo loop, `synth:` 640x480, preset {args.preset!r}, tracking on; {args.runs} runs x {args.frames} frames "
             f"per mode, modes alternating (`bench/speed/demo_fps.py`). Load average before/after: "
             f"{load0[0]:.2f} / {load1[0]:.2f} on {os.cpu_count()} cores (shared machine).",
             "",
             "| mode | frames/s median | min - max | detect ms (median) | latency ms (median) | MJPEG frames/s | target | met |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    summary = {}
    for m in modes:
        fps = [x["fps"] for x in results[m]]
        med = statistics.median(fps)
        tgt = TARGETS.get(m)
        summary[m] = {"fps_median": med, "fps_min": min(fps), "fps_max": max(fps), "runs": results[m]}
        mj = statistics.median(x["mjpeg_fps"] for x in results[m]) if m.startswith("--serve") else None
        lines.append(f"| {m} | {med:.1f} | {min(fps):.1f} - {max(fps):.1f} "
                     f"| {statistics.median(x['detect_ms'] for x in results[m]):.2f} "
                     f"| {statistics.median(x['latency_ms'] for x in results[m]):.1f} "
                     f"| {'' if mj is None else f'{mj:.1f}'} | {'' if tgt is None else f'>= {tgt:g}'} "
                     f"| {'' if tgt is None else ('yes' if med >= tgt else 'no')} |")
    write_markdown("demo_fps.md", "\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"machine": machine_info(), "modes": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
