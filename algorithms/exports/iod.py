"""IOD lines: the SeeSat-L positional observation format (G. D. Lewis, "IOD Observation Format
Description", 1998, clarified 2002; satobs.org/position/IODformat.html).

One line per observation, fixed columns (1-based, inclusive), as written here::

     1- 5  object number (the catalog number, five digits)
     7-15  international designation YY NNNPPP (blank when unknown)
    17-20  station number (four digits: the COSPAR number)
       22  station status: sky condition code E/G/F/P/B/T
    24-31  UTC date YYYYMMDD
    32-40  UTC time HHMMSSsss (rounded to the millisecond)
    42-43  time uncertainty MX = M * 10**(X - 8) s
       45  angle format code: 2 = RA HHMMmmm (hours, minutes, thousandths of a minute),
           Dec sDDMMmm (degrees, arcminutes, hundredths of an arcminute)
       46  epoch code: 5 = J2000 (our directions are ICRS-aligned, taken as J2000)
    48-54  RA HHMMmmm
       55  sign of Dec
    56-61  Dec DDMMmm
    63-64  position uncertainty MX = M * 10**(X - 8), in arcminutes for angle format 2

Format 2 resolves RA to 0.001 min of time (0.9" at the equator) and Dec to 0.01' (0.6"): an IOD
line holds the measured direction to that, never better. Both uncertainties are rounded up to
the next value MX can say, so that none is understated.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

__all__ = ["iod_line", "iod_lines", "mx_code", "international_designator", "SKY_CODES",
           "IOD_COLUMNS"]

#: Sky condition codes of column 22 (excellent, good, fair, poor, bad, terrible).
SKY_CODES = "EGFPBT"

#: The observation table :func:`iod_lines` takes (one row per line).
IOD_COLUMNS = ("object_id", "intl_designator", "t_obs", "ra_deg", "dec_deg", "sigma_arcsec",
               "time_unc_s")

#: A time written to the millisecond is uncertain by half of it at least.
_TIME_ROUNDING_S = 0.0005


def mx_code(value: float) -> str:
    """The two digits MX of an IOD uncertainty: the smallest M * 10**(X - 8) >= ``value``
    (M 1-9, X 0-9), so an uncertainty is never understated. NaN: two blanks (not known)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "  "
    if not value >= 0 or not math.isfinite(value):
        raise ValueError(f"an IOD uncertainty must be a number >= 0, got {value!r}")
    for x in range(10):
        step = 10.0 ** (x - 8)
        m = max(1, math.ceil(value / step * (1 - 1e-12)))
        if m <= 9:
            return f"{m}{x}"
    raise ValueError(f"an IOD uncertainty must be at most 9e1 (M=9, X=9), got {value!r}")


def international_designator(tle_line1: str | None) -> str:
    """Columns 7-15 of an IOD line, ``YY NNNPPP``, from columns 10-17 of a TLE's line 1
    (``YYNNNPPP``); nine blanks when the set has none (an uncorrelated object)."""
    field = (tle_line1 or "")[9:17]
    if not field.strip():
        return " " * 9
    return f"{field[:2]} {field[2:8]}".ljust(9)


def _ra_hhmmmmm(ra_deg: float) -> str:
    """RA as HHMMmmm: thousandths of a minute of time, rounded (24h wraps to 0)."""
    n = int(round((ra_deg % 360.0) / 15.0 * 60_000.0)) % (24 * 60_000)
    return f"{n // 60_000:02d}{n // 1000 % 60:02d}{n % 1000:03d}"


def _dec_sddmmmm(dec_deg: float) -> str:
    """Dec as sDDMMmm: the sign, then hundredths of an arcminute, rounded."""
    if not -90.0 <= dec_deg <= 90.0:
        raise ValueError(f"declination {dec_deg} deg outside [-90, 90]")
    n = int(round(abs(dec_deg) * 6000.0))
    sign = "-" if dec_deg < 0 and n else "+"
    return f"{sign}{n // 6000:02d}{n // 100 % 60:02d}{n % 100:02d}"


def _utc_digits(t) -> str:
    """YYYYMMDDHHMMSSsss of a UTC time, rounded to the millisecond."""
    ts = pd.Timestamp(t)
    if ts.tzinfo is not None:
        ts = ts.tz_convert("UTC").tz_localize(None)
    ts = ts.round("ms")
    return ts.strftime("%Y%m%d%H%M%S") + f"{ts.microsecond // 1000:03d}"


def iod_line(*, object_id: str, intl_designator: str, station_number: int, t_obs,
             ra_deg: float, dec_deg: float, sigma_arcsec: float, time_unc_s: float,
             sky: str = "G") -> str:
    """One IOD line, angle format 2, epoch 5 (J2000), columns 1-64 (module docstring).

    ``time_unc_s``: the frame's TIMEUNC [s] (NaN: field left blank, not known); the field says
    at least the half millisecond the time is rounded to. ``sigma_arcsec``: the direction's
    1-sigma [arcsec], written in arcminutes as format 2 wants.
    """
    number = str(object_id).strip()
    if not (number.isdigit() and len(number) <= 5):
        raise ValueError(f"object {object_id!r}: an IOD object number is a catalog number of "
                         "at most five digits")
    if not 0 < int(station_number) <= 9999:
        raise ValueError(f"station number {station_number!r}: IOD wants four digits")
    if len(sky) != 1 or sky not in SKY_CODES:
        raise ValueError(f"sky condition {sky!r}: one of {', '.join(SKY_CODES)}")
    if len(intl_designator) != 9:
        raise ValueError(f"international designation {intl_designator!r}: nine columns")
    if not (math.isfinite(ra_deg) and math.isfinite(dec_deg)):
        raise ValueError(f"object {object_id} at {t_obs}: RA/Dec not finite "
                         f"({ra_deg}, {dec_deg})")
    tunc = time_unc_s if math.isnan(time_unc_s) else max(time_unc_s, _TIME_ROUNDING_S)
    return (f"{int(number):05d} {intl_designator} {int(station_number):04d} {sky} "
            f"{_utc_digits(t_obs)} {mx_code(tunc)} 25 "
            f"{_ra_hhmmmmm(ra_deg)}{_dec_sddmmmm(dec_deg)} {mx_code(sigma_arcsec / 60.0)}")


def iod_lines(obs: pd.DataFrame, station_number: int, sky: str = "G") -> str:
    """The IOD lines of one station's observations (:data:`IOD_COLUMNS`), in time order
    then object, one per row, each ending in a newline."""
    missing = [c for c in IOD_COLUMNS if c not in obs.columns]
    if missing:
        raise ValueError(f"IOD observations lack the columns {missing}")
    order = obs.assign(t_utc=pd.to_datetime(obs["t_obs"], utc=True)).sort_values(
        ["t_utc", "object_id"], kind="stable")
    lines = [iod_line(object_id=r.object_id, intl_designator=r.intl_designator,
                      station_number=station_number, t_obs=r.t_utc, ra_deg=float(r.ra_deg),
                      dec_deg=float(r.dec_deg), sigma_arcsec=float(r.sigma_arcsec),
                      time_unc_s=float(np.float64(r.time_unc_s)), sky=sky)
             for r in order.itertuples(index=False)]
    return "".join(line + "\n" for line in lines)
