"""Reading ROS 1 / ROS 2 bags: through rosbags, or record by record when rosbags refuses a bag cut short."""

from __future__ import annotations

import dataclasses
import os
import re
import struct
import threading

from ._common import COMPRESSED, IMAGE, BagDamaged, BagError, _rosbags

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
