"""The verification SVM: scikit-learn conventions, the npz format, and the shipped model."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from textloc import ModelError, SVMModel, TextClassifier
from textloc.features import FEATURE_VERSION, feature_names
from textloc.model import default_model_path, load_default_model, signed_log1p

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def train_features():
    d = np.load(HERE / "data" / "train_features.npz", allow_pickle=False)
    return d["X"], d["y"]


def test_estimator_conventions(train_features):
    X, y = train_features
    clf = TextClassifier(C=3.0, gamma=0.1)
    assert clf.get_params() == {"C": 3.0, "gamma": 0.1}
    with pytest.raises(NotFittedError):
        clf.decision_function(X)
    assert clf.fit(X, y) is clf
    assert list(clf.classes_) == [0, 1] and clf.n_features_in_ == 9
    assert not hasattr(clone(clf), "pipeline_")


def test_runtime_decision_equals_sklearn(train_features, tmp_path):
    X, y = train_features
    clf = TextClassifier(C=10.0, gamma=0.03).fit(X, y)
    model = clf.to_model({"note": "test"})
    ref = clf.decision_function(X)
    np.testing.assert_allclose(model.decision_function(X), ref, rtol=1e-9, atol=1e-9)
    model.save(tmp_path / "m.npz")
    loaded = SVMModel.load(tmp_path / "m.npz")
    np.testing.assert_allclose(loaded.decision_function(X), ref, rtol=1e-9, atol=1e-9)
    assert loaded.metadata["note"] == "test"
    # the sign agrees with predict()
    assert np.array_equal(clf.predict(X), (ref > 0).astype(int))


def test_signed_log1p_is_odd_and_monotone():
    x = np.linspace(-1e6, 1e6, 1001)
    y = signed_log1p(x)
    assert np.all(np.diff(y) > 0)
    np.testing.assert_array_equal(signed_log1p(-x), -y)


@pytest.mark.parametrize("preset", ["default", "paper", "fast"])
def test_shipped_model_loads_without_warnings_and_says_what_it_was_trained_on(train_features, preset):
    from textloc.presets import get_preset

    config, path = get_preset(preset)
    if preset == "default":
        assert Path(path) == Path(default_model_path())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = SVMModel.load(path)
    meta = m.metadata
    assert meta["feature_version"] == FEATURE_VERSION == 2
    assert meta["feature_set"] == config.features and meta["feature_names"] == list(feature_names(config.features))
    expected = ["msra-td500/train", "au-mstr-latin/train", "icdar2013-born-digital"]
    assert len(meta["trained_on"]) == 3
    assert all(any(t.replace("\\", "/").endswith(e) for t in meta["trained_on"]) for e in expected)
    assert not any("test" in t for t in meta["trained_on"])
    if config.features == "paper":
        X, y = train_features
        acc = np.mean((m.decision_function(X) > 0) == (y == 1))
        assert acc > 0.7  # these rows are training candidates: the model must separate them well
    assert load_default_model() is load_default_model()


def _write_copy(tmp_path, **changes):
    with np.load(default_model_path(), allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    p = tmp_path / "bad.npz"
    np.savez(p, **data)
    return p


def test_missing_model_file(tmp_path):
    with pytest.raises(ModelError, match=r"model file not found: '.*nope\.npz'"):
        SVMModel.load(tmp_path / "nope.npz")


def test_truncated_model_file(tmp_path):
    raw = Path(default_model_path()).read_bytes()
    p = tmp_path / "trunc.npz"
    p.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelError, match=r"cannot read model file '.*trunc\.npz'"):
        SVMModel.load(p)


def test_tampered_model_file(tmp_path):
    with np.load(default_model_path(), allow_pickle=False) as z:
        dual = z["dual_coef"].copy()
    dual[0] += 1e-6
    p = _write_copy(tmp_path, dual_coef=dual)
    with pytest.raises(ModelError, match=r"bad\.npz' fails its SHA-256 check"):
        SVMModel.load(p)


def test_pickled_content_is_refused(tmp_path):
    p = _write_copy(tmp_path, support_vectors=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(ModelError, match=r"cannot read model file .*bad\.npz"):
        SVMModel.load(p)


def test_wrong_format_and_missing_arrays(tmp_path):
    with np.load(default_model_path(), allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
    meta["format"] = "other"
    p = _write_copy(tmp_path, metadata=np.array(json.dumps(meta)))
    with pytest.raises(ModelError, match=r"is not a textloc-svm v1 model"):
        SVMModel.load(p)
    q = tmp_path / "few.npz"
    np.savez(q, metadata=np.array("{}"))
    with pytest.raises(ModelError, match=r"few\.npz' lacks arrays"):
        SVMModel.load(q)


def test_incompatible_feature_version(train_features):
    X, y = train_features
    clf = TextClassifier().fit(X, y)
    with pytest.raises(ModelError, match=r"feature_version 0 does not match"):
        clf.to_model({"feature_version": 0})


def test_decision_function_input_shape():
    m = load_default_model()
    d = m.n_features
    with pytest.raises(ValueError, match=rf"X must have shape \(n, {d}\), got \(2, 3\)"):
        m.decision_function(np.zeros((2, 3)))
    assert m.decision_function(np.zeros((0, d))).shape == (0,)


def test_decision_runs_blas_on_one_thread_and_restores_it(monkeypatch):
    # 40 rows: NumPy's OpenBLAS would use all its threads for both products (see textloc.model._decide)
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import cv2
    from concurrent.futures import ThreadPoolExecutor

    import textloc.model as model_module

    blas = threadpoolctl.ThreadpoolController().select(user_api="blas")
    if not blas.lib_controllers:
        pytest.skip("NumPy's BLAS is not one threadpoolctl knows")
    before = [lib.num_threads for lib in blas.lib_controllers]
    inside = []

    def exp(src, dst):  # (called inside the limit, between the two BLAS products)
        inside.append([lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(
            user_api="blas").lib_controllers])
        return cv2.exp(src, dst)

    m = load_default_model()
    X = np.random.default_rng(0).normal(size=(40, m.n_features)) * 10
    serial = m.decision_function(X)
    monkeypatch.setattr(model_module, "cv2", type("cv2", (), {"exp": staticmethod(exp)}))
    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(lambda _: m.decision_function(X), range(64)))
    assert inside and all(n == [1] * len(before) for n in inside)
    assert [lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(
        user_api="blas").lib_controllers] == before
    for r in results:
        assert np.array_equal(r, serial)


def test_feature_set_must_be_known_and_match_the_support_vectors(train_features):
    X, y = train_features
    clf = TextClassifier().fit(X, y)
    with pytest.raises(ModelError, match=r"unknown feature_set 'hog'"):
        clf.to_model({"feature_set": "hog"})
    with pytest.raises(ModelError, match=r"support_vectors must have shape \(n, 21\)"):
        clf.to_model({"feature_set": "extended"})


# -- calibrated score ------------------------------------------------------------------------------

@pytest.mark.parametrize("a, b, n, seed", [(1.7, -0.4, 2000, 0), (0.5, 1.0, 300, 1), (4.0, 0.0, 50, 2)])
def test_platt_scaling_equals_scikit_learns(a, b, n, seed):
    from sklearn.calibration import _sigmoid_calibration  # the reference (private, stable since 0.16)

    from textloc.training import platt_scaling

    rng = np.random.default_rng(seed)
    s = rng.normal(size=n) * 2
    y = (rng.random(n) < 1 / (1 + np.exp(-(a * s + b)))).astype(int)
    ra, rb = _sigmoid_calibration(s, y)  # its convention: P = 1 / (1 + exp(A s + B))
    got = platt_scaling(s, y)
    np.testing.assert_allclose(got, (-ra, -rb), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("s, y", [([], []), ([0.0, 1.0], [1]), ([np.nan, 1.0], [0, 1])])
def test_platt_scaling_refuses_bad_input(s, y):
    from textloc.training import platt_scaling

    with pytest.raises(ValueError, match="decision and y must be"):
        platt_scaling(s, y)


@pytest.mark.parametrize("preset", ["default", "paper", "fast"])
def test_shipped_models_are_calibrated(preset):
    from textloc.presets import load_preset_model

    m = load_preset_model(preset)
    cal = m.metadata["calibration"]
    s = np.linspace(-3, 3, 13)
    np.testing.assert_allclose(m.probability(s), 1 / (1 + np.exp(-(cal["a"] * s + cal["b"]))), rtol=1e-12)
    assert cal["a"] > 0 and 0 < cal["prior"] < 1


def test_uncalibrated_model_has_no_probability(train_features):
    X, y = train_features
    m = TextClassifier(C=1.0, gamma=0.1).fit(X, y).to_model()
    assert not m.calibrated
    with pytest.raises(ModelError, match="no calibration"):
        m.probability([0.0])
