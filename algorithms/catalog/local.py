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

Inputs: a catalog Parquet file written by :func:`~algorithms.catalog.layout.write_catalog` (or
by the importers). Outputs: pandas DataFrames of the catalog columns, sorted by ``star_id``.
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

from geometry import angular_separation, radec_to_unit
from schemas.errors import CatalogError

from .layout import COLUMNS, COORD_COLUMNS, META_KEY, PM_COLUMNS, SCHEMA
from .sky import MAS_PER_DEG, apply_proper_motion, box_bounds, cone_bounds, in_box

__all__ = ["LocalCatalog", "QueryPlan"]

#: Upper bound of stellar proper motions (Barnard's star: 10.4 arcsec/yr), used to widen a
#: query when the file's proper motion statistics are unknown.
_PM_BOUND_MAS_YR = 10_500.0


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
        meta = (schema.metadata or {}).get(META_KEY)
        self.layout: dict = json.loads(meta) if meta else {}

    # -- statistics -----------------------------------------------------------------------
    def _read_stats(self) -> pd.DataFrame:
        md = self._file.metadata
        index = {md.schema.column(k).name: k for k in range(md.num_columns)}
        n = md.num_row_groups
        out = {"num_rows": np.zeros(n, dtype=np.int64)}
        wanted = ("dec_deg", "ra_deg", "epoch_jyear", *PM_COLUMNS)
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
        pm = float(np.abs(s[[f"{c}_{e}" for c in PM_COLUMNS for e in ("min", "max")]]
                          .to_numpy()).max())
        pm = min(pm, _PM_BOUND_MAS_YR) if math.isfinite(pm) else _PM_BOUND_MAS_YR
        if not math.isfinite(dt):
            dt = 1000.0
        return math.sqrt(2.0) * pm * dt / MAS_PER_DEG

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
        for name in COORD_COLUMNS:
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
