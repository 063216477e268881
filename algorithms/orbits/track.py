"""One track's orbit, from its detections alone: the first orbit (:mod:`.iod`) from three
triangulated positions, the weighted fit (:mod:`.fit`) of both stations' angles and the
ranges, the SGP4 element set (:mod:`.elements`) fitted to that orbit, and, for an identified
track, the comparison with its catalog element set over the pass (:mod:`.compare`). The
catalog set is only compared with: it never starts or constrains the fit.

Times: the epoch is the reception time of the track's middle detection; the triangulated
positions belong to their light-time epochs t_obs - range_left / c (DESIGN, Conventions).
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u
import numpy as np
import pandas as pd
from astropy.time import Time
from sgp4.api import Satrec

from geometry import Station

from .compare import ric_difference
from .config import OrbitsConfig
from .dynamics import ForceModel
from .elements import ElementSet, fit_element_set
from .fit import FitResult, Observations, fit_orbit
from .frames import gcrs_to_teme_matrices, itrs_to_gcrs_matrices, station_gcrs, third_bodies
from .iod import initial_state
from .observe import C_KM_S
from .propagate import propagate

__all__ = ["TrackOrbit", "fit_track", "force_model", "track_observations"]

SIDES = ("left", "right")
MAX_ELEMENT_SAMPLES_IN_PASS = 40


@dataclass(frozen=True)
class TrackOrbit:
    epoch: Time
    fit: FitResult
    method: str  # the first orbit's: "gibbs" or "herrick-gibbs"
    elements: ElementSet
    rms_3d_km: float
    residuals: pd.DataFrame  # per detection and station (the orbit_residuals columns)
    catalog_ric_rms_km: tuple[float, float, float] | None
    far_from_elements: bool


def force_model(cfg: OrbitsConfig, epoch: Time, t_first_s: float, t_last_s: float):
    """The force model of ``cfg`` for propagating an orbit of ``epoch`` from ``t_first_s`` to
    ``t_last_s`` seconds after it (the Moon's and the Sun's ephemeris splined over that span,
    a minute beyond): what the fit used, for whoever propagates its orbits (exports)."""
    bodies = third_bodies(epoch, t_first_s - 60.0, t_last_s + 60.0) if cfg.third_body else None
    return ForceModel(with_j2=cfg.j2, bodies=bodies)


def _tuple_time(values) -> Time:
    return Time(pd.DatetimeIndex(values).tz_convert(None).to_numpy("datetime64[ns]"),
                scale="utc")


def track_observations(dets: pd.DataFrame, sites: dict[str, Station], epoch: Time):
    """The measurement rows of a track's detections (sorted by t_obs): left rows then right
    rows; and the reception times. ``sites``: the stations (``geometry.Station``, from the
    manifest) by side."""
    t_obs = _tuple_time(dets["t_obs"])
    t_s = (t_obs - epoch).to_value(u.s)
    n = len(dets)
    cols: dict[str, list] = {k: [] for k in ("ra", "dec", "sc", "rng", "pos", "vel")}
    for side in SIDES:
        s = sites[side]
        pos, vel = station_gcrs(s.lat_deg, s.lon_deg, s.height_m, t_obs)
        cols["ra"].append(dets[f"ra_{side}_deg"].to_numpy(float))
        cols["dec"].append(dets[f"dec_{side}_deg"].to_numpy(float))
        cols["sc"].append(dets[f"sigma_{side}_arcsec"].to_numpy(float))
        cols["rng"].append(dets[f"range_{side}_km"].to_numpy(float))
        cols["pos"].append(pos)
        cols["vel"].append(vel)
    along = dets["sigma_along_arcsec"].to_numpy(float)
    sig_r = dets["sigma_range_km"].to_numpy(float)
    obs = Observations(
        t_s=np.tile(t_s, 2), detection=np.tile(np.arange(n), 2),
        ra_deg=np.concatenate(cols["ra"]), dec_deg=np.concatenate(cols["dec"]),
        sigma_cross_arcsec=np.concatenate(cols["sc"]),
        sigma_along_arcsec=np.tile(np.where(np.isfinite(along), along, 0.0), 2),
        range_km=np.concatenate(cols["rng"]), sigma_range_km=np.tile(sig_r, 2),
        station_km=np.concatenate(cols["pos"]), station_km_s=np.concatenate(cols["vel"]))
    return obs, t_obs


def _triangulated_gcrs(dets: pd.DataFrame, t_obs: Time) -> tuple[Time, np.ndarray]:
    """The triangulated positions in GCRS, at their light-time epochs."""
    t_em = t_obs - dets["range_left_km"].to_numpy(float) / C_KM_S * u.s
    itrs = dets[["x_ecef_km", "y_ecef_km", "z_ecef_km"]].to_numpy(float)
    return t_em, np.einsum("nij,nj->ni", itrs_to_gcrs_matrices(t_em), itrs)


def _element_set(epoch, x, model, t_em_s, satnum, cfg: OrbitsConfig) -> ElementSet:
    step = max(1, len(t_em_s) // MAX_ELEMENT_SAMPLES_IN_PASS)
    after = np.arange(cfg.elements_step_s, cfg.elements_after_h * 3600.0 + 1e-6,
                      cfg.elements_step_s)
    t_s = np.concatenate([t_em_s[::step], t_em_s[-1:], t_em_s[-1] + after])
    times = epoch + t_s * u.s
    m = gcrs_to_teme_matrices(times)
    teme = np.einsum("nij,nj->ni", m, propagate(x, t_s, model)[:, :3])
    m0 = gcrs_to_teme_matrices(epoch.reshape(1))[0]
    return fit_element_set(epoch, times, teme, np.concatenate([m0 @ x[:3], m0 @ x[3:]]),
                           satnum)


def _catalog(catalog: Satrec, t_em: Time, states: np.ndarray, cov_pos: np.ndarray,
             cfg: OrbitsConfig):
    """RIC rms of the orbit minus the catalog set at the detections, and the far flag."""
    err, r, _ = catalog.sgp4_array(t_em.utc.jd1, t_em.utc.jd2)
    cat = np.einsum("nji,nj->ni", gcrs_to_teme_matrices(t_em), np.asarray(r, float))
    ric = ric_difference(states, cat)
    rms = tuple(float(v) for v in np.sqrt(np.mean(ric ** 2, axis=0)))
    diff = states[:, :3] - cat
    maha = np.sqrt(np.einsum("ni,nij,nj->n", diff, np.linalg.inv(cov_pos), diff))
    far = bool(np.max(np.linalg.norm(diff, axis=1)) > cfg.far_floor_km
               and np.max(maha) > cfg.far_sigmas)
    return (rms if not np.any(err) else None), far


def fit_track(dets: pd.DataFrame, sites: dict[str, Station], satnum: int,
              cfg: OrbitsConfig | None = None, catalog: Satrec | None = None) -> TrackOrbit:
    """The orbit, element set and residuals of one track (``dets``: its detections with the
    issue-18 columns, any order)."""
    cfg = cfg if cfg is not None else OrbitsConfig()
    dets = dets.sort_values("t_obs").reset_index(drop=True)
    t_obs = _tuple_time(dets["t_obs"])
    t_em, tri = _triangulated_gcrs(dets, t_obs)
    t0 = t_em[0]
    i2, x_iod, method = initial_state((t_em - t0).to_value(u.s), tri, cfg.iod_switch_deg)
    epoch = t_obs[i2]
    x0 = propagate(x_iod, [(epoch - t_em[i2]).to_value(u.s)], ForceModel(with_j2=False))[0]
    obs, _ = track_observations(dets, sites, epoch)
    span = (t_obs[-1] - epoch).to_value(u.s) + cfg.elements_after_h * 3600.0
    model = force_model(cfg, epoch, (t_obs[0] - epoch).to_value(u.s), span)
    fit = fit_orbit(obs, x0, model, cfg.reject_sigmas, cfg.max_reject_rounds)
    n = len(dets)
    left = fit.residuals.emission_states[:n]  # the orbit at the left station's light time
    t_em_orbit = epoch + obs.t_s[:n] * u.s - (
        np.linalg.norm(left[:, :3] - obs.station_km[:n], axis=1) / C_KM_S) * u.s
    tri = np.einsum("nij,nj->ni", itrs_to_gcrs_matrices(t_em_orbit), dets[
        ["x_ecef_km", "y_ecef_km", "z_ecef_km"]].to_numpy(float))
    dx = left[:, :3] - tri
    rms_3d = float(np.sqrt(np.mean(np.sum(dx[fit.used] ** 2, axis=1))))
    t_em_s = (t_em_orbit - epoch).to_value(u.s)
    elements = _element_set(epoch, fit.state, model, t_em_s, satnum, cfg)
    ric, far = None, False
    if catalog is not None:
        _, phi = propagate(fit.state, t_em_s, model, with_stm=True)
        cov_pos = (phi @ fit.covariance @ np.swapaxes(phi, 1, 2))[:, :3, :3]
        ric, far = _catalog(catalog, t_em_orbit, left, cov_pos, cfg)
    res = fit.residuals
    table = pd.DataFrame({
        "pair_id": np.tile(dets["pair_id"].to_numpy(object), 2) if "pair_id" in dets
        else None,
        # the detection's key (a split streak gives a track two detections in one pair)
        "x_left": np.tile(dets["x_left"].to_numpy(float), 2) if "x_left" in dets else np.nan,
        "y_left": np.tile(dets["y_left"].to_numpy(float), 2) if "y_left" in dets else np.nan,
        "t_obs": np.tile(dets["t_obs"].to_numpy(), 2),
        "station": np.repeat([sites[s].name for s in SIDES], n),
        "d_ra_arcsec": res.d_ra_arcsec, "d_dec_arcsec": res.d_dec_arcsec,
        "d_range_km": res.d_range_km, "z_ra": res.z_ra, "z_dec": res.z_dec,
        "z_range": res.z_range,
        "dx_km": np.tile(dx[:, 0], 2), "dy_km": np.tile(dx[:, 1], 2),
        "dz_km": np.tile(dx[:, 2], 2), "used": np.tile(fit.used, 2)})
    return TrackOrbit(epoch, fit, method, elements, rms_3d, table, ric, far)
