"""Rehearsals: a night captured by simulated rigs, as the field would capture it.

``prepare_night`` writes a night's manifest, element sets and star catalog (from a simulator
scenario) without frames; ``rehearse_station`` runs the real capture session against a
:class:`~pipelines.capture.simrig.SimRig` on a virtual clock, so the night's frames, capture
logs and manifest come out exactly as a field capture writes them. ``rehearse_night`` does
what a field night does: each station captures into its own archive (its laptop), then both
are merged into the night (:mod:`.merge`), ready for ``skyrange run``.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from schemas import Archive, NightManifest, write_manifest

from .clock import VirtualClock
from .merge import MergeReport, merge_night
from .session import CaptureSession, CaptureSummary
from .simrig import Faults, SimRig, load_sky
from .slots import plan_slots

__all__ = ["prepare_night", "rehearse_station", "rehearse_night", "Rehearsal",
           "NightRehearsal", "DEFAULT_LAGS"]

#: Shutter lags of the rehearsal cameras (different on purpose: the triggers must compensate).
DEFAULT_LAGS = (0.080, 0.125)


@dataclass
class Rehearsal:
    summary: CaptureSummary
    rig: SimRig
    session: CaptureSession
    clock: VirtualClock


def prepare_night(archive: Archive, night: str, scenario, *, seed: int = 0,
                  lags: tuple[float, ...] = DEFAULT_LAGS) -> NightManifest:
    """The night's manifest (with the cameras' shutter lags), element sets and star catalog,
    planned by the simulator for ``scenario``; no frames."""
    from pipelines.simulate import simulate_night

    with tempfile.TemporaryDirectory(prefix="skyrange-plan-") as tmp:
        scratch = Archive(Path(tmp) / "archive")
        simulate_night(scratch, scenario.with_(max_pairs=1), seed=seed, night=night, workers=1)
        manifest = scratch.manifest(night)
        stations = tuple(dataclasses.replace(
            s, camera=dataclasses.replace(s.camera, shutter_lag_s=lags[i % len(lags)]))
            for i, s in enumerate(manifest.stations))
        manifest = dataclasses.replace(
            manifest, stations=stations,
            description=f"simulated: rehearsal of scenario {scenario.name} with the simulated "
                        "rig")
        write_manifest(archive.path("night_manifest", night=night), manifest)
        for art in ("tle", "star_catalog"):
            src = scratch.path(art, night=night)
            if src.exists():
                dest = archive.path(art, night=night)
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dest)
    return manifest


def rehearse_station(archive: Archive, night: str, station_id: str, tether: Path, *,
                     faults: Faults | str | None = None, seed: int = 0, fmt: str = "jpeg",
                     lead_s: float = 30.0, host_offset_s: float = 2.5,
                     host_drift_ppm: float = 25.0, render: bool = True,
                     stop_after_s: float | None = None, start_utc: float | None = None,
                     rig_options: dict | None = None,
                     config_changes: dict | None = None) -> Rehearsal:
    """Capture ``night`` at ``station_id`` with a simulated rig (virtual clock, no sleeping).

    ``faults`` may be a :class:`Faults` or its text form (seconds from the first slot).
    ``stop_after_s`` presses Ctrl-C that long after the first slot.
    """
    manifest = archive.manifest(night)
    station = manifest.station(station_id)
    slots = plan_slots(manifest.regions, manifest.schedule)
    if not slots:
        raise ValueError(f"night {night}: the schedule has no slots")
    t0 = slots[0].start_utc
    if isinstance(faults, str):
        faults = Faults.parse(faults, t0)
    clock = VirtualClock(start_utc if start_utc is not None else t0 - lead_s,
                         host_offset_s=host_offset_s, host_drift_ppm=host_drift_ppm)
    index = [s.id for s in manifest.stations].index(station_id)
    sky = load_sky(archive, night, station, roll_deg=37.0 + 11.0 * index,
                   seed=seed * 10 + index) if render else None
    rig = SimRig(clock, station, tether, faults=faults, exptime_s=slots[0].exptime_s,
                 lag_s=station.camera.shutter_lag_s, sky=sky, fmt=fmt, seed=seed * 10 + index,
                 **(rig_options or {}))
    session = CaptureSession(archive, night, station_id, rig.config(**(config_changes or {})),
                             clock=clock, opener=rig.open, disk_usage=rig.disk_usage,
                             manifest=manifest)
    if stop_after_s is not None:
        clock.call_at(t0 + stop_after_s, session.request_stop)
    summary = session.run()
    return Rehearsal(summary, rig, session, clock)


@dataclass
class NightRehearsal:
    manifest: NightManifest
    stations: dict[str, Rehearsal]  # station id -> its capture
    merges: dict[str, MergeReport]  # station id -> the merge of its archive
    station_archives: dict[str, Archive]


def rehearse_night(archive: Archive, night: str, scenario, *, seed: int = 0,
                   faults: Faults | str | None = None, fault_station: str | None = None,
                   fmt: str = "jpeg", station_root: Path | None = None,
                   render: bool = True, rig_options: dict | None = None) -> NightRehearsal:
    """A field night on simulated rigs: the night planned (manifest, element sets, star
    catalog) into each station's own archive under ``station_root`` (default: a temporary
    folder, removed afterwards), each station captured there, then both archives merged into
    ``archive``. ``faults`` go to ``fault_station`` only, or to every station if it is None.
    ``rig_options`` go to every station's :class:`SimRig` (e.g. ``gps_receiver``).
    """
    with tempfile.TemporaryDirectory(prefix="skyrange-stations-") as tmp:
        root = Path(station_root) if station_root is not None else Path(tmp)
        plan = Archive(root / "plan")
        manifest = prepare_night(plan, night, scenario, seed=seed)
        runs, merges, archives = {}, {}, {}
        for i, st in enumerate(manifest.stations):
            laptop = Archive(root / st.id / "archive")
            shutil.copytree(plan.night_dir(night), laptop.night_dir(night),
                            dirs_exist_ok=True)
            f = faults if fault_station in (None, st.id) else None
            runs[st.id] = rehearse_station(laptop, night, st.id, root / st.id / "tether",
                                           faults=f, seed=seed * 10 + i, fmt=fmt,
                                           render=render, rig_options=rig_options)
            archives[st.id] = laptop
        for st in manifest.stations:
            merges[st.id] = merge_night(archives[st.id], archive, night)
        if station_root is None:
            archives = {}
    return NightRehearsal(manifest, runs, merges, archives)
