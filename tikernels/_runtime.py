"""The one owner of the Taichi runtime.

Taichi keeps a single runtime per process; it is not thread-safe, and a second
``ti.init()`` invalidates every field made before it.  Everything in
``tikernels`` therefore goes through this module:

* :func:`init` starts Taichi on the CPU backend once (idempotent; later calls
  with compatible arguments return the same :class:`RuntimeInfo`).
* :func:`ti_module` returns the imported ``taichi`` module, importing it on
  first use with its banner sent to stderr (it would corrupt piped stdout),
  and with Taichi's network version check disabled.
* :data:`LOCK` serialises every kernel launch: callers from many threads get
  the serial results.
* :func:`launch` runs a kernel's first call through Taichi and the later ones
  through :class:`_FastLaunch` (the same C++ launch with the argument handling
  done once): ~25 us a launch instead of ~130 us.
* Taichi's pool threads are pinned one per CPU (:func:`_pin_workers`, on
  Linux; ``TEXTLOC_PIN_THREADS=0`` or ``init(pin_threads=False)`` turns it
  off): the pool hands a loop's chunks to whichever worker asks first, and
  unpinned the second worker often came too late for any chunk (both had last
  run on one CPU), so one thread did all the work.
* Taichi builds a field tree (``ti.init``, ``FieldsBuilder.finalize``) only on
  the thread that called ``ti.init``; on any other thread it raises and the
  next call crashes the process.  So the runtime lives on one daemon thread of
  its own (:func:`on_runtime_thread`), which starts it and builds every field
  tree; kernels are launched from the calling thread (that is allowed).

Importing ``tikernels`` does not import or start Taichi.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import dataclasses
import functools
import linecache
import queue
import os
import sys
import textwrap
import threading
import types

import numpy as np

__all__ = ["RuntimeInfo", "init", "is_initialized", "runtime_info", "ti_module", "launch", "LOCK",
           "on_runtime_thread"]

#: Re-entrant lock held around every kernel launch (and around :func:`init`).
LOCK = threading.RLock()

_TI = None
_INFO: "RuntimeInfo | None" = None
_PIN: "bool | None" = None  # the pin_threads the runtime was started with


_OWNER: "threading.Thread | None" = None
_TASKS: "queue.SimpleQueue | None" = None


def _serve(tasks):
    while True:
        fn, args, box, done = tasks.get()
        try:
            box.append((True, fn(*args)))
        except BaseException as exc:  # handed back to the caller
            box.append((False, exc))
        done.set()


def _call_on_owner(fn, *args):
    """``fn(*args)`` on the runtime's own thread (call with :data:`LOCK` held; ``fn`` must not take it)."""
    global _OWNER, _TASKS
    if threading.current_thread() is _OWNER:
        return fn(*args)
    with LOCK:
        if _OWNER is None:
            _TASKS = queue.SimpleQueue()
            _OWNER = threading.Thread(target=_serve, args=(_TASKS,), name="tikernels-taichi", daemon=True)
            _OWNER.start()
        box, done = [], threading.Event()
        _TASKS.put((fn, args, box, done))
        done.wait()
    ok, value = box[0]
    if ok:
        return value
    raise value


def on_runtime_thread(fn):
    """Decorator: run ``fn`` on the thread that owns the Taichi runtime, under :data:`LOCK`.

    For code that creates Taichi fields (``ti.FieldsBuilder().finalize()``),
    which Taichi allows only on the thread that called ``ti.init``.  ``fn``
    must not take :data:`LOCK` itself (the caller holds it while it waits).
    """

    @functools.wraps(fn)
    def wrapper(*args):
        runtime_info()
        return _call_on_owner(fn, *args)

    return wrapper


