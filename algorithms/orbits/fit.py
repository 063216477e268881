"""Weighted least squares of a track's angles and ranges for the orbit's epoch state.

Each detection gives, per station, an astrometric RA/Dec (two axes: cross-track with the
station's sigma, along the apparent motion with the larger of it and the along-streak sigma)
and a triangulated range with its sigma; the model is :mod:`.observe` (light-time included)
on the orbit :func:`.propagate.propagate` makes from the epoch state. scipy's
``least_squares`` (trust region, ``x_scale`` km and km/s) minimises the whitened residuals
with the Jacobian from the state transition matrix; the covariance is (J^T J)^-1 of the
whitened Jacobian at the solution (formal: not scaled by the fit's rms). Detections any of
whose normalised residuals exceeds ``reject_sigmas`` are left out and the fit redone, all
detections judged again against each new fit, until the set is stable.

Residuals are "orbit minus measured" (as ``dx_km`` is orbit minus triangulated), angles in
arcsec with RA times cos(Dec).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .dynamics import ForceModel
from .observe import C_KM_S, tangent_basis, view
from .propagate import propagate

__all__ = ["FitResult", "Observations", "fit_orbit", "residuals"]

ARCSEC = np.pi / (180.0 * 3600.0)
X_SCALE = np.array([1.0, 1.0, 1.0, 1e-4, 1e-4, 1e-4])  # km, km/s: a 1 km ~ 1e-4 km/s change


@dataclass(frozen=True)
class Observations:
    """m measurement rows (one per detection and station), times in seconds from the epoch.

    ``detection`` numbers the detections (0..n-1) so that a detection's rows are judged
    together; NaN angles or ranges are not used (only the other measurements of the row).
    """

    t_s: np.ndarray
    detection: np.ndarray
    ra_deg: np.ndarray
    dec_deg: np.ndarray
    sigma_cross_arcsec: np.ndarray
    sigma_along_arcsec: np.ndarray
    range_km: np.ndarray
    sigma_range_km: np.ndarray
    station_km: np.ndarray  # (m, 3) GCRS at t_s
    station_km_s: np.ndarray  # (m, 3)


@dataclass(frozen=True)
class Residuals:
    """Per measurement row: orbit minus measured, and over the sigma of that axis."""

    d_ra_arcsec: np.ndarray
    d_dec_arcsec: np.ndarray
    d_range_km: np.ndarray
    z_ra: np.ndarray
    z_dec: np.ndarray
    z_range: np.ndarray
    z_max: np.ndarray  # the row's largest |whitened residual| (along, cross, range)
    emission_states: np.ndarray  # (m, 6) the orbit at t_s - tau


@dataclass(frozen=True)
class FitResult:
    state: np.ndarray
    covariance: np.ndarray
    used: np.ndarray  # per detection (n,)
    residuals: Residuals
    rms_weighted: float
    rounds: int
    converged: bool


@dataclass(frozen=True)
class _Sky:
    """Rows' angular residuals (radians) on the measured tangent plane, with the plane's
    basis, the apparent motion's direction ``a`` (components on e_ra, e_dec) and the sigmas
    along it and across."""

    e_ra: np.ndarray
    e_dec: np.ndarray
    d_ra: np.ndarray
    d_dec: np.ndarray
    a: np.ndarray
    s_along: np.ndarray
    s_cross: np.ndarray

    def along_cross(self):
        """The whitened along-track and cross-track residuals."""
        a0, a1 = self.a[:, 0], self.a[:, 1]
        return ((a0 * self.d_ra + a1 * self.d_dec) / self.s_along,
                (-a1 * self.d_ra + a0 * self.d_dec) / self.s_cross)


def _sky(g, obs: Observations, rows) -> _Sky:
    e_ra, e_dec = tangent_basis(obs.ra_deg[rows], obs.dec_deg[rows])
    dv = g.unit - np.cross(e_ra, e_dec)  # e_ra x e_dec is the measured unit vector
    a = np.stack([np.sum(g.along * e_ra, -1), np.sum(g.along * e_dec, -1)], -1)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    s_cross = obs.sigma_cross_arcsec[rows] * ARCSEC
    s_along = np.fmax(obs.sigma_along_arcsec[rows], obs.sigma_cross_arcsec[rows]) * ARCSEC
    return _Sky(e_ra, e_dec, np.sum(dv * e_ra, -1), np.sum(dv * e_dec, -1), a, s_along,
                s_cross)


def _whitened(x, obs: Observations, tau, model, rows):
    """Whitened residual vector and Jacobian of the rows ``rows`` (bool, m), and which
    entries are measured."""
    states, phi = propagate(x, obs.t_s[rows] - tau[rows], model, with_stm=True)
    g = view(states, obs.station_km[rows], obs.station_km_s[rows])
    sky = _sky(g, obs, rows)
    # unit-vector partials: du/dr = (I - u u^T) / rho, times dr/dx0 = Phi[:3]
    proj = (np.eye(3)[None] - g.unit[:, :, None] * g.unit[:, None, :]) / g.range_km[:, None, None]
    du = proj @ phi[:, :3, :]  # (k, 3, 6)
    j_ra = np.einsum("ki,kij->kj", sky.e_ra, du)
    j_dec = np.einsum("ki,kij->kj", sky.e_dec, du)
    a = sky.a
    z_along, z_cross = sky.along_cross()
    res = [z_along, z_cross, (g.range_km - obs.range_km[rows]) / obs.sigma_range_km[rows]]
    jac = [(a[:, :1] * j_ra + a[:, 1:] * j_dec) / sky.s_along[:, None],
           (-a[:, 1:] * j_ra + a[:, :1] * j_dec) / sky.s_cross[:, None],
           np.einsum("ki,kij->kj", g.unit, phi[:, :3, :]) / obs.sigma_range_km[rows][:, None]]
    r, j = np.concatenate(res), np.concatenate(jac)
    ok = np.isfinite(r)
    return np.where(ok, r, 0.0), np.where(ok[:, None], j, 0.0), ok


def residuals(x, obs: Observations, model: ForceModel) -> Residuals:
    """Every row's residuals for epoch state ``x``, with the light time from the orbit."""
    tau = _light_times(x, obs, model)
    states = propagate(x, obs.t_s - tau, model)
    g = view(states, obs.station_km, obs.station_km_s)
    every = np.ones(len(obs.t_s), bool)
    sky = _sky(g, obs, every)
    a = sky.a
    # the sigma of each sky axis: C = a a^T s_along^2 + c c^T s_cross^2
    var_ra = a[:, 0] ** 2 * sky.s_along ** 2 + a[:, 1] ** 2 * sky.s_cross ** 2
    var_dec = a[:, 1] ** 2 * sky.s_along ** 2 + a[:, 0] ** 2 * sky.s_cross ** 2
    z_along, z_cross = sky.along_cross()
    d_rng = g.range_km - obs.range_km
    z_rng = d_rng / obs.sigma_range_km
    z_max = np.nanmax(np.abs(np.stack([z_along, z_cross, z_rng])), axis=0)
    return Residuals(sky.d_ra / ARCSEC, sky.d_dec / ARCSEC, d_rng, sky.d_ra / np.sqrt(var_ra),
                     sky.d_dec / np.sqrt(var_dec), z_rng, z_max, states)


