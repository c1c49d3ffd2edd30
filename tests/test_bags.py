"""ROS bags (textloc.bags): frames in, detections out, in ROS 1 and ROS 2 (SQLite, MCAP) bags.

The bags are written by rosbags itself from synthetic corridor frames (textloc.live.SynthSource);
they are read back with rosbags' own AnyReader (the reference reader), and the results compared
with TextLocalizer().detect on the frames as made here (and decoded with OpenCV for JPEG / PNG).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from textloc import TextLocalizer
from textloc.live import SynthSource

REPO = Path(__file__).resolve().parents[1]
FORMATS = ("ros1", "sqlite3", "mcap")
T0 = 1_700_000_000_123_456_789  # bag time of the first frame (ns)
DT = 33_333_333
W, H = 320, 240


@pytest.fixture(scope="module")
def rb():
    return pytest.importorskip("rosbags", reason="pip install '.[ros]'")


@pytest.fixture(scope="module")
def frames():
    src = SynthSource(W, H, seed=3)
    return [src.read()[1] for _ in range(8)]


@pytest.fixture(scope="module")
def localizer():
    return TextLocalizer().warmup()


def _ts(ros1):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(ts, ros1, stamp, seq, frame_id="camera_optical"):
    T = ts.types
    t = T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    if ros1:
        return T["std_msgs/msg/Header"](seq=seq, stamp=t, frame_id=frame_id)
    return T["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)


def raw_image(ts, ros1, img, encoding, stamp, seq, *, pad=0, width=None, height=None):
    """A sensor_msgs/Image of ``img`` (BGR) in ``encoding``; ``pad`` bytes after each row."""
    conv = {"mono8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_BGR2RGB, "bgra8": cv2.COLOR_BGR2BGRA,
            "rgba8": cv2.COLOR_BGR2RGBA}
    a = cv2.cvtColor(img, conv[encoding]) if encoding in conv else img
    if encoding == "16UC1":
        a = (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257).view(np.uint8).reshape(img.shape[0], -1)
    a = a.reshape(a.shape[0], -1)
    if pad:
        a = np.hstack([a, np.full((a.shape[0], pad), 7, np.uint8)])
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, ros1, stamp, seq), height=height or img.shape[0], width=width or img.shape[1],
        encoding=encoding, is_bigendian=0, step=a.shape[1], data=np.ascontiguousarray(a).reshape(-1))


def compressed_image(ts, ros1, img, fmt, stamp, seq, *, data=None):
    if data is None:
        ok, buf = cv2.imencode("." + fmt, img)
        assert ok
        data = buf.tobytes()
    return ts.types["sensor_msgs/msg/CompressedImage"](header=_header(ts, ros1, stamp, seq), format=fmt,
                                                       data=np.frombuffer(data, np.uint8))


def write_bag(path, fmt, topics):
    """A bag at ``path`` (a .bag file, or a ROS 2 folder) with ``topics``: {name: [(stamp, msg)]}."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    ros1 = fmt == "ros1"
    ts = _ts(ros1)
    w = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if fmt == "mcap"
                                           else StoragePlugin.SQLITE3)
    with w:
        conns = {t: w.add_connection(t, msgs[0][1].__msgtype__, typestore=ts) for t, msgs in topics.items()}
        events = sorted((stamp, t, m) for t, msgs in topics.items() for stamp, m in msgs)
        for stamp, t, m in events:
            data = ts.serialize_ros1(m, m.__msgtype__) if ros1 else ts.serialize_cdr(m, m.__msgtype__)
            w.write(conns[t], stamp, data)
    return path


def bag_path(tmp_path, fmt, name="in"):
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def storage_file(path, fmt):
    """The file whose bytes hold the messages (a ROS 2 bag's .db3 / .mcap)."""
    return path if fmt == "ros1" else path / f"{path.name}.{'db3' if fmt == 'sqlite3' else 'mcap'}"


def copy_through_writer(path, out):
    """``out``: the bag ``path`` read by ``BagSource`` and written by ``BagWriter``, no regions per frame."""
    from textloc.bags import BagSource, BagWriter

    src = BagSource(path)
    w = BagWriter(out, src)
    while True:
        ok, _img, msg = src.read_stamped()
        if not ok:
            break
        w.write(msg, [])
    w.close()
    src.release()
    return out


