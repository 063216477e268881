"""Importers: build a local catalog file (:mod:`.layout`) from Tycho-2 or from a CSV table.

Both read their source in chunks of lines, keep only compact numeric arrays (about 50 bytes a
star: 2.5 M Tycho-2 stars take ~130 MB), then sort and write the banded Parquet layout once.

Tycho-2 ``catalog.dat`` (CDS I/259, ReadMe "Byte-by-byte Description of file: tyc2.dat";
records of 206 bytes, 32 fields separated by ``|``; the TYC identifier is one field, and the
HIP number with its CCDM identifier is one field). The fields used, 0-based, with their bytes:

====  =========  =======  ===========================================================
 #    label      bytes    use
====  =========  =======  ===========================================================
 0    TYC1-3     1-12     ``TYC1 TYC2 TYC3`` -> ``star_id`` (:func:`tycho2_star_id`)
 1    pflag      14       ' ' or 'P': mean position; 'X': no mean position, no motion
 2    RAmdeg     16-27    mean RA, ICRS, epoch J2000.0 (deg)
 3    DEmdeg     29-40    mean Dec, ICRS, epoch J2000.0 (deg)
 4    pmRA       42-48    proper motion in RA * cos(Dec) (mas/yr)
 5    pmDE       50-56    proper motion in Dec (mas/yr)
 17   BTmag      111-116  Tycho-2 BT magnitude, blank if none
 19   VTmag      124-129  Tycho-2 VT magnitude, blank if none
 24   RAdeg      153-164  observed Tycho-2 RA, ICRS, at epoch 1990 + EpRA (deg)
 25   DEdeg      166-177  observed Tycho-2 Dec, ICRS, at epoch 1990 + EpDE (deg)
 26   EpRA-1990  179-182  epoch of RAdeg minus 1990 (yr)
 27   EpDE-1990  184-187  epoch of DEdeg minus 1990 (yr)
====  =========  =======  ===========================================================

A star with a mean position gets (RAmdeg, DEmdeg), epoch 2000.0 and its proper motion; a
``pflag`` 'X' star gets the observed (RAdeg, DEdeg), epoch 1990 + the mean of EpRA and EpDE,
and no proper motion. ``mag`` is VT, or BT where VT is blank (the ReadMe: one is always given).
"""

from __future__ import annotations

import gzip
import io
import itertools
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from schemas.errors import CatalogError

from .layout import DEFAULT_BAND_DEG, DEFAULT_MAX_ROWS_PER_GROUP, SCHEMA, write_catalog

__all__ = ["import_csv", "import_tycho2", "tycho2_designation", "tycho2_star_id"]

_TYCHO2_FIELDS = 32
_T = {"tyc": 0, "pflag": 1, "RAmdeg": 2, "DEmdeg": 3, "pmRA": 4, "pmDE": 5, "BTmag": 17,
      "VTmag": 19, "RAdeg": 24, "DEdeg": 25, "EpRA": 26, "EpDE": 27}
_CHUNK_ROWS = 200_000


def tycho2_star_id(tyc1, tyc2, tyc3) -> np.ndarray:
    """``star_id`` of a Tycho-2 star: ``TYC1 * 1_000_000 + TYC2 * 10 + TYC3`` (int64)."""
    return (np.asarray(tyc1, dtype=np.int64) * 1_000_000 + np.asarray(tyc2, dtype=np.int64) * 10
            + np.asarray(tyc3, dtype=np.int64))


def tycho2_designation(star_id: int) -> str:
    """The recommended designation of a Tycho-2 ``star_id``, e.g. ``'TYC 1-13-1'``."""
    tyc1, rest = divmod(int(star_id), 1_000_000)
    tyc2, tyc3 = divmod(rest, 10)
    return f"TYC {tyc1}-{tyc2}-{tyc3}"


def _open_text(path):
    p = Path(path)
    try:
        if p.suffix == ".gz":
            return gzip.open(p, "rt", encoding="latin-1", newline="")
        return open(p, encoding="latin-1", newline="")
    except FileNotFoundError:
        raise CatalogError(path, "file not found") from None
    except OSError as exc:
        raise CatalogError(path, f"cannot read: {exc}") from None


def _to_float(path, text: pd.Series, label: str, lines: np.ndarray, *,
              required: np.ndarray | bool = False, kind: str = "field") -> np.ndarray:
    """Numbers of a text column; blank -> NaN, which is an error where ``required``."""
    stripped = text.str.strip()
    values = pd.to_numeric(stripped, errors="coerce").to_numpy(dtype=float)
    blank = (stripped == "").to_numpy()
    bad = (~blank & ~np.isfinite(values)) | (blank & required)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = "empty value" if blank[k] else f"bad value {stripped.iloc[k]!r}"
        raise CatalogError(path, f"line {lines[k]}: {what} in {kind} {label!r}")
    return values


