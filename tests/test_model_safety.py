"""Model files are data, never code: malicious and malformed files are refused with no side effects."""

import json
import os
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from textloc import ModelError, SVMModel, TextLocalizer
from textloc.model import MAX_MODEL_BYTES, default_model_path

REPO = Path(__file__).resolve().parents[1]


class _Payload:
    """Unpickling this creates the directory ``marker``: proof that code in the file ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _shipped_arrays():
    with np.load(default_model_path(), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _save(path, arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def test_the_payload_is_live(tmp_path):
    """Without the protections the crafted files below would run code (else the tests prove nothing)."""
    marker = tmp_path / "ran"
    p = _save(tmp_path / "evil.npz", dict(_shipped_arrays(), support_vectors=np.array([_Payload(marker)], object)))
    with np.load(p, allow_pickle=True) as z:
        z["support_vectors"]
    assert marker.exists()
    marker.rmdir()
    pickle.loads(pickle.dumps(_Payload(marker)))
    assert marker.exists()


@pytest.mark.parametrize("where", ["support_vectors", "metadata", "extra"])
def test_npz_with_an_object_array_is_refused_without_running_it(tmp_path, where):
    marker = tmp_path / "ran"
    arrays = _shipped_arrays()
    arrays[where] = np.array([_Payload(marker)], dtype=object)
    p = _save(tmp_path / "evil.npz", arrays)
    with pytest.raises(ModelError, match=r"evil\.npz"):
        SVMModel.load(p)
    assert not marker.exists()


def test_pickle_disguised_as_npz_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    p = tmp_path / "model.npz"
    p.write_bytes(pickle.dumps({"support_vectors": _Payload(marker)}))
    with pytest.raises(ModelError, match=r"cannot read model file '.*model\.npz' \(ValueError: not an \.npz archive"):
        SVMModel.load(p)
    assert not marker.exists()
    # a .npy holding a pickled object array, renamed
    q = tmp_path / "model2.npz"
    with open(q, "wb") as f:
        np.save(f, np.array([_Payload(marker)], object), allow_pickle=True)
    with pytest.raises(ModelError, match=r"model2\.npz"):
        SVMModel.load(q)
    assert not marker.exists()


@pytest.mark.slow
def test_cli_refuses_the_malicious_model(tmp_path):
    marker = tmp_path / "ran"
    p = _save(tmp_path / "evil.npz", dict(_shipped_arrays(), support_vectors=np.array([_Payload(marker)], object)))
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + str(Path(__file__).parent))
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", str(REPO / "examples" / "doorplate.png"),
                        "--model", str(p)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 3, r.stderr
    assert "Object arrays cannot be loaded when allow_pickle=False" in r.stderr
    assert not marker.exists()


@pytest.mark.slow
def test_zip_bomb_is_refused_before_decompression(tmp_path):
    p = tmp_path / "bomb.npz"
    big = np.zeros(MAX_MODEL_BYTES // 8 + 1024)  # compresses to ~70 kB
    with open(p, "wb") as f:
        np.savez_compressed(f, **dict(_shipped_arrays(), support_vectors=big))
    assert p.stat().st_size < 1 << 20
    with pytest.raises(ModelError, match=rf"uncompressed, more than {MAX_MODEL_BYTES}"):
        SVMModel.load(p)


def _with_valid_digest(arrays):
    """``arrays`` with its metadata's SHA-256 recomputed, so that only the content check can refuse it."""
    try:
        meta = json.loads(str(arrays["metadata"]))
        meta["sha256"] = SVMModel._digest({k: v for k, v in arrays.items() if k != "metadata"},
                                          meta.get("calibration"))
    except Exception:  # metadata or arrays that are themselves the defect: leave them
        return arrays
    return dict(arrays, metadata=np.array(json.dumps(meta)))


def _meta_edit(**changes):
    def edit(arrays):
        meta = json.loads(str(arrays["metadata"]))
        meta.update(changes)
        return dict(arrays, metadata=np.array(json.dumps(meta)))

    return edit


def _nan(key, index):
    def edit(arrays):
        a = arrays[key].copy()
        a[index] = np.nan
        return dict(arrays, **{key: a})

    return edit


def _replace(**repl):
    return lambda arrays: dict(arrays, **repl)


def _drop(key):
    return lambda arrays: {k: v for k, v in arrays.items() if k != key}


