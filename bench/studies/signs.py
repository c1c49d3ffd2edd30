"""A seeded synthetic set of door plates and corridor signs with known words, for reading studies.

Usage (from the repository root)::

    python -m bench.studies.signs --out DIR [--n 120] [--seed 0]

writes ``DIR/images/sign_000.png`` ... and ``DIR/labels.jsonl`` (one JSON object per image).
:func:`write_set` does the same from Python and :func:`load_set` reads the set back as
:class:`textloc.datasets.Sample` objects (word boxes with their transcriptions), so that
``bench/studies/reading.py`` can make it in a temporary folder.

**Held out.**  This set is a check of reading end to end, drawn independently of everything
textloc was trained or tuned on.  Do not use it to train, tune or select anything in textloc
(thresholds, rules, presets, the SVM): the moment a number in ``textloc/`` is chosen by its score
here, the set stops telling us how textloc reads signs it has not seen.

Each 640x480 image is a corridor wall (a base colour with fine and blotchy texture, panel seams,
a skirting board, sometimes a door frame, a switch or a pipe as non-text structure) under uneven
light (a gradient and a lamp's bright spot, multiplied in after the signs are drawn, so the signs
are lit too), with 1-3 plates or signs that do not overlap, each of 1-3 text lines:

* kinds: door plates (room number, room name, a person), exit signs, department boards, name
  plates, information signs (``"Meeting Room 2.14"``, ``"Dr. A. Novak"``, ``"EXIT"``,
  ``"Open 9:00-17:00"``, ...), upper, lower and mixed case, digits and punctuation;
* colour schemes: ``dark_on_light``, ``light_on_dark``, ``white_on_green``, ``white_on_blue``,
  ``engraved`` (darker letters on brushed metal or brass with a 1-px highlight: low contrast);
* DejaVu fonts (Sans, Sans Condensed, Serif, Sans Mono; regular and bold) at 15-44 px, drawn with
  PIL's ``ImageFont.truetype``; lines left-aligned or centred.

Then the whole image takes a mild random perspective warp (each corner moved by up to 3% of the
side, which also tilts the text by up to ~3 degrees), a Gaussian blur (sigma 0.4-1.2), Gaussian
noise (sigma 2-6) and a JPEG round trip (quality 55-90) for the softness of a camera; it is
stored as PNG.

Labels (``labels.jsonl``), all coordinates in the stored image's continuous pixel coordinates
(a pixel is a unit square)::

    {"image": "images/sign_000.png", "width": 640, "height": 480, "index": 0, "seed": 0,
     "plates": [{"kind": "door", "scheme": "dark_on_light", "lines": [0, 1]}],
     "lines": [{"text": "Meeting Room 2.14", "quad": [[x, y] x 4], "words": [0, 1, 2], "plate": 0}],
     "words": [{"text": "Meeting", "quad": [[x, y] x 4], "box": [x, y, w, h], "line": 0,
                "dont_care": false, "font": "DejaVuSans-Bold", "size": 24}]}

A word's quad is its ink box as PIL measures it (``ImageDraw.textbbox`` of the word at its place
in the line), its four corners clockwise from the top-left moved by the warp; ``box`` is the
quad's axis-aligned bounding box.  A line's quad is the same for the union of its words.  A word
is don't care when it has no letter or digit (none of the vocabulary's words is so) or when more
than 10% of its box lies outside the image after the warp (the margins make that rare).

Image ``i`` of seed ``s`` depends only on ``(s, i)`` (``numpy.random.default_rng([s, i])``): the
first 50 images of ``--n 120`` are the images of ``--n 50``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

__all__ = ["FONT_DIR", "FONTS", "SCHEMES", "KINDS", "make_image", "write_set", "load_set", "load_labels"]

FONT_DIR = Path("/usr/share/fonts/truetype/dejavu")
FONTS = ("DejaVuSans", "DejaVuSans-Bold", "DejaVuSansCondensed", "DejaVuSansCondensed-Bold", "DejaVuSerif",
         "DejaVuSerif-Bold", "DejaVuSansMono", "DejaVuSansMono-Bold")
SCHEMES = ("dark_on_light", "light_on_dark", "white_on_green", "white_on_blue", "engraved")
KINDS = ("door", "exit", "department", "name", "info")
W, H = 640, 480
MARGIN = 28  # plates stay this far from the border (the warp moves a corner by <= 3% of a side)

# -- vocabulary -------------------------------------------------------------------------------------

SURNAMES = ("Novak", "Ortiz", "Kowalski", "Haddad", "Nguyen", "Schmidt", "Rossi", "Tanaka", "Okafor", "Larsen",
            "Dubois", "Silva", "Ivanova", "Petrov", "Moreau", "Jensen", "Costa", "Keller", "Brennan", "Shiri",
            "Qazanfari", "Lindqvist", "Fischer", "Yilmaz", "Adeyemi", "Horvat", "Castro", "Weber")
FIRST = ("Anna", "Marco", "Lena", "Omar", "Julia", "Peter", "Sara", "Tomas", "Maria", "David", "Elif", "Ken")
TITLES = ("Dr.", "Prof.", "Mr.", "Ms.", "Dr.", "Prof. Dr.")
ROLES = ("Head of Department", "Secretary", "PhD Student", "Lab Manager", "Dean", "IT Support", "Postdoc",
         "Visiting Researcher", "Office Hours: Mon 10-12")
ROOM_NAMES = ("Meeting Room", "Seminar Room", "Lecture Hall", "Office", "Lab", "Room", "Copy Room",
              "Server Room", "Studio", "Workshop", "Reading Room", "Kitchen", "Library")
DEPARTMENTS = ("Computer Science", "Mechanical Engineering", "Physics", "Administration", "Human Resources",
               "Student Services", "Robotics Lab", "Finance Office", "Mathematics", "Electrical Engineering",
               "Chemistry", "International Office", "Facility Management", "Department of Biology")
INFO = (("Toilets",), ("Kitchen",), ("Staff only",), ("Please knock",), ("No entry",), ("Lift",), ("Stairs",),
        ("Reception",), ("Open 9:00-17:00",), ("Tel. 4021",), ("Quiet please",), ("Push",), ("Pull",),
        ("Fire door", "Keep shut"), ("Authorised", "personnel only"), ("Wet floor",), ("First Aid",),
        ("Printer & Scanner",), ("Lockers 1-40",), ("WC",), ("Level 3",), ("Rooms 2.01-2.20",))
EXITS = (("EXIT",), ("FIRE EXIT",), ("EXIT", "Stairs B"), ("Emergency Exit",), ("EXIT",), ("Way out",))


def _room_number(rng) -> str:
    f = int(rng.integers(0, 6))
    n = int(rng.integers(1, 40))
    forms = (f"{f}.{n:02d}", f"{'ABCDG'[int(rng.integers(5))]}-{f}{n:02d}", f"{f}{n:02d}",
             f"{'ABCDG'[int(rng.integers(5))]}{f}.{n:02d}", f"{f}.{n:02d}a")
    return forms[int(rng.integers(len(forms)))]


def _person(rng) -> str:
    s = SURNAMES[int(rng.integers(len(SURNAMES)))]
    r = rng.random()
    if r < 0.45:
        return f"{TITLES[int(rng.integers(len(TITLES)))]} {FIRST[int(rng.integers(len(FIRST)))][0]}. {s}"
    if r < 0.8:
        return f"{FIRST[int(rng.integers(len(FIRST)))]} {s}"
    return f"{s}, {FIRST[int(rng.integers(len(FIRST)))][0]}."


def _texts(kind: str, rng) -> "list[str]":
    """1-3 lines of a plate of ``kind``."""
    pick = lambda seq: seq[int(rng.integers(len(seq)))]  # noqa: E731
    if kind == "door":
        num = _room_number(rng)
        lines = [num]
        if rng.random() < 0.7:
            name = pick(ROOM_NAMES)
            lines = [f"{name} {num}"] if rng.random() < 0.5 else [num, name]
        if rng.random() < 0.5 and len(lines) < 3:
            lines.append(_person(rng))
    elif kind == "exit":
        lines = list(pick(EXITS))
    elif kind == "department":
        lines = [pick(DEPARTMENTS)]
        if rng.random() < 0.6:
            lines.append(pick((f"Level {int(rng.integers(0, 6))}", f"Rooms {_room_number(rng)}-{_room_number(rng)}",
                               f"Building {'ABCDEFK'[int(rng.integers(7))]}", "Main Office", "Floor 2")))
    elif kind == "name":
        lines = [_person(rng)]
        if rng.random() < 0.6:
            lines.append(pick(ROLES))
    else:
        lines = list(pick(INFO))
    if rng.random() < 0.25:  # signs are often set in capitals
        lines = [t.upper() for t in lines]
    return lines


def _scheme(kind: str, rng) -> str:
    p = {"exit": (0.1, 0.1, 0.7, 0.05, 0.05), "department": (0.3, 0.2, 0.05, 0.35, 0.1),
         "name": (0.35, 0.15, 0.0, 0.1, 0.4), "door": (0.4, 0.2, 0.0, 0.15, 0.25),
         "info": (0.35, 0.25, 0.1, 0.2, 0.1)}[kind]
    return SCHEMES[int(rng.choice(len(SCHEMES), p=p))]


def _colours(scheme: str, rng):
    """``(plate RGB, ink RGB, highlight RGB or None, border RGB or None)``."""
    j = lambda c, s=12: tuple(int(np.clip(v + rng.integers(-s, s + 1), 0, 255)) for v in c)  # noqa: E731
    if scheme == "dark_on_light":
        plate = j(((245, 245, 240), (235, 228, 205), (215, 218, 220), (250, 250, 250))[int(rng.integers(4))])
        ink = j(((20, 20, 20), (40, 40, 45), (20, 35, 90), (90, 20, 20))[int(rng.integers(4))], 10)
        return plate, ink, None, (j((90, 90, 90), 30) if rng.random() < 0.6 else None)
    if scheme == "light_on_dark":
        plate = j(((35, 35, 38), (60, 45, 35), (25, 30, 50), (70, 70, 72))[int(rng.integers(4))])
        ink = j(((240, 240, 240), (230, 220, 170), (250, 250, 250))[int(rng.integers(3))], 8)
        return plate, ink, None, (j((180, 180, 180), 30) if rng.random() < 0.3 else None)
    if scheme == "white_on_green":
        return j((0, 125, 65), 15), j((245, 250, 245), 6), None, None
    if scheme == "white_on_blue":
        return j((25, 65, 150), 15), j((245, 245, 250), 6), None, (j((230, 230, 230), 10) if rng.random() < 0.4 else None)
    # engraved: letters cut into brushed metal or brass; a bright lip below-right
    metal = ((175, 178, 182), (190, 170, 105), (150, 152, 155))[int(rng.integers(3))]
    plate = j(metal, 10)
    ink = tuple(int(v * rng.uniform(0.35, 0.55)) for v in plate)
    hi = tuple(int(min(255, v * 1.25 + 20)) for v in plate)
    return plate, ink, hi, (tuple(int(v * 0.7) for v in plate) if rng.random() < 0.5 else None)


# -- drawing ----------------------------------------------------------------------------------------

def _wall(rng) -> np.ndarray:
    """Float RGB wall (H, W, 3): base colour, texture, seams, skirting and a few non-text objects."""
    bases = ((205, 198, 182), (190, 192, 195), (200, 210, 195), (185, 200, 215), (225, 222, 215),
             (150, 148, 145), (170, 160, 140))
    base = np.array(bases[int(rng.integers(len(bases)))], np.float64) * rng.uniform(0.85, 1.05)
    fine = cv2.GaussianBlur(rng.normal(0, rng.uniform(3, 9), (H, W)), (0, 0), rng.uniform(0.7, 1.5))
    blotch = cv2.GaussianBlur(rng.normal(0, 1, (H // 8, W // 8)), (0, 0), 2.0)
    blotch = cv2.resize(blotch, (W, H), interpolation=cv2.INTER_CUBIC) * rng.uniform(4, 14) / max(1e-6, blotch.std())
    img = base[None, None, :] + (fine + blotch)[..., None]
    x = 0
    while rng.random() < 0.6:  # panel seams
        x += int(rng.integers(90, 260))
        if x >= W:
            break
        img[:, x : x + 1] *= 0.8
        img[:, x + 1 : x + 2] *= 1.06
    if rng.random() < 0.7:  # skirting board
        y0 = int(rng.integers(420, 460))
        img[y0:] = np.array((90, 80, 70), np.float64) * rng.uniform(0.6, 1.4) + fine[y0:, :, None]
        img[y0 : y0 + 2] *= 0.7
    if rng.random() < 0.5:  # a door frame
        x0 = int(rng.integers(0, W - 60))
        c = np.array((110, 95, 80), np.float64) * rng.uniform(0.5, 1.3)
        img[:, x0 : x0 + int(rng.integers(10, 22))] = c
    if rng.random() < 0.4:  # a light switch
        x0, y0 = int(rng.integers(30, W - 60)), int(rng.integers(200, 380))
        cv2.rectangle(img, (x0, y0), (x0 + 26, y0 + 40), (235, 235, 230), -1)
        cv2.rectangle(img, (x0 + 9, y0 + 12), (x0 + 17, y0 + 28), (200, 200, 195), -1)
    if rng.random() < 0.3:  # a pipe
        y0 = int(rng.integers(10, 60))
        cv2.rectangle(img, (0, y0), (W, y0 + 14), (160, 160, 165), -1)
        cv2.line(img, (0, y0 + 4), (W, y0 + 4), (215, 215, 220), 2)
    return img


def _font(name: str, size: int):
    from PIL import ImageFont

    return ImageFont.truetype(str(FONT_DIR / f"{name}.ttf"), size)


def _layout(texts, rng):
    """Fonts and sizes of a plate's lines: the first line may be larger and bold."""
    family = FONTS[int(rng.integers(len(FONTS)))]
    size = int(rng.integers(15, 31))
    out = []
    for k, t in enumerate(texts):
        if k == 0 and len(texts) > 1 and rng.random() < 0.6:
            s = min(44, int(size * rng.uniform(1.2, 1.6)))
            f = family if family.endswith("Bold") else family + "-Bold" if family + "-Bold" in FONTS else family
        else:
            s, f = size if k == 0 else max(15, int(size * rng.uniform(0.75, 1.0))), family
        out.append((t, f, s))
    return out


