"""Reports on synthetic images: files, numbers, colours of the gallery drawings."""

from __future__ import annotations

import importlib.util
import sys
import types
from html.parser import HTMLParser
from xml.etree import ElementTree

import cv2
import numpy as np
import pytest

from textloc.datasets import Sample
from textloc.evaluate import ImageDetections, PRCurve, PRPoint, evaluate, pr_curve
from textloc.report import BLUE, GREEN, RED, ROW_FIELDS, _pr_svg, summary_row, write_report

HAVE_MPL = importlib.util.find_spec("matplotlib") is not None


@pytest.fixture
def case(tmp_path):
    """Three images.  a: 1 hit + 1 miss; b: 1 hit + 2 false alarms; c (3000 px wide): 1 hit."""
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    specs = {
        "a.png": ((200, 300), [[20, 20, 60, 20], [120, 100, 80, 30]], [[20, 20, 60, 20]]),
        "b.jpg": ((240, 320), [[30, 40, 100, 30]],
                  [[30, 40, 100, 30], [200, 150, 60, 40], [10, 180, 50, 30]]),
        "c.png": ((200, 3000), [[100, 50, 400, 60]], [[100, 50, 400, 60]]),
    }
    samples, dets = [], []
    for k, (name, (shape, gt, det)) in enumerate(specs.items()):
        cv2.imwrite(str(img_dir / name), np.full(shape + (3,), 255, np.uint8))
        samples.append(Sample(image=img_dir / name, boxes=gt))
        dets.append(ImageDetections(image=f"/elsewhere/{name}", boxes=det,
                                    scores=np.linspace(0.9, 0.5, len(det)), ms=20.0 + 10 * k))
    return samples, dets


def test_write_report(tmp_path, case):
    samples, dets = case
    res = evaluate(samples, dets)
    # by hand: 4 care boxes, 3 hits; 5 detections, 2 false alarms (both in b)
    assert (res.iou.hits, res.iou.misses, res.iou.false_alarms) == (3, 1, 2)
    peer = {"iou_precision": 0.25, "iou_recall": 0.5, "images_per_second": 3.0}
    out = write_report(res, tmp_path / "report", samples=samples, detections=dets, title="Synthetic <test>",
                       extra_rows={"peer": peer, "self again": res}, gallery_count=2, max_side=800)
    md = out.markdown.read_text(encoding="utf-8")
    page = out.html.read_text(encoding="utf-8")
    assert md.startswith("# Synthetic <test>") and "<h1>Synthetic &lt;test&gt;</h1>" in page
    # IoU P = 3/5 = 60.0 %, R = 3/4 = 75.0 %, F = 0.9 / 1.35 = 66.7 %, FAR = 2/5 = 40.0 %;
    # speed 3 images / (20 + 30 + 40 ms) = 33.33 img/s; median 30 ms
    row = md.splitlines()[4]
    assert row.startswith("| textloc | 3 | 60.0% | 75.0% | 66.7% |")
    assert "| 75.0% | 40.0% | 33.33 | 30.00 |" in row
    assert "| peer | — | 25.0% | 50.0% | — |" in md and "| self again | 3 |" in md
    assert "peer" in page and "33.33" in page
    assert out.pr_csv.read_text().splitlines()[0].startswith("threshold,n_det,iou_precision")
    # gallery: misses -> a only; false alarms -> b only
    names = sorted(p.name for p in out.gallery)
    assert names == ["false_alarms_01_b.jpg", "misses_01_a.jpg"]
    assert all(f"gallery/{n}" in md and f"gallery/{n}" in page for n in names)
    fa = cv2.imread(str(next(p for p in out.gallery if p.name.startswith("false"))))
    top = fa.shape[0] - 240  # caption strip above the picture
    assert fa.shape[1] == 320 and 10 <= top <= 40
    # b: hit box [30,40,100,30] drawn green at its left edge, false alarm [200,150,60,40] red
    assert _dominant(fa[top + 55, 30]) == GREEN and _dominant(fa[top + 170, 200]) == RED
    mi = cv2.imread(str(next(p for p in out.gallery if p.name.startswith("misses"))))
    top = mi.shape[0] - 200
    # a: missed box [120,100,80,30] blue, hit box [20,20,60,20] green, background white
    assert _dominant(mi[top + 115, 120]) == BLUE
    assert _dominant(mi[top + 30, 20]) == GREEN and _dominant(mi[top + 150, 250]) is None
    if HAVE_MPL:
        assert out.pr_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "pr_curve.png" in md
    else:
        assert out.pr_png is None and "matplotlib is not installed" in md


