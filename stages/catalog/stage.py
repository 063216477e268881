"""The catalog stage: the reference stars of every sky region of a night (Sec. 4.2).

For each region of the night (the manifest's regions, else regions found from the frames'
pointing guesses), the stage asks the star catalog for the stars in a box a margin larger than
the field of view, magnitudes 9-12 by default, moved by proper motion to the night's epoch,
drops the stars with a neighbour closer than ``min_separation_arcsec`` (the paper drops them:
they cause false matches) and writes the ``reference_stars`` of the region. A region with too
few stars, or without a cached online answer, is recorded with the reason in the
``catalog_regions`` table and the other regions go on.

Catalogs: ``provider = "local"`` reads the night's catalog file (the manifest's
``catalog_file``, relative to the night folder, else the night's ``stars.parquet``); a night
with neither uses the embedded all-sky default, Gaia DR3 to G 10
(:mod:`algorithms.catalog.embedded`; ``default_catalog = "none"`` refuses instead), and a
``catalog_file`` named but missing is refused (:class:`NoCatalog`). ``provider = "vizier"``
reads cached VizieR answers (``catalog_answer``), which ``skyrange catalog fetch``
(:func:`algorithms.catalog.fetch_answers`) gets once, online: the stage itself never goes
online, so a reprocessing is offline and reads the cached answer. The ``catalog_regions``
table records which catalog each region's stars came from (``provider``, ``catalog_file``,
``catalog_sha256``).

The stage is get, run, put: it reads the manifest, the frames' headers (only when the plans
need them) and opens the catalog (the night's file, the embedded one, or the cached answers of
every region, read here); the selection is :mod:`algorithms.catalog` (:func:`plan_regions`,
:func:`region_stars`, :func:`blind_stars`: tables in, tables out), which asks the catalog for
each region's box (a local file is read a few row groups a query, not whole); the stage
writes the tables.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

from algorithms.catalog import (
    DEEPER_CATALOG,
    MAG_LIMIT,
    AnswerCache,
    CachedProvider,
    CatalogConfig,
    EmbeddedProvider,
    LocalProvider,
    RegionPlan,
    VizierProvider,
    blind_stars,
    fetch_command,
    frame_headers,
    plan_regions,
    region_stars,
    unplaced_frames,
)
from schemas import NightManifest, sha256_file
from schemas.errors import CatalogError

from ..base import CannotRun, Connection, Stage, register_stage

__all__ = ["CatalogConfig", "CatalogStage", "NoCatalog"]


@register_stage
class CatalogStage(Stage):
    """Reference stars per sky region from a star catalog (Sec. 4.2)."""

    name = "catalog"
    # 2: the embedded default catalog for a night without one; 3: bright stars fill a
    # sparse region; 4: the blind solve's stars; 5 (withdrawn): a diagonal-wide box for a
    # field of unknown roll, whose stars outside the frame took the cold search's places
    # (a real DSLR frame no longer matched cold); 6: back to the camera's field
    version = "6"
    inputs = {
        "manifest": Connection("night_manifest", "regions, cameras (field of view), schedule "
                                                 "(epoch), catalog_file", prerequisite=True),
        "catalog": Connection("star_catalog", "the night's local catalog file (default "
                                              "when night.toml names no catalog_file; "
                                              "without it, the embedded Gaia DR3 to G 10)",
                              prerequisite=True, optional=True),
        "answers": Connection("catalog_answer", "cached online catalog answers "
                                                "(provider=vizier)",
                              prerequisite=True, optional=True),
        "frames": Connection("raw_frame", "headers only: pointing guesses and times, when the "
                                          "manifest lacks regions or a schedule",
                             optional=True),
    }
    outputs = {
        "stars": Connection("reference_stars", "reference stars of each region"),
        "regions": Connection("catalog_regions", "each region's query, counts, status and "
                                                 "reason"),
        "blind": Connection("blind_stars", "stars around the night's regions for the blind "
                                           "solve"),
    }
    Config = CatalogConfig

    def run_night(self, io) -> None:
        """Get the manifest, the plans' frame headers and the catalog; run the selection
        (:func:`~algorithms.catalog.region_stars`, :func:`~algorithms.catalog.blind_stars`);
        put the tables."""
        cfg = self.config
        manifest = io.manifest
        # the frames' headers, read once (plan_regions may not need them)
        headers = functools.cache(lambda: frame_headers(io.refs("frames"), io.read_header))
        plans = plan_regions(manifest, headers, cfg)
        if not plans:
            io.log.warning("night %s: no regions in the manifest and no frames to find them "
                           "from", io.night)
        local, catalog_file, catalog_sha = (None, None, None)
        if cfg.provider == "local":
            local, catalog_file, catalog_sha = self._local_provider(io, manifest)
            if isinstance(local, EmbeddedProvider):
                io.warn(f"the night has no star catalog of its own: using the embedded one, "
                        f"Gaia DR3 to G {MAG_LIMIT:g} ({local.label}), positions at J2016.0 "
                        f"without proper motions; {DEEPER_CATALOG}")
        provider_of = ((lambda region: local) if local is not None
                       else self._cached_answers(io, plans))
        blind = None
        try:
            stars, regions = region_stars(plans, provider_of, cfg, catalog_file=catalog_file,
                                          catalog_sha256=catalog_sha,
                                          embedded=isinstance(local, EmbeddedProvider))
            if local is not None and cfg.blind_radius_deg > 0:
                lost = unplaced_frames(manifest, headers())
                if lost:
                    io.warn(f"{lost} frames have no pointing guess and no region: their blind "
                            "solve searches the whole sky (its pattern index is built once "
                            "and kept in the archive's cache)")
                blind = blind_stars(local, plans, cfg, all_sky=bool(lost))
        finally:
            if local is not None:
                local.close()
        for region, table in stars:
            io.write("stars", table, region=region)
        if blind is not None:
            io.write("blind", blind)
        io.write("regions", regions)

    def _local_provider(self, io, manifest: NightManifest
                        ) -> tuple[LocalProvider | EmbeddedProvider, str, str]:
        """The night's catalog file, else the embedded default: (provider, catalog_file,
        catalog_sha256) for the ``catalog_regions`` table."""
        night_dir = Path(io.refs("manifest")[0].path).parent
        default = io.refs("catalog")
        path = (night_dir / manifest.catalog_file if manifest.catalog_file
                else Path(default[0].path) if default else night_dir / "stars.parquet")
        if not path.is_file():
            # The one place a night without a star catalog ends up. A catalog_file named
            # but missing is the user's mistake: never replaced by the default.
            if manifest.catalog_file or self.config.default_catalog == "none":
                raise NoCatalog(io.night, path, named=bool(manifest.catalog_file))
            embedded = EmbeddedProvider()
            io.depend(embedded.path)  # outside the archive: provenance tracks it by hash
            return embedded, embedded.label, embedded.sha256
        if manifest.catalog_file:
            is_artifact = bool(default) and Path(default[0].path).resolve() == path.resolve()
            if not is_artifact:
                io.depend(path)  # not an artifact: provenance tracks it by hash
        rel = path.relative_to(night_dir).as_posix() if path.is_relative_to(night_dir) \
            else str(path)
        provider = LocalProvider(path, label=rel)
        return provider, rel, sha256_file(path)

    def _cached_answers(self, io, plans: list[RegionPlan]) -> Callable[[str], CachedProvider]:
        """``provider = "vizier"``: every region's cached online answers, read here; a
        region's provider answers from them, offline (a missing answer names the fetch
        command)."""
        tables = {}
        for plan in plans:
            refs = io.refs("answers", region=plan.region)
            tables[plan.region] = io.read(refs[0]) if refs else None
        cache = AnswerCache(tables.get)
        online = VizierProvider(self.config.vizier_catalog)
        command = fetch_command(io.night, self.config)

        def provider_of(region: str) -> CachedProvider:
            return CachedProvider(online, cache, region, offline=True, fetch_command=command)

        return provider_of


class NoCatalog(CatalogError, CannotRun):
    """The night has no star catalog (``provider = "local"``): night.toml names a
    ``catalog_file`` that is missing, or it names none, there is no ``stars.parquet`` and
    ``default_catalog = "none"`` refuses the embedded one. The message says how to give one.
    The stage is not run, nor are those that need reference stars; the night goes on."""

    def __init__(self, night: str, path: Path, named: bool):
        self.path, self.problem = str(path), "file not found"
        where = ("night.toml catalog_file names it" if named
                 else "night.toml names no catalog_file and default_catalog='none' refuses "
                      "the embedded one")
        Exception.__init__(
            self, f"night {night}: no star catalog ({self.path}: file not found, {where}): "
                  f"make one there with `skyrange catalog import csv STARS.csv {self.path}` "
                  "(columns ra_deg, dec_deg, mag) or `skyrange catalog import tycho2 "
                  f"catalog.dat {self.path}`, or name yours with catalog_file in night.toml "
                  "(a new night takes one at ingest: `skyrange ingest FOLDER --night "
                  f"{night} --catalog FILE`)")

