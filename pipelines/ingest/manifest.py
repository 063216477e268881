"""The night manifest derived from the ingested frames: stations (the station files' cameras,
the frames' sites), regions (REGION keywords, else clustered pointing guesses) and a schedule of
non-overlapping windows, one per run of consecutive frames of one region."""

from __future__ import annotations

import math

import numpy as np
from astropy import units as units
from astropy.time import Time

from geometry import angular_separation, radec_to_unit
from schemas import (
    CameraSpec,
    ContractError,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationFile,
    StationSpec,
)
from schemas.frames import FrameHeader

__all__ = ["assign_regions", "schedule_windows", "night_manifest"]

_REGION_RADIUS_DEG = 1.0  # pointing guesses closer than this are one region


def assign_regions(headers: list[FrameHeader]) -> dict[int, str]:
    """Region id per frame: its REGION keyword, else a cluster of pointing guesses.

    Two stations' frames exposed at the same time are one region whatever their guesses say
    (a stereo night points both cameras at one field; a mount's guess may be degrees off), so
    clusters holding simultaneous frames of different stations are merged."""
    cluster: dict[int, int] = {}
    centres: list[np.ndarray] = []
    taken = {h.region for h in headers if h.region}
    order = sorted(range(len(headers)), key=lambda i: headers[i].date_obs.jd)
    for i in order:
        h = headers[i]
        if h.region:
            continue
        if not h.has_pointing:  # a region only through a simultaneous frame (below)
            centres.append(np.full(3, np.nan))
            cluster[i] = len(centres) - 1
            continue
        u = radec_to_unit(np.radians(h.ra_deg), np.radians(h.dec_deg))
        for k, c in enumerate(centres):
            if np.degrees(angular_separation(u, c)) < _REGION_RADIUS_DEG:
                cluster[i] = k
                break
        else:
            centres.append(u)
            cluster[i] = len(centres) - 1
    parent = list(range(len(centres)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    mids = {i: headers[i].t_mid.unix for i in cluster}
    timed = sorted(cluster, key=lambda i: mids[i])
    for a, i in enumerate(timed):
        for j in timed[a + 1:]:
            if mids[j] - mids[i] > 0.5 * max(headers[i].exptime_s, headers[j].exptime_s):
                break
            if headers[i].station != headers[j].station:
                ra_, rb = root(cluster[i]), root(cluster[j])
                parent[max(ra_, rb)] = min(ra_, rb)
    # a cluster is a region if one of its frames has a pointing guess to centre it on
    pointed = {root(cluster[i]) for i in cluster if headers[i].has_pointing}
    roots = sorted(pointed)
    number = {r: n for n, r in enumerate(roots)}
    out = {i: h.region for i, h in enumerate(headers) if h.region}
    out.update({i: _cluster_id(number[root(k)], taken) for i, k in cluster.items()
                if root(k) in pointed})
    return out


def _cluster_id(k: int, taken: set) -> str:
    rid = f"R{k + 1:02d}"
    return rid if rid not in taken else f"R{k + 1:02d}-pointing"


def schedule_windows(headers: list[FrameHeader], regions: dict[int, str]) -> list[ScheduleEntry]:
    """One window per run of consecutive frames (both stations, by start time) of one region:
    windows of different regions never overlap unless their frames do, so the schedule tells
    each frame's region (:meth:`NightManifest.region_of`)."""
    order = sorted(regions, key=lambda i: (headers[i].date_obs.jd, i))
    runs: list[list[int]] = []
    for i in order:
        if runs and regions[runs[-1][-1]] == regions[i]:
            runs[-1].append(i)
        else:
            runs.append([i])
    entries = []
    for run in runs:
        rid = regions[run[0]]
        starts = sorted(headers[i].date_obs for i in run)
        exptime = float(np.median([headers[i].exptime_s for i in run]))
        steps = np.diff([t.unix for t in starts])
        steps = steps[steps > 0.5]
        cadence = max(float(np.median(steps)) if len(steps) else exptime, exptime)
        end = max(headers[i].date_obs + headers[i].exptime_s * units.s for i in run)
        first = Time(math.floor(starts[0].unix), format="unix", scale="utc")
        last = Time(math.ceil(end.unix) + 1, format="unix", scale="utc")
        entries.append(ScheduleEntry(rid, first.utc.isot[:19], last.utc.isot[:19], exptime,
                                     cadence))
    return entries


def night_manifest(night: str, headers: list[FrameHeader], regions: dict[int, str],
              left: str | None, tle_file: str | None, catalog_file: str | None,
              shapes: list[tuple[int, int]], station_files: dict[str, StationFile],
              ) -> NightManifest:
    by_station: dict[str, list[int]] = {}
    for i, h in enumerate(headers):
        by_station.setdefault(h.station, []).append(i)
    names = sorted(by_station)
    sides = {sid: sf.station.side for sid, sf in station_files.items() if sf.station.side}
    if left is not None:
        if left not in by_station:
            raise ContractError(f"--left {left!r} is not among the stations {names}")
        names = [left] + [n for n in names if n != left]
    elif any(sides.get(n) == "left" for n in names):
        names = sorted(names, key=lambda n: (sides.get(n) != "left", n))
    elif any(sides.get(n) == "right" for n in names):
        names = sorted(names, key=lambda n: (sides.get(n) == "right", n))
    stations = []
    for side, sid in zip(("left", "right"), names, strict=False):
        idx = by_station[sid]
        lat = np.median([headers[i].lat_deg for i in idx])
        lon = np.median([headers[i].lon_deg for i in idx])
        hgt = np.median([headers[i].height_m for i in idx])
        # (one site per station: check_sites refused the frames far from the agreed one)
        h0 = headers[idx[0]]
        height_px, width_px = shapes[idx[0]]
        sf = station_files.get(sid)
        base = sf.station.camera if sf is not None else CameraSpec()
        focal = (base.focal_px if sf is not None and sf.focal_given else
                 float(np.median([headers[i].focal_px for i in idx])))
        camera = CameraSpec(
            instrume=h0.instrume if h0.instrume != "unknown" else base.instrume,
            telescop=h0.telescop if h0.telescop != "unknown" else base.telescop,
            width_px=int(width_px), height_px=int(height_px), focal_px=float(focal),
            shutter_lag_s=base.shutter_lag_s, mirrored=base.mirrored,
            focal_calibrated=bool(sf is not None and sf.focal_given
                                  and base.focal_calibrated),
            bayer_pattern=h0.bayer_pattern or base.bayer_pattern,
            black_level_adu=(h0.black_level_adu if h0.black_level_adu is not None
                             else base.black_level_adu),
            saturation_adu=(h0.saturate_adu if h0.saturate_adu is not None
                            else base.saturation_adu))
        stations.append(StationSpec(sid, float(lat), float(lon), float(hgt), side, camera))
    region_specs = []
    for rid in sorted(set(regions.values())):
        idx = [i for i, r in regions.items() if r == rid and headers[i].has_pointing]
        if not idx:
            continue  # REGION keywords but no pointing: nowhere to centre it (solved blind)
        u = radec_to_unit(np.radians([headers[i].ra_deg for i in idx]),
                          np.radians([headers[i].dec_deg for i in idx])).mean(axis=0)
        ra = float(np.degrees(np.arctan2(u[1], u[0])) % 360.0)
        dec = float(np.degrees(np.arcsin(np.clip(u[2] / np.linalg.norm(u), -1, 1))))
        region_specs.append(RegionSpec(rid, ra, dec))
    known = {r.id for r in region_specs}
    schedule = schedule_windows(headers, {i: r for i, r in regions.items() if r in known})
    return NightManifest(night=night, stations=tuple(stations), regions=tuple(region_specs),
                         schedule=tuple(sorted(schedule, key=lambda e: (e.start_utc, e.region))),
                         tle_file=tle_file, catalog_file=catalog_file,
                         description=f"ingested: {len(headers)} frames")
