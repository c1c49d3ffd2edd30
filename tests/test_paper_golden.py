"""The ``paper`` preset's output stays bit for bit what it was before other candidate sources existed.

``tests/data/paper_golden.npz`` (made by ``tests/data/make_paper_golden.py`` at commit 7ec3044)
holds, per backend, the candidate boxes and features and the detected regions of the paper preset
on synthetic scenes; each backend must reproduce its own: boxes, polygons and words exactly, the
float features and scores to 1e-9 (relative): the data were made on one CPU, and on another
Taichi's fast-math code and NumPy's SIMD dispatch may round the last bits differently, as the two
backends do (tests/test_localizer.py compares them the same way).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from textloc import TextLocalizer

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "data" / "paper_golden.npz"


def _scenes():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_paper_golden", HERE / "data" / "make_paper_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.scenes()


def _geometry(region: dict) -> dict:
    return {k: v for k, v in region.items() if k not in ("score", "probability")}


@pytest.mark.parametrize("backend", ["reference", "taichi"])
def test_paper_preset_output_is_unchanged(backend):
    loc = TextLocalizer(preset="paper", backend=backend).warmup()
    with np.load(GOLDEN) as z:
        regions = json.loads(str(z[f"{backend}_regions"]))
        for i, img in enumerate(_scenes()):
            cands, _ = loc.candidates(img)
            np.testing.assert_array_equal(cands.boxes, z[f"{backend}_boxes{i}"])
            want = z[f"{backend}_features{i}"]
            np.testing.assert_allclose(cands.features, want, rtol=1e-9, atol=1e-9 * float(np.abs(want).max(initial=0)))
            got = [r.to_dict() for r in loc.detect(img)]
            assert [_geometry(r) for r in got] == [_geometry(r) for r in regions[i]]
            for key in ("score", "probability"):  # (probability: only with a calibrated model)
                np.testing.assert_allclose([r.get(key, 0.0) for r in got], [r.get(key, 0.0) for r in regions[i]],
                                           rtol=1e-9)
    assert sum(map(len, regions)) > 0  # (the scenes do give regions: the comparison is not of empty lists)
