"""Shared fixtures: seeded randomness, the real-data location, a serial Taichi runtime."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

# A localizer made without a backend (and every textloc command the tests start) uses the reference calls:
# with "auto" a run switches to the kernels when they have loaded, and scores agree across that switch only
# to ~1e-14, which would make exact comparisons between two calls depend on timing.  The kernels are tested
# where a test asks for backend="taichi" (and directly, tests/test_*.py of tikernels); TEXTLOC_BACKEND=taichi
# runs the whole suite on them.
os.environ.setdefault("TEXTLOC_BACKEND", "reference")
DATA = Path(os.environ.get("TEXTLOC_DATA", REPO.parent / "shared" / "data"))


# doctests that compile a kernel variant no preset uses (seconds each): left out of the quick loop
SLOW_DOCTESTS = {"tikernels._candidates.candidate_regions", "tikernels._candidates.candidate_map"}


@pytest.hookimpl(tryfirst=True)  # (before -m deselects by mark)
def pytest_collection_modifyitems(items):
    for item in items:
        if item.name in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def data_dir():
    if not DATA.is_dir():
        pytest.skip(f"real data not found at {DATA}")
    return DATA
