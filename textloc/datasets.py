"""Ground-truth readers for MSRA-TD500, AU-MSTR and ICDAR 2013.

A dataset folder ``DIR`` holds ``DIR/images`` beside ``DIR/gt`` with one
ground-truth file per image.  The format is recognised from the file names:

=============  ======================  ==================  ==========================================
format         ground truth            image               one line per box
=============  ======================  ==================  ==========================================
``msra-td500`` ``IMG_0059.gt``         ``IMG_0059.JPG``    ``index difficult x y w h theta``
``au-mstr``    ``GT000.txt``           ``img_000.jpg``     ``x1, y1, x2, y2, x3, y3, x4, y4``
``icdar2013``  ``gt_img_1.txt``        ``img_1.png``       ``x1, y1, x2, y2, "word"``
=============  ======================  ==================  ==========================================

Geometry conventions (all coordinates are continuous pixel coordinates, the
centre of pixel ``(i, j)`` is at ``(i + 0.5, j + 0.5)``):

* ``boxes`` are axis-aligned ``(x, y, w, h)``: the bounding box of the shape.
* ``quads`` are the four corners ``(4, 2)`` of the oriented shape, clockwise
  on screen (y points down) starting at the top-left corner before rotation.
* MSRA-TD500: ``(x, y, w, h)`` is rotated by ``theta`` radians about its
  centre with ``x' = cx + dx cos(theta) - dy sin(theta)``,
  ``y' = cy + dx sin(theta) + dy cos(theta)``: positive ``theta`` turns the
  box clockwise on screen (checked visually on the real images; it is also
  OpenCV's ``cv2.boxPoints`` convention with ``angle = degrees(theta)``).
  ``difficult = 1`` marks a don't-care line.
* AU-MSTR: the corners as given; the box is their bounding box (no ``+1``:
  the corners are polygon vertices, not pixel indices).
* ICDAR 2013: ``x1, y1, x2, y2`` are inclusive pixel indices, so
  ``w = x2 - x1 + 1`` and ``h = y2 - y1 + 1`` (the official DetEval script
  uses the same ``+1`` areas); the quad is that rectangle's corners.  A word
  ``###`` is don't care.  Text may be quoted with ``\\"`` escapes; a UTF-8
  byte-order mark is skipped.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "FORMATS",
    "IMAGE_EXTENSIONS",
    "Sample",
    "detect_format",
    "load_ground_truth",
    "msra_quad",
    "natural_key",
    "read_dataset",
    "read_gt",
]

FORMATS = ("msra-td500", "au-mstr", "icdar2013")
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".gif", ".bmp", ".tif", ".tiff", ".webp")

# ground-truth file name -> image stem, per format
_GT_NAME = {
    "msra-td500": re.compile(r"^(?P<stem>.+)\.gt$", re.IGNORECASE),
    "au-mstr": re.compile(r"^GT(?P<num>\d+)\.txt$"),
    "icdar2013": re.compile(r"^gt_(?P<stem>.+)\.txt$"),
}


def _image_stem(fmt: str, gt_name: str) -> str | None:
    m = _GT_NAME[fmt].match(gt_name)
    if m is None:
        return None
    return f"img_{m['num']}" if fmt == "au-mstr" else m["stem"]


def _gt_name(fmt: str, image_stem: str) -> str | None:
    if fmt == "msra-td500":
        return f"{image_stem}.gt"
    if fmt == "au-mstr":
        m = re.match(r"^img_(\d+)$", image_stem)
        return f"GT{m[1]}.txt" if m else None
    return f"gt_{image_stem}.txt"


def _check_format(format) -> str:
    if format not in FORMATS:
        raise ValueError(f"unsupported format, got {format!r}; expected one of {FORMATS}")
    return format


def natural_key(name: str):
    """Sort key of a file name with its digit runs compared as numbers (``img_2`` before ``img_10``).

    >>> sorted(["img_10.jpg", "IMG_2.jpg", "img_1.jpg"], key=natural_key)
    ['img_1.jpg', 'IMG_2.jpg', 'img_10.jpg']
    """
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64 if a.dtype != np.bool_ else np.bool_, order="C", copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, kw_only=True)
class Sample:
    """Ground truth of one image.

    Parameters
    ----------
    image : Path or None
        The image file (None when the ground truth was read on its own).
    boxes : (n, 4) array
        Axis-aligned ``x, y, w, h`` (float64), the bounding box of each shape.
    quads : (n, 4, 2) array, optional
        Corner polygons; default: the corners of ``boxes``.
    dont_care : (n,) bool array, optional
        True for boxes the protocols ignore; default all False.
    texts : tuple of str, optional
        Transcriptions (ICDAR 2013 only), else None.
    format : str, optional
        One of :data:`FORMATS` when read from a file.
    gt_path : Path, optional
        The ground-truth file it was read from.

    Examples
    --------
    >>> s = Sample(image=None, boxes=[[10, 20, 30, 5]])
    >>> s.quads[0].tolist()
    [[10.0, 20.0], [40.0, 20.0], [40.0, 25.0], [10.0, 25.0]]
    >>> s.to_dict()["dont_care"]
    [False]
    """

    image: Path | None
    boxes: np.ndarray
    quads: np.ndarray | None = None
    dont_care: np.ndarray | None = None
    texts: tuple[str, ...] | None = None
    format: str | None = None
    gt_path: Path | None = None

    def __post_init__(self):
        boxes = np.asarray(self.boxes, dtype=np.float64)
        if boxes.size == 0:
            boxes = boxes.reshape(0, 4)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise ValueError(f"boxes must have shape (n, 4) as x, y, w, h, got shape {boxes.shape}")
        if not np.all(np.isfinite(boxes)) or np.any(boxes[:, 2:] < 0):
            raise ValueError("boxes must be finite with w >= 0 and h >= 0")
        n = len(boxes)
        if self.quads is None:
            x, y, w, h = boxes.T
            quads = np.stack([np.stack([x, y], -1), np.stack([x + w, y], -1),
                              np.stack([x + w, y + h], -1), np.stack([x, y + h], -1)], axis=1)
        else:
            quads = np.asarray(self.quads, dtype=np.float64)
            if quads.size == 0:
                quads = quads.reshape(0, 4, 2)
        if quads.shape != (n, 4, 2):
            raise ValueError(f"quads must have shape ({n}, 4, 2) to match boxes, got shape {quads.shape}")
        dc = np.zeros(n, bool) if self.dont_care is None else np.asarray(self.dont_care)
        if dc.shape != (n,) or (dc.size and dc.dtype != np.bool_ and not np.isin(dc, (0, 1)).all()):
            raise ValueError(f"dont_care must be {n} booleans, got {self.dont_care!r}")
        texts = self.texts
        if texts is not None:
            texts = tuple(str(t) for t in texts)
            if len(texts) != n:
                raise ValueError(f"texts must have {n} entries to match boxes, got {len(texts)}")
        set_ = object.__setattr__
        set_(self, "boxes", _readonly(boxes))
        set_(self, "quads", _readonly(quads))
        set_(self, "dont_care", _readonly(dc.astype(bool)))
        set_(self, "texts", texts)
        if self.image is not None:
            set_(self, "image", Path(self.image))
        if self.gt_path is not None:
            set_(self, "gt_path", Path(self.gt_path))

    @property
    def name(self) -> str:
        """The image's file name (what detections are matched by)."""
        return self.image.name if self.image is not None else ""

    @property
    def n_care(self) -> int:
        """Number of boxes that count (not don't care)."""
        return int(np.count_nonzero(~self.dont_care))

    def __len__(self) -> int:
        return len(self.boxes)

    def __repr__(self) -> str:
        return (f"Sample(image={str(self.image)!r}, boxes={len(self)}, "
                f"dont_care={len(self) - self.n_care}, format={self.format!r})")

    def to_dict(self) -> dict:
        """JSON-ready dict of built-in types."""
        return {
            "image": None if self.image is None else str(self.image),
            "gt_path": None if self.gt_path is None else str(self.gt_path),
            "format": self.format,
            "boxes": self.boxes.tolist(),
            "quads": self.quads.tolist(),
            "dont_care": [bool(v) for v in self.dont_care],
            "texts": None if self.texts is None else list(self.texts),
        }


