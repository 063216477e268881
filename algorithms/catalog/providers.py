"""Star catalog providers behind one interface, and the archive cache of online answers
(Sec. 4.2).

The paper asks an online catalog (USNO) for the stars of a field: centre, width and height,
epoch and magnitude range. skyrange asks a :class:`CatalogProvider` the same question, a
:class:`CatalogQuery` (a box or a cone, a magnitude range, an epoch), and gets a table in the
columns of a local catalog file (:data:`stages.catalog.local.COLUMNS`), positions moved by
proper motion to the epoch where the catalog has one, sorted by ``star_id``.

Providers:

- :class:`LocalProvider`: a local catalog file (:class:`~stages.catalog.local.LocalCatalog`;
  the simulator's ``stars.parquet`` is one);
- :class:`VizierProvider`: VizieR through astroquery (Tycho-2, UCAC4, Gaia DR3). Optional:
  astroquery is not a dependency of skyrange and is imported only when a query is sent;
- :class:`CachedProvider`: wraps an online provider; answers are kept in an
  :class:`AnswerCache` (in the archive: the ``catalog_answer`` artifact, one file per region,
  one block of rows per query hash) so that reprocessing a night reads the cached answer and
  needs no network. Offline, a query without a cached answer raises :class:`NoCachedAnswer`.

Online answers are cached as the catalog gives them (its epoch, with proper motions); moving
them to the night's epoch and the exact box test happen after the cache, in
:func:`select_answer`, so one cached answer serves any epoch.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from geometry import angular_separation, radec_to_unit
from schemas.definitions import CATALOG_ANSWER

from .errors import CatalogError
from .importers import tycho2_star_id
from .local import COLUMNS, LocalCatalog, apply_proper_motion, in_box

__all__ = [
    "ANSWER_COLUMNS",
    "AnswerCache",
    "CachedProvider",
    "CatalogProvider",
    "CatalogQuery",
    "LocalProvider",
    "NoCachedAnswer",
    "OnlineProvider",
    "VIZIER_CATALOGS",
    "VizierCatalog",
    "VizierProvider",
    "answer_table",
    "query_hash",
    "select_answer",
    "vizier_to_catalog",
]

#: Columns of the ``catalog_answer`` artifact.
ANSWER_COLUMNS: tuple[str, ...] = tuple(CATALOG_ANSWER.schema.names)
_STAR_DTYPES = {"star_id": "int64", "ra_deg": "float64", "dec_deg": "float64",
                "mag": "float32", "pm_ra_cosdec_mas_yr": "float32",
                "pm_dec_mas_yr": "float32", "epoch_jyear": "float64"}


# --------------------------------------------------------------------------------------------
# The query
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CatalogQuery:
    """A region of the sky, a magnitude range and an epoch.

    A box (``width_deg`` and ``height_deg``, sizes on the sky as in
    :func:`stages.catalog.local.in_box`) or a cone (``radius_deg``), centred on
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


def _empty_stars() -> pd.DataFrame:
    df = pd.DataFrame({c: pd.Series(dtype=_STAR_DTYPES.get(c, "object")) for c in COLUMNS})
    return df


def _as_star_frame(df: pd.DataFrame, source: str = "catalog answer") -> pd.DataFrame:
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
        return _empty_stars()
    out = pd.DataFrame({c: df[c].to_numpy().astype(_STAR_DTYPES[c]) if c in _STAR_DTYPES
                        else df[c].astype(object).to_numpy() for c in COLUMNS})
    return out


def select_answer(raw: pd.DataFrame, query: CatalogQuery) -> pd.DataFrame:
    """From stars at their catalog epoch to the answer of ``query``.

    Rows without a finite position are dropped; positions with a proper motion move to
    ``query.epoch_jyear`` (their ``epoch_jyear`` becomes it); then the region and magnitude
    tests; sorted by ``star_id`` (duplicates keep their first row).
    """
    df = _as_star_frame(raw)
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


