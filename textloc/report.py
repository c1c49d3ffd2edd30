"""Evaluation reports: ``summary.md``, ``summary.html``, a PR curve and a failure gallery.

:func:`write_report` turns an :class:`~textloc.evaluate.EvaluationResult`
into files a person can read: both protocols' precision / recall / F, the
paper's recall and false-alarm rate (eqs. 13-14), images per second (eq. 15),
milliseconds per image (median, 95th percentile), optional rows for other
systems side by side, the precision-recall curve over the score threshold as
``pr_curve.svg`` (always; also inline in ``summary.html``; drawn without
matplotlib), ``pr_curve.csv`` (always) and ``pr_curve.png`` (when matplotlib,
the optional ``plot`` extra, is installed), and ``gallery/`` with the images
that have the most misses and the most false alarms drawn in.

Gallery colours (IoU protocol): green = detection that hit a box, red = false
alarm, blue = missed box, grey = don't-care box or ignored detection.  Each
picture has a caption strip on top (its counts), so it is a few pixels taller
than the (downscaled) image.
"""

from __future__ import annotations

import csv
import html
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .evaluate import EvaluationResult, ImageDetections, pr_curve

__all__ = ["ROW_FIELDS", "ReportFiles", "summary_row", "write_report"]

# key, column title, kind
ROW_FIELDS = (
    ("n_images", "images", "int"),
    ("iou_precision", "IoU P", "pct"),
    ("iou_recall", "IoU R", "pct"),
    ("iou_f", "IoU F", "pct"),
    ("rotated_iou_f", "rotated IoU F", "pct"),
    ("deteval_precision", "DetEval P", "pct"),
    ("deteval_recall", "DetEval R", "pct"),
    ("deteval_f", "DetEval F", "pct"),
    ("recall", "recall (eq. 13)", "pct"),
    ("false_alarm_rate", "FAR (eq. 14)", "pct"),
    ("images_per_second", "images/s (eq. 15)", "num"),
    ("ms_median", "ms/image median", "num"),
    ("ms_p95", "ms/image p95", "num"),
    ("duplicate_rate", "duplicates", "pct"),
    ("nesting_rate", "nested", "pct"),
)
_KEYS = tuple(k for k, _, _ in ROW_FIELDS)
GREEN, RED, BLUE, GREY = (0, 200, 0), (0, 0, 255), (255, 64, 0), (160, 160, 160)


def summary_row(result: EvaluationResult) -> dict:
    """The headline numbers of a result as a flat dict (keys of :data:`ROW_FIELDS`).

    Examples
    --------
    >>> from textloc.datasets import Sample
    >>> from textloc.evaluate import evaluate
    >>> r = evaluate([Sample(image="a.png", boxes=[[0, 0, 9, 9]])],
    ...              [ImageDetections(image="a.png", boxes=[[0, 0, 9, 9]], ms=40.0)])
    >>> row = summary_row(r)
    >>> row["iou_f"], row["images_per_second"], row["ms_p95"]
    (1.0, 25.0, 40.0)
    """
    return {"n_images": result.n_images,
            "iou_precision": result.iou.precision, "iou_recall": result.iou.recall, "iou_f": result.iou.f,
            "rotated_iou_f": None if result.rotated is None else result.rotated.f,
            "deteval_precision": result.deteval.precision, "deteval_recall": result.deteval.recall,
            "deteval_f": result.deteval.f, "recall": result.recall,
            "false_alarm_rate": result.false_alarm_rate, "images_per_second": result.images_per_second,
            "ms_median": result.ms_median, "ms_p95": result.ms_p95, "duplicate_rate": result.duplicate_rate,
            "nesting_rate": result.nesting_rate}


def _row_of(name, value) -> dict:
    if isinstance(value, EvaluationResult):
        return summary_row(value)
    if not hasattr(value, "items"):
        raise TypeError(f"extra_rows[{name!r}] must be an EvaluationResult or a dict of numbers, "
                        f"got {type(value).__name__}")
    unknown = sorted(set(value) - set(_KEYS))
    if unknown:
        raise ValueError(f"extra_rows[{name!r}] has unknown keys {unknown}; accepted keys are {list(_KEYS)}")
    for k, v in value.items():
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            raise ValueError(f"extra_rows[{name!r}][{k!r}] must be a finite number or None, got {v!r}")
    return dict(value)