@dataclasses.dataclass(frozen=True)
class RuntimeInfo:
    """How the Taichi runtime was started.

    Attributes
    ----------
    num_threads : int
        Size of Taichi's CPU thread pool.
    cache_dir : str
        Offline kernel-cache directory.
    taichi_version : str
        Version string of the imported taichi package.
    pinned_cpus : tuple of int
        CPU of each pool thread, in the pool's order, when they were pinned
        (:func:`_pin_workers`); empty when not.
    """

    num_threads: int
    cache_dir: str
    taichi_version: str
    pinned_cpus: tuple = ()

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def default_cache_dir() -> str:
    """Per-user offline cache: ``$TEXTLOC_CACHE_DIR`` or ``$XDG_CACHE_HOME/textloc/taichi``."""
    env = os.environ.get("TEXTLOC_CACHE_DIR")
    if env:
        return os.path.abspath(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "textloc", "taichi")


def ti_module():
    """Import taichi (once) with its banner kept off stdout and no network check."""
    global _TI
    if _TI is None:
        with LOCK:
            if _TI is None:
                os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
                os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
                # Taichi takes a stdout that is not sys.__stdout__ (ours, redirected below) for a
                # notebook's and then prints its kernel-print buffer after every launch (~6 us)
                os.environ.setdefault("TI_ENABLE_PYBUF", "0")
                with contextlib.redirect_stdout(sys.stderr), _fast_getframeinfo():
                    import taichi

                _faster_frontend()
                _TI = taichi
    return _TI


def _frame_line(frame) -> str:
    """The source line a frame is executing ('' if unknown), as ``inspect.getframeinfo`` finds it."""
    return linecache.getline(frame.f_code.co_filename, frame.f_lineno, frame.f_globals)


@contextlib.contextmanager
def _fast_getframeinfo():
    """While taichi is imported: ``inspect.getframeinfo(frame)`` reads the frame's one line
    through linecache.  Each ``@ti.kernel`` / ``@ti.func`` taichi defines at import asks it
    for the decorating frame's line (``kernel_impl._inside_class``), and the standard one
    scans ``sys.modules`` for the frame's module every time: import 0.21 s -> 0.13 s."""
    import inspect

    orig = inspect.getframeinfo

    def getframeinfo(frame, context=1):
        if context != 1 or not inspect.isframe(frame):
            return orig(frame, context)
        line = _frame_line(frame)
        return inspect.Traceback(frame.f_code.co_filename, frame.f_lineno, frame.f_code.co_name,
                                 [line] if line else None, 0 if line else None)

    inspect.getframeinfo = getframeinfo
    try:
        yield
    finally:
        inspect.getframeinfo = orig


def _faster_frontend():
    """Make Taichi's Python front end cheaper; it runs at a process's first launch of each kernel
    even when the offline cache holds the kernel's compiled code.

    Measured on the first ``detect()`` of a 640x480 photo with a warm cache: 1.75 s -> 1.32 s.
    Taichi 1.7.4 is its final release, so these patches of its internals stay valid.

    * The debug string Taichi attaches to every AST node, used only in error messages, was a
      caret-underlined, text-wrapped source excerpt; now file, line and function.
    * Taichi looks up a ``ti.func``'s source again at each call site through ``inspect`` (which
      scans ``sys.modules`` every time); the source of a code object does not change: memoised.
      A function's lines end where its code positions (or its file's syntax tree) say
      (:func:`_block_lines`) rather than where ``inspect``'s tokenizer finds, and each line's
      ``textwrap.fill(line, tabsize=4, width=9999)`` is its right-stripped self when it is
      shorter and holds no tab or other special whitespace (:func:`_fill`): ~40 ms less on the
      first ``detect()``.
    * Every ``@ti.kernel`` asks ``inspect.getframeinfo`` for the decorating frame's source line
      (is it a class body?), which scans ``sys.modules`` too; the line is read directly.
    """
    from taichi.lang.ast import ast_transformer_utils as atu

    def get_pos_info(self, node):
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n'

    atu.ASTTransformerContext.get_pos_info = get_pos_info

    from taichi.lang import kernel_impl

    kernel_impl.getsourcelines = _memo_by_code(_block_lines(kernel_impl.getsourcelines))
    kernel_impl.getsourcefile = _memo_by_code(kernel_impl.getsourcefile)
    kernel_impl.textwrap = types.SimpleNamespace(fill=_fill, dedent=textwrap.dedent)

    patterns = kernel_impl._KERNEL_CLASS_STACKFRAME_STMT_RES

    def _inside_class(level_of_class_stackframe):
        # what taichi's own does (is the decorated function's frame at a "class" / "@data_oriented"
        # line?), reading that one line through linecache instead of inspect.getframeinfo, which
        # scans sys.modules for the frame's module at every @ti.kernel
        try:
            line = _frame_line(sys._getframe(level_of_class_stackframe)).strip()
        except ValueError:  # no frame that deep
            return False
        return any(p.match(line) for p in patterns)

    kernel_impl._inside_class = _inside_class


