"""Where the bench scripts find the repository, its data and its test helpers.

Every bench script runs from the repository root as a module (``python -m
bench.speed.kernels``): Python then puts the root first on ``sys.path``, so
``textloc`` and ``tikernels`` are this checkout's, not a copy installed in
the environment, and no script edits ``sys.path`` itself.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

__all__ = ["REPO", "DATA", "OUT", "import_from_tests"]

#: The repository root.
REPO = Path(__file__).resolve().parents[1]
#: The real annotated photographs (``../shared/data``; absent on some machines).
DATA = REPO.parent / "shared" / "data"
#: Where the scripts write their tables (git-ignored; ``bench/results.py`` copies them into RESULTS.md).
OUT = REPO / "bench" / "out"


def import_from_tests(name: str):
    """The module ``tests/<name>.py`` (``_synth``, ``test_fuzz``), imported with ``tests/`` on ``sys.path``
    as pytest's ``pythonpath`` has it (the test modules import each other by their bare names)."""
    tests = str(REPO / "tests")
    if tests not in sys.path:
        sys.path.append(tests)
    return importlib.import_module(name)
