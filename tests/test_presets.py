"""Presets: ``default``, ``paper`` and ``fast`` configurations with their shipped models, from the API and the CLI."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from textloc import Config, TextLocalizer
from textloc.presets import PRESET_NAMES
from textloc.model import SVMModel
from textloc.presets import PRESETS, TRAINING_OPTIONS, get_preset, load_preset_model, training_options
from _synth import text_scene, write_icdar_dataset

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "doorplate.png"


def run(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "textloc", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300)


def test_names_and_files():
    assert tuple(PRESETS) == PRESET_NAMES == ("default", "paper", "fast") == tuple(TRAINING_OPTIONS)
    for name in PRESETS:
        config, path = get_preset(name)
        assert isinstance(config, Config) and path.is_file()
    assert get_preset("default")[1].name == "textloc_svm.npz"
    assert get_preset("paper")[1].name == "textloc_paper_svm.npz"
    assert get_preset("fast")[1].name == "textloc_fast_svm.npz"


def test_fast_preset_is_default_without_stroke_features():
    assert get_preset("default")[0] == Config() and Config().features == "stroke"
    assert load_preset_model("default").n_features == 25
    assert get_preset("fast")[0] == Config(features="extended")
    assert load_preset_model("fast").n_features == 21


@pytest.mark.parametrize("name", ["x", "", "Paper", None, 1])
def test_unknown_preset_is_refused(name):
    with pytest.raises(ValueError, match=r"unsupported preset, got .*accepted: 'default', 'paper', 'fast'"):
        get_preset(name)
    with pytest.raises(ValueError, match=r"unsupported preset, got "):
        TextLocalizer(preset=name)
    with pytest.raises(ValueError, match=r"unsupported preset, got "):
        training_options(name)


def test_paper_preset_is_the_papers_method():
    config, _ = get_preset("paper")
    assert config == Config.paper()
    assert config.smooth_size == (3, 4) and config.se_size == (1, 5)  # S(3,4), S(1,5), Fig. 6
    assert config.min_aspect == 1.5 and config.min_density == 0.1  # eqs. 8-9
    assert config.scales == (1.0,) and config.features == "paper"  # one scale, the 9 features (eqs. 10-12)
    assert config.min_height == config.min_width == 1 and config.max_height_fraction == 1.0
    assert not config.group_lines
    assert 0.8 <= config.threshold_factor <= 1.2  # "a value between 0.8 and 1.2"
    assert load_preset_model("paper").n_features == 9


@pytest.mark.parametrize("name", ["default", "paper", "fast"])
def test_shipped_models_were_trained_with_their_preset(name):
    config, path = get_preset(name)
    model = SVMModel.load(path)
    # what training depends on must match exactly; fields that act after verification
    # (config.OUTPUT_FIELDS: NMS, padding, ...) may have been retuned since, and a field added
    # after training is absent from the stored dict
    assert Config.from_dict(model.metadata["config"]).training_dict() == config.training_dict()
    assert set(model.metadata["config"]) <= set(config.to_dict())
    assert model.metadata["preset"] == name
    opts = training_options(name)
    assert model.metadata["min_extent"] == opts["min_extent"]
    # (a model trained before these options were recorded has neither key: it used 0 and 1000)
    assert model.metadata.get("min_complete", 0.0) == opts["min_complete"]
    assert model.metadata.get("max_per_class", 1000) == opts["max_per_class"] >= model.metadata["n_per_class"]
    assert model.feature_set == config.features
    assert load_preset_model(name) is load_preset_model(name)


def test_localizer_takes_config_and_model_from_the_preset():
    paper = TextLocalizer(preset="paper")
    assert paper.config == get_preset("paper")[0] and paper.model is load_preset_model("paper")
    default = TextLocalizer()
    assert default.config == get_preset("default")[0] and default.model is load_preset_model("default")
    # an explicit config keeps the preset's model; an explicit model keeps the preset's config
    mixed = TextLocalizer(Config.paper(max_side=320), preset="paper")
    assert mixed.config.max_side == 320 and mixed.model is paper.model
    img, _ = text_scene(4, dark_text=True)
    assert paper.detect(img) == TextLocalizer(get_preset("paper")[0], get_preset("paper")[1]).detect(img)


def test_model_and_config_features_must_agree():
    other = "paper" if get_preset("default")[0].features != "paper" else None
    if other is None:
        pytest.skip("both presets use the same features")
    with pytest.raises(ValueError, match=r"the model was trained on features 'paper' but config.features is"):
        TextLocalizer(get_preset("default")[0], model=load_preset_model("paper"))


@pytest.mark.slow
def test_cli_detect_and_eval_preset(tmp_path):
    outs = {}
    for name in PRESET_NAMES:
        p = run("detect", EXAMPLE, "--json", "-", "--preset", name)
        assert p.returncode == 0, p.stderr
        outs[name] = json.loads(p.stdout)
    img = cv2.imread(str(EXAMPLE))
    for name in PRESET_NAMES:
        want = [r.to_dict() for r in TextLocalizer(preset=name).detect(img)]
        got = outs[name]["regions"]
        assert [{k: r[k] for k in "xywh"} for r in got] == [{k: r[k] for k in "xywh"} for r in want]
    p = run("detect", EXAMPLE, "--preset", "x")
    assert p.returncode == 2 and "invalid choice: 'x'" in p.stderr
    p = run("eval", "--data", tmp_path, "--preset", "nope")
    assert p.returncode == 2 and "--preset" in p.stderr


@pytest.mark.slow
def test_cli_train_preset_paper_uses_the_paper_config(tmp_path):
    data = tmp_path / "synthetic"
    write_icdar_dataset(data, 6, 300)
    out = tmp_path / "paper.npz"
    p = run("train", "--preset", "paper", "--data", data, "--out", out, "--folds", "2", "--quiet", "--synthetic", "20")
    assert p.returncode == 0, p.stderr
    m = SVMModel.load(out)
    assert m.metadata["preset"] == "paper" and m.metadata["config"] == Config.paper().to_dict()
    assert m.metadata["min_extent"] == 0.0  # the paper preset keeps the plain cover rule
    assert m.n_features == 9
    p = run("detect", EXAMPLE, "--preset", "paper", "--model", out, "--json", "-")
    assert p.returncode == 0, p.stderr
    assert np.isfinite([r["score"] for r in json.loads(p.stdout)["regions"]]).all()
