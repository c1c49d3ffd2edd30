"""The kernel calls the localizer makes, from Taichi or from the references.

``TAICHI`` (the default) runs :mod:`tikernels`; ``REFERENCE`` runs the same
steps as OpenCV / NumPy / PyWavelets calls (:mod:`tikernels.reference`) and
exists for comparison: ``bench/speed/pipeline.py`` times the two on the same images
and the tests check that they give the same regions.
"""

from __future__ import annotations

import functools
import types

__all__ = ["get_ops", "BACKENDS"]

BACKENDS = ("taichi", "reference")


def get_ops(backend: str):
    """A namespace with ``candidate_map``, ``candidate_regions``, ``label``, ``dwt_moments`` and ``stroke_stats``
    for ``backend``."""
    if backend == "taichi":
        import tikernels as k

        # masks as the kernel makes them, one bit per pixel (tikernels.PackedMask): the polygons
        # unpack only their crops
        regions = functools.partial(k.candidate_regions, packed=True)
    elif backend == "reference":
        from tikernels import reference as k

        regions = k.candidate_regions
    else:
        raise ValueError(f"unsupported backend, got {backend!r} (accepted: {', '.join(map(repr, BACKENDS))})")
    return types.SimpleNamespace(name=backend, candidate_map=k.candidate_map, candidate_regions=regions,
                                 label=k.label, dwt_moments=k.dwt_moments, stroke_stats=k.stroke_stats)