def _light_times(x, obs, model, iterations: int = 2) -> np.ndarray:
    """tau per row: tau = |r(t - tau) - R(t)| / c, by fixed-point iteration from tau = 0
    (each step gains ~v/c ~ 1e-5: two steps are well below a micro-second)."""
    tau = np.zeros(len(obs.t_s))
    for _ in range(iterations):
        r = propagate(x, obs.t_s - tau, model)[:, :3]
        tau = np.linalg.norm(r - obs.station_km, axis=-1) / C_KM_S
    return tau


def _solve(x0, obs, tau, model, rows):
    cache = {}

    def both(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _whitened(x, obs, tau, model, rows)
        return cache[key]

    sol = least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1], x_scale=X_SCALE,
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=100)
    return sol


def fit_orbit(obs: Observations, x0, model: ForceModel, reject_sigmas: float = 4.0,
              max_rounds: int = 5) -> FitResult:
    """Fit the epoch state to ``obs`` from the first state ``x0``, rejecting outliers."""
    n = int(obs.detection.max()) + 1
    used = np.ones(n, bool)
    x = np.asarray(x0, float)
    rounds = 0
    while True:
        rounds += 1
        tau = _light_times(x, obs, model)
        sol = _solve(x, obs, tau, model, used[obs.detection])
        x = sol.x
        res = residuals(x, obs, model)
        worst = np.zeros(n)
        np.maximum.at(worst, obs.detection, np.nan_to_num(res.z_max, nan=0.0))
        new_used = worst <= reject_sigmas
        if (np.array_equal(new_used, used) or new_used.sum() < 3
                or rounds >= max_rounds):
            break
        used = new_used
    converged = bool(sol.success)
    rows = used[obs.detection]
    r, j, ok = _whitened(x, obs, _light_times(x, obs, model), model, rows)
    js = j * X_SCALE  # inverted in scaled units (km and 1e-4 km/s), then scaled back
    cov = X_SCALE[:, None] * np.linalg.inv(js.T @ js) * X_SCALE[None, :]
    rms = float(np.sqrt(np.mean(r[ok] ** 2)))
    return FitResult(x, cov, used, res, rms, rounds, converged)
