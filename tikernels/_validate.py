"""Argument checks shared by every kernel wrapper.

Kernels take C-contiguous ``uint8`` 2-D arrays.  Anything else is converted
when the conversion is lossless (bool, other integer or float dtypes whose
values are whole numbers in 0..255, non-contiguous views) and refused
otherwise with an error that names the argument, what was received and what
is accepted.  Images wider than ``MAX_WIDTH`` are refused: the kernels pack
the width into a 20-bit field, and a wider image used to give wrong results
silently.  A bad argument must never reach a kernel: some Taichi failures
abort the whole process.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["as_u8_image", "as_ksize", "as_int", "MAX_WIDTH"]

_ACCEPTED = "a 2-D (H, W) uint8 array, or an array losslessly convertible to uint8"

#: Widest image the kernels take: they pack the row width into a 20-bit field of one
#: int64 kernel argument, and pad rows to a multiple of 64 pixels.
MAX_WIDTH = (1 << 20) - 64


def as_u8_image(image, name: str = "image") -> np.ndarray:
    """Return ``image`` as a C-contiguous 2-D uint8 array or raise.

    Examples
    --------
    >>> as_u8_image(np.array([[0, 255]], dtype=np.int64)).dtype
    dtype('uint8')
    >>> as_u8_image(np.zeros((2, 2, 3), np.uint8))
    Traceback (most recent call last):
    ...
    ValueError: image must be a 2-D array (H, W), got shape (2, 2, 3)
    """
    if not isinstance(image, np.ndarray):
        if image is None or isinstance(image, (str, bytes, numbers.Number)):
            raise TypeError(f"{name} must be {_ACCEPTED}, got {type(image).__name__}")
        try:
            image = np.asarray(image)
        except Exception as exc:  # ragged lists and the like
            raise TypeError(f"{name} must be {_ACCEPTED}, got {type(image).__name__}") from exc
    if image.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (H, W), got shape {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {image.shape}")
    if image.shape[1] > MAX_WIDTH:
        raise ValueError(f"{name} is too wide, got shape {image.shape}; the width must be <= {MAX_WIDTH}")
    dt = image.dtype
    if dt == np.uint8:
        return np.ascontiguousarray(image)
    if dt == np.bool_:
        return np.ascontiguousarray(image, dtype=np.uint8)
    if np.issubdtype(dt, np.integer) or np.issubdtype(dt, np.floating):
        lo, hi = image.min(), image.max()
        lossless = lo >= 0 and hi <= 255
        if lossless and np.issubdtype(dt, np.floating):
            lossless = bool(np.all(np.floor(image) == image))
        if lossless:
            return np.ascontiguousarray(image, dtype=np.uint8)
        raise TypeError(
            f"{name} has dtype {dt} with values that do not fit uint8 losslessly "
            f"(min {lo}, max {hi}); expected {_ACCEPTED}"
        )
    raise TypeError(f"{name} has unsupported dtype {dt}; expected {_ACCEPTED}")


def _is_int(value) -> bool:
    """An integer that is not a bool (``type(v) is int`` first: the common case, without the slow ABC check)."""
    return type(value) is int or (not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Integral))


def as_int(value, name: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """Return ``value`` as a Python int in ``[lo, hi]`` or raise (bools are refused)."""
    if not _is_int(value):
        raise TypeError(f"{name} must be an int, got {value!r}")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        raise ValueError(f"{name} must be in {rng}, got {value}")
    return value


def as_ksize(ksize, name: str = "ksize", *, max_side: int = 255) -> tuple[int, int]:
    """Return a structuring-element size ``(rows, cols)`` of two ints in ``[1, max_side]``.

    Examples
    --------
    >>> as_ksize((3, 4))
    (3, 4)
    >>> as_ksize((0, 4))
    Traceback (most recent call last):
    ...
    ValueError: ksize must be (rows, cols) with each in [1, 255], got (0, 4)
    """
    try:
        rows, cols = ksize
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair (rows, cols) of ints, got {ksize!r}") from None
    for v in (rows, cols):
        if not _is_int(v):
            raise TypeError(f"{name} must be a pair (rows, cols) of ints, got {ksize!r}")
    rows, cols = int(rows), int(cols)
    if not (1 <= rows <= max_side and 1 <= cols <= max_side):
        raise ValueError(f"{name} must be (rows, cols) with each in [1, {max_side}], got {ksize!r}")
    return rows, cols
