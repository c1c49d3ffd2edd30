"""Ground-truth readers: small hand-written files, then the real folders (skipped when absent)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from textloc.datasets import (FORMATS, Sample, detect_format, load_ground_truth, msra_quad,
                              read_dataset, read_gt)


def _write(path, data: bytes):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _image(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not decoded by the readers")
    return path


# ----------------------------------------------------------------------------- MSRA-TD500
def test_msra_unrotated_and_difficult(tmp_path):
    p = _write(tmp_path / "IMG_0001.gt", b"0 0 300 675 1232 112 0\r\n1 1 10 20 30 40 0\r\n")
    s = read_gt(p)
    assert s.format == "msra-td500" and s.texts is None
    np.testing.assert_array_equal(s.boxes, [[300, 675, 1232, 112], [10, 20, 30, 40]])
    np.testing.assert_array_equal(s.quads[1], [[10, 20], [40, 20], [40, 60], [10, 60]])
    assert s.dont_care.tolist() == [False, True]
    assert s.n_care == 1 and len(s) == 2


def test_msra_rotation_by_hand(tmp_path):
    # box x=0 y=0 w=4 h=2 (centre (2, 1)) turned by +90 deg: on screen (y down)
    # clockwise, so the old top-left corner (0, 0) = centre + (-2, -1) goes to
    # centre + (1, -2) = (3, -1); the box becomes 2 wide, 4 tall: x 1..3, y -1..3
    p = _write(tmp_path / "a.gt", f"0 0 0 0 4 2 {math.pi / 2!r}\r\n".encode())
    s = read_gt(p)
    np.testing.assert_allclose(s.quads[0], [[3, -1], [3, 3], [1, 3], [1, -1]], atol=1e-12)
    np.testing.assert_allclose(s.boxes[0], [1, -1, 2, 4], atol=1e-12)
    # small theta as in the README example: the right end goes down
    q = msra_quad(300, 675, 1232, 112, 0.053651)
    assert q[1, 1] > q[0, 1] and q[2, 1] > q[3, 1]
    # same convention as OpenCV's RotatedRect (angle in degrees, clockwise on screen)
    import cv2
    pts = cv2.boxPoints(((916.0, 731.0), (1232.0, 112.0), math.degrees(0.053651)))
    assert {tuple(np.round(p, 2)) for p in pts} == {tuple(np.round(p, 2)) for p in q.astype(np.float32)}


def test_msra_empty_file(tmp_path):
    s = read_gt(_write(tmp_path / "IMG_9.gt", b""))
    assert s.boxes.shape == (0, 4) and s.quads.shape == (0, 4, 2) and s.dont_care.shape == (0,)


@pytest.mark.parametrize("line, message", [
    (b"0 0 1 2 3 4", "line 2: expected 7 numbers 'index difficult x y w h theta'"),
    (b"0 0 1 2 3 4 x", "line 2: expected 7 numbers"),
    (b"0 2 1 2 3 4 0", "line 2: difficult must be 0 or 1, got '2'"),
    (b"0 0 1 2 -3 4 0", "line 2: w and h must be >= 0"),
    (b"0 0 1 2 3 4 nan", "line 2: expected 7 numbers"),
])
def test_msra_malformed(tmp_path, line, message):
    p = _write(tmp_path / "IMG_1.gt", b"0 0 1 2 3 4 0\r\n" + line + b"\r\n")
    with pytest.raises(ValueError, match="IMG_1.gt, " + message.replace("(", r"\(")):
        read_gt(p)


# ----------------------------------------------------------------------------- AU-MSTR
def test_au_mstr_corners(tmp_path):
    p = _write(tmp_path / "GT000.txt", b"201, 165, 346, 166, 346, 194, 205, 194\n1,2,5,2,5,9,1,9,\n")
    s = read_gt(p)
    assert s.format == "au-mstr" and not s.dont_care.any()
    np.testing.assert_array_equal(s.quads[0], [[201, 165], [346, 166], [346, 194], [205, 194]])
    # bounding box of the corners: x 201..346, y 165..194
    np.testing.assert_array_equal(s.boxes, [[201, 165, 145, 29], [1, 2, 4, 7]])


@pytest.mark.parametrize("line", [b"1, 2, 3, 4, 5, 6, 7", b"1, 2, 3, 4, 5, 6, 7, a", b"1 2 3 4 5 6 7 8 9"])
def test_au_mstr_malformed(tmp_path, line):
    p = _write(tmp_path / "GT003.txt", line + b"\n")
    with pytest.raises(ValueError, match=r"GT003.txt, line 1: expected 8 comma-separated numbers"):
        read_gt(p)


# ----------------------------------------------------------------------------- ICDAR 2013
def test_icdar_inclusive_bom_quotes_dont_care(tmp_path):
    data = ('\ufeff178, 11, 209, 25, "flying"\r\n'
            '0, 1, 177, 32, "\\"HIGHER"\r\n'
            '5, 5, 5, 5, "a, b"\r\n'
            '\r\n'
            '10, 10, 19, 14, "###"\r\n').encode("utf-8")
    s = read_gt(_write(tmp_path / "gt_img_7.txt", data))
    assert s.format == "icdar2013"
    # inclusive: 178..209 is 32 pixels wide, 11..25 is 15 tall; a single pixel is 1 x 1
    np.testing.assert_array_equal(s.boxes, [[178, 11, 32, 15], [0, 1, 178, 32], [5, 5, 1, 1], [10, 10, 10, 5]])
    np.testing.assert_array_equal(s.quads[2], [[5, 5], [6, 5], [6, 6], [5, 6]])
    assert s.texts == ("flying", '"HIGHER', "a, b", "###")
    assert s.dont_care.tolist() == [False, False, False, True]


@pytest.mark.parametrize("line, message", [
    (b'1, 2, 3, "x"', "expected 'x1, y1, x2, y2"),
    (b'a, 2, 3, 4, "x"', "expected 'x1, y1, x2, y2"),
    (b'5, 2, 3, 4, "x"', "expected x2 >= x1 and y2 >= y1"),
])
def test_icdar_malformed(tmp_path, line, message):
    p = _write(tmp_path / "gt_img_2.txt", b'1, 1, 2, 2, "ok"\r\n' + line + b"\r\n")
    with pytest.raises(ValueError, match=f"gt_img_2.txt, line 2: {message}"):
        read_gt(p)


def test_not_utf8(tmp_path):
    with pytest.raises(ValueError, match="gt_img_3.txt: ground truth must be UTF-8"):
        read_gt(_write(tmp_path / "gt_img_3.txt", b'1, 1, 2, 2, "\xff"\r\n'))


# ----------------------------------------------------------------------------- formats, folders
def test_detect_format_and_errors(tmp_path):
    assert detect_format("x/IMG_0059.gt") == "msra-td500"
    with pytest.raises(ValueError, match=r"cannot recognise the ground-truth format of 'notes.txt'"):
        detect_format("notes.txt")
    with pytest.raises(ValueError, match=r"unsupported format, got 'voc'; expected one of"):
        read_gt(tmp_path / "a.gt", format="voc")
    with pytest.raises(FileNotFoundError, match="ground-truth file not found"):
        read_gt(tmp_path / "missing.gt")
    assert FORMATS == ("msra-td500", "au-mstr", "icdar2013")


def _icdar_dir(root):
    _image(root / "images" / "img_10.png")
    _image(root / "images" / "img_2.jpg")
    _write(root / "gt" / "gt_img_10.txt", b'1, 1, 4, 4, "x"\r\n')
    _write(root / "gt" / "gt_img_2.txt", b'1, 1, 2, 2, "y"\r\n3, 3, 4, 4, "###"\r\n')
    return root


def test_read_dataset_icdar_natural_order(tmp_path):
    samples = read_dataset(_icdar_dir(tmp_path / "d"))
    assert [s.name for s in samples] == ["img_2.jpg", "img_10.png"]
    assert [len(s) for s in samples] == [2, 1]
    assert samples[0].gt_path.name == "gt_img_2.txt"
    json.dumps([s.to_dict() for s in samples])  # JSON-ready


def test_read_dataset_msra_and_au(tmp_path):
    _image(tmp_path / "m" / "images" / "IMG_0001.JPG")
    _write(tmp_path / "m" / "gt" / "IMG_0001.gt", b"0 1 1 1 5 5 0\r\n")
    _image(tmp_path / "a" / "images" / "img_000.jpg")
    _write(tmp_path / "a" / "gt" / "GT000.txt", b"1, 1, 5, 1, 5, 5, 1, 5\n")
    (m,) = read_dataset(tmp_path / "m")
    (a,) = read_dataset(tmp_path / "a")
    assert m.format == "msra-td500" and m.dont_care.tolist() == [True]
    assert a.format == "au-mstr" and a.image.name == "img_000.jpg"


def test_load_ground_truth(tmp_path):
    root = _icdar_dir(tmp_path / "d")
    s = load_ground_truth(root / "images" / "img_10.png")
    assert s.boxes.tolist() == [[1.0, 1.0, 4.0, 4.0]] and s.image.name == "img_10.png"
    with pytest.raises(FileNotFoundError, match="no ground truth for image .*img_99.png.*tried"):
        load_ground_truth(root / "images" / "img_99.png")


def test_read_dataset_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="must contain images/ beside gt/"):
        read_dataset(tmp_path)
    parent = tmp_path / "p"
    _icdar_dir(parent / "train")
    with pytest.raises(FileNotFoundError, match=r"subfolders \['train'\] have that layout"):
        read_dataset(parent)
    root = _icdar_dir(tmp_path / "orphan")
    _image(root / "images" / "img_3.png")
    with pytest.raises(FileNotFoundError, match=r"1 image\(s\) .* have no ground truth.*img_3.png"):
        read_dataset(root)
    root = _icdar_dir(tmp_path / "nogt")
    _write(root / "gt" / "gt_img_4.txt", b"")
    with pytest.raises(FileNotFoundError, match=r"no image img_4\.\* in"):
        read_dataset(root)
    root = _icdar_dir(tmp_path / "mixed")
    _write(root / "gt" / "IMG_1.gt", b"")
    with pytest.raises(ValueError, match="cannot recognise one ground-truth format"):
        read_dataset(root)
    root = _icdar_dir(tmp_path / "twins")
    _image(root / "images" / "img_2.png")
    with pytest.raises(ValueError, match="two images share the stem 'img_2'"):
        read_dataset(root)


def test_sample_validation():
    with pytest.raises(ValueError, match=r"boxes must have shape \(n, 4\)"):
        Sample(image=None, boxes=[[1, 2, 3]])
    with pytest.raises(ValueError, match=r"quads must have shape \(1, 4, 2\)"):
        Sample(image=None, boxes=[[1, 2, 3, 4]], quads=np.zeros((1, 3, 2)))
    with pytest.raises(ValueError, match="dont_care must be 1 booleans"):
        Sample(image=None, boxes=[[1, 2, 3, 4]], dont_care=[True, False])
    s = Sample(image="x/a.png", boxes=[[1, 2, 3, 4]])
    with pytest.raises(ValueError, match="read-only"):
        s.boxes[0, 0] = 5


# ----------------------------------------------------------------------------- real data
# counts from ../shared/data/README.md
REAL = [("msra-td500/train", "msra-td500", 300, 1068), ("msra-td500/test", "msra-td500", 200, 651),
        ("au-mstr-latin/train", "au-mstr", 121, 881), ("icdar2013-born-digital", "icdar2013", 410, 4227)]


@pytest.mark.data
@pytest.mark.parametrize("folder, fmt, n_images, n_boxes", REAL)
def test_real_data_counts(data_dir, folder, fmt, n_images, n_boxes):
    samples = read_dataset(data_dir / folder)
    assert len(samples) == n_images
    assert sum(len(s) for s in samples) == n_boxes
    assert {s.format for s in samples} == {fmt}
    assert all(s.image.is_file() for s in samples)
    boxes = np.concatenate([s.boxes for s in samples])
    quads = np.concatenate([s.quads for s in samples])
    # boxes are the quads' bounding boxes; corners are clockwise on screen (positive shoelace area in y-down)
    np.testing.assert_allclose(boxes[:, :2], quads.min(axis=1))
    np.testing.assert_allclose(boxes[:, :2] + boxes[:, 2:], quads.max(axis=1))
    x, y = quads[..., 0], quads[..., 1]
    area2 = (x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y).sum(axis=1)
    assert (area2 > 0).all()


@pytest.mark.data
def test_real_data_known_lines(data_dir):
    # README examples, worked out by hand
    s = load_ground_truth(data_dir / "icdar2013-born-digital" / "images" / "img_1.jpg")
    assert s.boxes[0].tolist() == [178, 11, 32, 15] and s.texts[0] == "flying"
    s = load_ground_truth(data_dir / "au-mstr-latin" / "train" / "images" / "img_000.jpg")
    assert s.quads.shape[1:] == (4, 2) and len(s) > 0
    s = load_ground_truth(data_dir / "msra-td500" / "test" / "images" / "IMG_0059.JPG")
    np.testing.assert_allclose(s.quads[0], msra_quad(300, 675, 1232, 112, 0.053651))
    # difficult lines exist in MSRA-TD500 (don't care), none in the other two
    n_dc = sum(len(t) - t.n_care for t in read_dataset(data_dir / "msra-td500" / "train"))
    assert 0 < n_dc < 1068