def camera_bag(tmp_path, fmt, frames, encoding="bgr8", topic="/camera/image_raw", name="in", **kw):
    ros1 = fmt == "ros1"
    ts = _ts(ros1)
    msgs = []
    for k, img in enumerate(frames):
        stamp = T0 + k * DT
        if encoding in ("jpeg", "jpg", "png"):
            msgs.append((stamp, compressed_image(ts, ros1, img, encoding, stamp, k)))
        else:
            msgs.append((stamp, raw_image(ts, ros1, img, encoding, stamp, k, **kw)))
    return write_bag(bag_path(tmp_path, fmt, name), fmt, {topic: msgs})


def read_all(path):
    """{topic: [(bag time, raw bytes, message)]} with rosbags' AnyReader (the reference reader)."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(path)]) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, bytes(raw), r.deserialize(raw, c.msgtype)))
        types = {c.topic: c for c in r.connections}
    return out, types


def expected(img, encoding):
    """The frame textloc must hand out: the BGR frame (grey for mono8), decoded by OpenCV when compressed."""
    if encoding == "mono8":
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if encoding in ("jpeg", "png"):
        ok, buf = cv2.imencode("." + encoding, img)
        return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return img


def textloc_cmd(*args, env_extra=None, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "textloc", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout)


# --------------------------------------------------------------------------- frames in
@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("encoding", ["mono8", "bgr8", "rgb8", "bgra8", "rgba8", "jpeg", "png"])
def test_frames_and_stamps_come_out_as_recorded(rb, tmp_path, frames, fmt, encoding):
    from textloc.bags import BagSource

    path = camera_bag(tmp_path, fmt, frames[:3], encoding)
    src = BagSource(path)
    got = []
    while True:
        ok, img, msg = src.read_stamped()
        if not ok:
            break
        got.append((img, msg))
    src.release()
    assert src.topic == "/camera/image_raw" and src.format == fmt and src.skipped == 0
    assert [m.stamp for _, m in got] == [T0 + k * DT for k in range(3)]
    assert [m.header[:3] for _, m in got] == [((T0 + k * DT) // 10**9, (T0 + k * DT) % 10**9, "camera_optical")
                                              for k in range(3)]
    for (img, _), frame in zip(got, frames):
        want = expected(frame, encoding)
        assert img.dtype == np.uint8 and img.flags.c_contiguous and img.flags.writeable
        assert img.shape == want.shape and np.array_equal(img, want)


def test_rows_with_padding_are_cut_to_the_width(rb, tmp_path, frames):
    from textloc.bags import BagSource

    with BagSource(camera_bag(tmp_path, "ros1", frames[:2], "bgr8", pad=13)) as src:
        assert np.array_equal(src.read()[1], frames[0]) and np.array_equal(src.read()[1], frames[1])
        assert src.read() == (False, None)


def test_a_ros2_storage_file_and_a_folder_without_metadata_are_read(rb, tmp_path, frames):
    from textloc.bags import BagSource

    for fmt in ("sqlite3", "mcap"):
        path = camera_bag(tmp_path, fmt, frames[:2], "bgr8", name=fmt)
        with BagSource(storage_file(path, fmt)) as src:  # the .db3 / .mcap itself
            assert np.array_equal(src.read()[1], frames[0])
        (path / "metadata.yaml").unlink()  # a recording that was never closed
        lines = []
        with BagSource(path, log=lines.append) as src:
            assert np.array_equal(src.read()[1], frames[0]) and np.array_equal(src.read()[1], frames[1])
            assert src.read()[0] is False
        assert len(lines) == 1 and "no metadata.yaml" in lines[0], lines


@pytest.mark.parametrize("spec,want", [
    ("bag:run.bag", ("run.bag", None, None)),
    ("bag:run.bag:/cam/image", ("run.bag", "/cam/image", None)),
    ("bag:run.bag:/cam/image@12.5", ("run.bag", "/cam/image", 12.5)),
    ("bag:/data/rec:/a/b/c", ("/data/rec", "/a/b/c", None)),
])
def test_parse_bag_spec(spec, want):
    from textloc.bags import parse_bag_spec

    assert parse_bag_spec(spec) == want


def test_parse_bag_spec_keeps_an_existing_path_whole(tmp_path):
    from textloc.bags import parse_bag_spec

    odd = tmp_path / "x:y@5"
    odd.mkdir()
    assert parse_bag_spec(f"bag:{odd}") == (str(odd), None, None)
    assert parse_bag_spec(f"bag:{odd}:cam") == (str(odd), "/cam", None)


@pytest.mark.parametrize("spec,msg", [("bag:", "no bag path"), ("bag:x.bag@0", "rate must be in (0, 1000]"),
                                      ("run.bag", "starts with 'bag:'")])
def test_parse_bag_spec_errors(spec, msg):
    from textloc.bags import BagError, parse_bag_spec

    with pytest.raises(BagError, match=msg.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        parse_bag_spec(spec)


def test_rate_and_realtime_pace_without_dropping(rb, tmp_path, frames):
    """A paced bag hands out every frame, none before its time (the floor only: never a speed target)."""
    import time

    from textloc.bags import BagSource

    path = camera_bag(tmp_path, "ros1", frames[:6], "mono8")
    for kw, span in (({"fps": 40.0}, 5 / 40.0), ({"realtime": True}, 5 * DT / 1e9)):
        src = BagSource(path, **kw)
        t0 = time.perf_counter()
        n = sum(1 for _ in iter(src.read, (False, None)))
        assert n == 6 and time.perf_counter() - t0 >= span * 0.98, kw
        src.release()


def test_demo_input_spec_and_realtime_reach_the_source(rb, tmp_path, frames):
    """--input bag:PATH@RATE and --realtime (textloc.live.open_source) pace the bag; plain bag:PATH does not;
    --realtime without a bag is refused."""
    from textloc.live import open_source

    path = camera_bag(tmp_path, "ros1", frames[:2], "mono8")
    for spec, kw, want in ((f"bag:{path}", {}, (None, False)), (f"bag:{path}@12.5", {}, (12.5, False)),
                           (f"bag:{path}:/camera/image_raw", {"realtime": True}, (None, True))):
        src = open_source(spec, **kw)
        try:
            assert (src.rate, src.realtime) == want and src.topic == "/camera/image_raw", spec
        finally:
            src.release()
    with pytest.raises(ValueError, match="--realtime paces a bag"):
        open_source("synth:", realtime=True)


# --------------------------------------------------------------------------- results out
def _detections_equal(det_msg, regions, ros1, text_msg=None):
    """The Detection2DArray holds exactly ``regions`` (TextLocalizer.detect's)."""
    assert len(det_msg.detections) == len(regions)
    for d, r in zip(det_msg.detections, regions):
        c = d.bbox.center if ros1 else d.bbox.center.position
        assert (c.x, c.y, d.bbox.size_x, d.bbox.size_y) == (r.x + r.w / 2, r.y + r.h / 2, r.w, r.h)
        hyp = d.results[0] if ros1 else d.results[0].hypothesis
        assert hyp.score == r.probability and 0 <= hyp.score <= 1
        if not ros1:
            assert hyp.class_id == (r.text or "text")


@pytest.mark.parametrize("fmt", FORMATS)
def test_demo_bag_out_round_trips_frames_stamps_and_results(rb, tmp_path, frames, localizer, fmt):
    from textloc.live import main

    path = camera_bag(tmp_path, fmt, frames, "bgr8")
    out = tmp_path / ("out.bag" if fmt == "ros1" else "out")
    jl = tmp_path / "r.jsonl"
    assert main(["--input", f"bag:{path}", "--bag-out", str(out), "--bag-annotated", "--jsonl", str(jl),
                 "--quiet"]) == 0
    src, src_conns = read_all(path)
    got, conns = read_all(out)
    assert set(got) == {"/camera/image_raw", "/textloc/detections", "/textloc/annotated/compressed"} | (
        {"/textloc/detections/text"} if fmt == "ros1" else set())
    # the image topic: every message once, in order, byte for byte, at its bag time; the same type and hash
    assert [(t, raw) for t, raw, _ in got["/camera/image_raw"]] == [(t, raw) for t, raw, _ in src["/camera/image_raw"]]
    assert conns["/camera/image_raw"].digest == src_conns["/camera/image_raw"].digest
    if fmt == "ros1":  # (sensor_msgs/Image's md5sum in ROS 1)
        assert conns["/camera/image_raw"].digest == "060021388200f6f0f447d0fcd9c64743"
    else:
        assert "string class_id" in conns["/textloc/detections"].msgdef.data
    # one result per frame at the frame's bag time, with the frame's header, holding detect()'s regions
    dets = got["/textloc/detections"]
    assert [t for t, _, _ in dets] == [T0 + k * DT for k in range(len(frames))]
    records = [json.loads(line) for line in jl.read_text().splitlines()]
    assert [r["stamp"] for r in records] == [T0 + k * DT for k in range(len(frames))]
    for k, ((_, _, det), (_, _, img_msg), frame, rec) in enumerate(zip(dets, src["/camera/image_raw"], frames, records)):
        assert det.header.stamp.sec == img_msg.header.stamp.sec
        assert det.header.stamp.nanosec == img_msg.header.stamp.nanosec
        assert det.header.frame_id == "camera_optical"
        regions = localizer.detect(frame)
        assert regions, "the synthetic corridor has signs in every frame"
        _detections_equal(det, regions, fmt == "ros1")
        assert [(r["x"], r["y"], r["w"], r["h"], r["score"]) for r in rec["regions"]] == [
            (r.x, r.y, r.w, r.h, r.score) for r in regions]
    ann = got["/textloc/annotated/compressed"]
    assert [t for t, _, _ in ann] == [t for t, _, _ in dets]
    drawn = cv2.imdecode(np.asarray(ann[0][2].data), cv2.IMREAD_COLOR)
    assert drawn.shape == frames[0].shape and not np.array_equal(drawn, frames[0])
    if fmt == "ros1":
        texts = got["/textloc/detections/text"]
        assert [t for t, _, _ in texts] == [t for t, _, _ in dets]
        assert [len(json.loads(m.data)) for _, _, m in texts] == [len(m.detections) for _, _, m in dets]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".textloc")) == []  # no temporary left


