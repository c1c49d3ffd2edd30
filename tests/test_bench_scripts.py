"""Every bench script imports and parses ``--help``, so that none rots silently.

Nothing else in the suite runs them. One subprocess, started from the repository root as the
scripts are (``python -m bench.speed.kernels``; taichi and the rest are imported once, a few
seconds for all), imports each private helper module (``bench/speed/_cases_*.py`` are only
imported once a benchmark runs) and runs each script under ``__main__`` with ``--help``, which
argparse answers and exits before anything is measured. An import error (a textloc name renamed
or gone), a broken argument parser or a help text that does not format fails that script's case.
Of ``bench/peers/``, ``score.py`` runs in the project's environment and is included;
``run_peers.py`` runs in the peer venv of ``bench/peers/setup.sh``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import REPO

BENCH = REPO / "bench"
SCRIPTS = sorted(
    ".".join(p.relative_to(REPO).with_suffix("").parts)
    for pattern in ("*.py", "speed/*.py", "studies/*.py")
    for p in BENCH.glob(pattern)
    if not p.name.startswith("_")
) + ["bench/peers/score.py"]
HELPERS = sorted(
    ".".join(p.relative_to(REPO).with_suffix("").parts)
    for pattern in ("_*.py", "speed/_*.py", "studies/_*.py")
    for p in BENCH.glob(pattern)
    if p.name != "__init__.py"
)

# Runs in the subprocess. argv: the JSON file to write, then "import:MODULE" (import it) or
# "help:MODULE" / "help:PATH" (run it as __main__ with --help; PATH for a file outside the packages).
DRIVER = r"""
import contextlib, importlib, io, json, runpy, sys, traceback

results = {}
for item in sys.argv[2:]:
    how, _, name = item.partition(":")
    path, argv = list(sys.path), list(sys.argv)
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            if how == "import":
                importlib.import_module(name)
            else:
                sys.argv = [name, "--help"]
                try:
                    if name.endswith(".py"):
                        runpy.run_path(name, run_name="__main__")
                    else:
                        runpy.run_module(name, run_name="__main__", alter_sys=True)
                except SystemExit as exc:
                    if exc.code not in (0, None):
                        raise
                else:
                    raise AssertionError("--help did not exit")
        results[name] = {"ok": True, "output": buf.getvalue()}
    except BaseException:
        results[name] = {"ok": False, "output": buf.getvalue() + traceback.format_exc()}
    finally:
        sys.path[:], sys.argv = path, argv
results["textloc"] = {"ok": True, "output": getattr(sys.modules.get("textloc"), "__file__", None) or ""}
with open(sys.argv[1], "w") as f:
    json.dump(results, f)
"""


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_scripts") / "results.json"
    items = [f"import:{m}" for m in HELPERS] + [f"help:{s}" for s in SCRIPTS]
    proc = subprocess.run([sys.executable, "-c", DRIVER, str(out), *items], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and out.exists(), proc.stdout + proc.stderr
    return json.loads(out.read_text())


def test_scripts_found():
    for name in ("bench.speed.kernels", "bench.studies.ablation", "bench.results", "bench.fuzz"):
        assert name in SCRIPTS
    assert "bench.studies._common" in HELPERS and "bench.speed._cases_wavelet" in HELPERS


@pytest.mark.slow
@pytest.mark.parametrize("name", HELPERS)
def test_helper_imports(runs, name):
    assert runs[name]["ok"], runs[name]["output"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SCRIPTS)
def test_script_help(runs, name):
    r = runs[name]
    assert r["ok"], r["output"]
    assert "usage:" in r["output"] and "-h, --help" in r["output"], r["output"]


@pytest.mark.slow
def test_scripts_use_this_checkout(runs):
    # run from the root, the scripts measure this checkout's textloc, not a copy installed in the venv
    assert runs["textloc"]["output"].startswith(str(REPO / "textloc")), runs["textloc"]["output"]
