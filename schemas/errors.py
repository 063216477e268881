"""Errors of the data contract: each names the artifact, the file and what is wrong."""

from __future__ import annotations

__all__ = ["ContractError", "SchemaError", "FrameError", "ManifestError", "IdError"]


class ContractError(ValueError):
    """Base class: data that breaks the skyrange data contract."""


class SchemaError(ContractError):
    """A table or image artifact does not match its declared schema.

    The message names the artifact type, the file and the column or keyword at fault.
    """

    def __init__(self, artifact: str, path: object, problem: str):
        self.artifact = artifact
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{artifact}: {path}: {problem}")


class FrameError(SchemaError):
    """A raw frame breaks the raw frame contract (DESIGN.md)."""

    def __init__(self, path: object, problem: str):
        super().__init__("raw_frame", path, problem)


class ManifestError(ContractError):
    """A night manifest (night.toml) is missing, unreadable or invalid."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"night manifest {path}: {problem}")


class IdError(ContractError):
    """An id (night, station, frame, region, ...) is not a safe slug."""