def _place_plate(draw, spec, occupied, rng):
    """Draw one plate at a free place; return its lines' word labels, or None when it does not fit."""
    texts, kind, scheme = spec
    lines = _layout(texts, rng)
    for _ in range(3):  # shrink until it fits the wall
        fonts = [(t, f, s, _font(f, s)) for t, f, s in lines]
        widths = [draw.textlength(t, font=ft) for t, _, _, ft in fonts]
        asc = [ft.getmetrics() for *_, ft in fonts]
        heights = [a + d for a, d in asc]
        pad_x = int(max(s for _, _, s, _ in fonts) * rng.uniform(0.5, 1.0))
        pad_y = int(max(s for _, _, s, _ in fonts) * rng.uniform(0.35, 0.7))
        gap = int(min(s for _, _, s, _ in fonts) * rng.uniform(0.2, 0.5))
        pw = int(max(widths)) + 2 * pad_x
        ph = sum(heights) + gap * (len(lines) - 1) + 2 * pad_y
        if pw <= W - 2 * MARGIN and ph <= H - 2 * MARGIN - 40:
            break
        lines = [(t, f, max(12, int(s * 0.75))) for t, f, s in lines]
    else:
        return None
    for _ in range(60):
        x0 = int(rng.integers(MARGIN, W - MARGIN - pw + 1))
        y0 = int(rng.integers(MARGIN, H - MARGIN - ph - 40 + 1))
        box = (x0 - 12, y0 - 12, x0 + pw + 12, y0 + ph + 12)
        if all(box[2] <= o[0] or o[2] <= box[0] or box[3] <= o[1] or o[3] <= box[1] for o in occupied):
            break
    else:
        return None
    occupied.append(box)
    plate, ink, hi, border = _colours(scheme, rng)
    r = int(rng.integers(0, 10))
    draw.rounded_rectangle((x0 + 3, y0 + 4, x0 + pw + 3, y0 + ph + 4), r, fill=(60, 60, 60))  # a cast shadow
    draw.rounded_rectangle((x0, y0, x0 + pw, y0 + ph), r, fill=plate,
                           outline=border, width=int(rng.integers(1, 4)) if border else 0)
    centred = rng.random() < 0.5
    out, y = [], y0 + pad_y
    for (t, f, s, ft), w, h in zip(fonts, widths, heights):
        x = x0 + (pw - w) / 2 if centred else x0 + pad_x
        if hi is not None:
            draw.text((x + 1, y + 1), t, font=ft, fill=hi)
        draw.text((x, y), t, font=ft, fill=ink)
        words, start = [], 0
        for word in t.split(" "):
            if word:
                wx = x + draw.textlength(t[:start], font=ft)
                l, tp, rt, bt = draw.textbbox((wx, y), word, font=ft)
                words.append({"text": word, "rect": (l, tp, rt, bt), "font": f, "size": s})
            start += len(word) + 1
        out.append({"text": t, "words": words})
        y += h + gap
    return out


