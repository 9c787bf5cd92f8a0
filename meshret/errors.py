"""The ``MeshretError`` family: every error a user can cause names the file or key and what was expected."""

from __future__ import annotations


class MeshretError(Exception):
    """Base class of all errors raised by meshret on bad input."""


class FileFormatError(MeshretError, ValueError):
    """A file could not be read: it names the file, the position and what was expected."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class JointMappingError(MeshretError, KeyError):
    """A rig cannot be mapped onto the canonical 22-joint skeleton."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


class ConfigError(MeshretError, KeyError):
    """A recipe key or component name is wrong; the message gives the key path and near misses."""

    def __str__(self) -> str:
        return str(self.args[0])


class InvalidValueError(MeshretError, ValueError):
    """A tensor holds values it must not (NaN, infinities, wrong shape)."""


class CheckpointError(MeshretError, ValueError):
    """A checkpoint cannot be used (another version, missing keys)."""


class OptionalDependencyError(MeshretError, ImportError):
    """An optional extra (for example ``meshret[fbx]``) is needed and missing."""
