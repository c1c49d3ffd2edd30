"""ROS bags: camera frames in, text detections out (``bag:PATH[:TOPIC]`` inputs, ``--bag-out``).

Reads ROS 1 bags (``.bag``) and ROS 2 bags (a folder with ``metadata.yaml`` and ``.db3`` or
``.mcap`` storage, or the storage file itself) through the pure-Python ``rosbags`` package, the
optional extra ``ros`` (:data:`ROS_INSTALL`); without it, :func:`open_bag` raises
:class:`~textloc.batch.ExtraUnavailable` naming the install command.

* Frames: ``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8 and their 8UC1/8UC3/8UC4 aliases)
  and ``sensor_msgs/CompressedImage`` (JPEG, PNG...: decoded as :func:`textloc.read_image` decodes
  files, the pixel limit checked in the header first). 16-bit images (depth, mono16) and other
  encodings are refused with one line naming what was received and what is accepted; so is a
  message of more than :data:`textloc._image.MAX_FILE_PIXELS` pixels (checked before its pixels are
  touched). A refused message is one line; the rest of the bag is read.
* Damaged bags: a bag that ``rosbags`` cannot open because it is cut short (a copy that stopped, a
  recorder killed before it wrote the index) is read record by record up to the cut (ROS 1 and MCAP
  by their record structure, SQLite by its pages), then :class:`BagDamaged` says where it ends
  and how many frames were read.
* Results: :class:`BagWriter` writes a bag of the input's format holding the image topic copied
  byte for byte (every message, in order, with its bag time) and ``vision_msgs/Detection2DArray``
  results stamped with each frame's header, written at the frame's bag time; the message types
  are registered from their ``.msg`` definitions (:data:`VISION_MSGS_ROS2`,
  :data:`VISION_MSGS_ROS1`). The bag is written under a temporary name beside ``OUT`` and renamed
  when complete: ``OUT`` is never half-written.

Examples
--------
>>> parse_bag_spec("bag:run.bag:/camera/image_raw")
('run.bag', '/camera/image_raw', None)
>>> parse_bag_spec("bag:run.bag@30")
('run.bag', None, 30.0)
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import re
import shutil
import struct
import tempfile
import threading
import time

import cv2
import numpy as np

from . import _image
from .batch import ExtraUnavailable
from .errors import ImageError, ImageTooLargeError, TextlocError

__all__ = ["ROS_INSTALL", "BagError", "BagDamaged", "BagMessage", "BagReader", "BagSource", "BagWriter", "open_bag",
           "parse_bag_spec", "decode_frame", "frame_name", "RAW_ENCODINGS", "DEFAULT_RESULT_TOPIC",
           "DEFAULT_ANNOTATED_TOPIC", "VISION_MSGS_ROS1", "VISION_MSGS_ROS2", "IMAGE", "COMPRESSED", "DetectUnit",
           "is_bag_spec", "open_for_detect", "detect_units"]

#: What ``bag:`` inputs and ``--bag-out`` need (the ``ros`` extra of pyproject.toml).
ROS_INSTALL = "pip install '.[ros]'"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
DEFAULT_RESULT_TOPIC = "/textloc/detections"
DEFAULT_ANNOTATED_TOPIC = "/textloc/annotated/compressed"
#: ``Image.encoding`` -> (channels, cv2 conversion to BGR or None)
RAW_ENCODINGS = {"mono8": (1, None), "8UC1": (1, None), "bgr8": (3, None), "8UC3": (3, None),
                 "rgb8": (3, cv2.COLOR_RGB2BGR), "bgra8": (4, cv2.COLOR_BGRA2BGR), "8UC4": (4, cv2.COLOR_BGRA2BGR),
                 "rgba8": (4, cv2.COLOR_RGBA2BGR)}
_ACCEPTED = ", ".join(RAW_ENCODINGS)
_SPEC_RATE = re.compile(r"@(\d+(?:\.\d+)?)$")

# vision_msgs 4.1 (ROS 2 Humble and later): the text can go in the hypothesis' string class_id
VISION_MSGS_ROS2 = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
                                                "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}
# vision_msgs 0.0.2 (ROS 1 Noetic): the hypothesis id is an int64, so the text goes to a sibling topic
VISION_MSGS_ROS1 = {
    "vision_msgs/msg/BoundingBox2D": "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox2D bbox\nsensor_msgs/Image source_img\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}


class BagError(TextlocError, ValueError):
    """A bag that cannot be used: missing, not a bag, no such topic, several image topics..."""


class BagDamaged(TextlocError, OSError):
    """A bag cut short or damaged: the frames before the damage were read (``frames``)."""

    def __init__(self, message, frames=0):
        super().__init__(message)
        self.frames = frames


def _rosbags():
    try:
        import rosbags.rosbag1  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise ExtraUnavailable(f"reading ROS bags needs the rosbags package; install it with: {ROS_INSTALL}") from None
    return rosbags


def parse_bag_spec(spec: str):
    """``bag:PATH[:TOPIC][@RATE]`` -> ``(path, topic or None, rate or None)``.

    The topic is what follows the last ``:`` when the text before it names an existing file or
    folder, or when it starts with ``/``; a topic without the leading ``/`` gets one.
    """
    spec = str(spec)
    if not spec.startswith("bag:"):
        raise BagError(f"a bag input starts with 'bag:', got {spec!r} (accepted: bag:PATH, bag:PATH:TOPIC)")
    rest, rate = spec[4:], None
    m = _SPEC_RATE.search(rest)
    if m and not os.path.exists(rest):
        rate = float(m.group(1))
        if not 0 < rate <= 1000:
            raise BagError(f"bag rate must be in (0, 1000] frames/s, got {m.group(1)!r}")
        rest = rest[: m.start()]
    path, topic = rest, None
    if not os.path.exists(rest) and ":" in rest:
        head, _, tail = rest.rpartition(":")
        if head and tail and (os.path.exists(head) or tail.startswith("/")):
            path, topic = head, tail if tail.startswith("/") else "/" + tail
    if not path:
        raise BagError(f"no bag path in {spec!r} (accepted: bag:PATH, bag:PATH:TOPIC)")
    return path, topic, rate


# ---------------------------------------------------------------------------------------- reading
@dataclasses.dataclass(frozen=True)
class _Conn:
    """What the output bag needs to copy a topic: its type, definition, hash and transport details."""

    topic: str
    msgtype: str
    msgdef: str = ""
    digest: str = ""
    callerid: "str | None" = None  # ROS 1
    latching: "int | None" = None  # ROS 1
    qos: tuple = ()  # ROS 2 offered QoS profiles (rosbags Qos objects)


@dataclasses.dataclass(frozen=True, eq=False)
class BagMessage:
    """One message of the image topic as stored: ``stamp`` is its bag (log) time in nanoseconds,
    ``seq`` its position among the topic's messages (0-based), ``raw`` its serialized bytes."""

    topic: str
    msgtype: str
    stamp: int
    seq: int
    raw: bytes
    header: "tuple | None" = None  # (sec, nanosec, frame_id, seq) of the image's std_msgs/Header once decoded


