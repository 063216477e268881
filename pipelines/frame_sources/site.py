"""Where a frame was taken, and by which station.

The site: OBSGEO-B/L/H, SITELAT/SITELONG/SITEELEV, LAT-OBS/LONG-OBS/ELEV-OBS, OBSGEO-X/Y/Z (m);
else the station file's. The station: STATION; else the station file whose site is within its
tolerance of the site keywords; else the station file named like a folder the file is in; else
the only station file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from astropy import units as u
from astropy.coordinates import EarthLocation

from geometry.stations import geodetic_to_itrs_km
from schemas import StationFile, validate_id

from .values import keyword_angle_deg, keyword_number

__all__ = ["site_keywords", "site_distance_km", "station_for", "site_and_station"]

Site = tuple[float, float, float]  # (lat deg, lon deg east, height m)


def site_keywords(header: Mapping, problems: list[str]) -> tuple[Site | None, str]:
    """(lat, lon east, height m) from the site keywords, and which ones."""
    g = header.get
    for lat_k, lon_k, h_k in (("OBSGEO-B", "OBSGEO-L", "OBSGEO-H"),
                              ("SITELAT", "SITELONG", "SITEELEV"),
                              ("LAT-OBS", "LONG-OBS", "ELEV-OBS")):
        if g(lat_k) is None and g(lon_k) is None:
            continue
        lat = keyword_angle_deg(g(lat_k), u.deg, u.deg)
        lon = keyword_angle_deg(g(lon_k), u.deg, u.deg)
        height = keyword_number(g(h_k)) if g(h_k) is not None else 0.0
        bad = [k for k, v, ok in ((lat_k, lat, lambda x: -90 <= x <= 90),
                                  (lon_k, lon, lambda x: -360 <= x <= 360),
                                  (h_k, height, lambda x: -1000 <= x <= 10000))
               if v is None or not math.isfinite(v) or not ok(v)]
        if bad:
            problems.append(f"site: {', '.join(f'{k} = {g(k)!r}' for k in bad)} not a valid "
                            "latitude / longitude (deg) / height (m, -1000 to 10000)")
            return None, lat_k
        lon = (lon + 180.0) % 360.0 - 180.0
        return (lat, lon, height), f"{lat_k}/{lon_k}"
    xyz = [keyword_number(g(f"OBSGEO-{c}")) for c in "XYZ"]
    if all(v is not None for v in xyz):
        loc = EarthLocation.from_geocentric(*xyz, unit=u.m)
        geo = loc.to_geodetic("WGS84")
        if abs(float(geo.height.to_value(u.m))) > 10000:
            problems.append(f"site: OBSGEO-X/Y/Z {xyz} is not on the Earth's surface")
            return None, "OBSGEO-X"
        return ((float(geo.lat.deg), float(geo.lon.deg), float(geo.height.to_value(u.m))),
                "OBSGEO-X/Y/Z")
    return None, ""


def site_distance_km(a: Site, b: Site) -> float:
    """Straight-line distance of two geodetic sites (deg, deg, m) [km]."""
    return float(np.linalg.norm(geodetic_to_itrs_km(*a) - geodetic_to_itrs_km(*b)))


def station_for(header: Mapping, site, folder_parts: Sequence[str],
                stations: Sequence[StationFile], problems: list[str]
                ) -> tuple[str | None, StationFile | None, str]:
    """The station of a frame: STATION, the site keywords, the folder, the only file."""
    by_id = {s.station.id: s for s in stations}
    value = header.get("STATION")
    if isinstance(value, str) and value.strip():
        try:
            sid = validate_id(value.strip(), "STATION")
        except ValueError as exc:
            problems.append(f"STATION: {exc}")
            return None, None, "STATION"
        return sid, by_id.get(sid), "STATION"
    if site is not None and stations:
        near = sorted((site_distance_km(site, (s.station.lat_deg, s.station.lon_deg,
                                               s.station.height_m)), s.station.id, s)
                      for s in stations)
        dist, sid, sf = near[0]
        if dist <= sf.site_tolerance_km:
            return sid, sf, "the site keywords"
    for part in reversed(folder_parts):
        if part in by_id:
            return part, by_id[part], f"the folder {part}/"
    if len(stations) == 1:
        return stations[0].station.id, stations[0], "the only station file"
    if stations:
        problems.append("station: no STATION keyword, the site keywords match no station file "
                        f"(within its tolerance), and no folder is named after one of "
                        f"{', '.join(sorted(by_id))}")
    else:
        problems.append("station: no STATION keyword; give a station file (--station FILE)")
    return None, None, ""


def site_and_station(header: Mapping, folder_parts: Sequence[str],
                     stations: Sequence[StationFile], problems: list[str], notes: list[str]
                     ) -> tuple[Site | None, str | None, StationFile | None, str]:
    """(site, station id, its station file, how the station was found): the site keywords'
    site (noted when far from the station file's), else the station file's."""
    site, site_key = site_keywords(header, problems)
    sid, sfile, how = station_for(header, site, folder_parts, stations, problems)
    if sfile is not None:
        spec = sfile.station
        home = (spec.lat_deg, spec.lon_deg, spec.height_m)
        if site is None:
            site = home
        else:
            dist = site_distance_km(site, home)
            if dist > sfile.site_tolerance_km:
                notes.append(f"site: {site_key} ({site[0]:.5f}, {site[1]:.5f}) is {dist:.1f} km "
                             f"from station {spec.id} of {sfile.path} (tolerance "
                             f"{sfile.site_tolerance_km:g} km): the keywords are used")
    elif site is None:
        problems.append("site: missing OBSGEO-B/L/H, SITELAT/SITELONG or LAT-OBS/LONG-OBS; give "
                        "a station file")
    return site, sid, sfile, how
