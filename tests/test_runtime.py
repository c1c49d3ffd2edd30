"""The one owner of the Taichi runtime (tikernels/_runtime.py)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tikernels

REPO = Path(__file__).resolve().parents[1]


def _py(code, **env):
    e = dict(os.environ, PYTHONPATH=str(REPO), **env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=300)


def test_import_does_not_start_or_import_taichi():
    p = _py("import sys, tikernels, textloc; print('taichi' in sys.modules, tikernels.is_initialized())")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "False"]


def test_nothing_but_results_on_stdout():
    code = ("import numpy as np, tikernels; "
            "s, _ = tikernels.label(np.eye(5, dtype=np.uint8)); print('n', len(s))")
    p = _py(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout == "n 1\n"  # the Taichi banner and "Starting on arch" went to stderr
    assert "[Taichi]" in p.stderr


def test_thread_count_from_environment():
    p = _py("import tikernels; print(tikernels.init().num_threads)", TEXTLOC_NUM_THREADS="1")
    assert p.stdout.strip() == "1", p.stderr


def test_init_is_idempotent_and_never_reinitialises():
    info = tikernels.init()
    stats, _ = tikernels.label(np.ones((3, 3), np.uint8))
    assert tikernels.init() is info
    assert tikernels.init(num_threads=info.num_threads, cache_dir=info.cache_dir) is info
    assert tikernels.runtime_info() is info and tikernels.is_initialized()
    with pytest.raises(ValueError, match=r"already running with num_threads=\d+; got num_threads=\d+"):
        tikernels.init(num_threads=info.num_threads + 1)
    with pytest.raises(ValueError, match=r"already running with cache_dir="):
        tikernels.init(cache_dir="/somewhere/else")
    # kernels and their cached buffers still work after the refused re-init
    again, _ = tikernels.label(np.ones((3, 3), np.uint8))
    np.testing.assert_array_equal(stats, again)
    assert info.to_dict()["taichi_version"] == "1.7.4"


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_num_threads(bad):
    with pytest.raises(ValueError, match=r"num_threads must be a positive int, got"):
        tikernels.init(num_threads=bad)