# --------------------------------------------------------------------------------------------
# Providers
# --------------------------------------------------------------------------------------------

class CatalogProvider(ABC):
    """Answers a :class:`CatalogQuery` with a table of :data:`COLUMNS`.

    ``id`` names the provider and its table (``local:stars.parquet``,
    ``vizier:I/259/tyc2``); it goes into the cache key and the stage's status table.
    """

    id: str

    @abstractmethod
    def query(self, query: CatalogQuery) -> pd.DataFrame:
        """Stars of the region within the magnitude range, moved to the query's epoch where
        they have a proper motion, sorted by ``star_id``."""

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release files or connections (default: nothing)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalProvider(CatalogProvider):
    """A local catalog file (Parquet, banded layout or any file in the catalog schema).

    Raises
    ------
    CatalogError
        The file is missing or lacks a column (at opening), or holds NaN coordinates in the
        rows a query reads; the message names the file and the column.
    """

    def __init__(self, path: str | os.PathLike, label: str | None = None):
        self.path = Path(path)
        self.catalog = LocalCatalog(self.path)
        self.id = f"local:{label or self.path.name}"

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        if query.shape == "box":
            df = self.catalog.query_box(query.ra_deg, query.dec_deg, query.width_deg,
                                        query.height_deg, mag_min=query.mag_min,
                                        mag_max=query.mag_max, epoch_jyear=query.epoch_jyear)
        else:
            df = self.catalog.query_cone(query.ra_deg, query.dec_deg, query.radius_deg,
                                         mag_min=query.mag_min, mag_max=query.mag_max,
                                         epoch_jyear=query.epoch_jyear)
        return df

    def close(self) -> None:
        self.catalog.close()


class OnlineProvider(CatalogProvider):
    """A provider whose raw answers (catalog epoch) can be cached: implement :meth:`fetch`."""

    #: Added to the region's size on each side when fetching, so that stars moved into the
    #: region by proper motion are not missed (1 arcsec/yr over 36 years).
    fetch_margin_deg: float = 0.01

    @abstractmethod
    def fetch(self, query: CatalogQuery) -> pd.DataFrame:
        """The catalog's stars around the region (a superset: at least the region widened by
        :attr:`fetch_margin_deg`), at the catalog's epoch, in :data:`COLUMNS`."""

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        return select_answer(self.fetch(query), query)


# --------------------------------------------------------------------------------------------
# VizieR (optional: astroquery)
# --------------------------------------------------------------------------------------------

def _column(table, name: str, dtype=float) -> np.ndarray:
    """A column of an astropy Table (or a dict of arrays) as numpy, masked values NaN."""
    col = table[name]
    data = np.ma.asarray(col)
    if dtype is float:
        return np.ma.filled(data.astype(float), np.nan)
    return np.asarray(np.ma.filled(data, 0))


def _tycho2_rows(t) -> dict:
    vt, bt = _column(t, "VTmag"), _column(t, "BTmag")
    return {"star_id": tycho2_star_id(_column(t, "TYC1", int), _column(t, "TYC2", int),
                                      _column(t, "TYC3", int)),
            "ra_deg": _column(t, "RAmdeg"), "dec_deg": _column(t, "DEmdeg"),
            "mag": np.where(np.isfinite(vt), vt, bt),
            "pm_ra_cosdec_mas_yr": _column(t, "pmRA"), "pm_dec_mas_yr": _column(t, "pmDE"),
            "epoch_jyear": 2000.0}


def _ucac4_id(text) -> int:
    zone, _, number = str(text).strip().partition("-")
    return int(zone) * 1_000_000 + int(number)


def _ucac4_rows(t) -> dict:
    fmag, amag = _column(t, "f.mag"), _column(t, "a.mag")
    return {"star_id": np.array([_ucac4_id(v) for v in np.asarray(t["UCAC4"])],
                                dtype=np.int64),
            "ra_deg": _column(t, "RAJ2000"), "dec_deg": _column(t, "DEJ2000"),
            "mag": np.where(np.isfinite(fmag), fmag, amag),
            "pm_ra_cosdec_mas_yr": _column(t, "pmRA"), "pm_dec_mas_yr": _column(t, "pmDE"),
            "epoch_jyear": 2000.0}


