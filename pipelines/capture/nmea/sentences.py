"""The sentences NMEA 0183 parsing interprets (RMC, GGA, GNS, ZDA; a proprietary one is only
recognised) and the syntax and ranges of their fields: each field is checked, and a bad one
raises :class:`NmeaError` saying which."""

from __future__ import annotations

import calendar
import math
import re
from dataclasses import dataclass

__all__ = ["NmeaError", "Rmc", "Gga", "Gns", "Zda", "Proprietary", "PARSERS", "YEARS",
           "ALT_RANGE_M", "GEOID_SEP_RANGE_M", "HDOP_MAX", "SPEED_MAX_KN", "QUALITY_MAX",
           "SATS_MAX"]


class NmeaError(ValueError):
    """A line that is not a valid sentence (the message says why)."""



@dataclass(frozen=True)
class Rmc:
    """Recommended minimum data: time, date, status, position."""

    talker: str
    time_s: float | None  # seconds of the UTC day
    date: tuple[int, int, int] | None  # (year, month, day)
    valid: bool  # status A and mode not N
    lat_deg: float | None
    lon_deg: float | None
    speed_kn: float | None
    mode: str | None

    @property
    def utc(self) -> float | None:
        """The sentence's epoch as POSIX seconds (UTC), when it has both date and time."""
        return _posix(self.date, self.time_s)


@dataclass(frozen=True)
class Gga:
    """Fix data: time of day, position, fix quality, satellites used, height."""

    talker: str
    time_s: float | None
    lat_deg: float | None
    lon_deg: float | None
    quality: int  # 0 no fix, 1 GPS, 2 DGPS, 4/5 RTK, 6 dead reckoning
    sats_used: int
    hdop: float | None
    alt_m: float | None  # above mean sea level
    geoid_sep_m: float | None  # geoid above the WGS84 ellipsoid

    @property
    def valid(self) -> bool:
        return self.quality in (1, 2, 3, 4, 5)

    @property
    def height_m(self) -> float | None:
        """Height above the WGS84 ellipsoid (what OBSGEO-H wants), or None.

        None also when the receiver leaves the geoid separation empty: its altitude is then
        above mean sea level only, 20-50 m (up to 100 m) from the ellipsoidal height, and adding
        0 would be silently wrong. ``alt_m`` still holds the MSL altitude.
        """
        if self.alt_m is None or self.geoid_sep_m is None:
            return None
        return self.alt_m + self.geoid_sep_m


@dataclass(frozen=True)
class Gns:
    """GNSS fix data (NMEA 4.x; timing receivers send it instead of GGA)."""

    talker: str
    time_s: float | None
    lat_deg: float | None
    lon_deg: float | None
    mode: str  # one character per constellation: N no fix, A autonomous, D differential, ...
    sats_used: int
    hdop: float | None
    alt_m: float | None  # above mean sea level
    geoid_sep_m: float | None

    @property
    def valid(self) -> bool:
        return any(c not in "NV" for c in self.mode) if self.mode else False

    @property
    def height_m(self) -> float | None:
        """Height above the WGS84 ellipsoid, or None (see :attr:`Gga.height_m`)."""
        if self.alt_m is None or self.geoid_sep_m is None:
            return None
        return self.alt_m + self.geoid_sep_m


@dataclass(frozen=True)
class Proprietary:
    """A valid proprietary sentence (``$P`` + maker code): recognised, not interpreted."""

    address: str  # e.g. PUBX, PMTK251, PSRFEPE


@dataclass(frozen=True)
class Zda:
    """Time and date."""

    talker: str
    time_s: float | None
    date: tuple[int, int, int] | None

    @property
    def utc(self) -> float | None:
        return _posix(self.date, self.time_s)


def _posix(date, time_s) -> float | None:
    if date is None or time_s is None:
        return None
    y, m, d = date
    return calendar.timegm((y, m, d, 0, 0, 0)) + time_s


# Field syntax, ASCII only: no sign unless the field has one, no exponent, no '_', no
# "nan"/"inf" (which Python's float() and int() would all accept).
_UNSIGNED = re.compile(r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)\Z")
_SIGNED = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)\Z")
_DIGITS = re.compile(r"[0-9]+\Z")
_TIME = re.compile(r"([0-9]{2})([0-9]{2})([0-9]{2}(?:\.[0-9]*)?)\Z")
_MINUTES = re.compile(r"[0-9]{2}(?:\.[0-9]*)?\Z")  # the mm.mmmm of (d)ddmm.mmmm
_ZONE = re.compile(r"[+-]?[0-9]{1,2}\Z")

