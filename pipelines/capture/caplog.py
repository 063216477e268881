"""The capture log (artifact ``capture_log``): one row per capture event, rewritten atomically
after every event, so a crash or a pulled plug leaves the log as it was after the last event.

Events (``event`` column):

=================  =================================================================
session_start      a capture run began (detail: what it resumes from, the time source)
session_end        it ended (detail: why: schedule done, stopped, disk full)
gps_fix            the GPS has a valid fix (detail: satellites, position)
gps_lost           no valid fix: frames are flagged (gps_fix false), time held over
pps_ok / pps_lost  PPS edges seen / missing: time from PPS, or held over then NMEA
nmea_errors        bad or partial NMEA lines dropped (detail: counts so far)
gps_position       the receiver's position against the manifest's
device_lost        a serial device stopped answering or was unplugged (detail: which)
device_back        it was reopened
slew / slew_failed the mount went to a region / could not (detail: why)
mount_silent       the mount stopped answering (frames go on; it is probed again)
mount_back         it answers again
captured           a frame was written (frame_id, trigger and photon time, time source)
missed             a frame was triggered but no file arrived (frame_id is used up)
unconvertible      a file arrived that cannot be converted (its original is kept)
stray_file         a file appeared during an exposure: not this frame's, not used
skipped            a scheduled slot was not triggered (detail: late, no GPS time, ...)
disk_full          too little disk space: the capture stopped before writing
stop_requested     Ctrl-C: the capture stops after the current frame
=================  =================================================================
"""

from __future__ import annotations

import re

import pandas as pd

from schemas import Archive, read_table, write_table

__all__ = ["CaptureLog", "frame_id_for", "frame_number"]

COLUMNS = ["seq", "station", "frame_id", "event", "trigger_time", "date_obs", "exptime_s",
           "time_source", "time_unc_s", "gps_fix", "detail"]


def frame_id_for(station: str, number: int) -> str:
    return f"{station}-{number:05d}"


def frame_number(station: str, frame_id: str | None) -> int | None:
    if not frame_id:
        return None
    m = re.fullmatch(re.escape(station) + r"-(\d+)", frame_id)
    return int(m.group(1)) if m else None


def _ts(utc: float | None):
    if utc is None:
        return None
    return pd.Timestamp(round(utc * 1e9), unit="ns", tz="UTC")


class CaptureLog:
    """The capture log of one station and night; existing rows are kept and continued."""

    def __init__(self, archive: Archive, night: str, station: str):
        self.path = archive.path("capture_log", night=night, station=station)
        self.station = station
        self.rows: list[dict] = []
        if self.path.exists():
            self.rows = read_table("capture_log", self.path).to_pylist()

    @property
    def next_seq(self) -> int:
        return max((r["seq"] for r in self.rows), default=-1) + 1

    def last_frame_number(self) -> int:
        nums = [frame_number(self.station, r["frame_id"]) for r in self.rows]
        return max((n for n in nums if n is not None), default=0)

    def append(self, event: str, *, frame_id: str | None = None,
               trigger_utc: float | None = None, date_obs_utc: float | None = None,
               exptime_s: float | None = None, time_source: str | None = None,
               time_unc_s: float | None = None, gps_fix: bool | None = None,
               detail: str | None = None) -> dict:
        row = {"seq": self.next_seq, "station": self.station, "frame_id": frame_id,
               "event": event, "trigger_time": _ts(trigger_utc), "date_obs": _ts(date_obs_utc),
               "exptime_s": exptime_s, "time_source": time_source, "time_unc_s": time_unc_s,
               "gps_fix": gps_fix, "detail": detail}
        self.rows.append(row)
        try:
            self._write()
        except BaseException:
            self.rows.pop()
            raise
        return row

    def _write(self) -> None:
        df = pd.DataFrame(self.rows, columns=COLUMNS)
        for col in ("trigger_time", "date_obs"):
            df[col] = pd.to_datetime(df[col], utc=True)
        for col in ("exptime_s", "time_unc_s"):
            df[col] = pd.to_numeric(df[col]).astype(float)
        write_table("capture_log", df, self.path)

    def events(self, kind: str | None = None) -> list[dict]:
        return [r for r in self.rows if kind is None or r["event"] == kind]
