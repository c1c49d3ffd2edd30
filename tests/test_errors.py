"""The error hierarchy, the messages at the API boundary, the command's exit codes and ``--draw`` confinement."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import textloc
import textloc.cli as cli
from textloc import _files
from textloc import Config, TextLocalizer, errors
from _synth import text_scene

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "textloc", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


# ---------------------------------------------------------------- hierarchy
@pytest.mark.parametrize(
    "cls, bases",
    [
        (errors.ImageError, (errors.TextlocError, ValueError)),
        (errors.ImageTypeError, (errors.ImageError, TypeError, ValueError)),
        (errors.ImageTooLargeError, (errors.ImageError, ValueError)),
        (errors.ImageFileError, (errors.ImageError, OSError)),
        (errors.ModelError, (errors.TextlocError, ValueError)),
        (errors.ConfigError, (errors.TextlocError, ValueError)),
    ],
)
def test_hierarchy(cls, bases):
    assert all(issubclass(cls, b) for b in bases)
    assert issubclass(cls, errors.TextlocError) and not issubclass(errors.TextlocError, ValueError)


def test_exported_from_the_package():
    for name in errors.__all__:
        assert name in textloc.__all__ and getattr(textloc, name) is getattr(errors, name)
    assert textloc.model.ModelError is errors.ModelError  # old import path kept
    assert "read_image" in textloc.__all__


# ---------------------------------------------------------------- messages at the API boundary
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"threshold_mode": "x"}, r"unsupported threshold_mode, got 'x' \(accepted: 'otsu', 'mean', 'fixed'\)"),
        ({"se_size": (0, 5)}, r"se_size must be a tuple \(rows, cols\) of ints in \[1, 255\], got \(0, 5\)"),
        ({"min_aspect": float("nan")}, r"min_aspect must be a finite number, got nan"),
        ({"connectivity": 6}, r"connectivity must be 4 or 8, got 6"),
        ({"max_side": 8}, r"max_side must be None or an int >= 16, got 8"),
        ({"scales": ()}, r"scales must be a non-empty tuple"),
    ],
)
def test_config_errors(kwargs, match):
    with pytest.raises(errors.ConfigError, match=match):
        Config(**kwargs)


def test_config_from_dict_unknown_key():
    with pytest.raises(errors.ConfigError, match=r"unknown Config keys \['bogus'\]"):
        Config.from_dict({"bogus": 1})


def test_model_errors_name_the_file(tmp_path):
    p = tmp_path / "model.npz"
    p.write_text("not a model")
    with pytest.raises(errors.ModelError, match=r"cannot read model file '.*model\.npz'"):
        TextLocalizer(model=p)


def test_image_error_messages_name_argument_value_and_accepted():
    loc = TextLocalizer()
    with pytest.raises(errors.ImageTypeError) as info:
        loc.detect(np.zeros((3, 4), np.float64))
    msg = str(info.value)
    assert msg.startswith("image must be a uint8 array of shape (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA")
    assert msg.endswith("got float64 array of shape (3, 4)")


# ---------------------------------------------------------------- exit codes
def test_exit_codes_are_in_the_help():
    r = run("--help")
    assert r.returncode == 0
    for code in ("0 ", "1 ", "2 ", "3 ", "4 ", "70 ", "130 "):
        assert f"  {code}" in r.stdout
    assert cli.EXIT_CODES in cli.__doc__


@pytest.mark.slow
def test_exit_0_and_debug_accepted_after_the_command(tmp_path):
    p = tmp_path / "a.png"
    cv2.imwrite(str(p), text_scene(1, dark_text=True)[0])
    r = run("detect", p, "--json", "-", "--debug")
    assert r.returncode == cli.EXIT_OK == 0, r.stderr
    assert json.loads(r.stdout)["regions"]


@pytest.mark.slow
def test_exit_2_usage():
    r = run("detect")
    assert r.returncode == cli.EXIT_USAGE == 2 and "usage:" in r.stderr
    r = run("detect", "x.png", "--max-side", "8")
    assert r.returncode == 2 and "expected an integer >= 16 or 0 (no limit), got 8" in r.stderr


@pytest.mark.slow
def test_exit_3_model(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 garbage")
    r = run("detect", REPO / "examples" / "doorplate.png", "--model", bad)
    assert r.returncode == cli.EXIT_MODEL == 3
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("textloc: error: cannot read model file") and "bad.npz" in lines[-1]
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_exit_4_data(tmp_path):
    r = run("eval", "--data", tmp_path / "no-such-dataset", "--quiet")
    assert r.returncode == cli.EXIT_DATA == 4, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("textloc: error: ") and "Traceback" not in r.stderr
    # an output that cannot be written is a data error too (and nothing is half-processed)
    r = run("detect", REPO / "examples" / "doorplate.png", "--json", tmp_path / "no-dir" / "out.jsonl")
    assert r.returncode == 4 and "No such file or directory" in r.stderr


def test_exit_70_internal_and_130_interrupted(monkeypatch, capsys):
    def boom(args):
        raise RuntimeError("unexpected\nstate")

    monkeypatch.setattr(cli, "_cmd_detect", boom)
    assert cli.main(["detect", "x.png"]) == cli.EXIT_INTERNAL == 70
    err = capsys.readouterr().err
    assert err == ("textloc: error: internal error (RuntimeError: unexpected state); "
                   "rerun with --debug for the traceback\n")
    assert cli.main(["--debug", "detect", "x.png"]) == 70
    assert "Traceback" in capsys.readouterr().err

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_detect", interrupted)
    assert cli.main(["detect", "x.png"]) == cli.EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err == "textloc: interrupted\n"


# ---------------------------------------------------------------- --draw stays inside its folder
def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.is_symlink(), p.read_bytes() if p.is_file() and not p.is_symlink() else None)
            for p in sorted(root.rglob("*"))}


@pytest.mark.slow
def test_draw_never_writes_outside_its_folder(tmp_path):
    img = text_scene(2, dark_text=True)[0]
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    (work / "other").mkdir()
    cv2.imwrite(str(work / "x.png"), img)  # given as ../x.png from work/sub
    cv2.imwrite(str(work / "other" / "x.png"), img)  # same base name: must not clash
    absolute = tmp_path / "abs.jpg"
    cv2.imwrite(str(absolute), img)
    weird = work / "..png"  # a name made of dots
    cv2.imwrite(str(weird), img)
    draw = work / "sub" / "drawn"
    draw.mkdir()
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"must stay")
    os.symlink(victim, draw / "abs.jpg")  # a planted link named like an output
    before = _snapshot(tmp_path)
    r = run("detect", "../x.png", "../other/x.png", str(absolute), "../..png", "--draw", "drawn", cwd=work / "sub")
    assert r.returncode == 0, r.stderr
    after = _snapshot(tmp_path)
    changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
    assert changed and all(k.startswith("work/sub/drawn/") for k in changed), changed
    assert victim.read_bytes() == b"must stay"
    names = sorted(p.name for p in draw.iterdir())
    assert names == ["..png.png", "abs.jpg", "x.png", "x_1.png"], names  # splitext("..png") has no suffix
    assert not (draw / "abs.jpg").is_symlink()
    umask = os.umask(0o022)
    os.umask(umask)
    for n in names:
        out = cv2.imread(str(draw / n))
        assert out is not None and out.shape == img.shape + (3,)
        assert stat.S_IMODE((draw / n).stat().st_mode) == 0o666 & ~umask, n  # an ordinary file (not 0600)


@pytest.mark.parametrize(
    "path, expected",
    [("../x.png", "x.png"), ("/etc/passwd", "passwd.png"), ("a/b/../../c.jpg", "c.jpg"), ("..", "image.png"),
     ("dir/", "dir.png"), ("a\\..\\..\\b.png", "b.png"), ("x\n.png", "x_.png"), ("/", "image.png")],
)
def test_draw_names_are_plain_file_names(path, expected):
    assert _files.output_name(path, set()) == expected


def test_draw_names_are_unique_case_insensitively():
    used = set()
    assert [_files.output_name(p, used) for p in ("a/X.png", "b/x.png", "c/x.png")] == ["X.png", "x_1.png", "x_2.png"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002, 0o000])
def test_draw_files_get_the_mode_open_gives_under_the_umask(tmp_path, umask):
    """``--draw`` writes through a temporary file and a rename; the result is an ordinary file: the mode
    ``open()`` gives a new file under the same umask (0o666 & ~umask), not mkstemp's 0600."""
    (tmp_path / "out").mkdir()
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"must stay")
    os.symlink(victim, tmp_path / "out" / "linked.png")
    old = os.umask(umask)
    try:
        with open(tmp_path / "ref.jsonl", "w"):  # how the --json file is created
            pass
        _files.write_inside(str(tmp_path / "out" / "new.png"), b"new")
        _files.write_inside(str(tmp_path / "out" / "linked.png"), b"replaced")
    finally:
        os.umask(old)
    want = stat.S_IMODE((tmp_path / "ref.jsonl").stat().st_mode)
    assert want == 0o666 & ~umask
    for name, data in (("new.png", b"new"), ("linked.png", b"replaced")):
        p = tmp_path / "out" / name
        assert not p.is_symlink() and p.read_bytes() == data
        assert stat.S_IMODE(p.stat().st_mode) == want, (name, oct(p.stat().st_mode))
    assert victim.read_bytes() == b"must stay"  # the planted link was replaced, not followed
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["linked.png", "new.png"]  # no temporary left
