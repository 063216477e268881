"""Survey mode: a set of fields visited in turn, for objects no element set knows.

The fields are fixed on the Earth, not on the sky: points of the geostationary belt (GEO
objects stay there), or a declination band at fixed hour angles; each visit points the mounts
at the star field behind one of them at that time and tracks the stars for ``dwell_s`` (a GEO
object drifts across a 1.7 deg field in about 7 minutes). Fields are spaced one field width
(less 10 %) apart along the belt or band, between the elevation limits of both stations, and
visited from east to west, again and again, while the Sun is low enough at both stations; a
field too poor in catalog stars, too near the Moon, or (on the belt) in the Earth's shadow at
that time is skipped.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from astropy import units as u
from astropy.time import Time

from geometry import Station, itrs_to_radec_deg
from geometry.illumination import body_itrs_km, elevation_rad, sunlit_fraction
from schemas import RegionSpec, ScheduleEntry, StationSpec

from .tracks import Conditions, field_size_rad

__all__ = ["GEO_RADIUS_KM", "survey_directions", "survey_plan"]

GEO_RADIUS_KM = 42_164.17


def survey_directions(kind: str, stations: list[StationSpec], cond: Conditions,
                      dec_deg: float | None = None):
    """The survey's fields as fixed ITRS points (km; None for a band: directions only) and
    unit directions from the first station, east to west.

    ``kind``: ``"geo"`` (the belt) or ``"band"`` (declination ``dec_deg`` at hour angles).
    """
    sites = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in stations]
    o = sites[0].itrs_km
    width = math.degrees(2 * field_size_rad(stations[0], 0.0)[0]) * 0.9
    lim = math.radians(cond.min_elevation_deg)
    if kind == "geo":
        lon = np.radians(sites[0].lon_deg + np.arange(-90.0, 90.0, 0.05))
        pts = GEO_RADIUS_KM * np.stack([np.cos(lon), np.sin(lon), np.zeros_like(lon)], -1)
        dirs = pts - o
    elif kind == "band":
        if dec_deg is None:
            raise ValueError("a band survey needs its declination")
        lon = np.radians(sites[0].lon_deg + np.arange(-90.0, 90.0, 0.05))
        d = math.radians(dec_deg)
        pts = None
        dirs = np.stack([math.cos(d) * np.cos(lon), math.cos(d) * np.sin(lon),
                         np.full(lon.shape, math.sin(d))], -1)
    else:
        raise ValueError(f"unknown survey {kind!r}: 'geo' or 'band'")
    dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    ok = np.ones(len(dirs), bool)
    for s in sites:
        seen = (pts - s.itrs_km) if pts is not None else dirs
        ok &= elevation_rad(seen, s.enu_basis[2]) >= lim
    idx = np.flatnonzero(ok)[::-1]  # east (larger longitude) first
    chosen, last = [], None
    for i in idx:
        if last is None or math.degrees(math.acos(np.clip(dirs[i] @ dirs[last], -1, 1))) \
                >= width:
            chosen.append(i)
            last = i
    return (None if pts is None else pts[chosen]), dirs[chosen]


def survey_plan(kind: str, stations: list[StationSpec], start: Time, end: Time,
                cond: Conditions, dwell_s: float, count_stars: Callable[[float, float], int],
                dec_deg: float | None = None) -> tuple[tuple[RegionSpec, ...],
                                                       tuple[ScheduleEntry, ...], list[dict]]:
    """Regions (one per visit: the star field behind a fixed point changes with time), the
    schedule, and a row per visit (field, times, why a field was skipped)."""
    pts, dirs = survey_directions(kind, stations, cond, dec_deg)
    if not len(dirs):
        raise ValueError(f"no {kind} survey field is above {cond.min_elevation_deg:g} deg at "
                         "both stations")
    sites = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in stations]
    regions, entries, rows = [], [], []
    t, k, prev, n = start, 0, None, 0
    while t + dwell_s * u.s <= end and n < 10_000:
        n += 1
        i = k % len(dirs)
        k += 1
        if prev is not None:
            ang = math.degrees(math.acos(float(np.clip(dirs[i] @ dirs[prev], -1, 1))))
            t = t + (ang / cond.slew_deg_s + cond.settle_s) * u.s
        prev = i
        mid = t + dwell_s / 2 * u.s
        if t + dwell_s * u.s > end:
            break
        sun = body_itrs_km("sun", mid)[0]
        moon = body_itrs_km("moon", mid)[0]
        ra, dec = itrs_to_radec_deg(dirs[i], mid)
        row = {"field": int(i), "start_utc": t.utc.isot[:19],
               "end_utc": (t + dwell_s * u.s).utc.isot[:19], "ra_deg": float(ra),
               "dec_deg": float(dec), "skipped": None}
        moon_dir = (moon - sites[0].itrs_km) / np.linalg.norm(moon - sites[0].itrs_km)
        if any(elevation_rad(sun - s.itrs_km, s.enu_basis[2]) > math.radians(
                cond.max_sun_elevation_deg) for s in sites):
            row["skipped"] = "Sun too high"
        elif math.degrees(math.acos(float(np.clip(moon_dir @ dirs[i], -1, 1)))) < \
                cond.min_moon_deg:
            row["skipped"] = "too near the Moon"
        elif pts is not None and sunlit_fraction(pts[i], sun) < cond.min_sunlit:
            row["skipped"] = "the belt is in the Earth's shadow there"
        elif count_stars(float(ra), float(dec)) < cond.min_stars:
            row["skipped"] = f"fewer than {cond.min_stars} reference stars"
        rows.append(row)
        if row["skipped"]:
            t = t + dwell_s * u.s
            continue
        rid = f"S{len(regions) + 1:03d}"
        regions.append(RegionSpec(rid, round(float(ra) % 360.0, 5), round(float(dec), 5)))
        entries.append(ScheduleEntry(rid, row["start_utc"], row["end_utc"], cond.exptime_s,
                                     cond.cadence_s))
        row["region"] = rid
        t = t + dwell_s * u.s
    return tuple(regions), tuple(entries), rows
