"""The kernel calls the localizer makes, from Taichi or from the references, and the switch between them.

``"taichi"`` runs :mod:`tikernels`; ``"reference"`` runs the same steps as OpenCV / NumPy
calls (:mod:`tikernels.reference`), bit for bit the same results
(``bench/speed/pipeline.py`` times the two on the same images and the tests compare them).
``"auto"`` (the default) answers at once with the references while the Taichi kernels a
configuration needs are compiled, or loaded from the offline cache, on a thread of their own
(:class:`KernelLoader`), then switches to them: loading them takes seconds (three with a warm cache
on a 2-core machine, twenty and more with an empty one), the reference path ~15 ms per image.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import threading
import time
import types

__all__ = ["get_ops", "BACKENDS", "KernelLoader", "loader_for", "default_backend", "serving"]

BACKENDS = ("auto", "taichi", "reference")


def default_backend() -> str:
    """``$TEXTLOC_BACKEND`` (one of :data:`BACKENDS`), else ``"auto"``: the backend of a localizer made
    without one.

    >>> default_backend() in BACKENDS
    True
    """
    import os

    value = os.environ.get("TEXTLOC_BACKEND", "").strip()
    if value and value not in BACKENDS:
        raise ValueError(f"TEXTLOC_BACKEND must be one of {', '.join(BACKENDS)} (unset: auto), got {value!r}")
    return value or "auto"


@functools.lru_cache(maxsize=None)
def get_ops(backend: str):
    """A namespace with ``candidate_map``, ``candidate_regions``, ``label``, ``dwt_moments`` and ``stroke_stats``
    for ``backend`` (``"taichi"`` or ``"reference"``)."""
    if backend == "taichi":
        import tikernels as k

        # masks as the kernel makes them, one bit per pixel (tikernels.PackedMask): the polygons
        # unpack only their crops
        regions = functools.partial(k.candidate_regions, packed=True)
    elif backend == "reference":
        from tikernels import reference as k

        regions = k.candidate_regions
    else:
        raise ValueError(f"unsupported backend, got {backend!r} (accepted: {', '.join(map(repr, BACKENDS))})")
    return types.SimpleNamespace(name=backend, candidate_map=k.candidate_map, candidate_regions=regions,
                                 label=k.label, dwt_moments=k.dwt_moments, stroke_stats=k.stroke_stats)


#: Seconds a new loader waits for the first call before it starts (:class:`KernelLoader`).
START_DELAY = 0.3
#: While it loads, a loader waits for the calls being answered (:func:`serving`; their Python would
#: otherwise share the GIL with the compiler's: a first call at a new size took 105 ms instead of 27,
#: one call of a folder 2.8-3.6 s), up to MAX_PAUSE s a call and PAUSE_CREDIT s + PAUSE_SHARE of its
#: own time in all: a stream of calls must not keep the kernels from loading
#: (docs/studies/loader-yield.md).
MAX_PAUSE = 0.5
PAUSE_CREDIT = 0.5
PAUSE_SHARE = 0.5

_SERVED = 0  # calls being answered by the references while kernels load (serving())
_QUIET = threading.Event()  # set when _SERVED is 0
_QUIET.set()
_SERVED_LOCK = threading.Lock()


@contextlib.contextmanager
def serving():
    """Around a call answered while kernels load: every loader steps aside until it returns
    (within :data:`MAX_PAUSE` and its share of pauses: :class:`KernelLoader`)."""
    global _SERVED
    with _SERVED_LOCK:
        _SERVED += 1
        _QUIET.clear()
    try:
        yield
    finally:
        with _SERVED_LOCK:
            _SERVED -= 1
            if _SERVED == 0:
                _QUIET.set()


class KernelLoader:
    """Run ``warm(get_ops("taichi"))`` once on a daemon thread; :attr:`ready` is set when it succeeded.

    The thread starts loading when :meth:`go` is called (the localizer calls it when its first
    ``detect()`` returns) or ``START_DELAY`` seconds after it was made, whichever is first: Taichi's
    compiler holds the GIL for up to seconds at a time, so a first call made at once is answered
    before the loading begins, and a process that idles after making its localizer loads meanwhile.
    While it loads, it steps aside for the calls answered meanwhile (:func:`serving`: a profile hook
    of its thread waits at the next call or return of the loading's Python code).
    ``error`` holds what loading raised (the references then keep answering); ``seconds`` how long
    it took from its start.
    """

    def __init__(self, warm):
        self.ready = threading.Event()
        self.done = threading.Event()
        self._go = threading.Event()
        self.error: "BaseException | None" = None
        self.seconds: "float | None" = None
        self._t0, self._paused = 0.0, 0.0  # (when loading started; seconds paused by _step_aside)
        self._thread = threading.Thread(target=self._run, args=(warm,), name="textloc-kernel-loader", daemon=True)
        self._thread.start()

    def go(self) -> None:
        """Start loading now (if not started yet)."""
        self._go.set()

    def _step_aside(self, frame, event, arg):
        # (a profile hook of this thread: called at every call and return of the loading; a global
        # read when no call is served)
        if _SERVED:
            now = time.perf_counter()
            if self._paused < PAUSE_CREDIT + PAUSE_SHARE * (now - self._t0):
                _QUIET.wait(MAX_PAUSE)
                self._paused += time.perf_counter() - now

    def _run(self, warm):
        self._go.wait(START_DELAY)
        t0 = self._t0 = time.perf_counter()
        sys.setprofile(self._step_aside)
        try:
            warm(get_ops("taichi"))
            self.ready.set()
        except BaseException as exc:  # (reported by wait(); detection goes on with the references)
            self.error = exc
        finally:
            sys.setprofile(None)
            self.seconds = time.perf_counter() - t0
            self.done.set()

    def wait(self, timeout: "float | None" = None) -> bool:
        """Start loading, block until it ended (at most ``timeout`` s); re-raise its error; whether it is ready."""
        self.go()
        self.done.wait(timeout)
        if self.error is not None:
            raise self.error
        return self.ready.is_set()


_LOADERS: dict = {}
_LOADERS_LOCK = threading.Lock()


def loader_for(key, warm) -> KernelLoader:
    """The one :class:`KernelLoader` of the kernel set ``key`` in this process, started at the first call."""
    with _LOADERS_LOCK:
        if key not in _LOADERS:
            _LOADERS[key] = KernelLoader(warm)
        return _LOADERS[key]