#: Years a receiver can mean: GPS time starts in 1980; RMC's two-digit years end in 2079.
YEARS = (1980, 2099)
#: Ranges of the numeric fields (inclusive).
ALT_RANGE_M = (-1000.0, 50000.0)  # above mean sea level: the Dead Sea shore to a balloon
GEOID_SEP_RANGE_M = (-200.0, 200.0)  # the geoid is within -107 to +86 m of the ellipsoid
HDOP_MAX = 1000.0
SPEED_MAX_KN = 10000.0
QUALITY_MAX = 8  # GGA fix quality: 0 invalid ... 8 simulation
SATS_MAX = 99


def _float(text: str, what: str, *, signed: bool = False,
           limits: tuple[float, float] | None = None) -> float | None:
    """A decimal field (empty: None): finite, within ``limits`` when given."""
    if text == "":
        return None
    if not (_SIGNED if signed else _UNSIGNED).match(text):
        raise NmeaError(f"{what} is not a{'' if signed else 'n unsigned'} decimal number: "
                        f"{text!r}")
    value = float(text)
    if not math.isfinite(value) or (limits is not None
                                    and not limits[0] <= value <= limits[1]):
        raise NmeaError(f"{what} out of range: {text!r}")
    return value


def _int(text: str, what: str, default: int = 0, high: int | None = None) -> int:
    """An unsigned integer field (empty: ``default``), at most ``high`` when given."""
    if text == "":
        return default
    if not _DIGITS.match(text):
        raise NmeaError(f"{what} is not an unsigned integer: {text!r}")
    value = int(text)
    if high is not None and value > high:
        raise NmeaError(f"{what} out of range (0 to {high}): {text!r}")
    return value


def _time(text: str) -> float | None:
    if text == "":
        return None
    m = _TIME.match(text)
    if not m:
        raise NmeaError(f"time is not hhmmss[.ss]: {text!r}")
    h, mi, s = int(m.group(1)), int(m.group(2)), float(m.group(3))
    if h > 23 or mi > 59 or not s < 61 or (s >= 60 and (h, mi) != (23, 59)):
        raise NmeaError(f"time out of range: {text!r}")  # 23:59:60.x: a leap second
    return h * 3600 + mi * 60 + s


def _check_date(y: int, m: int, d: int, text: str) -> tuple[int, int, int]:
    if not YEARS[0] <= y <= YEARS[1]:
        raise NmeaError(f"year {y} is not plausible ({YEARS[0]} to {YEARS[1]}): {text!r}")
    if not (1 <= m <= 12 and 1 <= d <= calendar.monthrange(y, m)[1]):
        raise NmeaError(f"date out of range: {text!r}")
    return y, m, d


def _date_ddmmyy(text: str) -> tuple[int, int, int] | None:
    if text == "":
        return None
    if len(text) != 6 or not _DIGITS.match(text):
        raise NmeaError(f"date is not ddmmyy: {text!r}")
    d, m, yy = int(text[0:2]), int(text[2:4]), int(text[4:6])
    # Two-digit years: 1980-2079 (GPS time starts in 1980).
    return _check_date(2000 + yy if yy < 80 else 1900 + yy, m, d, text)


def _coord(value: str, hemi: str, degree_digits: int, what: str) -> float | None:
    """``ddmm.mmmm,N`` (latitude, 2 degree digits) or ``dddmm.mmmm,E`` (longitude, 3): the
    degrees unsigned, the minutes below 60, the hemisphere's letter giving the sign."""
    if value == "" and hemi == "":
        return None
    letters = ("N", "S") if degree_digits == 2 else ("E", "W")
    if hemi not in letters:
        raise NmeaError(f"{what} hemisphere must be {' or '.join(letters)}, got {hemi!r}")
    degrees, minutes = value[:degree_digits], value[degree_digits:]
    if len(degrees) != degree_digits or not _DIGITS.match(degrees) \
            or not _MINUTES.match(minutes):
        raise NmeaError(f"{what} is not {'d' * degree_digits}mm.mmmm: {value!r}")
    deg, mins = int(degrees), float(minutes)
    limit = 90 if degree_digits == 2 else 180
    if not mins < 60:
        raise NmeaError(f"{what} minutes out of range: {value!r}")
    out = deg + mins / 60.0
    if out > limit:  # exactly 90 (a pole) or 180 is a position; anything past it is not
        raise NmeaError(f"{what} out of range: {value!r}")
    return -out if hemi in ("S", "W") else out


def _units(text: str, what: str) -> None:
    if text not in ("", "M"):
        raise NmeaError(f"{what} unit must be M (metres), got {text!r}")


