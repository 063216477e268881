"""What ``skyrange export`` reads from a night (issue 18): its tracks, their detections seen from
each station, the fitted orbits, the frames' TIMEUNC and EXPTIME, the catalog's designations.

Every table is read through the archive and checked against its contract; a table that is not
there is an error that says which stage makes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from algorithms.orbits import OrbitsConfig
from schemas import Archive, read_table
from schemas.frames import read_raw_header
from schemas.manifest import NightManifest

from .currency import read_stage_record

__all__ = ["TRUE_TIME_COLUMNS", "read_tracks", "read_orbits", "station_observations",
           "FrameFacts", "frame_facts", "international_designators", "track_exptime_s"]

#: The detections' columns of issue 18 (the plan's Part A), after the contract's: the time a
#: position refers to, each station's measured direction and their 1-sigma uncertainties.
TRUE_TIME_COLUMNS = ("t_obs", "ra_left_deg", "dec_left_deg", "ra_right_deg", "dec_right_deg",
                     "sigma_left_arcsec", "sigma_right_arcsec", "sigma_along_arcsec", "cut")

_KEY = ["pair_id", "x_left", "y_left"]


def _table(archive: Archive, night: str, artifact: str, stage: str) -> pd.DataFrame:
    path = archive.path(artifact, night=night)
    if not path.exists():
        raise ValueError(f"night {night}: no {artifact} table ({path}): run the {stage} stage "
                         f"first (skyrange run {night})")
    return read_table(artifact, path).to_pandas()


def read_tracks(archive: Archive, night: str, object_id: str | None = None) -> pd.DataFrame:
    """The night's tracks (all, or those of ``object_id``), by track id."""
    tracks = _table(archive, night, "tracks", "tracks")
    if tracks.empty:
        raise ValueError(f"night {night}: the tracks table ({archive.path('tracks', night=night)})"
                         " holds no track: nothing to export")
    if object_id is not None:
        known = sorted(set(tracks.object_id))
        tracks = tracks[tracks.object_id == str(object_id)]
        if tracks.empty:
            raise ValueError(f"night {night}: no track of object {object_id!r}; the night's "
                             f"tracks are of {', '.join(known)}")
    return tracks.sort_values("track_id").reset_index(drop=True)


def read_orbits(archive: Archive, night: str, tracks: pd.DataFrame) -> pd.DataFrame:
    """The fitted orbits (status "ok") of ``tracks``; an error if none of them has one."""
    orbits = _table(archive, night, "orbits", "orbits")
    mine = orbits[orbits.track_id.isin(tracks.track_id)]
    ok = mine[mine.status == "ok"]
    if ok.empty:
        why = "; ".join(f"{r.track_id}: {r.status}" + (f" ({r.reason})" if r.reason else "")
                        for r in mine.itertuples()) or "the orbits table has none of them"
        raise ValueError(f"night {night}: no fitted orbit for the tracks "
                         f"{', '.join(tracks.track_id)}: {why}")
    return ok.sort_values("track_id").reset_index(drop=True)


def track_times(archive: Archive, night: str) -> dict[str, pd.DatetimeIndex]:
    """Per track, the distinct times (t_obs) of its detections, increasing."""
    links = _table(archive, night, "track_detections", "tracks")
    return {k: pd.DatetimeIndex(sorted(set(g.t_obs))) for k, g in links.groupby("track_id")}


def orbits_config(archive: Archive, night: str):
    """The orbits stage's parameters its last run recorded (its force model), else the
    defaults."""
    record = read_stage_record("orbits", archive, night) or {}
    known = {f for f in OrbitsConfig.__dataclass_fields__}
    params = {k: v for k, v in (record.get("params") or {}).items() if k in known}
    try:
        return OrbitsConfig(**params)
    except TypeError:  # a record of another version's parameters
        return OrbitsConfig()


def _detections(archive: Archive, night: str) -> pd.DataFrame:
    """The detections table with its true-time columns; a table made before detections had
    them is refused with what to do."""
    path = archive.path("detections", night=night)
    if path.is_file():
        names = pq.ParquetFile(path).schema_arrow.names
        missing = [c for c in TRUE_TIME_COLUMNS if c not in names]
        if missing:
            raise ValueError(f"night {night}: the detections table ({path}) lacks "
                             f"{', '.join(missing)}: it was made before positions carried "
                             f"their true times; run the triangulate stage again (skyrange "
                             f"run {night})")
    return _table(archive, night, "detections", "triangulate")


