"""Issue 18's acceptance figures on a processed simulated night (every stage run): per fitted
track, the orbit's 3-D rms from the truth at the detection times against the detections' own,
the fitted element set's pointing error 6 hours after the pass from either station, and
whether the 3-sigma covariance covers the epoch position error.

The truth is the night's own element sets (the simulator drew the frames from them, SGP4):
a measurement script, not a test (``python tests/orbits_realchain.py ARCHIVE NIGHT``).
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
from astropy import units as u
from astropy.coordinates import GCRS, ITRS, TEME, CartesianRepresentation
from astropy.time import Time
from sgp4.api import Satrec

from geometry import Station, read_tles
from schemas import Archive

CHI2_3D_3SIGMA = 14.16  # P(chi2_3 <= x) = 0.9973, the 1-D 3-sigma probability


def _time(values) -> Time:
    return Time(pd.DatetimeIndex(values).tz_convert(None).to_numpy("datetime64[ns]"),
                scale="utc")


def _to_gcrs(xyz_km: np.ndarray, t: Time, frame) -> np.ndarray:
    rep = CartesianRepresentation(np.atleast_2d(xyz_km).T * u.km)
    return frame(rep, obstime=t).transform_to(GCRS(obstime=t)).cartesian.xyz.to_value(u.km).T


def sgp4_gcrs(line1: str, line2: str, t: Time) -> np.ndarray:
    sat = Satrec.twoline2rv(line1, line2)
    _, r, _ = sat.sgp4_array(np.atleast_1d(t.jd1), np.atleast_1d(t.jd2))
    return _to_gcrs(np.asarray(r), t, TEME)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def track_figures(archive: Archive, night: str) -> pd.DataFrame:
    """One row per fitted track of an identified object (its truth element set known)."""
    m = archive.manifest(night)
    truth_sets = {str(t.satnum): t for t in read_tles(archive.path("tle", night=night),
                                                      strict=False)}
    orbits = pd.read_parquet(archive.path("orbits", night=night))
    res = pd.read_parquet(archive.path("orbit_residuals", night=night))
    links = pd.read_parquet(archive.path("track_detections", night=night))
    det = pd.read_parquet(archive.path("detections", night=night))
    stations = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in (m.left, m.right)]
    rows = []
    for o in orbits[orbits.status == "ok"].itertuples(index=False):
        truth = truth_sets.get(str(o.object_id))
        if truth is None:
            continue
        mine = links[links.track_id == o.track_id].merge(det, on=["pair_id", "x_left",
                                                                  "y_left"])
        r = res[(res.track_id == o.track_id) & (res.station == m.left.id)]
        r = mine[["pair_id", "x_left", "y_left"]].merge(r, on=["pair_id", "x_left", "y_left"])
        t_obs = _time(mine.t_obs_x)
        # the triangulated positions and the orbit where the light left the object
        t_em = t_obs - (mine.range_left_km.to_numpy() / 299792.458) * u.s
        xyz = mine[["x_ecef_km", "y_ecef_km", "z_ecef_km"]].to_numpy()
        measured = _to_gcrs(xyz, t_obs, ITRS)
        orbit = measured + r[["dx_km", "dy_km", "dz_km"]].to_numpy()
        true = sgp4_gcrs(truth.line1, truth.line2, t_em)
        epoch = _time([o.epoch])
        err = np.array([o.x_km, o.y_km, o.z_km]) - sgp4_gcrs(truth.line1, truth.line2,
                                                             epoch)[0]
        cov = np.reshape(o.covariance, (6, 6))[:3, :3]
        later = _time([mine.t_obs_x.max()]) + 6 * u.h
        fitted = sgp4_gcrs(o.tle_line1, o.tle_line2, later)[0]
        real = sgp4_gcrs(truth.line1, truth.line2, later)[0]
        sites = [_to_gcrs(s.itrs_km, later, ITRS)[0] for s in stations]
        rows.append({
            "track_id": o.track_id, "object_id": o.object_id, "n": len(mine),
            "arc_s": float((mine.t_obs_x.max() - mine.t_obs_x.min()).total_seconds()),
            "orbit_rms_km": float(np.sqrt((np.linalg.norm(orbit - true, axis=1) ** 2).mean())),
            "det_rms_km": float(np.sqrt((np.linalg.norm(measured - true, axis=1) ** 2).mean())),
            "pointing_6h_deg": float(max(_angle_deg(fitted - s, real - s) for s in sites)),
            "chi2_epoch": float(err @ np.linalg.solve(cov, err)),
        })
    out = pd.DataFrame(rows)
    if len(out):
        out["ratio"] = out.orbit_rms_km / out.det_rms_km
        out["covered"] = out.chi2_epoch <= CHI2_3D_3SIGMA
    return out


if __name__ == "__main__":
    archive, night = Archive(sys.argv[1]), sys.argv[2]
    figures = track_figures(archive, night)
    pd.set_option("display.width", 200)
    print(figures.to_string(float_format=lambda v: f"{v:.3f}"))
    if len(figures):
        print(f"ratio max {figures.ratio.max():.3f} (target <= 0.5); pointing 6 h after: "
              f"median {figures.pointing_6h_deg.median():.3f} deg, max "
              f"{figures.pointing_6h_deg.max():.3f} (target 0.2); covered "
              f"{figures.covered.mean():.0%} (target 90 %)")
