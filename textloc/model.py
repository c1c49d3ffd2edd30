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

import hashlib
import json
import os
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


class SVMModel:
    """Runtime RBF-SVM decision function (positive = text), NumPy only.

    ``decision_function(X) = sum_i a_i exp(-gamma |s_i - z|^2) + b`` with
    ``z = (signed_log1p(X) - mean) / scale``: what the fitted
    :class:`TextClassifier` pipeline's ``decision_function`` computes.
    """

    def __init__(self, *, scaler_mean, scaler_scale, support_vectors, dual_coef, intercept, gamma, metadata=None):
        self.scaler_mean = np.ascontiguousarray(scaler_mean, np.float64)
        self.scaler_scale = np.ascontiguousarray(scaler_scale, np.float64)
        self.support_vectors = np.ascontiguousarray(support_vectors, np.float64)
        self.dual_coef = np.ascontiguousarray(dual_coef, np.float64).reshape(-1)
        self.intercept = float(intercept)
        self.gamma = float(gamma)
        self.metadata = dict(metadata or {})
        self.metadata.setdefault("feature_version", FEATURE_VERSION)
        self._check(source="<in memory>")
        # Precomputed for the expansion |s - z|^2 = |s|^2 - 2 s.z + |z|^2.
        self._sv_sq = np.einsum("ij,ij->i", self.support_vectors, self.support_vectors)
        self._sv_t = np.ascontiguousarray(self.support_vectors.T)

    @property
    def feature_set(self) -> str:
        """The feature set (:data:`textloc.features.FEATURE_SETS`) the model was trained on."""
        return self.metadata.get("feature_set", "paper")

    @property
    def n_features(self) -> int:
        return len(FEATURE_SETS.get(self.feature_set, ())) or N_FEATURES

    def _check(self, source):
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
        if not all(np.all(np.isfinite(a)) for a in arrays) or not np.isfinite(self.intercept):
            problems.append("non-finite values")
        if not (self.gamma > 0 and np.isfinite(self.gamma)):
            problems.append(f"gamma must be > 0, got {self.gamma}")
        if np.any(self.scaler_scale <= 0):
            problems.append("scaler_scale must be > 0")
        if self.metadata.get("feature_version") != FEATURE_VERSION:
            problems.append(
                f"feature_version {self.metadata.get('feature_version')!r} does not match this textloc ({FEATURE_VERSION})"
            )
        if self.feature_set not in FEATURE_SETS:
            problems.append(f"unknown feature_set {self.feature_set!r} (accepted: {sorted(FEATURE_SETS)})")
        cal = self.metadata.get("calibration")
        if cal is not None:
            ok = (isinstance(cal, dict) and cal.get("method") == "platt"
                  and all(isinstance(cal.get(k), (int, float)) and not isinstance(cal.get(k), bool)
                          and np.isfinite(cal.get(k)) for k in ("a", "b")) and cal["a"] > 0)
            if not ok:
                problems.append(f"calibration must be {{'method': 'platt', 'a': > 0, 'b': finite}}, got {cal!r}")
        if problems:
            raise ModelError(f"invalid model {source}: " + "; ".join(problems))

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
        z = (signed_log1p(X) - self.scaler_mean) / self.scaler_scale
        # z @ sv.T in blocks of 16 rows: from ~32 rows up OpenBLAS goes multi-threaded and, with
        # the Taichi threads busy on 2 cores, took 13 ms for 60 x 21 x 967 where 16-row blocks
        # (each below its threading threshold) take 0.2 ms.
        zs = np.empty((z.shape[0], self._sv_t.shape[1]))
        for i in range(0, z.shape[0], 16):
            np.matmul(z[i : i + 16], self._sv_t, out=zs[i : i + 16])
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
        """Read a model written by :meth:`save`; any defect raises :class:`ModelError` naming the file."""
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
        if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
            raise ModelError(
                f"model file {path!r} is not a {FORMAT} v{FORMAT_VERSION} model "
                f"(format={meta.get('format')!r}, version={meta.get('format_version')!r})"
            )
        for k in _ARRAYS:
            if data[k].dtype != np.float64:
                raise ModelError(f"model file {path!r}: array {k} has dtype {data[k].dtype}, expected float64")
        if cls._digest(data, meta.get("calibration")) != meta.get("sha256"):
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
