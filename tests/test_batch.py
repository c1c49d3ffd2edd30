"""Batches (issue 30, issue 27 item 4): ``--workers``, ``--resume`` after SIGKILL, a crashing worker,
``--only-text``, ``--decode reduced``, and :func:`textloc.batch.detect_many` on a Dask ``LocalCluster``.

The reference for every image is :class:`textloc.TextLocalizer` called in this process on
:func:`textloc.read_image`'s pixels; the command's runs (one process, worker processes, Dask) must
give its regions image for image, each image exactly once, in input order.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from _synth import noise, text_scene
from textloc import TextLocalizer, read_image
from textloc.batch import JsonlWriter, read_done, skip_done

REPO = Path(__file__).resolve().parents[1]


def _env(extra_path=None):
    paths = [str(REPO)] + ([str(extra_path)] if extra_path else [])
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


def run(*args, extra_path=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "textloc", *map(str, args)], capture_output=True, text=True,
                          env=_env(extra_path), timeout=timeout)


def _folder(root: Path, n: int, *, bad=True) -> Path:
    """``n`` synthetic scenes (some without text, one 1000 x 1400 JPEG) and, with ``bad``, a broken file."""
    d = root / "imgs"
    (d / "sub").mkdir(parents=True)
    for i in range(n):
        if i % 5 == 4:
            img = noise(i, 240, 320)  # (no text)
        else:
            img, _ = text_scene(100 + i, dark_text=bool(i % 2), h=240 + 40 * (i % 3), w=320)
        cv2.imwrite(str(d / ("sub" if i % 3 == 0 else "") / f"s{i:03d}.png"), img)
    big, _ = text_scene(7, dark_text=True, h=1000, w=1400)
    cv2.imwrite(str(d / "big.jpg"), big, [cv2.IMWRITE_JPEG_QUALITY, 92])
    if bad:
        (d / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    return d


def _reference(paths, loc=None):
    """``{path: record without ms}`` (:func:`_without_ms`) from TextLocalizer in this process (an error: the
    record holds ``error``)."""
    loc = loc or TextLocalizer()
    out = {}
    for p in paths:
        try:
            img = read_image(p)
        except Exception:  # noqa: BLE001 - reported as an error line by the command
            out[str(p)] = {"image": str(p), "error": True}
            continue
        out[str(p)] = _without_ms({"image": str(p), "width": img.shape[1], "height": img.shape[0],
                                   "regions": [r.to_dict() for r in loc.detect(img)]})
    return out


def _records(path):
    text = Path(path).read_text()
    assert text == "" or text.endswith("\n"), "the output ends with a complete line"
    return [json.loads(line) for line in text.splitlines()]


def _without_ms(rec):
    """A record without its time, its scores to 1e-9: the kernels and the reference calls (backend 'auto'
    switches from these to those while a run goes on) give the same regions and scores equal but for the
    float sums' last bits."""
    rec = {k: v for k, v in rec.items() if k != "ms"}
    if "error" in rec:
        rec["error"] = True
    if "regions" in rec:
        rec["regions"] = [{**r, "score": round(r["score"], 9)} for r in rec["regions"]]
    return rec


def _listing(folder):
    from textloc.cli import expand_paths

    return [p for _, p in expand_paths([str(folder)])]


# ------------------------------------------------------------------------------------ workers
@pytest.mark.slow
def test_workers_give_the_serial_results_in_input_order(tmp_path):
    d = _folder(tmp_path, 9)
    ref = _reference(_listing(d))
    outs = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}.jsonl"
        p = run("detect", d, "--workers", w, "--json", out, "--draw", tmp_path / f"draw{w}",
                "--crops", tmp_path / f"crops{w}")
        assert p.returncode == 1, p.stderr  # (the broken file)
        assert "broken.png" in p.stderr and p.stdout.count("region(s)") == len(ref) - 1
        outs[w] = _records(out)
        assert [r["image"] for r in outs[w]] == list(ref)  # each once, in input order
        assert [_without_ms(r) for r in outs[w]] == list(ref.values())
    # the same records (scores to 1e-9), and the same drawings and crops under the same names
    assert [_without_ms(r) for r in outs["1"]] == [_without_ms(r) for r in outs["2"]]
    for kind in ("draw", "crops"):
        a, b = sorted(os.listdir(tmp_path / f"{kind}1")), sorted(os.listdir(tmp_path / f"{kind}2"))
        assert a == b and a and not any(n.startswith(".") for n in b)
        for name in a:
            assert (tmp_path / f"{kind}1" / name).read_bytes() == (tmp_path / f"{kind}2" / name).read_bytes()