def make_image(seed: int, index: int):
    """Image ``index`` of seed ``seed``: ``(BGR uint8 (480, 640, 3), label dict)`` (the dict as in
    ``labels.jsonl`` without its ``image`` key)."""
    from PIL import Image, ImageDraw

    rng = np.random.default_rng([seed, index])
    wall = _wall(rng)
    canvas = Image.fromarray(np.clip(wall, 0, 255).astype(np.uint8), "RGB")
    layer = ImageDraw.Draw(canvas)
    n_plates = int(rng.choice([1, 2, 3], p=[0.35, 0.4, 0.25]))
    occupied, plates = [], []
    for _ in range(n_plates):
        kind = KINDS[int(rng.choice(len(KINDS), p=[0.35, 0.15, 0.15, 0.15, 0.2]))]
        spec = (_texts(kind, rng), kind, _scheme(kind, rng))
        got = _place_plate(layer, spec, occupied, rng)
        if got is not None:
            plates.append((kind, spec[2], got))
    img = np.asarray(canvas, np.float64)
    # uneven light: a gradient and a lamp's spot, over wall and plates alike
    yy, xx = np.mgrid[0:H, 0:W] / np.array([H, W], np.float64)[:, None, None]
    gx, gy = rng.uniform(-0.35, 0.35, 2)
    cx, cy, rad = rng.uniform(0, 1), rng.uniform(-0.3, 0.6), rng.uniform(0.25, 0.6)
    light = rng.uniform(0.8, 1.0) + gx * (xx - 0.5) + gy * (yy - 0.5)
    light = light + rng.uniform(0.1, 0.35) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * rad**2))
    img = np.clip(img * np.clip(light, 0.45, 1.3)[..., None], 0, 255)
    # mild perspective: every corner moved by up to 3% of the side
    src = np.float32([[0, 0], [W, 0], [W, H], [0, H]])
    dst = src + np.float32(rng.uniform(-0.03, 0.03, (4, 2)) * [W, H])
    M = cv2.getPerspectiveTransform(src, dst)
    # (continuous coordinates: OpenCV maps pixel centres, so shift by half a pixel on both sides)
    T = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]])
    Mi = np.linalg.inv(T) @ M @ T
    img = cv2.warpPerspective(img.astype(np.float32), Mi, (W, H), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT101)
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.4, 1.2))
    img = img + rng.normal(0, rng.uniform(2, 6), img.shape)
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(55, 91))])
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def warp(rect):
        l, t, r, b = rect
        q = np.array([[[l, t], [r, t], [r, b], [l, b]]], np.float64)
        return cv2.perspectiveTransform(q, M)[0]

    label = {"width": W, "height": H, "index": int(index), "seed": int(seed), "plates": [], "lines": [], "words": []}
    for kind, scheme, lines in plates:
        p = {"kind": kind, "scheme": scheme, "lines": []}
        for line in lines:
            li = len(label["lines"])
            idx = []
            for w in line["words"]:
                q = warp(w["rect"])
                x0, y0 = q.min(axis=0)
                x1, y1 = q.max(axis=0)
                inside = (min(x1, W) - max(x0, 0)) * (min(y1, H) - max(y0, 0)) / max(1e-9, (x1 - x0) * (y1 - y0))
                idx.append(len(label["words"]))
                label["words"].append({
                    "text": w["text"], "quad": np.round(q, 2).tolist(),
                    "box": [round(float(x0), 2), round(float(y0), 2), round(float(x1 - x0), 2), round(float(y1 - y0), 2)],
                    "line": li, "dont_care": bool(inside < 0.9 or not any(ch.isalnum() for ch in w["text"])),
                    "font": w["font"], "size": int(w["size"])})
            rects = np.array([w["rect"] for w in line["words"]], np.float64)
            lq = warp((rects[:, 0].min(), rects[:, 1].min(), rects[:, 2].max(), rects[:, 3].max()))
            label["lines"].append({"text": line["text"], "quad": np.round(lq, 2).tolist(), "words": idx,
                                   "plate": len(label["plates"])})
            p["lines"].append(li)
        label["plates"].append(p)
    return bgr, label


