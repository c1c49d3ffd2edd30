"""The ``paper`` preset's output stays bit for bit what it was before other candidate sources existed.

``tests/data/paper_golden.npz`` (made by ``tests/data/make_paper_golden.py`` at commit c83479e)
holds, per backend, the candidate boxes and features and the detected regions of the paper preset
on synthetic scenes; each backend must reproduce its own exactly (floats compared with ``==``).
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


@pytest.mark.parametrize("backend", ["reference", "taichi"])
def test_paper_preset_output_is_unchanged(backend):
    loc = TextLocalizer(preset="paper", backend=backend).warmup()
    with np.load(GOLDEN) as z:
        regions = json.loads(str(z[f"{backend}_regions"]))
        for i, img in enumerate(_scenes()):
            cands, _ = loc.candidates(img)
            np.testing.assert_array_equal(cands.boxes, z[f"{backend}_boxes{i}"])
            np.testing.assert_array_equal(cands.features, z[f"{backend}_features{i}"])
            assert [r.to_dict() for r in loc.detect(img)] == regions[i]
    assert sum(map(len, regions)) > 0  # (the scenes do give regions: the comparison is not of empty lists)