def _dominant(px):
    """Which drawing colour a (JPEG-blurred) BGR pixel shows, or None for white/grey."""
    b, g, r = (int(v) for v in px)
    for colour, strong, weak in ((BLUE, b, (g, r)), (GREEN, g, (b, r)), (RED, r, (b, g))):
        if strong > 150 and max(weak) < strong - 80:
            return colour
    return None


def test_report_without_matplotlib(tmp_path, case, monkeypatch):
    samples, dets = case
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    out = write_report(evaluate(samples, dets), tmp_path, samples=samples, detections=dets, title="t")
    assert out.pr_png is None and not (tmp_path / "pr_curve.png").exists()
    md, page = out.markdown.read_text(encoding="utf-8"), out.html.read_text(encoding="utf-8")
    assert "pr_curve.png skipped: matplotlib is not installed" in md
    assert any("matplotlib" in n for n in out.notes)
    # the picture is there all the same: the SVG file, shown by the markdown and inlined in the page
    assert out.pr_svg == tmp_path / "pr_curve.svg"
    svg = out.pr_svg.read_text(encoding="utf-8").strip()
    assert len(_svg_parts(svg)["curves"]) == 2
    assert "![Precision-recall curve](pr_curve.svg)" in md and svg in page
    assert "(pr_curve.png)" not in md and 'href="pr_curve.png"' not in page and "<img src=\"pr_curve" not in page


def test_report_links_png_when_matplotlib_draws_it(tmp_path, case, monkeypatch):
    """A stand-in matplotlib that records the plotted lines and writes a real (tiny) PNG."""
    samples, dets = case
    lines = []

    class Axes:
        def plot(self, x, y, style, label):
            lines.append((label, list(zip(x, y))))

        def set(self, **kw):
            pass

        def grid(self, **kw):
            pass

        def legend(self, **kw):
            pass

    class Figure:
        def __init__(self, **kw):
            pass

        def subplots(self):
            return Axes()

        def savefig(self, path):
            cv2.imwrite(str(path), np.zeros((4, 4, 3), np.uint8))

    mpl, fig = types.ModuleType("matplotlib"), types.ModuleType("matplotlib.figure")
    fig.Figure = Figure
    monkeypatch.setitem(sys.modules, "matplotlib", mpl)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", fig)
    out = write_report(evaluate(samples, dets), tmp_path, samples=samples, detections=dets, title="t")
    assert out.pr_png == tmp_path / "pr_curve.png" and out.pr_png.read_bytes()[:4] == b"\x89PNG"
    md, page = out.markdown.read_text(encoding="utf-8"), out.html.read_text(encoding="utf-8")
    assert "[pr_curve.png](pr_curve.png)" in md and 'href="pr_curve.png"' in page
    assert "![Precision-recall curve](pr_curve.svg)" in md
    assert out.pr_svg.read_text(encoding="utf-8").strip() in page
    assert not out.notes
    # both plots show the same curves: (recall, precision) of each protocol, in threshold order
    assert [label for label, _ in lines] == ["IoU >= 0.5 one-to-one", "ICDAR 2013 DetEval"]
    assert lines[0][1] == lines[1][1] == HAND_CURVE


# The case's curve worked out by hand, (recall, precision) by falling threshold, both protocols (the
# boxes are exact copies, so DetEval agrees with IoU): at 0.9 the three first detections, all hits
# (3/3, 3 of 4 boxes); at 0.7 b's false alarm joins (3/4); at 0.5 the second one (3/5).
HAND_CURVE = [(0.75, 1.0), (0.75, 0.75), (0.75, 0.6)]
SVG = "{http://www.w3.org/2000/svg}"
LABELS = {"iou": "IoU >= 0.5 one-to-one", "deteval": "ICDAR 2013 DetEval"}


