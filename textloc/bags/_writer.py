"""Writing the results into a bag of the input's format (``--bag-out``)."""

from __future__ import annotations

import collections
import json
import os
import re
import shutil
import tempfile

import cv2
import numpy as np

from ._common import COMPRESSED, DEFAULT_RESULT_TOPIC, BagError, _rosbags, _typestore
from ._frames import BagSource
from ._storage import BagMessage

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

        self._ex = ThreadPoolExecutor(max_workers=1, thread_name_prefix="textloc-bag-writer", initializer=_yield_to_detection)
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

            self._w = (_direct_ros1_writer() or Writer)(self._tmp)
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
            plugins = {StoragePlugin.SQLITE3: _big_page_sqlite_writer(), StoragePlugin.MCAP: _direct_mcap_writer()}
            self._w.STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, **{k: v for k, v in plugins.items() if v is not None}}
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
        _fsync_tree(self._tmp)  # (on disk before it gets its name: a power cut leaves no half-written OUT)
        if os.path.lexists(self.out):
            raise BagError(f"--bag-out {self.out!r} appeared while the bag was being written; it was left as it is "
                           "and the new bag dropped")
        os.rename(self._tmp, self.out)
        _fsync_tree(os.path.dirname(os.path.abspath(self.out)), files=False)  # (the rename itself)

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


def _big_page_sqlite_writer():
    """rosbags' SQLite storage writer with 64 KiB pages (SQLite's largest; any reader takes the page size
    from the file's header): a 640x480 bgr8 frame is then 15 overflow pages instead of 226, and its
    insert 0.46 ms of CPU instead of 1.82 (200 inserts of 900 KB). None if rosbags' writer is not
    the one this was written against (its schema script), and the default writer is used."""
    try:
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
    except ImportError:
        return None
    schema = getattr(Sqlite3Writer, "SQLITE_SCHEMA", None)
    if not isinstance(schema, str) or "CREATE TABLE messages" not in schema:
        return None

    class BigPageSqlite3Writer(Sqlite3Writer):
        SQLITE_SCHEMA = "PRAGMA page_size = 65536;\n" + schema

    return BigPageSqlite3Writer


#: Messages of at least this many bytes (a raw camera frame) go straight to the file in a chunk of their own.
DIRECT_BYTES = 1 << 16


def _direct_mcap_writer():
    """rosbags' MCAP storage writer, a message of :data:`DIRECT_BYTES` or more written straight to the
    file as a chunk of its own (the pending chunk first): one copy of its bytes instead of four (the
    message record, the chunk buffer, its ``getvalue()``, the chunk record), each with the GIL held.
    The chunk, its message index and its chunk index entry are those the writer's own ``close_chunk``
    makes for a chunk holding that message alone (``tests/test_bags.py`` reads them back with the
    ``mcap`` package). Every message goes the writer's own way when it is compressed or when the
    writer lacks the state this was written against; None without rosbags' MCAP writer."""
    try:
        from rosbags.rosbag2.storage_mcap import McapWriter
    except ImportError:
        return None
    import io
    import struct

    state = ("bio", "chunk", "chunks", "compression", "channel_stats", "message_start_time", "message_end_time")

    class DirectMcapWriter(McapWriter):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._direct = all(hasattr(self, a) for a in state) and isinstance(self.chunks, list)

        def write(self, connection, timestamp, data):
            if len(data) < DIRECT_BYTES or self.compression or not self._direct:
                return super().write(connection, timestamp, data)
            if self.chunk.bio.tell():  # schemas, channels and earlier messages keep their order
                self.close_chunk()
            self.message_start_time = min(timestamp, self.message_start_time)
            self.message_end_time = max(timestamp, self.message_end_time)
            self.channel_stats[connection.id] += 1
            cid = connection.id
            message = struct.pack("<BQHIQQ", 0x05, 22 + len(data), cid, 0, timestamp, timestamp)
            size = len(message) + len(data)  # the chunk's records, uncompressed (compression "")
            fields = struct.pack("<QQQIIQ", timestamp, timestamp, size, 0, 0, size)  # crc 0: none computed
            chunk_start = self.bio.tell()
            self.bio.write(struct.pack("<BQ", 0x06, len(fields) + size) + fields + message)
            self.bio.write(data)
            chunk_end = self.bio.tell()
            self.bio.write(struct.pack("<BQHIQQ", 0x07, 2 + 4 + 16, cid, 16, timestamp, 0))  # message index
            entry = io.BytesIO()
            entry.write(struct.pack("<QQQQIHQQ", timestamp, timestamp, chunk_start, chunk_end - chunk_start, 10,
                                    cid, chunk_end, self.bio.tell() - chunk_end))
            entry.write(struct.pack("<IQQ", 0, size, size))  # compression "", compressed and uncompressed size
            self.chunks.append(entry)

    return DirectMcapWriter


