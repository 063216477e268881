"""Offline intrinsic calibration: the focal length in pixels from star pairs (paper Sec. 3.2).

For every pair of reference stars (i, j) with known sky directions and measured image positions,

    f(i, j) = l(i, j) / tan(theta(i, j))                          (paper eq. 1)
    l(i, j) = sqrt((x_i - x_j)^2 + (y_i - y_j)^2)                 (paper eq. 2)
    theta(i, j) = angular distance between the stars              (paper eq. 3)

and the camera's focal length is a central value of all the f(i, j). The paper reports the median
(and the mean) over the 276 pairs of its 24 Table 1 stars.

Inputs: a star table (CSV, :func:`read_star_table`). Outputs: a :class:`FocalEstimate` per side,
optionally a PNG like the paper's Fig. 3 (:func:`plot_focal_pairs`).
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from geometry import angular_separation, radec_to_unit
from schemas._io import atomic_write

from .errors import CatalogError

matplotlib.use("Agg")  # no screen: figures are only ever written to files

__all__ = [
    "DEFAULT_SIDE",
    "FocalEstimate",
    "StarSet",
    "estimate_focal",
    "pair_focal_lengths",
    "plot_focal_pairs",
    "read_star_table",
    "sigma_clipped_mean",
]

#: Side name given to a plain ``ra_deg, dec_deg, x, y`` table when no side is named.
DEFAULT_SIDE = "default"

#: Default std ddof: 0 gives 23.63 px on Table 1 (right), ddof=1 gives 23.68 px; the paper
#: prints 22.71 px. Neither reproduces it, ddof=0 is the (slightly) closer of the two.
STD_DDOF = 0


# --------------------------------------------------------------------------------------------
# Maths
# --------------------------------------------------------------------------------------------

def pair_focal_lengths(ra_rad, dec_rad, x, y) -> np.ndarray:
    """Focal length candidates f(i, j) in pixels for all star pairs i < j (paper eq. 1-3).

    Parameters
    ----------
    ra_rad, dec_rad : array_like, shape (n,)
        Sky directions of the stars (rad), all at one epoch.
    x, y : array_like, shape (n,)
        Measured image positions (px).

    Returns
    -------
    numpy.ndarray, shape (n * (n - 1) / 2,)
        ``l / tan(theta)`` for the pairs in ``numpy.triu_indices(n, 1)`` order:
        (0, 1), (0, 2), ..., (1, 2), ...

    Raises
    ------
    ValueError
        Fewer than two stars, arrays of different lengths, non-finite input, or two stars at
        the same sky position.

    Notes
    -----
    theta is computed as atan2(|u_i x u_j|, u_i . u_j) of the unit vectors
    (:func:`geometry.angular_separation`), accurate at every separation. The paper's cosine
    formula (eq. 3), ``acos(sin d_i sin d_j + cos d_i cos d_j cos(RA_i - RA_j))``, is the same
    angle but ill-conditioned for small ones: acos near 1 loses about half the digits (relative
    error ~1e-9 at 1 arcmin, growing as the separation shrinks; 7e-11 on Table 1). Eq. 1 is
    used with tan, not its small-angle form l / theta (which is ~5 px larger here).

    Examples
    --------
    >>> import numpy as np
    >>> f = pair_focal_lengths([0.0, 1e-3], [0.0, 0.0], [0.0, 80.0], [0.0, 0.0])
    >>> round(float(f[0]), 3)
    79999.973
    """
    ra, dec, xs, ys = (np.asarray(a, dtype=float) for a in (ra_rad, dec_rad, x, y))
    if not (ra.ndim == dec.ndim == xs.ndim == ys.ndim == 1):
        raise ValueError("pair_focal_lengths: inputs must be 1-D arrays")
    n = ra.size
    if not (dec.size == xs.size == ys.size == n):
        raise ValueError(f"pair_focal_lengths: arrays of different lengths "
                         f"({ra.size}, {dec.size}, {xs.size}, {ys.size})")
    if n < 2:
        raise ValueError(f"pair_focal_lengths: need at least 2 stars, got {n}")
    if not all(np.isfinite(a).all() for a in (ra, dec, xs, ys)):
        raise ValueError("pair_focal_lengths: non-finite input")
    i, j = np.triu_indices(n, 1)
    u = radec_to_unit(ra, dec)
    theta = angular_separation(u[i], u[j])                          # eq. 3 (robust form)
    if np.any(theta == 0):
        k = int(np.flatnonzero(theta == 0)[0])
        raise ValueError(f"pair_focal_lengths: stars {i[k]} and {j[k]} have the same position")
    length = np.hypot(xs[i] - xs[j], ys[i] - ys[j])                 # eq. 2
    return length / np.tan(theta)                                   # eq. 1


def sigma_clipped_mean(values, nsigma: float = 3.0, max_iter: int = 10) -> float:
    """Mean of the values within ``nsigma`` robust sigmas of the median, iterated.

    The scale is 1.4826 * MAD (the normal-equivalent median absolute deviation); iteration
    stops when no value changes side or after ``max_iter`` rounds.
    """
    v = np.asarray(values, dtype=float)
    keep = np.ones(v.size, dtype=bool)
    for _ in range(max_iter):
        centre = np.median(v[keep])
        scale = 1.4826 * np.median(np.abs(v[keep] - centre))
        new = np.abs(v - centre) <= nsigma * scale if scale > 0 else v == centre
        if np.array_equal(new, keep):
            break
        keep = new
    return float(np.mean(v[keep]))


@dataclass(frozen=True)
class FocalEstimate:
    """Summary of the pair focal lengths of one camera.

    Attributes
    ----------
    median_px : float
        Median of the pair values: the paper's estimate.
    mean_px : float
        Mean of the pair values.
    std_px : float
        Standard deviation of the pair values, ``ddof`` = :data:`STD_DDOF` (0) by default.
    robust_px : float
        3-sigma clipped mean, sigma = 1.4826 * MAD (:func:`sigma_clipped_mean`).
    pairs : int
        Number of star pairs, n (n - 1) / 2.
    values : numpy.ndarray
        The pair values f(i, j), in :func:`pair_focal_lengths` order.
    """

    median_px: float
    mean_px: float
    std_px: float
    robust_px: float
    pairs: int
    values: np.ndarray = field(repr=False, compare=False)

    def summary(self) -> dict:
        """The scalar fields as a JSON-ready dict."""
        return {"median_px": self.median_px, "mean_px": self.mean_px, "std_px": self.std_px,
                "robust_px": self.robust_px, "pairs": self.pairs}


def estimate_focal(ra_rad, dec_rad, x, y, ddof: int = STD_DDOF) -> FocalEstimate:
    """Focal length of one camera from its reference stars (paper Sec. 3.2).

    Parameters are those of :func:`pair_focal_lengths`; ``ddof`` is the delta degrees of
    freedom of ``std_px``.
    """
    values = pair_focal_lengths(ra_rad, dec_rad, x, y)
    return FocalEstimate(
        median_px=float(np.median(values)),
        mean_px=float(np.mean(values)),
        std_px=float(np.std(values, ddof=ddof)) if values.size > ddof else float("nan"),
        robust_px=sigma_clipped_mean(values),
        pairs=int(values.size),
        values=values,
    )


# --------------------------------------------------------------------------------------------
# Star table reader
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------------

def plot_focal_pairs(values, median: float, path: str | os.PathLike,
                     title: str | None = None) -> Path:
    """Write a PNG of the pair focal lengths and their median, like the paper's Fig. 3.

    Parameters
    ----------
    values : array_like
        Pair focal lengths (px), e.g. :attr:`FocalEstimate.values`.
    median : float
        Value of the horizontal line (px).
    path : str or os.PathLike
        PNG to write (atomically: a reader never sees a partial file).
    title : str, optional
    """
    v = np.asarray(values, dtype=float)
    fig = Figure(figsize=(8.0, 4.5), dpi=100)
    ax = fig.add_subplot()
    ax.plot(np.arange(1, v.size + 1), v, ".", ms=4, color="tab:blue", label="star pairs")
    ax.axhline(median, color="tab:red", lw=1.2, label=f"median {median:,.2f} px")
    ax.set_xlabel("star pair index")
    ax.set_ylabel("focal length f(i, j) [px]")
    ax.set_title(title or "Focal distances computed from all star pairs")
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)
