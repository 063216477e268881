"""Errors of the data contract: each names the artifact, the file and what is wrong."""

from __future__ import annotations

import os

__all__ = ["ContractError", "SchemaError", "FrameError", "ManifestError", "IdError", "CatalogError"]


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


class CatalogError(ContractError):
    """A star table or catalog file is missing, unreadable or holds bad data.

    A :class:`schemas.errors.ContractError`, hence a ``ValueError``: the ``skyrange`` CLI
    reports it as an error, not a crash.

    The message reads ``"<file>: <problem>"``, e.g. ``"stars.csv: missing column 'dec_s'"``.

    Parameters
    ----------
    path : str or os.PathLike
        The file at fault.
    problem : str
        What is wrong, naming the column (and line) where there is one.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
