"""Filling the archive cache of online catalog answers (online, outside a stage run).

``skyrange catalog fetch`` (:func:`fetch_answers`) asks the online catalog the queries the
``catalog`` stage with ``provider = "vizier"`` will ask, once, and caches the answers in the
archive (``catalog_answer``): the stage itself never goes online. :func:`fetch_command` is
that command for a night and Config (named in the stage's message when an answer is missing).
"""

from __future__ import annotations

import pandas as pd

from .answers import AnswerCache, CachedProvider
from .config import CatalogConfig
from .providers import OnlineProvider
from .regions import frame_headers, plan_regions
from .vizier import VizierProvider

__all__ = ["fetch_answers", "fetch_command"]


def fetch_command(night: str, config: CatalogConfig) -> str:
    """The ``skyrange catalog fetch`` command that caches the answers ``config`` needs."""
    default = CatalogConfig()
    parts = ["skyrange", "catalog", "fetch", night, "--vizier-catalog", config.vizier_catalog]
    for key in ("mag_min", "mag_max", "margin_px", "min_separation_arcsec"):
        if getattr(config, key) != getattr(default, key):
            parts += [f"--{key.replace('_', '-')}", f"{getattr(config, key):g}"]
    return " ".join(parts)


def fetch_answers(archive, night: str, config: CatalogConfig | None = None,
                  provider: OnlineProvider | None = None, *, refresh: bool = False
                  ) -> pd.DataFrame:
    """Ask the online catalog the queries the stage will ask, and cache the answers.

    Run once, online, before the stage with ``provider = "vizier"`` (``skyrange catalog
    fetch``); answers already cached are not asked again unless ``refresh``.

    Parameters
    ----------
    archive : schemas.Archive
    night : str
    config : CatalogConfig, optional
        The stage's parameters (those that shape the query: vizier_catalog, magnitudes,
        margin, crowding distance); default the stage's defaults with provider ``vizier``.
    provider : OnlineProvider, optional
        Default :class:`VizierProvider` of ``config.vizier_catalog`` (tests pass a fake).

    Returns
    -------
    pandas.DataFrame
        Per region: ``region``, ``query_hash``, ``n_stars`` (in the answer), ``cached``
        (True if it was already in the cache).
    """
    from schemas import read_raw_header, read_table, write_table

    config = config or CatalogConfig(provider="vizier")
    provider = provider or VizierProvider(config.vizier_catalog)
    manifest = archive.manifest(night)

    def headers():
        return frame_headers(archive.find("raw_frame", night=night),
                              lambda ref: read_raw_header(ref.path))

    def load(region: str):
        path = archive.path("catalog_answer", night=night, region=region)
        return read_table("catalog_answer", path) if path.is_file() else None

    def save(region: str, table: pd.DataFrame) -> None:
        write_table("catalog_answer", table,
                    archive.path("catalog_answer", night=night, region=region))

    cache = AnswerCache(load, save)
    rows = []
    for plan in plan_regions(manifest, headers, config):
        cached = CachedProvider(provider, cache, plan.region, offline=False, refresh=refresh)
        raw = cached.raw(plan.query(config))
        rows.append({"region": plan.region, "query_hash": cached.last_key,
                     "n_stars": len(raw), "cached": bool(cached.last_from_cache)})
    return pd.DataFrame(rows, columns=["region", "query_hash", "n_stars", "cached"])
