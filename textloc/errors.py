"""The exceptions textloc raises at its API boundary.

Every error is a :class:`TextlocError`, and also the built-in exception a
caller would expect (``ValueError`` for a bad value, ``TypeError`` for a
wrong type, ``OSError`` for a file that cannot be read), so code written
against the built-ins keeps working::

    TextlocError(Exception)
    ├── ImageError(TextlocError, ValueError)       the image is unusable
    │   ├── ImageTypeError(ImageError, TypeError)  not an ndarray, or an unsupported dtype
    │   ├── ImageTooLargeError(ImageError)          more pixels than allowed (checked before decoding)
    │   └── ImageFileError(ImageError, OSError)    a file that is missing, not a regular file,
    │                                               unreadable, empty, corrupt, truncated or in an
    │                                               unsupported format
    ├── ModelError(TextlocError, ValueError)       a model file is missing, unreadable, tampered,
    │                                               not numeric data, or incompatible
    └── ConfigError(TextlocError, ValueError)      an invalid :class:`textloc.Config` parameter

Messages name the argument (or file), what was received and what is
accepted, e.g. ``image must be a uint8 array of shape (H, W) grey, ... got
float32 array of shape (2, 3)``.

Examples
--------
>>> from textloc.errors import ImageTypeError, TextlocError
>>> issubclass(ImageTypeError, TextlocError) and issubclass(ImageTypeError, TypeError)
True
"""

from __future__ import annotations

__all__ = ["TextlocError", "ImageError", "ImageTypeError", "ImageTooLargeError", "ImageFileError", "ModelError",
           "ConfigError"]


class TextlocError(Exception):
    """Base class of every error textloc raises on purpose."""


class ImageError(TextlocError, ValueError):
    """An input image (array or file) that cannot be used: bad shape, empty, too large, undecodable."""


class ImageTypeError(ImageError, TypeError):
    """An input image of the wrong type: not a ``numpy.ndarray``, or a dtype other than ``uint8``."""


class ImageTooLargeError(ImageError):
    """An image with more pixels than the limit (for files: read from the header, before decoding)."""


class ImageFileError(ImageError, OSError):
    """An image file that cannot be read or decoded (missing, a directory, empty, corrupt, unsupported)."""


class ModelError(TextlocError, ValueError):
    """A model file is missing, unreadable, truncated, tampered or incompatible."""


class ConfigError(TextlocError, ValueError):
    """An invalid :class:`textloc.Config` parameter."""