def _direct_ros1_writer():
    """rosbags' ROS 1 writer, a message of :data:`DIRECT_BYTES` or more closing the pending chunk with
    it: the chunk's records so far (connections, small messages), then the message straight from its
    bytes, one copy instead of three (the chunk buffer, its ``getvalue()``, the file), with the same
    chunk, index data and chunk info records as ``write_chunk`` writes. Every message goes the writer's
    own way when the bag is compressed or the writer lacks the state this was written against; None
    without rosbags' ROS 1 writer."""
    try:
        from rosbags.rosbag1 import writer as w1
    except ImportError:
        return None
    import collections
    import io

    needed = ("Header", "WriteChunk", "RecordType", "MAXSIZE", "serialize_uint32", "serialize_time")
    if not all(hasattr(w1, a) for a in needed):
        return None
    R = w1.RecordType

    class DirectRos1Writer(w1.Writer):
        def write(self, connection, timestamp, data):
            chunks = getattr(self, "chunks", None)
            if (len(data) < DIRECT_BYTES or getattr(self, "compression_format", None) != "none" or not self.bio
                    or not chunks or connection not in self.connections):
                return super().write(connection, timestamp, data)
            chunk = chunks[-1]
            head = io.BytesIO()
            header = w1.Header()
            header.set_uint32("conn", connection.id)
            header.set_time("time", timestamp)
            header.write(head, R.MSGDATA)
            head.write(w1.serialize_uint32(len(data)))
            pending = chunk.data.getvalue()
            chunk.connections[connection.id].append((timestamp, len(pending)))
            chunk.start, chunk.end = min(timestamp, chunk.start), max(timestamp, chunk.end)
            size = len(pending) + head.tell() + len(data)
            chunk.pos = self.bio.tell()
            header = w1.Header()
            header.set_string("compression", "none")
            header.set_uint32("size", size)
            header.write(self.bio, R.CHUNK)
            self.bio.write(w1.serialize_uint32(size))
            self.bio.write(pending)
            self.bio.write(head.getbuffer())
            self.bio.write(data)
            for cid, items in chunk.connections.items():  # (as write_chunk)
                header = w1.Header()
                header.set_uint32("ver", 1)
                header.set_uint32("conn", cid)
                header.set_uint32("count", len(items))
                header.write(self.bio, R.IDXDATA)
                self.bio.write(w1.serialize_uint32(len(items) * 12))
                for t, offset in items:
                    self.bio.write(w1.serialize_time(t) + w1.serialize_uint32(offset))
            chunk.data.close()
            chunks.append(w1.WriteChunk(io.BytesIO(), -1, w1.MAXSIZE, 0, collections.defaultdict(list)))

    return DirectRos1Writer


def _yield_to_detection():
    """The writer thread runs niced like the demo's output thread (textloc.live._loop._lower_priority:
    it fills the gaps between kernel launches instead of stalling a Taichi worker)."""
    from ..live._loop import _lower_priority

    _lower_priority()


def _fsync_tree(path, files=True):
    """``fsync`` a file, or a folder's files (with ``files``) and the folder itself."""
    isdir = os.path.isdir(path)
    todo = ([os.path.join(path, f) for f in os.listdir(path)] if isdir else [path]) if files else []
    for f in todo + ([path] if isdir else []):
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _text_of(region, track, texts):
    """(text, score) of a detection: the region's own (textloc read), else its track's (demo --read)."""
    if region.text is not None:
        return region.text, (None if region.text_score is None else float(region.text_score))
    if texts is not None and track in texts:
        text, score = texts[track]
        return text, float(score)
    return None, None
