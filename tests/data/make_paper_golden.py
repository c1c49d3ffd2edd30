"""Make ``paper_golden.npz``: the ``paper`` preset's candidates and detections on synthetic scenes.

Golden data for tests/test_paper_golden.py: the paper preset (``Config.paper()`` with its shipped
SVM) must keep returning exactly these candidate boxes, features and regions whatever is added to
the other presets.  Made at commit 7ec3044 (before any candidate source beyond the paper's), with
each backend (their features agree to ~1e-9 relative, not bit for bit, and the candidates of the
Taichi labelling may come in another order): the test checks each backend against its own.

Usage (from the repository root)::

    python tests/data/make_paper_golden.py
"""

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE.parents[1])]

from _synth import noise, text_scene  # noqa: E402

from textloc import TextLocalizer  # noqa: E402

N_SCENES = 8


def scenes():
    """The images: text scenes of both polarities, one with five lines, and a noise image."""
    out = [text_scene(100 + i, dark_text=bool(i % 2))[0] for i in range(N_SCENES)]
    out.append(text_scene(200, dark_text=True, lines=5, h=600, w=800)[0])
    out.append(noise(7))
    return out


def main():
    arrays = {}
    for backend in ("reference", "taichi"):
        loc = TextLocalizer(preset="paper", backend=backend).warmup()
        regions = []
        for i, img in enumerate(scenes()):
            cands, _ = loc.candidates(img)
            arrays[f"{backend}_boxes{i}"] = cands.boxes
            arrays[f"{backend}_features{i}"] = cands.features
            regions.append([r.to_dict() for r in loc.detect(img)])
        arrays[f"{backend}_regions"] = np.array(json.dumps(regions))
        print(f"{backend}: {len(regions)} images, {sum(map(len, regions))} regions")
    np.savez_compressed(HERE / "paper_golden.npz", **arrays)
    print(f"wrote {HERE / 'paper_golden.npz'}")


if __name__ == "__main__":
    main()
