"""Read and write any artifact by its storage class."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ._io import atomic_write
from .artifacts import ArtifactType, get_artifact
from .errors import SchemaError
from .frames import FrameHeader, read_raw_frame, write_raw_frame
from .manifest import NightManifest, read_manifest, write_manifest
from .tables import read_table, write_table

__all__ = ["read_artifact", "write_artifact"]


def read_artifact(artifact: ArtifactType | str, path: str | os.PathLike) -> Any:
    """Parquet -> pyarrow.Table; FITS -> (image, FrameHeader); TOML -> manifest; text -> str;
    binary -> bytes."""
    art = artifact if isinstance(artifact, ArtifactType) else get_artifact(artifact)
    if art.storage == "parquet":
        return read_table(art, path)
    if art.storage == "fits":
        return read_raw_frame(path)
    if art.storage == "toml":
        return read_manifest(path)
    if art.storage == "binary":
        try:
            return Path(path).read_bytes()
        except FileNotFoundError:
            raise SchemaError(art.name, path, "file not found") from None
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SchemaError(art.name, path, "file not found") from None
    except UnicodeDecodeError as exc:
        raise SchemaError(art.name, path, f"not UTF-8 text: {exc}") from None


def write_artifact(artifact: ArtifactType | str, data: Any, path: str | os.PathLike, *,
                   durable: bool = True) -> Path:
    """Validate and write atomically; the inverse of :func:`read_artifact`. With
    ``durable=False`` the caller makes it durable later (:func:`~schemas._io.sync_files`)."""
    art = artifact if isinstance(artifact, ArtifactType) else get_artifact(artifact)
    if art.storage == "parquet":
        return write_table(art, data, path, durable=durable)
    if art.storage == "fits":
        image, header = data
        if not isinstance(header, FrameHeader):
            raise SchemaError(art.name, path, "FITS data must be (image, FrameHeader)")
        return write_raw_frame(path, image, header)
    if art.storage == "toml":
        if not isinstance(data, NightManifest):
            raise SchemaError(art.name, path, "TOML data must be a NightManifest")
        return write_manifest(path, data)
    if art.storage == "binary":
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise SchemaError(art.name, path, "binary data must be bytes")
        with atomic_write(path, "wb", durable=durable) as fh:
            fh.write(data)
        return Path(path)
    if not isinstance(data, str):
        raise SchemaError(art.name, path, "text data must be str")
    with atomic_write(path, "w", durable=durable) as fh:
        fh.write(data)
    return Path(path)
