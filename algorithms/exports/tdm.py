"""A track seen from one station as a CCSDS Tracking Data Message 2.0, KVN (CCSDS 503.0-B-2).

One segment: the station is PARTICIPANT_1, the object PARTICIPANT_2, light from the object to
the station (PATH = 2,1; TIMETAG_REF = RECEIVE); ANGLE_TYPE = RADEC in EME2000 (our directions
are GCRS/ICRS-aligned, taken as EME2000: they differ by the frame bias, 0.02", below what a
frame measures), ANGLE_1 = RA and ANGLE_2 = Dec in degrees; RANGE in km (RANGE_UNITS = km) is
the range the two stations triangulate, not a signal's range, and a COMMENT says so.
INTEGRATION_INTERVAL is the exposure, INTEGRATION_REF = MIDDLE: each time tag is the time the
position refers to (the middle of the exposure for a whole streak, of the part measured for a
streak cut by the edge of the frame or by a star).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .kvn import ccsds_time, comment_lines, kvn

__all__ = ["tdm_kvn", "TDM_COLUMNS", "RANGE_COMMENT"]

#: The observation table :func:`tdm_kvn` takes (one row per detection; range_km may be NaN).
TDM_COLUMNS = ("t_obs", "ra_deg", "dec_deg", "range_km")

RANGE_COMMENT = ("RANGE is the distance from PARTICIPANT_1 triangulated from the two "
                 "stations' simultaneous directions (stereo), not a signal range")


def tdm_kvn(obs: pd.DataFrame, *, track_id: str, station: str, object_id: str,
            exptime_s: float | None, creation_utc, originator: str = "SKYRANGE",
            comments: tuple[str, ...] = ()) -> str:
    """The TDM of one track from one station: ``obs`` (:data:`TDM_COLUMNS`) in time order.

    ``exptime_s`` None leaves INTEGRATION_INTERVAL / INTEGRATION_REF out (exposure unknown).
    Angles to 1e-9 deg (4e-6"), ranges to 1e-6 km, times to the microsecond.
    """
    missing = [c for c in TDM_COLUMNS if c not in obs.columns]
    if missing:
        raise ValueError(f"track {track_id}: TDM observations lack the columns {missing}")
    if obs.empty:
        raise ValueError(f"track {track_id} from {station}: no observations to write")
    if exptime_s is not None and not (math.isfinite(exptime_s) and exptime_s > 0):
        raise ValueError(f"track {track_id}: exposure {exptime_s!r} s must be > 0")
    obs = obs.assign(t_utc=pd.to_datetime(obs["t_obs"], utc=True))
    obs = obs.sort_values("t_utc", kind="stable")
    has_range = bool(np.isfinite(obs["range_km"].to_numpy(float)).any())
    lines = [kvn("CCSDS_TDM_VERS", "2.0"), *comment_lines(comments),
             kvn("CREATION_DATE", ccsds_time(creation_utc)), kvn("ORIGINATOR", originator),
             "META_START"]
    if has_range:
        lines += comment_lines([RANGE_COMMENT])
    lines += [kvn("TRACK_ID", track_id), kvn("TIME_SYSTEM", "UTC"),
              kvn("START_TIME", ccsds_time(obs["t_utc"].iloc[0])),
              kvn("STOP_TIME", ccsds_time(obs["t_utc"].iloc[-1])),
              kvn("PARTICIPANT_1", station), kvn("PARTICIPANT_2", object_id),
              kvn("MODE", "SEQUENTIAL"), kvn("PATH", "2,1"), kvn("TIMETAG_REF", "RECEIVE")]
    if exptime_s is not None:
        lines += [kvn("INTEGRATION_INTERVAL", f"{exptime_s:.6f}"),
                  kvn("INTEGRATION_REF", "MIDDLE")]
    if has_range:
        lines.append(kvn("RANGE_UNITS", "km"))
    lines += [kvn("ANGLE_TYPE", "RADEC"), kvn("REFERENCE_FRAME", "EME2000"), "META_STOP",
              "DATA_START"]
    for r in obs.itertuples(index=False):
        t = ccsds_time(r.t_utc)
        ra, dec, rng = float(r.ra_deg), float(r.dec_deg), float(r.range_km)
        if not (math.isfinite(ra) and -90.0 <= dec <= 90.0):
            raise ValueError(f"track {track_id} from {station} at {t}: RA/Dec ({ra}, {dec}) "
                             "not a direction")
        lines += [f"ANGLE_1 = {t} {ra % 360.0:.9f}", f"ANGLE_2 = {t} {dec:.9f}"]
        if math.isfinite(rng):
            lines.append(f"RANGE = {t} {rng:.6f}")
    lines.append("DATA_STOP")
    return "\n".join(lines) + "\n"