def test_writer_puts_the_read_text_in_the_class_id_and_the_ros1_text_topic(rb, tmp_path, frames):
    """BagWriter alone: a region's text (textloc read) and a track's text (demo --read) reach the bag."""
    from textloc.bags import BagSource, BagWriter
    from textloc.localizer import TextRegion
    from textloc.tracking import Track

    regions = [TextRegion(10, 20, 30, 12, 0.5, ((10.0, 20.0), (40.0, 20.0), (40.0, 32.0), (10.0, 32.0)),
                          probability=0.75, text="EXIT", text_score=0.9),
               TextRegion(50, 60, 41, 15, 0.2, ((50.0, 60.0), (91.0, 60.0), (91.0, 75.0), (50.0, 75.0)),
                          probability=0.25)]
    tracks = [Track(7, 50, 60, 41, 15, 0.2, 3, 3, 0, 1)]
    for fmt in ("ros1", "mcap"):
        src = BagSource(camera_bag(tmp_path, fmt, frames[:2], "mono8", name=f"w{fmt}"))
        out = tmp_path / ("o.bag" if fmt == "ros1" else f"o{fmt}")
        w = BagWriter(out, src)
        ok, _img, msg = src.read_stamped()
        assert src.read_stamped()[0]  # (read ahead, never processed)
        w.write(msg, regions, tracks, texts={7: ("CAFE", 0.5)})
        w.close()
        src.release()
        got, _ = read_all(out)
        assert len(got["/camera/image_raw"]) == 2  # every message read is copied, the one not processed too
        (det,) = [m for _, _, m in got["/textloc/detections"]]
        if fmt == "ros1":
            (txt,) = [json.loads(m.data) for _, _, m in got["/textloc/detections/text"]]
            assert txt == [{"track": None, "text": "EXIT", "text_score": 0.9},
                           {"track": 7, "text": "CAFE", "text_score": 0.5}]
            assert [d.results[0].score for d in det.detections] == [0.75, 0.25]
        else:
            assert [d.results[0].hypothesis.class_id for d in det.detections] == ["EXIT", "CAFE"]
            assert [d.id for d in det.detections] == ["", "7"]
            assert [(d.bbox.center.position.x, d.bbox.size_x) for d in det.detections] == [(25.0, 30.0), (70.5, 41.0)]