_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _to_star_id(path, text: pd.Series, label: str, lines: np.ndarray) -> np.ndarray:
    """Exact int64 ids of a text column (never through a float: Gaia ids exceed 2**53).

    An id is an integer, optionally written with a zero fraction ("17.0"); anything else is
    an error, as the catalog schema's ``star_id`` is int64.
    """
    stripped = text.str.strip()
    integral = stripped.str.fullmatch(r"[+-]?[0-9]+(?:\.0*)?").to_numpy(dtype=bool)
    if not integral.all():
        k = int(np.flatnonzero(~integral)[0])
        what = ("empty value" if stripped.iloc[k] == ""
                else f"bad value {stripped.iloc[k]!r}")
        raise CatalogError(path, f"line {lines[k]}: {what} in column {label!r} (star_id is "
                                 "an int64 in the catalog schema: ids must be integers)")
    ids = [int(v.partition(".")[0]) for v in stripped]
    out_of_range = [k for k, v in enumerate(ids) if not _INT64_MIN <= v <= _INT64_MAX]
    if out_of_range:
        k = out_of_range[0]
        raise CatalogError(path, f"line {lines[k]}: bad value {stripped.iloc[k]!r} in column "
                                 f"{label!r} (does not fit int64, the type of star_id)")
    return np.array(ids, dtype=np.int64)


def _parse_tycho2(path, lines: list[str], line_no: np.ndarray) -> dict[str, np.ndarray]:
    counts = np.fromiter((s.count("|") for s in lines), dtype=np.int64, count=len(lines))
    wrong = counts != _TYCHO2_FIELDS - 1
    if wrong.any():
        k = int(np.flatnonzero(wrong)[0])
        raise CatalogError(path, f"line {line_no[k]}: {counts[k] + 1} fields, expected "
                                 f"{_TYCHO2_FIELDS} separated by '|' (Tycho-2 catalog.dat)")
    f = pd.read_csv(io.StringIO("".join(lines)), sep="|", header=None, dtype=str,
                    keep_default_na=False, usecols=sorted(_T.values()), engine="c",
                    skip_blank_lines=False)
    tyc = f[_T["tyc"]].str.split(expand=True)
    if tyc.shape[1] != 3 or tyc.isna().any(axis=None):
        k = int(np.flatnonzero(tyc.isna().any(axis=1).to_numpy())[0]) if tyc.shape[1] == 3 else 0
        raise CatalogError(path, f"line {line_no[k]}: bad value {f[0].iloc[k]!r} in field "
                                 "'TYC1 TYC2 TYC3'")
    ids = [_to_float(path, tyc[c], f"TYC{c + 1}", line_no, required=True) for c in range(3)]
    pflag = f[_T["pflag"]].str.strip().to_numpy(dtype=str)
    unknown = ~np.isin(pflag, ["", "P", "X"])
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise CatalogError(path, f"line {line_no[k]}: bad value {pflag[k]!r} in field 'pflag'")
    x = pflag == "X"

    def num(label, required=False):
        return _to_float(path, f[_T[label]], label, line_no, required=required)

    ra = np.where(x, num("RAdeg", required=x), num("RAmdeg", required=~x))
    dec = np.where(x, num("DEdeg", required=x), num("DEmdeg", required=~x))
    ep_obs = 1990.0 + 0.5 * (num("EpRA", required=x) + num("EpDE", required=x))
    vt, bt = num("VTmag"), num("BTmag")
    return {
        "star_id": tycho2_star_id(*ids),
        "ra_deg": ra,
        "dec_deg": dec,
        "mag": np.where(np.isfinite(vt), vt, bt).astype(np.float32),
        "pm_ra_cosdec_mas_yr": np.where(x, np.nan, num("pmRA")).astype(np.float32),
        "pm_dec_mas_yr": np.where(x, np.nan, num("pmDE")).astype(np.float32),
        "epoch_jyear": np.where(x, ep_obs, 2000.0),
    }


def _catalog_table(parts: list[dict[str, np.ndarray]], catalog: str) -> pa.Table:
    cols = {name: np.concatenate([p[name] for p in parts]) if parts else np.array([])
            for name in SCHEMA.names if name != "catalog"}
    n = len(cols["star_id"])
    arrays = [pa.array(cols[fld.name]).cast(fld.type) if fld.name != "catalog"
              else pa.DictionaryArray.from_arrays(np.zeros(n, dtype=np.int32), [catalog])
              .cast(pa.string()) for fld in SCHEMA]
    return pa.Table.from_arrays(arrays, schema=SCHEMA)


