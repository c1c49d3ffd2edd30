"""The runtime and its process (tikernels/_process.py; issue 28, items 1, 2, 5, 6, 11): fork, the kernel
cache's lock, the environment, stdout while the kernels load, and no first-call compile after warmup()."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tikernels import _process

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "doorplate.png"


def _run(code, *args, timeout=300, unset=(), **env):
    e = dict(os.environ, PYTHONPATH=str(REPO), **env)
    for name in unset:
        e.pop(name, None)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], capture_output=True,
                          text=True, env=e, timeout=timeout, cwd=REPO)


FORK = """
    import multiprocessing as mp, sys, cv2, textloc
    img = cv2.imread(sys.argv[1])
    loc = textloc.TextLocalizer(backend=sys.argv[2]).warmup()
    want = [(r.x, r.y, r.w, r.h, r.words) for r in loc.detect(img)]
    def work(_):
        try:
            return [(r.x, r.y, r.w, r.h, r.words) for r in loc.detect(img)] == want
        except textloc.TextlocError as exc:
            return str(exc)
    with mp.get_context("fork").Pool(2) as pool:
        print(pool.map(work, range(4)))
"""


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["auto", "taichi"])
def test_fork_after_a_kernel_ran_never_hangs(backend):
    """(It used to wait forever inside the launch.) 'auto' children keep to the reference calls (the same
    regions) and say so once each; 'taichi' children get a TextlocError naming the start methods."""
    p = _run(FORK, EXAMPLE, backend, timeout=120)
    assert p.returncode == 0, p.stderr
    out = p.stdout.strip()
    if backend == "auto":
        assert out == "[True, True, True, True]", out
        assert "forked after the Taichi kernels had loaded: it uses the reference calls" in p.stderr
    else:
        assert out.count("use the 'spawn' or 'forkserver' start method") == 4, out


@pytest.mark.slow
def test_forked_child_of_a_started_runtime_refuses_at_once():
    """The flag and the lock: after fork, a launch raises before touching the (held, then reset) lock."""
    code = """
        import os, tikernels, numpy as np
        from tikernels import _runtime
        tikernels.label(np.eye(4, dtype=np.uint8))
        _runtime.LOCK.acquire()           # held in the parent while it forks: the child must not wait for it
        pid = os.fork()
        if pid == 0:
            try:
                tikernels.label(np.eye(4, dtype=np.uint8))
                os._exit(3)
            except tikernels.ForkedRuntimeError:
                os._exit(0 if tikernels.forked() and _runtime.LOCK.acquire(timeout=1) else 4)
        _, status = os.waitpid(pid, 0)
        print(os.waitstatus_to_exitcode(status), tikernels.forked())
    """
    p = _run(code, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["0", "False"]


@pytest.mark.slow
def test_a_stale_cache_lock_is_removed_but_not_a_live_ones(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "ticache.lock").touch()  # left by a process killed while writing the cache
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent("""
        import sys, time
        from tikernels import _process
        _process.claim_cache(sys.argv[1]); print("claimed", flush=True); time.sleep(60)
    """), str(tmp_path / "busy")], stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(REPO)))
    try:
        assert holder.stdout.readline().strip() == "claimed"
        (tmp_path / "busy" / "ticache.lock").touch()  # the live process's own lock: must stay
        code = "import sys; from tikernels import _process; print(_process.claim_cache(sys.argv[1]))"
        p = _run(code, cache)
        assert p.returncode == 0 and p.stdout.strip() == str(cache), p.stderr
        assert not (cache / "ticache.lock").exists()
        assert p.stderr.strip() == (f"tikernels: removed a stale kernel-cache lock left by a process that died "
                                    f"while writing it ({cache / 'ticache.lock'})")
        p = _run(code, tmp_path / "busy")
        assert p.returncode == 0 and (tmp_path / "busy" / "ticache.lock").exists() and p.stderr == "", p.stderr
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()


def test_an_unusable_cache_folder_falls_back_to_a_private_one(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = "import sys; from tikernels import _process; print(_process.claim_cache(sys.argv[1]))"
    p = _run(code, blocker / "cache")
    assert p.returncode == 0, p.stderr
    private = p.stdout.strip()
    assert os.path.isdir(private) and "textloc-taichi-" in private
    (line,) = p.stderr.splitlines()
    assert line.startswith(f"tikernels: cannot use the kernel cache {blocker / 'cache'} (") and "TEXTLOC_CACHE_DIR" in line


@pytest.mark.slow
@pytest.mark.parametrize("value", ["0", "-1", "abc", "1000", "2.5"])
def test_a_bad_thread_count_is_a_usage_error(value):
    """(0 killed the process with SIGFPE, -1 gave exit 4 'vector::_M_default_append', abc a Python error.)"""
    p = subprocess.run([sys.executable, "-m", "textloc", "detect", str(EXAMPLE), "--backend", "taichi"],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(REPO),
                                                                TEXTLOC_NUM_THREADS=value), timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1] == (f"textloc: error: TEXTLOC_NUM_THREADS must be an integer in "
                                                 f"[1, 256] (unset: one per CPU), got {value!r}")
    with pytest.raises(_process.RuntimeSettingError, match="TEXTLOC_PIN_THREADS must be 0 or 1"):
        _process.env_settings({"TEXTLOC_PIN_THREADS": "yes"})
    assert _process.env_settings({}) == (None, True) and _process.env_settings({"TEXTLOC_NUM_THREADS": " 3 "}) == (3, True)


@pytest.mark.slow
def test_home_unset_works():
    """(Taichi aborted with a C++ assertion, exit 134, even with TEXTLOC_CACHE_DIR set.)"""
    code = """
        import sys, cv2, textloc
        print(len(textloc.TextLocalizer(backend="taichi").warmup().detect(cv2.imread(sys.argv[1]))))
    """
    p = _run(code, EXAMPLE, unset=("HOME",))
    assert p.returncode == 0, p.stderr
    assert int(p.stdout) >= 2


def test_only_the_loading_threads_output_goes_to_stderr():
    """Taichi prints while it imports and starts; with the kernels loading beside detection, a process-wide
    redirect sent the main thread's results to stderr meanwhile (they vanished from a pipe)."""
    code = """
        import sys, threading
        from tikernels._process import stdout_of_this_thread_to_stderr
        inside, done = threading.Event(), threading.Event()
        def loader():
            with stdout_of_this_thread_to_stderr():
                print("from the loader")
                inside.set()
                done.wait()
        t = threading.Thread(target=loader); t.start(); inside.wait()
        print("result of the main thread")
        done.set(); t.join()
        print("after")
    """
    p = _run(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == ["result of the main thread", "after"]
    assert p.stderr.splitlines() == ["from the loader"]


@pytest.mark.slow
def test_warmup_leaves_no_kernel_to_compile_at_the_first_detect():
    """(The first detect() after warmup() compiled stroke_stats: 0.4-0.7 s.) Every kernel's first launch
    builds its fast path: none may be built by detect() on real-looking images after warmup()."""
    code = """
        import sys, cv2, numpy as np, textloc
        from tikernels import _launch
        for preset in ("default", "paper", "fast"):
            loc = textloc.TextLocalizer(preset=preset, backend="taichi").warmup()
            built = []
            orig = _launch._FastLaunch.build
            _launch._FastLaunch.build = classmethod(lambda cls, k, a: built.append(k) or orig.__func__(cls, k, a))
            try:
                img = cv2.imread(sys.argv[1])
                n = len(loc.detect(img)) + len(loc.detect(cv2.resize(img, (1280, 960))))
            finally:
                _launch._FastLaunch.build = orig
            print(preset, n > 0, len(built))
    """
    p = _run(code, EXAMPLE)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["default", "True", "0", "paper", "True", "0", "fast", "True", "0"], p.stdout
