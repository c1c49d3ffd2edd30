"""The 9 texture features of a candidate (paper §III-B, eqs. 10-12).

One-level Haar DWT of the grey image at the candidate's scale; inside the
candidate's box, the mean (eq. 10), the 2nd central moment (eq. 11) and the
3rd central moment (eq. 12) of the signed coefficients of each detail
sub-band LH, HL and HH.  Computed by ``tikernels.dwt_moments`` (one launch
for all boxes of an image level); the definition is
``tikernels.reference.dwt_moments`` (PyWavelets + NumPy).

The order is fixed by :data:`FEATURE_NAMES`; :data:`FEATURE_VERSION` is
stored in model files so a model trained on other features is refused.
"""

from __future__ import annotations

__all__ = ["FEATURE_NAMES", "FEATURE_VERSION", "N_FEATURES"]

FEATURE_NAMES = tuple(f"{band}_{stat}" for band in ("LH", "HL", "HH") for stat in ("mean", "m2", "m3"))
N_FEATURES = len(FEATURE_NAMES)
#: Bumped whenever the feature definition changes.
FEATURE_VERSION = 1