def station_observations(archive: Archive, night: str, manifest: NightManifest,
                         tracks: pd.DataFrame) -> pd.DataFrame:
    """One row per detection of ``tracks`` and station: track_id, object_id, correlated,
    region, station, frame, t_obs, ra_deg, dec_deg, sigma_arcsec (the larger of the station's
    sigma and the along-streak one: the major axis of the direction's error), range_km."""
    links = _table(archive, night, "track_detections", "tracks")
    links = links[links.track_id.isin(tracks.track_id)].drop(columns=["object_id"])
    if links.empty:
        raise ValueError(f"night {night}: the track_detections table holds no detection of "
                         f"the tracks {', '.join(tracks.track_id)}")
    det = _detections(archive, night).drop(columns=["t_obs", "object_id"])
    both = links.merge(det, on=_KEY, how="left", indicator=True)
    lost = both[both["_merge"] != "both"]
    if len(lost):
        r = lost.iloc[0]
        raise ValueError(f"night {night}: {len(lost)} track detections are not in the "
                         f"detections table (first: pair {r.pair_id} at x_left {r.x_left}, "
                         f"y_left {r.y_left}); the tracks were made from other detections: "
                         f"run the night again (skyrange run {night})")
    both = both.merge(tracks[["track_id", "object_id", "correlated", "region"]], on="track_id")
    rows = []
    for side, st in (("left", manifest.left), ("right", manifest.right)):
        along = both["sigma_along_arcsec"].to_numpy(float)
        sigma = both[f"sigma_{side}_arcsec"].to_numpy(float)
        rows.append(pd.DataFrame({
            "track_id": both.track_id, "object_id": both.object_id,
            "correlated": both.correlated, "region": both.region, "station": st.id,
            "frame": both[f"{side}_frame"], "t_obs": both.t_obs,
            "ra_deg": both[f"ra_{side}_deg"], "dec_deg": both[f"dec_{side}_deg"],
            "sigma_arcsec": np.fmax(sigma, along), "range_km": both[f"range_{side}_km"]}))
    out = pd.concat(rows, ignore_index=True)
    return out.sort_values(["station", "track_id", "t_obs"], kind="stable").reset_index(drop=True)


@dataclass(frozen=True)
class FrameFacts:
    """What a raw frame's header says that an export writes: TIMEUNC and EXPTIME [s]
    (NaN: the frame is not in the archive)."""

    time_unc_s: float
    exptime_s: float


def frame_facts(archive: Archive, night: str, obs: pd.DataFrame) -> dict[tuple, FrameFacts]:
    """(station, frame) -> :class:`FrameFacts`, from each raw frame's header."""
    out = {}
    for station, frame in sorted(set(zip(obs.station, obs.frame, strict=True))):
        refs = archive.find("raw_frame", night=night, station=station, frame=frame)
        if refs:
            h = read_raw_header(refs[0].path)
            out[station, frame] = FrameFacts(float(h.time_unc_s), float(h.exptime_s))
        else:
            out[station, frame] = FrameFacts(math.nan, math.nan)
    return out


def international_designators(archive: Archive, night: str) -> dict[str, str]:
    """Catalog number -> line 1 of its element set in the night's TLE file (where the
    international designation is, columns 10-17); {} when the night has none."""
    from geometry.orbits import parse_tles

    path = archive.path("tle", night=night)
    if not path.is_file():
        return {}
    text = path.read_text(encoding="ascii", errors="replace")
    return {str(t.satnum): t.line1 for t in parse_tles(text, source=str(path), strict=False,
                                                       errors=[])}


def track_exptime_s(manifest: NightManifest, track, exptimes) -> float | None:
    """A track's exposure [s]: the schedule's entry of its region at its start, else the one
    EXPTIME all its frames' headers give (``exptimes``), else None."""
    start = pd.Timestamp(track.t_start).tz_convert("UTC").tz_localize(None)
    for e in manifest.schedule:
        if e.region == track.region and (pd.Timestamp(e.start_utc) <= start
                                         < pd.Timestamp(e.end_utc)):
            return float(e.exptime_s)
    known = {round(x, 6) for x in exptimes if math.isfinite(x)}
    return known.pop() if len(known) == 1 else None
