"""The one owner of the Taichi runtime (tikernels/_runtime.py), its launch fast path (_launch.py),
thread pinning (_pinning.py) and front-end patches (_frontend.py)."""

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


@pytest.mark.slow
def test_nothing_but_results_on_stdout():
    code = ("import numpy as np, tikernels; "
            "s, _ = tikernels.label(np.eye(5, dtype=np.uint8)); print('n', len(s))")
    p = _py(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout == "n 1\n"  # the Taichi banner and "Starting on arch" went to stderr
    assert "[Taichi]" in p.stderr


@pytest.mark.slow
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


def _single_cpu_threads():
    """{thread id: its CPU} of this process's threads allowed on exactly one CPU (Linux)."""
    out = {}
    for t in os.listdir("/proc/self/task"):
        try:
            cpus = os.sched_getaffinity(int(t))
        except OSError:  # the thread ended meanwhile
            continue
        if len(cpus) == 1:
            out[int(t)] = next(iter(cpus))
    return out


def _run_ns(tid):
    with open(f"/proc/self/task/{tid}/schedstat") as f:
        return int(f.read().split()[0])


@pytest.mark.slow
def test_pool_threads_are_pinned_one_per_cpu():
    info = tikernels.init()
    if not info.pinned_cpus:
        pytest.skip("pool not pinned here (one CPU, not one pool thread per CPU, TEXTLOC_PIN_THREADS=0 "
                    "or no sched_setaffinity)")
    assert len(info.pinned_cpus) == info.num_threads and len(set(info.pinned_cpus)) == info.num_threads
    # (other libraries in this process may pin threads of their own too: ONNX Runtime's, after a reading test)
    pinned = _single_cpu_threads()
    cpus = sorted(pinned.values())
    assert all(cpus.count(c) >= list(info.pinned_cpus).count(c) for c in set(info.pinned_cpus)), (cpus, info)
    # Taichi's pool is among them: a pinned thread on each of its CPUs runs when a parallel loop is launched
    before = {t: _run_ns(t) for t in pinned}
    img = np.random.default_rng(0).integers(0, 256, (480, 640), dtype=np.uint8)
    for _ in range(20):
        tikernels.candidate_regions([img], close_sizes=[(3, 15)])
    ran = {pinned[t] for t in pinned if _run_ns(t) > before[t]}
    assert ran >= set(info.pinned_cpus), (before, {t: _run_ns(t) for t in pinned})
    assert tikernels.init(pin_threads=True) is info
    with pytest.raises(ValueError, match=r"already running with pin_threads=True; got pin_threads=False"):
        tikernels.init(pin_threads=False)


@pytest.mark.slow
def test_no_pinning_with_fewer_threads_than_cpus():
    cpus = len(os.sched_getaffinity(0))
    if cpus < 2:
        pytest.skip("one CPU")
    p = _py("import tikernels; print(tikernels.init().pinned_cpus)", TEXTLOC_NUM_THREADS=str(cpus - 1))
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "()"


def test_pinning_is_all_or_none(monkeypatch):
    from tikernels import _pinning

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one CPU")
    calls = []

    def setaff(tid, mask):
        calls.append((tid, set(mask)))
        if len(calls) == 2:
            raise PermissionError("not allowed")

    monkeypatch.setattr(_pinning.os, "sched_setaffinity", setaff)
    threads = list(range(100, 100 + len(cpus) + 3))
    assert _pinning._pin_workers(threads, len(cpus)) == ()
    # the first pool thread was pinned, the second refused: the first is given all the CPUs back
    assert calls[:2] == [(threads[3], {cpus[0]}), (threads[4], {cpus[1]})]
    assert calls[2:] == [(threads[3], set(cpus))]
    calls.clear()
    assert _pinning._pin_workers(threads, len(cpus) - 1) == () and calls == []  # not one thread per CPU


@pytest.mark.slow
def test_pinning_off_from_environment():
    code = ("import os, tikernels; info = tikernels.init(); "
            "print(info.pinned_cpus, sum(len(os.sched_getaffinity(int(t))) == 1 for t in os.listdir('/proc/self/task')))")
    p = _py(code, TEXTLOC_PIN_THREADS="0")
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["()", "0"]


@pytest.mark.parametrize("bad", [1, "yes", 0.0])
def test_bad_pin_threads(bad):
    with pytest.raises(ValueError, match=r"pin_threads must be a bool or None, got"):
        tikernels.init(pin_threads=bad)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_num_threads(bad):
    with pytest.raises(ValueError, match=r"num_threads must be a positive int, got"):
        tikernels.init(num_threads=bad)


def _demo_kernel():
    from tikernels._runtime import ti_module

    ti = ti_module()
    tikernels.init()

    @ti.kernel
    def k(a: ti.types.ndarray(ndim=1), v: ti.types.ndarray(dtype=ti.types.vector(2, ti.i32), ndim=1),
          s: ti.i32, f: ti.f64) -> ti.i64:
        tot = ti.cast(0, ti.i64)
        for i in range(a.shape[0]):
            a[i] = a[i] * 2 + s
            v[i] = v[i] + 1
            tot += ti.cast(a[i], ti.i64)
        ti.loop_config(serialize=True)
        for _ in range(1):
            a[0] += ti.cast(f, ti.i32)
        return tot

    return k


def test_fast_launch_equals_taichi_path_and_falls_back():
    """After its first (Taichi) call a kernel launches through the fast path: same results as
    Taichi's own ``kernel(*args)``; arguments of another kind go through Taichi again."""
    from tikernels._launch import launch

    k = _demo_kernel()

    def fresh(dtype=np.int32):
        return np.arange(5, dtype=dtype), np.zeros((5, 2), np.int32)

    def expected(s, f=0.0):
        return [2 * i + s + (int(f) if i == 0 else 0) for i in range(5)]

    a, v = fresh()
    assert launch(k, a, v, 3, 1.0) == sum(2 * i + 3 for i in range(5))
    assert a.tolist() == expected(3, 1.0) and (v == 1).all()
    fast = k._tikernels_fast
    assert fast is not None and fast.accepts(fresh() + (3, 1.0))
    for s, f in ((7, 0.0), (-2, 2.0), (2**20, 0.0)):
        (a1, v1), (a2, v2) = fresh(), fresh()
        r1 = launch(k, a1, v1, s, f)  # fast path
        r2 = k(a2, v2, s, f)  # Taichi's
        assert r1 == r2 == sum(2 * i + s for i in range(5))
        assert np.array_equal(a1, a2) and np.array_equal(v1, v2) and a1.tolist() == expected(s, f)
    # another dtype, views, a NumPy scalar, another vector length, a float for an int: Taichi decides
    a, v = fresh()
    for args in ((a.astype(np.int64), v, 1, 0.0), (a[::2], v[::2], 1, 0.0), (a, v, np.int64(1), 0.0),
                 (a, np.zeros((5, 3), np.int32), 1, 0.0), (a, v, 1.5, 0.0)):
        assert not fast.accepts(args)
    a64, v = fresh(np.int64)
    assert launch(k, a64, v, 1, 0.0) == sum(2 * i + 1 for i in range(5)) and a64.tolist() == expected(1)
    with pytest.raises(ValueError, match="contiguous"):
        launch(k, np.arange(10, dtype=np.int32)[::2], np.zeros((5, 2), np.int32), 1, 0.0)
    a, v = fresh()
    assert launch(k, a, v, np.int64(1), 0.0) == sum(2 * i + 1 for i in range(5))
    assert k._tikernels_fast is fast


def test_fast_launch_reuses_its_context_and_sets_what_changed():
    """The fast path keeps one launch context and sets only the arguments that differ from the
    previous launch: every launch must still see its own arrays (also one at the address of the
    previous, with another shape) and scalars."""
    from tikernels._launch import launch

    k = _demo_kernel()

    def model(a, v, s, f):  # what the kernel does, in NumPy
        a[:] = a * 2 + s
        tot = int(a.astype(np.int64).sum())
        a[0] += int(f)
        v += 1
        return tot

    a, v = np.arange(5, dtype=np.int32), np.zeros((5, 2), np.int32)
    b, w = np.arange(8, dtype=np.int32) - 3, np.zeros((8, 2), np.int32)
    launch(k, a.copy(), v.copy(), 0, 0.0)  # through Taichi: builds the fast path
    assert k._tikernels_fast
    steps = [(a, v, 3, 1.0), (a, v, 3, 1.0), (b, w, 3, 1.0), (a, v, 5, 1.0), (b, w, 5, 0.0), (a[:3], v[:3], 5, 0.0),
             (a, v, 5, 0.0), (b, w, -1, 2.0), (b, w, -1, 2.0)]
    for i, (x, y, s, f) in enumerate(steps):
        xm, ym = x.copy(), y.copy()
        want = model(xm, ym, s, f)
        assert launch(k, x, y, s, f) == want, i
        assert np.array_equal(x, xm) and np.array_equal(y, ym), i


def test_kernels_the_fast_path_does_not_cover_go_through_taichi():
    from tikernels._launch import launch
    from tikernels._runtime import ti_module

    ti = ti_module()
    tikernels.init()

    @ti.kernel
    def add(a: ti.types.ndarray(dtype=ti.i32, ndim=1), k: ti.template()):
        for i in range(a.shape[0]):
            a[i] += k

    a = np.zeros(4, np.int32)
    for k in (1, 2, 2):
        launch(add, a, k)
    assert add._tikernels_fast is False and a.tolist() == [5] * 4


def _functions_in(module):
    """Every function defined in ``module``'s source (nested ones too), as code objects."""
    import inspect
    import types

    fns = [inspect.unwrap(v) for v in vars(module).values() if callable(v)]
    todo = [f.__code__ for f in fns if isinstance(f, types.FunctionType) and f.__code__.co_filename == module.__file__]
    seen = []
    while todo:
        code = todo.pop()
        seen.append(code)
        todo += [c for c in code.co_consts if isinstance(c, types.CodeType)]
    return seen


@pytest.mark.slow
@pytest.mark.parametrize("name", ["_candidates_kernel", "_candidates_thresholds", "_bitrows", "_labeling",
                                  "_morphology", "_swar", "_wavelet", "_runtime", "_frontend"])
def test_frontend_source_lookup_equals_inspect(name):
    # the faster front end must hand Taichi the lines inspect would (tikernels._frontend._block_lines;
    # inspect may add comment lines after the last statement, which no parse sees) and the
    # textwrap.fill of each line (_fill)
    import ast
    import importlib
    import inspect
    import textwrap
    import types

    from tikernels import _frontend

    module = importlib.import_module(f"tikernels.{name}")
    codes = [c for c in _functions_in(module) if c.co_name not in ("<lambda>", "<genexpr>", "<listcomp>")
             and not c.co_name.startswith("<")]
    assert len(codes) > 5
    lookup = _frontend._block_lines(lambda obj: pytest.fail(f"fallback used for {obj}"))
    for code in codes:
        # both ways of finding the last line (code positions on Python 3.11+, the syntax tree on 3.10)
        last = _frontend._last_line(code)
        assert last is None or last == _frontend._block_ends(code.co_filename)[code.co_firstlineno], code.co_name
        lines, first = lookup(types.SimpleNamespace(__code__=code))
        ref_lines, ref_first = inspect.getsourcelines(code)
        assert first == ref_first, code.co_name
        assert ref_lines[: len(lines)] == lines, code.co_name
        assert all(not x.strip() or x.strip().startswith("#") for x in ref_lines[len(lines) :]), code.co_name
        assert ast.dump(ast.parse(textwrap.dedent("".join(lines)))) == ast.dump(
            ast.parse(textwrap.dedent("".join(ref_lines)))), code.co_name
        for line in ref_lines + ["\t x\n", "x\r\n", "  \n", "x" * 10000 + "\n"]:
            assert _frontend._fill(line, tabsize=4, width=9999) == textwrap.fill(line, tabsize=4, width=9999)