def test_reference_calls_detect_two_images_at_a_time_in_input_order(tmp_path, monkeypatch):
    import threading

    from textloc import cli
    from textloc.batch import Processor

    d = _folder(tmp_path, 9)
    ref = _reference(_listing(d), TextLocalizer(backend="reference"))
    seen = []
    real = Processor.process

    cv_threads = []

    def spy(self, *args, **kwargs):
        seen.append(threading.current_thread().name)
        cv_threads.append(cv2.getNumThreads())
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Processor, "process", spy)
    out = tmp_path / "out.jsonl"
    before = cv2.getNumThreads()
    assert cli.main(["detect", str(d), "--backend", "reference", "--json", str(out)]) == 1  # (the broken file)
    # OpenCV on one thread while the calls run side by side, and as it was afterwards
    assert cv2.getNumThreads() == before and set(cv_threads) == {1 if len(set(seen)) > 1 else before}
    assert [r["image"] for r in _records(out)] == list(ref)  # each once, in input order
    assert [_without_ms(r) for r in _records(out)] == list(ref.values())
    threads = min(cli.REFERENCE_THREADS, len(os.sched_getaffinity(0)))  # (2 on a machine of 2 CPUs or more)
    assert len(seen) == len(ref) and len(set(seen)) == threads
    assert threads == 1 or all(name.startswith("textloc-detect") for name in seen)
    # drawings asked for (named in input order as they are made): one image at a time, in this thread
    seen.clear()
    assert cli.main(["detect", str(d), "--backend", "reference", "--json", str(out), "--draw", str(tmp_path / "dr")]) == 1
    assert seen == [threading.current_thread().name] * len(ref)
    assert [_without_ms(r) for r in _records(out)] == list(ref.values())


@pytest.mark.slow
def test_workers_option_is_checked():
    p = run("detect", "x.png", "--workers", "0")
    assert p.returncode == 2 and "expected 'auto' or an integer >= 1, got '0'" in p.stderr


def test_auto_workers_one_per_cpu_only_for_large_folders():
    from textloc.cli import AUTO_WORKERS_FROM, _workers_for

    cpus = len(os.sched_getaffinity(0))
    assert _workers_for(None, AUTO_WORKERS_FROM - 1) == 1
    assert _workers_for(None, AUTO_WORKERS_FROM) == cpus
    assert _workers_for(4, 3) == 3 and _workers_for(2, 10) == 2


# ------------------------------------------------------------------------------------ crashes
def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _workers(pids):
    """Those of ``pids`` that are live worker processes (multiprocessing's spawned children)."""
    alive = []
    for k in pids:
        try:
            if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes():
                alive.append(k)
        except OSError:
            pass
    return alive