class _Cut(Exception):
    def __init__(self, offset, why="the file ends inside a record"):
        super().__init__(f"at byte {offset}: {why}")
        self.offset = offset


def _ros1_fields(buf: bytes) -> dict:
    out, pos, n = {}, 0, len(buf)
    while pos + 4 <= n:
        (size,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if pos + size > n:
            raise ValueError("header field overruns its header")
        name, sep, value = buf[pos : pos + size].partition(b"=")
        if not sep:
            raise ValueError("header field without '='")
        out[name.decode("latin-1")] = value
        pos += size
    return out


def _ros1_records(buf: bytes, base: int, partial: bool):
    """The (fields, data) records in ``buf``; with ``partial``, stop quietly at an incomplete one."""
    pos, n = 0, len(buf)
    while pos < n:
        if pos + 4 > n:
            break
        (hlen,) = struct.unpack_from("<I", buf, pos)
        if pos + 8 + hlen > n:
            break
        fields = _ros1_fields(buf[pos + 4 : pos + 4 + hlen])
        (dlen,) = struct.unpack_from("<I", buf, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > n:
            break
        yield fields, buf[start : start + dlen]
        pos = start + dlen
    if pos < n and not partial:
        raise _Cut(base + pos, "a chunk ends inside a record")


def _ros1_scan(path):
    """Every connection and message of a ROS 1 bag, record by record, without its index:
    ``("conn", id, _Conn)`` and ``("msg", id, stamp, raw)``; raises :class:`_Cut` where it ends early."""
    import bz2

    import lz4.frame

    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(13) != b"#ROSBAG V2.0\n":
            raise _Cut(0, "not a ROS 1 bag (no '#ROSBAG V2.0' line)")
        while True:
            pos = f.tell()
            if pos == size:
                return
            head = f.read(4)
            if len(head) < 4:
                raise _Cut(pos)
            (hlen,) = struct.unpack("<I", head)
            if hlen > 1 << 24:
                raise _Cut(pos, f"record header of {hlen} bytes: damaged")
            hdr = f.read(hlen)
            dl = f.read(4)
            if len(hdr) < hlen or len(dl) < 4:
                raise _Cut(pos)
            try:
                fields = _ros1_fields(hdr)
            except ValueError as exc:
                raise _Cut(pos, f"damaged record header ({exc})") from None
            (dlen,) = struct.unpack("<I", dl)
            op = fields.get("op", b"\x00")[:1]
            if op == b"\x05":  # chunk: connections and messages inside
                comp = fields.get("compression", b"none").decode("latin-1")
                data = f.read(dlen)
                cut = len(data) < dlen
                if cut and comp != "none":
                    raise _Cut(pos, f"the file ends inside a {comp}-compressed chunk")
                if comp == "bz2":
                    data = bz2.decompress(data)
                elif comp == "lz4":
                    data = lz4.frame.decompress(data)
                elif comp != "none":
                    raise _Cut(pos, f"unsupported chunk compression {comp!r}")
                for rf, rd in _ros1_records(data, f.tell() - len(data), partial=cut):
                    yield from _ros1_event(rf, rd)
                if cut:
                    raise _Cut(pos, "the file ends inside a chunk")
            elif op == b"\x07":  # a connection record of the index section
                data = f.read(dlen)
                if len(data) < dlen:
                    raise _Cut(pos)
                yield from _ros1_event(fields, data)
            else:
                if pos + 8 + hlen + dlen > size:
                    raise _Cut(pos)
                f.seek(dlen, os.SEEK_CUR)


def _ros1_event(fields, data):
    from rosbags.typesys.msg import normalize_msgtype

    op = fields.get("op", b"\x00")[:1]
    if op == b"\x07":
        conn = struct.unpack("<I", fields["conn"])[0]
        d = _ros1_fields(data)
        topic = d.get("topic", fields.get("topic", b"")).decode()
        latching = d.get("latching")
        yield ("conn", conn, _Conn("/" + topic.lstrip("/"), normalize_msgtype(d["type"].decode()),
                                   d.get("message_definition", b"").decode(), d.get("md5sum", b"").decode(),
                                   d["callerid"].decode() if "callerid" in d else None,
                                   int(latching) if latching not in (None, b"") else None))
    elif op == b"\x02":
        conn = struct.unpack("<I", fields["conn"])[0]
        sec, nsec = struct.unpack("<II", fields["time"])
        yield ("msg", conn, sec * 1_000_000_000 + nsec, data)


def _mcap_scan(path):
    """Every schema, channel and message of an MCAP file, record by record, without its summary:
    ``("conn", id, _Conn)`` and ``("msg", id, stamp, raw)``; raises :class:`_Cut` where it ends early."""
    import lz4.frame

    size = os.path.getsize(path)
    schemas = {}

    def records(buf, base, partial):
        pos, n = 0, len(buf)
        while pos < n:
            if pos + 9 > n:
                break
            op, ln = buf[pos], struct.unpack_from("<Q", buf, pos + 1)[0]
            if pos + 9 + ln > n:
                break
            yield op, buf[pos + 9 : pos + 9 + ln]
            pos += 9 + ln
        if pos < n and not partial:
            raise _Cut(base + pos, "a chunk ends inside a record")

    def string(b, p):
        (n,) = struct.unpack_from("<I", b, p)
        return b[p + 4 : p + 4 + n].decode(), p + 4 + n

    def events(op, rec):
        if op == 0x03:  # schema
            sid = struct.unpack_from("<H", rec)[0]
            name, p = string(rec, 2)
            _enc, p = string(rec, p)
            (n,) = struct.unpack_from("<I", rec, p)
            schemas[sid] = (name, rec[p + 4 : p + 4 + n].decode())
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", rec)
            topic, p = string(rec, 4)
            name, msgdef = schemas.get(sid, ("", ""))
            yield ("conn", cid, _Conn(topic, name, msgdef))
        elif op == 0x05:  # message
            cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", rec)
            yield ("msg", cid, log_time, rec[22:])

    with open(path, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise _Cut(0, "not an MCAP file (bad magic)")
        while True:
            pos = f.tell()
            if pos == size:
                raise _Cut(pos, "the file ends without its footer")
            head = f.read(9)
            if len(head) < 9:
                raise _Cut(pos)
            op, ln = head[0], struct.unpack_from("<Q", head, 1)[0]
            if op in (0x02, 0x0F):  # footer, data end: the data section is complete
                return
            if pos + 9 + ln > size and op != 0x06:
                raise _Cut(pos)
            if op == 0x06:  # chunk
                rec = f.read(ln)
                cut = len(rec) < ln
                if len(rec) < 32:
                    raise _Cut(pos)
                usize = struct.unpack_from("<Q", rec, 16)[0]
                comp, p = string(rec, 28)
                (clen,) = struct.unpack_from("<Q", rec, p)
                data = rec[p + 8 : p + 8 + clen]
                if len(data) < clen and comp:
                    raise _Cut(pos, f"the file ends inside a {comp}-compressed chunk")
                if comp == "lz4":
                    data = lz4.frame.decompress(data)
                elif comp == "zstd":
                    try:
                        from compression import zstd
                    except ImportError:
                        from backports import zstd
                    data = zstd.decompress(data, )
                elif comp:
                    raise _Cut(pos, f"unsupported chunk compression {comp!r}")
                if len(data) > usize:
                    raise _Cut(pos, "a chunk larger than it says")
                for rop, r in records(data, pos, partial=cut or len(data) < clen):
                    yield from events(rop, r)
                if cut:
                    raise _Cut(pos, "the file ends inside a chunk")
            elif op in (0x03, 0x04, 0x05):
                yield from events(op, f.read(ln))
            else:
                f.seek(ln, os.SEEK_CUR)


def _sqlite_scan(path):
    """The topics and messages of a ROS 2 SQLite storage file cut short, in insertion order, up to
    the first page that is missing: the file's own page count is replaced by the pages present (a
    read-only view through an apsw VFS; the file is not changed)."""
    import apsw

    class _File(apsw.VFSFile):
        def xRead(self, amount, offset):
            data = super().xRead(amount, offset)
            if offset <= 28 and offset + len(data) >= 32 and offset == 0:
                page = struct.unpack(">H", data[16:18])[0]
                page = 65536 if page == 1 else page
                pages = self.xFileSize() // page if page else 0
                data = data[:28] + struct.pack(">I", pages) + data[32:]
            return data

    class _VFS(apsw.VFS):
        def __init__(self, name):
            super().__init__(name, "")

        def xOpen(self, name, flags):
            return _File("", name, flags)

    name = f"textloc-cut-{id(path)}-{threading.get_ident()}"
    vfs = _VFS(name)
    con = None
    try:
        try:
            uri = "file:" + os.path.abspath(path).replace("?", "%3f").replace("#", "%23") + "?mode=ro"
            con = apsw.Connection(uri, flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI, vfs=name)
            rows = list(con.execute("SELECT id, name, type FROM topics"))
        except apsw.Error as exc:
            raise _Cut(0, f"the topics cannot be read ({exc})") from None
        for tid, topic, msgtype in rows:
            yield ("conn", tid, _Conn(topic, msgtype))
        last = 0
        try:
            for mid, tid, stamp, data in con.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"):
                last = mid
                yield ("msg", tid, stamp, bytes(data))
        except apsw.Error as exc:
            raise _Cut(os.path.getsize(path), f"message row {last + 1} cannot be read ({exc})") from None
        raise _Cut(os.path.getsize(path), "the file is cut short")
    finally:
        if con is not None:
            con.close()
        vfs.unregister()


class BagReader:
    """A ROS 1 or ROS 2 bag opened for reading the messages of one topic at a time.

    Attributes
    ----------
    path : str
        As given.
    format : str
        ``"ros1"``, ``"sqlite3"`` or ``"mcap"``.
    topics : dict
        ``{topic: (msgtype, count or None)}``.
    damaged : str or None
        Why ``rosbags`` could not open the bag, when it is being read record by record instead.
    """

    def __init__(self, path):
        _rosbags()
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        self.path = str(path)
        p = os.fspath(path)
        if not os.path.exists(p):
            raise BagError(f"no such bag {self.path!r} (accepted: a ROS 1 .bag file, a ROS 2 bag folder, "
                           "or its .db3 / .mcap file)")
        self.note = None
        self._storage = p
        if os.path.isdir(p):
            if not os.path.exists(os.path.join(p, "metadata.yaml")):  # a recording that was not closed
                files = sorted(f for f in os.listdir(p) if f.endswith((".db3", ".mcap")))
                if len(files) != 1:
                    raise BagError(f"{self.path!r} is not a ROS 2 bag: no metadata.yaml and "
                                   f"{len(files) or 'no'} .db3/.mcap files in it (accepted: a bag folder, or its storage file)")
                self._storage = os.path.join(p, files[0])
                self.note = f"no metadata.yaml in {self.path!r} (the recording was not closed?): reading {files[0]} itself"
        if os.path.isdir(self._storage):
            self.format = _storage_of_folder(self._storage)
        else:
            ext = os.path.splitext(self._storage)[1].lower()
            self.format = {".bag": "ros1", ".db3": "sqlite3", ".mcap": "mcap"}.get(ext)
        if self.format is None:
            raise BagError(f"not a bag: {self.path!r} (accepted: a ROS 1 .bag file, a ROS 2 bag folder, "
                           "or its .db3 / .mcap file)")
        self.ros1 = self.format == "ros1"
        self.damaged = None
        self._reader = None
        self._conns = {}  # id -> _Conn
        try:
            reader = (Reader1 if self.ros1 else Reader2)(self._storage)
            reader.open()
        except Exception as exc:  # rosbags refuses it: a bag cut short, or not a bag at all
            if isinstance(exc, PermissionError):
                raise BagError(f"cannot read bag {self.path!r}: {exc.strerror or exc}") from None
            self.damaged = " ".join(str(exc).split()) or type(exc).__name__
            self._scan_connections()
        else:
            self._reader = reader
            for c in reader.connections:
                ext_ = c.ext
                self._conns[c.id] = _Conn(c.topic, c.msgtype, c.msgdef.data if c.msgdef.data else "", c.digest or "",
                                          getattr(ext_, "callerid", None), getattr(ext_, "latching", None),
                                          tuple(getattr(ext_, "offered_qos_profiles", ()) or ()))
        self.topics = {}
        counts = {}
        if self._reader is not None:
            for c in self._reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        for c in self._conns.values():
            self.topics.setdefault(c.topic, (c.msgtype, counts.get(c.topic)))

    def _scanner(self):
        scan = {"ros1": _ros1_scan, "mcap": _mcap_scan, "sqlite3": _sqlite_scan}[self.format]
        if not os.path.isdir(self._storage):
            return scan(self._storage)
        return _chain(scan(f) for f in _storage_files(self._storage, self.format))

    def _scan_connections(self):
        try:
            for ev in self._scanner():
                if ev[0] == "conn":
                    self._conns.setdefault(ev[1], ev[2])
        except _Cut as cut:
            if not self._conns:
                raise BagError(f"cannot read bag {self.path!r}: {self.damaged}; reading it record by record "
                               f"found no topic ({cut})") from None
        except Exception as exc:
            raise BagError(f"cannot read bag {self.path!r}: {self.damaged} ({type(exc).__name__}: {exc})") from None

    def image_topics(self) -> dict:
        """``{topic: (msgtype, count)}`` of the Image and CompressedImage topics."""
        return {t: v for t, v in self.topics.items() if v[0] in (IMAGE, COMPRESSED)}

    def describe_topics(self, only_images=True) -> str:
        topics = self.image_topics() if only_images else self.topics
        return "; ".join(f"{t} ({v[0]}" + (f", {v[1]} messages)" if v[1] is not None else ")")
                         for t, v in sorted(topics.items())) or "none"

    def resolve_topic(self, topic=None) -> str:
        """``topic`` checked (an image topic of the bag), or the bag's only image topic."""
        images = self.image_topics()
        if topic is None:
            if len(images) == 1:
                return next(iter(images))
            if not images:
                raise BagError(f"bag {self.path!r} has no sensor_msgs/Image or CompressedImage topic "
                               f"(its topics: {self.describe_topics(False)})")
            raise BagError(f"bag {self.path!r} has {len(images)} image topics; choose one with "
                           f"bag:{self.path}:TOPIC (image topics: {self.describe_topics()})")
        if topic not in self.topics:
            raise BagError(f"no topic {topic!r} in bag {self.path!r} (image topics: {self.describe_topics()})")
        if topic not in images:
            raise BagError(f"topic {topic!r} of bag {self.path!r} is {self.topics[topic][0]}, not an image "
                           f"(accepted: {IMAGE}, {COMPRESSED}; image topics: {self.describe_topics()})")
        return topic

    def connection(self, topic) -> _Conn:
        return next(c for c in self._conns.values() if c.topic == topic)

    def messages(self, topic):
        """The :class:`BagMessage` of ``topic``, in bag order; raises :class:`BagDamaged` after the
        last one that could be read when the bag is cut short or damaged."""
        msgtype = self.topics[topic][0]
        seq = 0
        if self._reader is not None:
            conns = [c for c in self._reader.connections if c.topic == topic]
            try:
                for _c, stamp, raw in self._reader.messages(connections=conns):
                    yield BagMessage(topic, msgtype, int(stamp), seq, bytes(raw))
                    seq += 1
            except Exception as exc:
                raise BagDamaged(f"bag {self.path!r} is damaged after {seq} messages of {topic} "
                                 f"({' '.join(str(exc).split()) or type(exc).__name__}); the rest cannot be read",
                                 seq) from None
            return
        ids = {i for i, c in self._conns.items() if c.topic == topic}
        try:
            for ev in self._scanner():
                if ev[0] == "msg" and ev[1] in ids:
                    yield BagMessage(topic, msgtype, int(ev[2]), seq, ev[3])
                    seq += 1
        except _Cut as cut:
            raise BagDamaged(f"bag {self.path!r} is cut short or damaged ({self.damaged}): read {seq} messages of "
                             f"{topic} record by record, {cut}; the rest is missing", seq) from None
        except Exception as exc:
            raise BagDamaged(f"bag {self.path!r} is damaged ({self.damaged}); read {seq} messages of {topic}, "
                             f"then {type(exc).__name__}: {exc}", seq) from None
        raise BagDamaged(f"bag {self.path!r} could not be opened as it is ({self.damaged}); read {seq} messages of "
                         f"{topic} record by record", seq)

    def close(self):
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None


def _chain(scans):
    for scan in scans:
        yield from scan


def _storage_files(folder, fmt):
    """A ROS 2 bag folder's storage files, as its metadata.yaml lists them (else all of its format)."""
    ext = ".db3" if fmt == "sqlite3" else ".mcap"
    try:
        with open(os.path.join(folder, "metadata.yaml"), encoding="utf-8") as f:
            text = f.read()
        m = re.search(r"relative_file_paths:\s*\n((?:\s*-\s*.+\n?)+)", text)
        names = [ln.strip()[1:].strip().strip("'\"") for ln in m.group(1).splitlines() if ln.strip()] if m else []
    except OSError:
        names = []
    files = [os.path.join(folder, os.path.basename(n)) for n in names]
    files = [f for f in files if os.path.isfile(f)]
    return files or sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.endswith(ext))


def _storage_of_folder(folder):
    """The storage plugin a ROS 2 bag folder's metadata.yaml names (``sqlite3`` or ``mcap``), or None."""
    try:
        with open(os.path.join(folder, "metadata.yaml"), encoding="utf-8") as f:
            text = f.read()
    except OSError:
        return None
    m = re.search(r"storage_identifier:\s*['\"]?(\w+)", text)
    return m.group(1) if m and m.group(1) in ("sqlite3", "mcap") else None


def open_bag(path) -> BagReader:
    """:class:`BagReader` of ``path`` (raises :class:`ExtraUnavailable` without rosbags, :class:`BagError`)."""
    return BagReader(path)


# ---------------------------------------------------------------------------------------- frames
_TYPESTORES = {}


def _typestore(ros1: bool):
    """The standard type store of ROS 1 Noetic or ROS 2 Humble, with vision_msgs registered from the
    ``.msg`` definitions above (sensor_msgs/Image and CompressedImage are the same in every distro)."""
    ts = _TYPESTORES.get(ros1)
    if ts is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        types = {}
        for name, text in (VISION_MSGS_ROS1 if ros1 else VISION_MSGS_ROS2).items():
            types.update(get_types_from_msg(text, name))
        ts.register(types)
        _TYPESTORES[ros1] = ts
    return ts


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
    """The name a frame is shown under: ``PATH:TOPIC@STAMP`` (bag time, nanoseconds)."""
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

    Examples
    --------
    >>> BagSource("/nonexistent.bag")  # doctest: +SKIP
    Traceback (most recent call last):
    ...
    textloc.bags.BagError: no such bag '/nonexistent.bag' (accepted: a ROS 1 .bag file, ...)
    """

    live = False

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


# ---------------------------------------------------------------------------------------- writing
class BagWriter:
    """A bag of the input's format: the image topic copied, the detections, optionally the drawing.

    Parameters
    ----------
    out : str
        The bag to write: a ``.bag`` file for a ROS 1 input, a folder for a ROS 2 one. It must not
        exist. It appears (renamed from a temporary name in the same folder) only when :meth:`close`
        has written it whole; :meth:`abort` (or an error) leaves no trace of it.
    source : BagSource
        The input: its topic's connection is copied and every message it reads reaches ``out``
        once, in order, with its bag time (frames that could not be used too, without detections).
    result_topic : str
        ``vision_msgs/Detection2DArray`` per processed frame, stamped with the frame's header.
    annotated_topic : str, optional
        The annotated frame as a JPEG ``sensor_msgs/CompressedImage`` (``draw_frame``'s drawing).

    Each detection: ``bbox`` centred on the box (``x + w / 2``, ``y + h / 2``; size ``w`` x ``h``,
    theta 0), one hypothesis whose score is the calibrated probability that the region is text
    (``TextRegion.probability``, in [0, 1] as vision_msgs asks). ROS 2: ``class_id`` is the text
    read in the region (``--read``) or ``"text"``, ``Detection2D.id`` the track id (``""`` when not
    tracked). ROS 1 (vision_msgs 0.0.2: an int64 id only): id 0 (the class "text") and, on
    ``<result_topic>/text``, a ``std_msgs/String`` per frame at the same bag time holding a JSON
    list with, per detection in the same order, ``{"track": id or null, "text": str or null,
    "text_score": float or null}``.
    """

    def __init__(self, out, source: "BagSource", *, result_topic: str = DEFAULT_RESULT_TOPIC,
                 annotated_topic: "str | None" = None, jpeg_quality: int = 75):
        _rosbags()
        out = os.fspath(out)
        self.out, self.source, self.ros1 = out, source, source.ros1
        for name, t in (("result topic", result_topic), ("annotated topic", annotated_topic)):
            if t is not None and not re.fullmatch(r"/[A-Za-z_][\w/]*", t):
                raise BagError(f"{name} must be a ROS name such as /textloc/detections, got {t!r}")
        if result_topic == source.topic or annotated_topic in (source.topic, result_topic):
            raise BagError(f"the output topics must differ from each other and from the input topic {source.topic!r}")
        if os.path.lexists(out):
            raise BagError(f"--bag-out {out!r} exists already; give a new path (nothing is overwritten)")
        if self.ros1 and not out.endswith(".bag"):
            raise BagError(f"--bag-out of a ROS 1 bag is a .bag file, got {out!r}")
        if not self.ros1 and out.lower().endswith((".bag", ".db3", ".mcap")):
            raise BagError(f"--bag-out of a ROS 2 bag is a folder (its {source.format} file goes inside), got {out!r}")
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise BagError(f"cannot write --bag-out {out!r}: no such folder {parent!r}")
        self.result_topic, self.annotated_topic = result_topic, annotated_topic
        self.text_topic = result_topic.rstrip("/") + "/text" if self.ros1 else None
        self.jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
        self.ts = _typestore(self.ros1)
        self.counts = collections.Counter()
        self._tmpdir = tempfile.mkdtemp(prefix=".textloc-bag-", dir=parent)
        self._tmp = os.path.join(self._tmpdir, os.path.basename(os.path.normpath(out)))
        self._closed = False
        # every call into the rosbags writer runs on this one thread (SQLite connections belong to the
        # thread that made them; the output thread writes frames, the reading thread runs of unusable
        # messages, the caller closes): one queue, in the order submitted
        from concurrent.futures import ThreadPoolExecutor

        self._ex = ThreadPoolExecutor(max_workers=1, thread_name_prefix="textloc-bag-writer")
        try:
            self._call(self._open)
        except BaseException:
            self.abort()
            raise
        source.keep_messages(flush=self._flush_unusable)

    def _call(self, fn, *args):
        return self._ex.submit(fn, *args).result()

    def _open(self):
        ts = self.ts
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self._w = Writer(self._tmp)
            self._w.open()
            c = self.source.reader.connection(self.source.topic)
            if c.msgdef and c.digest:
                self._c_img = self._w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef, md5sum=c.digest,
                                                     callerid=c.callerid, latching=c.latching)
            else:
                self._c_img = self._w.add_connection(c.topic, c.msgtype, typestore=ts)
            self._c_det = self._w.add_connection(self.result_topic, "vision_msgs/msg/Detection2DArray", typestore=ts)
            self._c_txt = self._w.add_connection(self.text_topic, "std_msgs/msg/String", typestore=ts)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.source.format == "mcap" else StoragePlugin.SQLITE3
            self._w = Writer(self._tmp, version=9, storage_plugin=plugin)
            self._w.open()
            c = self.source.reader.connection(self.source.topic)
            kw = dict(msgdef=c.msgdef, rihs01=c.digest) if c.msgdef and c.digest.startswith("RIHS01_") else dict(typestore=ts)
            self._c_img = self._w.add_connection(c.topic, c.msgtype, offered_qos_profiles=list(c.qos), **kw)
            self._c_det = self._w.add_connection(self.result_topic, "vision_msgs/msg/Detection2DArray", typestore=ts)
            self._c_txt = None
        self._c_ann = (self._w.add_connection(self.annotated_topic, COMPRESSED, typestore=ts)
                       if self.annotated_topic else None)

    def _header(self, header):
        T = self.ts.types
        sec, nsec, frame_id, seq = header
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if self.ros1:
            return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def detections_message(self, header, regions, tracks=(), texts=None):
        """The ``Detection2DArray`` of one frame (see the class docstring)."""
        T = self.ts.types
        hdr = self._header(header)
        track_of = {t.detection: t.track_id for t in tracks if t.detection is not None}
        cov = np.zeros(36, np.float64)
        geo = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                             orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=cov)
        dets = []
        for i, r in enumerate(regions):
            prob = float(r.probability)
            track = track_of.get(i)
            text = _text_of(r, track, texts)
            if self.ros1:
                hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](id=0, score=prob, pose=geo)
                center = T["geometry_msgs/msg/Pose2D"](x=r.x + r.w / 2.0, y=r.y + r.h / 2.0, theta=0.0)
                empty = T["sensor_msgs/msg/Image"](header=self._header((0, 0, "", 0)), height=0, width=0, encoding="",
                                                   is_bigendian=0, step=0, data=np.zeros(0, np.uint8))
                dets.append(T["vision_msgs/msg/Detection2D"](
                    header=hdr, results=[hyp],
                    bbox=T["vision_msgs/msg/BoundingBox2D"](center=center, size_x=float(r.w), size_y=float(r.h)),
                    source_img=empty))
            else:
                hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
                    hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=text[0] or "text", score=prob), pose=geo)
                center = T["vision_msgs/msg/Pose2D"](position=T["vision_msgs/msg/Point2D"](x=r.x + r.w / 2.0,
                                                                                            y=r.y + r.h / 2.0), theta=0.0)
                dets.append(T["vision_msgs/msg/Detection2D"](
                    header=hdr, results=[hyp],
                    bbox=T["vision_msgs/msg/BoundingBox2D"](center=center, size_x=float(r.w), size_y=float(r.h)),
                    id="" if track is None else str(track)))
        return T["vision_msgs/msg/Detection2DArray"](header=hdr, detections=dets)

    def _ser(self, msg, msgtype):
        return self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)

    def _copy_until(self, msg, unusable_only=False):
        for m, _usable in self.source.take(msg, unusable_only=unusable_only):
            self._w.write(self._c_img, m.stamp, m.raw)
            self.counts["images"] += 1

    def _flush_unusable(self):
        if not self._closed:
            self._call(self._copy_until, None, True)

    def write(self, msg: BagMessage, regions, tracks=(), texts=None, annotated=None):
        """Copy the input's messages up to ``msg`` (the frame's) and write the frame's results."""
        if self._closed:
            raise BagError(f"--bag-out {self.out!r} is closed")
        self._call(self._write, msg, regions, tracks, texts, annotated)

    def _write(self, msg, regions, tracks, texts, annotated):
        self._copy_until(msg)
        det = self.detections_message(msg.header, regions, tracks, texts)
        self._w.write(self._c_det, msg.stamp, self._ser(det, "vision_msgs/msg/Detection2DArray"))
        self.counts["detections"] += 1
        if self._c_txt is not None:
            track_of = {t.detection: t.track_id for t in tracks if t.detection is not None}
            items = []
            for i, r in enumerate(regions):
                text, score = _text_of(r, track_of.get(i), texts)
                items.append({"track": track_of.get(i), "text": text, "text_score": score})
            s = self.ts.types["std_msgs/msg/String"](data=json.dumps(items, ensure_ascii=False))
            self._w.write(self._c_txt, msg.stamp, self._ser(s, "std_msgs/msg/String"))
        if self._c_ann is not None and annotated is not None:
            ok, buf = cv2.imencode(".jpg", annotated, self.jpeg_params)
            if ok:
                m = self.ts.types[COMPRESSED](header=self._header(msg.header), format="jpeg",
                                               data=np.frombuffer(buf.tobytes(), np.uint8))
                self._w.write(self._c_ann, msg.stamp, self._ser(m, COMPRESSED))
                self.counts["annotated"] += 1

    def close(self):
        """Copy what is left of the input's messages, finish the bag and give it its name ``out``."""
        if self._closed:
            return
        try:
            self._call(self._finish)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        self._ex.shutdown()
        shutil.rmtree(self._tmpdir, ignore_errors=True)

    def _finish(self):
        self._copy_until(None)
        self._closed = True
        self._w.close()
        if os.path.lexists(self.out):
            raise BagError(f"--bag-out {self.out!r} appeared while the bag was being written; it was left as it is "
                           "and the new bag dropped")
        os.rename(self._tmp, self.out)

    def abort(self):
        """Drop the bag being written (``out`` is not created)."""
        self._closed = True

        def drop():
            w = getattr(self, "_w", None)
            if w is not None:
                try:
                    w.abort()
                except Exception:  # (the bag is being removed anyway)
                    pass

        try:
            self._call(drop)
        finally:
            self._ex.shutdown()
            shutil.rmtree(self._tmpdir, ignore_errors=True)


def _text_of(region, track, texts):
    """(text, score) of a detection: the region's own (textloc read), else its track's (demo --read)."""
    if region.text is not None:
        return region.text, (None if region.text_score is None else float(region.text_score))
    if texts is not None and track in texts:
        text, score = texts[track]
        return text, float(score)
    return None, None



# ---------------------------------------------------------------------------------------- textloc detect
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
