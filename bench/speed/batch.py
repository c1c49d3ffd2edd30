"""Batch throughput of ``textloc detect`` as users run it: images/s with decoding and start-up.

Usage (from the repository root)::

    nice python -m bench.speed.batch [--repeat 10] [--rounds 3] [--baseline REV] [--json OUT.json]

Two parts, each configuration run as a fresh ``python -m textloc detect FOLDER --json OUT``
process, wall time from start to exit (start-up, decoding and writing included):

1. **The 200 MSRA-TD500 test photos** (native JPEGs, default preset; issue 27 item 4): the command
   at ``--baseline`` (a commit before this work, extracted with ``git archive``: the one-process
   loop that decodes then detects), ``--workers 1`` (decoding ahead on threads), ``--workers 2``,
   and ``--decode reduced`` (JPEGs decoded at 1/2 size), ``--rounds`` times in alternation; their
   DetEval and IoU F (``textloc.evaluate``, as ``textloc eval --detections`` scores them).
2. **``--repeat`` x the 200 photos** (symbolic links under distinct names, >= 2,000 images; issue
   30): the baseline, ``--workers 1``, ``--workers 2`` and a 2-worker Dask ``LocalCluster``
   (processes, loopback) through ``--dask``; each process's peak RSS and its growth between 10% and
   95% of the run (``/proc``, polled every 50 ms); and the time lost by a ``--workers 2`` run killed
   with SIGKILL half-way and completed by ``--resume`` (each image exactly once checked).

Every run's regions are checked against the ``--workers 1`` run, image for image.  images/s =
images / wall seconds; "steady" leaves out the start-up (from the 5th to the last line written).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench._repo import DATA, OUT, REPO
from bench.speed._harness import machine_info

MSRA = DATA / "msra-td500" / "test"


def _descendants(pid) -> "list[int]":
    """Every process below ``pid`` (the children of all its threads: a Dask nanny starts its worker
    from its event-loop thread)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = []
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    kids += [int(c) for c in f.read().split()]
        except OSError:
            pass
        out += kids
        todo += kids
    return out


