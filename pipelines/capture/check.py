"""``skyrange check``: is a station ready for the night? Run it at dusk.

Checks, in order, each problem said in plain words with what to do about it:

1. the configuration file is valid, names a station of the night, and there is a schedule
   that has not ended; the tether folder can be written;
2. the devices answer: the GPS receiver sends valid NMEA, the trigger adapter's lines can be
   set (the shutter is not fired), the mount echoes, gives its version and is aligned;
3. GPS fix and time source: a valid fix, PPS edges (GPS-PPS time to 1 ms) or only NMEA (time to
   a few hundred ms: said so), the receiver's position against the manifest's station;
4. disk space for the schedule: every scheduled frame plus the reserve (``min_free_mb``);
5. catalog coverage: the reference stars the catalog stage would find in each scheduled region
   (the night's local catalog file, or the cached online answers).

The checks run on the clock and the port opener they are given, so the simulated rig (with its
faults) stands in for the devices in the tests, as it does for the capture.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from schemas import (
    Archive,
    CameraSpec,
    ContractError,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationSpec,
)

from .clock import Clock
from .config import ConfigError, StationConfig, read_station_config
from .gps import GpsReceiver
from .nexstar import MountError, NexStar
from .ports import Link, PortError
from .session import default_opener, plan_slots
from .trigger import CameraTrigger, idle_lines

__all__ = ["Finding", "CheckReport", "check_station", "check_config_file"]

OK, WARN, PROBLEM = "ok", "warning", "problem"


@dataclass
class Finding:
    topic: str  # config, gps, time, trigger, mount, disk, catalog
    level: str  # ok, warning, problem
    message: str


@dataclass
class CheckReport:
    findings: list[Finding] = field(default_factory=list)

    def add(self, topic: str, level: str, message: str) -> None:
        self.findings.append(Finding(topic, level, message))

    @property
    def problems(self) -> list[Finding]:
        return [f for f in self.findings if f.level == PROBLEM]

    @property
    def ok(self) -> bool:
        return not self.problems

    def topics(self, level: str = PROBLEM) -> set[str]:
        return {f.topic for f in self.findings if f.level == level}

    def lines(self) -> list[str]:
        mark = {OK: "ok     ", WARN: "WARNING", PROBLEM: "PROBLEM"}
        out = [f"{mark[f.level]} {f.topic:8s} {f.message}" for f in self.findings]
        n, w = len(self.problems), sum(f.level == WARN for f in self.findings)
        out.append("ready for the night" + (f" ({w} warnings)" if w else "") if not n else
                   f"NOT READY: {n} problem{'s' if n > 1 else ''} to fix before the night"
                   + (f", {w} warnings" if w else ""))
        return out


def _schedule(config: StationConfig, manifest: NightManifest | None
              ) -> tuple[tuple[RegionSpec, ...], tuple[ScheduleEntry, ...]]:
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
    _check_schedule(config, manifest, clock, rep)
    _check_tether(config, rep)
    _check_devices(config, manifest, station, clock, opener, listen_s, rep)
    _check_disk(config, manifest, archive, night, disk_usage, rep)
    _check_catalog(config, manifest, archive, night, catalog_file, rep)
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


# -- schedule and files ----------------------------------------------------------------------

def _check_schedule(config, manifest, clock, rep) -> None:
    regions, schedule = _schedule(config, manifest)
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


def _check_tether(config, rep) -> None:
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


# -- devices ---------------------------------------------------------------------------------

def _open(topic, name, spec, opener, rep) -> object | None:
    try:
        return opener(spec.url, spec.baudrate)
    except (OSError, ValueError) as exc:
        rep.add(topic, PROBLEM, f"cannot open {spec.url} ({exc}): is the {name} plugged in, "
                                "and is this its port?")
        return None


def _check_devices(config, manifest, station, clock, opener, listen_s, rep) -> None:
    _check_gps(config, manifest, station, clock, opener, listen_s, rep)
    _check_trigger(config, clock, opener, rep)
    _check_mount(config, clock, opener, rep)


def _check_gps(config, manifest, station, clock, opener, listen_s, rep) -> None:
    spec = config.gps_port
    port = _open("gps", "GPS receiver", spec, opener, rep)
    if port is None:
        rep.add("time", PROBLEM, "no GPS: no time source (the capture needs GPS time)")
        return
    opened = iter([port])
    link = Link("gps", lambda: next(opened, None) or opener(spec.url, spec.baudrate), clock)
    gps = GpsReceiver(link, config.gps, clock)
    t_end = clock.now() + listen_s
    stamp = None
    try:
        while clock.now() < t_end:
            gps.poll()
            if gps.fix and gps.model.pps_ok and gps.stamp(clock.now()) is not None \
                    and len(gps.model.pairs) >= 3:
                break
            clock.sleep(config.poll_s)
        gps.poll()
        m = gps.model
        stamp = gps.stamp(clock.now())
        errors = m.errors["bad_sentence"] + m.reader.stats.get("partial", 0)
        valid = (m.date is not None or m.epoch is not None or m.last_valid > -math.inf
                 or m.sats_used is not None)
        if not valid and not m.fix:
            garbage = m.reader.stats.get("garbage_bytes", 0) + errors
            rep.add("gps", PROBLEM,
                    f"the GPS receiver on {spec.url} sent no valid NMEA in {listen_s:g} s"
                    + (f" (only garbage: {garbage} bad bytes or lines; wrong baud rate? "
                       f"configured {spec.baudrate})" if garbage else
                       ": is it powered, and is this its port?"))
        else:
            rep.add("gps", OK, f"the GPS receiver on {spec.url} answers"
                               + (f" ({errors} bad NMEA lines dropped)" if errors else ""))
        if m.fix:
            sats = f", {m.sats_used} satellites" if m.sats_used else ""
            rep.add("gps", OK, f"GPS fix{sats}" + _position_note(m.position, manifest,
                                                                   station))
        elif valid:
            rep.add("gps", PROBLEM, f"no GPS fix after {listen_s:g} s: put the antenna under "
                                    "open sky and wait; the capture waits at most "
                                    f"{config.fix_wait_s:g} s for a fix before the first "
                                    "frame, and frames without a fix are flagged")
        if stamp is None:
            rep.add("time", PROBLEM, "no GPS time: frames cannot be time-tagged")
        elif stamp.source == "GPS-PPS" and m.fix:
            off = stamp.utc - clock.now()
            rep.add("time", OK, f"time from GPS PPS on {config.gps.pps_line}, +-"
                                f"{stamp.unc_s * 1000:.1f} ms (the laptop clock is "
                                f"{off:+.2f} s off: no matter, frames use GPS time)")
        elif config.gps.pps_line is None:
            rep.add("time", WARN, f"no PPS wired (pps_line = \"none\"): time from NMEA only, "
                                  f"+-{config.gps.nmea_unc_s:g} s: ranges will be poor; wire "
                                  "the receiver's PPS to DCD or CTS")
        else:
            rep.add("time", PROBLEM,
                    f"no PPS edges on {config.gps.pps_line}: time from NMEA only, +-"
                    f"{stamp.unc_s:.2f} s (a satellite moves kilometres in that time): check "
                    "the PPS wire and pps_line/pps_polarity in the config")
    except PortError as exc:
        rep.add("gps", PROBLEM, f"the GPS receiver on {spec.url} failed while read ({exc})")
    finally:
        gps.close()


def _position_note(position, manifest, station) -> str:
    if position is None or manifest is None or station is None:
        return ""
    try:
        st = manifest.station(station)
    except KeyError:
        return ""
    from geometry import geodetic_to_itrs_km

    lat, lon, h = position
    a = geodetic_to_itrs_km(lat, lon, st.height_m if h is None else h)
    b = geodetic_to_itrs_km(st.lat_deg, st.lon_deg, st.height_m)
    d = float(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)) ** 0.5) * 1000
    note = f", {d:.0f} m from {station}'s position in the manifest"
    if d > 100:
        note += " (MORE THAN 100 m: is the manifest's position right?)"
    return note


def _check_trigger(config, clock, opener, rep) -> None:
    try:
        port = opener(config.trigger_port.url, config.trigger_port.baudrate,
                      lines=idle_lines(config.trigger))  # opened not firing
    except (OSError, ValueError) as exc:
        rep.add("trigger", PROBLEM, f"cannot open {config.trigger_port.url} ({exc}): is the "
                                    "trigger adapter plugged in, and is this its port?")
        return
    trigger = None
    try:
        trigger = CameraTrigger(port, config.trigger, clock)  # sets both contacts open
        rep.add("trigger", OK, f"trigger adapter on {config.trigger_port.url}: "
                               f"{config.trigger.shutter_line} line set (shutter not fired; "
                               "take a test frame to see the camera answer)")
    except (PortError, OSError, ValueError) as exc:
        rep.add("trigger", PROBLEM, f"the trigger adapter on {config.trigger_port.url} "
                                    f"does not take its lines ({exc})")
    finally:
        with contextlib.suppress(OSError, ValueError, PortError):
            if trigger is not None:
                trigger.close()  # the lines left not firing
            else:
                port.close()


def _check_mount(config, clock, opener, rep) -> None:
    if config.mount_port is None:
        rep.add("mount", OK, "no [mount] in the config: the telescope is pointed by hand")
        return
    port = _open("mount", "mount", config.mount_port, opener, rep)
    if port is None:
        return
    url = config.mount_port.url
    try:
        mount = NexStar(port, clock, config.mount)
        if not mount.echo("k"):
            raise MountError("wrong echo")
        fw = mount.firmware()
        aligned = mount.alignment_complete()
        rep.add("mount", OK, f"the mount on {url} answers (hand controller version "
                             f"{fw.text}; {'precise' if fw.has('precise') else '16-bit'} "
                             "positions)")
        if not fw.has("T"):
            rep.add("mount", WARN, f"hand controller {fw.text} cannot set tracking by serial "
                                   "(1.6+): set the tracking mode on the hand controller")
        if not aligned:
            rep.add("mount", PROBLEM, "the mount reports no alignment: align it on stars "
                                      "before the night, or its gotos miss the regions")
    except (MountError, PortError) as exc:
        rep.add("mount", PROBLEM, f"the mount on {url} does not answer ({exc}): is the hand "
                                  "controller on, past its start-up screens, and the cable "
                                  "in its port?")
    finally:
        with contextlib.suppress(OSError, ValueError, PortError):
            port.close()


# -- disk and catalog ------------------------------------------------------------------------

def _check_disk(config, manifest, archive, night, disk_usage, rep) -> None:
    regions, schedule = _schedule(config, manifest)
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


def _check_catalog(config, manifest, archive, night, catalog_file, rep) -> None:
    from stages.catalog.embedded import EmbeddedProvider
    from stages.catalog.providers import LocalProvider
    from stages.catalog.stage import CatalogConfig, plan_regions, select_reference_stars

    regions, schedule = _schedule(config, manifest)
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


def check_simulated(archive: Archive, night: str, station: str, *, faults=None,
                    free_mb: float | None = None, lead_s: float = 600.0, listen_s: float = 5.0,
                    seed: int = 0, config_changes: dict | None = None) -> CheckReport:
    """The check of ``station`` against a simulated rig, ``lead_s`` before the night's first
    slot (dusk), with ``faults`` (a :class:`~.simrig.Faults` or its text form, seconds from
    the first slot: ``unplug-gps@-900+2000``, ``gps_loss@-900+2000``,
    ``mount_silent@-900+2000``) and, if given, ``free_mb`` as the disk's free space."""
    from .clock import VirtualClock
    from .simrig import Faults, SimRig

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