def _gaia_dr3_rows(t) -> dict:
    return {"star_id": _column(t, "Source", int).astype(np.int64),
            "ra_deg": _column(t, "RA_ICRS"), "dec_deg": _column(t, "DE_ICRS"),
            "mag": _column(t, "Gmag"),
            "pm_ra_cosdec_mas_yr": _column(t, "pmRA"), "pm_dec_mas_yr": _column(t, "pmDE"),
            "epoch_jyear": 2016.0}


@dataclass(frozen=True)
class VizierCatalog:
    """A VizieR table and how its columns map to the catalog schema.

    ``mag_filter`` is the column VizieR filters by magnitude (server side, to keep answers
    small for deep catalogs), or None to filter locally only.
    """

    name: str
    table: str
    columns: tuple[str, ...]
    mag_filter: str | None
    to_rows: Callable
    doc: str


#: The VizieR tables skyrange knows (``vizier_catalog`` parameter of the stage).
VIZIER_CATALOGS: dict[str, VizierCatalog] = {c.name: c for c in (
    VizierCatalog("tycho2", "I/259/tyc2",
                  ("TYC1", "TYC2", "TYC3", "RAmdeg", "DEmdeg", "pmRA", "pmDE", "BTmag",
                   "VTmag"), None, _tycho2_rows,
                  "Tycho-2 (CDS I/259): mean positions J2000 (stars without one are left "
                  "out), VT magnitude (BT where VT is blank), star_id TYC1*1e6+TYC2*10+TYC3"),
    VizierCatalog("ucac4", "I/322A/out",
                  ("UCAC4", "RAJ2000", "DEJ2000", "pmRA", "pmDE", "f.mag", "a.mag"), "f.mag",
                  _ucac4_rows,
                  "UCAC4 (CDS I/322A): positions at epoch J2000, model-fit magnitude f.mag "
                  "(a.mag where blank), star_id zone*1e6+number"),
    VizierCatalog("gaia-dr3", "I/355/gaiadr3",
                  ("Source", "RA_ICRS", "DE_ICRS", "pmRA", "pmDE", "Gmag"), "Gmag",
                  _gaia_dr3_rows,
                  "Gaia DR3 (CDS I/355): positions at epoch J2016.0, G magnitude, star_id the "
                  "Gaia source_id"),
)}


def vizier_to_catalog(table, catalog: str | VizierCatalog) -> pd.DataFrame:
    """Convert a VizieR answer (astropy Table, or a dict of columns) to :data:`COLUMNS`.

    Rows without a position (masked RA or Dec) are dropped.
    """
    spec = catalog if isinstance(catalog, VizierCatalog) else VIZIER_CATALOGS[catalog]
    if table is None or len(table) == 0:
        return _empty_stars()
    rows = spec.to_rows(table)
    n = len(rows["ra_deg"])
    df = pd.DataFrame({
        "star_id": np.asarray(rows["star_id"], dtype=np.int64),
        "ra_deg": np.asarray(rows["ra_deg"], dtype=float) % 360.0,
        "dec_deg": np.asarray(rows["dec_deg"], dtype=float),
        "mag": np.asarray(rows["mag"], dtype=np.float32),
        "pm_ra_cosdec_mas_yr": np.asarray(rows["pm_ra_cosdec_mas_yr"], dtype=np.float32),
        "pm_dec_mas_yr": np.asarray(rows["pm_dec_mas_yr"], dtype=np.float32),
        "epoch_jyear": np.broadcast_to(np.asarray(rows["epoch_jyear"], dtype=float), n).copy(),
        "catalog": spec.name,
    })
    ok = np.isfinite(df["ra_deg"].to_numpy()) & np.isfinite(df["dec_deg"].to_numpy())
    return df.loc[ok].sort_values("star_id", kind="stable").reset_index(drop=True)