def _kill_when(proc, out: Path, lines: int, timeout=300):
    """SIGKILL ``proc`` once ``out`` holds at least ``lines`` lines."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        if out.exists() and out.read_bytes().count(b"\n") >= lines:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)


@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigkill_then_resume_writes_every_image_exactly_once(tmp_path, workers):
    d = _folder(tmp_path, 24)
    ref = _reference(_listing(d))
    out = tmp_path / "out.jsonl"
    rng = np.random.default_rng(int(workers))
    proc = subprocess.Popen([sys.executable, "-m", "textloc", "detect", d, "--workers", workers, "--json", out],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _kill_when(proc, out, int(rng.integers(3, len(ref) - 3)))
    kids = _children(proc.pid)
    first = _records(out)  # complete lines only, every one valid JSON
    assert 3 <= len(first) < len(ref)
    assert [r["image"] for r in first] == list(ref)[: len(first)]
    t0 = time.monotonic()  # the workers of a killed parent see their pipe close and exit
    while _workers(kids) and time.monotonic() - t0 < 60:
        time.sleep(0.1)
    assert not _workers(kids)
    p = run("detect", d, "--workers", workers, "--json", out, "--resume")
    assert p.returncode == 0, p.stderr  # (the broken file, second, was in the first part: this run had no failure)
    assert f"{len(first)} image(s) already in" in p.stderr
    recs = _records(out)
    assert [r["image"] for r in recs] == list(ref)
    assert [_without_ms(r) for r in recs] == list(ref.values())
    again = run("detect", d, "--json", out, "--resume")  # nothing left: nothing written
    assert again.returncode == 0 and _records(out) == recs and "0 to do" in again.stderr


def test_resume_cuts_an_incomplete_last_line_and_refuses_a_foreign_file(tmp_path):
    out = tmp_path / "out.jsonl"
    out.write_bytes(b'{"image": "a.png", "regions": []}\n{"image": "b.png", "error": "x"}\n{"image": "c.p')
    done, records, dropped = read_done(out)
    assert dropped == len(b'{"image": "c.p') and out.read_bytes().endswith(b'"x"}\n')
    assert done == {"a.png": 1, "b.png": 1} and [r["image"] for r in records] == ["a.png", "b.png"]
    todo, skipped = skip_done([("a.png", "a"), ("c.png", "c"), ("a.png", "a"), ("b.png", "b")], done)
    assert todo == [("c.png", "c"), ("a.png", "a")] and skipped == [("a.png", "a"), ("b.png", "b")]
    assert read_done(tmp_path / "missing.jsonl") == ({}, [], 0)
    foreign = tmp_path / "notes.jsonl"
    foreign.write_text('{"image": "a.png"}\n[1, 2]\n')
    with pytest.raises(ValueError, match=r"notes.jsonl, line 2: not a textloc detect record"):
        read_done(foreign)
    assert foreign.read_text() == '{"image": "a.png"}\n[1, 2]\n'  # left as it was


def test_writer_appends_whole_lines_and_needs_no_fsync_on_dev_null(tmp_path):
    out = tmp_path / "o.jsonl"
    with JsonlWriter(out) as w:
        w.write('{"image": "a"}\n')
    with JsonlWriter(out, append=True) as w:
        w.write('{"image": "b", "x": "%s"}\n' % ("y" * 100000))  # (larger than a pipe or page)
    assert [r["image"] for r in _records(out)] == ["a", "b"]
    with JsonlWriter(os.devnull) as w:
        w.write("{}\n")


@pytest.mark.slow
@pytest.mark.parametrize("flags, what", [
    (["--resume"], "--resume takes up a JSON Lines file: give --json OUT.jsonl, got no --json"),
    (["--resume", "--json", "-"], "got --json -"),
    (["--only-text", "--draw", "D"], "--only-text gives no regions to draw or cut out"),
    (["--dask", "tcp://127.0.0.1:1", "--crops", "D"], "--dask writes no drawings or crops"),
    (["--dask", "tcp://127.0.0.1:1", "--workers", "2"], "--dask and --workers do not go together"),
    (["--decode", "reduced", "--draw", "D"], "--decode reduced gives no full image"),
])
def test_options_that_do_not_go_together_exit_2(flags, what):
    p = run("detect", "x.png", *flags)
    assert p.returncode == 2 and what in p.stderr and p.stderr.count("\n") <= 2, p.stderr


# a sitecustomize for the worker processes: the one that gets "crash*.png" dies as a decoder's
# segfault would (os._exit without a word), every time; the parent never detects in-process with --workers 2
CRASHER = """
import os, signal
try:
    import textloc.batch as _b
except Exception:
    _b = None
if _b is not None and os.environ.get("TEXTLOC_TEST_CRASH"):
    _process = _b.Processor.process
    def process(self, shown, path, **kw):
        if os.path.basename(path).startswith("crash"):
            os.kill(os.getpid(), signal.SIGKILL)
        return _process(self, shown, path, **kw)
    _b.Processor.process = process
