"""The ``orbits`` stage: get a track's detections, fit (:func:`algorithms.orbits.fit_track`),
put the ``orbits`` row and the ``orbit_residuals`` rows. One unit per track."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from algorithms.orbits import OrbitsConfig, fit_track
from geometry import Station, parse_tles
from schemas import get_artifact

from ..base import Connection, Stage, register_stage

__all__ = ["OrbitsStage"]

#: the detections' columns the fit reads (issue 18's true times and directions among them)
NEEDED = ("t_obs", "ra_left_deg", "dec_left_deg", "ra_right_deg", "dec_right_deg",
          "sigma_left_arcsec", "sigma_right_arcsec", "sigma_along_arcsec", "range_left_km",
          "range_right_km", "sigma_range_km", "x_ecef_km", "y_ecef_km", "z_ecef_km")
KEY = ["pair_id", "x_left", "y_left"]
MAX_SATNUM = 339_999  # the largest an element set's five columns hold (alpha-5: Z9999)


@register_stage
class OrbitsStage(Stage):
    """An orbit, its covariance, residuals and an SGP4 element set per track."""

    name = "orbits"
    version = "2"  # 2: residuals carry the detection key (x_left, y_left)
    inputs = {
        "manifest": Connection("night_manifest", "the stations", prerequisite=True),
        "tle": Connection("tle", "the catalog element sets, only to compare an identified "
                                 "track's orbit with its set (never a start or a prior)",
                          prerequisite=True, optional=True),
        "detections": Connection("detections", "positions with their true times, both "
                                               "stations' directions, sigmas, ranges"),
        "tracks": Connection("tracks", "which object each track is, identified or not",
                             optional=True, needs_producer=True),
        "track_detections": Connection("track_detections", "each track's detections",
                                       optional=True, needs_producer=True),
    }
    outputs = {
        "orbits": Connection("orbits", "per track: orbit, covariance, element set"),
        "residuals": Connection("orbit_residuals", "per detection and station"),
    }
    Config = OrbitsConfig
    unit_kind = "track"

    def units(self, io) -> list[str]:
        tracks = io.table("tracks")
        return [] if tracks is None else sorted(tracks.track_id.tolist())

    def run_unit(self, io, unit: str) -> dict[str, Any]:
        track = io.table("tracks").set_index("track_id").loc[unit]
        members = io.table("track_detections")
        members = members[members.track_id == unit]
        dets = io.table("detections")
        rows = members[KEY].merge(dets, on=KEY, how="left", suffixes=("", "_det"))
        row, residuals = orbit_rows(unit, track, rows, _stations(io.manifest), _catalog(io),
                                    self.config)
        return {"orbits": pd.DataFrame([row]), "residuals": residuals}


def _stations(manifest) -> dict[str, Station]:
    return {side: Station(st.id, st.lat_deg, st.lon_deg, st.height_m)
            for side, st in (("left", manifest.left), ("right", manifest.right))}


def _catalog(io) -> dict[int, Any]:
    """The night's element sets by catalog number (none without a TLE file)."""
    if not io.refs("tle"):
        return {}
    tles = parse_tles(io.read_one("tle"), source="tle.txt", strict=False, errors=[])
    return {t.satnum: t for t in tles}


def _failed(unit, track, n: int, reason: str) -> dict[str, Any]:
    """A track without an orbit: its row with every orbit column empty (a night whose tracks
    all fail still writes the whole table)."""
    row: dict[str, Any] = dict.fromkeys(get_artifact("orbits").schema.names)
    row.update({"track_id": unit, "object_id": track.object_id,
                "correlated": bool(track.correlated), "status": "failed", "reason": reason,
                "n_obs": n})
    return row


def orbit_rows(unit: str, track, rows: pd.DataFrame, stations: dict[str, Station],
               catalog: dict, cfg: OrbitsConfig) -> tuple[dict, pd.DataFrame]:
    """One track's ``orbits`` row and ``orbit_residuals`` rows (run step, no I/O)."""
    empty = pd.DataFrame(columns=["track_id"])
    missing = [c for c in NEEDED if c not in rows]
    if missing:
        return _failed(unit, track, 0, "the detections lack " + ", ".join(missing)), empty
    rows = rows.dropna(subset=["t_obs", "x_ecef_km"])
    if len(rows) < cfg.min_detections:
        return _failed(unit, track, len(rows), f"{len(rows)} detections, fewer than "
                       f"{cfg.min_detections}"), empty
    if not (str(track.object_id).isdigit() and 0 < int(track.object_id) <= MAX_SATNUM):
        return _failed(unit, track, len(rows), f"object id {track.object_id!r} is no catalog "
                       "number an element set can carry"), empty
    satnum = int(track.object_id)
    tle = catalog.get(satnum) if bool(track.correlated) else None
    try:
        orbit = fit_track(rows, stations, satnum, cfg, tle.satrec() if tle else None)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return _failed(unit, track, len(rows), f"fit failed: {exc}"), empty
    fit, ric = orbit.fit, orbit.catalog_ric_rms_km
    if not fit.converged:
        return _failed(unit, track, len(rows), "the least-squares fit did not converge"), empty
    n_rejected = int((~fit.used).sum())
    row = {
        "track_id": unit, "object_id": track.object_id, "correlated": bool(track.correlated),
        "status": "ok",
        "reason": (f"{n_rejected} of {len(fit.used)} detections rejected beyond "
                   f"{cfg.reject_sigmas:g} sigma" if n_rejected else None),
        "epoch": pd.Timestamp(orbit.epoch.datetime64).tz_localize("UTC"),
        **dict(zip(("x_km", "y_km", "z_km", "vx_km_s", "vy_km_s", "vz_km_s"),
                   map(float, fit.state), strict=True)),
        "covariance": [float(v) for v in fit.covariance.ravel()],
        "n_obs": int(fit.used.sum()), "rms_weighted": fit.rms_weighted,
        "rms_3d_km": orbit.rms_3d_km,
        "tle_line1": orbit.elements.line1, "tle_line2": orbit.elements.line2,
        "cat_radial_rms_km": ric[0] if ric else None,
        "cat_intrack_rms_km": ric[1] if ric else None,
        "cat_crosstrack_rms_km": ric[2] if ric else None,
        "flag": "far_from_elements" if orbit.far_from_elements else None,
    }
    return row, orbit.residuals.assign(track_id=unit)
