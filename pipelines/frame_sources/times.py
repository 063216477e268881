"""Time keywords: the exposure time, the exposure start (UTC), its source and uncertainty.

DATE-OBS / DATE-BEG (ISO 8601, or the old DD/MM/YY with TIME-OBS / UT / UTSTART), else
DATE-AVG / MJD-AVG (mid-exposure) minus half the exposure, else MJD-OBS; TIMESYS TT, TAI and
GPS are converted to UTC. A camera file's time is its EXIF DateTimeOriginal. A time by a camera
clock has the station file's clock_offset_s subtracted.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from datetime import datetime

from astropy import units as u
from astropy.time import Time

from schemas import StationFile
from schemas.frames import TIME_SOURCES

from .values import keyword_number

__all__ = ["DEFAULT_TIME_UNCERTAINTY_S", "MAX_EXPTIME_S", "exposure_time", "start_time",
           "frame_time"]

DEFAULT_TIME_UNCERTAINTY_S = 1.0  # a camera clock set by hand, at best
MAX_EXPTIME_S = 3600.0

_ISO = re.compile(r"^(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2}):(\d{2}):(\d{2}(?:\.\d+)?))?Z?\Z")
_OLD_DATE = re.compile(r"^(\d{2})/(\d{2})/(\d{2})\Z")
_CLOCK = re.compile(r"^(\d{1,2})[: ](\d{2})[: ](\d{2}(?:\.\d+)?)\Z")


def exposure_time(header: Mapping, camera: Mapping | None, problems: list[str]
                  ) -> float | None:
    """The exposure time [s]: EXPTIME, EXPOSURE, EXP_TIME (a camera file: EXIF ExposureTime);
    None, with the problem, if absent or not one (0 to MAX_EXPTIME_S)."""
    g = header.get
    exptime, exp_key = None, None
    if camera is not None:
        exptime, exp_key = camera.get("exptime_s"), "EXIF ExposureTime"
    else:
        for key in ("EXPTIME", "EXPOSURE", "EXP_TIME"):
            if g(key) is not None:
                exptime, exp_key = keyword_number(g(key)), key
                if exptime is None:
                    problems.append(f"{key} {g(key)!r} is not a number")
                break
    if exptime is None and exp_key is None:
        problems.append("missing the exposure time: EXPTIME or EXPOSURE [s]")
    elif exptime is not None and not (0 < exptime <= MAX_EXPTIME_S):
        problems.append(f"{exp_key} = {exptime:g} s is not an exposure time (0 to "
                        f"{MAX_EXPTIME_S:g} s)")
        exptime = None
    return exptime


def _iso_time(text: str, clock: str | None = None) -> Time | None:
    """ISO 8601 (date, or date and time, 'T' or space, optional 'Z'), or the pre-2000 FITS
    DD/MM/YY date; ``clock`` (hh:mm:ss[.s]) completes a date without time."""
    text = text.strip()
    m = _ISO.match(text)
    if m:
        y, mo, d, hh, mm, ss = m.groups()
    else:
        old = _OLD_DATE.match(text)
        if not old:
            return None
        d, mo, yy = old.groups()
        y, hh, mm, ss = f"19{yy}", None, None, None
    if hh is None:
        c = _CLOCK.match(clock.strip()) if isinstance(clock, str) else None
        if c is None:
            return None
        hh, mm, ss = c.groups()
    if not 1900 <= int(y) <= 2200:
        return None  # not a time of CCD astronomy (and ERFA warns of "dubious years")
    try:
        sec = float(ss)
        base = Time(f"{y}-{mo}-{d}T{int(hh):02d}:{mm}:00", format="isot", scale="utc",
                    precision=6)
        return base + sec * u.s
    except (ValueError, TypeError):
        return None


def _scale(header: Mapping, notes: list[str], problems: list[str]) -> str:
    sys_ = header.get("TIMESYS")
    if sys_ is None:
        return "utc"
    name = str(sys_).strip().upper()
    if name in ("UTC", "UT"):
        return "utc"
    if name in ("TT", "TAI", "GPS"):
        notes.append(f"TIMESYS {name}: times converted to UTC")
        return name.lower() if name != "GPS" else "gps"
    problems.append(f"TIMESYS {sys_!r} is not a time scale skyrange knows (UTC, TT, TAI, GPS)")
    return "utc"


def start_time(header: Mapping, exptime: float | None, notes: list[str],
               problems: list[str]) -> tuple[Time | None, str | None]:
    """The exposure start (UTC) and the keyword it came from."""
    g = header.get
    scale = _scale(header, notes, problems)
    clock = next((g(k) for k in ("TIME-OBS", "UT", "UTSTART", "UT-START") if g(k)), None)

    def convert(t: Time) -> Time:
        if scale == "gps":
            return Time(t.utc.mjd, format="mjd", scale="tai") - 19 * u.s
        return Time(t.utc.isot, format="isot", scale=scale, precision=6).utc if scale != "utc" \
            else t

    for key in ("DATE-OBS", "DATE-BEG"):
        value = g(key)
        if value is None:
            continue
        t = _iso_time(value, clock) if isinstance(value, str) else None
        year = re.match(r"\s*(\d{4})-", value) if isinstance(value, str) else None
        if t is None and year and not 1900 <= int(year.group(1)) <= 2200:
            problems.append(f"{key} {value!r}: the year {year.group(1)} is not plausible")
            return None, key
        if t is None:
            problems.append(f"{key} {value!r} is not an ISO 8601 date and time (YYYY-MM-DDThh:mm"
                            ":ss[.s]) or DD/MM/YY with TIME-OBS")
            return None, key
        return convert(t), key
    for key in ("DATE-AVG", "MJD-AVG"):
        value = g(key)
        if value is None:
            continue
        if exptime is None:
            problems.append(f"{key} is the mid-exposure time: the exposure time is needed too")
            return None, key
        if key == "MJD-AVG":
            v = keyword_number(value)
            t = Time(v, format="mjd", scale="utc") if v is not None and 0 < v < 1e6 else None
        else:
            t = _iso_time(value, None) if isinstance(value, str) else None
        if t is None:
            problems.append(f"{key} {value!r} is not a valid time")
            return None, key
        notes.append(f"start of exposure from {key} (mid-exposure) minus half of EXPTIME")
        return convert(t) - (exptime / 2.0) * u.s, key
    value = g("MJD-OBS")
    v = keyword_number(value)
    if v is not None and 0 < v < 1e6:
        return convert(Time(v, format="mjd", scale="utc", precision=6)), "MJD-OBS"
    problems.append("missing the exposure start: DATE-OBS (ISO 8601 UTC), DATE-AVG with "
                    "EXPTIME, or MJD-OBS")
    return None, None


def frame_time(header: Mapping, camera: Mapping | None, exptime: float | None,
               sfile: StationFile | None, problems: list[str], notes: list[str]
               ) -> tuple[Time | None, str | None, str, float | None]:
    """(start UTC, the keyword it came from, time source, time uncertainty [s]).

    TIMESRC / TIMEUNC, else the station file's time_source / time_uncertainty_s, else a
    camera clock good to DEFAULT_TIME_UNCERTAINTY_S; a time by a camera clock has the station
    file's clock_offset_s subtracted."""
    g = header.get
    offset_applied = False
    if camera is not None:
        ct = camera.get("camera_time")
        start = None
        if isinstance(ct, datetime):
            start = Time(ct.isoformat(), format="isot", scale="utc", precision=6)
        else:
            problems.append("time: the camera file has no EXIF DateTimeOriginal")
        time_key = "EXIF DateTimeOriginal"
    else:
        start, time_key = start_time(header, exptime, notes, problems)
    time_source = g("TIMESRC") if isinstance(g("TIMESRC"), str) else None
    time_unc = keyword_number(g("TIMEUNC"))
    if time_source is not None and time_source.strip().upper() not in TIME_SOURCES:
        problems.append(f"TIMESRC {time_source!r} is not one of {', '.join(TIME_SOURCES)}")
        time_source = None
    if time_source is None:
        # a time by the camera's (or the capture computer's) own clock
        time_source = (sfile.time_source if sfile and sfile.time_source else "CAMERA")
        if sfile is None or sfile.time_source is None:
            notes.append("time: no TIMESRC and no time_source in a station file: taken as a "
                         "camera clock")
        if start is not None and sfile is not None and sfile.clock_offset_s:
            start = start - sfile.clock_offset_s * u.s
            offset_applied = True
        if time_unc is None:
            time_unc = (sfile.time_uncertainty_s if sfile and sfile.time_uncertainty_s
                        is not None else DEFAULT_TIME_UNCERTAINTY_S)
    time_source = time_source.strip().upper()
    if time_unc is None or not (math.isfinite(time_unc) and time_unc >= 0):
        problems.append(f"TIMEUNC {g('TIMEUNC')!r} is not a time uncertainty >= 0 [s]")
        time_unc = None
    if offset_applied:
        notes.append(f"time: {time_key} by the camera clock, minus clock_offset_s "
                     f"{sfile.clock_offset_s:g} s of {sfile.path}")
    return start, time_key, time_source, time_unc
