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

The session's mount handling is :class:`.pointing.MountControl`, its frames (trigger, exposure,
tether, raw frame) :class:`.exposure.FrameCapture`: both mixed into :class:`CaptureSession`.
"""

import contextlib
import logging
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from schemas import Archive, NightManifest

from .caplog import CaptureLog, frame_number
from .clock import Clock
from .config import StationConfig
from .exposure import FrameCapture
from .gps import GpsReceiver, TimeStamp
from .nexstar import NexStar, to_mount_coords
from .pointing import MountControl
from .ports import Link, LinkEvent, close_in_state, open_serial
from .slots import Slot, plan_slots
from .tether import TetherFolder
from .trigger import CameraTrigger, idle_lines

__all__ = ["Slot", "plan_slots", "CaptureSession", "CaptureSummary", "to_mount_coords"]

log = logging.getLogger("skyrange.capture")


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


class CaptureSession(MountControl, FrameCapture):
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

    @property
    def stop_requested(self) -> bool:
        """A stop was asked for (:meth:`request_stop`): a second Ctrl-C aborts at once."""
        return self._stop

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

