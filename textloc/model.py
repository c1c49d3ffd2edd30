"""Step 2 of the method (paper §III-B): the runtime text / non-text SVM and its file format.

* :class:`~textloc.classifier.TextClassifier` (in :mod:`textloc.classifier`,
  which imports scikit-learn) trains it.
* :class:`SVMModel` — what ``detect`` runs, with NumPy only (importing
  scikit-learn alone takes ~1.4 s here, more than the start-up budget): the same decision function in
  plain NumPy from the scaler's mean/scale, the support vectors, dual
  coefficients, intercept and gamma.  Stored as ``.npz`` of plain numeric
  arrays plus a JSON metadata string (``np.load(allow_pickle=False)``; no
  pickle, no scikit-learn version coupling), with a SHA-256 of the arrays
  (and of the score calibration in the metadata) so a truncated or tampered
  file is refused with an error naming it.

Model files are data, never code: :meth:`SVMModel.load` opens them with
``allow_pickle=False`` (a pickle, or an ``.npz`` holding object arrays, is
refused before anything is unpickled), reads at most ``MAX_MODEL_BYTES``
uncompressed, accepts exactly the expected arrays (float64, finite, of the
right shapes), checks the format, feature version and SHA-256, and raises
:class:`~textloc.errors.ModelError` naming the file for anything else.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import threading
from importlib import resources

import zipfile

import cv2
import numpy as np

from .errors import ModelError
from .features import FEATURE_SETS, FEATURE_VERSION, N_FEATURES

__all__ = ["SVMModel", "ModelError", "signed_log1p", "logistic", "default_model_path", "load_default_model"]

FORMAT = "textloc-svm"
FORMAT_VERSION = 1
_ARRAYS = ("scaler_mean", "scaler_scale", "support_vectors", "dual_coef", "intercept")
#: Largest total uncompressed size of a model file's arrays (the shipped model: ~90 kB).
MAX_MODEL_BYTES = 64 << 20
# Bounds on a model's values (the shipped models are far inside each: |mean| < 6, scale in [0.08, 8],
# |support vector| < 11, |dual coefficient| <= C = 10, gamma 0.03..0.3).  Features after signed_log1p
# are within +-710, so with these |z| < 2e18, the squared distances < 3e41 and gamma times them
# < 3e47: no step of the decision function overflows, and |decision| <= n * 1e6 + 1e9.
MAX_ABS_MEAN = 1e3
MIN_SCALE, MAX_SCALE = 1e-15, 1e3  # (StandardScaler makes a zero scale 1; near-constant features: tiny)
MAX_ABS_SV = 1e20
MAX_ABS_DUAL = 1e6
MAX_ABS_INTERCEPT = 1e9
MIN_GAMMA, MAX_GAMMA = 1e-12, 1e6


# NumPy's BLAS runs one thread in _decide.  OpenBLAS threads z @ sv.T once rows x d x n_sv passes
# 2**19 and the final product once rows x n_sv passes 9216 (7 rows of the shipped model); its woken
# threads then spin beside Taichi's on the same cores: detect() took 4.3 ms a 640-px image instead of
# 3.3-3.5 (docs/studies/blas-threads.md).  One thread also makes the decision values independent of
# the machine's core count.
_BLAS = None  # threadpoolctl's BLAS libraries, found at the first decision (False: threadpoolctl missing)
_BLAS_LOCK = threading.Lock()  # (limit and restore are process-wide: one decision at a time)


@contextlib.contextmanager
def _one_blas_thread():
    global _BLAS
    if _BLAS is None:
        try:  # (threadpoolctl comes with scikit-learn)
            from threadpoolctl import ThreadpoolController
            _BLAS = ThreadpoolController().select(user_api="blas")
        except ImportError:
            _BLAS = False
    with _BLAS_LOCK, (_BLAS.limit(limits=1) if _BLAS else contextlib.nullcontext()):
        yield


def logistic(z):
    """``1 / (1 + exp(-z))``, as ``(1 + tanh(z / 2)) / 2``: no overflow for any finite ``z``.

    >>> logistic(np.array([0.0, 1000.0, -1000.0])).tolist()
    [0.5, 1.0, 0.0]
    """
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(z, np.float64)))


def signed_log1p(X):
    """``sign(x) * log(1 + |x|)`` per feature.

    The moments span many decades (the 3rd central moment reaches 1e6 on
    text); compressing them before scaling raises the SVM's cross-validated
    F1 on the training candidates (docs/studies/features.md).

    Examples
    --------
    >>> signed_log1p(np.array([-(np.e - 1), 0.0])).tolist()
    [-1.0, 0.0]
    """
    X = np.asarray(X, np.float64)
    return np.sign(X) * np.log1p(np.abs(X))


def _short(value) -> str:
    """``repr(value)``, cut to 80 characters (a crafted file may hold a 400-digit number)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v, lo=-math.inf, hi=math.inf, *, open_lo=False) -> bool:
    """A JSON number (not a bool), finite as a float, in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        f = float(v)
    except OverflowError:  # an int beyond the float range
        return False
    return math.isfinite(f) and (f > lo if open_lo else f >= lo) and f <= hi


def _int_field(lo, *, none=False):
    def check(v):
        if none and v is None:
            return None
        if not _is_int(v) or v < lo:
            return f"must be an int >= {lo}{' or null' if none else ''}, got {_short(v)}"
        if v >= 2**63:
            return f"must be an int >= {lo} and < 2**63, got {_short(v)}"
        return None

    return check


def _number_field(lo, hi, text, *, open_lo=False, also=()):
    def check(v):
        if v in also and isinstance(v, str):
            return None
        return None if _is_number(v, lo, hi, open_lo=open_lo) else f"must be {text}, got {_short(v)}"

    return check


def _strings(v, n=None):
    return isinstance(v, list) and all(isinstance(x, str) for x in v) and (n is None or len(v) == n)


#: The informational metadata ``textloc train`` writes: field -> check returning a problem or None.
#: (``feature_version``, ``feature_set``, ``feature_names`` and ``calibration``, which change what the
#: model computes, are checked in ``SVMModel._check``; other keys are kept as they are, never interpreted.)
_INFO_FIELDS = {
    "trained_on": lambda v: None if _strings(v) else f"must be a list of strings, got {_short(v)}",
    "n_images": _int_field(0),
    "max_side": _int_field(1, none=True),
    "preset": lambda v: None if isinstance(v, str) else f"must be a string, got {_short(v)}",
    "config": lambda v: None if isinstance(v, dict) else f"must be an object (a dict), got {_short(v)}",
    "synthetic_negative_images": _int_field(0),
    "min_extent": _number_field(0.0, 1.0, "a number in [0, 1]"),
    "min_complete": _number_field(0.0, 1.0, "a number in [0, 1]"),
    "max_per_class": _int_field(1),
    "seed": _int_field(0),
    "C": _number_field(0.0, math.inf, "a number > 0", open_lo=True),
    "gamma_param": _number_field(0.0, math.inf, "a number > 0, 'scale' or 'auto'", open_lo=True,
                                 also=("scale", "auto")),
    "cv_f1_mean": _number_field(0.0, 1.0, "a number in [0, 1]"),
    "n_per_class": _int_field(0),
}

#: Largest |a| and |b| of a score calibration (the shipped models: a ~2, |b| ~1).
MAX_CALIBRATION = 1e6


def _calibration_ok(cal) -> bool:
    return (isinstance(cal, dict) and set(cal) <= {"method", "a", "b", "prior"} and cal.get("method") == "platt"
            and _is_number(cal.get("a"), 0.0, MAX_CALIBRATION, open_lo=True)
            and _is_number(cal.get("b"), -MAX_CALIBRATION, MAX_CALIBRATION)
            and ("prior" not in cal or _is_number(cal["prior"], 0.0, 1.0, open_lo=True) and cal["prior"] < 1))


def _real_array(a, name) -> np.ndarray:
    """``a`` as a C-contiguous float64 array; complex, object or other non-real arrays are a ModelError
    (NumPy would drop an imaginary part with only a warning)."""
    arr = np.asarray(a)
    if arr.dtype.kind not in "fiub":
        raise ModelError(f"invalid model <in memory>: {name} must hold real numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, np.float64)


class SVMModel:
    """Runtime RBF-SVM decision function (positive = text), NumPy only.

    ``decision_function(X) = sum_i a_i exp(-gamma |s_i - z|^2) + b`` with
    ``z = (signed_log1p(X) - mean) / scale``: what the fitted
    :class:`TextClassifier` pipeline's ``decision_function`` computes.
    """

    def __init__(self, *, scaler_mean, scaler_scale, support_vectors, dual_coef, intercept, gamma, metadata=None):
        self.scaler_mean = _real_array(scaler_mean, "scaler_mean")
        self.scaler_scale = _real_array(scaler_scale, "scaler_scale")
        self.support_vectors = _real_array(support_vectors, "support_vectors")
        self.dual_coef = _real_array(dual_coef, "dual_coef").reshape(-1)
        self.intercept = float(intercept)
        self.gamma = float(gamma)
        self.metadata = dict(metadata or {})
        self.metadata.setdefault("feature_version", FEATURE_VERSION)
        self._check(source="<in memory>")
        # Precomputed for the expansion |s - z|^2 = |s|^2 - 2 s.z + |z|^2.
        self._sv_sq = np.einsum("ij,ij->i", self.support_vectors, self.support_vectors)
        self._sv_t = np.ascontiguousarray(self.support_vectors.T)
        if not self._decisions_finite():
            raise ModelError("invalid model <in memory>: its decision values on its own support vectors or on "
                             "extreme inputs are not finite")

    @property
    def feature_set(self) -> str:
        """The feature set (:data:`textloc.features.FEATURE_SETS`) the model was trained on."""
        return self.metadata.get("feature_set", "paper")

    @property
    def n_features(self) -> int:
        fs = self.feature_set
        return len(FEATURE_SETS.get(fs, ())) if isinstance(fs, str) and fs in FEATURE_SETS else N_FEATURES

    def _check(self, source):
        problems = self._metadata_problems()
        if isinstance(self.feature_set, str) and self.feature_set in FEATURE_SETS:  # (else no shape to check)
            problems = self._array_problems() + problems
        if problems:
            raise ModelError(f"invalid model {source}: " + "; ".join(problems))

    def _array_problems(self) -> list:
        d = self.n_features
        sv = self.support_vectors
        problems = []
        if self.scaler_mean.shape != (d,) or self.scaler_scale.shape != (d,):
            problems.append(f"scaler arrays must have shape ({d},)")
        if sv.ndim != 2 or sv.shape[1] != d or sv.shape[0] < 1:
            problems.append(f"support_vectors must have shape (n, {d}) with n >= 1, got {sv.shape}")
        elif self.dual_coef.shape != (sv.shape[0],):
            problems.append(f"dual_coef must have shape ({sv.shape[0]},), got {self.dual_coef.shape}")
        arrays = (self.scaler_mean, self.scaler_scale, sv, self.dual_coef)
        finite = all(np.all(np.isfinite(a)) for a in arrays) and np.isfinite(self.intercept)
        if not finite:
            problems.append("non-finite values")
        if not (self.gamma > 0 and np.isfinite(self.gamma)):
            problems.append(f"gamma must be > 0, got {self.gamma}")
        if np.any(self.scaler_scale <= 0):
            problems.append("scaler_scale must be > 0")
        if problems or not finite:
            return problems
        # bounded magnitudes (see MAX_ABS_MEAN): then no step of decision_function can overflow
        if not MIN_GAMMA <= self.gamma <= MAX_GAMMA:
            problems.append(f"gamma must be in [{MIN_GAMMA:g}, {MAX_GAMMA:g}], got {self.gamma:g}")
        for name, a, hi in (("scaler_mean", self.scaler_mean, MAX_ABS_MEAN), ("support_vectors", sv, MAX_ABS_SV),
                            ("dual_coef", self.dual_coef, MAX_ABS_DUAL),
                            ("intercept", np.array([self.intercept]), MAX_ABS_INTERCEPT)):
            if np.abs(a).max() > hi:
                problems.append(f"{name} must be within [{-hi:g}, {hi:g}], got max |x| = {np.abs(a).max():g}")
        lo, hi = self.scaler_scale.min(), self.scaler_scale.max()
        if lo < MIN_SCALE or hi > MAX_SCALE:
            problems.append(f"scaler_scale must be in [{MIN_SCALE:g}, {MAX_SCALE:g}], got {lo:g} .. {hi:g}")
        return problems

    def _decisions_finite(self) -> bool:
        """Whether the decision values on (up to 64 of) the support vectors themselves and on extreme
        inputs (0 and +-the largest float64 in every feature) are all finite."""
        sv = self.support_vectors
        idx = np.unique(np.linspace(0, len(sv) - 1, min(len(sv), 64)).round().astype(np.int64))
        big = np.finfo(np.float64).max
        k = np.arange(self.n_features)
        extremes = np.array([np.zeros(k.size), np.full(k.size, big), np.full(k.size, -big), np.where(k % 2, big, -big)])
        with np.errstate(all="ignore"):
            values = np.concatenate([self._decide(np.ascontiguousarray(sv[idx])), self.decision_function(extremes)])
        return bool(np.isfinite(values).all())

    def _metadata_problems(self) -> list:
        """Type and range of every metadata field textloc reads or ``textloc train`` writes."""
        meta = self.metadata
        problems = []
        version = meta.get("feature_version")
        if not _is_int(version):
            problems.append(f"feature_version must be an int, got {_short(version)}")
        elif version != FEATURE_VERSION:
            problems.append(f"feature_version {version!r} does not match this textloc ({FEATURE_VERSION})")
        if not isinstance(self.feature_set, str):
            problems.append(f"feature_set must be one of {sorted(FEATURE_SETS)}, got {_short(self.feature_set)}")
        elif self.feature_set not in FEATURE_SETS:
            problems.append(f"unknown feature_set {_short(self.feature_set)} (accepted: {sorted(FEATURE_SETS)})")
        else:
            d = self.n_features
            names = meta.get("feature_names")
            if names is not None and not _strings(names, d):
                got = f"a list of {len(names)}" if _strings(names) else _short(names)
                problems.append(f"feature_names must be a list of {d} strings, got {got}")
        cal = meta.get("calibration")
        if cal is not None and not _calibration_ok(cal):
            problems.append(f"calibration must be {{'method': 'platt', 'a': in (0, {MAX_CALIBRATION:g}], 'b': in "
                            f"[-{MAX_CALIBRATION:g}, {MAX_CALIBRATION:g}], optional 'prior': in (0, 1)}}, "
                            f"got {_short(cal)}")
        for key, check in _INFO_FIELDS.items():
            problem = check(meta[key]) if key in meta else None
            if problem:
                problems.append(f"{key} {problem}")
        return problems

    @property
    def n_support(self) -> int:
        return self.support_vectors.shape[0]

    def decision_function(self, X) -> np.ndarray:
        X = np.asarray(X, np.float64)
        d = self.n_features
        if X.ndim != 2 or X.shape[1] != d:
            raise ValueError(f"X must have shape (n, {d}), got {X.shape}")
        if X.shape[0] == 0:
            return np.zeros(0)
        return self._decide((signed_log1p(X) - self.scaler_mean) / self.scaler_scale)

    def _decide(self, z) -> np.ndarray:
        """The decision values of standardised features ``z`` (n, d)."""
        with _one_blas_thread():
            zs = z @ self._sv_t
            # |sv|^2 - 2 z.sv + |z|^2, clipped at 0, times -gamma: in place (the same roundings)
            sq = zs
            sq *= -2.0
            sq += self._sv_sq
            sq += np.einsum("ij,ij->i", z, z)[:, None]
            np.maximum(sq, 0.0, out=sq)
            sq *= -self.gamma
            # cv2.exp: within 1e-15 (relative) of np.exp and ~4x faster (vectorised for float64 on AVX2)
            return cv2.exp(sq, sq) @ self.dual_coef + self.intercept

    @property
    def calibrated(self) -> bool:
        """Whether the model holds a calibration of its score (``textloc train`` stores one; older files may not)."""
        return self.metadata.get("calibration") is not None

    def probability(self, scores) -> np.ndarray:
        """Calibrated probability that a candidate with decision value ``scores`` is text.

        ``1 / (1 + exp(-(a s + b)))`` with the Platt parameters ``a, b`` of
        the model's ``calibration`` (fitted by ``textloc train``: see
        :mod:`textloc.training`, step 5).  Monotone in the score, so it
        ranks regions exactly as the score does.

        Examples
        --------
        >>> m = load_default_model()
        >>> p = m.probability([-1.0, 0.0, 1.0])
        >>> bool(np.all(np.diff(p) > 0)) and bool(np.all((p > 0) & (p < 1)))
        True
        """
        cal = self.metadata.get("calibration")
        if cal is None:
            raise ModelError("this model has no calibration (trained before calibrated scores); retrain it with "
                             "textloc train")
        return logistic(cal["a"] * np.asarray(scores, np.float64) + cal["b"])

    # -- persistence ---------------------------------------------------------------------------
    def _arrays(self) -> dict:
        return {
            "scaler_mean": self.scaler_mean,
            "scaler_scale": self.scaler_scale,
            "support_vectors": self.support_vectors,
            "dual_coef": self.dual_coef,
            "intercept": np.array([self.intercept, self.gamma]),
        }

    @staticmethod
    def _digest(arrays: dict, calibration=None) -> str:
        """SHA-256 of the arrays, and of the calibration when there is one (it changes every score)."""
        h = hashlib.sha256()
        for k in _ARRAYS:
            a = np.ascontiguousarray(arrays[k], np.float64)
            h.update(k.encode())
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        if calibration is not None:
            h.update(json.dumps(calibration, sort_keys=True).encode())
        return h.hexdigest()

    def save(self, path) -> None:
        """Write the model as ``.npz`` (numeric arrays + JSON metadata, no pickle)."""
        arrays = self._arrays()
        meta = dict(self.metadata, format=FORMAT, format_version=FORMAT_VERSION,
                    sha256=self._digest(arrays, self.metadata.get("calibration")))
        with open(path, "wb") as f:
            np.savez(f, metadata=np.array(json.dumps(meta, sort_keys=True)), **arrays)

    @classmethod
    def load(cls, path) -> "SVMModel":
        """Read a model written by :meth:`save`; any defect raises :class:`ModelError` naming the file.

        Defects include a metadata field of the wrong type or range (every field ``textloc train``
        writes is checked; other keys are kept as they are and never interpreted).
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ModelError(f"model file not found: {path!r}")
        try:
            with open(path, "rb") as f:
                if not zipfile.is_zipfile(f):
                    raise ValueError("not an .npz archive (a pickle or other data is never loaded)")
                f.seek(0)
                with zipfile.ZipFile(f) as zf:  # a zip bomb is refused before decompression
                    total = sum(i.file_size for i in zf.infolist())
                if total > MAX_MODEL_BYTES:
                    raise ValueError(f"arrays of {total} bytes uncompressed, more than {MAX_MODEL_BYTES}")
                f.seek(0)
                with np.load(f, allow_pickle=False) as z:
                    data = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile.BadZipFile, ValueError (pickled), OSError, EOFError...
            raise ModelError(f"cannot read model file {path!r} ({type(exc).__name__}: {exc})") from None
        missing = [k for k in ("metadata",) + _ARRAYS if k not in data]
        if missing:
            raise ModelError(f"model file {path!r} lacks arrays {missing}")
        extra = sorted(set(data) - {"metadata", *_ARRAYS})
        if extra:
            raise ModelError(f"model file {path!r} has unexpected arrays {extra}; accepted: {['metadata', *_ARRAYS]}")
        if data["metadata"].shape != () or data["metadata"].dtype.kind != "U":
            raise ModelError(f"model file {path!r}: metadata must be a JSON string, got {data['metadata'].dtype} "
                             f"array of shape {data['metadata'].shape}")
        try:
            meta = json.loads(str(data["metadata"]))
            assert isinstance(meta, dict)
        except Exception:
            raise ModelError(f"model file {path!r} has unreadable metadata") from None
        if meta.get("format") != FORMAT or not _is_int(meta.get("format_version")) \
                or meta.get("format_version") != FORMAT_VERSION:
            raise ModelError(
                f"model file {path!r} is not a {FORMAT} v{FORMAT_VERSION} model "
                f"(format={meta.get('format')!r}, version={meta.get('format_version')!r})"
            )
        for k in _ARRAYS:
            if data[k].dtype != np.float64:
                raise ModelError(f"model file {path!r}: array {k} has dtype {data[k].dtype}, expected float64")
        try:
            digest = cls._digest(data, meta.get("calibration"))
        except (TypeError, ValueError, RecursionError):  # a calibration JSON cannot write back (deeply nested)
            digest = None
        if digest is None or digest != meta.get("sha256"):
            raise ModelError(f"model file {path!r} fails its SHA-256 check (truncated or modified)")
        if data["intercept"].shape != (2,):
            raise ModelError(f"model file {path!r}: intercept array must hold [intercept, gamma]")
        kept = {k: v for k, v in meta.items() if k not in ("format", "format_version", "sha256")}
        try:
            return cls(
                scaler_mean=data["scaler_mean"],
                scaler_scale=data["scaler_scale"],
                support_vectors=data["support_vectors"],
                dual_coef=data["dual_coef"],
                intercept=data["intercept"][0],
                gamma=data["intercept"][1],
                metadata=kept,
            )
        except ModelError as exc:
            raise ModelError(str(exc).replace("<in memory>", repr(path))) from None


def default_model_path():
    """Path of the model shipped inside the package."""
    return resources.files("textloc") / "models" / "textloc_svm.npz"


_DEFAULT = None


def load_default_model() -> SVMModel:
    """The shipped model (loaded once per process)."""
    global _DEFAULT
    if _DEFAULT is None:
        with resources.as_file(default_model_path()) as p:
            _DEFAULT = SVMModel.load(p)
    return _DEFAULT
