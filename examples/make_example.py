"""Make ``examples/doorplate.png``: a synthetic 640x480 corridor scene with two signs.

The bundled example must not be a dataset photograph (those may not be
redistributed), so it is drawn: a textured wall, a light door plate with dark
text and a dark sign with light text (both polarities), a door frame and a
few non-text structures (stripes, a grille) that must not be found.

Usage::

    python examples/make_example.py [OUT.png]
"""

import sys
from pathlib import Path

import cv2
import numpy as np


def make(seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    wall = 150 + 40 * (xx / w) + 15 * np.sin(yy / 37.0)
    wall = wall[..., None] * np.array([0.92, 1.0, 1.05]) + rng.normal(0, 6, (h, w, 3))
    img = np.clip(wall, 0, 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (3, 3), 0)
    # door and frame
    cv2.rectangle(img, (360, 60), (560, 479), (70, 90, 120), -1)
    cv2.rectangle(img, (350, 50), (570, 479), (40, 50, 60), 8)
    cv2.circle(img, (385, 290), 9, (180, 190, 200), -1)
    # grille (non-text)
    for x in range(40, 200, 12):
        cv2.line(img, (x, 380), (x, 460), (60, 60, 60), 3)
    # light plate, dark text
    cv2.rectangle(img, (395, 120), (535, 200), (235, 235, 230), -1)
    cv2.rectangle(img, (395, 120), (535, 200), (90, 90, 90), 2)
    cv2.putText(img, "ROOM 214", (405, 152), cv2.FONT_HERSHEY_SIMPLEX, 0.75, (30, 30, 30), 2, cv2.LINE_AA)
    cv2.putText(img, "Robotics Lab", (408, 185), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (40, 40, 40), 1, cv2.LINE_AA)
    # dark sign, light text
    cv2.rectangle(img, (60, 90), (290, 150), (40, 60, 30), -1)
    cv2.putText(img, "EXIT  STAIRS", (72, 131), cv2.FONT_HERSHEY_DUPLEX, 0.9, (230, 240, 230), 2, cv2.LINE_AA)
    cv2.arrowedLine(img, (120, 200), (230, 200), (40, 40, 170), 6, tipLength=0.3)
    noise = rng.normal(0, 3, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("doorplate.png")
    cv2.imwrite(str(out), make())
    print(out)