def msra_quad(x: float, y: float, w: float, h: float, theta: float) -> np.ndarray:
    """Corners (4, 2) of the MSRA-TD500 box ``(x, y, w, h)`` rotated by ``theta``.

    The rotation is about the box centre; positive ``theta`` (radians) turns
    it clockwise on screen.  Corners are listed clockwise from the corner
    that was the top-left one before the rotation.

    Examples
    --------
    >>> msra_quad(0, 0, 4, 2, 0.0).tolist()
    [[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]]
    >>> np.round(msra_quad(0, 0, 4, 2, np.pi / 2), 6).tolist()  # upright
    [[3.0, -1.0], [3.0, 3.0], [1.0, 3.0], [1.0, -1.0]]
    """
    cx, cy = x + w / 2.0, y + h / 2.0
    d = np.array([[-w, -h], [w, -h], [w, h], [-w, h]], dtype=np.float64) / 2.0
    c, s = math.cos(theta), math.sin(theta)
    return np.stack([cx + d[:, 0] * c - d[:, 1] * s, cy + d[:, 0] * s + d[:, 1] * c], axis=-1)


def _lines(path: Path):
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: ground truth must be UTF-8 text, got undecodable bytes ({exc})") from None
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            yield lineno, line.strip()


def _numbers(path, lineno, fields, expected):
    try:
        vals = [float(f) for f in fields]
    except ValueError:
        vals = None
    if vals is None or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{path}, line {lineno}: expected {expected}, got {' '.join(fields)!r}")
    return vals


