"""Pinning Taichi's CPU pool threads one per CPU (Linux).

:func:`tikernels._runtime.init` calls :func:`_pin_workers` on the threads
``ti.init`` started, unless ``init(pin_threads=False)`` or
``TEXTLOC_PIN_THREADS=0``; why it is on by default:
docs/studies/runtime-thread-pinning.md.
"""

from __future__ import annotations

import contextlib
import os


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

    Why (on by default, chosen by docs/studies/runtime-thread-pinning.md): the pool
    gives a parallel loop's chunks to whichever worker asks first, and
    ``candidate_regions`` has one chunk per thread; unpinned, one worker often did
    all of them.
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