@pytest.mark.parametrize(
    "edit, match",
    [
        (_nan("support_vectors", (0, 0)), r"non-finite values"),
        (_nan("dual_coef", 3), r"non-finite values"),
        (_nan("intercept", 0), r"non-finite values"),
        (_nan("intercept", 1), r"gamma must be > 0, got nan"),
        (lambda a: dict(a, scaler_scale=np.zeros_like(a["scaler_scale"])), r"scaler_scale must be > 0"),
        (lambda a: dict(a, support_vectors=a["support_vectors"].astype(np.float32)),
         r"array support_vectors has dtype float32, expected float64"),
        (lambda a: dict(a, dual_coef=a["dual_coef"].astype(np.int64)), r"dtype int64, expected float64"),
        (lambda a: dict(a, support_vectors=a["support_vectors"][:, :3].copy()), r"support_vectors must have shape"),
        (lambda a: dict(a, dual_coef=a["dual_coef"].reshape(-1)[:-1].copy()), r"dual_coef must have shape"),
        (lambda a: dict(a, scaler_mean=a["scaler_mean"][:2].copy()), r"scaler arrays must have shape"),
        (lambda a: dict(a, intercept=np.array([0.5])), r"intercept array must hold \[intercept, gamma\]"),
        (lambda a: dict(a, extra=np.zeros(3)), r"unexpected arrays \['extra'\]"),
        (_drop("dual_coef"), r"lacks arrays \['dual_coef'\]"),
        (_meta_edit(feature_version=999), r"feature_version 999 does not match"),
        (_meta_edit(format="pickle"), r"is not a textloc-svm v1 model"),
        (_meta_edit(format_version=2), r"is not a textloc-svm v1 model"),
        (_meta_edit(calibration={"method": "platt", "a": -1.0, "b": 0.0}), r"calibration must be"),
        (_meta_edit(calibration={"method": "isotonic", "a": 1.0, "b": 0.0}), r"calibration must be"),
        (_meta_edit(calibration={"method": "platt", "a": 1.0, "b": "x"}), r"calibration must be"),
        (_meta_edit(calibration=[1.0, 0.0]), r"calibration must be"),
        (lambda a: dict(a, metadata=np.array([1.0, 2.0])), r"metadata must be a JSON string"),
        (lambda a: dict(a, metadata=np.array("[1, 2]")), r"unreadable metadata"),
        (lambda a: dict(a, metadata=np.array("{not json")), r"unreadable metadata"),
    ],
)
def test_malformed_models_are_refused_naming_the_file(tmp_path, edit, match):
    arrays = _with_valid_digest(edit(_shipped_arrays()))
    p = _save(tmp_path / "crafted.npz", arrays)
    with pytest.raises(ModelError, match=match) as info:
        SVMModel.load(p)
    assert "crafted.npz" in str(info.value)
    with pytest.raises(ModelError):
        TextLocalizer(model=p)


def test_an_edited_calibration_fails_the_checksum(tmp_path):
    arrays = _shipped_arrays()
    meta = json.loads(str(arrays["metadata"]))
    meta["calibration"]["b"] += 1.0  # a valid calibration, but not the one the checksum covers
    p = _save(tmp_path / "edited.npz", dict(arrays, metadata=np.array(json.dumps(meta))))
    with pytest.raises(ModelError, match=r"edited.npz.*fails its SHA-256 check"):
        SVMModel.load(p)


def test_the_shipped_model_and_a_resave_load(tmp_path):
    m = SVMModel.load(default_model_path())
    p = tmp_path / "copy.npz"
    m.save(p)
    m2 = SVMModel.load(p)
    X = np.random.default_rng(0).normal(size=(5, m.n_features)) * 10
    np.testing.assert_array_equal(m.decision_function(X), m2.decision_function(X))
    assert m2.metadata["calibration"] == m.metadata["calibration"]
    with zipfile.ZipFile(p) as z:  # saved as plain numeric arrays + a JSON string
        for name in z.namelist():
            header = z.read(name)[:128]
            assert b"'descr': '<f8'" in header or b"'descr': '<U" in header, (name, header)


