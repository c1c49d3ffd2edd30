"""Frames of a bag's image topic: decoding, the demo's source, the units of ``textloc detect``."""

from __future__ import annotations

import collections
import dataclasses
import os
import re
import threading
import time

import cv2
import numpy as np

from .. import _image
from ..errors import ImageError, ImageTooLargeError
from ._common import _ACCEPTED, COMPRESSED, RAW_ENCODINGS, BagDamaged, BagError, _typestore, parse_bag_spec
from ._storage import BagMessage, BagReader

def decode_frame(msg: BagMessage, *, ros1: bool, max_pixels=None):
    """``(image, header)``: the frame of an Image or CompressedImage message as BGR (grey for
    mono8 and grey JPEG/PNG) uint8, and its header ``(sec, nanosec, frame_id, seq)``.

    Raises :class:`~textloc.errors.ImageError` (or its :class:`~textloc.errors.ImageTooLargeError`)
    naming what was received and what is accepted.
    """
    max_pixels = _image.MAX_FILE_PIXELS if max_pixels is None else max_pixels
    ts = _typestore(ros1)
    limit = 8 * int(max_pixels) + (1 << 20)
    if len(msg.raw) > limit:
        raise ImageTooLargeError(f"a message of {len(msg.raw)} bytes, more than {limit} for the pixel limit "
                                 f"{max_pixels}")
    try:
        m = ts.deserialize_ros1(msg.raw, msg.msgtype) if ros1 else ts.deserialize_cdr(msg.raw, msg.msgtype)
    except Exception as exc:
        raise ImageError(f"cannot deserialize the {msg.msgtype} message ({type(exc).__name__}: {exc})") from None
    h = m.header
    header = (int(h.stamp.sec), int(h.stamp.nanosec), str(h.frame_id), int(getattr(h, "seq", 0)))
    if msg.msgtype == COMPRESSED:
        fmt = str(m.format)
        low = fmt.lower()
        if "compresseddepth" in low or re.match(r"\s*(16u|16s|32f|64f|mono16|bgr16|rgb16|bgra16|rgba16)", low):
            raise ImageError(f"unsupported CompressedImage format {fmt!r}: 16-bit / depth images are not "
                             "supported (accepted: 8-bit JPEG, PNG...: 'jpeg', 'png', 'bgr8; jpeg compressed bgr8')")
        img = _image.decode_image(bytes(m.data), max_pixels=max_pixels, name=f"CompressedImage ({fmt or 'no format'})")
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        return img, header
    enc = str(m.encoding)
    if enc not in RAW_ENCODINGS:
        if re.search(r"16|32|64", enc):
            raise ImageError(f"unsupported encoding {enc!r}: 16-bit and wider images (depth, mono16...) are not "
                             f"supported (accepted: {_ACCEPTED})")
        raise ImageError(f"unsupported encoding {enc!r} (accepted: {_ACCEPTED})")
    ch, conv = RAW_ENCODINGS[enc]
    hgt, wid, step = int(m.height), int(m.width), int(m.step)
    if hgt < 1 or wid < 1:
        raise ImageError(f"an empty image, got {wid} x {hgt} pixels")
    if hgt * wid > max_pixels or max(hgt, wid) > _image.MAX_SIDE:
        raise ImageTooLargeError(f"{wid} x {hgt} = {wid * hgt} pixels, more than the image pixel limit {max_pixels} "
                                 f"(sides <= {_image.MAX_SIDE})")
    data = np.asarray(m.data)
    if step < wid * ch or data.size < step * hgt:
        raise ImageError(f"{enc} image of {wid} x {hgt} with step {step} needs step >= {wid * ch} and "
                         f"{step * hgt} bytes of data, got {data.size}")
    rows = data[: step * hgt].reshape(hgt, step)[:, : wid * ch]
    if ch == 1:
        return np.array(rows, order="C"), header
    pix = rows.reshape(hgt, wid, ch)
    if conv is None:
        return np.array(pix, order="C"), header
    return cv2.cvtColor(np.ascontiguousarray(pix), conv), header


def frame_name(path, topic, stamp) -> str:
    """The name a frame is shown under: ``PATH:TOPIC@STAMP`` (bag time, nanoseconds).

    >>> frame_name("run.bag", "/camera/image_raw", 1700000000033333333)
    'run.bag:/camera/image_raw@1700000000033333333'
    """
    return f"{path}:{topic}@{stamp}"


