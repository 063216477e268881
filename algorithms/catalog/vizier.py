"""VizieR as a star catalog provider, through astroquery (Sec. 4.2).

Optional: astroquery is not a dependency of skyrange and is imported only when a query is
sent. :data:`VIZIER_CATALOGS` are the tables skyrange knows (Tycho-2, UCAC4, Gaia DR3) and how
their columns map to the catalog columns (:func:`vizier_to_catalog`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .importers import tycho2_star_id
from .providers import OnlineProvider
from .query import CatalogQuery, empty_stars

__all__ = ["VIZIER_CATALOGS", "VizierCatalog", "VizierProvider", "vizier_to_catalog"]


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
        return empty_stars()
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
