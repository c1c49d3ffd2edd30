"""Timing harness shared by the benchmark scripts in ``bench/speed/`` (and ``bench/results.py``).

Correctness is checked before anything is timed; each case then runs ``ours``
and its reference alternately (so drift on this shared, noisy machine hits
both alike) and reports the median, the inter-quartile range and the ratio
ours / reference measured in the same run.  The first call of ``ours`` in the
process (JIT compile or offline-cache load) is timed apart.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import statistics
import sys
from pathlib import Path
import time
from typing import Any, Callable

from bench._repo import OUT

__all__ = ["Case", "Timing", "run_case", "machine_info", "print_table", "write_json", "time_calls"]


@dataclasses.dataclass
class Case:
    """One comparison: ``ours()`` against ``ref()``, equal by ``check(ours_out, ref_out)``.

    ``check`` returns ``None`` when the outputs agree, else a short description
    of the disagreement (the case is then reported as FAILED and not timed).
    """

    group: str
    name: str
    ours: Callable[[], Any]
    ref: Callable[[], Any]
    ref_name: str
    check: Callable[[Any, Any], "str | None"]


@dataclasses.dataclass(frozen=True)
class Timing:
    group: str
    name: str
    ref_name: str
    equal: bool
    mismatch: "str | None"
    first_call_ms: float
    ours_median_ms: float
    ours_p25_ms: float
    ours_p75_ms: float
    ref_median_ms: float
    ref_p25_ms: float
    ref_p75_ms: float
    runs: int

    @property
    def ratio(self) -> float:
        return self.ours_median_ms / self.ref_median_ms if self.ref_median_ms > 0 else float("nan")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["ratio"] = self.ratio
        return d


def _quartiles(xs):
    q = statistics.quantiles(xs, n=4, method="inclusive")
    return q[0], statistics.median(xs), q[2]


def run_case(case: Case, *, runs: int = 30, warmup: int = 3) -> Timing:
    t0 = time.perf_counter()
    out = case.ours()
    first = (time.perf_counter() - t0) * 1e3
    ref_out = case.ref()
    mismatch = case.check(out, ref_out)
    nan = float("nan")
    if mismatch is not None:
        return Timing(case.group, case.name, case.ref_name, False, mismatch, first, nan, nan, nan, nan, nan, nan, 0)
    for _ in range(warmup):
        case.ours()
        case.ref()
    ours_t, ref_t = [], []
    for _ in range(runs):
        t = time.perf_counter()
        case.ours()
        ours_t.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        case.ref()
        ref_t.append((time.perf_counter() - t) * 1e3)
    o25, o50, o75 = _quartiles(ours_t)
    r25, r50, r75 = _quartiles(ref_t)
    return Timing(case.group, case.name, case.ref_name, True, None, first, o50, o25, o75, r50, r25, r75, runs)


def machine_info() -> dict:
    """Machine and version metadata for a benchmark record."""
    import numpy

    info = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "numpy": numpy.__version__,
    }
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        info["loadavg"] = os.getloadavg()
    except OSError:
        pass
    for mod in ("cv2", "pywt", "sklearn"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:
            info[mod] = None
    try:
        import tikernels

        info["taichi"] = tikernels.runtime_info().taichi_version
        info["taichi_threads"] = tikernels.runtime_info().num_threads
        info["taichi_pinned_cpus"] = list(tikernels.runtime_info().pinned_cpus)
    except Exception:
        info["taichi"] = None
    return info


def _pinned(info) -> str:
    """", pinned to CPUs 0, 1" when the Taichi pool threads were pinned (``tikernels.RuntimeInfo.pinned_cpus``)."""
    cpus = info.get("taichi_pinned_cpus")
    return f", pinned to CPUs {', '.join(map(str, cpus))}" if cpus else ""


def print_table(rows, *, file=sys.stdout) -> None:
    """A fixed-width table: ours vs reference, median [IQR] and ratio; losses marked."""
    head = f"{'group':<10} {'case':<28} {'ok':<4} {'first ms':>9} {'ours ms [p25-p75]':>22} {'ref ms [p25-p75]':>22} {'ratio':>7}  reference"
    print(head, file=file)
    print("-" * len(head), file=file)
    for r in rows:
        if not r.equal:
            print(f"{r.group:<10} {r.name:<28} {'FAIL':<4} {r.first_call_ms:9.2f}  mismatch: {r.mismatch}", file=file)
            continue
        ours = f"{r.ours_median_ms:.3f} [{r.ours_p25_ms:.3f}-{r.ours_p75_ms:.3f}]"
        ref = f"{r.ref_median_ms:.3f} [{r.ref_p25_ms:.3f}-{r.ref_p75_ms:.3f}]"
        flag = "  (slower)" if r.ratio > 1 else ""
        print(f"{r.group:<10} {r.name:<28} {'yes':<4} {r.first_call_ms:9.2f} {ours:>22} {ref:>22} {r.ratio:7.2f}  {r.ref_name}{flag}", file=file)


def write_json(path, rows, extra: "dict | None" = None) -> None:
    rec = {"machine": machine_info(), "results": [r.to_dict() for r in rows]}
    if extra:
        rec.update(extra)
    with open(path, "w") as f:
        json.dump(rec, f, indent=2, default=float)
        f.write("\n")


def write_markdown(name: str, text: str) -> Path:
    """Print ``text`` and save it as ``bench/out/<name>`` (where ``bench/results.py`` picks it up)."""
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / name).write_text(text + "\n")
    return OUT / name


def time_calls(owner, names, spent) -> None:
    """Replace each function ``owner.<name>`` (a module, a namespace) by one that adds the wall time
    of every call to ``spent[name]`` (a dict or Counter of seconds): the time of a part inside a
    larger call, as ``bench/studies/driver_parts.py`` and ``speedup_ceiling.py`` measure it."""
    for name in names:
        fn = getattr(owner, name)

        def timed(*a, _fn=fn, _name=name, **kw):
            t = time.perf_counter()
            try:
                return _fn(*a, **kw)
            finally:
                spent[_name] += time.perf_counter() - t

        setattr(owner, name, timed)
