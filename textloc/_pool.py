"""``textloc detect --workers N``: worker processes, each with its own Taichi runtime.

Workers are started with the ``spawn`` method (a forked child of a process that ran Taichi hangs),
each makes one :class:`textloc.batch.Processor` (one localizer, warmed up once) and then reads and
detects the images it is sent, one at a time.  Each worker has a pipe of its own: at most
:data:`AHEAD` images are queued in it, and at most ``WINDOW_PER_WORKER`` per worker are in flight
or waiting to be written, so memory stays bounded however slow one image is.  :func:`run` yields
the outcomes in input order.

A worker that dies (killed, a crash in native code) is replaced by a fresh one; the image it was
working on is sent to that fresh worker once more and, if it dies again, reported as an error; the
images queued behind it are sent again as they were.  A worker whose parent dies (even by SIGKILL)
sees its pipe close and exits.
"""

from __future__ import annotations

import collections
import json
import multiprocessing
import multiprocessing.connection
import os
import signal
import time

from .batch import Options, Outcome, Processor

__all__ = ["run", "AHEAD", "WINDOW_PER_WORKER"]

#: Images sent to a worker before it has answered the first of them (its next one is waiting when it
#: finishes one).
AHEAD = 2
#: Images per worker between the next one to write and the last one sent.
WINDOW_PER_WORKER = 8
#: A worker that dies before it is ready this many times in a row ends the run (it cannot start).
START_FAILURES = 3


def _worker_main(conn, options: Options, threads: "int | None") -> None:
    """A worker: make the processor, say ready, then answer ``("job", seq, shown, path)`` until told to
    stop or the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops the workers
    if threads:
        os.environ["TEXTLOC_NUM_THREADS"] = str(threads)
    try:
        proc = Processor(options).warmup()
    except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
        try:
            try:
                conn.send(("failed", exc))
            except Exception:  # noqa: BLE001 - it does not pickle (send pickles before writing): type and message
                conn.send(("failed", RuntimeError(f"{type(exc).__name__}: {exc}")))
        finally:
            return
    try:
        conn.send(("ready", os.getpid()))
        while True:
            msg = conn.recv()
            if msg[0] != "job":
                return
            _, seq, shown, path = msg
            conn.send(("done", seq, proc.process(shown, path)))
    except (EOFError, OSError, KeyboardInterrupt):  # the parent went away
        return


class _Worker:
    def __init__(self, ctx, options, threads):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, options, threads), daemon=True,
                                name="textloc-worker")
        self.proc.start()
        child.close()  # (the child's end lives in the child only: its death closes the pipe)
        self.ready = False
        self.inflight = collections.deque()  # seqs sent, not answered, in the order sent
        self.first = None  # a seq to send before any other (the retry of a crashed worker's image)

    def how_it_died(self) -> str:
        self.proc.join(timeout=5)
        code = self.proc.exitcode
        if code is None:
            return "stopped answering"
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"was killed by {name}"
        return f"exited with status {code}"

    def stop(self, timeout=5.0) -> None:
        try:
            self.conn.send(("stop",))
        except (OSError, ValueError):
            pass
        self.conn.close()
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout)


def run(items, options: Options, workers: int, *, threads: "int | None" = None, on_ready=None):
    """Yield the :class:`Outcome` of every ``(shown, path)`` of ``items``, in order, from ``workers``
    processes (``threads``: Taichi threads in each, ``TEXTLOC_NUM_THREADS``; None: the default).

    ``on_ready(n, seconds)`` is called once all workers first are ready.  A worker's failure to start
    (a model that cannot be loaded, a recognizer not installed) is raised here as the worker raised it.
    """
    items = list(items)
    n = len(items)
    if n == 0:
        return
    ctx = multiprocessing.get_context("spawn")
    workers = max(1, min(workers, n))
    window = WINDOW_PER_WORKER * workers
    t0 = time.perf_counter()
    pool = [_Worker(ctx, options, threads) for _ in range(workers)]
    pending = collections.deque(range(n))  # seqs to send, in order (retries go first)
    attempts = collections.Counter()
    results = {}
    next_seq = 0
    start_failures = 0
    announced = False
    try:
        while next_seq < n:
            while next_seq in results:
                yield results.pop(next_seq)
                next_seq += 1
            if next_seq >= n:
                break
            for w in pool:  # send work
                if not w.ready:
                    continue
                while len(w.inflight) < AHEAD:
                    if w.first is not None:
                        seq, w.first = w.first, None
                    elif pending and pending[0] < next_seq + window:
                        seq = pending.popleft()
                    else:
                        break
                    try:
                        w.conn.send(("job", seq, *items[seq]))
                    except OSError:  # it died: found below
                        pending.appendleft(seq)
                        break
                    w.inflight.append(seq)
            ready = multiprocessing.connection.wait([w.conn for w in pool] + [w.proc.sentinel for w in pool],
                                                    timeout=1.0)
            for w in list(pool):
                dead, failure = False, None
                if w.conn in ready or w.proc.sentinel in ready:
                    try:
                        while failure is None and w.conn.poll():
                            msg = w.conn.recv()
                            if msg[0] == "done":
                                seq = w.inflight.popleft()
                                if seq != msg[1]:  # (cannot happen: one pipe, answered in order)
                                    raise RuntimeError(f"worker answered image {msg[1]}, expected {seq}")
                                results[seq] = msg[2]
                            elif msg[0] == "ready":
                                w.ready = True
                                start_failures = 0
                            elif msg[0] == "failed":
                                failure = msg[1]
                    except (EOFError, OSError):
                        dead = True
                    if failure is not None:  # it could not start: as it would have failed in this process
                        raise failure
                    dead = dead or not w.proc.is_alive()
                if not dead:
                    continue
                how = w.how_it_died()
                if not w.ready:
                    start_failures += 1
                    if start_failures >= START_FAILURES:
                        raise RuntimeError(f"worker processes die while starting ({how}, {start_failures} times)")
                fresh = _Worker(ctx, options, threads)
                if w.inflight:
                    seq = w.inflight.popleft()
                    attempts[seq] += 1
                    if attempts[seq] > 1:
                        shown, path = items[seq]
                        msg = (f"its worker process {how} while detecting it, twice (a crash in a decoder or "
                               "kernel?); the image is given up")
                        rec = {"image": shown, "error": msg}
                        results[seq] = Outcome(shown, path, rec, json.dumps(rec) + "\n" if options.json else None,
                                               error=msg)
                    else:
                        fresh.first = seq  # retried once, in the fresh worker
                    pending.extendleft(reversed(w.inflight))  # queued behind it: sent again as they were
                elif w.first is not None:  # it died before it could take its retry: the next one takes it
                    fresh.first = w.first
                w.conn.close()
                pool[pool.index(w)] = fresh
            if not announced and all(w.ready for w in pool):
                announced = True
                if on_ready is not None:
                    on_ready(len(pool), time.perf_counter() - t0)
        while next_seq in results:
            yield results.pop(next_seq)
            next_seq += 1
    finally:
        for w in pool:
            w.stop()
