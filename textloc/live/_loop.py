"""The real-time loop: capture -> detect + track -> draw + encode, in three threads.

* the capture thread (:class:`~textloc.live.FrameGrabber`) reads the source;
* the calling thread detects (Taichi kernels, serialised by the runtime lock)
  and tracks, always on the newest frame;
* an output thread draws, encodes (video file, MJPEG for the live view) and
  writes JSON Lines, so that encoding frame ``i`` overlaps detecting ``i + 1``
  (OpenCV and Taichi release the GIL while they compute).

The output thread runs at a lower priority (nice +5; ``TEXTLOC_DEMO_NICE=0``
turns that off) so that it fills the gaps between kernel launches instead of
stalling a Taichi worker that the other workers wait for at a barrier.

The hand-over to the output thread is a bounded queue: the loop never runs
ahead of its outputs by more than a few frames (no backlog, no unbounded
memory), and every processed frame reaches every output.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import queue
import statistics
import sys
import threading
import time

import cv2
import numpy as np

from ._sources import FrameGrabber

__all__ = ["RunSummary", "VideoOutput", "draw_frame", "run"]

_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "mp4v"}


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """What a :func:`run` did.

    Attributes
    ----------
    frames : int
        Frames processed (detected, tracked and written).
    captured, dropped : int
        Frames read from the source, and frames dropped because a newer one arrived.
    seconds : float
        Wall time from the first processed frame to the end.
    fps : float
        ``frames / seconds``.
    latency_ms : float
        Median time from capture to tracked result (for a file or an unpaced
        ``synth:`` this includes the wait of the frame read ahead while the
        previous one was processed).
    detect_ms : float
        Median time inside ``detect``.
    end_reason : str
        ``"end of input"``, ``"camera disconnected"``, ``"input failed: ..."``,
        ``"stopped"`` (Ctrl-C / SIGTERM / ``stop`` event) or ``"frame limit"``.
    """

    frames: int
    captured: int
    dropped: int
    seconds: float
    fps: float
    latency_ms: float
    detect_ms: float
    end_reason: str
    reads: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class VideoOutput:
    """An annotated video file, opened at the first frame's size (mp4v for .mp4/.mov/.mkv, MJPG for .avi).

    Frames of another size (a folder of mixed images) are resized to the first one's.
    """

    def __init__(self, path, fps: float = 30.0):
        ext = "." + str(path).rsplit(".", 1)[-1].lower() if "." in str(path) else ""
        if ext not in _CODECS:
            raise ValueError(f"unsupported --output extension, got {str(path)!r} "
                             f"(accepted: {', '.join(sorted(_CODECS))})")
        if not 0 < fps <= 1000:
            raise ValueError(f"output fps must be in (0, 1000], got {fps!r}")
        parent = os.path.dirname(os.path.abspath(str(path)))
        if not os.path.isdir(parent):
            raise OSError(f"cannot write video {str(path)!r}: no such folder {parent!r}")
        self.path, self.fps, self._fourcc = str(path), float(fps), _CODECS[ext]
        self._writer = None
        self._size = None
        self.frames = 0

    def write(self, img):
        if self._writer is None:
            h, w = img.shape[:2]
            self._size = (w, h)
            self._writer = cv2.VideoWriter(self.path, cv2.VideoWriter_fourcc(*self._fourcc), self.fps, self._size)
            if not self._writer.isOpened():
                self._writer = None
                raise OSError(f"cannot write video {self.path!r} (codec {self._fourcc})")
        if (img.shape[1], img.shape[0]) != self._size:
            img = cv2.resize(img, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(img)
        self.frames += 1

    def close(self):
        if self._writer is not None:
            self._writer.release()
            self._writer = None


def _label(img, text, x, y, color):
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.5
    (tw, th), base = cv2.getTextSize(text, font, scale, 1)
    y = max(th + base + 1, y)
    cv2.rectangle(img, (x, y - th - base - 2), (x + tw + 4, y), color, -1)
    cv2.putText(img, text, (x + 2, y - base), font, scale, (0, 0, 0), 1, cv2.LINE_AA)


def draw_frame(img, regions, tracks, *, fps: float = 0.0, latency_ms: float = 0.0, copy: bool = True,
               texts=None):
    """The annotated frame: detections (thin orange), confirmed tracks (green, ``#id`` and the text
    read in them, ``texts``: track id -> (text, score)), numbers on top.

    Examples
    --------
    >>> from textloc.tracking import Track
    >>> out = draw_frame(np.zeros((60, 120, 3), np.uint8), [], [Track(1, 5, 20, 60, 12, 1.0, 3, 3, 0, None)])
    >>> out.shape, bool(out.any())
    ((60, 120, 3), True)
    """
    vis = img.copy() if copy else img
    if vis.ndim == 2:
        vis = cv2.cvtColor(vis, cv2.COLOR_GRAY2BGR)
    tracked = {t.detection for t in tracks if t.detection is not None}
    for i, r in enumerate(regions):
        if i not in tracked:
            cv2.rectangle(vis, (r.x, r.y), (r.x + r.w - 1, r.y + r.h - 1), (0, 140, 255), 1)
    for t in tracks:
        x0, y0 = int(round(t.x)), int(round(t.y))
        x1, y1 = int(round(t.x + t.w)) - 1, int(round(t.y + t.h)) - 1
        color = (60, 220, 60) if t.missed == 0 else (60, 160, 60)
        cv2.rectangle(vis, (x0, y0), (x1, y1), color, 2)
        text = (texts or {}).get(t.track_id, ("", 0.0))[0]
        label = f"#{t.track_id} {text}".encode("ascii", "replace").decode() if text else f"#{t.track_id}"
        _label(vis, label, x0, y0 - 2, color)
    text = f"{fps:5.1f} fps  {latency_ms:4.1f} ms  {len(regions)} regions  {len(tracks)} tracks"
    cv2.rectangle(vis, (0, 0), (min(vis.shape[1], 10 + 8 * len(text)), 22), (0, 0, 0), -1)
    cv2.putText(vis, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return vis


def _lower_priority(nice: int = 5):
    """Make the calling thread yield to detection (Linux: threads have their own nice value).

    On 2 cores Taichi's worker threads and the encoder compete; the kernels
    wait at a barrier for their slowest worker, so a worker preempted by the
    encoder stalls the whole frame.  Niced, the encoder fills the idle gaps
    instead (the bounded hand-over queue still makes detection wait for it when
    it falls behind, so it cannot starve).
    """
    if os.environ.get("TEXTLOC_DEMO_NICE", "1") == "0":
        return
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), os.getpriority(os.PRIO_PROCESS, 0) + nice)
    except (AttributeError, OSError):
        pass


@dataclasses.dataclass(eq=False)
class _Result:
    frame: object
    regions: list
    tracks: list
    detect_ms: float
    latency_ms: float
    t_wall: float
    fps: float
    dropped: int
    processed: int
    texts: "dict | None" = None


class _Outputs(threading.Thread):
    """The output thread: draw, write the video, publish MJPEG and numbers, write JSON Lines."""

    def __init__(self, *, video, jsonl, server, stream_fps, jpeg_quality, source_name, t0, bag_out=None):
        super().__init__(name="textloc-output", daemon=True)
        self.q = queue.Queue(maxsize=3)
        self.video, self.jsonl, self.server, self.bag_out = video, jsonl, server, bag_out
        self.stream_dt = 1.0 / stream_fps if stream_fps else 0.0
        self.jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
        self.source_name, self.t0 = source_name, t0
        self.error = None
        self._next_stream = 0.0

    def run(self):
        _lower_priority()
        while True:
            res = self.q.get()
            if res is None:
                return
            if self.error is not None:
                continue  # keep draining so the loop never blocks; it stops on seeing the error
            try:
                self._handle(res)
            except Exception as exc:
                self.error = exc

    def _handle(self, res):
        want_stream = False
        if self.server is not None and self.server.viewers > 0:
            now = time.perf_counter()
            if now >= self._next_stream:
                want_stream = True
                self._next_stream = max(now, self._next_stream + self.stream_dt) if self.stream_dt else now
        bag = self.bag_out if res.frame.meta is not None else None
        want_drawing = bag is not None and bag.annotated_topic is not None
        vis = None
        if self.video is not None or want_stream or want_drawing:
            vis = draw_frame(res.frame.image, res.regions, res.tracks, fps=res.fps, latency_ms=res.latency_ms,
                             copy=False, texts=res.texts)
            if self.video is not None:
                self.video.write(vis)
            if want_stream:
                ok, buf = cv2.imencode(".jpg", vis, self.jpeg_params)
                if ok:
                    self.server.publish_frame(buf.tobytes())
        if bag is not None:  # (the raw message is copied, not the image drawn on above)
            bag.write(res.frame.meta, res.regions, res.tracks, res.texts, annotated=vis if want_drawing else None)
        if self.server is not None:
            self.server.publish_stats({
                "running": True, "source": self.source_name, "frame": res.frame.index, "processed": res.processed,
                "fps": round(res.fps, 2), "latency_ms": round(res.latency_ms, 2), "detect_ms": round(res.detect_ms, 2),
                "regions": len(res.regions), "tracks": len(res.tracks), "dropped": res.dropped,
                **({"texts": {str(k): t for k, (t, _) in sorted(res.texts.items())}} if res.texts else {})})
        if self.jsonl is not None:
            track_of = {t.detection: t.track_id for t in res.tracks if t.detection is not None}
            regions = []
            for i, r in enumerate(res.regions):
                d = r.to_dict()
                d["track"] = track_of.get(i)
                if res.texts is not None and d["track"] in res.texts:  # (--read) what was read in its track
                    d["text"], d["text_score"] = res.texts[d["track"]]
                regions.append(d)
            rec = {"frame": res.frame.index}
            stamp = getattr(res.frame.meta, "stamp", None)
            if stamp is not None:  # a bag's frame: its bag time (ns)
                rec["stamp"] = stamp
            rec.update({"t": round(res.frame.t_capture - self.t0, 4),
                   "latency_ms": round(res.latency_ms, 3), "detect_ms": round(res.detect_ms, 3),
                   "dropped": res.dropped, "regions": regions, "tracks": [t.to_dict() for t in res.tracks]})
            try:
                line = json.dumps(rec, allow_nan=False)  # (NaN / Infinity are not JSON)
            except ValueError:
                raise ValueError(f"frame {res.frame.index}: the result holds a number that is not finite (NaN or "
                                 "infinity), which JSON cannot hold; the model is unusable") from None
            self.jsonl.write(line + "\n")

    def put(self, res):
        self.q.put(res)


def run(source, localizer, *, tracker=None, video=None, jsonl=None, server=None, max_frames: int = 0,
        stop: "threading.Event | None" = None, stream_fps: float = 30.0, jpeg_quality: int = 75,
        report=None, report_every: float = 1.0, reader=None, bag_out=None) -> RunSummary:
    """Run the live loop on ``source`` until it ends, ``max_frames`` are done or ``stop`` is set.

    Parameters
    ----------
    source : object
        Anything with ``read() -> (ok, image)`` and ``release()`` (see
        :func:`~textloc.live.open_source`); a ``live`` attribute of True means
        newest-frame-wins.  It is released on return, whatever happens.
    localizer : TextLocalizer
    tracker : Tracker, optional
        Without one, every detection is reported as it is (no track ids).
    video : VideoOutput, optional
    jsonl : text stream, optional
        One JSON object per processed frame.
    server : LiveServer, optional
        Receives the annotated frames (only while someone watches, at most
        ``stream_fps`` a second; 0 = every frame) and the numbers.
    report : callable, optional
        Called about every ``report_every`` seconds with a dict of numbers
        (``fps``, ``latency_ms``, ``detect_ms``, ``dropped``, ...).
    reader : TrackReader, optional
        Reads the confirmed tracks (:class:`~textloc.live._reading.TrackReader`, on its own thread;
        the loop only hands it crops): their text reaches the overlay, the live view and the JSON.
    bag_out : textloc.bags.BagWriter, optional
        Gets every processed frame of a :class:`~textloc.bags.BagSource` with its results (on the
        output thread); the caller closes it (or aborts it on an error) after ``run`` returns.

    Returns
    -------
    RunSummary
        Outputs are flushed and closed (a video file is playable) before it returns.
    """
    stop = stop if stop is not None else threading.Event()
    grabber = FrameGrabber(source)
    t0 = time.perf_counter()
    outputs = _Outputs(video=video, jsonl=jsonl, server=server, stream_fps=stream_fps, jpeg_quality=jpeg_quality,
                       source_name=getattr(source, "name", type(source).__name__), t0=t0, bag_out=bag_out)
    lat_all, det_all = [], []
    win = collections.deque()  # (t_done, latency, detect) over the last second
    n = 0
    t_first = None
    next_report = None
    end = None
    fps = 0.0
    outputs.start()
    grabber.start()
    try:
        while True:
            if stop.is_set():
                end = "stopped"
                break
            if max_frames and n >= max_frames:
                end = "frame limit"
                break
            if outputs.error is not None:
                raise outputs.error
            frame = grabber.get(timeout=0.1)
            if frame is None:
                if grabber.finished:
                    end = grabber.end_reason or "end of input"
                    break
                continue
            t1 = time.perf_counter()
            regions = localizer.detect(frame.gray if frame.gray is not None else frame.image)
            t2 = time.perf_counter()
            tracks = tracker.update(regions) if tracker is not None else []
            texts = None
            if reader is not None:
                if reader.error is not None:
                    raise reader.error
                reader.submit(frame.image, regions, tracks)
                texts = reader.texts()
            t3 = time.perf_counter()
            n += 1
            if t_first is None:
                t_first = t3
                next_report = t3 + report_every
            lat, det = (t3 - frame.t_capture) * 1e3, (t2 - t1) * 1e3
            lat_all.append(lat)
            det_all.append(det)
            win.append((t3, lat, det))
            while win and win[0][0] < t3 - 1.0:
                win.popleft()
            span = t3 - win[0][0]
            fps = (len(win) - 1) / span if span > 0 else 0.0
            outputs.put(_Result(frame, regions, tracks, det, lat, t3, fps, grabber.dropped, n, texts))
            if report is not None and t3 >= next_report:
                next_report = t3 + report_every
                report({"fps": fps, "latency_ms": statistics.median(w[1] for w in win),
                        "detect_ms": statistics.median(w[2] for w in win), "frames": n, "dropped": grabber.dropped,
                        "regions": len(regions), "tracks": len(tracks)})
    except KeyboardInterrupt:
        end = "stopped"
    finally:
        grabber.stop()
        try:
            source.release()
        except Exception as exc:  # releasing a vanished camera may fail too; outputs still get closed
            print(f"textloc demo: releasing the input failed: {exc}", file=sys.stderr)
        outputs.put(None)
        outputs.join()
        if video is not None:
            video.close()
        if jsonl is not None:
            try:
                jsonl.flush()
            except OSError as exc:  # (a broken pipe: reported as the output thread's error, once)
                outputs.error = outputs.error or exc
        if server is not None:
            stats = server.stats()
            stats["running"] = False
            server.publish_stats(stats)
    if outputs.error is not None:
        raise outputs.error
    seconds = (time.perf_counter() - t_first) if t_first is not None else 0.0
    return RunSummary(frames=n, captured=grabber.captured, dropped=grabber.dropped, seconds=round(seconds, 3),
                      fps=round((n - 1) / seconds, 2) if n > 1 and seconds > 0 else 0.0,
                      latency_ms=round(float(np.median(lat_all)), 3) if lat_all else 0.0,
                      detect_ms=round(float(np.median(det_all)), 3) if det_all else 0.0,
                      end_reason=end or "stopped", reads=0 if reader is None else reader.reads)