def _svg_parts(text):
    """Parse an SVG made by the report: plot area, curves, dots, operating points, tick labels."""
    root = ElementTree.fromstring(text)
    assert root.tag == SVG + "svg"
    (area,) = [r for r in root.iter(SVG + "rect") if r.get("data-role") == "plot-area"]
    x0, y0, w, h = (float(area.get(k)) for k in ("x", "y", "width", "height"))

    def pr(x, y):  # pixel -> (recall, precision), checking that it lies in the plot area
        assert x0 <= x <= x0 + w and y0 <= y <= y0 + h, (x, y)
        return (x - x0) / w, (y0 + h - y) / h

    # legend: a coloured sample line, then its label; each protocol's curve, dot and operating point
    # are drawn in the look of its legend entry
    kids = list(root)
    legend = {t.text: (ln.get("stroke"), ln.get("stroke-dasharray")) for ln, t in zip(kids, kids[1:])
              if ln.tag == SVG + "line" and ln.get("stroke") not in ("black", "#ddd") and t.tag == SVG + "text"}
    assert list(legend) == list(LABELS.values())
    assert len({legend[k][0] for k in legend}) == len(LABELS)  # colours differ, not only the dashes
    curves = {}
    for line in root.iter(SVG + "polyline"):
        proto = line.get("data-protocol")
        pts = [tuple(float(v) for v in xy.split(",")) for xy in line.get("points").split()]
        curves[proto] = [pr(x, y) for x, y in pts]
        assert line.find(SVG + "title").text == LABELS[proto]
        assert (line.get("stroke"), line.get("stroke-dasharray")) == legend[LABELS[proto]]
    circles = {}
    for c in root.iter(SVG + "circle"):
        if c.get("data-role"):
            proto = c.get("data-protocol")
            circles.setdefault(c.get("data-role"), {})[proto] = pr(float(c.get("cx")), float(c.get("cy")))
            assert c.get("fill") == legend[LABELS[proto]][0]
    ticks = [(t.get("data-tick"), float(t.text), float(t.get("x")), float(t.get("y")))
             for t in root.iter(SVG + "text") if t.get("data-tick")]
    # tick labels stand where their value is drawn (within 5 px; ticks are 0.2 of an axis apart)
    for axis, value, x, y in ticks:
        if axis == "x":
            assert abs(x - (x0 + w * value)) <= 5 and y > y0 + h
        else:
            assert abs(y - (y0 + h * (1 - value))) <= 5 and x < x0
    return {"root": root, "area": (x0, y0, w, h), "curves": curves, "points": circles.get("point", {}),
            "operating": circles.get("operating", {}), "ticks": sorted((a, v) for a, v, _, _ in ticks)}


def _close(got, want, tol=0.01):
    """Same length, and each (recall, precision) within tol of the axis."""
    return len(got) == len(want) and all(abs(a - c) <= tol and abs(b - d) <= tol
                                         for (a, b), (c, d) in zip(got, want))