def _parse_msra(path):
    rows, quads, dc = [], [], []
    expected = "7 numbers 'index difficult x y w h theta'"
    for lineno, line in _lines(path):
        fields = line.split()
        if len(fields) != 7:
            raise ValueError(f"{path}, line {lineno}: expected {expected}, got {line!r}")
        _, difficult, x, y, w, h, theta = _numbers(path, lineno, fields, expected)
        if difficult not in (0.0, 1.0):
            raise ValueError(f"{path}, line {lineno}: difficult must be 0 or 1, got {fields[1]!r}")
        if w < 0 or h < 0:
            raise ValueError(f"{path}, line {lineno}: w and h must be >= 0, got w={fields[4]}, h={fields[5]}")
        q = msra_quad(x, y, w, h, theta)
        quads.append(q)
        lo, hi = q.min(axis=0), q.max(axis=0)
        rows.append([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
        dc.append(difficult == 1.0)
    return rows, quads, dc, None


def _parse_au(path):
    rows, quads = [], []
    expected = "8 comma-separated numbers 'x1, y1, x2, y2, x3, y3, x4, y4'"
    for lineno, line in _lines(path):
        fields = [f.strip() for f in line.split(",")]
        if fields and fields[-1] == "":  # tolerate one trailing comma
            fields = fields[:-1]
        if len(fields) != 8:
            raise ValueError(f"{path}, line {lineno}: expected {expected}, got {line!r}")
        q = np.array(_numbers(path, lineno, fields, expected)).reshape(4, 2)
        quads.append(q)
        lo, hi = q.min(axis=0), q.max(axis=0)
        rows.append([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
    return rows, quads, [False] * len(rows), None


_ICDAR_LINE = re.compile(r"^([^,]*),([^,]*),([^,]*),([^,]*)(?:,(.*))?$")


def _parse_icdar(path):
    rows, quads, dc, texts = [], [], [], []
    expected = "'x1, y1, x2, y2, \"word\"' with 4 numbers"
    for lineno, line in _lines(path):
        m = _ICDAR_LINE.match(line)
        if m is None:
            raise ValueError(f"{path}, line {lineno}: expected {expected}, got {line!r}")
        x1, y1, x2, y2 = _numbers(path, lineno, [g.strip() for g in m.groups()[:4]], expected)
        if x2 < x1 or y2 < y1:
            raise ValueError(f"{path}, line {lineno}: expected x2 >= x1 and y2 >= y1 "
                             f"(inclusive left, top, right, bottom), got {line!r}")
        word = (m[5] or "").strip()
        if len(word) >= 2 and word[0] == word[-1] == '"':
            word = re.sub(r'\\(["\\])', r"\1", word[1:-1])
        w, h = x2 - x1 + 1, y2 - y1 + 1
        rows.append([x1, y1, w, h])
        quads.append(np.array([[x1, y1], [x1 + w, y1], [x1 + w, y1 + h], [x1, y1 + h]], float))
        dc.append(word == "###")
        texts.append(word)
    return rows, quads, dc, tuple(texts)


_PARSERS = {"msra-td500": _parse_msra, "au-mstr": _parse_au, "icdar2013": _parse_icdar}


def detect_format(name: str | Path) -> str:
    """Recognise the format from a ground-truth file name.

    Examples
    --------
    >>> detect_format("IMG_0059.gt"), detect_format("GT000.txt"), detect_format("gt_img_1.txt")
    ('msra-td500', 'au-mstr', 'icdar2013')
    """
    base = Path(name).name
    for fmt in FORMATS:
        if _GT_NAME[fmt].match(base):
            return fmt
    raise ValueError(f"cannot recognise the ground-truth format of {str(name)!r}; expected a name like "
                     "'IMG_0059.gt' (msra-td500), 'GT000.txt' (au-mstr) or 'gt_img_1.txt' (icdar2013)")


def read_gt(path: str | Path, *, format: str | None = None, image: str | Path | None = None) -> Sample:
    """Read one ground-truth file.

    Parameters
    ----------
    path : str or Path
        The ground-truth file.
    format : {'msra-td500', 'au-mstr', 'icdar2013'}, optional
        Default: recognised from the file name (:func:`detect_format`).
    image : str or Path, optional
        Stored as ``Sample.image``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "gt_img_1.txt"
    >>> _ = p.write_bytes(b'178, 11, 209, 25, "flying"\\r\\n10, 10, 19, 14, "###"\\r\\n')
    >>> s = read_gt(p)
    >>> s.boxes.tolist(), s.dont_care.tolist(), s.texts
    ([[178.0, 11.0, 32.0, 15.0], [10.0, 10.0, 10.0, 5.0]], [False, True], ('flying', '###'))
    """
    path = Path(path)
    fmt = detect_format(path) if format is None else _check_format(format)
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth file not found: {str(path)!r}")
    rows, quads, dc, texts = _PARSERS[fmt](path)
    return Sample(image=image, boxes=np.array(rows, float).reshape(-1, 4),
                  quads=np.array(quads, float).reshape(-1, 4, 2), dont_care=np.array(dc, bool),
                  texts=texts, format=fmt, gt_path=path)


def load_ground_truth(image: str | Path, *, gt_dir: str | Path | None = None,
                      format: str | None = None) -> Sample:
    """Ground truth of one image, found by the datasets' naming rules.

    Parameters
    ----------
    image : str or Path
        An image file, normally ``DIR/images/<name>``.
    gt_dir : str or Path, optional
        Folder with the ground-truth files; default ``DIR/gt`` beside the
        image's folder.
    format : str, optional
        Default: whichever of the formats' file names exists.
    """
    image = Path(image)
    gt_dir = image.parent.parent / "gt" if gt_dir is None else Path(gt_dir)
    fmts = FORMATS if format is None else (_check_format(format),)
    tried = []
    for fmt in fmts:
        name = _gt_name(fmt, image.stem)
        if name is None:
            continue
        candidate = gt_dir / name
        tried.append(str(candidate))
        if candidate.is_file():
            return read_gt(candidate, format=fmt, image=image)
    raise FileNotFoundError(f"no ground truth for image {str(image)!r}; tried {tried}")


def _layout_hint(root: Path) -> str:
    subs = sorted(p.name for p in root.iterdir() if (p / "images").is_dir() and (p / "gt").is_dir()) \
        if root.is_dir() else []
    return f" (its subfolders {subs} have that layout)" if subs else ""


def read_dataset(directory: str | Path, *, format: str | None = None) -> list[Sample]:
    """Read every image's ground truth in ``directory``.

    Parameters
    ----------
    directory : str or Path
        A folder holding ``images/`` beside ``gt/``.
    format : str, optional
        Default: recognised from the ground-truth file names (all files must
        agree).

    Returns
    -------
    list of Sample
        One per image, in natural order of the image names (img_2 before
        img_10).  Every image must have a ground-truth file and vice versa.
    """
    root = Path(directory)
    img_dir, gt_dir = root / "images", root / "gt"
    for d in (img_dir, gt_dir):
        if not d.is_dir():
            raise FileNotFoundError(f"directory must contain images/ beside gt/, but {str(d)!r} "
                                    f"is missing{_layout_hint(root)}")
    gt_files = sorted(p for p in gt_dir.iterdir() if p.is_file() and not p.name.startswith("."))
    if format is None:
        found = {}
        for p in gt_files:
            for fmt in FORMATS:
                if _GT_NAME[fmt].match(p.name):
                    found.setdefault(fmt, []).append(p.name)
                    break
        if len(found) != 1:
            detail = {k: v[:2] for k, v in found.items()} if found else [p.name for p in gt_files[:3]]
            raise ValueError(f"cannot recognise one ground-truth format in {str(gt_dir)!r}, got {detail}; "
                             f"expected names of exactly one of {FORMATS}")
        (format,) = found
    fmt = _check_format(format)
    images = {}
    for p in img_dir.iterdir():
        if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS:
            if p.stem in images:
                raise ValueError(f"two images share the stem {p.stem!r} in {str(img_dir)!r}: "
                                 f"{images[p.stem].name!r} and {p.name!r}")
            images[p.stem] = p
    samples, used = [], set()
    for p in gt_files:
        stem = _image_stem(fmt, p.name)
        if stem is None:
            raise ValueError(f"ground-truth file {str(p)!r} does not follow the {fmt} naming rule")
        if stem not in images:
            raise FileNotFoundError(f"no image {stem}.* in {str(img_dir)!r} for ground truth {str(p)!r}")
        used.add(stem)
        samples.append(read_gt(p, format=fmt, image=images[stem]))
    orphans = sorted(set(images) - used, key=natural_key)
    if orphans:
        raise FileNotFoundError(f"{len(orphans)} image(s) in {str(img_dir)!r} have no ground truth in "
                                f"{str(gt_dir)!r}, e.g. {[images[s].name for s in orphans[:3]]}")
    samples.sort(key=lambda s: natural_key(s.image.name))
    return samples
