"""A night's plan: the targets' windows, the chosen visits, and the regions and schedule they
become in night.toml (the paper's cycle "starts with receiving the parameters of the sky region
to be observed", Sec. 2.1; its authors predicted their six passes with planetarium software
and wrote the schedule by hand, Sec. 7).

Fields are either free (put on the targets' own tracks, :func:`~.windows.candidate_windows`)
or given (the night's regions, :func:`~.windows.windows_in_field`); a field is visited only if
the catalog stage's own selection finds enough reference stars in it (:func:`star_counter`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from astropy.time import Time

from algorithms.catalog import (
    CatalogConfig,
    EmbeddedProvider,
    LocalProvider,
    plan_regions,
    region_id_from_pointing,
    select_reference_stars,
)
from geometry import itrs_to_radec_deg, star_unit_vectors_itrs
from geometry.orbits import Tle
from schemas import NightManifest, RegionSpec, ScheduleEntry, StationSpec

from .schedule import Schedule, Visit, best_schedule
from .tracks import Conditions, Tracks, compute_tracks, magnitude_estimate
from .windows import candidate_windows, windows_in_field

__all__ = ["NightPlan", "WINDOW_COLUMNS", "brightness_class", "centre_radec", "field_centre",
           "night_span", "plan_night", "plan_survey",
           "star_counter"]

WINDOW_COLUMNS = ["visit", "object_id", "name", "class", "region", "start_utc", "end_utc",
                  "duration_s", "frames", "elevation_left_deg", "elevation_right_deg",
                  "sun_elevation_deg", "moon_deg", "sunlit", "range_left_km",
                  "range_right_km", "magnitude", "brightness"]


def brightness_class(mag: float) -> str:
    """``bright`` (< 11), ``fair`` (11-13) or ``faint`` (>= 13): the estimated magnitude in
    the words an observer plans with (the paper's DSLR saw GNSS at 20,000 km, mag ~11-13)."""
    return "bright" if mag < 11.0 else "fair" if mag < 13.0 else "faint"


def centre_radec(tracks: Tracks, centre, k: int) -> tuple[float, float]:
    """ICRS RA, Dec (deg) of a field (TEME unit vector) at sample ``k``: the star field a mount
    points at to see that direction (aberration removed, as a WCS or FITS RA/DEC)."""
    d = tracks.to_itrs[k] @ np.asarray(centre, float)
    ra, dec = itrs_to_radec_deg(d, tracks.times[k])
    return float(ra) % 360.0, float(dec)


def field_centre(tracks: Tracks, ra_deg: float, dec_deg: float, k: int) -> np.ndarray:
    """The TEME unit vector of an ICRS field (as :func:`centre_radec`'s inverse)."""
    d = star_unit_vectors_itrs(ra_deg, dec_deg, tracks.times[k])
    return tracks.to_itrs[k].T @ d


def star_counter(manifest: NightManifest, night_dir: Path | None, cond: Conditions
                 ) -> tuple[Callable[[float, float], int], str]:
    """A function (ra_deg, dec_deg) -> the number of reference stars the catalog stage would
    keep in a field there (its own box and selection: :func:`algorithms.catalog.plan_regions`,
    :func:`algorithms.catalog.select_reference_stars`), and the catalog's name. The catalog is
    the night's (night.toml ``catalog_file``, else ``stars.parquet``), else the embedded
    Gaia DR3 to G 10, as the catalog stage chooses."""
    config = CatalogConfig(min_stars=cond.min_stars)
    path = None
    if night_dir is not None:
        path = night_dir / (manifest.catalog_file or "stars.parquet")
    provider = (LocalProvider(path, label=path.name) if path is not None and path.is_file()
                else EmbeddedProvider())
    label = getattr(provider, "label", provider.id)

    def count(ra_deg: float, dec_deg: float) -> int:
        probe = dataclasses.replace(manifest, regions=(RegionSpec("probe", ra_deg, dec_deg),),
                                    schedule=())
        (region,) = plan_regions(probe, lambda: [], config)
        return select_reference_stars(provider, region, config)[1]["n_stars"]

    return count, label


@dataclass
class NightPlan:
    tracks: Tracks
    conditions: Conditions
    schedule: Schedule
    alternatives: list[Schedule]
    region_ids: list[str]  # per visit
    regions: tuple[RegionSpec, ...]
    entries: tuple[ScheduleEntry, ...]
    windows: pd.DataFrame
    n_candidates: int
    stars: dict[str, int]  # region -> reference stars


def _iso(t: Time) -> str:
    return t.utc.isot[:19]


def _windows_table(tracks: Tracks, visits: list[Visit], ids: list[str], cond: Conditions
                   ) -> pd.DataFrame:
    rows = []
    for n, (v, rid) in enumerate(zip(visits, ids, strict=True), start=1):
        for s, (a, b) in sorted(v.caught.items(), key=lambda kv: (kv[1], kv[0])):
            sl = slice(a, b + 1)
            mag = float(np.nanmean(magnitude_estimate(tracks.range_km[0, s, sl],
                                                      tracks.phase[s, sl], cond.std_mag)))
            moon = np.arccos(np.clip(np.einsum("kti,kti->kt", tracks.direction[:, s, sl],
                                               tracks.moon_direction[:, sl]), -1, 1))
            rows.append({
                "visit": n, "object_id": tracks.ids[s], "name": tracks.names[s],
                "class": tracks.classes[s], "region": rid,
                "start_utc": _iso(tracks.times[a]), "end_utc": _iso(tracks.times[b]),
                "duration_s": float(tracks.t_s[b] - tracks.t_s[a]),
                "frames": int((tracks.t_s[b] - tracks.t_s[a] - cond.exptime_s)
                              // cond.cadence_s) + 1,
                "elevation_left_deg": float(np.degrees(tracks.elevation[0, s, sl].min())),
                "elevation_right_deg": float(np.degrees(tracks.elevation[-1, s, sl].min())),
                "sun_elevation_deg": float(np.degrees(tracks.sun_elevation[:, sl].max())),
                "moon_deg": float(np.degrees(moon.min())),
                "sunlit": float(tracks.sunlit[s, sl].min()),
                "range_left_km": float(tracks.range_km[0, s, sl].mean()),
                "range_right_km": float(tracks.range_km[-1, s, sl].mean()),
                "magnitude": mag, "brightness": brightness_class(mag)})
    return pd.DataFrame(rows, columns=WINDOW_COLUMNS)


def _regions_and_entries(tracks: Tracks, visits: list[Visit], cond: Conditions,
                         given: dict[tuple, str]):
    """A region per distinct field (the given ones keep their ids), a schedule entry per
    visit, consecutive visits of one field within a cadence merged."""
    ids, regions, entries = [], {}, []
    known: dict[tuple, str] = dict(given)
    for v in visits:
        key = tuple(np.round(v.centre, 9))
        mid = (v.i0 + v.i1) // 2
        if key not in known:
            ra, dec = centre_radec(tracks, v.centre, mid)
            base = rid = region_id_from_pointing(ra, dec)
            n = 1
            while rid in regions:
                n += 1
                rid = f"{base}-{n}"
            known[key] = rid
            regions[rid] = RegionSpec(rid, round(ra, 5), round(dec, 5))
        rid = known[key]
        ids.append(rid)
        start, end = tracks.times[v.i0], tracks.times[v.i1]
        last = entries[-1] if entries else None
        if (last is not None and last.region == rid
                and (start - Time(last.end_utc, scale="utc")).sec <= cond.cadence_s):
            entries[-1] = dataclasses.replace(last, end_utc=_iso(end))
        else:
            entries.append(ScheduleEntry(rid, _iso(start), _iso(end), cond.exptime_s,
                                         cond.cadence_s))
    return ids, tuple(regions.values()), tuple(entries)


def plan_night(tles: list[Tle], stations: list[StationSpec], start: Time, end: Time,
               cond: Conditions, count_stars: Callable[[float, float], int], *,
               fields: tuple[RegionSpec, ...] = (), centre_step_s: float = 32.0) -> NightPlan:
    """Plan the night from ``start`` to ``end`` for ``tles`` seen from ``stations`` (the left
    one first). With ``fields``, only those fields are visited (their ids kept); otherwise
    fields are put on the targets' tracks. ``count_stars(ra, dec)`` is
    :func:`star_counter`'s function."""
    tracks = compute_tracks(tles, stations, start, end, cond)
    mid = len(tracks.t_s) // 2
    given: dict[tuple, str] = {}
    if fields:
        cands = []
        for r in fields:
            c = field_centre(tracks, r.ra_deg, r.dec_deg, mid)
            given[tuple(np.round(c, 9))] = r.id
            cands += windows_in_field(tracks, c, cond)
    else:
        cands = candidate_windows(tracks, cond, centre_step_s)
    stars: dict[tuple, int] = {}

    def rich(centre) -> bool:
        key = tuple(np.round(centre, 9))
        if key not in stars:
            stars[key] = count_stars(*centre_radec(tracks, centre, mid))
        return stars[key] >= cond.min_stars

    best, found = best_schedule(tracks, cands, cond, rich)
    ids, regions, entries = _regions_and_entries(tracks, best.visits, cond, given)
    if fields:
        regions = tuple(r for r in fields if r.id in set(ids))
    by_region = {rid: stars.get(tuple(np.round(v.centre, 9)), 0)
                 for v, rid in zip(best.visits, ids, strict=True)}
    return NightPlan(tracks, cond, best, found, ids, regions, entries,
                     _windows_table(tracks, best.visits, ids, cond), len(cands), by_region)


def night_span(night: str, stations: list[StationSpec], max_sun_deg: float
               ) -> tuple[Time, Time]:
    """The dark hours of the evening ``night`` names (YYYY-MM-DD): from the first minute the
    Sun is below ``max_sun_deg`` at every station to the last, searched every 5 minutes from
    local noon to noon by the stations' mean longitude."""
    from astropy import units as u

    from geometry import Station
    from geometry.illumination import body_itrs_km, elevation_rad

    lon = float(np.mean([s.lon_deg for s in stations]))
    noon = Time(f"{night}T12:00:00", scale="utc") - (lon / 15.0) * u.hour
    t = noon + np.arange(0, 24 * 60 + 1, 5) * u.min
    sun = body_itrs_km("sun", t)
    dark = np.ones(len(t), bool)
    for s in stations:
        site = Station(s.id, s.lat_deg, s.lon_deg, s.height_m)
        dark &= elevation_rad(sun - site.itrs_km, site.enu_basis[2]) <= math.radians(
            max_sun_deg)
    if not dark.any():
        raise ValueError(f"night {night}: the Sun never goes below {max_sun_deg:g} deg at "
                         "every station")
    idx = np.flatnonzero(dark)
    return t[idx[0]], t[idx[-1]]


def plan_survey(tles: list[Tle], stations: list[StationSpec], start: Time, end: Time,
                cond: Conditions, count_stars: Callable[[float, float], int], *, kind: str,
                dwell_s: float, dec_deg: float | None = None) -> tuple[NightPlan, list[dict]]:
    """A survey plan (:mod:`.survey`) as a :class:`NightPlan`: its fields visited in turn,
    with the objects of ``tles`` that cross them listed as caught; and a row per visit
    (skipped ones with the reason)."""
    from .schedule import catches
    from .survey import survey_plan

    regions, entries, rows = survey_plan(kind, stations, start, end, cond, dwell_s,
                                         count_stars, dec_deg)
    tracks = compute_tracks(tles, stations, start, end, cond)
    by_id = {r.id: r for r in regions}
    visits, ids = [], []
    for e in entries:
        i0 = int(round((Time(e.start_utc, scale="utc") - start).sec / tracks.step_s))
        i1 = min(int((Time(e.end_utc, scale="utc") - start).sec // tracks.step_s),
                 len(tracks.t_s) - 1)
        r = by_id[e.region]
        c = field_centre(tracks, r.ra_deg, r.dec_deg, (i0 + i1) // 2)
        visits.append(Visit(c, i0, i1, -1, catches(tracks, c, i0, i1, cond)))
        ids.append(e.region)
    sch = Schedule(f"survey-{kind}", visits, tracks.step_s)
    return NightPlan(tracks, cond, sch, [sch], ids, regions, entries,
                     _windows_table(tracks, visits, ids, cond), len(rows),
                     {}), rows
