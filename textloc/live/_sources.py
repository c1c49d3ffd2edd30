"""Frame sources (camera, video file, image folder, synthetic scene) and the capture thread."""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import threading
import time

import cv2
import numpy as np

from .._cmdline import printable
from .._image import list_images, read_image, to_gray
from ..errors import ImageError

__all__ = ["Frame", "SynthSource", "VideoSource", "FolderSource", "open_source", "FrameGrabber"]

_SYNTH = re.compile(r"^synth:(?:(\d+)x(\d+))?(?:@(\d+(?:\.\d+)?))?$")
INPUT_HELP = ("a camera index (0, 1, ...), a video file, a folder of images, synth:[WxH][@FPS], or "
              "bag:PATH[:TOPIC][@FPS] (a ROS bag's image topic)")


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One captured frame: ``index`` counts every frame the source produced (dropped ones too).

    ``gray`` is the grey image detection runs on, converted in the capture
    thread (off the detection thread's critical path); None if ``image`` is
    not a uint8 BGR/BGRA/grey array (``detect`` then reports the problem).
    ``meta`` is the third item of a source's ``read_stamped()`` (a bag's
    :class:`textloc.bags.BagMessage`: its stamp, its raw message), else None.
    """

    index: int
    t_capture: float  # time.perf_counter() when it was read
    image: np.ndarray
    gray: "np.ndarray | None" = None
    meta: object = None  # what a source tells about the frame (a bag's: textloc.bags.BagMessage)


def _gray(img):
    """The frame in grey for detection (converted on the capture thread), or None: then detect()
    gets the frame itself and reports what is wrong with it."""
    try:
        return to_gray(img)
    except ImageError:
        return None


class SynthSource:
    """A procedural corridor: a wall with door plates and signs, a slow camera pan and a moving sign.

    Cheap by construction (a slice of a pre-rendered panorama, one pasted
    sprite and a pre-computed noise field per frame: well under 1 ms at
    640x480), so it never limits the loop it feeds.

    Parameters
    ----------
    width, height : int
        Frame size (default 640x480).
    fps : float, optional
        Pace frames like a camera at this rate (the source is then *live*:
        frames the loop is too slow for are dropped).  Default: as fast as
        they are consumed, none dropped.
    frames : int, optional
        End after this many frames (default: never).
    seed : int
        Noise seed.

    Examples
    --------
    >>> ok, img = SynthSource(320, 240).read()
    >>> ok, img.shape, img.dtype.name
    (True, (240, 320, 3), 'uint8')
    """

    def __init__(self, width: int = 640, height: int = 480, *, fps: "float | None" = None,
                 frames: "int | None" = None, seed: int = 0):
        if not (32 <= width <= 4096 and 32 <= height <= 4096):
            raise ValueError(f"synth frame size must be within 32..4096 px a side, got {width}x{height}")
        if fps is not None and not 0 < fps <= 1000:
            raise ValueError(f"synth fps must be in (0, 1000], got {fps!r}")
        self.width, self.height = int(width), int(height)
        self.fps = float(fps) if fps else None
        self.live = fps is not None
        self.name = f"synth:{width}x{height}" + (f"@{fps:g}" if fps else "")
        self._limit = frames
        self._k = 0
        self._t0 = None
        rng = np.random.default_rng(seed)
        w, h = self.width, self.height
        self._span = w // 3
        pw = w + self._span
        yy, xx = np.mgrid[0:h, 0:pw].astype(np.float32)
        wall = 150 + 25 * xx / pw + 8 * np.sin(yy / 23.0) + 6 * np.sin(xx / 57.0)
        pano = cv2.cvtColor(np.clip(wall, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        cv2.rectangle(pano, (0, int(h * 0.86)), (pw, h), (95, 100, 110), -1)  # floor
        s = h / 480.0
        signs = [("ROOM 101", 0.10, 0.20, (236, 236, 230), (30, 30, 30), 1.1),
                 ("EXIT", 0.62, 0.12, (40, 120, 40), (235, 245, 235), 1.2),
                 ("LAB 2.14", 0.80, 0.45, (230, 225, 200), (40, 40, 90), 0.9),
                 ("Dr. A. Smith", 0.30, 0.55, (200, 205, 210), (20, 20, 20), 0.8)]
        for text, fx, fy, bg, fg, scale in signs:
            self._plate(pano, text, int(fx * pw), int(fy * h), bg, fg, scale * s)
        self._pano = pano
        sprite = np.zeros((int(60 * s), int(230 * s), 3), np.uint8)
        sprite[:] = (30, 60, 160)
        self._plate(sprite, "CAFE ->", int(8 * s), int(6 * s), (30, 60, 160), (240, 240, 240), 1.0 * s, pad=0)
        self._sprite = sprite
        self._noise = [rng.integers(0, 9, (h, w, 3), dtype=np.uint8) for _ in range(4)]

    @staticmethod
    def _plate(img, text, x, y, bg, fg, scale, pad=12):
        font = cv2.FONT_HERSHEY_DUPLEX
        th = max(1, round(2 * scale))
        (tw, tht), base = cv2.getTextSize(text, font, scale, th)
        cv2.rectangle(img, (x, y), (x + tw + 2 * pad, y + tht + base + 2 * pad), bg, -1)
        cv2.putText(img, text, (x + pad, y + pad + tht), font, scale, fg, th, cv2.LINE_AA)

    def read(self):
        """``(True, frame)`` (a fresh BGR uint8 array), or ``(False, None)`` after ``frames``."""
        if self._limit is not None and self._k >= self._limit:
            return False, None
        if self.fps:
            now = time.perf_counter()
            if self._t0 is None:
                self._t0 = now
            due = self._t0 + self._k / self.fps
            if due > now:
                time.sleep(due - now)
        k = self._k
        self._k += 1
        w, h = self.width, self.height
        off = int(round(self._span * (0.5 - 0.5 * np.cos(k / 90.0))))  # slow pan back and forth
        frame = cv2.add(self._pano[:, off:off + w], self._noise[k % 4])
        sh, sw = self._sprite.shape[:2]
        sx = int((w - sw) * (0.5 + 0.45 * np.sin(k / 40.0)))
        sy = int(h * 0.845) - sh
        frame[sy:sy + sh, sx:sx + sw] = self._sprite
        return True, frame

    def release(self):
        pass


class VideoSource:
    """A camera (``live``: newest frame wins) or a video file (every frame) through ``cv2.VideoCapture``."""

    def __init__(self, spec):
        self.live = isinstance(spec, int)
        self.name = f"camera {spec}" if self.live else str(spec)
        self._cap = cv2.VideoCapture(spec)
        if not self._cap.isOpened():
            what = f"camera {spec}" if self.live else f"video file {spec!r}"
            raise OSError(f"cannot open {what} (--input takes {INPUT_HELP})")
        if self.live:
            self._cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the driver's queue would hand out stale frames
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and np.isfinite(fps) and 0 < fps <= 1000 else None

    def read(self):
        return self._cap.read()

    def release(self):
        self._cap.release()


class FolderSource:
    """The images of a folder (recursively, sorted), one BGR frame each.

    Files are read with :func:`textloc.read_image`, as ``textloc detect``
    reads them (format sniffed, pixel limit checked in the header before
    decoding, EXIF orientation ignored); a file that cannot be used is
    skipped with one line on stderr saying why.
    """

    live = False
    fps = None

    def __init__(self, path):
        self.name = str(path)
        problems = []
        self._files = list_images(path, errors=problems)
        for folder, exc in problems:  # a subfolder that cannot be listed: said, not skipped silently
            if os.path.abspath(folder) == os.path.abspath(path):
                raise OSError(f"cannot read folder {str(path)!r}: {exc.strerror or exc}")
            print(f"textloc demo: skipping unreadable folder {printable(folder)}: {exc.strerror or exc}",
                  file=sys.stderr)
        if not self._files:
            raise OSError(f"no images in folder {str(path)!r}")
        self._i = 0

    def read(self):
        while self._i < len(self._files):
            path = self._files[self._i]
            self._i += 1
            try:  # the reader of `textloc detect`: format and pixel limit checked in the header first
                img = read_image(path)
            except ImageError as exc:
                msg = str(exc)
                msg = msg[len(repr(path)) + 2 :] if msg.startswith(f"{path!r}: ") else msg
                print(f"textloc demo: skipping unreadable image {printable(path)}: {printable(' '.join(msg.split()))}",
                      file=sys.stderr)
                continue
            if img.ndim == 2:  # frames are BGR, as cv2.imread(IMREAD_COLOR) gave them
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            elif img.shape[2] == 4:
                img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
            return True, img
        return False, None

    def release(self):
        pass


def open_source(spec: str, *, realtime: bool = False):
    """The source named by ``--input``: ``0`` (camera), ``video.mp4``, ``folder/``, ``synth:[WxH][@FPS]``,
    ``bag:PATH[:TOPIC][@FPS]`` (:class:`textloc.bags.BagSource`; ``realtime``: at the bag's own pace).

    Examples
    --------
    >>> open_source("synth:320x240@30").name
    'synth:320x240@30'
    >>> open_source("synth:big")
    Traceback (most recent call last):
    ...
    ValueError: unsupported synth input, got 'synth:big' (accepted: synth:, synth:WxH, synth:WxH@FPS, synth:@FPS)
    """
    spec = str(spec)
    if spec.startswith("bag:"):
        from ..bags import BagSource, parse_bag_spec

        path, topic, fps = parse_bag_spec(spec)
        return BagSource(path, topic, fps=fps, realtime=realtime,
                         log=lambda line: print(f"textloc demo: {printable(line)}", file=sys.stderr, flush=True))
    if realtime:
        raise ValueError(f"--realtime paces a bag: it needs --input bag:..., got {spec!r}")
    if spec.startswith("synth:"):
        m = _SYNTH.match(spec)
        if not m:
            raise ValueError(f"unsupported synth input, got {spec!r} (accepted: synth:, synth:WxH, synth:WxH@FPS, synth:@FPS)")
        w, h, fps = m.groups()
        return SynthSource(int(w or 640), int(h or 480), fps=float(fps) if fps else None)
    if spec.isdigit():
        return VideoSource(int(spec))
    if os.path.isdir(spec):
        return FolderSource(spec)
    if os.path.isfile(spec):
        return VideoSource(spec)
    raise OSError(f"no such input {spec!r} (--input takes {INPUT_HELP})")


class FrameGrabber:
    """Read a source in its own thread and hand over frames one at a time, never a backlog.

    With a *live* source (a camera, a paced synthetic scene) the newest frame
    wins: a frame not taken before the next one arrives is dropped and
    counted.  Otherwise (files, folders) the reader waits for the consumer:
    every frame is processed, with at most one read ahead.

    Attributes
    ----------
    captured, dropped : int
        Frames read, and frames replaced before anyone took them.
    end_reason : str or None
        Why capture ended: ``"end of input"``, ``"camera disconnected"``, or
        ``"input failed: ..."`` when the source raised.
    """

    def __init__(self, source, *, drop: "bool | None" = None):
        self.source = source
        self.drop = bool(getattr(source, "live", False)) if drop is None else bool(drop)
        self.captured = 0
        self.dropped = 0
        self.end_reason = None
        self._slot = None
        self._cond = threading.Condition()
        self._stop = False
        self._done = False
        self._thread = threading.Thread(target=self._run, name="textloc-capture", daemon=True)

    def start(self) -> "FrameGrabber":
        self._thread.start()
        return self

    def _run(self):
        reason = "end of input"
        stamped = getattr(self.source, "read_stamped", None)  # (ok, image, meta): a bag's frames
        if getattr(self.source, "yields_to_detection", False):  # (a bag: decoding is not latency-critical)
            from ._loop import _lower_priority  # (TEXTLOC_DEMO_NICE=0 turns it off)

            _lower_priority()
        try:
            while True:
                with self._cond:
                    if not self.drop:
                        self._cond.wait_for(lambda: self._slot is None or self._stop)
                    if self._stop:
                        reason = None
                        break
                meta = None
                if stamped is not None:
                    ok, img, meta = stamped()
                else:
                    ok, img = self.source.read()
                if not ok or img is None:
                    reason = "camera disconnected" if getattr(self.source, "live", False) else "end of input"
                    break
                t = time.perf_counter()
                frame = Frame(self.captured, t, img, _gray(img), meta)
                with self._cond:
                    self.captured += 1
                    if self._slot is not None:
                        self.dropped += 1
                    self._slot = frame
                    self._cond.notify_all()
        except Exception as exc:  # a camera unplugged mid-read, a decoder error...
            reason = f"input failed: {type(exc).__name__}: {exc}"
        finally:
            with self._cond:
                if self.end_reason is None:
                    self.end_reason = reason
                self._done = True
                self._cond.notify_all()

    def get(self, timeout: "float | None" = None) -> "Frame | None":
        """The next (newest) frame; None when capture has ended (see ``end_reason``) or on timeout."""
        with self._cond:
            self._cond.wait_for(lambda: self._slot is not None or self._done, timeout)
            frame, self._slot = self._slot, None
            self._cond.notify_all()
            return frame

    @property
    def finished(self) -> bool:
        """Capture ended and every captured frame was taken."""
        with self._cond:
            return self._done and self._slot is None

    def stop(self, timeout: float = 2.0):
        """Stop reading (the source is released by the thread's owner, after this)."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout)
