"""The reference stars of a night's regions, and the stars of its blind solve (Sec. 4.2).

For each region plan (:mod:`.regions`) the catalog is asked for the stars in its box,
magnitudes ``mag_min``-``mag_max`` (the paper's 9-12), moved by proper motion to the region's
epoch; the stars with a neighbour closer than ``min_separation_arcsec`` are dropped (the paper
drops them: they cause false matches). A region with too few stars, or without a cached online
answer, is recorded with the reason in the ``catalog_regions`` table (:func:`region_stars`) and
the other regions go on. The catalog is a provider (:mod:`.providers`) given by the caller.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from .answers import NoCachedAnswer
from .config import CatalogConfig
from .embedded import MAG_LIMIT
from .providers import CatalogProvider
from .query import CatalogQuery, query_hash
from .regions import RegionPlan
from .sky import crowded_mask, in_box

__all__ = ["DEEPER_CATALOG", "REFERENCE_COLUMNS", "REGION_COLUMNS", "blind_stars",
           "region_stars", "select_reference_stars"]

log = logging.getLogger("skyrange.stage.catalog")

REFERENCE_COLUMNS = ["star_id", "ra_deg", "dec_deg", "mag", "catalog", "epoch_jyear"]
REGION_COLUMNS = ["region", "source", "ra_deg", "dec_deg", "width_deg", "height_deg",
                  "box_width_deg", "box_height_deg", "epoch_jyear", "mag_min", "mag_max",
                  "provider", "catalog_file", "catalog_sha256", "query_hash", "n_queried",
                  "n_crowded", "n_stars", "status", "reason"]
#: How to give a night a catalog deeper than the embedded one (in messages).
DEEPER_CATALOG = ("a deeper local catalog goes in night.toml catalog_file or the night's "
                  "stars.parquet (`skyrange catalog import tycho2 catalog.dat FILE`, `skyrange "
                  "catalog import csv STARS.csv FILE`; at ingest `--catalog FILE`)")


def select_reference_stars(provider: CatalogProvider, plan: RegionPlan,
                           config: CatalogConfig) -> tuple[pd.DataFrame, dict]:
    """Query ``provider`` for ``plan`` and keep the reference stars.

    Stars in the plan's box with ``mag_min <= mag <= mag_max`` and no catalog star brighter
    than ``mag_max`` closer than ``min_separation_arcsec``; with fewer than
    ``fill_min_stars`` of them, the stars brighter than ``mag_min`` too.

    Returns
    -------
    stars : pandas.DataFrame
        The ``reference_stars`` columns, sorted by ``star_id``.
    counts : dict
        ``n_queried`` (stars of the box in the magnitude range), ``n_crowded`` (of them,
        dropped for a neighbour), ``n_stars`` (kept).
    """
    found = provider.query(plan.query(config))
    ra, dec = found["ra_deg"].to_numpy(dtype=float), found["dec_deg"].to_numpy(dtype=float)
    mag = found["mag"].to_numpy(dtype=float)
    crowded = crowded_mask(ra, dec, config.min_separation_arcsec)
    boxed = in_box(ra, dec, plan.ra_deg, plan.dec_deg, plan.box_width_deg,
                   plan.box_height_deg) & (mag <= config.mag_max)
    wanted = boxed & (mag >= config.mag_min)
    if (wanted & ~crowded).sum() < config.fill_min_stars:
        wanted = boxed  # too few in the paper's range: the bright stars as well
    keep = wanted & ~crowded
    stars = found.loc[keep, REFERENCE_COLUMNS].sort_values("star_id", kind="stable")
    counts = {"n_queried": int(wanted.sum()), "n_crowded": int((wanted & crowded).sum()),
              "n_stars": int(keep.sum())}
    return stars.reset_index(drop=True), counts


def blind_stars(provider: CatalogProvider, plans: Sequence[RegionPlan],
                config: CatalogConfig, *, all_sky: bool = False) -> pd.DataFrame:
    """The catalog's stars to ``blind_mag_max`` within ``blind_radius_deg`` of every region's
    centre, at the region's epoch (one row per star, sorted by ``star_id``): a frame whose
    guess is up to that far off is still in them. ``all_sky``: every such star (frames with
    no guess at all)."""
    parts = []
    if all_sky:
        epochs = [p.epoch_jyear for p in plans if p.epoch_jyear is not None]
        q = CatalogQuery(0.0, 90.0, radius_deg=180.0, mag_max=config.blind_mag_max,
                         epoch_jyear=float(np.mean(epochs)) if epochs else None)
        parts.append(provider.query(q)[REFERENCE_COLUMNS])
    for plan in plans if not all_sky else ():
        q = CatalogQuery(plan.ra_deg, plan.dec_deg, radius_deg=config.blind_radius_deg,
                         mag_max=config.blind_mag_max, epoch_jyear=plan.epoch_jyear)
        parts.append(provider.query(q)[REFERENCE_COLUMNS])
    if not parts:
        return pd.DataFrame(columns=REFERENCE_COLUMNS)
    out = pd.concat(parts, ignore_index=True).drop_duplicates("star_id", keep="first")
    return out.sort_values("star_id", kind="stable").reset_index(drop=True)


def _status_row(plan: RegionPlan, config: CatalogConfig, provider_id: str,
                catalog_file: str | None, catalog_sha: str | None, key: str) -> dict:
    return {"region": plan.region, "source": plan.source, "ra_deg": plan.ra_deg,
            "dec_deg": plan.dec_deg, "width_deg": plan.width_deg,
            "height_deg": plan.height_deg, "box_width_deg": plan.box_width_deg,
            "box_height_deg": plan.box_height_deg,
            "epoch_jyear": np.nan if plan.epoch_jyear is None else plan.epoch_jyear,
            "mag_min": config.mag_min, "mag_max": config.mag_max, "provider": provider_id,
            "catalog_file": catalog_file, "catalog_sha256": catalog_sha, "query_hash": key,
            "n_queried": 0, "n_crowded": 0, "n_stars": 0, "status": "ok", "reason": None}


def _too_few_reason(plan: RegionPlan, counts: dict, config: CatalogConfig,
                    embedded: bool) -> str:
    cfg = config
    return (f"{counts['n_stars']} reference stars < min_stars {cfg.min_stars} "
            f"({counts['n_queried']} stars of mag {cfg.mag_min:g}-{cfg.mag_max:g} "
            f"in the {plan.box_width_deg:.3f} x {plan.box_height_deg:.3f} deg box, "
            f"{counts['n_crowded']} dropped for a neighbour closer than "
            f"{cfg.min_separation_arcsec:g} arcsec)"
            + (f"; the embedded catalog stops at G {MAG_LIMIT:g}: {DEEPER_CATALOG}"
               if embedded and cfg.mag_max > MAG_LIMIT else ""))


def region_stars(plans: Sequence[RegionPlan], provider_of: Callable[[str], CatalogProvider],
                 config: CatalogConfig, *, catalog_file: str | None = None,
                 catalog_sha256: str | None = None, embedded: bool = False
                 ) -> tuple[list[tuple[str, pd.DataFrame]], pd.DataFrame]:
    """The reference stars of every region of ``plans`` that has enough, and the
    ``catalog_regions`` table.

    Parameters
    ----------
    plans : sequence of RegionPlan
    provider_of : callable(region) -> CatalogProvider
        The catalog a region is asked of (one file for all, or a region's cached answers).
    config : CatalogConfig
    catalog_file, catalog_sha256 : str, optional
        The catalog's file and hash, as the table records them.
    embedded : bool
        The catalog is the embedded one: a region with too few stars says how to give a
        deeper one.

    Returns
    -------
    stars : list of (region, pandas.DataFrame)
        The ``reference_stars`` of each region with at least ``min_stars``, in plan order.
    regions : pandas.DataFrame
        One row per plan, in order (:data:`REGION_COLUMNS`): the query, counts, ``status``
        (``ok``, ``too_few_stars``, ``no_cached_answer``) and ``reason``.
    """
    stars, rows = [], []
    for plan in plans:
        provider = provider_of(plan.region)
        key = query_hash(provider.id, plan.query(config))
        row = _status_row(plan, config, provider.id, catalog_file, catalog_sha256, key)
        try:
            found, counts = select_reference_stars(provider, plan, config)
        except NoCachedAnswer as exc:
            row.update(status="no_cached_answer", reason=str(exc))
            rows.append(row)
            log.warning("%s", exc)
            continue
        row.update(counts)
        if counts["n_stars"] < config.min_stars:
            row.update(status="too_few_stars",
                       reason=_too_few_reason(plan, counts, config, embedded))
            log.warning("region %s: %s", plan.region, row["reason"])
        else:
            stars.append((plan.region, found))
        rows.append(row)
    return stars, pd.DataFrame(rows, columns=REGION_COLUMNS)
