"""Threads and processes: one shared localizer in 8 threads, and two spawned processes side by side.

(``test_localizer.py::test_threads_get_the_serial_results`` maps 12 images
over 6 threads; here 8 threads start together at a barrier, mix sizes,
colour and grey frames and failing calls, and the kernels are also called
directly from 8 threads.)
"""

import multiprocessing
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import tikernels
from textloc import ImageError, TextLocalizer
from tikernels import reference
from _synth import noise, text_scene

N_THREADS = 8


def _frames():
    frames = []
    for i in range(12):
        h, w = [(480, 640), (240, 320), (333, 517), (600, 800)][i % 4]
        img, _ = text_scene(40 + i, dark_text=bool(i % 2), h=h, w=w)
        if i % 3 == 0:
            img = np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))  # BGR
        frames.append(img)
    frames.append(noise(5, 200, 300))
    return frames


def _as_dicts(regions):
    return [r.to_dict() for r in regions]


def _run_threads(fn, n=N_THREADS):
    """Run ``fn(k)`` in ``n`` threads released together; return results by thread, re-raising any error."""
    barrier = threading.Barrier(n)
    results, errors = [None] * n, []

    def body(k):
        try:
            barrier.wait(timeout=60)
            results[k] = fn(k)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=body, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not any(t.is_alive() for t in threads), "a thread hung"
    if errors:
        raise errors[0]
    return results


@pytest.mark.slow
def test_one_localizer_shared_by_8_threads_gives_the_serial_results():
    loc = TextLocalizer(backend="taichi")  # (the kernels' lock and runtime are what is shared)
    frames = _frames()
    serial = [_as_dicts(loc.detect(f)) for f in frames]
    assert sum(map(len, serial)) >= 10, "the frames must have text for the comparison to mean anything"

    def work(k):
        out = {}
        order = list(range(len(frames)))[k:] + list(range(len(frames)))[:k]  # threads start on different frames
        for rep in range(2):
            for i in order:
                got = _as_dicts(loc.detect(frames[i]))
                out.setdefault(i, []).append(got)
                if (i + k + rep) % 4 == 0:  # failing calls interleaved with good ones
                    with pytest.raises(ImageError):
                        loc.detect(np.zeros((0, 5), np.uint8))
        return out

    for out in _run_threads(work):
        for i, runs in out.items():
            for got in runs:
                assert got == serial[i], f"frame {i} differs from the serial result"  # exact, scores included


@pytest.mark.slow
def test_kernels_called_from_8_threads_match_the_references():
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (int(rng.integers(20, 300)), int(rng.integers(20, 400))), dtype=np.uint8)
              for _ in range(N_THREADS * 2)]

    def calls(img):
        rects = [(0, 0, img.shape[1], img.shape[0]), (3, 2, 7, 5)]
        return [
            ("erode", tikernels.erode(img, (3, 5)), reference.erode(img, (3, 5))),
            ("closing", tikernels.closing(img, (1, 9)), reference.closing(img, (1, 9))),
            ("box_filter", tikernels.box_filter(img, (3, 4)), reference.box_filter(img, (3, 4))),
            ("candidate_map", tikernels.candidate_map(img, threshold_mode="otsu")[0],
             reference.candidate_map(img, threshold_mode="otsu")[0]),
            ("label", tikernels.label(img > 128)[0], reference.label(img > 128)[0]),
            ("dwt_moments", tikernels.dwt_moments(img, rects), reference.dwt_moments(img, rects)),
        ]

    def work(k):
        return [calls(images[j]) for j in (k, k + N_THREADS, k)]

    for out in _run_threads(work):
        for res in out:
            for name, ours, ref in res:
                if name == "label":  # same components, possibly numbered differently: compare as sets
                    assert sorted(map(tuple, ours.tolist())) == sorted(map(tuple, ref.tolist())), name
                elif name == "dwt_moments":
                    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9, err_msg=name)
                else:
                    np.testing.assert_array_equal(ours, ref, err_msg=name)


_FIRST_USE_IN_A_THREAD = textwrap.dedent(
    """
    import sys, threading
    import numpy as np
    import textloc, tikernels
    from _synth import text_scene

    loc = textloc.TextLocalizer(backend="taichi").warmup()  # the Taichi runtime starts on the main thread
    big = text_scene(1, dark_text=True, h=3000, w=4000)[0]  # more scratch than the warm-up made
    expected = None
    results = []

    def work():
        try:
            results.append([r.to_dict() for r in loc.detect(big)])
            tikernels.erode(np.zeros((64, 64), np.uint8), (3, 3))  # first erode, from a thread
        except Exception as exc:
            results.append(f"{type(exc).__name__}: {exc}")

    for _ in range(2):
        t = threading.Thread(target=work)
        t.start()
        t.join()
    ref = [r.to_dict() for r in loc.detect(big)]
    print("OK" if results[0] == ref and results[1] == ref else f"FAILED {str(results)[:300]}")
    """
)


# Regression: Taichi builds field trees only on the thread that called ti.init; tikernels/_runtime.py
# keeps the runtime on a thread of its own so that first use and scratch growth work from any thread.
@pytest.mark.slow
def test_first_use_and_scratch_growth_on_a_worker_thread(tmp_path):
    import os
    import subprocess
    from pathlib import Path

    here = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(here.parent), str(here)]))
    r = subprocess.run([sys.executable, "-c", _FIRST_USE_IN_A_THREAD], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), (r.returncode, r.stdout[-500:], r.stderr[-500:])


_WORKER = textwrap.dedent(
    """
    import os
    import time


    def work(seeds, barrier, queue):
        import textloc
        from _synth import text_scene

        loc = textloc.TextLocalizer(backend="taichi").warmup()
        barrier.wait(timeout=300)  # both runtimes are up: detect side by side from here
        t0 = time.time()
        out = [[r.to_dict() for r in loc.detect(text_scene(s, dark_text=bool(s % 2))[0])] for s in seeds]
        queue.put((os.getpid(), t0, time.time(), out))
    """
)


@pytest.mark.slow
def test_two_spawned_processes_work_side_by_side(tmp_path, monkeypatch):
    (tmp_path / "textloc_spawn_worker.py").write_text(_WORKER)
    monkeypatch.syspath_prepend(str(tmp_path))  # the children get the parent's sys.path
    import textloc_spawn_worker

    ctx = multiprocessing.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    seeds = [[60, 61, 62, 63], [64, 65, 66, 67]]
    procs = [ctx.Process(target=textloc_spawn_worker.work, args=(s, barrier, queue)) for s in seeds]
    for p in procs:
        p.start()
    results = []
    deadline = time.monotonic() + 600
    while len(results) < 2 and time.monotonic() < deadline:
        try:
            results.append(queue.get(timeout=5))
        except Exception:  # queue.Empty: check the children are still alive
            assert all(p.is_alive() or p.exitcode == 0 for p in procs), [p.exitcode for p in procs]
    for p in procs:
        p.join(timeout=60)
    assert [p.exitcode for p in procs] == [0, 0]
    assert len({pid for pid, *_ in results}) == 2
    loc = TextLocalizer(backend="taichi")
    by_first_seed = {}
    for pid, t0, t1, out in results:
        for s_list in seeds:
            expected = [[r.to_dict() for r in loc.detect(text_scene(s, dark_text=bool(s % 2))[0])] for s in s_list]
            if out == expected:
                by_first_seed[s_list[0]] = (t0, t1)
    assert set(by_first_seed) == {60, 64}, "each process must give the in-process results for its frames"
    del sys.modules["textloc_spawn_worker"]