# ------------------------------------------------------------------ metadata of the wrong type or range
@pytest.mark.parametrize(
    "changes, match",
    [
        ({"feature_set": ["stroke"]}, r"feature_set must be one of \['extended', 'paper', 'stroke'\], got \['stroke'\]"),
        ({"feature_set": {"stroke": 1}}, r"feature_set must be one of .*, got \{'stroke': 1\}"),
        ({"feature_set": 25}, r"feature_set must be one of .*, got 25"),
        ({"feature_version": "2"}, r"feature_version must be an int, got '2'"),
        ({"feature_version": 2.0}, r"feature_version must be an int, got 2\.0"),
        ({"feature_version": True}, r"feature_version must be an int, got True"),
        ({"format_version": True}, r"is not a textloc-svm v1 model \(format='textloc-svm', version=True\)"),
        ({"feature_names": "x"}, r"feature_names must be a list of 25 strings, got 'x'"),
        ({"feature_names": ["a"] * 24}, r"feature_names must be a list of 25 strings, got a list of 24"),
        ({"calibration": {"method": "platt", "a": 10**400, "b": 0.0}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": 1.0, "b": 10**400}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": 1.0, "b": [0.0]}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": True, "b": 0.0}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": 1.0, "b": 0.0, "prior": 1.5}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": 1.0, "b": 0.0, "prior": "x"}}, r"calibration must be"),
        ({"calibration": {"method": "platt", "a": 1.0, "b": 0.0, "extra": 1}}, r"calibration must be"),
        ({"calibration": {"method": ["platt"], "a": 1.0, "b": 0.0}}, r"calibration must be"),
        ({"calibration": "platt"}, r"calibration must be"),
        ({"n_images": -1}, r"n_images must be an int >= 0, got -1"),
        ({"n_images": 10**400}, r"n_images must be an int >= 0 and < 2\*\*63, got 1000000000"),
        ({"n_images": "831"}, r"n_images must be an int >= 0, got '831'"),
        ({"seed": 1.5}, r"seed must be an int >= 0, got 1\.5"),
        ({"max_side": 0}, r"max_side must be an int >= 1 or null, got 0"),
        ({"max_per_class": [4000]}, r"max_per_class must be an int >= 1, got \[4000\]"),
        ({"min_extent": 2.0}, r"min_extent must be a number in \[0, 1\], got 2\.0"),
        ({"min_complete": "0.2"}, r"min_complete must be a number in \[0, 1\], got '0\.2'"),
        ({"cv_f1_mean": 10**400}, r"cv_f1_mean must be a number in \[0, 1\]"),
        ({"C": 0}, r"C must be a number > 0, got 0"),
        ({"C": {"value": 3}}, r"C must be a number > 0"),
        ({"gamma_param": -1.0}, r"gamma_param must be a number > 0, 'scale' or 'auto', got -1\.0"),
        ({"trained_on": "data"}, r"trained_on must be a list of strings, got 'data'"),
        ({"trained_on": [1, 2]}, r"trained_on must be a list of strings, got \[1, 2\]"),
        ({"preset": 3}, r"preset must be a string, got 3"),
        ({"config": [1]}, r"config must be an object \(a dict\), got \[1\]"),
        ({"sha256": 5}, r"fails its SHA-256 check"),
    ],
)
def test_metadata_of_the_wrong_type_or_range_is_a_model_error(tmp_path, changes, match):
    """Every metadata field the trainer writes is checked for type and range: a wrong one is a ModelError naming
    the file and the field (``feature_set: ["stroke"]`` escaped as ``TypeError: unhashable type: 'list'``, a
    calibration of 10**400 as a TypeError from np.isfinite)."""
    arrays = _shipped_arrays()
    meta = json.loads(str(arrays["metadata"]))
    meta.update(changes)
    if "sha256" not in changes:
        meta["sha256"] = SVMModel._digest({k: v for k, v in arrays.items() if k != "metadata"}, meta.get("calibration"))
    p = _save(tmp_path / "crafted.npz", dict(arrays, metadata=np.array(json.dumps(meta))))
    with pytest.raises(ModelError, match=match) as info:
        SVMModel.load(p)
    assert "crafted.npz" in str(info.value)
    assert len(str(info.value)) < 600  # a huge value is cut short in the message


@pytest.mark.slow
def test_cli_wrong_metadata_type_is_exit_3(tmp_path):
    arrays = _shipped_arrays()
    meta = json.loads(str(arrays["metadata"]))
    meta["feature_set"] = ["stroke"]
    p = _save(tmp_path / "listed.npz", dict(arrays, metadata=np.array(json.dumps(meta))))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "textloc", "detect", str(REPO / "examples" / "doorplate.png"),
                        "--model", str(p)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 3, r.stderr
    assert r.stderr.splitlines()[-1].startswith(f"textloc: error: invalid model {str(p)!r}: feature_set must be")


