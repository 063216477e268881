"""The question every star catalog provider answers, and the exact answer of it (Sec. 4.2).

The paper asks an online catalog (USNO) for the stars of a field: centre, width and height,
epoch and magnitude range. skyrange asks a provider (:mod:`.providers`) the same question, a
:class:`CatalogQuery` (a box or a cone, a magnitude range, an epoch), and gets a table in the
columns of a local catalog file (:data:`algorithms.catalog.layout.COLUMNS`), positions moved by
proper motion to the epoch where the catalog has one, sorted by ``star_id``.
:func:`select_answer` makes that answer from stars at their catalog epoch (a cached online
answer, the embedded catalog's candidates), so one cached answer serves any epoch.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from geometry import angular_separation, radec_to_unit
from schemas.errors import CatalogError

from .layout import COLUMNS
from .sky import apply_proper_motion, in_box

__all__ = ["STAR_DTYPES", "CatalogQuery", "as_star_frame", "empty_stars", "query_hash",
           "select_answer"]

#: dtypes of the catalog columns in an answer (``catalog`` is Python strings).
STAR_DTYPES = {"star_id": "int64", "ra_deg": "float64", "dec_deg": "float64",
                "mag": "float32", "pm_ra_cosdec_mas_yr": "float32",
                "pm_dec_mas_yr": "float32", "epoch_jyear": "float64"}


@dataclass(frozen=True)
class CatalogQuery:
    """A region of the sky, a magnitude range and an epoch.

    A box (``width_deg`` and ``height_deg``, sizes on the sky as in
    :func:`algorithms.catalog.sky.in_box`) or a cone (``radius_deg``), centred on
    (``ra_deg``, ``dec_deg``), ICRS. Magnitude limits are inclusive; ``None`` is no limit.
    ``epoch_jyear`` (Julian year) is where positions are moved by proper motion; ``None``
    keeps the catalog epoch.
    """

    ra_deg: float
    dec_deg: float
    width_deg: float | None = None
    height_deg: float | None = None
    radius_deg: float | None = None
    mag_min: float | None = None
    mag_max: float | None = None
    epoch_jyear: float | None = None

    def __post_init__(self) -> None:
        box = self.width_deg is not None or self.height_deg is not None
        if box == (self.radius_deg is not None):
            raise ValueError("a catalog query is a box (width_deg and height_deg) or a cone "
                             "(radius_deg), not both nor neither")
        sizes = ((self.width_deg, self.height_deg) if box else (self.radius_deg,))
        for value in (self.ra_deg, self.dec_deg, *sizes):
            if value is None or not math.isfinite(value):
                raise ValueError(f"catalog query: every coordinate and size must be a finite "
                                 f"number, got {self}")
        if not all(v > 0 for v in sizes):
            raise ValueError(f"catalog query: sizes must be > 0, got {self}")
        if not -90.0 <= self.dec_deg <= 90.0:
            raise ValueError(f"catalog query: dec_deg {self.dec_deg} outside [-90, 90]")
        object.__setattr__(self, "ra_deg", float(self.ra_deg) % 360.0)

    @property
    def shape(self) -> str:
        """``"box"`` or ``"cone"``."""
        return "cone" if self.radius_deg is not None else "box"

    @property
    def enclosing_radius_deg(self) -> float:
        """Radius of the smallest cone about the centre holding the whole region."""
        if self.radius_deg is not None:
            return float(self.radius_deg)
        return math.hypot(self.width_deg, self.height_deg) / 2.0

    def sky_key(self) -> dict:
        """What the cache key covers: shape, centre, sizes and magnitudes, not the epoch."""
        key = {"shape": self.shape, "ra_deg": self.ra_deg, "dec_deg": self.dec_deg,
               "mag_min": self.mag_min, "mag_max": self.mag_max}
        if self.shape == "box":
            key.update(width_deg=self.width_deg, height_deg=self.height_deg)
        else:
            key.update(radius_deg=self.radius_deg)
        return key

    def contains(self, ra_deg, dec_deg) -> np.ndarray:
        """Whether positions lie in the region (the magnitude range is not tested)."""
        if self.shape == "box":
            return in_box(ra_deg, dec_deg, self.ra_deg, self.dec_deg, self.width_deg,
                          self.height_deg)
        u = radec_to_unit(np.radians(np.asarray(ra_deg, dtype=float)),
                          np.radians(np.asarray(dec_deg, dtype=float)))
        centre = radec_to_unit(math.radians(self.ra_deg), math.radians(self.dec_deg))
        return angular_separation(u, centre) <= math.radians(self.radius_deg)

    def to_json(self) -> str:
        """The whole query as canonical JSON (recorded beside a cached answer)."""
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))


def query_hash(provider_id: str, query: CatalogQuery) -> str:
    """The cache key of ``query`` asked of ``provider_id``: 16 hex digits of a sha256.

    Covers the provider (service and table) and :meth:`CatalogQuery.sky_key`; not the epoch,
    since answers are cached at the catalog's epoch.
    """
    text = json.dumps({"provider": provider_id, **query.sky_key()}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def empty_stars() -> pd.DataFrame:
    df = pd.DataFrame({c: pd.Series(dtype=STAR_DTYPES.get(c, "object")) for c in COLUMNS})
    return df


def as_star_frame(df: pd.DataFrame, source: str = "catalog answer") -> pd.DataFrame:
    """The :data:`COLUMNS` with their dtypes (``catalog`` as Python strings).

    Raises
    ------
    CatalogError
        A column is missing (the message names ``source`` and the column).
    """
    for name in COLUMNS:
        if name not in df.columns:
            raise CatalogError(source, f"missing column {name!r}")
    if not len(df):
        return empty_stars()
    out = pd.DataFrame({c: df[c].to_numpy().astype(STAR_DTYPES[c]) if c in STAR_DTYPES
                        else df[c].astype(object).to_numpy() for c in COLUMNS})
    return out


def select_answer(raw: pd.DataFrame, query: CatalogQuery) -> pd.DataFrame:
    """From stars at their catalog epoch to the answer of ``query``.

    Rows without a finite position are dropped; positions with a proper motion move to
    ``query.epoch_jyear`` (their ``epoch_jyear`` becomes it); then the region and magnitude
    tests; sorted by ``star_id`` (duplicates keep their first row).
    """
    df = as_star_frame(raw)
    ok = np.isfinite(df["ra_deg"].to_numpy()) & np.isfinite(df["dec_deg"].to_numpy())
    ok &= np.isfinite(df["epoch_jyear"].to_numpy())
    df = df.loc[ok].reset_index(drop=True)
    if query.epoch_jyear is not None and len(df):
        ra, dec = apply_proper_motion(df["ra_deg"], df["dec_deg"], df["pm_ra_cosdec_mas_yr"],
                                      df["pm_dec_mas_yr"],
                                      query.epoch_jyear - df["epoch_jyear"].to_numpy())
        moved = (np.isfinite(df["pm_ra_cosdec_mas_yr"].to_numpy())
                 & np.isfinite(df["pm_dec_mas_yr"].to_numpy()))
        df["ra_deg"], df["dec_deg"] = ra % 360.0, dec
        df.loc[moved, "epoch_jyear"] = float(query.epoch_jyear)
    keep = query.contains(df["ra_deg"].to_numpy(), df["dec_deg"].to_numpy())
    mag = df["mag"].to_numpy()
    if query.mag_min is not None:
        keep &= mag >= query.mag_min
    if query.mag_max is not None:
        keep &= mag <= query.mag_max
    out = df.loc[keep].sort_values("star_id", kind="stable")
    return out.drop_duplicates("star_id", keep="first").reset_index(drop=True)
