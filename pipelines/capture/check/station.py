"""The check of a station: every check in order (:func:`check_station`), from its config file
(:func:`check_config_file`) or against a simulated rig (:func:`check_simulated`)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from schemas import Archive, ContractError

from ..clock import Clock
from ..config import ConfigError, StationConfig, read_station_config
from ..session import default_opener
from ..slots import plan_slots
from .devices import check_devices
from .night import check_catalog, check_disk, check_schedule, check_tether
from .report import OK, PROBLEM, CheckReport

__all__ = ["check_station", "check_config_file", "check_simulated"]


def check_station(config: StationConfig, *, archive: Archive, night: str | None = None,
                  station: str | None = None, clock: Clock,
                  opener: Callable[[str, int], object] = default_opener,
                  disk_usage: Callable = shutil.disk_usage, listen_s: float = 5.0,
                  catalog_file: str | os.PathLike | None = None,
                  report: CheckReport | None = None) -> CheckReport:
    """Every check of a station with a parsed ``config``; see the module doc."""
    rep = report or CheckReport()
    manifest = None
    station = station or config.station
    if night is not None:
        try:
            manifest = archive.manifest(night)
        except ContractError as exc:
            rep.add("config", PROBLEM, f"night {night}: {exc} (the night manifest is needed "
                                       "for the station's position, camera and schedule)")
    if station is None:
        rep.add("config", PROBLEM, "the config names no station: add station = \"...\" or "
                                   "give --station")
    elif manifest is not None:
        ids = [s.id for s in manifest.stations]
        if station not in ids:
            rep.add("config", PROBLEM, f"station {station!r} is not in night {night}'s "
                                       f"manifest (stations: {', '.join(ids)})")
    check_schedule(config, manifest, clock, rep)
    check_tether(config, rep)
    check_devices(config, manifest, station, clock, opener, listen_s, rep)
    check_disk(config, manifest, archive, night, disk_usage, rep)
    check_catalog(config, manifest, archive, night, catalog_file, rep)
    return rep


def check_config_file(path: str | os.PathLike, **kw) -> CheckReport:
    """Read ``STATION.toml`` (an invalid file is the first problem, and the last check)."""
    rep = CheckReport()
    try:
        config = read_station_config(path)
    except ConfigError as exc:
        rep.add("config", PROBLEM, f"{exc}: fix the file; nothing else was checked")
        return rep
    rep.add("config", OK, f"{path}: valid")
    return check_station(config, report=rep, **kw)



def check_simulated(archive: Archive, night: str, station: str, *, faults=None,
                    free_mb: float | None = None, lead_s: float = 600.0, listen_s: float = 5.0,
                    seed: int = 0, config_changes: dict | None = None) -> CheckReport:
    """The check of ``station`` against a simulated rig, ``lead_s`` before the night's first
    slot (dusk), with ``faults`` (a :class:`~.simrig.Faults` or its text form, seconds from
    the first slot: ``unplug-gps@-900+2000``, ``gps_loss@-900+2000``,
    ``mount_silent@-900+2000``) and, if given, ``free_mb`` as the disk's free space."""
    from ..clock import VirtualClock
    from ..simrig import Faults, SimRig

    manifest = archive.manifest(night)
    slots = plan_slots(manifest.regions, manifest.schedule)
    t0 = slots[0].start_utc if slots else 0.0
    if isinstance(faults, str):
        faults = Faults.parse(faults, t0)
    clock = VirtualClock(t0 - lead_s, host_offset_s=2.5, host_drift_ppm=25.0)
    st = manifest.station(station)
    tether = Path(tempfile.mkdtemp(prefix=f"skyrange-check-{station}-"))
    rig = SimRig(clock, st, tether, faults=faults, lag_s=st.camera.shutter_lag_s, seed=seed)
    clock.advance_to(clock.true_time)  # faults already on at dusk take effect
    disk_usage = rig.disk_usage
    if free_mb is not None:
        def disk_usage(path):
            total, _, _ = shutil.disk_usage(path)
            return total, total - int(free_mb * 1e6), int(free_mb * 1e6)
    try:
        return check_station(rig.config(**(config_changes or {})), archive=archive,
                             night=night, station=station, clock=clock, opener=rig.open,
                             disk_usage=disk_usage, listen_s=listen_s)
    finally:
        shutil.rmtree(tether, ignore_errors=True)
