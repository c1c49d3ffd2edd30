"""tikernels: Taichi CPU kernels for textloc, each with a plain reference.

Importing this package does not import or start Taichi; the first kernel call
(or :func:`init`) does.  Every launch is serialised by one lock, so the
functions may be called from many threads.  The references that define what
each kernel returns are in :mod:`tikernels.reference`.
"""

from ._runtime import RuntimeInfo, init, is_initialized, runtime_info
from ._process import ForkedRuntimeError, RuntimeSettingError, env_settings as check_environment, forked
from ._wavelet import dwt_moments, haar_dwt
from ._labeling import label
from ._morphology import absdiff, box_filter, closing, dilate, erode, opening, threshold
from ._candidates import MAX_SEGMENTS, PackedMask, candidate_map, candidate_regions
from ._stroke import STROKE_STATS, stroke_stats

__all__ = ["RuntimeInfo", "init", "is_initialized", "runtime_info", "check_environment", "forked",
           "ForkedRuntimeError", "RuntimeSettingError", "haar_dwt", "dwt_moments", "label"]
__all__ += ["erode", "dilate", "opening", "closing", "box_filter", "absdiff", "threshold", "candidate_map",
            "candidate_regions", "MAX_SEGMENTS", "PackedMask", "stroke_stats", "STROKE_STATS"]
