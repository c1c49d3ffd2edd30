"""Input images: validation, grey conversion and resizing."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["to_gray", "resize_to", "fit_max_side"]

ACCEPTED = "a uint8 array of shape (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA"


def to_gray(image, name: str = "image") -> np.ndarray:
    """Return the C-contiguous uint8 grey image of ``image`` or raise.

    Examples
    --------
    >>> to_gray(np.zeros((2, 3, 3), np.uint8)).shape
    (2, 3)
    >>> to_gray(np.zeros((2, 3), np.float32))
    Traceback (most recent call last):
    ...
    TypeError: image must be a uint8 array of shape (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, got float32 array of shape (2, 3)
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name} must be {ACCEPTED}, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"{name} must be {ACCEPTED}, got {image.dtype} array of shape {image.shape}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2GRAY)
    elif image.ndim == 3 and image.shape[2] == 4:
        gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGRA2GRAY)
    else:
        raise ValueError(f"{name} must be {ACCEPTED}, got uint8 array of shape {image.shape}")
    if gray.shape[0] < 1 or gray.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {image.shape}")
    return np.ascontiguousarray(gray)


def resize_to(gray: np.ndarray, width: int, height: int) -> np.ndarray:
    """Area-average resize (identity when the size is unchanged)."""
    if gray.shape[1] == width and gray.shape[0] == height:
        return gray
    return cv2.resize(gray, (width, height), interpolation=cv2.INTER_AREA)


def fit_max_side(gray: np.ndarray, max_side: "int | None") -> np.ndarray:
    """Downscale so that the longest side is at most ``max_side`` (never upscales)."""
    h, w = gray.shape
    if max_side is None or max(h, w) <= max_side:
        return gray
    s = max_side / max(h, w)
    return resize_to(gray, max(1, round(w * s)), max(1, round(h * s)))
