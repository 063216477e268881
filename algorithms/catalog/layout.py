"""Writing a local star catalog file: the banded Parquet layout (Sec. 4.2).

The layout, which :class:`~algorithms.catalog.local.LocalCatalog` reads a region of:

- rows are sorted by declination band (``band_deg`` wide, 1 deg by default), then by RA within
  the band, then by ``star_id``;
- each row group lies inside one band and holds at most ``max_rows_per_group`` consecutive rows
  of it, so its min/max statistics on ``dec_deg`` and ``ra_deg`` are a tight box.

Inputs: a table in the catalog columns (schema ``star_catalog`` of :mod:`schemas.definitions`).
Outputs: the Parquet file, written atomically.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from schemas import atomic_write
from schemas.definitions import STAR_CATALOG
from schemas.errors import CatalogError

__all__ = ["COLUMNS", "COORD_COLUMNS", "DEFAULT_BAND_DEG", "DEFAULT_MAX_ROWS_PER_GROUP",
           "FORMAT_VERSION", "META_KEY", "PM_COLUMNS", "SCHEMA", "band_layout",
           "conform_catalog", "write_catalog"]

#: Arrow schema of a local catalog file (owned by :mod:`schemas.definitions`).
SCHEMA: pa.Schema = STAR_CATALOG.schema
COLUMNS: tuple[str, ...] = tuple(SCHEMA.names)
DEFAULT_BAND_DEG = 1.0
DEFAULT_MAX_ROWS_PER_GROUP = 8192
META_KEY = b"skyrange.catalog"
FORMAT_VERSION = 1
_WRITE_OPTIONS = dict(compression="zstd", compression_level=3, use_dictionary=["catalog"],
                      write_statistics=True)
COORD_COLUMNS = ("ra_deg", "dec_deg", "epoch_jyear")
PM_COLUMNS = ("pm_ra_cosdec_mas_yr", "pm_dec_mas_yr")


def band_layout(ra_deg, dec_deg, star_id, band_deg: float = DEFAULT_BAND_DEG,
                max_rows_per_group: int = DEFAULT_MAX_ROWS_PER_GROUP
                ) -> tuple[np.ndarray, np.ndarray]:
    """Row order and row-group boundaries of the banded layout.

    Returns
    -------
    order : numpy.ndarray of int
        Permutation sorting the rows by (dec band, ra, star_id).
    bounds : numpy.ndarray of int, shape (n_groups + 1,)
        Row group k holds sorted rows ``bounds[k]:bounds[k + 1]``; no group crosses a band and
        a band of m rows is cut into ``ceil(m / max_rows_per_group)`` groups of equal size.
    """
    if not band_deg > 0 or not max_rows_per_group >= 1:
        raise ValueError("band_deg must be > 0 and max_rows_per_group >= 1")
    dec = np.asarray(dec_deg, dtype=float)
    ra = np.asarray(ra_deg, dtype=float)
    n_bands = math.ceil(180.0 / band_deg)
    band = np.clip(np.floor((dec + 90.0) / band_deg), 0, n_bands - 1).astype(
        np.int16 if n_bands < 2**15 else np.int64)  # int16: numpy's fast radix sort
    # == np.lexsort((star_id, ra, band)), done as a sort by RA whose (rare) runs of equal RA
    # are put in star_id order, then a stable sort by band: about 3x faster on 10 M rows.
    order = np.argsort(ra, kind="stable")
    tied = np.diff(ra[order]) == 0
    if tied.any():
        run = np.flatnonzero(np.r_[tied, False] | np.r_[False, tied])
        sub = order[run]
        order[run] = sub[np.lexsort((np.asarray(star_id)[sub], ra[sub]))]
    order = order[np.argsort(band[order], kind="stable")]
    bounds = [0]
    if dec.size:
        edges = np.flatnonzero(np.diff(band[order])) + 1
        for start, stop in zip(np.r_[0, edges], np.r_[edges, dec.size], strict=True):
            pieces = math.ceil((stop - start) / max_rows_per_group)
            cuts = start + ((stop - start) * np.arange(1, pieces + 1)) // pieces
            bounds.extend(int(c) for c in cuts)
    return order, np.asarray(bounds, dtype=np.int64)


def _first_bad(path, column: str, bad: np.ndarray, what: str) -> CatalogError:
    k = int(np.flatnonzero(bad)[0])
    return CatalogError(path, f"column {column!r} has {int(bad.sum())} {what} "
                              f"(first at row {k})")


def conform_catalog(data: pd.DataFrame | pa.Table, path: str | os.PathLike = "<memory>"
                    ) -> pa.Table:
    """Check and cast ``data`` to :data:`SCHEMA`; extra columns are dropped.

    RA is reduced into [0, 360); missing proper motions (NaN) become nulls.

    Raises
    ------
    CatalogError
        A missing column, a value that does not fit the column's type, a missing or NaN
        coordinate or epoch, a declination outside [-90, 90], a duplicate ``star_id``.
        The message names ``path`` and the column.
    """
    if isinstance(data, pd.DataFrame):
        names = [str(c) for c in data.columns]
    elif isinstance(data, pa.Table):
        names = data.column_names
    else:
        raise TypeError(f"expected a pandas DataFrame or a pyarrow Table, got {type(data)}")
    for name in COLUMNS:
        if name not in names:
            raise CatalogError(path, f"missing column {name!r}")
    arrays = []
    for fld in SCHEMA:
        raw = data[fld.name]
        try:
            arr = (pa.array(raw, from_pandas=True) if isinstance(data, pd.DataFrame)
                   else raw.combine_chunks())
            arr = arr.cast(fld.type, safe=pa.types.is_integer(fld.type))
        except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError) as exc:
            raise CatalogError(path, f"column {fld.name!r} cannot be stored as {fld.type}: "
                                     f"{exc}") from None
        if fld.name in PM_COLUMNS or fld.name == "mag":
            values = arr.to_numpy(zero_copy_only=False).astype(np.float32)
            arr = pa.array(values, mask=np.isnan(values) if fld.nullable else None)
        elif not fld.nullable and arr.null_count:
            raise _first_bad(path, fld.name, arr.is_null().to_numpy(zero_copy_only=False),
                             "missing (null or NaN) values")
        if fld.name in COORD_COLUMNS:
            values = arr.to_numpy()
            if not np.isfinite(values).all():
                raise _first_bad(path, fld.name, ~np.isfinite(values), "NaN or infinite values")
            if fld.name == "dec_deg" and (np.abs(values) > 90).any():
                raise _first_bad(path, fld.name, np.abs(values) > 90, "values outside [-90, 90]")
            if fld.name == "ra_deg":
                arr = pa.array(np.mod(values, 360.0) % 360.0)  # % twice: -1e-17 -> 0, not 360
        arrays.append(arr)
    table = pa.Table.from_arrays(arrays, schema=SCHEMA)
    ids = np.sort(table["star_id"].to_numpy())
    dup = ids[1:] == ids[:-1]
    if dup.any():
        raise CatalogError(path, f"column 'star_id' has duplicate value {ids[1:][dup][0]}")
    return table


def write_catalog(data: pd.DataFrame | pa.Table, path: str | os.PathLike,
                  band_deg: float = DEFAULT_BAND_DEG,
                  max_rows_per_group: int = DEFAULT_MAX_ROWS_PER_GROUP) -> Path:
    """Write a local catalog file in the banded layout, atomically.

    Parameters
    ----------
    data : pandas.DataFrame or pyarrow.Table
        The :data:`COLUMNS` (extra columns are dropped), checked by :func:`conform_catalog`.
    path : str or os.PathLike
        Parquet file to (over)write.
    band_deg : float
        Width of the declination bands.
    max_rows_per_group : int
        Largest row group; bands are cut into equal groups no larger than this.

    Returns
    -------
    pathlib.Path
    """
    table = conform_catalog(data, path)
    order, bounds = band_layout(table["ra_deg"].to_numpy(), table["dec_deg"].to_numpy(),
                                table["star_id"].to_numpy(), band_deg, max_rows_per_group)
    table = table.take(pa.array(order))
    layout = {"format_version": FORMAT_VERSION, "band_deg": band_deg,
              "max_rows_per_group": max_rows_per_group,
              "sorted_by": ["dec_band", "ra_deg", "star_id"]}
    schema = SCHEMA.with_metadata({META_KEY: json.dumps(layout, sort_keys=True).encode()})
    table = table.replace_schema_metadata(schema.metadata)
    with atomic_write(path, "wb") as fh, pq.ParquetWriter(fh, schema, **_WRITE_OPTIONS) as w:
        for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
            w.write_table(table.slice(start, stop - start), row_group_size=int(stop - start))
    return Path(path)