@pytest.mark.slow
def test_detect_writes_one_line_per_frame_named_path_topic_stamp(rb, tmp_path, frames, localizer):
    path = camera_bag(tmp_path, "mcap", frames[:4], "jpeg")
    p = textloc_cmd("detect", f"bag:{path}", REPO / "examples" / "doorplate.png", "--json", "-")
    assert p.returncode == 0, p.stderr
    recs = [json.loads(line) for line in p.stdout.splitlines()]
    assert [r["image"] for r in recs] == [f"{path}:/camera/image_raw@{T0 + k * DT}" for k in range(4)] + [
        str(REPO / "examples" / "doorplate.png")]
    reference = TextLocalizer(backend="reference")  # (what detect uses for runs this small)
    for rec, frame in zip(recs[:4], frames):
        want = reference.detect(expected(frame, "jpeg"))
        assert (rec["width"], rec["height"]) == (W, H)
        assert [(r["x"], r["y"], r["w"], r["h"], r["score"]) for r in rec["regions"]] == [
            (r.x, r.y, r.w, r.h, r.score) for r in want]


# --------------------------------------------------------------------------- bad bags
@pytest.mark.parametrize("fmt", FORMATS)
def test_a_truncated_bag_gives_its_frames_before_the_cut_and_one_line(rb, tmp_path, frames, fmt):
    from textloc.bags import BagDamaged, BagSource

    path = camera_bag(tmp_path, fmt, frames, "bgr8")
    f = storage_file(path, fmt)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.7)])
    src = BagSource(path)
    got = []
    with pytest.raises(BagDamaged) as e:
        while True:
            ok, img = src.read()
            assert ok, "a cut bag must not end as if it were whole"
            got.append(img)
    src.release()
    assert 1 <= len(got) < len(frames) and e.value.frames == len(got)
    assert all(np.array_equal(a, b) for a, b in zip(got, frames))  # exactly the first frames
    msg = str(e.value)
    assert "\n" not in msg and "cut short" in msg and f"read {len(got)} messages" in msg and "/camera/image_raw" in msg