def import_tycho2(catalog_dat_path: str | os.PathLike, out_path: str | os.PathLike, *,
                  catalog: str = "tycho2", band_deg: float = DEFAULT_BAND_DEG,
                  max_rows_per_group: int = DEFAULT_MAX_ROWS_PER_GROUP,
                  chunk_rows: int = _CHUNK_ROWS) -> int:
    """Convert Tycho-2 ``catalog.dat`` (or ``tyc2.dat``, optionally ``.gz``) to a local catalog.

    Parameters
    ----------
    catalog_dat_path : str or os.PathLike
        The main catalogue, fields as in the module docstring. Blank lines are skipped.
    out_path : str or os.PathLike
        Parquet file to write (atomically).
    catalog : str
        Value of the ``catalog`` column.
    band_deg, max_rows_per_group
        Layout, see :func:`~algorithms.catalog.layout.write_catalog`.
    chunk_rows : int
        Lines parsed at a time.

    Returns
    -------
    int
        Stars written.

    Raises
    ------
    CatalogError
        A line without 32 fields, a bad number, a missing position; the message names the file,
        the line and the field.
    """
    parts = []
    with _open_text(catalog_dat_path) as fh:
        numbered = ((k, s) for k, s in enumerate(fh, start=1) if s.strip())
        while batch := list(itertools.islice(numbered, chunk_rows)):
            line_no = np.fromiter((k for k, _ in batch), dtype=np.int64, count=len(batch))
            parts.append(_parse_tycho2(catalog_dat_path, [s.rstrip("\r\n") + "\n"
                                                          for _, s in batch], line_no))
    table = _catalog_table(parts, catalog)
    write_catalog(table, out_path, band_deg=band_deg, max_rows_per_group=max_rows_per_group)
    return table.num_rows


def import_csv(csv_path: str | os.PathLike, out_path: str | os.PathLike,
               ra_col: str = "ra_deg", dec_col: str = "dec_deg", mag_col: str = "mag",
               id_col: str | None = None, epoch_jyear: float = 2000.0, catalog: str = "csv", *,
               pm_ra_col: str | None = None, pm_dec_col: str | None = None,
               band_deg: float = DEFAULT_BAND_DEG,
               max_rows_per_group: int = DEFAULT_MAX_ROWS_PER_GROUP,
               chunk_rows: int = _CHUNK_ROWS) -> int:
    """Convert a CSV star list (RA, Dec in degrees, ICRS) to a local catalog.

    Parameters
    ----------
    csv_path, out_path : str or os.PathLike
        Source CSV (header line first) and Parquet file to write (atomically).
    ra_col, dec_col, mag_col : str
        Source columns of RA, Dec (deg) and magnitude (a blank magnitude is kept as NaN).
    id_col : str, optional
        Integer star id column, read as text and kept exactly as int64 (Gaia DR3
        ``source_id`` s have 19 digits); without it, ``star_id`` is the 0-based data row
        number.
    epoch_jyear : float
        Epoch of the positions (Julian year).
    catalog : str
        Value of the ``catalog`` column.
    pm_ra_col, pm_dec_col : str, optional
        Proper motion columns (mas/yr, RA one times cos(Dec)); NaN where absent.

    Returns
    -------
    int
        Stars written.

    Raises
    ------
    CatalogError
        Missing column, blank or bad coordinate, bad number, an id that is not an integer
        fitting int64; names the CSV, column and line.
    """
    wanted = {"ra_deg": ra_col, "dec_deg": dec_col, "mag": mag_col, "star_id": id_col,
              "pm_ra_cosdec_mas_yr": pm_ra_col, "pm_dec_mas_yr": pm_dec_col}
    wanted = {k: v for k, v in wanted.items() if v is not None}
    try:
        header = list(pd.read_csv(csv_path, nrows=0).columns)
        missing = [c for c in wanted.values() if c not in header]
        if missing:
            raise CatalogError(csv_path, f"missing column {missing[0]!r}")
        reader = pd.read_csv(csv_path, usecols=list(dict.fromkeys(wanted.values())),
                             dtype=str, keep_default_na=False, chunksize=chunk_rows)
        parts, first = [], 0
        for chunk in reader:
            lines = np.arange(first, first + len(chunk)) + 2  # 1-based, after the header
            part = {}
            for name, col in wanted.items():
                if name == "star_id":
                    part[name] = _to_star_id(csv_path, chunk[col], col, lines)
                    continue
                required = name in ("ra_deg", "dec_deg")
                part[name] = _to_float(csv_path, chunk[col], col, lines, required=required,
                                       kind="column")
            bad_dec = np.abs(part["dec_deg"]) > 90
            if bad_dec.any():
                k = int(np.flatnonzero(bad_dec)[0])
                raise CatalogError(csv_path, f"line {lines[k]}: bad value {part['dec_deg'][k]!r}"
                                             f" in column {dec_col!r} (outside -90 to 90)")
            if id_col is None:
                part["star_id"] = np.arange(first, first + len(chunk), dtype=np.int64)
            for name in ("pm_ra_cosdec_mas_yr", "pm_dec_mas_yr"):
                part.setdefault(name, np.full(len(chunk), np.nan))
            part["epoch_jyear"] = np.full(len(chunk), float(epoch_jyear))
            parts.append(part)
            first += len(chunk)
    except FileNotFoundError:
        raise CatalogError(csv_path, "file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise CatalogError(csv_path, f"not a readable CSV file: {exc}") from None
    table = _catalog_table(parts, catalog)
    write_catalog(table, out_path, band_deg=band_deg, max_rows_per_group=max_rows_per_group)
    return table.num_rows
