"""The one owner of the Taichi runtime.

Taichi keeps a single runtime per process; it is not thread-safe, and a second
``ti.init()`` invalidates every field made before it.  Everything in
``tikernels`` therefore goes through this module:

* :func:`init` starts Taichi on the CPU backend once (idempotent; later calls
  with compatible arguments return the same :class:`RuntimeInfo`).
* :func:`ti_module` returns the imported ``taichi`` module, importing it on
  first use with its banner sent to stderr (it would corrupt piped stdout),
  with Taichi's network version check disabled, and with the front-end
  patches of :mod:`tikernels._frontend` applied.
* :data:`LOCK` serialises every kernel launch: callers from many threads get
  the serial results.
* :func:`launch` (from :mod:`tikernels._launch`, re-exported here) runs a
  kernel's first call through Taichi and the later ones through the fast path.
* Taichi's pool threads are pinned one per CPU (:mod:`tikernels._pinning`, on
  Linux; ``TEXTLOC_PIN_THREADS=0`` or ``init(pin_threads=False)`` turns it
  off; on by default, chosen by docs/studies/runtime-thread-pinning.md).
* Taichi builds a field tree (``ti.init``, ``FieldsBuilder.finalize``) only on
  the thread that called ``ti.init``; on any other thread it raises and the
  next call crashes the process.  So the runtime lives on one daemon thread of
  its own (:func:`on_runtime_thread`), which starts it and builds every field
  tree; kernels are launched from the calling thread (that is allowed).

Importing ``tikernels`` does not import or start Taichi.
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import queue
import os
import threading

from ._frontend import _fast_getframeinfo, _faster_frontend
from ._pinning import _pin_workers, _thread_ids
from ._process import (claim_cache, ensure_home, env_settings, mark_started, refuse_if_forked,
                       stdout_of_this_thread_to_stderr)

__all__ = ["RuntimeInfo", "init", "is_initialized", "runtime_info", "ti_module", "launch", "LOCK",
           "on_runtime_thread"]

#: Re-entrant lock held around every kernel launch (and around :func:`init`).
LOCK = threading.RLock()

_TI = None
_INFO: "RuntimeInfo | None" = None
_PIN: "bool | None" = None  # the pin_threads the runtime was started with


_OWNER: "threading.Thread | None" = None
_TASKS: "queue.SimpleQueue | None" = None
_CLOSING = False  # set when the interpreter exits and the runtime is finalised: no more launches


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
    refuse_if_forked()  # (a forked child has no owner thread: the call would wait forever)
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
        (:func:`tikernels._pinning._pin_workers`); empty when not.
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
                ensure_home()  # (Taichi aborts without one)
                with stdout_of_this_thread_to_stderr(), _fast_getframeinfo():
                    import taichi

                _faster_frontend()
                _TI = taichi
    return _TI


def is_initialized() -> bool:
    """Whether :func:`init` has started the runtime in this process."""
    return _INFO is not None


def runtime_info() -> RuntimeInfo:
    """The :class:`RuntimeInfo` of the running runtime, starting it with defaults if needed."""
    return _INFO if _INFO is not None else init()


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
        Pin the pool's threads one per CPU (:func:`tikernels._pinning._pin_workers`; Linux).
        Default: on, unless ``$TEXTLOC_PIN_THREADS`` is ``0``.

    Returns
    -------
    RuntimeInfo

    Raises
    ------
    ValueError
        If ``num_threads`` is not a positive integer, or if the runtime is
        already running with a different explicit setting (a second
        ``ti.init`` would invalidate every existing field, so it is refused);
        :class:`tikernels._process.RuntimeSettingError` (a ``ValueError``)
        for a bad ``TEXTLOC_NUM_THREADS`` or ``TEXTLOC_PIN_THREADS``.
    tikernels._process.ForkedRuntimeError
        In a process forked after the runtime had started.

    Each thread count compiles its own kernels (the offline cache keys them by it): a new
    ``TEXTLOC_NUM_THREADS`` costs a first start of ~20 s on two cores.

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
    refuse_if_forked()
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
        env_threads, env_pin = env_settings()
        if pin_threads is None:
            pin_threads = env_pin
        if num_threads is None:
            num_threads = env_threads or (os.cpu_count() or 1)
        cache = os.path.abspath(os.fspath(cache_dir)) if cache_dir is not None else default_cache_dir()
        cache = claim_cache(cache)  # (a stale lock removed; an unwritable folder replaced, said on stderr)
        ti = ti_module()
        pinned = []

        def start():
            before = set(_thread_ids())
            with stdout_of_this_thread_to_stderr():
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
            global _CLOSING
            from taichi.lang import impl

            _CLOSING = True  # (a loader thread still running must not launch on a cleared runtime)
            impl.get_runtime().clear()

        _call_on_owner(start)
        mark_started(LOCK)
        atexit.register(_call_on_owner, finish)
        version = ".".join(map(str, ti.__version__))
        _INFO = RuntimeInfo(num_threads=num_threads, cache_dir=cache, taichi_version=version,
                            pinned_cpus=tuple(pinned))
        _PIN = pin_threads
        return _INFO


# The launch fast path lives in tikernels._launch, which takes LOCK and init from this module:
# imported last, when they exist (tikernels/__init__ imports this module first).
from ._launch import launch  # noqa: E402
