"""Parquet table artifacts: validated, sorted, atomic writes and validated reads."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ._io import atomic_write
from .artifacts import ArtifactType, get_artifact
from .errors import SchemaError

__all__ = ["write_table", "read_table", "conform_table"]

#: Fixed writer settings: the same table always gives the same bytes.
_WRITE_OPTIONS = dict(compression="zstd", compression_level=3, use_dictionary=False,
                      write_statistics=True, store_schema=False)


def _artifact(artifact: ArtifactType | str) -> ArtifactType:
    return artifact if isinstance(artifact, ArtifactType) else get_artifact(artifact)


def conform_table(artifact: ArtifactType | str, data: pd.DataFrame | pa.Table,
                  path: object = "<memory>") -> pa.Table:
    """Return ``data`` as an Arrow table with exactly the artifact's schema, sorted.

    Columns are cast to the declared types (a cast that would lose data is an error); a missing
    column or an extra one is an error naming the artifact, the file and the column.
    """
    art = _artifact(artifact)
    schema = art.schema
    assert schema is not None
    if isinstance(data, pd.DataFrame):
        data = data.reset_index(drop=True)
        columns = list(data.columns)
    else:
        columns = list(data.column_names)
    missing = [n for n in schema.names if n not in columns]
    if missing:
        raise SchemaError(art.name, path, f"missing column {missing[0]!r}"
                          + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    extra = [c for c in columns if c not in schema.names]
    if extra:
        raise SchemaError(art.name, path, f"unexpected column {extra[0]!r}")
    arrays = []
    for fld in schema:
        try:
            if isinstance(data, pd.DataFrame):
                # NaN stays NaN in float columns (a value: "not measured"); None/NaT is null.
                arr = pa.array(data[fld.name], type=fld.type,
                               from_pandas=not pa.types.is_floating(fld.type))
            else:
                arr = data.column(fld.name).cast(fld.type, safe=True)
        except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError,
                TypeError, ValueError) as exc:
            raise SchemaError(art.name, path, f"column {fld.name!r} cannot be stored as "
                                              f"{fld.type}: {exc}") from None
        if not fld.nullable and arr.null_count:
            raise SchemaError(art.name, path, f"column {fld.name!r} has {arr.null_count} nulls")
        arrays.append(arr)
    table = pa.Table.from_arrays(arrays, schema=schema)
    if art.sort_by and table.num_rows > 1:
        table = table.sort_by([(c, "ascending") for c in art.sort_by])
    return table


def write_table(artifact: ArtifactType | str, data: pd.DataFrame | pa.Table,
                path: str | os.PathLike, *, durable: bool = True) -> Path:
    """Validate ``data`` against the artifact's schema and write it atomically as Parquet
    (``durable=False``: without fsync, see :func:`~schemas._io.sync_files`)."""
    art = _artifact(artifact)
    table = conform_table(art, data, path)
    table = table.replace_schema_metadata({b"skyrange.artifact": art.name.encode()})
    with atomic_write(path, "wb", durable=durable) as fh:
        pq.write_table(table, fh, **_WRITE_OPTIONS)
    return Path(path)


def read_table(artifact: ArtifactType | str, path: str | os.PathLike,
               columns: list[str] | None = None) -> pa.Table:
    """Read a Parquet artifact and check it against its schema.

    Raises
    ------
    SchemaError
        The file is missing or unreadable, a declared column is missing, or has another type.
    """
    art = _artifact(artifact)
    assert art.schema is not None
    try:
        pf = pq.ParquetFile(path)
    except FileNotFoundError:
        raise SchemaError(art.name, path, "file not found") from None
    except (OSError, pa.ArrowInvalid) as exc:
        raise SchemaError(art.name, path, f"not a readable Parquet file: {exc}") from None
    file_schema = pf.schema_arrow
    for fld in art.schema:
        if fld.name not in file_schema.names:
            raise SchemaError(art.name, path, f"missing column {fld.name!r}")
        got = file_schema.field(fld.name).type
        if got != fld.type:
            raise SchemaError(art.name, path,
                              f"column {fld.name!r} has type {got}, expected {fld.type}")
    wanted = columns if columns is not None else art.schema.names
    unknown = [c for c in wanted if c not in art.schema.names]
    if unknown:
        raise SchemaError(art.name, path, f"no such column {unknown[0]!r} in the contract")
    try:
        return pf.read(columns=wanted)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SchemaError(art.name, path, f"corrupt Parquet data: {exc}") from None