def _fmt(value, kind) -> str:
    if value is None:
        return "—"
    if kind == "pct":
        return f"{100 * value:.1f}%"
    if kind == "int":
        return str(int(value))
    return f"{value:.2f}" if value < 100 else f"{value:.0f}"


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote."""

    markdown: Path
    html: Path
    pr_csv: Path
    pr_svg: Path
    pr_png: Path | None
    gallery: tuple
    notes: tuple

    def to_dict(self) -> dict:
        return {"markdown": str(self.markdown), "html": str(self.html), "pr_csv": str(self.pr_csv),
                "pr_svg": str(self.pr_svg),
                "pr_png": None if self.pr_png is None else str(self.pr_png),
                "gallery": [str(p) for p in self.gallery], "notes": list(self.notes)}


# ----------------------------------------------------------------------------- PR curve
def _write_pr(curve, out_dir: Path, title: str, notes: list):
    csv_path = out_dir / "pr_curve.csv"
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["threshold", "n_det", "iou_precision", "iou_recall", "deteval_precision", "deteval_recall"])
        for p in curve.points:
            w.writerow([repr(p.threshold), p.n_det, f"{p.iou_precision:.6f}", f"{p.iou_recall:.6f}",
                        f"{p.deteval_precision:.6f}", f"{p.deteval_recall:.6f}"])
    try:
        from matplotlib.figure import Figure  # optional extra: textloc[plot]
    except ImportError:
        notes.append("pr_curve.png skipped: matplotlib is not installed (pip install 'textloc[plot]'); "
                     "the curve is in pr_curve.svg and pr_curve.csv")
        return csv_path, None
    fig = Figure(figsize=(5.5, 4.5), dpi=100)
    ax = fig.subplots()
    for proto, label, _, dash in _PROTOCOLS:
        pts = curve.as_tuples(proto)
        ax.plot([r for _, _, r in pts], [p for _, p, _ in pts], "-" if dash is None else "--", label=label)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.01), title=title[:60])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    png = out_dir / "pr_curve.png"
    fig.savefig(png)
    return csv_path, png


# Fixed layout of the SVG plot (pixels): the same frame, ticks and legend for any data.
SVG_SIZE = (640, 420)
PLOT_AREA = (64.0, 44.0, 320.0, 320.0)  # x, y, width, height of the unit square recall x precision
_TICKS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
# protocol, legend label, colour, dash pattern (colour and dash differ, for grey-scale prints)
_PROTOCOLS = (("iou", "IoU >= 0.5 one-to-one", "#1f77b4", None),
              ("deteval", "ICDAR 2013 DetEval", "#d62728", "6 4"))


def _xy(recall, precision) -> tuple[float, float]:
    """Pixel position of (recall, precision), rounded to 0.1 px (0.0003 of an axis)."""
    x0, y0, w, h = PLOT_AREA
    return round(x0 + w * float(recall), 1), round(y0 + h * (1.0 - float(precision)), 1)


def _pr_svg(curve, *, title: str, operating, threshold_text: str) -> str:
    """The PR curve as a standalone SVG document (no XML declaration, so it also inlines in HTML).

    Parameters
    ----------
    curve : PRCurve
        One polyline per protocol (IoU, DetEval) when it has points; none when empty.
    title : str
        Shown on top (cut to 70 characters) and in full as the SVG's ``<title>``.
    operating : mapping of str to (precision, recall)
        Marked with a circle per protocol ('iou', 'deteval'): the scored result.
    threshold_text : str
        What was scored, for the legend ("all detections", "score >= 0.5").

    Examples
    --------
    >>> from xml.etree import ElementTree
    >>> from textloc.evaluate import PRCurve, PRPoint
    >>> c = PRCurve(points=(PRPoint(0.9, 1, 1.0, 0.5, 1.0, 0.5), PRPoint(0.3, 2, 0.5, 0.5, 0.5, 1.0)))
    >>> svg = _pr_svg(c, title="a <b>", operating={"iou": (0.5, 0.5), "deteval": (0.5, 1.0)},
    ...               threshold_text="all detections")
    >>> root = ElementTree.fromstring(svg)
    >>> [el.get("points") for el in root.iter("{http://www.w3.org/2000/svg}polyline")]
    ['224.0,44.0 224.0,204.0', '224.0,44.0 384.0,204.0']
    """
    e = html.escape
    width, height = SVG_SIZE
    x0, y0, w, h = PLOT_AREA
    x1, y1 = x0 + w, y0 + h
    shown = title if len(title) <= 70 else title[:69] + "\u2026"
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12" role="img" '
           f'aria-label="{e("Precision-recall curve: " + title)}">',
           f"<title>{e('Precision-recall curve: ' + title)}</title>",
           f'<rect x="0" y="0" width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2:g}" y="24" text-anchor="middle" font-size="14">{e(shown)}</text>']
    # grid, ticks and tick labels
    for t in _TICKS:
        gx, gy = _xy(t, t)
        out.append(f'<line x1="{gx}" y1="{y0}" x2="{gx}" y2="{y1}" stroke="#ddd" stroke-width="1"/>')
        out.append(f'<line x1="{x0}" y1="{gy}" x2="{x1}" y2="{gy}" stroke="#ddd" stroke-width="1"/>')
        out.append(f'<line x1="{gx}" y1="{y1}" x2="{gx}" y2="{y1 + 5}" stroke="black" stroke-width="1"/>')
        out.append(f'<line x1="{x0 - 5}" y1="{gy}" x2="{x0}" y2="{gy}" stroke="black" stroke-width="1"/>')
        out.append(f'<text x="{gx}" y="{y1 + 19}" text-anchor="middle" data-tick="x">{t:.1f}</text>')
        out.append(f'<text x="{x0 - 8}" y="{gy + 4}" text-anchor="end" data-tick="y">{t:.1f}</text>')
    out.append(f'<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="black" '
               f'stroke-width="1" data-role="plot-area"/>')
    out.append(f'<text x="{x0 + w / 2:g}" y="{y1 + 40}" text-anchor="middle">recall</text>')
    out.append(f'<text x="18" y="{y0 + h / 2:g}" text-anchor="middle" '
               f'transform="rotate(-90 18 {y0 + h / 2:g})">precision</text>')
    # the curves: consecutive points that round to the same pixel are drawn once; a curve of one
    # distinct point also gets a dot (a one-point polyline draws nothing)
    for proto, label, colour, dash in _PROTOCOLS if curve.points else ():
        pts = []
        for _, p, r in curve.as_tuples(proto):
            xy = _xy(r, p)
            if not pts or pts[-1] != xy:
                pts.append(xy)
        style = "" if dash is None else f' stroke-dasharray="{dash}"'
        out.append(f'<polyline points="{" ".join(f"{x},{y}" for x, y in pts)}" fill="none" '
                   f'stroke="{colour}" stroke-width="2" stroke-linejoin="round" stroke-linecap="round"'
                   f'{style} data-protocol="{proto}"><title>{e(label)}</title></polyline>')
        if len(pts) == 1:
            out.append(f'<circle cx="{pts[0][0]}" cy="{pts[0][1]}" r="3" fill="{colour}" '
                       f'data-protocol="{proto}" data-role="point"/>')
    if not curve.points:
        out.append(f'<text x="{x0 + w / 2:g}" y="{y0 + h / 2:g}" text-anchor="middle" fill="#666">'
                   "no scored detections: no curve</text>")
    # operating points (the scored result), on top of the curves; smaller for each protocol, so
    # that equal points show as concentric discs
    for k, (proto, label, colour, _) in enumerate(_PROTOCOLS):
        if proto not in operating:
            continue
        p, r = operating[proto]
        cx, cy = _xy(r, p)
        tip = e(f"{label}: precision {100 * p:.1f}%, recall {100 * r:.1f}% ({threshold_text})")
        out.append(f'<circle cx="{cx}" cy="{cy}" r="{6 - 2.5 * k:g}" fill="{colour}" stroke="black" '
                   f'stroke-width="1.5" data-protocol="{proto}" data-role="operating"><title>{tip}</title>'
                   "</circle>")
    # legend, right of the plot
    lx, ly = x1 + 16, y0 + 12
    for k, (proto, label, colour, dash) in enumerate(_PROTOCOLS):
        yy = ly + 20 * k
        style = "" if dash is None else f' stroke-dasharray="{dash}"'
        out.append(f'<line x1="{lx}" y1="{yy}" x2="{lx + 28}" y2="{yy}" stroke="{colour}" '
                   f'stroke-width="2"{style}/>')
        out.append(f'<text x="{lx + 34}" y="{yy + 4}">{e(label)}</text>')
    yy = ly + 20 * len(_PROTOCOLS)
    out.append(f'<circle cx="{lx + 14}" cy="{yy}" r="6" fill="white" stroke="black" stroke-width="1.5"/>')
    out.append(f'<text x="{lx + 34}" y="{yy + 4}">operating point</text>')
    out.append(f'<text x="{lx + 34}" y="{yy + 20}" fill="#444">({e(threshold_text)})</text>')
    out.append("</svg>")
    return "\n".join(out)


# ----------------------------------------------------------------------------- gallery
def _poly(pts, scale):
    return np.round(np.asarray(pts, np.float64) * scale).astype(np.int32).reshape(-1, 1, 2)


def _rect(b):
    x, y, w, h = b
    return [[x, y], [x + w, y], [x + w, y + h], [x, y + h]]


def _draw(sample, det: ImageDetections, res, max_side: int):
    img = cv2.imread(str(sample.image), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        return None
    scale = min(1.0, max_side / max(img.shape[:2]))
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    t = max(2, round(max(img.shape[:2]) / 400))
    iou = res.iou
    for i, q in enumerate(sample.quads):
        if sample.dont_care[i]:
            cv2.polylines(img, [_poly(q, scale)], True, GREY, 1, cv2.LINE_AA)
        elif not iou.gt_matched[i]:
            cv2.polylines(img, [_poly(q, scale)], True, BLUE, t + 1, cv2.LINE_AA)
    for j, b in enumerate(det.boxes):
        shape = det.polygons[j] if det.polygons is not None else _rect(b)
        colour = GREY if iou.det_ignored[j] else GREEN if iou.det_matched[j] else RED
        cv2.polylines(img, [_poly(shape, scale)], True, colour, t, cv2.LINE_AA)
    # caption in a white strip above the picture, so that it hides no box
    label = f"{sample.name}: {iou.hits} hits, {iou.misses} misses, {iou.false_alarms} false alarms"
    (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
    fs = min(0.5 * t, (img.shape[1] - 6) / tw)
    strip = max(12, int(th * fs) + 10)
    img = cv2.copyMakeBorder(img, strip, 0, 0, 0, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(img, label, (3, strip - 5), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _gallery(result, by_name, dets, out_dir, count, max_side, notes):
    gdir = out_dir / "gallery"
    gdir.mkdir(exist_ok=True)
    written = []
    for kind, key in (("misses", lambda r: r.iou.misses), ("false_alarms", lambda r: r.iou.false_alarms)):
        ranked = sorted((r for r in result.images if key(r) > 0), key=lambda r: -key(r))[:count]
        for rank, r in enumerate(ranked, start=1):
            sample = by_name[r.image]
            d = dets.get(r.image, ImageDetections(image=r.image)).above(result.score_threshold)
            if len(d) != r.n_det:
                raise ValueError(f"detections for {r.image!r} do not match the result "
                                 f"({len(d)} detections, the result has {r.n_det})")
            img = _draw(sample, d, r, max_side)
            if img is None:
                notes.append(f"gallery: could not read {str(sample.image)!r}")
                continue
            path = gdir / f"{kind}_{rank:02d}_{Path(r.image).stem}.jpg"
            cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            written.append(path)
    return written


# ----------------------------------------------------------------------------- documents
def _protocol_text(result) -> list[str]:
    c = result.config
    thr = "all detections" if result.score_threshold is None else f"detections with score >= {result.score_threshold:g}"
    return [
        f"Scored: {thr}.",
        f"IoU protocol (the paper's eqs. 13-14): maximum one-to-one matching at IoU >= {c.iou_threshold:g}; "
        f"detections more than {c.ignore_overlap:g} inside a don't-care box, or matching one, are ignored. "
        "Rotated IoU F: the same matching on the oriented shapes (ground-truth quads, detection polygons).",
        f"ICDAR 2013 DetEval: tr = {c.area_recall:g}, tp = {c.area_precision:g}, split credit "
        f"{c.split_credit:g}, merge credit {c.merge_credit:g}, centre-distance threshold "
        f"{c.center_threshold:g}, split area rule '{c.split_rule}'"
        + (" (union of the pieces, not the official sum)" if c.split_rule == "union" else " (official)") + ".",
        "Empty cases: recall = 1 without boxes, precision = 1 without detections; totals pool counts over images.",
    ]


def _counts(result) -> list[tuple[str, str]]:
    i = result.iou
    return [("images", str(result.n_images)), ("text boxes (care)", str(i.n_gt)),
            ("don't-care boxes", str(result.n_dont_care)), ("detections", str(result.n_det)),
            ("ignored detections (IoU / DetEval)", f"{i.n_ignored} / {result.deteval.n_ignored}"),
            ("hits", str(i.hits)), ("misses", str(i.misses)), ("false alarms", str(i.false_alarms)),
            ("duplicate detections (IoU >= %g)" % result.config.duplicate_iou, str(result.n_duplicates)),
            ("nested detections (>= %g inside a larger one)" % result.config.nesting_inside, str(result.n_nested)),
            ("images with a detector error", str(result.n_errors)), ("timed images", str(len(result.ms)))]


def _markdown(title, rows, result, files, notes) -> str:
    out = [f"# {title}", ""]
    out.append("| system | " + " | ".join(t for _, t, _ in ROW_FIELDS) + " |")
    out.append("|---" * (len(ROW_FIELDS) + 1) + "|")
    for name, row in rows:
        out.append(f"| {name} | " + " | ".join(_fmt(row.get(k), kind) for k, _, kind in ROW_FIELDS) + " |")
    out += ["", "## Counts", "", "| | |", "|---|---|"]
    out += [f"| {k} | {v} |" for k, v in _counts(result)]
    out += ["", "## Protocol", ""] + [f"- {t}" for t in _protocol_text(result)]
    out += ["", "## Precision-recall over the score threshold", ""]
    out.append("![Precision-recall curve](pr_curve.svg)")
    out.append("")
    out.append("Files: [pr_curve.svg](pr_curve.svg)" + (", [pr_curve.png](pr_curve.png)" if files["png"] else "")
               + "; data: [pr_curve.csv](pr_curve.csv)")
    out += ["", "## Gallery", "",
            "Green: detection that hit a box; red: false alarm; blue: missed box; grey: don't care / ignored.", ""]
    out += [f"- [{p.name}](gallery/{p.name})" for p in files["gallery"]] or ["(no misses or false alarms)"]
    if notes:
        out += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    return "\n".join(out) + "\n"


def _html(title, rows, result, files, notes) -> str:
    e = html.escape
    head = "".join(f"<th>{e(t)}</th>" for _, t, _ in ROW_FIELDS)
    body = "".join("<tr><th>" + e(name) + "</th>" + "".join(
        f"<td>{e(_fmt(row.get(k), kind))}</td>" for k, _, kind in ROW_FIELDS) + "</tr>" for name, row in rows)
    counts = "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in _counts(result))
    proto = "".join(f"<li>{e(t)}</li>" for t in _protocol_text(result))
    links = '<a href="pr_curve.svg">pr_curve.svg</a>' + (
        ', <a href="pr_curve.png">pr_curve.png</a>' if files["png"] else "")
    gallery = "".join(f'<figure><a href="gallery/{e(p.name)}"><img src="gallery/{e(p.name)}" width="320" '
                      f'alt="{e(p.name)}"></a><figcaption>{e(p.name)}</figcaption></figure>'
                      for p in files["gallery"]) or "<p>(no misses or false alarms)</p>"
    note = ("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>") if notes else ""
    style = ("body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
             "figure{display:inline-block;margin:4px}figcaption{font-size:small}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{e(title)}</title>"
            f"<style>{style}</style></head><body>\n<h1>{e(title)}</h1>\n"
            f"<table><tr><th>system</th>{head}</tr>{body}</table>\n"
            f"<h2>Counts</h2><table>{counts}</table>\n<h2>Protocol</h2><ul>{proto}</ul>\n"
            f"<h2>Precision-recall over the score threshold</h2>\n<div>{files['svg']}</div>\n"
            f'<p>Files: {links}; data: <a href="pr_curve.csv">pr_curve.csv</a></p>\n'
            "<h2>Gallery</h2><p>Green: detection that hit a box; red: false alarm; blue: missed box; "
            f"grey: don't care / ignored.</p>{gallery}\n{note}\n</body></html>\n")


def write_report(result: EvaluationResult, out_dir, *, samples, detections, title: str,
                 extra_rows=None, gallery_count: int = 6, max_side: int = 1024,
                 pr_thresholds=None, name: str = "textloc") -> ReportFiles:
    """Write ``summary.md``, ``summary.html``, the PR curve (SVG, CSV, PNG) and the gallery.

    Parameters
    ----------
    result : EvaluationResult
        From :func:`textloc.evaluate.evaluate` on ``samples`` and ``detections``.
    out_dir : str or Path
        Created if needed; files in it are overwritten.
    samples : sequence of Sample
        The ground truth that was scored (for the PR curve and the gallery).
    detections : iterable of ImageDetections
        The detections that were scored.
    title : str
        Heading of the report.
    extra_rows : mapping of str to EvaluationResult or dict, optional
        Other systems shown side by side; a dict holds any of the keys of
        :data:`ROW_FIELDS` (missing ones show as "—").
    gallery_count : int
        Images per gallery list (most misses, most false alarms).
    max_side : int
        Gallery images are downscaled to this longest side.
    pr_thresholds : sequence of float, optional
        Score thresholds of the PR curve; default every distinct score.
    name : str
        Row label of ``result``.
    """
    if not isinstance(result, EvaluationResult):
        raise TypeError(f"result must be an EvaluationResult, got {type(result).__name__}")
    for arg, v, lo in (("gallery_count", gallery_count, 0), ("max_side", max_side, 16)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{arg} must be an integer >= {lo}, got {v!r}")
    rows = [(str(name), summary_row(result))]
    for k, v in (extra_rows or {}).items():
        rows.append((str(k), _row_of(k, v)))
    detections = list(detections)
    by_name = {s.name: s for s in samples}
    missing = [r.image for r in result.images if r.image not in by_name]
    if missing:
        raise ValueError(f"samples do not match the result: no sample for {missing[:3]}")
    used = [by_name[r.image] for r in result.images]
    dets = {d.name: d for d in detections}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    curve = pr_curve(used, detections, config=result.config, thresholds=pr_thresholds, missing="empty")
    csv_path, png = _write_pr(curve, out_dir, title, notes)
    thr = "all detections" if result.score_threshold is None else f"score >= {result.score_threshold:g}"
    svg = _pr_svg(curve, title=title, threshold_text=thr,
                  operating={"iou": (result.iou.precision, result.iou.recall),
                             "deteval": (result.deteval.precision, result.deteval.recall)})
    svg_path = out_dir / "pr_curve.svg"
    svg_path.write_text(svg + "\n", encoding="utf-8")
    gallery = _gallery(result, by_name, dets, out_dir, gallery_count, max_side, notes)
    files = {"png": png, "svg": svg, "gallery": gallery}
    md, page = out_dir / "summary.md", out_dir / "summary.html"
    md.write_text(_markdown(title, rows, result, files, notes), encoding="utf-8")
    page.write_text(_html(title, rows, result, files, notes), encoding="utf-8")
    return ReportFiles(markdown=md, html=page, pr_csv=csv_path, pr_svg=svg_path, pr_png=png,
                       gallery=tuple(gallery), notes=tuple(notes))