def write_set(out, *, n: int = 120, seed: int = 0) -> Path:
    """Write ``n`` images of seed ``seed`` to ``out/images`` and their labels to ``out/labels.jsonl``;
    return the labels' path."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    path = out / "labels.jsonl"
    with open(path, "w") as f:
        for i in range(n):
            bgr, label = make_image(seed, i)
            name = f"images/sign_{i:03d}.png"
            if not cv2.imwrite(str(out / name), bgr):
                raise OSError(f"cannot write {out / name}")
            f.write(json.dumps({"image": name, **label}) + "\n")
    return path


def load_labels(directory) -> "list[dict]":
    """The label dicts of ``directory/labels.jsonl``, with ``image`` made an absolute path."""
    root = Path(directory)
    out = []
    with open(root / "labels.jsonl") as f:
        for line in f:
            if line.strip():
                d = json.loads(line)
                d["image"] = str(root / d["image"])
                out.append(d)
    return out


def load_set(directory) -> list:
    """The set in ``directory`` as :class:`textloc.datasets.Sample` objects (word boxes, quads,
    don't-care flags and transcriptions), in image order."""
    from textloc.datasets import Sample

    out = []
    for d in load_labels(directory):
        words = d["words"]
        out.append(Sample(image=Path(d["image"]), boxes=np.array([w["box"] for w in words], np.float64).reshape(-1, 4),
                          quads=np.array([w["quad"] for w in words], np.float64).reshape(-1, 4, 2),
                          dont_care=np.array([w["dont_care"] for w in words], bool),
                          texts=tuple(w["text"] for w in words)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder to write images/ and labels.jsonl into")
    ap.add_argument("--n", type=int, default=120, help="number of images (default 120)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"--n must be >= 1, got {args.n}")
    path = write_set(args.out, n=args.n, seed=args.seed)
    labels = load_labels(args.out)
    n_words = sum(len(d["words"]) for d in labels)
    n_lines = sum(len(d["lines"]) for d in labels)
    print(f"{path}: {len(labels)} images, {sum(len(d['plates']) for d in labels)} plates, {n_lines} lines, "
          f"{n_words} words ({sum(w['dont_care'] for d in labels for w in d['words'])} don't care)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
