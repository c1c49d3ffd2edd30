"""``textloc eval``: detection over an annotated dataset, both protocols, a report."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2

from ._progress import progress
from .datasets import read_dataset
from .evaluate import ImageDetections, evaluate, level_for, load_detections_jsonl

__all__ = ["detect_dataset", "run_eval", "format_summary"]


def detect_dataset(samples, localizer, *, show_progress=True):
    """Run ``localizer`` over every sample's image; a list of :class:`ImageDetections` (ms = time in detect)."""
    out = []
    for s in progress(samples, desc="detect", enabled=show_progress):
        img = cv2.imread(str(s.image), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        if img is None:
            out.append(ImageDetections(image=str(s.image), error="cannot read image"))
            continue
        t0 = time.perf_counter()
        regions = localizer.detect(img)
        ms = (time.perf_counter() - t0) * 1e3
        out.append(ImageDetections(
            image=str(s.image),
            boxes=[[r.x, r.y, r.w, r.h] for r in regions],
            scores=[r.score for r in regions],
            polygons=[r.polygon for r in regions] if regions else None,
            width=img.shape[1], height=img.shape[0], ms=ms, words=[r.words for r in regions],
        ))
    return out


def format_summary(result, title: str) -> str:
    d, i = result.deteval, result.iou
    ms = result.ms_median
    lines = [
        title,
        f"  images {len(result.images)}",
        f"  DetEval (ICDAR 2013, union split rule)  P {d.precision:.3f}  R {d.recall:.3f}  F {d.f:.3f}",
        f"  IoU >= 0.5 one-to-one                   P {i.precision:.3f}  R {i.recall:.3f}  F {i.f:.3f}",
    ]
    if result.rotated is not None:
        o = result.rotated
        lines.append(f"  rotated IoU >= 0.5 (polygons)           P {o.precision:.3f}  R {o.recall:.3f}  F {o.f:.3f}")
    lines += [
        f"  paper criteria: recall (eq. 13) {result.recall:.3f}, false alarm rate (eq. 14) "
        f"{result.false_alarm_rate:.3f}, duplicate rate {result.duplicate_rate:.3f}, nesting rate "
        f"{result.nesting_rate:.3f}",
    ]
    if ms is not None:
        lines.append(f"  speed (eq. 15) {result.images_per_second:.1f} images/s; ms per image median {ms:.2f}, "
                     f"p95 {result.ms_p95:.2f}")
    return "\n".join(lines)


def _at_level(samples, dets, level):
    """Each record at ``level`` (``"auto"``: its sample's ground-truth level), for scoring and the report alike."""
    fmt = {s.name: s.format for s in samples}
    return [d.at_level(level if level != "auto" else level_for(fmt[d.name]) if fmt.get(d.name) else "line")
            for d in dets]


def run_eval(data, *, detections=None, preset: str = "default", max_side=None, model=None, level: str = "auto",
             report=None, json_out=None, quiet: bool = False) -> int:
    """``textloc eval``: score textloc (or another detector's JSON Lines) on the dataset ``data``.

    Parameters
    ----------
    data : path-like
        Dataset folder (``images/`` beside ``gt/``, :func:`textloc.datasets.read_dataset`).
    detections : path-like, optional
        Score this JSON Lines file (``textloc detect --json`` format) instead of running textloc.
    preset, max_side, model
        The localizer (:func:`textloc.presets.config_for`; ``max_side`` 0: no limit); with
        ``detections``, ``max_side`` only names the side the detections were made at.
    report : path-like, optional
        Folder for :func:`textloc.report.write_report`.
    json_out : path-like, optional
        Also write the totals and per-image results there as JSON.
    level : {"auto", "line", "word"}
        Score the regions (text lines) or their words; ``"auto"``: the level of the dataset's
        ground truth (:func:`textloc.evaluate.level_for`).
    quiet : bool
        No progress bar.

    Returns the exit status (0); the summary goes to stdout, the report's file list to stderr.
    """
    samples = read_dataset(data)
    if detections:
        dets = load_detections_jsonl(detections)
        name = Path(detections).stem
        dets = _at_level(samples, dets, level)
        result = evaluate(samples, dets, missing="empty", rotated=True)
        limit = max_side  # (what the user says the detections were made at)
    else:
        from .localizer import TextLocalizer
        from .presets import config_for

        config = config_for(preset, max_side)
        loc = TextLocalizer(config, model=model, preset=preset)
        loc.warmup()
        dets = detect_dataset(samples, loc, show_progress=not quiet)
        name = "textloc"
        dets = _at_level(samples, dets, level)
        result = evaluate(samples, dets, rotated=True)
        limit = config.max_side
    side = f"longest side {limit}" if limit else "native resolution"
    levels = sorted({level_for(s.format) if s.format else "line" for s in samples}) if level == "auto" else [level]
    title = (f"{name} on {data} ({side}; {' and '.join(levels)} level; axis-aligned boxes, rotated IoU on "
             "the polygons)")
    print(format_summary(result, title))
    if json_out:
        with open(json_out, "w") as f:
            json.dump(result.to_dict(images=True), f, indent=1)
    if report:
        from .report import write_report

        files = write_report(result, report, samples=samples, detections=dets, title=title, name=name)
        print(f"report: {files.markdown}, {files.html}, {len(files.gallery)} gallery images"
              + "".join(f"\n  note: {n}" for n in files.notes), file=sys.stderr)
    return 0
