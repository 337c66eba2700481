"""Typed errors. Every error that comes from bad input names the file, line or argument."""

from __future__ import annotations

from pathlib import Path


class EcnnError(Exception):
    """Base class of every error ecnn raises on purpose."""


class DataError(EcnnError):
    """A data file is missing, unreadable or malformed.

    ``path`` and ``line`` (1-based) say where; both appear in the message.
    """

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.path = None if path is None else Path(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = f"{self.path}:{line}: " if line is not None else f"{self.path}: "
        super().__init__(where + message)


class LabelError(DataError):
    """A grasp label file (cpos/cneg/grasps.txt) has a malformed or empty line."""


class ImageError(DataError):
    """An image or depth map has the wrong size, channel count or invalid values."""


class FormatError(DataError):
    """A dataset folder is not in the expected format, or has an unknown format version."""


class ConfigError(EcnnError, ValueError):
    """A command-line argument or function argument is invalid; the message names it."""


class WeightsError(EcnnError):
    """Weights do not fit the architecture, or a weight file is malformed."""


class UnsafePickleError(WeightsError):
    """A pickle asked for a class or function outside the allowed set; nothing was executed."""


class CacheError(EcnnError):
    """An expert-output cache does not match the dataset, the experts or the grasps asked for."""


class OverlapError(ConfigError):
    """A test set shares objects with a model's training or validation objects (a leak)."""
