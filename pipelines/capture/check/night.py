"""The checks of what the night needs besides the devices: a schedule that has not ended, a
writable tether folder, disk space for every scheduled frame, catalog coverage of each region."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

from schemas import CameraSpec, NightManifest, RegionSpec, ScheduleEntry, StationSpec

from ..config import StationConfig
from ..slots import plan_slots
from .report import OK, PROBLEM, WARN

__all__ = ["schedule_of", "check_schedule", "check_tether", "check_disk", "check_catalog"]


def schedule_of(config: StationConfig, manifest: NightManifest | None
                ) -> tuple[tuple[RegionSpec, ...], tuple[ScheduleEntry, ...]]:
    """The regions and schedule the capture would use: the config's, else the manifest's."""
    if config.schedule:
        return config.regions, config.schedule
    if manifest is not None:
        return manifest.regions, manifest.schedule
    return (), ()


def _free_bytes(path: Path, disk_usage: Callable) -> tuple[Path, int]:
    p = Path(path).resolve()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p, int(disk_usage(p)[2])


# -- schedule and files ----------------------------------------------------------------------

def check_schedule(config, manifest, clock, rep) -> None:
    regions, schedule = schedule_of(config, manifest)
    if not schedule:
        rep.add("config", PROBLEM, "no schedule: neither the config nor the night manifest "
                                   "has [[schedule]] entries (give the NIGHT, or add them)")
        return
    slots = plan_slots(regions, schedule)
    where = "the config" if config.schedule else "the night manifest"
    if not slots:
        rep.add("config", PROBLEM, f"the schedule of {where} has no exposure in it (each "
                                   "entry must last at least one exposure)")
        return
    first, last = slots[0].start_utc, slots[-1].start_utc
    now = clock.now()  # the laptop's clock: good enough to tell tonight from yesterday
    from astropy.time import Time

    span = f"{Time(first, format='unix').isot[:19]} to {Time(last, format='unix').isot[:19]} UTC"
    if now > last + 60:
        rep.add("config", PROBLEM, f"the schedule ({span}) is over by the laptop's clock: "
                                   "is it tonight's?")
    else:
        ahead = (first - now) / 3600
        nreg = len({s.region.id for s in slots})
        rep.add("config", OK, f"schedule from {where}: {len(slots)} exposures in "
                              f"{nreg} region{'s' if nreg > 1 else ''}, {span}"
                              + (f", starts in {ahead:.1f} h" if ahead > 0 else ""))


def check_tether(config, rep) -> None:
    folder = Path(config.tether.folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".skyrange-check-"):
            pass
    except OSError as exc:
        rep.add("config", PROBLEM, f"the tether folder {folder} cannot be written ({exc}): "
                                   "the camera software must write its frames there")
        return
    rep.add("config", OK, f"tether folder {folder} is writable")


# -- disk and catalog ------------------------------------------------------------------------

def check_disk(config, manifest, archive, night, disk_usage, rep) -> None:
    regions, schedule = schedule_of(config, manifest)
    n = len(plan_slots(regions, schedule)) if schedule else 0
    target = archive.night_dir(night) if night else archive.root
    where, free = _free_bytes(target, disk_usage)
    need = (n * config.frame_mb + config.min_free_mb) * 1e6
    text = (f"{free / 1e6:,.0f} MB free on {where}; the schedule needs {n} frames x "
            f"{config.frame_mb:g} MB + {config.min_free_mb:g} MB reserve = {need / 1e6:,.0f} MB")
    if free < need:
        frames = max(int((free / 1e6 - config.min_free_mb) // max(config.frame_mb, 1e-9)), 0)
        rep.add("disk", PROBLEM, f"{text}: only about {frames} frames fit; free some space "
                                 "(the capture stops before the disk is full)")
    else:
        rep.add("disk", OK, text)


def check_catalog(config, manifest, archive, night, catalog_file, rep) -> None:
    from algorithms.catalog import (
        CatalogConfig,
        EmbeddedProvider,
        LocalProvider,
        plan_regions,
        select_reference_stars,
    )

    regions, schedule = schedule_of(config, manifest)
    used = {e.region for e in schedule}
    if not used:
        return
    cfg = CatalogConfig()
    if manifest is None:
        manifest = NightManifest("check", (StationSpec("x", 0.0, 0.0, 0.0,
                                                       camera=CameraSpec()),))
    plan_manifest = NightManifest(manifest.night, manifest.stations, tuple(
        r for r in regions if r.id in used), tuple(schedule), manifest.tle_file,
        manifest.catalog_file)
    path = Path(catalog_file) if catalog_file else None
    embedded = False
    if path is None and night is not None:
        night_dir = archive.night_dir(night)
        path = night_dir / (manifest.catalog_file or "stars.parquet")
        if not path.exists():
            answers = [r for r in plan_manifest.regions
                       if archive.path("catalog_answer", night=night, region=r.id).exists()]
            if answers and len(answers) == len(plan_manifest.regions):
                rep.add("catalog", OK, f"cached online catalog answers for all "
                                       f"{len(answers)} regions (provider=vizier)")
                return
            rep.add("catalog", WARN, f"no star catalog of the night's own ({path} is missing): "
                                     "the embedded Gaia DR3 to G 10 will be used; a deeper one "
                                     "(skyrange catalog import) helps small fields")
            path = None
            embedded = True
    if path is None and not embedded:
        rep.add("catalog", WARN, "catalog coverage not checked: give the NIGHT (its catalog "
                                 "file) or --catalog FILE")
        return
    try:
        provider = EmbeddedProvider() if embedded else LocalProvider(path)
    except Exception as exc:  # CatalogError and friends: said in words
        rep.add("catalog", PROBLEM, f"the star catalog cannot be read: {exc}")
        return
    name = "the embedded catalog" if embedded else path.name
    try:
        for plan in plan_regions(plan_manifest, lambda: [], cfg):
            _, counts = select_reference_stars(provider, plan, cfg)
            n = counts["n_stars"]
            where = f"region {plan.region} (RA {plan.ra_deg:.2f}, Dec {plan.dec_deg:+.2f})"
            if n < cfg.min_stars:
                rep.add("catalog", PROBLEM,
                        f"{where}: {n} reference stars of mag {cfg.mag_min:g}-{cfg.mag_max:g} "
                        f"in {name} (the star matching needs {cfg.min_stars}): the "
                        "catalog does not cover this region; extract a catalog that does, "
                        "or check the region's coordinates")
            else:
                rep.add("catalog", OK, f"{where}: {n} reference stars in {name}")
    finally:
        provider.close()

