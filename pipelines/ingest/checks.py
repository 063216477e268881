"""Checks across the night's candidates: each frame's time inside the night, one site per
station, one frame per (station, frame id)."""

from __future__ import annotations

import contextlib
import dataclasses
import re

import numpy as np
from astropy import units as units
from astropy.time import Time

from geometry.stations import geodetic_to_itrs_km
from schemas import StationFile

from .candidates import Candidate, reject

__all__ = ["check_times", "check_sites", "dedupe"]

_NIGHT_MARGIN_H = 3.0  # a frame may be this far outside the local noon-to-noon of its night
_NIGHT_DATE = re.compile(r"^(\d{4}-\d{2}-\d{2})")


def check_times(night: str, cands: list[Candidate]) -> None:
    """Every frame's start inside its night: the local noon-to-noon (by the station's
    longitude) of the evening the night id names, with a margin; for a night id that is no
    date, within 18 h of the median frame."""
    good = [c for c in cands if c.mapped.header is not None]
    if not good:
        return
    m = _NIGHT_DATE.match(night)
    evening = None
    if m:
        with contextlib.suppress(ValueError):
            evening = Time(f"{m.group(1)}T12:00:00", format="isot", scale="utc")
    if evening is None:
        times = np.array([c.mapped.header.date_obs.unix for c in good])
        median = float(np.median(times))
    for c in good:
        h = c.mapped.header
        t = h.date_obs
        if evening is not None:
            lo = evening - (h.lon_deg / 15.0 + _NIGHT_MARGIN_H) * units.hour
            hi = lo + (24.0 + 2 * _NIGHT_MARGIN_H) * units.hour
            if not lo <= t <= hi:
                reject(c, "invalid", f"DATE-OBS {t.utc.isot[:19]} is outside night {night} "
                                      f"(local noon to noon at longitude {h.lon_deg:.2f}, "
                                      f"{lo.utc.isot[:16]} to {hi.utc.isot[:16]} UTC)")
        elif abs(t.unix - median) > 18 * 3600:
            mid = Time(median, format="unix").utc.isot[:19]
            reject(c, "invalid", f"DATE-OBS {t.utc.isot[:19]} is more than 18 h from the "
                                  f"night's other frames (median {mid})")


def check_sites(cands: list[Candidate], station_files: dict[str, StationFile]) -> None:
    """One site per station: the site most of a station's frames agree on (within its station
    file's tolerance, else 2 km; a tie goes to the station file's site) is the station's, and a
    frame farther from it is refused."""
    by_station: dict[str, list[Candidate]] = {}
    for c in cands:
        if c.mapped.header is not None:
            by_station.setdefault(c.mapped.header.station, []).append(c)
    for sid, group in by_station.items():
        sites = [(c.mapped.header.lat_deg, c.mapped.header.lon_deg, c.mapped.header.height_m)
                 for c in group]
        sf = station_files.get(sid)
        tol = sf.site_tolerance_km if sf is not None else 2.0
        refs = ([(sf.station.lat_deg, sf.station.lon_deg, sf.station.height_m)]
                if sf is not None else []) + sorted(set(sites), key=sites.index)
        xyz = geodetic_to_itrs_km(*np.array(sites).T)
        dist = np.linalg.norm(geodetic_to_itrs_km(*np.array(refs).T)[:, None] - xyz[None], axis=-1)
        best = int(np.argmax((dist <= tol).sum(axis=1)))  # first of the most agreed-on
        ref = refs[best]
        for c, site, d in zip(group, sites, dist[best], strict=True):
            if d > tol:
                reject(c, "invalid", f"site ({site[0]:.5f}, {site[1]:.5f}) is {d:.1f} km "
                                      f"from station {sid}'s ({ref[0]:.5f}, {ref[1]:.5f}), "
                                      f"where its other frames are; one station id per site")


def dedupe(cands: list[Candidate]) -> None:
    """One frame per (station, frame id): the same bytes twice is a duplicate; a name-derived
    id shared by different files gets a suffix; a FRAMEID keyword shared is an error."""
    seen: dict[tuple[str, str], Candidate] = {}
    for c in cands:
        h = c.mapped.header
        if h is None:
            continue
        key = (h.station, h.frame_id)
        first = seen.get(key)
        if first is None:
            seen[key] = c
            continue
        if first.digest == c.digest:
            c.row.update(status="duplicate", reason=f"station {h.station} frame {h.frame_id} "
                                                    f"already ingested from {first.path}")
            c.mapped.header = None
            continue
        if c.kind != "contract":
            k = 2
            while (h.station, f"{h.frame_id}-{k}") in seen:
                k += 1
            new = dataclasses.replace(h, frame_id=f"{h.frame_id}-{k}")
            c.mapped.header = new
            c.row["frame_id"] = new.frame_id
            seen[(h.station, new.frame_id)] = c
            continue
        reject(c, "invalid", f"FRAMEID {h.frame_id} of station {h.station} is also in "
                              f"{first.path}, with other content")