def _rss_mib(pid) -> "float | None":
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _cpu_s(pid) -> float:
    """User + system CPU seconds of a live process (``/proc/PID/stat``), 0 when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _lines(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return f.read().count(b"\n")
    except OSError:
        return 0


def run_cli(cmd, out: Path, n: int, *, cwd, extra_pids=(), kill_at=None) -> dict:
    """Run ``cmd`` (writing ``n`` lines to ``out``); wall time, line timestamps and RSS per process.

    ``extra_pids``: more processes whose RSS to follow (a Dask cluster's workers); ``kill_at``:
    SIGKILL the command once ``out`` holds that many lines."""
    env = dict(os.environ, PYTHONPATH=str(cwd))
    extra_cpu = sum(_cpu_s(pid) for pid in extra_pids)
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    rss: dict = {}  # pid -> [(fraction done, MiB)]
    t5 = None
    usage = None
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)  # (reaped here: its rusage counts its workers)
        if pid:
            break
        k = _lines(out)
        if t5 is None and k >= 5:
            t5 = (time.perf_counter(), k)
        for pid in [p.pid, *_descendants(p.pid), *extra_pids]:
            m = _rss_mib(pid)
            if m is not None:
                rss.setdefault(pid, []).append((k / max(n, 1), m))
        if kill_at is not None and k >= kill_at:
            p.send_signal(signal.SIGKILL)
            _, status, usage = os.wait4(p.pid, 0)
            break
        time.sleep(0.05)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    cpu = usage.ru_utime + usage.ru_stime + sum(_cpu_s(pid) for pid in extra_pids) - extra_cpu
    err = p.stderr.read().decode(errors="replace")
    p.stderr.close()
    k = _lines(out)
    if kill_at is None and p.returncode not in (0, 1):
        raise RuntimeError(f"{cmd} failed ({p.returncode}): {err.strip()[-600:]}")
    steady = None
    if t5 is not None and k > t5[1]:
        steady = (k - t5[1]) / (t0 + wall - t5[0])
    workers = []
    for pid, samples in rss.items():
        peak = max(m for _, m in samples)
        a = [m for f, m in samples if f >= 0.10]
        b = [m for f, m in samples if f >= 0.95]
        workers.append({"pid": pid, "peak_mib": peak, "growth_mib": (b[-1] - a[0]) if a and b else None})
    return {"wall_s": wall, "cpu_s": cpu, "lines": k, "images_per_s": k / wall, "steady_images_per_s": steady,
            "processes": workers, "stderr_tail": err.strip().splitlines()[-3:], "returncode": p.returncode}


def _regions(out: Path) -> "dict":
    recs = {}
    for line in out.read_text().splitlines():
        r = json.loads(line)
        r.pop("ms", None)
        r.pop("read_ms", None)
        recs.setdefault(r["image"], []).append(r)
    return recs


def _same(a, b, rtol: float = 1e-9) -> bool:
    """Whether two outputs of :func:`_regions` hold the same records: every key, string, integer and
    box alike, floats (scores, probabilities) within ``rtol`` relative, as the backends agree (the
    ``auto`` backend switches to the kernels at a different image in each process)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rtol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, rtol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (a != a and b != b) or abs(a - b) <= rtol * max(abs(a), abs(b))
    return type(a) is type(b) and a == b


def _score(out: Path, images: Path) -> "tuple[float, float]":
    from textloc.datasets import read_dataset
    from textloc.evaluate import evaluate, level_for, load_detections_jsonl

    samples = read_dataset(images.parent)
    fmt = {s.name: s.format for s in samples}
    dets = [d.at_level(level_for(fmt[d.name]) if fmt.get(d.name) else "line") for d in load_detections_jsonl(out)]
    res = evaluate(samples, dets, missing="empty")
    return res.deteval.f, res.iou.f


def _baseline_tree(rev: str, tmp: Path) -> Path:
    root = tmp / f"baseline-{rev}"
    root.mkdir()
    arch = subprocess.run(["git", "archive", rev], cwd=REPO, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=arch, check=True)
    return root


def _proc_summary(res) -> str:
    procs = sorted(res["processes"], key=lambda r: -r["peak_mib"])
    return ", ".join(f"{r['peak_mib']:.0f}" + (f" ({r['growth_mib']:+.1f})" if r['growth_mib'] is not None else "")
                     for r in procs[:4])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", type=Path, default=MSRA / "images", help="the photos (default MSRA-TD500 test)")
    ap.add_argument("--repeat", type=int, default=10, help="part 2 uses the photos this many times (default 10)")
    ap.add_argument("--rounds", type=int, default=3, help="part 1 runs of each configuration (default 3)")
    ap.add_argument("--baseline", default="7d48252", metavar="REV",
                    help="the commit whose command is 'today's single process' (default 7d48252)")
    ap.add_argument("--skip", choices=("part1", "part2"), action="append", default=[])
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--out", type=Path, default=OUT / "batch.txt",
                    help="also write the printed tables here (default bench/out/batch.txt, for bench/results.py)")
    args = ap.parse_args(argv)
    printed = []

    def say(text="", **kw):
        kw.pop("flush", None)
        print(text, flush=True, **kw)
        printed.append(str(text))
    if not args.images.is_dir():
        sys.stderr.write(f"no images at {args.images}\n")
        return 2
    info = machine_info()
    py = sys.executable
    photos = sorted(p for p in args.images.iterdir() if p.is_file())
    say(f"# {info['date']}  {info.get('cpu')} x{info['cpu_count']}  python {info.get('python')}  "
          f"load {info.get('loadavg')}  {len(photos)} photos in {args.images}", flush=True)
    report = {"machine": info, "part1": [], "part2": [], "resume": None}
    with tempfile.TemporaryDirectory(prefix="textloc-batch-") as tmp:
        tmp = Path(tmp)
        base = _baseline_tree(args.baseline, tmp)
        cache = os.environ.get("TEXTLOC_CACHE_DIR")
        # warm the kernel cache of both trees (their kernels may differ) before anything is timed
        for tree in (base, REPO):
            run_cli([py, "-m", "textloc", "detect", str(photos[0]), "--json", str(tmp / "warm.jsonl")],
                    tmp / "warm.jsonl", 1, cwd=tree)
        say(f"# kernel cache {cache or '(default)'}, warmed by one run of each tree", flush=True)

        def detect(tree, folder, out, *extra):
            return [py, "-m", "textloc", "detect", str(folder), "--json", str(out), *extra]

        if "part1" not in args.skip:
            n = len(photos)
            configs = [("baseline (one process, decode then detect)", base, ()),
                       ("--workers 1 (decoding ahead)", REPO, ("--workers", "1")),
                       ("--workers 2", REPO, ("--workers", "2")),
                       ("--workers 1 --decode reduced", REPO, ("--workers", "1", "--decode", "reduced"))]
            runs = {name: [] for name, _, _ in configs}
            outs = {}
            for r in range(args.rounds):
                for c, (name, tree, extra) in enumerate(configs):
                    out = tmp / f"p1-round{r}-config{c}.jsonl"
                    res = run_cli(detect(tree, args.images, out, *extra), out, n, cwd=tree)
                    runs[name].append(res)
                    outs.setdefault(name, out)
                    say(f"  round {r + 1}  {name:<44} {res['wall_s']:6.2f} s  {res['images_per_s']:6.1f} img/s  "
                          f"steady {res['steady_images_per_s'] or float('nan'):6.1f}  CPU {res['cpu_s']:5.1f} s  "
                          f"load {os.getloadavg()[0]:.2f}", flush=True)
            ref = _regions(outs["--workers 1 (decoding ahead)"])
            base_ips = statistics.median(r["images_per_s"] for r in runs[configs[0][0]])
            say(f"\n{n} photos, default preset, {args.rounds} rounds: median over rounds")
            say(f"{'configuration':<46} {'wall s':>7} {'img/s':>7} {'(min-max)':>13} {'steady':>7} {'vs base':>8} "
                  f"{'CPU ms/img':>10} {'same regions':>13} {'DetEval F':>9} {'IoU F':>6}")
            for name, _, _ in configs:
                ips = [r["images_per_s"] for r in runs[name]]
                st = [r["steady_images_per_s"] for r in runs[name] if r["steady_images_per_s"]]
                same = _same(_regions(outs[name]), ref)
                de, iou = _score(outs[name], args.images)
                row = {"configuration": name, "wall_s": statistics.median(r["wall_s"] for r in runs[name]),
                       "images_per_s": statistics.median(ips), "min": min(ips), "max": max(ips),
                       "steady_images_per_s": statistics.median(st) if st else None,
                       "ratio_to_baseline": statistics.median(ips) / base_ips, "same_regions_as_workers_1": same,
                       "deteval_f": de, "iou_f": iou, "runs": runs[name],
                       "cpu_ms_per_image": 1e3 * statistics.median(r["cpu_s"] for r in runs[name]) / n}
                report["part1"].append(row)
                say(f"{name:<46} {row['wall_s']:7.2f} {row['images_per_s']:7.1f} "
                      f"{f'({min(ips):.1f}-{max(ips):.1f})':>13} {row['steady_images_per_s'] or float('nan'):7.1f} "
                      f"{row['ratio_to_baseline']:7.2f}x {row['cpu_ms_per_image']:10.1f} {'yes' if same else 'NO':>13} "
                      f"{de:9.3f} {iou:6.3f}",
                      flush=True)

        if "part2" not in args.skip:
            big = tmp / "big"
            big.mkdir()
            for k in range(args.repeat):
                for p in photos:
                    os.symlink(p, big / f"r{k:02d}_{p.name}")
            n = args.repeat * len(photos)
            say(f"\n{n} images ({args.repeat} x {len(photos)} photos, distinct names), default preset, one run each")
            results = {}
            cluster = None
            try:
                import distributed

                cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                                   host="127.0.0.1", dashboard_address=None,
                                                   worker_dashboard_address=None)
                dask_pids = [pid for pid in _descendants(os.getpid())]
                # warm each Dask worker's localizer (made once per worker, on its first task)
                run_cli(detect(REPO, photos[0], tmp / "dw.jsonl", "--dask", cluster.scheduler_address),
                        tmp / "dw.jsonl", 1, cwd=REPO)
            except ImportError:
                say("  (dask not installed: pip install '.[dask]'; no LocalCluster row)")
            configs = [("baseline (one process)", base, ()), ("--workers 1", REPO, ("--workers", "1")),
                       ("--workers 2", REPO, ("--workers", "2"))]
            if cluster is not None:
                configs.append(("Dask LocalCluster, 2 workers (--dask)", REPO, ("--dask", cluster.scheduler_address)))
            try:
                for name, tree, extra in configs:
                    out = tmp / f"p2-{len(results)}.jsonl"
                    pids = dask_pids if "--dask" in extra else ()
                    res = run_cli(detect(tree, big, out, *extra), out, n, cwd=tree, extra_pids=pids)
                    results[name] = (res, out)
                    say(f"  {name:<40} {res['wall_s']:7.2f} s  {res['images_per_s']:6.1f} img/s  steady "
                          f"{res['steady_images_per_s'] or float('nan'):6.1f}  CPU {res['cpu_s']:6.1f} s  load "
                          f"{os.getloadavg()[0]:.2f}  RSS MiB peak (growth 10%->95%): {_proc_summary(res)}", flush=True)
                # SIGKILL half-way, then --resume
                out = tmp / "killed.jsonl"
                killed = run_cli(detect(REPO, big, out, "--workers", "2"), out, n, cwd=REPO, kill_at=n // 2)
                resumed = run_cli(detect(REPO, big, out, "--workers", "2", "--resume"), out, n, cwd=REPO)
            finally:
                if cluster is not None:
                    cluster.close()
            ref = _regions(results["--workers 1"][1])
            w2 = results["--workers 2"][0]
            say(f"\n{'configuration':<42} {'wall s':>7} {'img/s':>7} {'steady':>7} {'vs workers 1':>12} "
                  f"{'CPU ms/img':>10} {'same regions':>13} {'peak RSS MiB, growth 10%->95% (largest processes)'}")
            w1 = results["--workers 1"][0]["images_per_s"]
            for name, (res, out) in results.items():
                same = _same(_regions(out), ref)
                report["part2"].append(dict(res, configuration=name, same_regions_as_workers_1=same,
                                            ratio_to_workers_1=res["images_per_s"] / w1))
                say(f"{name:<42} {res['wall_s']:7.2f} {res['images_per_s']:7.1f} "
                      f"{res['steady_images_per_s'] or float('nan'):7.1f} {res['images_per_s'] / w1:11.2f}x "
                      f"{1e3 * res['cpu_s'] / n:10.1f} {'yes' if same else 'NO':>13} {_proc_summary(res)}")
            recs = _regions(out)
            once = sorted(recs) == sorted(ref) and all(len(v) == 1 for v in recs.values())
            lost = killed["wall_s"] + resumed["wall_s"] - w2["wall_s"]
            report["resume"] = {"killed_after_lines": killed["lines"], "killed_wall_s": killed["wall_s"],
                                "resume_wall_s": resumed["wall_s"], "full_wall_s": w2["wall_s"], "lost_s": lost,
                                "every_image_once": once, "same_regions": _same(recs, ref)}
            say(f"\n--workers 2 killed (SIGKILL) at {killed['lines']} of {n} lines after {killed['wall_s']:.1f} s, "
                  f"--resume {resumed['wall_s']:.1f} s: {lost:.1f} s lost against one run ({w2['wall_s']:.1f} s); "
                  f"every image exactly once: {'yes' if once else 'NO'}; same regions: "
                  f"{'yes' if _same(recs, ref) else 'NO'}")
    say(f"# load at the end {os.getloadavg()}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(printed) + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
