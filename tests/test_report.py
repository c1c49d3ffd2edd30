"""Reports on synthetic images: files, numbers, colours of the gallery drawings."""

from __future__ import annotations

import importlib.util
import sys

import cv2
import numpy as np
import pytest

from textloc.datasets import Sample
from textloc.evaluate import ImageDetections, evaluate
from textloc.report import BLUE, GREEN, RED, ROW_FIELDS, summary_row, write_report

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
    assert "pr_curve.png skipped: matplotlib is not installed" in out.markdown.read_text(encoding="utf-8")
    assert any("matplotlib" in n for n in out.notes)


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