def _mode(text: str, what: str) -> str | None:
    """A mode indicator: one capital letter (A autonomous, D differential, N no fix, ...)."""
    if text == "":
        return None
    if len(text) != 1 or not ("A" <= text <= "Z"):
        raise NmeaError(f"{what} must be one capital letter, got {text!r}")
    return text


def _dgps(f: list[str], at: int, kind: str) -> None:
    """The optional differential fields: age (s) and reference station id (0-1023)."""
    if len(f) > at:
        _float(f[at], f"{kind} DGPS age")
    if len(f) > at + 1:
        _int(f[at + 1], f"{kind} DGPS station", high=1023)


def _fields(f: list[str], n: int, kind: str) -> list[str]:
    if len(f) < n:
        raise NmeaError(f"{kind} has {len(f)} fields, needs {n}")
    return f


def _rmc(talker: str, f: list[str]) -> Rmc:
    f = _fields(f, 9, "RMC")
    mode = _mode(f[11], "RMC mode") if len(f) > 11 else None
    if f[1] not in ("A", "V"):
        raise NmeaError(f"RMC status must be A or V, got {f[1]!r}")
    _float(f[7], "course", limits=(0.0, 360.0))
    if len(f) > 10:
        _float(f[9], "magnetic variation", limits=(0.0, 180.0))
        if f[10] not in ("", "E", "W"):
            raise NmeaError(f"magnetic variation direction must be E or W, got {f[10]!r}")
    valid = f[1] == "A" and mode != "N"
    return Rmc(talker, _time(f[0]), _date_ddmmyy(f[8]), valid,
               _coord(f[2], f[3], 2, "latitude"), _coord(f[4], f[5], 3, "longitude"),
               _float(f[6], "speed", limits=(0.0, SPEED_MAX_KN)), mode)


def _gga(talker: str, f: list[str]) -> Gga:
    f = _fields(f, 11, "GGA")
    _units(f[9], "altitude")
    if len(f) > 11:
        _units(f[11], "geoid separation")
    _dgps(f, 12, "GGA")
    return Gga(talker, _time(f[0]), _coord(f[1], f[2], 2, "latitude"),
               _coord(f[3], f[4], 3, "longitude"),
               _int(f[5], "fix quality", high=QUALITY_MAX),
               _int(f[6], "satellites used", high=SATS_MAX),
               _float(f[7], "HDOP", limits=(0.0, HDOP_MAX)),
               _float(f[8], "altitude", signed=True, limits=ALT_RANGE_M),
               _float(f[10], "geoid separation", signed=True, limits=GEOID_SEP_RANGE_M))


def _zda(talker: str, f: list[str]) -> Zda:
    f = _fields(f, 4, "ZDA")
    date = None
    if f[1] or f[2] or f[3]:
        if not (1 <= len(f[1]) <= 2 and 1 <= len(f[2]) <= 2 and len(f[3]) == 4
                and all(_DIGITS.match(x) for x in f[1:4])):
            raise NmeaError(f"ZDA date is not dd,mm,yyyy: {f[1:4]}")
        date = _check_date(int(f[3]), int(f[2]), int(f[1]), ",".join(f[1:4]))
    # the local zone, hours and minutes: ignored, but checked
    if len(f) > 4 and f[4] and (not _ZONE.match(f[4]) or abs(int(f[4])) > 13):
        raise NmeaError(f"ZDA zone hours out of range: {f[4]!r}")
    if len(f) > 5:
        _int(f[5], "ZDA zone minutes", high=59)
    return Zda(talker, _time(f[0]), date)


def _gns(talker: str, f: list[str]) -> Gns:
    f = _fields(f, 10, "GNS")
    mode = f[5]
    if mode and not (mode.isascii() and mode.isalpha() and mode.isupper()):
        raise NmeaError(f"GNS mode must be letters, got {mode!r}")
    _dgps(f, 10, "GNS")
    return Gns(talker, _time(f[0]), _coord(f[1], f[2], 2, "latitude"),
               _coord(f[3], f[4], 3, "longitude"), mode,
               _int(f[6], "satellites used", high=SATS_MAX),
               _float(f[7], "HDOP", limits=(0.0, HDOP_MAX)),
               _float(f[8], "altitude", signed=True, limits=ALT_RANGE_M),
               _float(f[9], "geoid separation", signed=True, limits=GEOID_SEP_RANGE_M))


#: The parser of each sentence type, called with the talker and the fields after the address.
PARSERS = {"RMC": _rmc, "GGA": _gga, "GNS": _gns, "ZDA": _zda}
