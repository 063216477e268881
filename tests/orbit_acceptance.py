"""Issue 18's acceptance figures for the orbit of a track, on truth-derived tracks
(tests/orbit_truth.py: real element sets of the paper's night as the truth, ~1" angles and
~10 km ranges): the orbit's 3-D rms at the detection times against the detections' own, the
fitted element set 6 h past the pass against the truth set seen from either station, and the
covariance's 3-sigma coverage."""

from __future__ import annotations

import time
from dataclasses import dataclass

import astropy.units as u
import numpy as np
from astropy.time import Time
from orbit_truth import STATIONS, element_set, retarded, simulated_track, truth_gcrs
from scipy.stats import chi2
from sgp4.api import Satrec

from algorithms.orbits import OrbitsConfig, fit_track, force_model, propagate
from geometry import Station

SITES = {"left": Station("feleacu", *STATIONS["feleacu"]),
         "right": Station("marisel", *STATIONS["marisel"])}
#: the paper night's MEO objects (Table 2) and the start of their passes (UTC)
MEO = {23953: "2012-10-22T22:21:32", 25030: "2012-10-22T22:47:48",
       36112: "2012-10-22T21:33:24", 37137: "2012-10-22T21:35:40"}
CHI2_3SIGMA = {k: float(chi2.ppf(0.9973, k)) for k in (3, 6)}


@dataclass(frozen=True)
class Figures:
    rms_orbit_km: float  # orbit minus truth at the detections
    rms_detections_km: float  # triangulated minus truth
    sep_6h_deg: float  # fitted set vs truth set 6 h after the pass, worse station
    maha_epoch_3d: float  # epoch position error over its covariance (squared)
    maha_epoch_6d: float
    maha_6h_3d: float  # position error 6 h after the pass, covariance propagated
    seconds: float


def separation_deg(a, b) -> float:
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def figures(satnum: int, start: str, minutes: float, seed: int,
            cfg: OrbitsConfig | None = None) -> Figures:
    track = simulated_track(satnum, start, minutes, seed=seed)
    track["pair_id"] = [f"p{i:04d}" for i in range(len(track))]
    l1, l2 = element_set(satnum)
    t0 = time.perf_counter()
    orbit = fit_track(track, SITES, 90000, cfg, Satrec.twoline2rv(l1, l2))
    seconds = time.perf_counter() - t0
    n = len(track)
    truth = track[["truth_x", "truth_y", "truth_z"]].to_numpy()
    at = orbit.fit.residuals.emission_states[:n, :3]
    tri = at - orbit.residuals[["dx_km", "dy_km", "dz_km"]].to_numpy()[:n]
    rms = lambda d: float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))  # noqa: E731
    later = Time(track.t_obs.iloc[-1].tz_convert(None).to_datetime64(), scale="utc") + 6 * u.h
    seps = []
    for station in STATIONS:
        want, site, _ = retarded(l1, l2, later.reshape(1), station)
        got, _, _ = retarded(orbit.elements.line1, orbit.elements.line2, later.reshape(1),
                             station)
        seps.append(separation_deg(want[0, :3] - site[0], got[0, :3] - site[0]))
    err = orbit.fit.state - truth_gcrs(l1, l2, orbit.epoch.reshape(1))[0]
    cov = orbit.fit.covariance
    dt = (later - orbit.epoch).to_value(u.s)
    model = force_model(cfg if cfg is not None else OrbitsConfig(), orbit.epoch, 0.0, dt)
    state, phi = propagate(orbit.fit.state, [dt], model, with_stm=True)
    cov_6h = (phi[0] @ cov @ phi[0].T)[:3, :3]
    err_6h = state[0, :3] - truth_gcrs(l1, l2, later.reshape(1))[0, :3]
    return Figures(rms(at - truth), rms(tri - truth), max(seps),
                   float(err[:3] @ np.linalg.solve(cov[:3, :3], err[:3])),
                   float(err @ np.linalg.solve(cov, err)),
                   float(err_6h @ np.linalg.solve(cov_6h, err_6h)), seconds)


def summary(rows: list[Figures]) -> dict[str, float]:
    ratio = np.array([f.rms_orbit_km / f.rms_detections_km for f in rows])
    return {
        "tracks": len(rows),
        "ratio_max": float(ratio.max()), "ratio_median": float(np.median(ratio)),
        "sep_6h_deg_max": max(f.sep_6h_deg for f in rows),
        "sep_6h_deg_median": float(np.median([f.sep_6h_deg for f in rows])),
        "coverage_epoch_3d": float(np.mean([f.maha_epoch_3d <= CHI2_3SIGMA[3] for f in rows])),
        "coverage_epoch_6d": float(np.mean([f.maha_epoch_6d <= CHI2_3SIGMA[6] for f in rows])),
        "coverage_6h_3d": float(np.mean([f.maha_6h_3d <= CHI2_3SIGMA[3] for f in rows])),
        "seconds_per_track": float(np.mean([f.seconds for f in rows])),
    }
