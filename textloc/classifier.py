"""Training-time estimator for the verification SVM (scikit-learn; not imported by ``detect``)."""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import FunctionTransformer, StandardScaler
from sklearn.svm import SVC
from sklearn.utils.validation import check_is_fitted

from .model import SVMModel, signed_log1p

__all__ = ["TextClassifier"]


class TextClassifier(ClassifierMixin, BaseEstimator):
    """RBF SVM on log-compressed, standardised DWT-moment features (label 1 = text).

    The pipeline is ``signed_log1p`` -> ``StandardScaler`` -> ``SVC(kernel="rbf")``.

    Parameters
    ----------
    C : float
        SVM regularisation.
    gamma : float or {"scale"}
        RBF width on the standardised features.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = np.r_[rng.normal(0, 1, (20, 9)), rng.normal(3, 1, (20, 9))]
    >>> y = np.r_[np.zeros(20), np.ones(20)].astype(int)
    >>> clf = TextClassifier(C=1.0).fit(X, y)
    >>> float(clf.score(X, y))
    1.0
    """

    def __init__(self, C=1.0, gamma="scale"):
        self.C = C
        self.gamma = gamma

    def fit(self, X, y):
        X = np.asarray(X, np.float64)
        y = np.asarray(y)
        self.pipeline_ = Pipeline(
            [
                ("log", FunctionTransformer(signed_log1p)),
                ("scale", StandardScaler()),
                ("svm", SVC(kernel="rbf", C=self.C, gamma=self.gamma)),
            ]
        ).fit(X, y)
        self.classes_ = self.pipeline_.classes_
        self.n_features_in_ = X.shape[1]
        return self

    def decision_function(self, X):
        check_is_fitted(self, "pipeline_")
        return self.pipeline_.decision_function(np.asarray(X, np.float64))

    def predict(self, X):
        check_is_fitted(self, "pipeline_")
        return self.pipeline_.predict(np.asarray(X, np.float64))

    def to_model(self, metadata: "dict | None" = None) -> "SVMModel":
        """The fitted pipeline as a runtime :class:`SVMModel`."""
        check_is_fitted(self, "pipeline_")
        if list(self.classes_) != [0, 1]:
            raise ValueError(f"TextClassifier must be fitted on labels 0/1, got classes {list(self.classes_)}")
        scaler, svm = self.pipeline_.named_steps["scale"], self.pipeline_.named_steps["svm"]
        return SVMModel(
            scaler_mean=scaler.mean_,
            scaler_scale=scaler.scale_,
            support_vectors=svm.support_vectors_,
            dual_coef=svm.dual_coef_[0],
            intercept=float(svm.intercept_[0]),
            gamma=float(svm._gamma),
            metadata=dict(metadata or {}),
        )
