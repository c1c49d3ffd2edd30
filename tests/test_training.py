"""textloc.training.train and ``textloc train``: which feature set a model is given, and their refusals."""

import numpy as np
import pytest

from textloc import features, training
from textloc.cli import main


def _set(n_cols, n=40, seed=0):
    rng = np.random.default_rng(seed)
    y = np.r_[np.ones(n // 2, np.int64), np.zeros(n // 2, np.int64)]
    X = rng.normal(size=(n, n_cols)) + y[:, None]
    return training.TrainingSet(X, y, np.arange(n) % 10, 10, 0)


def test_the_feature_set_is_the_configs_or_the_one_of_that_width():
    model, _ = training.train(_set(9), folds=2, c_grid=(1.0,), gamma_grid=(0.1,), show_progress=False)
    assert model.feature_set == "paper" and model.n_features == 9
    model, _ = training.train(_set(25), folds=2, c_grid=(1.0,), gamma_grid=(0.1,), show_progress=False,
                              metadata={"config": {"features": "stroke"}})
    assert model.feature_set == "stroke" and list(model.metadata["feature_names"]) == list(features.feature_names("stroke"))


@pytest.mark.parametrize("n_cols, metadata, message", [
    (7, None, r"cannot tell the feature set of X with 7 columns \(sets of that size: none\)"),
    (9, {"config": {"features": "stroke"}}, "features 'stroke' have 25 columns, got X with 9"),
])
def test_train_refuses_features_it_cannot_name(n_cols, metadata, message):
    with pytest.raises(ValueError, match=message):
        training.train(_set(n_cols), folds=2, show_progress=False, metadata=metadata)


def test_train_refuses_a_width_two_sets_share(monkeypatch):
    monkeypatch.setitem(features.FEATURE_SETS, "paper_copy", features.FEATURE_SETS["paper"])
    with pytest.raises(ValueError, match=r"sets of that size: \['paper', 'paper_copy'\]\); pass metadata"):
        training.train(_set(9), folds=2, show_progress=False)


@pytest.mark.parametrize("flag, value, message", [
    ("--min-extent", "1.5", "expected a number in [0, 1], got '1.5'"),
    ("--min-complete", "1.5", "expected a number in [0, 1], got '1.5'"),
    ("--min-complete", "-0.2", "expected a number in [0, 1], got '-0.2'"),
    ("--max-per-class", "5", "expected an integer >= 16, got '5'"),
    ("--max-per-class", "many", "expected an integer >= 16, got 'many'"),
    ("--max-side", "8", "expected an integer >= 16, got '8'"),
    ("--folds", "1", "expected an integer >= 2, got '1'"),
    ("--seed", "-1", "expected an integer >= 0, got '-1'"),
    ("--synthetic", "x", "expected an integer >= 0, got 'x'"),
])
def test_cli_train_refuses_an_option_out_of_range(flag, value, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "m.npz"), flag, value])
    assert exc.value.code == 2
    assert f"argument {flag}: {message}" in capsys.readouterr().err
