"""Synthetic test scenes drawn with OpenCV: text lines on textured walls, and text-free images."""

from __future__ import annotations

import cv2
import numpy as np

WORDS = ("ROOM", "Office", "EXIT", "Lab 214", "Library", "Dr. Shiri", "Robotics", "STAIRS", "Meeting", "B-112",
         "Kitchen", "Printer", "Level 3", "Toilets", "Elevator")
FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_COMPLEX)


def wall(rng, h=480, w=640):
    yy, xx = np.mgrid[0:h, 0:w]
    base = rng.uniform(90, 170) + rng.uniform(-30, 30) * xx / w + rng.uniform(-20, 20) * yy / h
    tex = cv2.GaussianBlur(rng.normal(0, rng.uniform(3, 8), (h, w)), (0, 0), 1.5)
    return base + tex


def text_scene(seed: int, *, dark_text: bool, h=480, w=640, lines=3):
    """A grey scene with ``lines`` text lines; returns ``(image, boxes)`` with boxes ``x0, y0, x1, y1``."""
    rng = np.random.default_rng(seed)
    img = np.clip(wall(rng, h, w), 0, 255).astype(np.uint8)
    boxes = []
    y = int(rng.integers(30, 80))
    for _ in range(lines):
        text = " ".join(rng.choice(WORDS, size=int(rng.integers(1, 3)), replace=False))
        font = FONTS[int(rng.integers(len(FONTS)))]
        scale = float(rng.uniform(0.7, 1.3))
        thick = int(rng.integers(1, 3))
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
        x = int(rng.integers(20, max(21, w - tw - 20)))
        if y + th + base + 20 > h:
            break
        plate = 225 if dark_text else 35
        ink = 30 if dark_text else 230
        cv2.rectangle(img, (x - 12, y - 10), (x + tw + 12, y + th + base + 10), plate, -1)
        cv2.putText(img, text, (x, y + th), font, scale, ink, thick, cv2.LINE_AA)
        boxes.append((x, y, x + tw, y + th + base))
        y += th + base + int(rng.integers(40, 90))
    img = img + rng.normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), np.array(boxes, float)


def blank(h=480, w=640, value=128):
    return np.full((h, w), value, np.uint8)


def noise(seed, h=480, w=640):
    return np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)


def stripes(period, *, vertical=True, h=480, w=640, seed=0):
    rng = np.random.default_rng(seed)
    n = w if vertical else h
    profile = np.where((np.arange(n) // max(1, period // 2)) % 2 == 0, 70.0, 190.0)
    img = np.tile(profile, (h, 1)) if vertical else np.tile(profile[:, None], (1, w))
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


def grille(h=480, w=640, seed=0):
    """A wall with a patch of vertical bars (a railing): no text."""
    rng = np.random.default_rng(seed)
    img = np.clip(wall(rng, h, w), 0, 255).astype(np.uint8)
    for x in range(120, 520, 14):
        cv2.line(img, (x, 180), (x, 330), 50, 4)
    return img


def found(regions, box, *, min_cover=0.5):
    """Whether some region covers >= ``min_cover`` of ``box`` while being mostly inside its neighbourhood."""
    x0, y0, x1, y1 = box
    area = (x1 - x0) * (y1 - y0)
    for r in regions:
        iw = max(0.0, min(x1, r.x + r.w) - max(x0, r.x))
        ih = max(0.0, min(y1, r.y + r.h) - max(y0, r.y))
        inter = iw * ih
        if inter >= min_cover * area and inter >= 0.3 * r.w * r.h:
            return True
    return False


def write_icdar_dataset(root, n: int, seed0: int, **scene):
    """``n`` synthetic text scenes under ``root/images`` with ICDAR 2013 ground truth in ``root/gt``."""
    import cv2

    (root / "images").mkdir(parents=True)
    (root / "gt").mkdir()
    for i in range(n):
        img, boxes = text_scene(seed0 + i, dark_text=bool(i % 2), **scene)
        cv2.imwrite(str(root / "images" / f"img_{i + 1}.png"), img)
        with open(root / "gt" / f"gt_img_{i + 1}.txt", "w") as f:
            for x0, y0, x1, y1 in boxes.astype(int):
                f.write(f'{x0}, {y0}, {x1 - 1}, {y1 - 1}, "word"\r\n')
