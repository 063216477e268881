"""Errors of the catalog stage: each message starts with the file at fault."""

from __future__ import annotations

import os

from schemas.errors import ContractError

__all__ = ["CatalogError"]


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
