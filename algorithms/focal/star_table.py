"""Star tables: reference stars and their measured image positions, per camera side.

The input of the offline focal calibration from a star table (paper Sec. 3.2, Table 1):
:func:`read_star_table` gives a :class:`StarSet` per side, for :func:`.pairs.estimate_focal`.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from schemas.errors import CatalogError

__all__ = ["DEFAULT_SIDE", "StarSet", "read_star_table"]

#: Side name given to a plain ``ra_deg, dec_deg, x, y`` table when no side is named.
DEFAULT_SIDE = "default"


@dataclass(frozen=True)
class StarSet:
    """Reference stars measured on one side (camera).

    Attributes
    ----------
    side : str
        Side name (``left``, ``right``, ...; :data:`DEFAULT_SIDE` for a plain table).
    star : numpy.ndarray of str
        Star labels from the ``star`` column (row numbers from 1 when there is none).
    ra_rad, dec_rad : numpy.ndarray
        Sky directions (rad).
    x, y : numpy.ndarray
        Image positions (px).
    """

    side: str
    star: np.ndarray
    ra_rad: np.ndarray
    dec_rad: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return int(self.ra_rad.size)


_PAPER_COLUMNS = ("ra_h", "ra_m", "ra_s", "dec_d", "dec_m", "dec_s")
_PLAIN_COLUMNS = ("ra_deg", "dec_deg")


def read_star_table(path: str | os.PathLike, side: str | None = None) -> dict[str, StarSet]:
    """Read reference stars and their image positions, per side.

    Two CSV layouts are accepted (column names are case-insensitive):

    - the paper's Table 1: ``star, ra_h, ra_m, ra_s, dec_d, dec_m, dec_s`` and a pair
      ``<side>_x, <side>_y`` per side (e.g. ``left_x, left_y, right_x, right_y``). The sign of
      the declination is read from the text of ``dec_d``, so ``-0, 30, 0`` is -0.5 deg.
      A star left blank in both ``<side>_x`` and ``<side>_y`` was not measured on that side.
    - a plain table ``ra_deg, dec_deg, x, y`` (optional ``star``): one side, named ``side`` or
      :data:`DEFAULT_SIDE`.

    Parameters
    ----------
    path : str or os.PathLike
    side : str, optional
        Paper layout: read only this side. Plain layout: the name of its side.

    Returns
    -------
    dict of str to StarSet
        Sides in column order.

    Raises
    ------
    CatalogError
        Unreadable file, missing column, or a bad value; the message names the file, the
        column and the line.
    """
    table = _read_csv_text(path)
    cols = set(table.columns)
    if all(c in cols for c in _PAPER_COLUMNS):
        return _read_paper_layout(path, table, side)
    if "ra_h" in cols:
        missing = next(c for c in _PAPER_COLUMNS if c not in cols)
        raise CatalogError(path, f"missing column {missing!r}")
    if all(c in cols for c in _PLAIN_COLUMNS):
        return _read_plain_layout(path, table, side)
    if "ra_deg" in cols:
        raise CatalogError(path, "missing column 'dec_deg'")
    raise CatalogError(path, "missing column 'ra_h' (paper Table 1 layout) "
                             "or 'ra_deg' (plain layout)")


def _read_csv_text(path) -> pd.DataFrame:
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except FileNotFoundError:
        raise CatalogError(path, "file not found") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError,
            pd.errors.EmptyDataError) as exc:
        raise CatalogError(path, f"not a readable CSV file: {exc}") from None
    table.columns = [str(c).strip().lower() for c in table.columns]
    return table


def _numbers(path, table: pd.DataFrame, column: str, lo: float | None = None,
             hi: float | None = None, hi_open: bool = True, only=None) -> np.ndarray:
    """Parse one text column as finite floats within [lo, hi) (or [lo, hi]).

    ``only`` (boolean mask) limits the check to those rows; the others are not checked.
    """
    text = table[column].astype(str).str.strip()
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if lo is not None:
        bad |= values < lo
    if hi is not None:
        bad |= (values >= hi) if hi_open else (values > hi)
    if only is not None:
        bad &= only
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = "empty value" if text.iloc[k] == "" else f"bad value {text.iloc[k]!r}"
        rng = "" if lo is None else f" (expected {lo:g} to {hi:g})"
        raise CatalogError(path, f"{what} in column {column!r}, line {k + 2}{rng}")
    return values


def _paper_directions(path, table: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    ra_h = _numbers(path, table, "ra_h", 0, 24)
    ra_m = _numbers(path, table, "ra_m", 0, 60)
    ra_s = _numbers(path, table, "ra_s", 0, 60)
    dec_d = _numbers(path, table, "dec_d", -90, 90, hi_open=False)
    dec_m = _numbers(path, table, "dec_m", 0, 60)
    dec_s = _numbers(path, table, "dec_s", 0, 60)
    ra_deg = 15.0 * (ra_h + ra_m / 60.0 + ra_s / 3600.0)
    # The sign belongs to the whole angle and must come from the text: "-0" is negative.
    negative = table["dec_d"].astype(str).str.strip().str.startswith("-").to_numpy()
    dec_abs = np.abs(dec_d) + dec_m / 60.0 + dec_s / 3600.0
    if np.any(dec_abs > 90):
        k = int(np.flatnonzero(dec_abs > 90)[0])
        raise CatalogError(path, f"bad value: declination beyond 90 deg in column 'dec_d', "
                                 f"line {k + 2}")
    dec_deg = np.where(negative, -dec_abs, dec_abs)
    return np.radians(ra_deg), np.radians(dec_deg)


def _labels(table: pd.DataFrame) -> np.ndarray:
    if "star" in table.columns:
        return table["star"].astype(str).str.strip().to_numpy(dtype=str)
    return np.array([str(k + 1) for k in range(len(table))])


def _read_paper_layout(path, table: pd.DataFrame, side: str | None) -> dict[str, StarSet]:
    sides = [m.group(1) for c in table.columns if (m := re.fullmatch(r"(.+)_x", c))
             and f"{m.group(1)}_y" in table.columns]
    if side is not None:
        if side.lower() not in sides:
            col = f"{side.lower()}_x" if f"{side.lower()}_x" not in table.columns \
                else f"{side.lower()}_y"
            raise CatalogError(path, f"missing column {col!r} (side {side!r})")
        sides = [side.lower()]
    if not sides:
        raise CatalogError(path, "missing column '<side>_x' / '<side>_y' "
                                 "(e.g. 'left_x', 'left_y')")
    ra, dec = _paper_directions(path, table)
    labels = _labels(table)
    out = {}
    for s in sides:
        xcol, ycol = f"{s}_x", f"{s}_y"
        blank = ((table[xcol].astype(str).str.strip() == "")
                 & (table[ycol].astype(str).str.strip() == "")).to_numpy()
        keep = ~blank
        xs = _numbers(path, table, xcol, only=keep)[keep]
        ys = _numbers(path, table, ycol, only=keep)[keep]
        out[s] = StarSet(s, labels[keep], ra[keep], dec[keep], xs, ys)
    return out


def _read_plain_layout(path, table: pd.DataFrame, side: str | None) -> dict[str, StarSet]:
    for c in ("x", "y"):
        if c not in table.columns:
            raise CatalogError(path, f"missing column {c!r}")
    ra = np.radians(_numbers(path, table, "ra_deg", 0, 360))
    dec = np.radians(_numbers(path, table, "dec_deg", -90, 90, hi_open=False))
    name = side if side is not None else DEFAULT_SIDE
    return {name: StarSet(name, _labels(table), ra, dec,
                          _numbers(path, table, "x"), _numbers(path, table, "y"))}
