"""The capture session's frames: the trigger (opened once, reopened after a failure), the
disk check, one slot's exposure, the wait for its file in the tether folder, and the raw frame
written into the archive with its time tags (or the slot missed, skipped or unconvertible,
each recorded)."""

from __future__ import annotations

import errno
import math
from pathlib import Path

from astropy.io import fits
from astropy.time import Time

from schemas import FrameHeader, write_raw_frame

from .caplog import frame_id_for
from .gps import TimeStamp
from .ports import PortError
from .slots import Slot
from .tether import UnsupportedFrame, keep_original, load_first, original_path
from .trigger import CameraTrigger

__all__ = ["FrameCapture"]


class FrameCapture:
    """The frame part of :class:`~pipelines.capture.session.CaptureSession` (a mixin: it uses
    the session's archive, clock, config, camera, tether folder, summary, events and
    waiting)."""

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