class BagSource:
    """The frames of one image topic of a bag, as a source of :func:`textloc.live.run`.

    Parameters
    ----------
    path : str
        A ROS 1 ``.bag``, a ROS 2 bag folder, or its ``.db3`` / ``.mcap`` file.
    topic : str, optional
        The image topic (default: the bag's only one; several: :class:`BagError` listing them).
    fps : float, optional
        Hand out at most this many frames a second. Default: as fast as they are taken.
    realtime : bool
        Hand out each frame when its bag time comes, relative to the first (the recorded pace).
    max_pixels : int, optional
        Frames with more pixels are refused (default :data:`textloc._image.MAX_FILE_PIXELS`).
    log : callable
        Called with one line for each message that is not a usable frame (default: printed on stderr).

    A bag is a recording, not a camera (``live`` is False): even when paced, no frame is ever dropped;
    a loop slower than the pace falls behind. ``read()`` gives ``(True, image)`` per usable frame;
    ``read_stamped()`` also the :class:`BagMessage`; at the end of the topic ``(False, None)``, or
    :class:`BagDamaged` once the frames before the damage of a cut bag have been read.
    """

    live = False
    yields_to_detection = True  # (FrameGrabber reads it on a niced thread: decoding fills detection's gaps)

    def __init__(self, path, topic=None, *, fps=None, realtime=False, max_pixels=None, log=None):
        if fps is not None and not 0 < fps <= 1000:
            raise BagError(f"bag fps must be in (0, 1000], got {fps!r}")
        if fps is not None and realtime:
            raise BagError("give a bag either a rate (@RATE) or realtime pacing, not both")
        self.reader = BagReader(path)
        try:
            self.topic = self.reader.resolve_topic(topic)
        except BaseException:
            self.reader.close()
            raise
        self.path = str(path)
        self.ros1 = self.reader.ros1
        self.format = self.reader.format
        self.msgtype = self.reader.topics[self.topic][0]
        self.name = f"bag:{self.path}:{self.topic}" + (f"@{fps:g}" if fps else "") + (" (realtime)" if realtime else "")
        self.rate, self.realtime = (float(fps) if fps else None), bool(realtime)
        self.fps = None  # the recorded frame rate, known once two frames are read (set then)
        self.max_pixels = max_pixels
        self.skipped = 0
        self.frames = 0
        self._log = log
        self._it = self.reader.messages(self.topic)
        self._t0 = self._s0 = None
        self._first_stamp = None
        self._lock = threading.Lock()
        self._kept = None  # collections.deque of (BagMessage, usable) while a BagWriter follows this source
        self._flush = None  # the writer's: writes the unusable messages that head the deque
        self._wake = threading.Event()  # set by release(): a paced read stops waiting
        if self.reader.note:
            self._say(self.reader.note)

    def _say(self, line):
        if self._log is not None:
            self._log(line)
        else:
            import sys

            from ._cmdline import printable

            print(f"textloc: {printable(line)}", file=sys.stderr, flush=True)

    def keep_messages(self, flush=None):
        """Keep every message read (usable or not) until :meth:`take` hands it on (for :class:`BagWriter`).

        ``flush`` is called (on the reading thread) when many unusable messages wait with no frame
        among them, so that a long run of them (a whole depth topic...) is not held in memory."""
        with self._lock:
            if self._kept is None:
                self._kept = collections.deque()
            self._flush = flush

    def take(self, upto: "BagMessage | None" = None, *, unusable_only: bool = False) -> list:
        """The kept ``(message, usable)`` pairs up to and including ``upto`` (all with None), in bag
        order; with ``unusable_only``, the unusable messages at the head only."""
        out = []
        with self._lock:
            if self._kept is None:
                return out
            while self._kept:
                if unusable_only and self._kept[0][1]:
                    break
                item = self._kept.popleft()
                out.append(item)
                if upto is not None and item[0] is upto:
                    break
        return out

    def read_stamped(self):
        """``(True, image, message)`` for the next usable frame, ``(False, None, None)`` at the end."""
        while True:
            try:
                msg = next(self._it)
            except StopIteration:
                return False, None, None
            try:
                img, header = decode_frame(msg, ros1=self.ros1, max_pixels=self.max_pixels)
            except ImageError as exc:
                self.skipped += 1
                flush = None
                with self._lock:
                    if self._kept is not None:
                        self._kept.append((msg, False))
                        if len(self._kept) > 16 and not any(usable for _, usable in self._kept):
                            flush = self._flush
                if flush is not None:
                    flush()
                self._say(f"skipping {frame_name(self.path, self.topic, msg.stamp)} (message {msg.seq}): "
                          f"{' '.join(str(exc).split())}")
                continue
            msg = dataclasses.replace(msg, header=header)
            with self._lock:
                if self._kept is not None:
                    self._kept.append((msg, True))
            self._pace(msg.stamp)
            self.frames += 1
            if self._first_stamp is None:
                self._first_stamp = msg.stamp
            elif msg.stamp > self._first_stamp:
                self.fps = (self.frames - 1) / ((msg.stamp - self._first_stamp) / 1e9)
            return True, img, msg

    def _pace(self, stamp):
        if not (self.rate or self.realtime):
            return
        now = time.perf_counter()
        if self._t0 is None:
            self._t0, self._s0, self._k = now, stamp, 0
        due = self._t0 + (self._k / self.rate if self.rate else max(0, stamp - self._s0) / 1e9)
        self._k += 1
        if due > now:
            self._wake.wait(due - now)

    def read(self):
        ok, img, _msg = self.read_stamped()
        return ok, img

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def release(self):
        self._wake.set()
        try:
            self._it.close()
        except ValueError:  # (being read by the capture thread: it ends with the reader)
            pass
        self.reader.close()


