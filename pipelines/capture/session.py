"""A station's capture run: schedule -> slews, GPS-timed triggers, frames into the archive.

The session is single-threaded and waits only through its clock, so the simulated rig runs it
on a virtual clock (a rehearsed hour in seconds). While it waits it keeps reading the GPS and
logging what changes. It keeps going through faults, each one logged in the capture log
(:mod:`.caplog`): a lost fix (frames flagged, time held over), garbage NMEA, a silent mount
(probed again), a frame that never arrives (missed), an unplugged device (reopened with
backoff), a nearly full disk (stops before writing). Ctrl-C stops after the current frame; a
restart continues the numbering from the capture log and the files, never overwriting a frame.

Triggers are aimed so that the *shutter* opens at the scheduled start: the trigger goes out
``shutter_lag_s`` earlier, and DATE-OBS is the GPS-stamped trigger plus the lag.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import logging
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from astropy.io import fits
from astropy.time import Time

from schemas import Archive, FrameHeader, NightManifest, RegionSpec, write_raw_frame

from .caplog import CaptureLog, frame_id_for, frame_number
from .clock import Clock
from .config import StationConfig
from .gps import GpsReceiver, TimeStamp
from .nexstar import MountError, NexStar, to_mount_coords
from .ports import Link, LinkEvent, PortError, close_in_state, open_serial
from .tether import (
    TetherFolder,
    UnsupportedFrame,
    keep_original,
    load_first,
    original_path,
)
from .trigger import CameraTrigger, idle_lines

__all__ = ["Slot", "plan_slots", "CaptureSession", "CaptureSummary", "to_mount_coords"]

log = logging.getLogger("skyrange.capture")


@dataclass(frozen=True)
class Slot:
    region: RegionSpec
    start_utc: float  # scheduled shutter opening (POSIX UTC)
    exptime_s: float
    cadence_s: float


def _posix(iso: str) -> float:
    return float(Time(iso, scale="utc").unix)


def plan_slots(regions, schedule) -> list[Slot]:
    """Every exposure of the schedule: from start, every cadence, while it ends by the end."""
    by_id = {r.id: r for r in regions}
    slots = []
    for e in schedule:
        t0, t1 = _posix(e.start_utc), _posix(e.end_utc)
        n = int(math.floor((t1 - t0 - e.exptime_s) / e.cadence_s + 1e-9)) + 1
        slots += [Slot(by_id[e.region], t0 + k * e.cadence_s, e.exptime_s, e.cadence_s)
                  for k in range(max(n, 0))]
    return sorted(slots, key=lambda s: s.start_utc)



@dataclass
class CaptureSummary:
    captured: int = 0
    missed: int = 0
    skipped: int = 0
    unconvertible: int = 0
    reason: str = ""
    frames: list[str] = field(default_factory=list)


class _Stop(Exception):
    pass


def default_opener(url: str, baudrate: int, lines: dict[str, bool] | None = None):
    """A device's serial port, as the capture opens it unless given an opener (non-blocking)."""
    return open_serial(url, baudrate, timeout=0.0, lines=lines)