def _import_astroquery():
    try:
        from astroquery.vizier import Vizier
    except ImportError as exc:
        raise ImportError(
            "the online star catalog (provider 'vizier') needs astroquery, which skyrange does "
            "not install: run `pip install astroquery` (in skyrange's environment: "
            f"`.venv/bin/python -m pip install astroquery`), or use a local catalog file "
            f"(provider 'local'; `skyrange catalog import`). ({exc})") from None
    return Vizier


class VizierProvider(OnlineProvider):
    """VizieR, through astroquery (optional dependency, imported at the first query).

    Parameters
    ----------
    catalog : str
        A key of :data:`VIZIER_CATALOGS`: ``tycho2``, ``ucac4`` or ``gaia-dr3``.
    timeout_s : float
        Network timeout of one query.

    Every fetch is a cone about the centre enclosing the region plus
    :attr:`fetch_margin_deg` (unambiguous near the poles, unlike VizieR's boxes); the exact
    box test and proper motion follow in :func:`select_answer`. Answers are not cached here:
    wrap the provider in a :class:`CachedProvider`.
    """

    def __init__(self, catalog: str = "tycho2", timeout_s: float = 120.0):
        if catalog not in VIZIER_CATALOGS:
            raise ValueError(f"unknown VizieR catalog {catalog!r}; known: "
                             f"{', '.join(sorted(VIZIER_CATALOGS))}")
        self.spec = VIZIER_CATALOGS[catalog]
        self.timeout_s = timeout_s
        self.id = f"vizier:{self.spec.table}"

    def fetch(self, query: CatalogQuery) -> pd.DataFrame:  # pragma: no cover - network
        Vizier = _import_astroquery()
        from astropy import units as u
        from astropy.coordinates import SkyCoord

        filters = {}
        if self.spec.mag_filter and query.mag_max is not None:
            lo = -99.0 if query.mag_min is None else query.mag_min - 0.01
            filters[self.spec.mag_filter] = f"{lo:g}..{query.mag_max + 0.01:g}"
        viz = Vizier(columns=list(self.spec.columns), column_filters=filters, row_limit=-1,
                     timeout=self.timeout_s)
        centre = SkyCoord(query.ra_deg * u.deg, query.dec_deg * u.deg, frame="icrs")
        radius = (query.enclosing_radius_deg + self.fetch_margin_deg) * u.deg
        try:
            result = viz.query_region(centre, radius=radius, catalog=self.spec.table)
        except Exception as exc:  # noqa: BLE001 - any network or service failure
            raise ConnectionError(f"VizieR query of {self.spec.table} at ({query.ra_deg:.4f}, "
                                  f"{query.dec_deg:.4f}) failed: {exc}") from exc
        table = result[0] if len(result) else None
        return vizier_to_catalog(table, self.spec)


# --------------------------------------------------------------------------------------------
# The cache of online answers
# --------------------------------------------------------------------------------------------

class NoCachedAnswer(LookupError):
    """Offline, a query has no cached answer."""

    def __init__(self, region: str, key: str, provider_id: str, command: str | None = None):
        self.region, self.key, self.provider_id = region, key, provider_id
        command = command or "skyrange catalog fetch NIGHT (same catalog parameters)"
        super().__init__(
            f"region {region}: no cached answer of {provider_id} for query {key}; fetch it "
            f"once online with `{command}`")


