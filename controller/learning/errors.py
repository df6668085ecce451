"""Errors of the learning package (all under :mod:`hal.errors`' tree)."""

from __future__ import annotations

from hal.errors import ConfigError, StrataError


class LearningConfigError(ConfigError):
    """A learning setting is unknown, of the wrong type or out of range."""


class HierarchyFileError(ConfigError):
    """A saved hierarchy file is missing, truncated, foreign or inconsistent."""


class HierarchyWriteError(HierarchyFileError, OSError):
    """A hierarchy file could not be written (missing folder, a directory, a full disk)."""


class LearningError(StrataError, ValueError):
    """Learning was asked something it cannot do (bad shapes, empty layer, ...)."""