@pytest.mark.slow
def test_unknown_metadata_keys_are_kept_and_in_memory_models_are_checked_alike(tmp_path):
    m = SVMModel.load(default_model_path())
    kw = {k: getattr(m, k) for k in ("scaler_mean", "scaler_scale", "support_vectors", "dual_coef", "intercept",
                                     "gamma")}
    note = {"anything": [1, {"x": None}], "big": 10**400}  # not interpreted by textloc: kept as given
    m2 = SVMModel(**kw, metadata=dict(m.metadata, note=note))
    p = tmp_path / "noted.npz"
    m2.save(p)
    assert SVMModel.load(p).metadata["note"] == note
    with pytest.raises(ModelError, match=r"invalid model <in memory>: feature_set must be one of"):
        SVMModel(**kw, metadata=dict(m.metadata, feature_set=["stroke"]))


# ------------------------------------------------------------------ finite but extreme values
def _arrays_edit(**repl):
    def edit(a):
        out = dict(a)
        for k, f in repl.items():
            out[k] = f(a[k])
        return out

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (_arrays_edit(dual_coef=lambda v: np.full_like(v, 1e308), intercept=lambda v: np.array([0.0, 1e-300])),
         r"dual_coef must be within \[-1e\+06, 1e\+06\]"),
        (_arrays_edit(dual_coef=lambda v: np.full_like(v, 1e308)), r"dual_coef must be within"),
        (_arrays_edit(intercept=lambda v: np.array([v[0], 1e-300])), r"gamma must be in \[1e-12, 1e\+06\], got 1e-300"),
        (_arrays_edit(intercept=lambda v: np.array([v[0], 1e308])), r"gamma must be in \[1e-12, 1e\+06\], got 1e\+308"),
        (_arrays_edit(intercept=lambda v: np.array([1e300, v[1]])), r"intercept must be within \[-1e\+09, 1e\+09\]"),
        (_arrays_edit(scaler_scale=lambda v: np.full_like(v, 1e-320)), r"scaler_scale must be in \[1e-15, 1000\]"),
        (_arrays_edit(scaler_scale=lambda v: np.full_like(v, 1e300)), r"scaler_scale must be in \[1e-15, 1000\]"),
        (_arrays_edit(scaler_mean=lambda v: v + 1e300), r"scaler_mean must be within \[-1000, 1000\]"),
        (_arrays_edit(support_vectors=lambda v: v * 1e300), r"support_vectors must be within \[-1e\+20, 1e\+20\]"),
    ],
)
def test_finite_but_extreme_models_are_refused(tmp_path, edit, match):
    """All finite, yet ``detect`` printed ``"score": Infinity`` (dual coefficients 1e308, gamma 1e-300) or gave
    NaN scores and RuntimeWarnings (scale 1e-320, gamma 1e308): magnitudes are bounded at load, where
    every value the decision function can then meet stays finite."""
    p = _save(tmp_path / "extreme.npz", _with_valid_digest(edit(_shipped_arrays())))
    with pytest.raises(ModelError, match=match) as info:
        SVMModel.load(p)
    assert "extreme.npz" in str(info.value)


def test_a_model_whose_decisions_are_not_finite_is_refused(tmp_path, monkeypatch):
    """The last check at load: the decision values on (up to 64 of) the model's own support vectors and on
    extreme inputs must be finite (here the exponential is made to return NaN: no bound can see that)."""
    import cv2

    p = _save(tmp_path / "ok.npz", _shipped_arrays())
    assert np.isfinite(SVMModel.load(p).decision_function(np.zeros((1, 25)))).all()
    monkeypatch.setattr(cv2, "exp", lambda a, out=None: np.full_like(a, np.nan))
    with pytest.raises(ModelError, match=r"ok\.npz'.*decision values on its own support vectors or on extreme "
                                         r"inputs are not finite"):
        SVMModel.load(p)


def test_the_bounds_admit_the_shipped_models_with_room():
    from textloc.model import MAX_ABS_DUAL, MAX_ABS_MEAN, MAX_ABS_SV, MAX_SCALE, MIN_SCALE
    from textloc.presets import PRESET_NAMES, load_preset_model

    for name in PRESET_NAMES:
        m = load_preset_model(name)
        assert np.abs(m.scaler_mean).max() * 100 < MAX_ABS_MEAN and np.abs(m.dual_coef).max() * 1e4 < MAX_ABS_DUAL
        assert MIN_SCALE * 1e10 < m.scaler_scale.min() and m.scaler_scale.max() * 100 < MAX_SCALE
        assert np.abs(m.support_vectors).max() * 1e15 < MAX_ABS_SV
