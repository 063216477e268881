"""Artifact types: what each stage reads and writes, its storage, dimensions and schema.

An artifact type is the unit of the data contract (like a dataset type in LSST's butler): a
name, a storage (Parquet table, FITS image, TOML, text, opaque binary), the dimensions it varies
over, an Arrow schema for tables, and a path template relative to the archive root. Stages name
artifact types; only :mod:`schemas.archive` turns them into paths.
"""

from __future__ import annotations

import string
from dataclasses import dataclass, field

import pyarrow as pa

from .errors import ContractError

__all__ = [
    "DIMENSIONS",
    "ArtifactType",
    "ARTIFACTS",
    "register",
    "get_artifact",
    "UTC_TS",
]

#: The dimensions an artifact can vary over, in path order. ``ext`` is the file extension of a
#: binary artifact (lower case, no dot: ``jpg``, ``cr2``), recorded in its data id. ``track``
#: is a track id of the ``tracks`` table (one object, one pass: ``T0001``).
DIMENSIONS = ("night", "station", "frame", "pair", "region", "object", "track", "ext")

#: ``binary``: opaque bytes kept as they came (a camera's original file); the type's
#: dimensions include ``ext`` and its template ends with ``.{ext}``.
STORAGES = ("parquet", "fits", "toml", "text", "binary")

#: Every time column: UTC, nanoseconds (DESIGN.md conventions).
UTC_TS = pa.timestamp("ns", tz="UTC")


@dataclass(frozen=True)
class ArtifactType:
    """Declaration of one artifact type.

    Parameters
    ----------
    name : str
        Unique name, used by stages in their connections.
    storage : {"parquet", "fits", "toml", "text", "binary"}
    dimensions : tuple of str
        Subset of :data:`DIMENSIONS`; every one appears in ``template``.
    template : str
        Path relative to the archive root, with ``{dimension}`` fields.
    doc : str
        One line: what the artifact holds.
    schema : pyarrow.Schema, optional
        Required for Parquet tables; names carry units where not obvious.
    sort_by : tuple of str
        Columns a writer sorts by, so reruns write byte-identical files.
    """

    name: str
    storage: str
    dimensions: tuple[str, ...]
    template: str
    doc: str
    schema: pa.Schema | None = None
    sort_by: tuple[str, ...] = ()
    fits_keywords: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.storage not in STORAGES:
            raise ContractError(
                f"artifact {self.name}: storage {self.storage!r} not in {STORAGES}")
        unknown = set(self.dimensions) - set(DIMENSIONS)
        if unknown:
            raise ContractError(f"artifact {self.name}: unknown dimensions {sorted(unknown)}")
        fields = {f for _, f, _, _ in string.Formatter().parse(self.template) if f}
        if fields != set(self.dimensions):
            raise ContractError(
                f"artifact {self.name}: template {self.template!r} uses {sorted(fields)} "
                f"but the dimensions are {list(self.dimensions)}"
            )
        if self.storage == "binary" and not self.template.endswith(".{ext}"):
            raise ContractError(f"artifact {self.name}: a binary artifact's template ends "
                                f"with '.{{ext}}' (the extension is recorded), got "
                                f"{self.template!r}")
        if self.storage == "parquet":
            if self.schema is None:
                raise ContractError(f"artifact {self.name}: a Parquet artifact needs a schema")
            missing = [c for c in self.sort_by if c not in self.schema.names]
            if missing:
                raise ContractError(
                    f"artifact {self.name}: sort_by columns {missing} not in schema")


ARTIFACTS: dict[str, ArtifactType] = {}


def register(artifact: ArtifactType) -> ArtifactType:
    """Add an artifact type to the registry (names are unique)."""
    if artifact.name in ARTIFACTS and ARTIFACTS[artifact.name] != artifact:
        raise ContractError(f"artifact type {artifact.name!r} is already registered differently")
    ARTIFACTS[artifact.name] = artifact
    return artifact


def get_artifact(name: str) -> ArtifactType:
    """Look up an artifact type by name, with a hint listing the known names."""
    try:
        return ARTIFACTS[name]
    except KeyError:
        raise ContractError(
            f"unknown artifact type {name!r}; known: {', '.join(sorted(ARTIFACTS))}"
        ) from None
