"""What the Taichi runtime needs from its process, checked before Taichi starts.

* :func:`env_settings`: ``TEXTLOC_NUM_THREADS`` and ``TEXTLOC_PIN_THREADS``, validated
  (``TEXTLOC_NUM_THREADS=0`` made Taichi die of SIGFPE, ``-1`` of a C++ ``vector`` error):
  :class:`RuntimeSettingError` names the variable, the value and what is accepted.
* :func:`ensure_home`: Taichi aborts with a C++ assertion when ``HOME`` is unset (a service
  manager, a container), whatever its cache path; the user's home (or the temporary folder) is
  set for it.
* :func:`claim_cache`: Taichi guards its offline cache with a file ``ticache.lock`` that a process
  killed while writing the cache leaves behind, after which every later start fails to take it and
  compiles everything again.  Each process holds a shared ``flock`` on ``textloc.lock`` in the
  cache folder while it runs (the kernel releases it when the process dies, however it dies), so a
  process that gets it exclusively knows no other one is using the cache: a ``ticache.lock``
  there is stale and is removed.  A cache folder that cannot be written is replaced by a private
  one.  Both are said in one line on stderr.
* :func:`stdout_of_this_thread_to_stderr`: Taichi prints to ``sys.stdout`` while it imports and
  starts; ``contextlib.redirect_stdout`` would send every thread's output to stderr meanwhile (the
  loading runs beside detection), so only the calling thread's is.
* Fork: a child forked from a process whose runtime has started inherits none of its threads
  (Taichi's pool, the runtime's own) and possibly a held lock; any launch there would wait
  forever.  :func:`forked` says so, and launches raise :class:`ForkedRuntimeError` at once.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

__all__ = ["RuntimeSettingError", "ForkedRuntimeError", "env_settings", "ensure_home", "claim_cache",
           "stdout_of_this_thread_to_stderr", "forked", "MAX_THREADS"]

#: The largest ``TEXTLOC_NUM_THREADS`` accepted.
MAX_THREADS = 256


class RuntimeSettingError(ValueError):
    """An environment variable of the runtime holds a value that is not accepted."""


class ForkedRuntimeError(RuntimeError):
    """A kernel was launched in a process forked after the Taichi runtime had started."""


def env_settings(environ=None) -> "tuple[int | None, bool]":
    """``(num_threads or None, pin_threads)`` from ``TEXTLOC_NUM_THREADS`` and ``TEXTLOC_PIN_THREADS``.

    Examples
    --------
    >>> env_settings({"TEXTLOC_NUM_THREADS": "2", "TEXTLOC_PIN_THREADS": "0"})
    (2, False)
    >>> env_settings({"TEXTLOC_NUM_THREADS": "0"})
    Traceback (most recent call last):
    ...
    tikernels._process.RuntimeSettingError: TEXTLOC_NUM_THREADS must be an integer in [1, 256] (unset: one per CPU), got '0'
    """
    env = os.environ if environ is None else environ
    raw = env.get("TEXTLOC_NUM_THREADS", "").strip()
    threads = None
    if raw:
        try:
            threads = int(raw)
        except ValueError:
            threads = 0
        if not 1 <= threads <= MAX_THREADS:
            raise RuntimeSettingError(f"TEXTLOC_NUM_THREADS must be an integer in [1, {MAX_THREADS}] (unset: one "
                                      f"per CPU), got {env.get('TEXTLOC_NUM_THREADS')!r}")
    pin = env.get("TEXTLOC_PIN_THREADS", "").strip()
    if pin not in ("", "0", "1"):
        raise RuntimeSettingError(f"TEXTLOC_PIN_THREADS must be 0 or 1 (unset: 1), got {env.get('TEXTLOC_PIN_THREADS')!r}")
    return threads, pin != "0"


def _say(message: str) -> None:
    print(f"tikernels: {message}", file=sys.stderr, flush=True)


def ensure_home() -> None:
    """Set ``HOME`` when it is unset or empty: the user's home from the password database when it
    exists, else the temporary folder."""
    if os.environ.get("HOME"):
        return
    home = None
    try:
        import pwd

        home = pwd.getpwuid(os.getuid()).pw_dir
    except (ImportError, KeyError, OSError):
        pass
    if not home or not os.path.isdir(home):
        import tempfile

        home = tempfile.gettempdir()
    os.environ["HOME"] = home


_CLAIM: "int | None" = None  # the open descriptor of textloc.lock, held (shared) while the process runs


def claim_cache(path: str) -> str:
    """The cache folder to use for ``path`` (made if needed), claimed for this process (see the module
    docstring); a private temporary folder when ``path`` cannot be made or written."""
    global _CLAIM
    try:
        os.makedirs(path, exist_ok=True)
        fd = os.open(os.path.join(path, "textloc.lock"), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        import tempfile

        private = tempfile.mkdtemp(prefix="textloc-taichi-")
        _say(f"cannot use the kernel cache {path} ({exc.strerror or exc}): compiling into {private} for this "
             "process (set TEXTLOC_CACHE_DIR to a writable folder to keep the kernels between runs)")
        return private
    try:
        import fcntl
    except ImportError:  # (no flock: nothing to claim)
        os.close(fd)
        return path
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        alone = True
    except OSError:  # another process has the cache: its ticache.lock is its own
        alone = False
    if alone:
        stale = os.path.join(path, "ticache.lock")
        if os.path.lexists(stale):
            with contextlib.suppress(OSError):
                os.unlink(stale)
                _say(f"removed a stale kernel-cache lock left by a process that died while writing it ({stale})")
    fcntl.flock(fd, fcntl.LOCK_SH)
    _CLAIM = fd
    return path


class _ThreadStdout:
    """``sys.stdout`` that sends one thread's writes to stderr and everyone else's to ``real``."""

    def __init__(self, real, ident: int):
        self.real, self.ident = real, ident

    def write(self, text):
        return (sys.stderr if threading.get_ident() == self.ident else self.real).write(text)

    def flush(self):
        self.real.flush()
        if threading.get_ident() == self.ident:
            sys.stderr.flush()

    def __getattr__(self, name):
        return getattr(self.real, name)


@contextlib.contextmanager
def stdout_of_this_thread_to_stderr():
    """While inside: what the calling thread prints to ``sys.stdout`` goes to stderr, other threads'
    output where it went."""
    proxy = _ThreadStdout(sys.stdout, threading.get_ident())
    sys.stdout = proxy
    try:
        yield
    finally:
        if sys.stdout is proxy:  # (someone else may have replaced it meanwhile: theirs stays)
            sys.stdout = proxy.real


_FORKED = False
_STARTED = False


def mark_started(lock) -> None:
    """The runtime has started: a child forked from now on cannot use it (``lock`` is reset there)."""
    global _STARTED
    if not _STARTED and hasattr(os, "register_at_fork"):
        os.register_at_fork(after_in_child=lambda: _after_fork(lock))
    _STARTED = True


def _after_fork(lock) -> None:
    global _FORKED
    _FORKED = True
    reinit = getattr(lock, "_at_fork_reinit", None)  # (held by a thread that does not exist here)
    if reinit is not None:
        reinit()


def forked() -> bool:
    """Whether this process was forked after the Taichi runtime had started (its kernels are unusable)."""
    return _FORKED


def refuse_if_forked() -> None:
    if _FORKED:
        raise ForkedRuntimeError("this process was forked after the Taichi runtime had started, and Taichi's "
                                 "threads do not survive fork(): use the 'spawn' or 'forkserver' start method of "
                                 "multiprocessing (multiprocessing.get_context('spawn'))")