"""


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_replaced_and_an_image_that_kills_twice_is_an_error(tmp_path):
    d = _folder(tmp_path, 20, bad=False)
    img, _ = text_scene(3, dark_text=True)
    cv2.imwrite(str(d / "crash.png"), img)
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(CRASHER)
    paths = _listing(d)
    ref = _reference(paths)
    out = tmp_path / "out.jsonl"
    env = dict(_env(hook), TEXTLOC_TEST_CRASH="1")
    proc = subprocess.Popen([sys.executable, "-m", "textloc", "detect", d, "--workers", "2", "--json", out],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # and one worker killed from outside once the run is under way
    t0 = time.monotonic()
    while time.monotonic() - t0 < 300 and not (out.exists() and out.read_bytes().count(b"\n") >= 3):
        time.sleep(0.01)
    workers = _children(proc.pid)
    killed = _workers(workers)[:1]
    assert killed, workers
    os.kill(killed[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    recs = _records(out)
    assert [r["image"] for r in recs] == paths  # every image once, in order
    crash = str(d / "crash.png")
    for r in recs:
        if r["image"] == crash:
            assert r["error"] == ("its worker process was killed by SIGKILL while detecting it, twice (a crash in "
                                  "a decoder or kernel?); the image is given up")
        else:
            assert _without_ms(r) == ref[r["image"]]
    assert f"textloc: error: {crash}: its worker process was killed by SIGKILL" in err


# ------------------------------------------------------------------------------------ --only-text
def test_contains_text_is_its_old_definition_and_detect(tmp_path):
    # contains_text skips the output stage: it must answer bool(verified()[2]) (its definition
    # before) and whether detect() finds a region, on scenes with and without text
    loc = TextLocalizer()
    images = [text_scene(s, dark_text=bool(s % 2), h=200 + 20 * (s % 4), w=300)[0] for s in range(12)]
    images += [noise(s, 200, 300) for s in range(4)] + [np.full((100, 120), 128, np.uint8)]
    answers = []
    for img in images:
        old = bool(loc.verified(loc._working_gray(img))[2])
        assert loc.contains_text(img) == old == bool(loc.detect(img))
        answers.append(old)
    assert any(answers) and not all(answers)  # (both answers occur)


@pytest.mark.slow
def test_only_text_lists_the_images_contains_text_finds(tmp_path):
    d = _folder(tmp_path, 10)
    loc = TextLocalizer()
    paths = _listing(d)
    want = []
    for p in paths:
        try:
            img = read_image(p)
        except Exception:  # noqa: BLE001
            continue
        if loc.contains_text(img):
            want.append((p, img.shape[1], img.shape[0]))
    assert 0 < len(want) < len(paths) - 1
    p = run("detect", d, "--only-text")
    assert p.returncode == 1 and p.stdout.splitlines() == [w[0] for w in want]
    out = tmp_path / "t.jsonl"
    p2 = run("detect", d, "--only-text", "--json", out, "--workers", "2")
    recs = _records(out)
    assert [(r["image"], r["width"], r["height"]) for r in recs if "error" not in r] == want
    assert all(set(r) == {"image", "width", "height", "ms"} for r in recs if "error" not in r)
    assert [r["image"] for r in recs if "error" in r] == [str(d / "broken.png")] and p2.returncode == 1


# ------------------------------------------------------------------------------------ reduced decoding
def _with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """``jpeg`` with an APP1 EXIF segment whose only tag is Orientation (0x0112)."""
    tiff = b"II*\x00" + (8).to_bytes(4, "little") + (1).to_bytes(2, "little")
    tiff += (0x0112).to_bytes(2, "little") + (3).to_bytes(2, "little") + (1).to_bytes(4, "little")
    tiff += orientation.to_bytes(2, "little") + b"\x00\x00" + (0).to_bytes(4, "little")
    body = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + (len(body) + 2).to_bytes(2, "big") + body + jpeg[2:]


def test_reduced_decoding_is_opencvs_scaled_decoder_in_the_stored_grid(tmp_path):
    from textloc._image import read_reduced

    img, _ = text_scene(11, dark_text=True, h=1200, w=1700)
    ok, buf = cv2.imencode(".jpg", img)
    data = _with_exif_orientation(buf.tobytes(), 6)  # "rotate 90°": ignored, as read_image ignores it
    p = tmp_path / "r.jpg"
    p.write_bytes(data)
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_2).shape == (850, 600)  # (applied)
    for side, k in ((800, 2), (425, 4), (212, 8), (851, 1), (None, 1)):
        got, size = read_reduced(p, side)
        assert size == (1700, 1200)
        if k == 1:
            assert np.array_equal(got, read_image(p))
        else:
            flag = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
                    8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[k]
            want = cv2.imdecode(np.frombuffer(data, np.uint8), flag | cv2.IMREAD_IGNORE_ORIENTATION)
            assert want.shape == (-(-1200 // k), -(-1700 // k)) and np.array_equal(got, want)
    png = tmp_path / "r.png"
    cv2.imwrite(str(png), img)
    got, size = read_reduced(png, 400)  # not a JPEG: decoded in full
    assert np.array_equal(got, read_image(png)) and size == (1700, 1200)


def test_detect_reduced_reports_the_full_images_pixels():
    # a copy at exactly half size, detected with detect_reduced((W, H)), gives the regions of that
    # copy scaled by 2 (the same working image: no resize at max_side 800 for 800 x 600)
    img, _ = text_scene(5, dark_text=True, h=600, w=800)
    loc = TextLocalizer()
    small = loc.detect(img)
    big = loc.detect_reduced(img, (1600, 1200))
    assert len(big) == len(small) > 0
    for b, s in zip(big, small):
        # (boxes are fractional at the coarse scales: floor/ceil after scaling moves an edge by < 2 px)
        assert all(abs(getattr(b, k) - 2 * getattr(s, k)) <= 1 for k in "xy")
        assert all(abs(getattr(b, k) - 2 * getattr(s, k)) <= 2 for k in "wh")
        assert np.allclose(np.array(b.polygon), 2 * np.array(s.polygon), atol=0.02) and b.score == s.score
    with pytest.raises(ValueError, match="size must be at least the image's"):
        loc.detect_reduced(img, (400, 300))


@pytest.mark.slow
def test_decode_reduced_keeps_the_json_in_the_stored_images_pixels(tmp_path):
    img, _ = text_scene(9, dark_text=False, h=1200, w=1600)
    p = tmp_path / "big.jpg"
    cv2.imwrite(str(p), img)
    from textloc._image import read_reduced

    gray, size = read_reduced(p, 800)
    want = [r.to_dict() for r in TextLocalizer().detect_reduced(gray, size)]
    q = run("detect", p, "--decode", "reduced", "--json", "-")
    assert q.returncode == 0, q.stderr
    rec = json.loads(q.stdout)
    assert (rec["width"], rec["height"]) == (1600, 1200) and want
    assert _without_ms(rec)["regions"] == _without_ms({"regions": want})["regions"]


# ------------------------------------------------------------------------------------ Dask
HIDE_DASK = "import sys\nsys.modules.update(dict.fromkeys(('distributed', 'dask', 'dask.distributed')))\n"


@pytest.mark.slow
def test_dask_missing_exits_2_naming_the_install(tmp_path):
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "sitecustomize.py").write_text(HIDE_DASK)
    p = run("detect", REPO / "examples" / "doorplate.png", "--dask", "tcp://127.0.0.1:8786", extra_path=hide)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1] == ("textloc: error: Dask is not installed (dask.distributed); "
                                                 "install it with: pip install '.[dask]'")


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed", reason="pip install '.[dask]'")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, worker_dashboard_address=None) as c:
        yield c


@pytest.mark.slow
def test_dask_local_cluster_gives_the_serial_results(tmp_path, cluster):
    distributed = pytest.importorskip("distributed")
    from textloc import batch

    d = _folder(tmp_path, 12)
    ref = _reference(_listing(d))
    with distributed.Client(cluster) as client:
        recs = batch.detect_many([d], client=client, chunk=3, show_progress=False)
        assert [_without_ms(r) for r in recs] == list(ref.values())  # image for image, in input order
        # one localizer per worker process, made once and reused by all its tasks
        made = client.run(lambda: [(o.preset, id(p)) for o, p in batch._PROCESSORS.items()])
        assert len(made) == 2 and all(len(v) == 1 for v in made.values())
        again = client.run(lambda: [id(p) for p in batch._PROCESSORS.values()])
        batch.detect_many([d], client=client, chunk=5, show_progress=False)
        assert client.run(lambda: [id(p) for p in batch._PROCESSORS.values()]) == again
        texts = batch.detect_many([d], client=client, only_text=True, show_progress=False)
        assert [r["image"] for r in texts if "error" not in r] == [k for k, v in ref.items() if v.get("regions")]
        assert [r["image"] for r in texts if "error" in r] == [k for k, v in ref.items() if "error" in v]
        out = tmp_path / "d.jsonl"
        summary = batch.detect_many([d], client=client, out=out, show_progress=False)
        assert summary.images == len(ref) and summary.failed == 1 and summary.skipped == 0
        assert [_without_ms(r) for r in _records(out)] == list(ref.values())
    # the command, pointed at the cluster's scheduler
    p = run("detect", d, "--dask", cluster.scheduler_address, "--json", tmp_path / "cli.jsonl")
    assert p.returncode == 1, p.stderr
    assert [_without_ms(r) for r in _records(tmp_path / "cli.jsonl")] == list(ref.values())