class CaptureSession:
    """One station's capture of one night into ``archive``.

    Parameters
    ----------
    opener : callable(url, baudrate) -> port
        Opens a device's port (default pyserial; the simulated rig passes its own).
    disk_usage : callable(path) -> (total, used, free)
        ``shutil.disk_usage`` by default (the rig fakes a full disk).
    """

    def __init__(self, archive: Archive, night: str, station: str, config: StationConfig, *,
                 clock: Clock, opener: Callable[[str, int], object] = default_opener,
                 disk_usage: Callable[[Path], tuple] = shutil.disk_usage,
                 manifest: NightManifest | None = None):
        if config.station is not None and config.station != station:
            raise ValueError(f"the station config is for {config.station!r}, not {station!r}")
        self.archive, self.night, self.station_id = archive, night, station
        self.config, self.clock = config, clock
        self.manifest = manifest or archive.manifest(night)
        self.station = self.manifest.station(station)
        self.camera = self.station.camera
        self.lag = (config.shutter_lag_s if config.shutter_lag_s is not None
                    else self.camera.shutter_lag_s)
        regions = config.regions or self.manifest.regions
        schedule = config.schedule or self.manifest.schedule
        self.slots = plan_slots(regions, schedule)
        self.disk_usage = disk_usage
        self.log = CaptureLog(archive, night, station)
        self.summary = CaptureSummary()
        self._stop = False
        self._in_frame = False
        self._stop_logged = False
        self._position_checked = False

        def link(name, spec):
            return Link(name, lambda: opener(spec.url, spec.baudrate), clock,
                        backoff_s=config.backoff_s, on_event=self._link_event)

        self.gps = GpsReceiver(link("gps", config.gps_port), config.gps, clock)
        spec, idle = config.trigger_port, idle_lines(config.trigger)
        self.trigger_link = Link("trigger",  # opened with its lines not firing, kept open
                                 lambda: opener(spec.url, spec.baudrate, lines=idle), clock,
                                 backoff_s=config.backoff_s, on_event=self._link_event,
                                 # a failed or closed port keeps its lines not firing (HUPCL
                                 # would drop them: with polarity "clear", the contact closes)
                                 closer=lambda port: close_in_state(port, idle))
        self.mount_link = link("mount", config.mount_port) if config.mount_port else None
        self.tether = TetherFolder(config.tether, clock, wait=self._idle_for)
        self._trigger: CameraTrigger | None = None
        self._trigger_gen = -1
        self._mount_ok = True
        self._mount_next_probe = -math.inf
        self._nexstar: NexStar | None = None
        self._nexstar_gen = -1
        self._firmware_logged = False
        self.pointed: str | None = None
        self.target_region: str | None = None
        self._largest_file = 0
        self.next_number = self._first_free_number()

    # -- logging ------------------------------------------------------------------------------
    def _event(self, event: str, detail: str | None = None, **kw) -> None:
        if "gps_fix" not in kw:
            kw["gps_fix"] = self.gps.fix
        log.info("%s %s: %s", self.station_id, event, detail or kw.get("frame_id", ""))
        self.log.append(event, detail=detail, **kw)

    def _link_event(self, e: LinkEvent) -> None:
        self._event(e.kind, f"{e.device}: {e.detail}")
        if e.device == "mount" and e.kind == "device_lost":
            self._mount_ok = False

    def request_stop(self) -> None:
        """Stop after the current frame (what Ctrl-C does)."""
        self._stop = True

    # -- waiting ------------------------------------------------------------------------------
    def _poll(self) -> None:
        self.gps.poll()
        for ev in self.gps.model.drain_events():
            st = self.gps.stamp(self.clock.now())
            self._event(ev.kind, ev.detail, time_source=st.source if st else None,
                        time_unc_s=st.unc_s if st else None)
        if not self._position_checked and self.gps.model.position is not None:
            self._position_checked = True
            self._check_position()
        if self._stop and not self._in_frame:
            if not self._stop_logged:
                self._stop_logged = True
                self._event("stop_requested", "stopping (no frame in progress)")
            raise _Stop("stopped by the operator")

    def _idle_until(self, host_t: float | Callable[[], float], *, probe: bool = True) -> None:
        """Wait until host time ``host_t`` (or a target recomputed as the GPS model improves),
        reading the GPS and probing a silent mount meanwhile."""
        target = host_t if callable(host_t) else (lambda: host_t)
        while True:
            self._poll()
            left = target() - self.clock.now()
            if left <= 0:
                return
            if probe and left > self.config.mount.timeout_s + 1.0:
                self._maybe_probe_mount()
                left = target() - self.clock.now()
                if left <= 0:
                    return
            self.clock.sleep(min(self.config.poll_s, left))

    def _idle_for(self, seconds: float) -> None:
        self._idle_until(self.clock.now() + seconds, probe=False)

    def _wait_precise(self, host_t: float) -> None:
        """For the trigger: read the GPS until just before ``host_t``, then sleep to it."""
        self._idle_until(host_t - self.config.poll_s, probe=False)
        self.clock.sleep_until(host_t)

    # -- time ---------------------------------------------------------------------------------
    def _stamp(self, host_t: float) -> TimeStamp | None:
        return self.gps.stamp(host_t)

    def _utc_now(self) -> float | None:
        st = self._stamp(self.clock.now())
        return None if st is None else st.utc

    def _host_for(self, utc: float) -> float:
        now = self.clock.now()
        st = self._stamp(now)
        return now + (utc - st.utc) if st is not None else utc

    def _check_position(self) -> None:
        from geometry import geodetic_to_itrs_km

        lat, lon, h = self.gps.model.position
        h = self.station.height_m if h is None else h
        a = geodetic_to_itrs_km(lat, lon, h)
        b = geodetic_to_itrs_km(self.station.lat_deg, self.station.lon_deg, self.station.height_m)
        dist_m = float(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)) ** 0.5) * 1000
        word = "agrees with" if dist_m < 100 else "DIFFERS from"
        self._event("gps_position", f"GPS at {lat:.6f} {lon:.6f} {h:.0f} m: {dist_m:.0f} m from "
                                    f"the manifest's station ({word} it; OBSGEO from the "
                                    "manifest)")

    # -- the run ------------------------------------------------------------------------------
    def _first_free_number(self) -> int:
        used = self.log.last_frame_number()
        for ref in self.archive.find("raw_frame", night=self.night, station=self.station_id):
            n = frame_number(self.station_id, ref["frame"])
            if n is not None:
                used = max(used, n)
        return used + 1

    def run(self) -> CaptureSummary:
        done = [r["trigger_time"] for r in self.log.rows
                if r["event"] in ("captured", "missed", "unconvertible")
                and r["trigger_time"] is not None]
        done_utc = [t.timestamp() for t in done]
        resumed = f"; resuming at frame {self.next_number}" if self.next_number > 1 else ""
        self._event("session_start",
                    f"{len(self.slots)} slots in the schedule; shutter lag {self.lag:g} s; "
                    f"trigger {self.config.trigger.mode} on {self.config.trigger.shutter_line}; "
                    f"PPS {self.config.gps.pps_line or 'none'}{resumed}")
        reason = "schedule done"
        self._started_utc = math.inf
        try:
            if self.slots and self._get_trigger() is not None:  # open it once, now, not at
                lines = idle_lines(self.config.trigger)  # the first slot
                self._event("trigger_ready", "trigger port open, lines not firing: "
                            + ", ".join(f"{k.upper()} {'asserted' if v else 'released'}"
                                        for k, v in lines.items())
                            + "; kept open through the night")
            self._wait_for_time()
            self._started_utc = self._utc_now() or math.inf
            for i, slot in enumerate(self.slots):
                self._next_slot = self.slots[i + 1] if i + 1 < len(self.slots) else None
                trig = slot.start_utc - self.lag
                if any(abs(trig - t) < slot.cadence_s / 2 for t in done_utc):
                    continue
                now = self._utc_now()
                if now is not None and trig < now - self.config.late_s:
                    if trig >= self._started_utc:  # passed while this session was busy
                        self._skip(slot, "late (the slot passed during a slew or a fault)")
                    continue  # before this session: a restart goes on from now
                if self._stop:
                    raise _Stop("stopped by the operator")
                self.target_region = slot.region.id
                if self.pointed != slot.region.id:
                    self._point(slot.region, slot.start_utc)
                if not self._capture(slot):
                    reason = "disk full"
                    break
                if self._stop:
                    self._stop_logged = True
                    self._event("stop_requested", "stopping after the frame in progress")
                    raise _Stop("stopped by the operator")
        except _Stop as exc:
            reason = str(exc)
        finally:
            self.summary.reason = reason
            self._event("session_end", f"{reason}: {self.summary.captured} captured, "
                                       f"{self.summary.missed} missed, {self.summary.skipped} "
                                       f"skipped, {self.summary.unconvertible} unconvertible")
            self.gps.close()
            if self._trigger is not None and self._trigger_gen == self.trigger_link.generation \
                    and self.trigger_link.current is not None:
                with contextlib.suppress(OSError, ValueError):
                    self._trigger.close()  # lines left not firing (HUPCL considered)
            self.trigger_link.close()
            if self.mount_link:
                self.mount_link.close()
        return self.summary

    def _wait_for_time(self) -> None:
        """Before the first slot: wait for a GPS fix and time (at most ``fix_wait_s``)."""
        if not self.slots:
            return
        deadline = self.clock.now() + self.config.fix_wait_s

        def ready() -> bool:
            self._poll()
            return self.gps.fix and self.gps.stamp(self.clock.now()) is not None

        while not ready() and self.clock.now() < deadline:
            utc = self._utc_now()
            if utc is not None and utc > self.slots[-1].start_utc:
                return
            self.clock.sleep(self.config.poll_s)

    # -- mount --------------------------------------------------------------------------------
    def _mount(self) -> NexStar | None:
        """The mount's driver, one per opening of its port (it asks the firmware once)."""
        if self.mount_link is None:
            return None
        port = self.mount_link.port()
        if port is None:
            return None
        if self._nexstar is None or self._nexstar_gen != self.mount_link.generation:
            self._nexstar = NexStar(port, self.clock, self.config.mount)
            self._nexstar_gen = self.mount_link.generation
        return self._nexstar

    def _mount_failed(self, exc: Exception) -> None:
        if isinstance(exc, PortError):
            self.mount_link.failed(exc)
        elif self._mount_ok:
            self._event("mount_silent", f"{exc}; frames go on, the mount is asked again every "
                                        f"{self.config.mount_probe_s:g} s")
        self._mount_ok = False
        self._mount_next_probe = self.clock.now() + self.config.mount_probe_s

    def _maybe_probe_mount(self) -> None:
        if self.mount_link is None or self._mount_ok or self.clock.now() < self._mount_next_probe:
            return
        self._mount_next_probe = self.clock.now() + self.config.mount_probe_s
        mount = self._mount()
        if mount is None:
            return
        try:
            quick = NexStar(mount.port, self.clock,
                            dataclasses.replace(self.config.mount, retries=0))
            if not quick.echo("k"):
                raise MountError("mount: wrong echo")
        except (MountError, PortError) as exc:
            self._mount_failed(exc)
            return
        self._mount_ok = True
        self._event("mount_back", "the mount answers again")
        if self.target_region is not None and self.pointed != self.target_region:
            region = next(s.region for s in self.slots if s.region.id == self.target_region)
            self._point(region, self._utc_now() or 0.0)

    def _point(self, region: RegionSpec, utc: float) -> None:
        """Goto ``region``, wait for the goto to end and the mount to settle, check it."""
        if self.mount_link is None:
            self.pointed = region.id  # a manually pointed telescope
            return
        mount = self._mount()
        if mount is None:
            self._event("slew_failed", f"{region.id}: mount not connected")
            self._mount_ok = False
            return
        c = self.config.mount
        try:
            fw = mount.firmware()
            if not self._firmware_logged:
                self._firmware_logged = True
                self._event("mount_firmware", f"hand controller {fw.text}: "
                            + ("precise" if fw.has("precise") else "16-bit")
                            + " positions, tracking mode "
                            + ("read and set" if fw.has("t") else
                               "set, not read" if fw.has("T") else
                               "not settable (set it on the hand controller)")
                            + f"; goto coordinates {c.epoch}")
            if not mount.alignment_complete():
                self._event("slew_failed", f"{region.id}: the mount reports no alignment; "
                                           "going anyway")
            mode = self.config.tracking or (
                "eq-north" if self.station.lat_deg >= 0 else "eq-south")
            mount.ensure_tracking(mode)
            ra, dec = to_mount_coords(region.ra_deg, region.dec_deg, utc, c.epoch)
            mount.goto_radec(ra, dec)
            t0 = self.clock.now()
            self.pointed = None
            while mount.goto_in_progress():
                if self.clock.now() - t0 > c.goto_timeout_s:
                    mount.cancel_goto()
                    self._event("slew_failed", f"{region.id}: goto did not end in "
                                               f"{c.goto_timeout_s:g} s; cancelled")
                    return
                self._idle_for(0.5)
            self._idle_for(c.settle_s)
            got_ra, got_dec = mount.get_radec()
        except (MountError, PortError) as exc:
            self._mount_failed(exc)
            self._event("slew_failed", f"{region.id}: {exc}")
            return
        if not self._mount_ok:
            self._mount_ok = True
            self._event("mount_back", "the mount answers again")
        from geometry import angular_separation, radec_to_unit

        sep = math.degrees(float(angular_separation(
            radec_to_unit(math.radians(ra), math.radians(dec)),
            radec_to_unit(math.radians(got_ra), math.radians(got_dec)))))
        if sep > c.tolerance_deg:
            self._event("slew_failed", f"{region.id}: the mount reports {got_ra:.3f} "
                                       f"{got_dec:+.3f}, {sep:.2f} deg from the target")
            return
        self.pointed = region.id
        self._event("slew", f"{region.id}: at {got_ra:.4f} {got_dec:+.4f} ({c.epoch}), "
                            f"{sep * 3600:.0f} arcsec from the target, in "
                            f"{self.clock.now() - t0:.0f} s")

    # -- one frame ------------------------------------------------------------------------------
    def _get_trigger(self) -> CameraTrigger | None:
        for _ in range(2):  # a dead port is found by using it; then one immediate reopen
            port = self.trigger_link.port()
            if port is None:
                return None
            if self._trigger is not None and self._trigger_gen == self.trigger_link.generation:
                try:
                    self._trigger.release()
                    return self._trigger
                except PortError as exc:
                    self.trigger_link.failed(exc)
                    continue
            try:
                self._trigger = CameraTrigger(port, self.config.trigger, self.clock,
                                              wait_until=self._wait_precise)
            except PortError as exc:
                self.trigger_link.failed(exc)
                continue
            self._trigger_gen = self.trigger_link.generation
            return self._trigger
        return None

    def _disk_ok(self, pending: str | None = None) -> bool:
        folder = self.archive.night_dir(self.night)
        folder.mkdir(parents=True, exist_ok=True)
        free = self.disk_usage(folder)[2]
        need = (self.config.min_free_mb * 1e6
                + max(self.config.frame_mb * 1e6, 3 * self._largest_file))
        if free >= need:
            return True
        self._event("disk_full", f"{free / 1e6:.0f} MB free, {need / 1e6:.0f} MB needed "
                                 "(reserve + one frame): capture stopped before writing"
                                 + (f"; {pending}" if pending else ""))
        return False

    def _skip(self, slot: Slot, why: str) -> None:
        self.summary.skipped += 1
        self._event("skipped", f"slot {Time(slot.start_utc, format='unix').isot} "
                               f"({slot.region.id}): {why}")

    def _new_frame_id(self) -> str:
        while True:
            fid = frame_id_for(self.station_id, self.next_number)
            self.next_number += 1
            if not self.archive.path("raw_frame", night=self.night, station=self.station_id,
                                     frame=fid).exists():
                return fid

    def _capture(self, slot: Slot) -> bool:
        """Trigger, stamp, wait for the file, convert, log. False: stop (disk full)."""
        trig_utc = slot.start_utc - self.lag
        self._idle_until(lambda: self._host_for(trig_utc) - 0.5)
        if not self._disk_ok():
            return False
        if self._stamp(self.clock.now()) is None:
            self._skip(slot, "no GPS time yet")
            return True
        trigger = self._get_trigger()
        if trigger is None:
            self._skip(slot, "trigger adapter not connected")
            return True
        host_t = self._host_for(trig_utc)
        if host_t < self.clock.now() - self.config.late_s:
            self._skip(slot, "late")
            return True
        known = self.tether.snapshot()
        self._in_frame = True
        try:
            return self._expose_and_ingest(slot, trigger, host_t, known)
        finally:
            self._in_frame = False

    def _expose_and_ingest(self, slot: Slot, trigger: CameraTrigger, host_t: float,
                           known: dict) -> bool:
        try:
            rec = trigger.expose(host_t, slot.exptime_s)
        except PortError as exc:
            self.trigger_link.failed(exc)
            if trigger.opened is None:
                self._skip(slot, f"trigger adapter failed before the shutter: {exc}")
                return True
            self.summary.missed += 1
            st = self._stamp(trigger.opened)
            self._event("missed", f"trigger adapter failed during the exposure: {exc}",
                        frame_id=self._new_frame_id(), trigger_utc=st.utc,
                        date_obs_utc=st.utc + self.lag, time_source=st.source,
                        time_unc_s=st.unc_s, gps_fix=st.fix)
            return True
        fid = self._new_frame_id()
        st_open, st_close = self._stamp(rec.open_host), self._stamp(rec.close_host)
        if rec.mode == "bulb":
            exptime = st_close.utc - st_open.utc
            end_host = rec.close_host + self.lag
        else:
            exptime = slot.exptime_s
            end_host = rec.open_host + self.lag + exptime
        unc = math.hypot(st_open.unc_s, rec.call_unc_s)
        times = dict(frame_id=fid, trigger_utc=st_open.utc, date_obs_utc=st_open.utc + self.lag,
                     exptime_s=exptime, time_source=st_open.source, time_unc_s=unc,
                     gps_fix=st_open.fix)
        self._idle_until(end_host, probe=False)
        after = self.tether.snapshot()
        for name in self.tether.new_since(known):
            self._event("stray_file", f"{name} appeared during the exposure of {fid}: not "
                                      "its frame (a late one?), left in the tether folder")
        deadline = end_host + self.config.tether.timeout_s
        nxt = getattr(self, "_next_slot", None)
        if nxt is not None:  # waiting never costs the next slot
            ready = self._host_for(nxt.start_utc - self.lag) - self.config.trigger.focus_lead_s
            deadline = min(deadline, max(ready - 0.3, end_host))
        files = self.tether.wait_for_frame(after, deadline)
        full = end_host + self.config.tether.timeout_s
        if not files and deadline < full and self.tether.new_since(after):
            # a download still arriving (slow USB): let it finish past the next slot, which
            # is then late or skipped with its own record, rather than lose this slot's frame
            # and leave it as a stray file
            deadline = full
            files = self.tether.wait_for_frame(after, deadline)
        if not files:
            self.summary.missed += 1
            self._event("missed", f"no frame file in {self.config.tether.folder} "
                                  f"{deadline - end_host:.1f} s after the exposure end", **times)
            return True
        self._largest_file = max(self._largest_file, *(p.stat().st_size for p in files))
        try:
            return self._ingest(slot, files, st_open, times)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                self._event("disk_full", f"writing {fid}: {exc}: capture stopped (nothing "
                                         "half-written: writes are atomic)", **times)
                return False
            raise

    def _ingest(self, slot: Slot, files: list[Path], st: TimeStamp, times: dict) -> bool:
        fid = times["frame_id"]
        if not self._disk_ok(f"{fid} ({', '.join(p.name for p in files)}) is left in the "
                             "tether folder, not converted"):
            return False
        originals = {}
        for p in files:
            dest = original_path(self.archive, self.night, self.station_id, fid, p.suffix)
            originals[p.name] = keep_original(p, dest)
        names = ", ".join(p.name for p in files)
        try:
            frame = load_first(files)  # the RAW of a JPEG+RAW pair, unless it does not decode
        except UnsupportedFrame as exc:
            self.summary.unconvertible += 1
            self._event("unconvertible", f"{exc} (original kept: {names})", **times)
            return True
        image, primary = frame.image, frame.path
        header = FrameHeader(
            station=self.station_id, frame_id=fid,
            date_obs=Time(times["date_obs_utc"], format="unix", scale="utc", precision=6),
            exptime_s=float(times["exptime_s"]), lat_deg=self.station.lat_deg,
            lon_deg=self.station.lon_deg, height_m=self.station.height_m,
            ra_deg=slot.region.ra_deg, dec_deg=slot.region.dec_deg,
            focal_px=self.camera.focal_px, time_source=st.source, time_unc_s=times["time_unc_s"],
            instrume=self.camera.instrume, telescop=self.camera.telescop, region=slot.region.id)
        extra = fits.Header()
        extra["TRIGTIME"] = (Time(times["trigger_utc"], format="unix", scale="utc",
                                  precision=6).isot, "UTC of the trigger")
        extra["SHUTLAG"] = (float(self.lag), "[s] DATE-OBS = TRIGTIME + SHUTLAG")
        extra["TRIGMODE"] = (self.config.trigger.mode, "pulse (camera-timed) or bulb")
        extra["GPSFIX"] = (bool(st.fix), "GPS fix valid at the trigger")
        extra["TIMEHOLD"] = (bool(st.holdover), "time source lost, held over")
        extra["TIMEAGE"] = (round(float(st.age_s), 3), "[s] since time last disciplined")
        extra["POINTED"] = (self.pointed == slot.region.id, "mount confirmed the region")
        extra["ORIGFILE"] = (primary.name[:60], "camera file converted")
        extra["ORIGSHA"] = originals[primary.name]  # sha256 of ORIGFILE
        for key, card in frame.cards.items():  # BAYERPAT, BLKLEVEL, SATURATE of a mosaic
            extra[key] = card
        path = self.archive.path("raw_frame", night=self.night, station=self.station_id,
                                 frame=fid)
        write_raw_frame(path, image, header, extra=extra,
                        compress=self.config.compress_frames)
        self.summary.captured += 1
        self.summary.frames.append(fid)
        flag = "" if st.fix else "; GPS FIX LOST: time held over"
        flag += "".join(f"; not converted: {note}" for note in frame.notes)
        self._event("captured", f"{names} -> {image.shape[1]}x{image.shape[0]} "
                                f"{image.dtype}{flag}", **times)
        return True