def answer_table(key: str, provider_id: str, query: CatalogQuery, stars: pd.DataFrame,
                 retrieved_utc: _dt.datetime | pd.Timestamp) -> pd.DataFrame:
    """The rows of the ``catalog_answer`` artifact recording one answer.

    One row per star; an answer without stars is one row whose star columns are null, so
    that "asked, and the catalog has nothing there" is cached too.
    """
    stars = _as_star_frame(stars)
    n = len(stars)
    when = pd.Timestamp(retrieved_utc)
    when = when.tz_localize("UTC") if when.tzinfo is None else when.tz_convert("UTC")
    meta = {"query_hash": key, "provider": provider_id, "query": query.to_json(),
            "retrieved_utc": when, "n_stars": n}
    if n == 0:
        row = {**meta, **{c: None for c in COLUMNS}}
        return pd.DataFrame([row], columns=list(ANSWER_COLUMNS))
    out = stars.copy()
    for name, value in meta.items():
        out[name] = value
    return out[list(ANSWER_COLUMNS)]


class AnswerCache:
    """Cached answers, one table per region holding every query's rows (``catalog_answer``).

    Parameters
    ----------
    load : callable(region) -> pandas.DataFrame or pyarrow.Table or None
        The region's cached table, None when there is none.
    save : callable(region, pandas.DataFrame), optional
        Writes the region's whole table; without it the cache is read-only.
    """

    def __init__(self, load: Callable[[str], object],
                 save: Callable[[str, pd.DataFrame], object] | None = None):
        self._load = load
        self._save = save

    @property
    def writable(self) -> bool:
        return self._save is not None

    def table(self, region: str) -> pd.DataFrame:
        data = self._load(region)
        if data is None:
            return pd.DataFrame(columns=list(ANSWER_COLUMNS))
        return data.to_pandas() if hasattr(data, "to_pandas") else pd.DataFrame(data)

    def get(self, region: str, key: str) -> pd.DataFrame | None:
        """The cached stars of query ``key`` (catalog epoch), or None if never cached."""
        table = self.table(region)
        rows = table.loc[table["query_hash"] == key]
        if not len(rows):
            return None
        rows = rows.loc[rows["star_id"].notna()]
        return _as_star_frame(rows.reset_index(drop=True))

    def put(self, region: str, key: str, provider_id: str, query: CatalogQuery,
            stars: pd.DataFrame, retrieved_utc=None) -> None:
        """Store an answer, replacing any earlier answer of the same key."""
        if self._save is None:
            raise PermissionError("this answer cache is read-only")
        when = retrieved_utc if retrieved_utc is not None else pd.Timestamp.now(tz="UTC")
        table = self.table(region)
        table = table.loc[table["query_hash"] != key]
        new = answer_table(key, provider_id, query, stars, when)
        merged = new if not len(table) else pd.concat([table, new], ignore_index=True)
        self._save(region, merged)


class CachedProvider(CatalogProvider):
    """An online provider whose answers go through an :class:`AnswerCache` for one region.

    A cached answer is always used. Otherwise: ``offline`` raises :class:`NoCachedAnswer`
    (its message names ``fetch_command``, the way to fill the cache); online, the inner
    provider is asked and its answer stored (``refresh`` asks again even when an answer is
    cached).
    """

    def __init__(self, provider: OnlineProvider, cache: AnswerCache, region: str, *,
                 offline: bool = True, refresh: bool = False, fetch_command: str | None = None):
        self.provider = provider
        self.fetch_command = fetch_command
        self.cache = cache
        self.region = region
        self.offline = offline
        self.refresh = refresh
        self.id = provider.id
        self.last_key: str | None = None
        self.last_from_cache: bool | None = None

    def raw(self, query: CatalogQuery) -> pd.DataFrame:
        """The cached (or freshly fetched and cached) answer at the catalog's epoch."""
        key = query_hash(self.provider.id, query)
        self.last_key = key
        cached = None if self.refresh and not self.offline else self.cache.get(self.region, key)
        if cached is not None:
            self.last_from_cache = True
            return cached
        if self.offline:
            raise NoCachedAnswer(self.region, key, self.provider.id, self.fetch_command)
        raw = self.provider.fetch(query)
        self.cache.put(self.region, key, self.provider.id, query, raw)
        self.last_from_cache = False
        return _as_star_frame(raw)

    def query(self, query: CatalogQuery) -> pd.DataFrame:
        return select_answer(self.raw(query), query)