class _Nesting(HTMLParser):
    """Checks that every element of an HTML page is closed, in order."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__()
        self.stack, self.tags = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):  # <line .../> inside the SVG
        self.tags.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack.pop() == tag, f"</{tag}> closes {self.stack[-1:]}"


def _check_page(page):
    n = _Nesting()
    n.feed(page)
    n.close()
    assert not n.stack, f"unclosed: {n.stack}"
    assert "script" not in n.tags and "link" not in n.tags and "iframe" not in n.tags
    # no resource from elsewhere: the only address is the SVG namespace
    assert page.count("://") == page.count('xmlns="http://www.w3.org/2000/svg"')
    return n.tags


def test_report_svg_pr_curve(tmp_path, case):
    samples, dets = case
    res = evaluate(samples, dets)
    out = write_report(res, tmp_path, samples=samples, detections=dets, title="Synthetic <test> & co")
    for proto in ("iou", "deteval"):  # the hand-worked curve is the one the report draws
        assert _close([(r, p) for _, p, r in pr_curve(samples, dets).as_tuples(proto)], HAND_CURVE, 1e-12)
    svg = out.pr_svg.read_text(encoding="utf-8")
    parts = _svg_parts(svg)  # parses as XML; every drawn point inside the plot area
    assert set(parts["curves"]) == {"iou", "deteval"}  # one polyline per protocol
    assert _close(parts["curves"]["iou"], HAND_CURVE) and _close(parts["curves"]["deteval"], HAND_CURVE)
    assert parts["points"] == {}  # a real line, no extra dot
    # operating point: the scored result, all detections: P = 3/5, R = 3/4 in both protocols
    assert set(parts["operating"]) == {"iou", "deteval"}
    assert all(_close([v], [(0.75, 0.6)]) for v in parts["operating"].values())
    assert parts["ticks"] == [(a, v / 5) for a in "xy" for v in range(6)]
    texts = [t.text for t in parts["root"].iter(SVG + "text")]
    assert {"recall", "precision", "Synthetic <test> & co", "IoU >= 0.5 one-to-one", "ICDAR 2013 DetEval",
            "operating point", "(all detections)"} <= set(texts)
    assert parts["root"].find(SVG + "title").text == "Precision-recall curve: Synthetic <test> & co"
    assert "Synthetic &lt;test&gt; &amp; co" in svg
    # the page holds the same <svg> and stays well formed, with nothing from elsewhere
    page = out.html.read_text(encoding="utf-8")
    assert svg.startswith("<svg ") and svg.strip() in page and page.count("<svg") == 1
    assert "svg" in _check_page(page) and _check_page(svg).count("polyline") == 2
    md = out.markdown.read_text(encoding="utf-8")
    assert "![Precision-recall curve](pr_curve.svg)" in md and "[pr_curve.svg](pr_curve.svg)" in md
    assert out.to_dict()["pr_svg"] == str(out.pr_svg)


def test_pr_svg_protocols_and_extremes():
    """Curves that differ per protocol and reach the corners; points that share a pixel drawn once."""
    pts = [(1.0, (1.0, 0.0), (1.0, 0.25)), (0.8, (0.5, 0.5), (0.9, 0.5)), (0.7, (0.5, 0.5), (0.90004, 0.5)),
           (0.2, (0.0, 1.0), (0.3, 1.0))]  # threshold, IoU (P, R), DetEval (P, R)
    curve = PRCurve(points=tuple(PRPoint(t, k, ip, ir, dp, dr) for k, (t, (ip, ir), (dp, dr)) in enumerate(pts)))
    svg = _pr_svg(curve, title="x" * 200, operating={"iou": (0.0, 1.0), "deteval": (1.0, 0.0)},
                  threshold_text="score >= 0.2")
    parts = _svg_parts(svg)
    assert _close(parts["curves"]["iou"], [(0.0, 1.0), (0.5, 0.5), (1.0, 0.0)])  # 0.8 and 0.7 coincide
    assert _close(parts["curves"]["deteval"], [(0.25, 1.0), (0.5, 0.9), (1.0, 0.3)])
    assert _close([parts["operating"]["iou"]], [(1.0, 0.0)])
    assert _close([parts["operating"]["deteval"]], [(0.0, 1.0)])
    texts = [t.text for t in parts["root"].iter(SVG + "text")]
    assert "x" * 69 + "\u2026" in texts and "(score >= 0.2)" in texts  # long titles are cut on the picture
    assert parts["root"].find(SVG + "title").text == "Precision-recall curve: " + "x" * 200


def _frame(svg):
    """Everything an SVG draws but its data (curves, dots, operating points, the 'no curve' note)."""
    out = []

    def walk(el):
        if el.get("data-protocol") or (el.text or "").startswith("no scored"):
            return
        out.append((el.tag, sorted(el.items()), el.text))
        for child in el:
            walk(child)

    walk(ElementTree.fromstring(svg))
    return out


def test_report_svg_empty_and_single_point(tmp_path, case):
    samples, dets = case
    full = write_report(evaluate(samples, dets), tmp_path / "full", samples=samples, detections=dets, title="t")
    # no detections at all: an empty curve, the same frame, no polyline; P = 1 (nothing detected), R = 0
    none = [ImageDetections(image=d.image, boxes=np.zeros((0, 4))) for d in dets]
    out = write_report(evaluate(samples, none), tmp_path / "empty", samples=samples, detections=none, title="t")
    assert out.pr_csv.read_text().strip().count("\n") == 0  # the header only
    svg = out.pr_svg.read_text(encoding="utf-8")
    parts = _svg_parts(svg)
    assert parts["curves"] == {} and parts["points"] == {}
    assert all(_close([v], [(0.0, 1.0)]) for v in parts["operating"].values()) and len(parts["operating"]) == 2
    assert "no scored detections: no curve" in svg
    assert svg.strip() in out.html.read_text(encoding="utf-8")
    _check_page(out.html.read_text(encoding="utf-8"))
    assert _frame(svg) == _frame(full.pr_svg.read_text(encoding="utf-8"))  # the same look
    # every score 1.0: one threshold, one point per protocol, drawn as a dot as well
    ones = [ImageDetections(image=d.image, boxes=d.boxes, ms=d.ms) for d in dets]
    out = write_report(evaluate(samples, ones), tmp_path / "one", samples=samples, detections=ones, title="t")
    parts = _svg_parts(out.pr_svg.read_text(encoding="utf-8"))
    assert set(parts["curves"]) == set(parts["points"]) == {"iou", "deteval"}
    for proto in ("iou", "deteval"):
        assert _close(parts["curves"][proto], [(0.75, 0.6)]) and _close([parts["points"][proto]], [(0.75, 0.6)])
    assert _frame(out.pr_svg.read_text(encoding="utf-8")) == _frame(full.pr_svg.read_text(encoding="utf-8"))


def test_gallery_downscales_big_images(tmp_path, case):
    samples, dets = case
    # make c the image with the most false alarms: add three to it (b has two)
    c = dets[2]
    extra = [[1000, 10, 50, 50], [2000, 10, 50, 50], [2500, 10, 50, 50]]
    dets[2] = ImageDetections(image=c.image, boxes=np.r_[c.boxes, extra], ms=c.ms)
    res = evaluate(samples, dets)
    out = write_report(res, tmp_path, samples=samples, detections=dets, title="t", gallery_count=1, max_side=600)
    (fa,) = [p for p in out.gallery if p.name.startswith("false_alarms")]
    assert fa.name == "false_alarms_01_c.jpg"
    h, w = cv2.imread(str(fa)).shape[:2]
    assert w == 600 and 40 < h <= 40 + 40  # 200 x 3000 scaled by 0.2, plus the caption strip


def test_summary_row_keys(case):
    samples, dets = case
    row = summary_row(evaluate(samples, dets))
    assert list(row) == [k for k, _, _ in ROW_FIELDS]
    assert all(v is None or type(v) in (int, float) for v in row.values())


def test_report_errors(tmp_path, case):
    samples, dets = case
    res = evaluate(samples, dets)
    kw = dict(samples=samples, detections=dets, title="t")
    with pytest.raises(ValueError, match=r"extra_rows\['peer'\] has unknown keys \['speed'\]; accepted keys"):
        write_report(res, tmp_path, extra_rows={"peer": {"speed": 3.0}}, **kw)
    with pytest.raises(ValueError, match=r"extra_rows\['peer'\]\['iou_f'\] must be a finite number or None"):
        write_report(res, tmp_path, extra_rows={"peer": {"iou_f": "high"}}, **kw)
    with pytest.raises(TypeError, match="result must be an EvaluationResult, got dict"):
        write_report(res.to_dict(), tmp_path, **kw)
    with pytest.raises(ValueError, match="gallery_count must be an integer >= 0, got -1"):
        write_report(res, tmp_path, gallery_count=-1, **kw)
    with pytest.raises(ValueError, match=r"samples do not match the result: no sample for \['a.png'\]"):
        write_report(res, tmp_path, samples=samples[1:], detections=dets, title="t")
