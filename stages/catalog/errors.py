"""Errors of the catalog stage: each message starts with the file at fault
(:class:`schemas.errors.CatalogError`, also raised by the star-table readers below the
stages)."""

from __future__ import annotations

from schemas.errors import CatalogError

__all__ = ["CatalogError"]
