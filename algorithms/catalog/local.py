"""Local star catalog: one Parquet file, any size up to all-sky, fast region queries (Sec. 4.2).

The paper asks an online catalog for the stars of the field (magnitudes 9-12) and drops the
crowded ones. skyrange keeps a local file instead (schema ``star_catalog`` of
:mod:`schemas.definitions`) laid out so that a field query reads a few row groups only:

- rows are sorted by declination band (``band_deg`` wide, 1 deg by default), then by RA within
  the band, then by ``star_id``;
- each row group lies inside one band and holds at most ``max_rows_per_group`` consecutive rows
  of it, so its min/max statistics on ``dec_deg`` and ``ra_deg`` are a tight box;
- a query turns its region into a dec range and one or two RA ranges (RA wraps at 0/360, and a
  region touching a pole spans all RA), selects the row groups whose statistics overlap, reads
  only those (``ParquetFile.read_row_groups``) and filters the rows exactly.

Inputs: a catalog Parquet file written by :func:`write_catalog` (or by the importers).
Outputs: pandas DataFrames of the catalog columns, sorted by ``star_id``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.spatial import cKDTree

from geometry import angular_separation, radec_to_unit, unit_to_radec
from schemas._io import atomic_write
from schemas.definitions import STAR_CATALOG

from .errors import CatalogError

__all__ = [
    "COLUMNS",
    "DEFAULT_BAND_DEG",
    "DEFAULT_MAX_ROWS_PER_GROUP",
    "SCHEMA",
    "LocalCatalog",
    "QueryPlan",
    "apply_proper_motion",
    "band_layout",
    "box_bounds",
    "cone_bounds",
    "conform_catalog",
    "crowded_mask",
    "drop_crowded",
    "in_box",
    "write_catalog",
]

#: Arrow schema of a local catalog file (owned by :mod:`schemas.definitions`).
SCHEMA: pa.Schema = STAR_CATALOG.schema
COLUMNS: tuple[str, ...] = tuple(SCHEMA.names)
DEFAULT_BAND_DEG = 1.0
DEFAULT_MAX_ROWS_PER_GROUP = 8192

_MAS_PER_DEG = 3.6e6
_MAS_TO_RAD = math.radians(1.0 / _MAS_PER_DEG)
#: Upper bound of stellar proper motions (Barnard's star: 10.4 arcsec/yr), used to widen a
#: query when the file's proper motion statistics are unknown.
_PM_BOUND_MAS_YR = 10_500.0
_META_KEY = b"skyrange.catalog"
_FORMAT_VERSION = 1
_WRITE_OPTIONS = dict(compression="zstd", compression_level=3, use_dictionary=["catalog"],
                      write_statistics=True)
_COORD_COLUMNS = ("ra_deg", "dec_deg", "epoch_jyear")
_PM_COLUMNS = ("pm_ra_cosdec_mas_yr", "pm_dec_mas_yr")


# --------------------------------------------------------------------------------------------
# Pure functions
# --------------------------------------------------------------------------------------------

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


def in_box(ra_deg, dec_deg, ra0_deg: float, dec0_deg: float, width_deg: float,
           height_deg: float) -> np.ndarray:
    """Whether stars lie in the box centred on (ra0, dec0), sizes measured on the sky.

    A star is in when ``|dec - dec0| <= height / 2`` and ``|ra - ra0| cos(dec) <= width / 2``
    (RA difference wrapped to +/-180 deg): the box is ``width`` wide on the sky at every
    declination, so its RA extent grows as 1 / cos(dec) towards the poles, like a camera
    field's. Near a pole use a cone instead: the box is clipped at +/-90 deg.
    """
    dec = np.asarray(dec_deg, dtype=float)
    dra = np.abs((np.asarray(ra_deg, dtype=float) - ra0_deg + 180.0) % 360.0 - 180.0)
    return (np.abs(dec - dec0_deg) <= height_deg / 2.0) & (
        dra * np.cos(np.radians(dec)) <= width_deg / 2.0)


def apply_proper_motion(ra_deg, dec_deg, pm_ra_cosdec_mas_yr, pm_dec_mas_yr, dt_yr
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Move catalog positions by their proper motion over ``dt_yr`` Julian years.

    Linear motion in the tangent plane: ``u' = u + dt (pm_ra* e_ra + pm_dec e_dec)``,
    renormalised, with ``pm_ra*`` = pm in RA * cos(dec). No parallax, no radial velocity: the
    error grows as (pm dt)^2, under 0.2 arcsec for 10 arcsec/yr over 30 years and far less for
    Tycho-2 stars of magnitude 9-12. The tangent-plane form stays valid at the poles, where the
    plain ``ra += pm_ra* dt / cos(dec)`` does not. Stars with a NaN proper motion keep their
    position.
    """
    ra = np.radians(np.asarray(ra_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    pmr = np.asarray(pm_ra_cosdec_mas_yr, dtype=float)
    pmd = np.asarray(pm_dec_mas_yr, dtype=float)
    has_pm = np.isfinite(pmr) & np.isfinite(pmd)
    step = np.broadcast_to(np.asarray(dt_yr, dtype=float), ra.shape) * _MAS_TO_RAD
    sr, cr, sd, cd = np.sin(ra), np.cos(ra), np.sin(dec), np.cos(dec)
    e_ra = np.stack([-sr, cr, np.zeros_like(ra)], axis=-1)
    e_dec = np.stack([-sd * cr, -sd * sr, cd], axis=-1)
    disp = (np.where(has_pm, pmr, 0.0)[..., None] * e_ra
            + np.where(has_pm, pmd, 0.0)[..., None] * e_dec) * step[..., None]
    new_ra, new_dec = unit_to_radec(radec_to_unit(ra, dec) + disp)
    return (np.where(has_pm, np.degrees(new_ra), np.asarray(ra_deg, dtype=float)),
            np.where(has_pm, np.degrees(new_dec), np.asarray(dec_deg, dtype=float)))


def crowded_mask(ra_deg, dec_deg, min_sep_arcsec: float) -> np.ndarray:
    """True for every star that has a neighbour within ``min_sep_arcsec`` (both members)."""
    ra = np.radians(np.asarray(ra_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    crowded = np.zeros(ra.size, dtype=bool)
    if ra.size < 2 or min_sep_arcsec <= 0:
        return crowded
    chord = 2.0 * math.sin(math.radians(min_sep_arcsec / 3600.0) / 2.0)
    pairs = cKDTree(radec_to_unit(ra, dec)).query_pairs(chord, output_type="ndarray")
    crowded[pairs.ravel()] = True
    return crowded


def drop_crowded(df: pd.DataFrame, min_sep_arcsec: float) -> pd.DataFrame:
    """Remove the stars closer than ``min_sep_arcsec`` to another star (paper Sec. 4.2).

    Both members of a close pair go: either may be matched to the other's image and cause a
    false match. Rows keep their order and index.
    """
    return df.loc[~crowded_mask(df["ra_deg"], df["dec_deg"], min_sep_arcsec)]


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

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
        if fld.name in _PM_COLUMNS or fld.name == "mag":
            values = arr.to_numpy(zero_copy_only=False).astype(np.float32)
            arr = pa.array(values, mask=np.isnan(values) if fld.nullable else None)
        elif not fld.nullable and arr.null_count:
            raise _first_bad(path, fld.name, arr.is_null().to_numpy(zero_copy_only=False),
                             "missing (null or NaN) values")
        if fld.name in _COORD_COLUMNS:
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
    layout = {"format_version": _FORMAT_VERSION, "band_deg": band_deg,
              "max_rows_per_group": max_rows_per_group,
              "sorted_by": ["dec_band", "ra_deg", "star_id"]}
    schema = SCHEMA.with_metadata({_META_KEY: json.dumps(layout, sort_keys=True).encode()})
    table = table.replace_schema_metadata(schema.metadata)
    with atomic_write(path, "wb") as fh, pq.ParquetWriter(fh, schema, **_WRITE_OPTIONS) as w:
        for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
            w.write_table(table.slice(start, stop - start), row_group_size=int(stop - start))
    return Path(path)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class QueryPlan:
    """Which row groups a query reads, and the region it selected them for.

    Attributes
    ----------
    row_groups : tuple of int
        Indices of the row groups whose statistics overlap the region, ascending.
    total_row_groups : int
        Row groups in the file.
    dec_range : (float, float)
        Declination range searched (deg), widened by any proper-motion margin.
    ra_ranges : tuple of (float, float)
        RA ranges searched (deg, within [0, 360]); two when the region wraps RA 0/360.
    """

    row_groups: tuple[int, ...]
    total_row_groups: int
    dec_range: tuple[float, float]
    ra_ranges: tuple[tuple[float, float], ...]


def _ra_ranges(ra0: float, half_deg: float) -> tuple[tuple[float, float], ...]:
    if half_deg >= 180.0:
        return ((0.0, 360.0),)
    lo, hi = ra0 - half_deg, ra0 + half_deg
    if lo < 0.0:
        return ((0.0, hi), (lo + 360.0, 360.0))
    if hi > 360.0:
        return ((0.0, hi - 360.0), (lo, 360.0))
    return ((lo, hi),)


def box_bounds(ra_deg: float, dec_deg: float, width_deg: float, height_deg: float,
               margin_deg: float = 0.0
               ) -> tuple[float, float, tuple[tuple[float, float], ...]]:
    """Where to look for the stars of a box: ``(dec_lo, dec_hi, ra_ranges)`` (deg).

    Every position within ``margin_deg`` of the box (:func:`in_box`) has ``dec_lo <= dec <=
    dec_hi`` and an RA in one of ``ra_ranges`` (one or two ranges within [0, 360]: two when the
    box crosses RA 0/360, all RA when it reaches a pole). A superset: the exact test follows.
    ``margin_deg`` is how far proper motion may move a star (0: positions as they are).
    """
    dec_lo = max(dec_deg - height_deg / 2.0 - margin_deg, -90.0)
    dec_hi = min(dec_deg + height_deg / 2.0 + margin_deg, 90.0)
    cos_edge = math.cos(math.radians(max(abs(dec_lo), abs(dec_hi))))
    half = 180.0 if cos_edge <= 1e-12 else (width_deg / 2.0 + margin_deg) / cos_edge
    return dec_lo, dec_hi, _ra_ranges(ra_deg % 360.0, half)


def cone_bounds(ra_deg: float, dec_deg: float, radius_deg: float, margin_deg: float = 0.0
                ) -> tuple[float, float, tuple[tuple[float, float], ...]]:
    """Where to look for the stars of a cone: as :func:`box_bounds`."""
    r = radius_deg + margin_deg
    dec_lo, dec_hi = dec_deg - r, dec_deg + r
    if dec_hi >= 90.0 or dec_lo <= -90.0 or r >= 90.0:
        half = 180.0
    else:
        half = math.degrees(math.asin(min(1.0, math.sin(math.radians(r))
                                          / math.cos(math.radians(dec_deg)))))
    return max(dec_lo, -90.0), min(dec_hi, 90.0), _ra_ranges(ra_deg % 360.0, half)


def _check_centre(ra_deg: float, dec_deg: float, **sizes: float) -> float:
    if not (math.isfinite(ra_deg) and math.isfinite(dec_deg) and abs(dec_deg) <= 90):
        raise ValueError(f"bad field centre ra={ra_deg}, dec={dec_deg} (deg)")
    for name, value in sizes.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number of degrees, got {value}")
    return ra_deg % 360.0


def _same_kind(got: pa.DataType, want: pa.DataType) -> bool:
    """Whether a file column's type can stand for the schema's: the same type, or another
    width of the same kind (pandas writes strings as large_string, some tools float32)."""
    if got == want:
        return True
    if pa.types.is_dictionary(got):
        got = got.value_type
    for kind in (pa.types.is_floating, pa.types.is_integer):
        if kind(want):
            return kind(got)
    if pa.types.is_string(want):
        return pa.types.is_string(got) or pa.types.is_large_string(got)
    return False


class LocalCatalog:
    """A local catalog file, opened for region queries.

    Parameters
    ----------
    path : str or os.PathLike
        Parquet file in the :data:`SCHEMA` (written by :func:`write_catalog`).

    Raises
    ------
    CatalogError
        The file is missing, not Parquet, or lacks a column or has it with a type of another
        kind (another width of the same kind, e.g. ``large_string`` or ``float32`` for
        ``float64``, is read and cast); or, at query time, holds a NaN coordinate in the rows
        read.

    Examples
    --------
    >>> with LocalCatalog("stars.parquet") as cat:  # doctest: +SKIP
    ...     stars = cat.query_box(17.0, 30.5, 1.7, 1.1, mag_min=9, mag_max=12)
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self._file = pq.ParquetFile(self.path)
        except FileNotFoundError:
            raise CatalogError(path, "file not found") from None
        except (OSError, pa.ArrowInvalid) as exc:
            raise CatalogError(path, f"not a readable Parquet file: {exc}") from None
        schema = self._file.schema_arrow
        for fld in SCHEMA:
            if fld.name not in schema.names:
                raise CatalogError(path, f"missing column {fld.name!r}")
            if not _same_kind(schema.field(fld.name).type, fld.type):
                raise CatalogError(path, f"column {fld.name!r} has type "
                                         f"{schema.field(fld.name).type}, expected {fld.type}")
        self._cast = any(schema.field(f.name).type != f.type for f in SCHEMA)
        self.row_group_stats = self._read_stats()
        meta = (schema.metadata or {}).get(_META_KEY)
        self.layout: dict = json.loads(meta) if meta else {}

    # -- statistics -----------------------------------------------------------------------
    def _read_stats(self) -> pd.DataFrame:
        md = self._file.metadata
        index = {md.schema.column(k).name: k for k in range(md.num_columns)}
        n = md.num_row_groups
        out = {"num_rows": np.zeros(n, dtype=np.int64)}
        wanted = ("dec_deg", "ra_deg", "epoch_jyear", *_PM_COLUMNS)
        for name in wanted:
            out[f"{name}_min"] = np.full(n, -np.inf)
            out[f"{name}_max"] = np.full(n, np.inf)
        for g in range(n):
            rg = md.row_group(g)
            out["num_rows"][g] = rg.num_rows
            for name in wanted:
                st = rg.column(index[name]).statistics
                if st is not None and st.has_min_max:
                    out[f"{name}_min"][g], out[f"{name}_max"][g] = st.min, st.max
                elif st is not None and st.null_count == rg.num_rows:  # all null: no motion
                    out[f"{name}_min"][g] = out[f"{name}_max"][g] = 0.0
        return pd.DataFrame(out).rename_axis("row_group")

    @property
    def num_rows(self) -> int:
        """Stars in the file."""
        return int(self._file.metadata.num_rows)

    @property
    def num_row_groups(self) -> int:
        """Row groups in the file."""
        return int(self._file.metadata.num_row_groups)

    def __len__(self) -> int:
        return self.num_rows

    def __repr__(self) -> str:
        return f"LocalCatalog({str(self.path)!r}, rows={self.num_rows}, " \
               f"row_groups={self.num_row_groups})"

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> LocalCatalog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- planning -------------------------------------------------------------------------
    def _margin_deg(self, epoch_jyear: float | None) -> float:
        """How far proper motion can move any star between its epoch and ``epoch_jyear``."""
        if epoch_jyear is None or self.num_row_groups == 0:
            return 0.0
        s = self.row_group_stats
        dt = max(abs(epoch_jyear - s["epoch_jyear_min"].min()),
                 abs(epoch_jyear - s["epoch_jyear_max"].max()))
        pm = float(np.abs(s[[f"{c}_{e}" for c in _PM_COLUMNS for e in ("min", "max")]]
                          .to_numpy()).max())
        pm = min(pm, _PM_BOUND_MAS_YR) if math.isfinite(pm) else _PM_BOUND_MAS_YR
        if not math.isfinite(dt):
            dt = 1000.0
        return math.sqrt(2.0) * pm * dt / _MAS_PER_DEG

    def _plan(self, dec_lo: float, dec_hi: float,
              ra_ranges: tuple[tuple[float, float], ...]) -> QueryPlan:
        s = self.row_group_stats
        hit = (s["dec_deg_max"].to_numpy() >= dec_lo) & (s["dec_deg_min"].to_numpy() <= dec_hi)
        ra_hit = np.zeros(len(s), dtype=bool)
        for lo, hi in ra_ranges:
            ra_hit |= (s["ra_deg_max"].to_numpy() >= lo) & (s["ra_deg_min"].to_numpy() <= hi)
        groups = tuple(int(g) for g in np.flatnonzero(hit & ra_hit))
        return QueryPlan(groups, self.num_row_groups, (dec_lo, dec_hi), ra_ranges)

    def plan_box(self, ra_deg: float, dec_deg: float, width_deg: float, height_deg: float,
                 epoch_jyear: float | None = None) -> QueryPlan:
        """Row groups :meth:`query_box` reads for this box (see :func:`in_box`)."""
        ra0 = _check_centre(ra_deg, dec_deg, width_deg=width_deg, height_deg=height_deg)
        return self._plan(*box_bounds(ra0, dec_deg, width_deg, height_deg,
                                      self._margin_deg(epoch_jyear)))

    def plan_cone(self, ra_deg: float, dec_deg: float, radius_deg: float,
                  epoch_jyear: float | None = None) -> QueryPlan:
        """Row groups :meth:`query_cone` reads for this cone."""
        ra0 = _check_centre(ra_deg, dec_deg, radius_deg=radius_deg)
        return self._plan(*cone_bounds(ra0, dec_deg, radius_deg,
                                       self._margin_deg(epoch_jyear)))

    # -- queries --------------------------------------------------------------------------
    def read_plan(self, plan: QueryPlan) -> pd.DataFrame:
        """All rows of the planned row groups, unfiltered, in file order.

        Raises
        ------
        CatalogError
            A row read has a NaN, infinite or missing RA, Dec or epoch, or a Dec outside
            [-90, 90] (files not written by :func:`write_catalog` may): the message names the
            file, the column and the first such row of the file.
        """
        if plan.row_groups:
            table = self._file.read_row_groups(list(plan.row_groups), columns=list(COLUMNS))
            if self._cast:  # column by column: nulls are refused below, naming the column
                table = pa.table({f.name: table[f.name].cast(f.type) for f in SCHEMA})
        else:
            table = SCHEMA.empty_table()
        df = table.to_pandas()
        self._check_rows(df, plan.row_groups)
        return df

    def _check_rows(self, df: pd.DataFrame, groups: tuple[int, ...]) -> None:
        for name in _COORD_COLUMNS:
            values = df[name].to_numpy(dtype=float, na_value=np.nan)
            bad = ~np.isfinite(values)
            what = "NaN, infinite or missing values"
            if name == "dec_deg" and not bad.any():
                bad = np.abs(values) > 90.0
                what = "values outside [-90, 90]"
            if bad.any():
                sizes = self.row_group_stats["num_rows"].to_numpy()
                starts = np.r_[0, np.cumsum(sizes)]
                read_starts = np.r_[0, np.cumsum(sizes[list(groups)])]
                k = int(np.flatnonzero(bad)[0])
                g = int(np.searchsorted(read_starts, k, side="right") - 1)
                row = int(starts[groups[g]] + k - read_starts[g])
                raise CatalogError(self.path, f"column {name!r} has {what} (first at row "
                                              f"{row}, star_id {int(df['star_id'].iloc[k])}); "
                                              "the catalog cannot be used")

    def _query(self, plan: QueryPlan, inside, mag_min, mag_max, epoch_jyear) -> pd.DataFrame:
        df = self.read_plan(plan)
        if epoch_jyear is not None and len(df):
            ra, dec = apply_proper_motion(df["ra_deg"], df["dec_deg"],
                                          df["pm_ra_cosdec_mas_yr"], df["pm_dec_mas_yr"],
                                          epoch_jyear - df["epoch_jyear"].to_numpy())
            moved = df["pm_ra_cosdec_mas_yr"].notna() & df["pm_dec_mas_yr"].notna()
            df["ra_deg"], df["dec_deg"] = ra, dec
            df.loc[moved, "epoch_jyear"] = float(epoch_jyear)
        keep = inside(df["ra_deg"].to_numpy(), df["dec_deg"].to_numpy())
        mag = df["mag"].to_numpy()
        if mag_min is not None:
            keep &= mag >= mag_min
        if mag_max is not None:
            keep &= mag <= mag_max
        out = df.loc[keep].sort_values("star_id", kind="stable").reset_index(drop=True)
        out.attrs = {"row_groups": plan.row_groups, "row_groups_total": plan.total_row_groups}
        return out

    def query_box(self, ra_deg: float, dec_deg: float, width_deg: float, height_deg: float,
                  mag_min: float | None = None, mag_max: float | None = None,
                  epoch_jyear: float | None = None) -> pd.DataFrame:
        """Stars in a box centred on (ra, dec), ``width`` x ``height`` deg on the sky.

        Parameters
        ----------
        ra_deg, dec_deg : float
            Box centre (deg, ICRS).
        width_deg, height_deg : float
            Sizes on the sky (deg) along RA and Dec; membership as in :func:`in_box`.
        mag_min, mag_max : float, optional
            Inclusive magnitude limits (the paper uses 9-12); a star without a magnitude fails
            any limit.
        epoch_jyear : float, optional
            Julian year to move the stars to (:func:`apply_proper_motion`) before selecting;
            the returned ``epoch_jyear`` is then this epoch for every star that has a proper
            motion. Without it, positions stay at their catalog epoch.

        Returns
        -------
        pandas.DataFrame
            The :data:`COLUMNS`, sorted by ``star_id``. ``attrs["row_groups"]`` lists the row
            groups read, ``attrs["row_groups_total"]`` how many the file has.
        """
        plan = self.plan_box(ra_deg, dec_deg, width_deg, height_deg, epoch_jyear)
        ra0 = ra_deg % 360.0

        def inside(ra, dec):
            return in_box(ra, dec, ra0, dec_deg, width_deg, height_deg)

        return self._query(plan, inside, mag_min, mag_max, epoch_jyear)

    def query_cone(self, ra_deg: float, dec_deg: float, radius_deg: float,
                   mag_min: float | None = None, mag_max: float | None = None,
                   epoch_jyear: float | None = None) -> pd.DataFrame:
        """Stars within ``radius_deg`` of (ra, dec); other parameters as :meth:`query_box`."""
        plan = self.plan_cone(ra_deg, dec_deg, radius_deg, epoch_jyear)
        centre = radec_to_unit(math.radians(ra_deg), math.radians(dec_deg))
        r = math.radians(radius_deg)

        def inside(ra, dec):
            u = radec_to_unit(np.radians(ra), np.radians(dec))
            return angular_separation(u, centre) <= r

        return self._query(plan, inside, mag_min, mag_max, epoch_jyear)