@dataclasses.dataclass(frozen=True)
class DetectUnit:
    """One frame of a bag for ``textloc detect``: ``shown`` (``PATH:TOPIC@STAMP``), ``file_name``
    (what ``--draw`` / ``--crops`` name its files after) and ``load()`` -> ``(image, (w, h))``, which
    raises the frame's problem (an unusable message, or the damage that ended a cut bag)."""

    shown: str
    file_name: str
    load: object


class _Raise:
    def __init__(self, exc):
        self.exc = exc

    def __call__(self):
        raise self.exc


class _Decode:
    def __init__(self, msg, ros1, max_pixels):
        self.msg, self.ros1, self.max_pixels = msg, ros1, max_pixels

    def __call__(self):
        img, _header = decode_frame(self.msg, ros1=self.ros1, max_pixels=self.max_pixels)
        return img, (int(img.shape[1]), int(img.shape[0]))


def is_bag_spec(text) -> bool:
    """Whether a ``textloc detect`` input names a bag (``bag:...``)."""
    return isinstance(text, str) and text.startswith("bag:")


def open_for_detect(spec: str):
    """``(reader, path, topic)`` of a ``bag:PATH[:TOPIC]`` input, checked before any work: raises
    :class:`ExtraUnavailable` without rosbags, :class:`BagError` for a bag or topic that cannot be
    used (several image topics: listed)."""
    path, topic, rate = parse_bag_spec(spec)
    if rate is not None:
        raise BagError(f"textloc detect reads every frame as fast as it can: no @RATE, got {spec!r}")
    reader = BagReader(path)
    try:
        topic = reader.resolve_topic(topic)
    except BaseException:
        reader.close()
        raise
    return reader, path, topic


def detect_units(reader: BagReader, path: str, topic: str, *, done=None, max_pixels=None, on_skip=None):
    """The :class:`DetectUnit` of every message of ``topic``, in bag order, read as they are asked
    for (decoding is the unit's ``load``, done on the caller's decode threads). A cut or damaged bag
    ends with one unit named ``PATH:TOPIC`` whose ``load`` raises :class:`BagDamaged`.
    ``done`` (a Counter of names already written, ``--resume``): those frames are skipped, and
    ``on_skip(n)`` told how many at the end."""
    stem = os.path.basename(os.path.normpath(path)) or "bag"
    stem = re.sub(r"[^\w.-]+", "_", f"{stem}_{topic.strip('/')}")
    skipped = 0
    try:
        for msg in reader.messages(topic):
            shown = frame_name(path, topic, msg.stamp)
            if done is not None and done[shown] > 0:
                done[shown] -= 1
                skipped += 1
                continue
            yield DetectUnit(shown, f"{stem}_{msg.stamp}.png", _Decode(msg, reader.ros1, max_pixels))
    except BagDamaged as exc:
        yield DetectUnit(f"{path}:{topic}", f"{stem}.png", _Raise(exc))
    finally:
        reader.close()
        if on_skip is not None and skipped:
            on_skip(skipped)