def _fill(text, **kw):
    """``textwrap.fill(text, **kw)``; for Taichi's ``tabsize=4, width=9999`` on a source line shorter
    than the width with no tab or other whitespace but spaces (and its final newline), that is the
    line right-stripped."""
    line = text[:-1] if text.endswith("\n") else text
    if kw == _FILL_KW and len(line) < 9999 and not any(c in line for c in "\t\n\v\f\r"):
        return line.rstrip(" ")
    return textwrap.fill(text, **kw)


_FILL_KW = {"tabsize": 4, "width": 9999}


def _last_line(code) -> "int | None":
    """Last source line of a function's code: the largest line any of its instructions (or of the
    functions defined in it) spans (``co_positions``, Python 3.11+; None before)."""
    positions = getattr(code, "co_positions", None)
    if positions is None:
        return None
    ends = [end for _, end, _, _ in positions() if end is not None]
    ends += [_last_line(c) or 0 for c in code.co_consts if isinstance(c, types.CodeType)]
    return max(ends, default=None)


@functools.lru_cache(maxsize=None)
def _block_ends(filename: str) -> dict:
    """First line (of its first decorator, as ``co_firstlineno``) -> last line of every function
    defined in ``filename``, from its syntax tree; empty if the file cannot be read or parsed."""
    import ast

    try:
        tree = ast.parse("".join(linecache.getlines(filename)))
    except (SyntaxError, ValueError):
        return {}
    ends = {}
    todo = list(tree.body)  # statements only (functions are statements): a tenth of ast.walk's nodes
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.decorator_list[0].lineno if node.decorator_list else node.lineno
            ends[first] = node.end_lineno
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            todo.extend(getattr(node, field, ()))
    return ends


def _block_lines(fallback):
    """``getsourcelines(function)`` as ``(lines, first line number)``, the last line from the code
    object (:func:`_last_line`) or else the file's syntax tree (:func:`_block_ends`): the lines
    ``inspect`` returns but for comment lines after the last statement, which Taichi does not
    read (it parses the lines into a tree); ``fallback`` for anything else."""

    def getsourcelines(obj):
        code = getattr(obj, "__code__", None)
        if code is not None:
            end = _last_line(code) or _block_ends(code.co_filename).get(code.co_firstlineno)
            lines = linecache.getlines(code.co_filename)
            if end is not None and code.co_firstlineno <= end <= len(lines):
                return lines[code.co_firstlineno - 1 : end], code.co_firstlineno
        return fallback(obj)

    return getsourcelines


def _memo_by_code(fn):
    cache = {}

    @functools.wraps(fn)
    def wrapper(obj):
        key = getattr(obj, "__code__", None)
        if key is None:
            return fn(obj)
        if key not in cache:
            cache[key] = fn(obj)
        return cache[key]

    return wrapper


def is_initialized() -> bool:
    """Whether :func:`init` has started the runtime in this process."""
    return _INFO is not None


def runtime_info() -> RuntimeInfo:
    """The :class:`RuntimeInfo` of the running runtime, starting it with defaults if needed."""
    return _INFO if _INFO is not None else init()