def test_a_sqlite_bag_written_by_textloc_has_64k_pages_and_reads_back_when_cut(rb, tmp_path, frames):
    """--bag-out's SQLite storage uses 64 KiB pages (a frame is a few overflow pages, not hundreds):
    rosbags' reader takes it whole, and textloc's reader of cut bags reads it up to the cut (the
    header's page size 1 means 65536)."""
    import sqlite3

    from textloc.bags import BagDamaged, BagSource

    out = copy_through_writer(camera_bag(tmp_path, "sqlite3", frames, "bgr8"), tmp_path / "out")
    f = storage_file(out, "sqlite3")
    con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
    try:
        assert con.execute("PRAGMA page_size").fetchone() == (65536,)
    finally:
        con.close()
    got, _ = read_all(out)
    assert [t for t, _, _ in got["/camera/image_raw"]] == [T0 + k * DT for k in range(len(frames))]
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.7)])
    cut = BagSource(out, topic="/camera/image_raw")
    read = []
    with pytest.raises(BagDamaged):
        while True:
            ok, img = cut.read()
            assert ok
            read.append(img)
    cut.release()
    assert 1 <= len(read) < len(frames) and all(np.array_equal(a, b) for a, b in zip(read, frames))


def test_an_mcap_written_by_textloc_reads_back_with_the_format_s_own_reader(rb, tmp_path, frames):
    """--bag-out's MCAP storage writes each raw frame straight to the file as a chunk of its own: the
    ``mcap`` package (the format's reference implementation) reads every message once, in order, byte
    for byte, through the summary's chunk indexes and in one pass over the records, with valid CRCs;
    so do rosbags' reader and textloc's."""
    from mcap.reader import SeekingReader
    from mcap.records import Chunk, Message, MessageIndex
    from mcap.stream_reader import StreamReader

    from textloc.bags import BagSource
    from textloc.bags._writer import DIRECT_BYTES

    path = camera_bag(tmp_path, "mcap", frames, "bgr8")
    out = copy_through_writer(path, tmp_path / "out")
    want, _ = read_all(path)
    want = [("/camera/image_raw", t, raw) for t, raw, _ in want["/camera/image_raw"]]
    assert len(want[0][2]) >= DIRECT_BYTES  # (the frames take the direct path)
    got_ros, _ = read_all(out)
    assert [("/camera/image_raw", t, raw) for t, raw, _ in got_ros["/camera/image_raw"]] == want
    f = storage_file(out, "mcap")
    with open(f, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        indexed = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
        summary = reader.get_summary()
    with open(f, "rb") as fh:
        records = list(StreamReader(fh, emit_chunks=True, validate_crcs=True).records)
    with open(f, "rb") as fh:
        channels = {c.id: c.topic for c in summary.channels.values()}
        scanned = [(channels[r.channel_id], r.log_time, r.data)
                   for r in StreamReader(fh, validate_crcs=True).records if isinstance(r, Message)]
    for seen in (indexed, scanned):
        assert [m for m in seen if m[0] == "/camera/image_raw"] == want
        assert [m[1] for m in seen if m[0] == "/textloc/detections"] == [t for _, t, _ in want]
    assert summary.statistics.message_count == 2 * len(frames)
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == sum(isinstance(r, Chunk) for r in records)
    assert summary.statistics.chunk_count >= len(frames)  # a chunk per frame at least
    assert sum(isinstance(r, MessageIndex) for r in records) >= len(frames)
    with BagSource(f) as back:  # textloc's reader: the frames as decoded from the input
        assert all(np.array_equal(back.read()[1], fr) for fr in frames)


def test_a_ros1_bag_written_by_textloc_reads_back_by_index_and_record_by_record(rb, tmp_path, frames):
    """--bag-out's ROS 1 writer closes a chunk with each raw frame, written straight from its bytes:
    rosbags' reader (through the chunk infos and index data) and textloc's reader of cut bags (record
    by record, no index) read every message once, in order, byte for byte."""
    from rosbags.rosbag1 import Reader

    from textloc.bags._storage import _ros1_scan
    from textloc.bags._writer import DIRECT_BYTES

    path = camera_bag(tmp_path, "ros1", frames, "bgr8")
    out = copy_through_writer(path, tmp_path / "out.bag")
    want, _ = read_all(path)
    want = [(t, raw) for t, raw, _ in want["/camera/image_raw"]]
    assert len(want[0][1]) >= DIRECT_BYTES  # (the frames take the direct path)
    got, _ = read_all(out)
    assert [(t, raw) for t, raw, _ in got["/camera/image_raw"]] == want
    assert [t for t, _, _ in got["/textloc/detections"]] == [t for t, _ in want]
    with Reader(out) as r:
        assert len(r.chunk_infos) >= len(frames)  # a chunk per frame at least
    conns, scanned = {}, []
    for ev in _ros1_scan(out):
        if ev[0] == "conn":
            conns[ev[1]] = ev[2].topic
        else:
            scanned.append((conns[ev[1]], ev[2], ev[3]))
    assert [(t, raw) for topic, t, raw in scanned if topic == "/camera/image_raw"] == want
    assert [t for topic, t, _ in scanned if topic == "/textloc/detections"] == [t for t, _ in want]


@pytest.mark.slow
def test_truncated_bag_in_the_demo_and_detect(rb, tmp_path, frames):
    path = camera_bag(tmp_path, "ros1", frames, "mono8")
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "out.bag"
    p = textloc_cmd("demo", "--input", f"bag:{path}", "--bag-out", out, "--quiet", "--jsonl", tmp_path / "d.jsonl")
    assert p.returncode == 1, p.stderr
    n = len((tmp_path / "d.jsonl").read_text().splitlines())
    assert 1 <= n < len(frames)
    last = p.stderr.strip().splitlines()[-1]
    assert "input failed" in last and "cut short" in last and f"{n} frames" in last, p.stderr
    got, _ = read_all(out)  # the frames read are in a whole bag
    assert len(got["/camera/image_raw"]) == n and len(got["/textloc/detections"]) == n
    p = textloc_cmd("detect", f"bag:{path}", "--json", "-")
    assert p.returncode == 1, (p.returncode, p.stderr)
    recs = [json.loads(line) for line in p.stdout.splitlines()]
    assert len(recs) == n + 1 and all("regions" in r for r in recs[:-1])
    assert recs[-1]["image"] == f"{path}:/camera/image_raw" and "cut short" in recs[-1]["error"]


def _two_camera_bag(tmp_path, frames):
    ts = _ts(True)
    return write_bag(tmp_path / "two.bag", "ros1", {
        "/left/image": [(T0, raw_image(ts, True, frames[0], "bgr8", T0, 0))],
        "/right/image/compressed": [(T0, compressed_image(ts, True, frames[1], "jpeg", T0, 0))],
        "/odom": [(T0, ts.types["std_msgs/msg/String"](data="not an image"))]})


@pytest.mark.slow
@pytest.mark.parametrize("cmd", ["demo", "detect"])
@pytest.mark.parametrize("topic,msg", [
    (None, "has 2 image topics; choose one with bag:"),
    ("/nope", "no topic '/nope' in bag"),
    ("/odom", "topic '/odom' of bag"),
])
def test_a_wrong_or_missing_topic_lists_the_image_topics_and_exits_2(rb, tmp_path, frames, cmd, topic, msg):
    path = _two_camera_bag(tmp_path, frames)
    spec = f"bag:{path}" + (f":{topic}" if topic else "")
    p = textloc_cmd(*(["demo", "--input", spec, "--quiet"] if cmd == "demo" else ["detect", spec, "--json", "-"]))
    assert p.returncode == 2, p.stderr
    (line,) = [ln for ln in p.stderr.splitlines() if "error" in ln]
    assert msg in line, line
    assert "/left/image (sensor_msgs/msg/Image, 1 messages)" in line
    assert "/right/image/compressed (sensor_msgs/msg/CompressedImage, 1 messages)" in line
    assert p.stdout == ""


def _mixed_bag(tmp_path, frames, fmt="ros1"):
    """Frames 0, 2, 4 usable; 1 a 16-bit depth image, 3 an encoding textloc does not know."""
    ros1 = fmt == "ros1"
    ts = _ts(ros1)
    msgs = []
    for k, img in enumerate(frames[:5]):
        enc = {1: "16UC1", 3: "yuv422"}.get(k, "rgb8")
        m = raw_image(ts, ros1, img, enc if enc != "yuv422" else "bgr8", T0 + k * DT, k)
        if enc == "yuv422":
            m = ts.types["sensor_msgs/msg/Image"](header=m.header, height=m.height, width=m.width, encoding="yuv422",
                                                  is_bigendian=0, step=m.step, data=m.data)
        msgs.append((T0 + k * DT, m))
    return write_bag(bag_path(tmp_path, fmt, "mixed"), fmt, {"/camera/image_raw": msgs})


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_unusable_messages_are_one_line_each_and_the_rest_is_processed(rb, tmp_path, frames, fmt):
    from textloc.live import main

    path = _mixed_bag(tmp_path, frames, fmt)
    out = tmp_path / ("out.bag" if fmt == "ros1" else "out")
    jl = tmp_path / "r.jsonl"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["--input", f"bag:{path}", "--bag-out", str(out), "--jsonl", str(jl), "--quiet"]) == 0
    lines = [ln for ln in err.getvalue().splitlines() if "skipping" in ln]
    assert len(lines) == 2, err.getvalue()
    assert f"@{T0 + DT} (message 1)" in lines[0] and "'16UC1'" in lines[0] and "16-bit" in lines[0]
    assert "accepted: mono8, 8UC1, bgr8" in lines[0]
    assert f"@{T0 + 3 * DT} (message 3)" in lines[1] and "unsupported encoding 'yuv422'" in lines[1]
    assert [json.loads(x)["stamp"] for x in jl.read_text().splitlines()] == [T0, T0 + 2 * DT, T0 + 4 * DT]
    src, _ = read_all(path)
    got, _ = read_all(out)
    assert [raw for _, raw, _ in got["/camera/image_raw"]] == [raw for _, raw, _ in src["/camera/image_raw"]]
    assert [t for t, _, _ in got["/textloc/detections"]] == [T0, T0 + 2 * DT, T0 + 4 * DT]
    assert "skipped 2 unusable messages" in err.getvalue()


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_depth_images_are_one_line_each_raw_and_compressed(rb, tmp_path, frames, fmt):
    """mono16 Image and compressedDepth CompressedImage (a depth camera's topics): one line each naming
    the format and what is accepted; the frames around them come out."""
    from textloc.bags import BagSource

    ros1 = fmt == "ros1"
    ts = _ts(ros1)
    grey16 = (cv2.cvtColor(frames[1], cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257)
    ok, png16 = cv2.imencode(".png", grey16)
    mono16 = raw_image(ts, ros1, frames[1], "16UC1", T0 + DT, 1)
    mono16 = ts.types["sensor_msgs/msg/Image"](header=mono16.header, height=mono16.height, width=mono16.width,
                                               encoding="mono16", is_bigendian=0, step=mono16.step, data=mono16.data)
    raw = [(T0, raw_image(ts, ros1, frames[0], "bgr8", T0, 0)), (T0 + DT, mono16),
           (T0 + 2 * DT, raw_image(ts, ros1, frames[2], "bgr8", T0 + 2 * DT, 2))]
    comp = [(T0, compressed_image(ts, ros1, frames[0], "png", T0, 0)),
            (T0 + DT, compressed_image(ts, ros1, None, "16UC1; compressedDepth png", T0 + DT, 1,
                                       data=b"\0" * 12 + png16.tobytes())),
            (T0 + 2 * DT, compressed_image(ts, ros1, frames[2], "png", T0 + 2 * DT, 2))]
    path = write_bag(bag_path(tmp_path, fmt, "depth"), fmt, {"/depth/image_raw": raw, "/depth/compressed": comp})
    for topic, what in (("/depth/image_raw", "unsupported encoding 'mono16': 16-bit"),
                        ("/depth/compressed", "unsupported CompressedImage format '16UC1; compressedDepth png'")):
        lines = []
        with BagSource(path, topic, log=lines.append) as src:
            got = [img for ok, img in iter(src.read, (False, None))]
        assert len(got) == 2 and np.array_equal(got[0], frames[0]) and np.array_equal(got[1], frames[2]), topic
        assert len(lines) == 1 and what in lines[0] and "accepted" in lines[0] and "\n" not in lines[0], lines


@pytest.mark.slow
def test_detect_gives_unusable_messages_an_error_line_each(rb, tmp_path, frames, localizer):
    path = _mixed_bag(tmp_path, frames)
    p = textloc_cmd("detect", f"bag:{path}", "--json", "-")
    assert p.returncode == 1
    recs = [json.loads(line) for line in p.stdout.splitlines()]
    assert [r["image"] for r in recs] == [f"{path}:/camera/image_raw@{T0 + k * DT}" for k in range(5)]
    assert [("error" in r) for r in recs] == [False, True, False, True, False]
    assert "'16UC1'" in recs[1]["error"] and "yuv422" in recs[3]["error"]
    for k in (0, 2, 4):
        assert [(r["x"], r["y"], r["w"], r["h"]) for r in recs[k]["regions"]] == [
            (r.x, r.y, r.w, r.h) for r in localizer.detect(frames[k])]
    errs = [ln for ln in p.stderr.splitlines() if ln.startswith("textloc: error:")]
    assert len(errs) == 2


def _jpeg_claiming(width, height):
    """A small JPEG whose SOF header claims ``width`` x ``height`` (a decompression bomb)."""
    ok, buf = cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.index(b"\xff\xc0")
    struct.pack_into(">HH", data, i + 5, height, width)
    return bytes(data)


@pytest.mark.slow
def test_messages_over_the_pixel_limit_are_refused_before_decoding(rb, tmp_path, frames):
    from textloc import _image

    ts = _ts(True)
    side = int(np.sqrt(_image.MAX_FILE_PIXELS)) + 1
    big_raw = raw_image(ts, True, frames[0], "mono8", T0 + DT, 1, width=side, height=side)  # (data: 320x240 only)
    bomb = compressed_image(ts, True, None, "jpeg", T0 + 2 * DT, 2, data=_jpeg_claiming(side, side))
    path = write_bag(tmp_path / "big.bag", "ros1", {"/cam": [
        (T0, raw_image(ts, True, frames[0], "bgr8", T0, 0)), (T0 + DT, big_raw), (T0 + 3 * DT,
                                                                               raw_image(ts, True, frames[3], "bgr8", T0 + 3 * DT, 3))]})
    p = textloc_cmd("detect", f"bag:{path}", "--json", "-")
    assert p.returncode == 1
    recs = [json.loads(line) for line in p.stdout.splitlines()]
    assert [("error" in r) for r in recs] == [False, True, False]
    assert f"{side} x {side} = {side * side} pixels, more than the image pixel limit {_image.MAX_FILE_PIXELS}" in recs[1][
        "error"]
    from textloc.bags import BagSource

    path = write_bag(tmp_path / "bomb.bag", "ros1", {"/cam": [(T0, bomb)]})
    lines = []
    with BagSource(path, log=lines.append) as src:
        assert src.read() == (False, None) and src.skipped == 1
    assert len(lines) == 1 and f"JPEG header says {side} x {side}" in lines[0] and "more than max_pixels" in lines[0]


@pytest.mark.slow
def test_nothing_is_half_written_in_out(rb, tmp_path, frames, monkeypatch):
    from textloc import bags
    from textloc.live import main

    path = camera_bag(tmp_path, "sqlite3", frames, "bgr8")
    out = tmp_path / "out"
    calls = []
    real = bags.BagWriter._write

    def failing(self, *a):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("No space left on device")
        return real(self, *a)

    monkeypatch.setattr(bags.BagWriter, "_write", failing)
    assert main(["--input", f"bag:{path}", "--bag-out", str(out), "--quiet"]) == 2
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    monkeypatch.setattr(bags.BagWriter, "_write", real)
    out.mkdir()
    (out / "keep").write_text("x")
    p = textloc_cmd("demo", "--input", f"bag:{path}", "--bag-out", out, "--quiet")
    assert p.returncode == 2 and "exists already" in p.stderr and (out / "keep").read_text() == "x"
    p = textloc_cmd("demo", "--input", "synth:", "--bag-out", tmp_path / "o.bag", "--frames", "2", "--quiet")
    assert p.returncode == 2 and "needs --input bag:" in p.stderr


@pytest.mark.slow
def test_without_rosbags_bag_inputs_exit_2_naming_the_install(tmp_path):
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "sitecustomize.py").write_text("import sys\nsys.modules['rosbags'] = None\n")
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n")
    env = {"PYTHONPATH": os.pathsep.join([str(hide), str(REPO)])}
    for args in (["demo", "--input", f"bag:{bag}", "--quiet"], ["detect", f"bag:{bag}", "--json", "-"]):
        p = subprocess.run([sys.executable, "-m", "textloc", *args], capture_output=True, text=True,
                           env=dict(os.environ, **env), timeout=300)
        assert p.returncode == 2, (args, p.stderr)
        (line,) = p.stderr.strip().splitlines()[-1:]
        assert "error" in line and "pip install 'textloc[ros]'" in line and "pip install '.[ros]'" in line, line
        assert "Traceback" not in p.stderr
