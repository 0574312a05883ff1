"""Exception hierarchy: every user-facing failure is a CalibraError with expected/found/where."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "CalibraError",
    "ClaimError",
    "DatasetError",
    "EpisodeError",
    "FormatNotRecognizedError",
    "MissingDependencyError",
    "OptionError",
    "SchemaError",
]


class CalibraError(Exception):
    """Base class; the CLI catches this (and only this) and exits with code 2."""


class DatasetError(CalibraError):
    """A dataset cannot be read as declared."""

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        super().__init__(message)
        self.path = None if path is None else Path(path)


class FormatNotRecognizedError(DatasetError):
    """No adapter accepts the path; the message lists what was found."""


class SchemaError(DatasetError):
    """A column or key is missing, or has the wrong dtype or shape."""


class EpisodeError(CalibraError):
    """One episode breaks an EpisodeBatch invariant."""

    def __init__(self, message: str, *, episode_index: int | None = None) -> None:
        super().__init__(message)
        self.episode_index = episode_index


class ClaimError(CalibraError):
    """A claim file is malformed or names an unknown metric."""

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        super().__init__(message)
        self.path = None if path is None else Path(path)


class OptionError(CalibraError, ValueError):
    """An option value is out of range."""


class MissingDependencyError(CalibraError, ImportError):
    """A needed optional package is absent; the message gives the pip command."""