def _thread_ids() -> "list[int]":
    """Ids of this process's threads (Linux: ``/proc/self/task``; empty elsewhere)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _pin_workers(new_threads, num_threads: int) -> tuple:
    """Pin Taichi's CPU pool threads one per CPU; returns their CPUs, or ``()`` when not pinned.

    ``new_threads`` are the threads ``ti.init`` started; the pool's are the
    last ``num_threads`` of them (taichi 1.7.4 makes its pool last, after its
    compilation threads).  Pool thread ``k`` goes to the ``k``-th CPU this
    process may run on.  Nothing is pinned unless the pool has one thread per
    such CPU (two or more): with fewer, every process would crowd the same
    first CPUs (``TEXTLOC_NUM_THREADS=2`` in four processes on an 8-CPU
    machine), and there are idle CPUs for a late worker anyway; nor where
    ``os.sched_setaffinity`` is missing or fails.

    Why: the pool gives a parallel loop's chunks to whichever worker asks
    first (``ThreadPool::run``), and ``candidate_regions`` has one chunk per
    thread.  Unpinned, the second worker often came too late for a chunk (after
    200 ``detect()`` calls both had last run on CPU 0: woken on one CPU, as far
    as we can tell) and one thread did all the work: on the 2-vCPU
    machine of ``bench/RESULTS.md``, ``detect()`` medians over the 200
    MSRA-TD500 test images at 640 px, 8 alternating rounds in one process,
    unpinned 2.97-3.90 ms (median 3.36), pinned 2.89-2.99 ms (median 2.94);
    a 1 ms busy host loop before each ``candidate_regions`` call made it 1.8
    instead of 1.05 ms unpinned.
    """
    if num_threads < 2 or len(new_threads) < num_threads or not hasattr(os, "sched_setaffinity"):
        return ()
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if num_threads != len(cpus):
            return ()
        workers = sorted(new_threads)[-num_threads:]
    except OSError:
        return ()
    done = []
    try:
        for tid, cpu in zip(workers, cpus):
            os.sched_setaffinity(tid, {cpu})
            done.append(tid)
    except OSError:  # all or none: free the threads already pinned
        for tid in done:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, set(cpus))
        return ()
    return tuple(cpus)


def init(*, num_threads: int | None = None, cache_dir: str | os.PathLike | None = None,
         pin_threads: bool | None = None) -> RuntimeInfo:
    """Start the Taichi CPU runtime once; later calls never re-initialise it.

    Parameters
    ----------
    num_threads : int, optional
        Threads in Taichi's CPU pool. Default: ``$TEXTLOC_NUM_THREADS`` or the
        number of CPUs.
    cache_dir : path-like, optional
        Offline kernel-cache directory (default :func:`default_cache_dir`).
    pin_threads : bool, optional
        Pin the pool's threads one per CPU (:func:`_pin_workers`; Linux).
        Default: on, unless ``$TEXTLOC_PIN_THREADS`` is ``0``.

    Returns
    -------
    RuntimeInfo

    Raises
    ------
    ValueError
        If ``num_threads`` is not a positive integer, or if the runtime is
        already running with a different explicit setting (a second
        ``ti.init`` would invalidate every existing field, so it is refused).

    Examples
    --------
    >>> import tikernels
    >>> info = tikernels.init()
    >>> tikernels.init() is info
    True
    """
    global _INFO, _PIN
    if num_threads is not None:
        if isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1:
            raise ValueError(f"num_threads must be a positive int, got {num_threads!r}")
    if pin_threads is not None and not isinstance(pin_threads, bool):
        raise ValueError(f"pin_threads must be a bool or None, got {pin_threads!r}")
    with LOCK:
        if _INFO is not None:
            if num_threads is not None and num_threads != _INFO.num_threads:
                raise ValueError(
                    f"Taichi runtime already running with num_threads={_INFO.num_threads}; "
                    f"got num_threads={num_threads} (one runtime per process, set it before first use)"
                )
            if cache_dir is not None and os.path.abspath(os.fspath(cache_dir)) != _INFO.cache_dir:
                raise ValueError(
                    f"Taichi runtime already running with cache_dir={_INFO.cache_dir!r}; "
                    f"got cache_dir={os.fspath(cache_dir)!r}"
                )
            if pin_threads is not None and pin_threads != _PIN:
                raise ValueError(
                    f"Taichi runtime already running with pin_threads={_PIN}; "
                    f"got pin_threads={pin_threads} (set it before first use)"
                )
            return _INFO
        if pin_threads is None:
            pin_threads = os.environ.get("TEXTLOC_PIN_THREADS", "1").strip() != "0"
        if num_threads is None:
            env = os.environ.get("TEXTLOC_NUM_THREADS")
            num_threads = int(env) if env else (os.cpu_count() or 1)
        cache = os.path.abspath(os.fspath(cache_dir)) if cache_dir is not None else default_cache_dir()
        os.makedirs(cache, exist_ok=True)
        ti = ti_module()
        pinned = []

        def start():
            before = set(_thread_ids())
            with contextlib.redirect_stdout(sys.stderr):
                ti.init(
                    arch=ti.cpu,
                    cpu_max_num_threads=num_threads,
                    offline_cache=True,
                    offline_cache_file_path=cache,
                    log_level=ti.WARN,
                    debug=False,
                )
            if pin_threads:
                pinned.extend(_pin_workers([t for t in _thread_ids() if t not in before], num_threads))
            # Taichi finalises its (empty) root field tree at the first kernel launch, on whatever
            # thread launches it: do it here, on the runtime's thread.
            from taichi.lang import impl

            impl.get_runtime().materialize()

        def finish():  # Taichi writes its offline kernel cache when the program is finalised
            from taichi.lang import impl

            impl.get_runtime().clear()

        _call_on_owner(start)
        atexit.register(_call_on_owner, finish)
        version = ".".join(map(str, ti.__version__))
        _INFO = RuntimeInfo(num_threads=num_threads, cache_dir=cache, taichi_version=version,
                            pinned_cpus=tuple(pinned))
        _PIN = pin_threads
        return _INFO


def launch(kernel, *args):
    """Run a Taichi kernel under :data:`LOCK`, starting the runtime first if needed.

    The first call goes through Taichi (which checks the arguments, compiles or
    loads the kernel); it leaves a :class:`_FastLaunch` on the kernel that
    later calls with arguments of the same kinds use instead: ~25 us a launch
    rather than ~130 us (Taichi's Python-side argument handling).
    """
    with LOCK:
        if _INFO is None:
            init()
        fast = getattr(kernel, "_tikernels_fast", None)  # None: not tried yet; False: not eligible
        if fast and fast.accepts(args):
            return fast(args)
        ret = kernel(*args)
        if fast is None:
            kernel._tikernels_fast = _FastLaunch.build(kernel, args) or False
        return ret


def _address(a: np.ndarray) -> int:
    """``a.ctypes.data`` in a third of its time (~1 instead of ~3 us); read-only arrays, which
    ``from_buffer`` refuses, take the slow way."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError):
        return a.ctypes.data


class _FastLaunch:
    """Launch one compiled instance of a Taichi kernel with what Taichi's ``Kernel.launch_kernel``
    does for C-contiguous NumPy arrays and Python ints / floats, and nothing else.

    :meth:`build` returns a plan only for kernels whose arguments are all such arrays and
    scalars and whose return value is none or one int / float; :meth:`accepts` checks that
    the arrays have the dtype, number of dimensions and element shape (the trailing
    dimensions of a vector-typed array) of the call the plan was built from
    (so the same compiled instance applies), are C-contiguous NumPy arrays, and that the
    scalars are ints / floats: anything else goes through Taichi.  Values are not
    range-checked here: every public function validates its inputs before launching.

    One launch context is kept and reused (calls are serialised by :data:`LOCK`): an
    argument equal to the one set at the previous launch (an array at the same address with
    the same size and shape, a scalar of the same value) is not set again.  Setting an array
    costs ~5 us, a scalar ~1 us; ``detect()`` makes two launches with 7 and 2 arguments, of
    which the label scratch, the kernels' parameters and often the buffers repeat.
    """

    __slots__ = ("t_kernel", "kinds", "arrays", "ret", "compiled", "ctx", "last")

    def __init__(self, t_kernel, kinds, arrays, ret):
        self.t_kernel = t_kernel
        self.kinds = kinds  # per argument: ("array", element_dims) or ("int" | "uint" | "float",)
        self.arrays = arrays  # per argument: (dtype, ndim, element shape) or None
        self.ret = ret  # None, "int" or "float"
        self.compiled = None  # (program, its compiled kernel data), looked up at the first call
        self.ctx = None  # the launch context, made at the first call and reused
        self.last = [None] * len(kinds)  # per argument: what the context holds

    @classmethod
    def build(cls, kernel, args):
        from taichi.lang.enums import Layout
        from taichi.lang.util import cook_dtype
        from taichi.types import ndarray_type, primitive_types
        from taichi.types.utils import is_signed

        primal = getattr(kernel, "_primal", None)
        if primal is None or primal.has_print or len(args) != len(primal.arguments):
            return None
        kinds, arrays = [], []
        for a, spec in zip(args, primal.arguments):
            needed = spec.annotation
            if isinstance(needed, ndarray_type.NdarrayType):
                if type(a) is not np.ndarray or needed.layout != Layout.AOS:
                    return None
                dt = needed.dtype
                kinds.append(("array", 0 if dt is None or id(dt) in primitive_types.type_ids else dt.ndim))
                edim = kinds[-1][1]
                arrays.append((a.dtype, a.ndim, a.shape[a.ndim - edim :]))
            elif id(needed) in primitive_types.integer_type_ids:
                kinds.append(("int" if is_signed(cook_dtype(needed)) else "uint",))
                arrays.append(None)
            elif id(needed) in primitive_types.real_type_ids:
                kinds.append(("float",))
                arrays.append(None)
            else:
                return None
        ret = None
        if primal.return_type is not None:
            rt = primal.return_type
            if len(rt) != 1:
                return None
            if rt[0] in primitive_types.integer_types and is_signed(cook_dtype(rt[0])):
                ret = "int"
            elif rt[0] in primitive_types.real_types:
                ret = "float"
            else:
                return None
        key = primal.ensure_compiled(*args)
        return cls(primal.compiled_kernels[key], tuple(kinds), tuple(arrays), ret)

    def accepts(self, args) -> bool:
        if len(args) != len(self.kinds):
            return False
        for a, kind, arr in zip(args, self.kinds, self.arrays):
            if arr is not None:
                if (type(a) is not np.ndarray or a.dtype != arr[0] or a.ndim != arr[1]
                        or not a.flags.c_contiguous or a.shape[a.ndim - len(arr[2]) :] != arr[2]):
                    return False
            elif kind[0] == "float":
                if not isinstance(a, (int, float)) or isinstance(a, bool):
                    return False
            elif type(a) is not int:
                return False
        return True

    def __call__(self, args):
        if self.compiled is None:
            from taichi.lang import impl

            prog = impl.get_runtime().prog  # one program per process (see init): both stay valid
            self.compiled = (prog, prog.compile_kernel(prog.config(), prog.get_device_caps(), self.t_kernel))
        prog, compiled = self.compiled
        if self.ctx is None:
            self.ctx = self.t_kernel.make_launch_context()
        ctx, last = self.ctx, self.last
        for i, (a, kind) in enumerate(zip(args, self.kinds)):
            k = kind[0]
            if k == "array":
                held = (_address(a), a.nbytes, a.shape)
                if held != last[i]:
                    ctx.set_arg_external_array_with_shape((i,), held[0], held[1],
                                                          a.shape[: a.ndim - kind[1]] if kind[1] else a.shape, 0)
                    last[i] = held
            else:
                held = (type(a), a)
                if held != last[i]:
                    if k == "int":
                        ctx.set_arg_int((i,), a)
                    elif k == "uint":
                        ctx.set_arg_uint((i,), a)
                    else:
                        ctx.set_arg_float((i,), float(a))
                    last[i] = held
        prog.launch_kernel(compiled, ctx)
        if self.ret is None:
            return None
        # (taichi's runtime_ops.sync() also re-materializes root fields: nothing to do after a launch)
        prog.synchronize()
        return ctx.get_struct_ret_int((0,)) if self.ret == "int" else ctx.get_struct_ret_float((0,))
