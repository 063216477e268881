"""The targets' tracks through a night, seen from both stations, with every condition a plan
needs: above the minimum elevation at both stations, the Sun below the twilight limit at both,
far enough from the Moon, the object sunlit.

Directions are the apparent topocentric ones the predict stage uses (light time and diurnal
aberration, :func:`geometry.apparent_direction_itrs`), rotated into TEME: a frame fixed on the
sky over a night (its drift, precession, is 0.02 arcsec a night), so that a field tracked by an
equatorial mount is one fixed direction in it (paper Sec. 2.1: "the telescope mounts are then
programmed to compensate for Earth's motion").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from astropy import units as u
from astropy.time import Time

from geometry import Station, apparent_direction_itrs, propagate_teme, teme_to_itrs_matrices
from geometry.illumination import body_itrs_km, elevation_rad, sunlit_fraction
from geometry.orbits import Tle
from schemas import StationSpec
from stages.predict import orbit_class

__all__ = ["Conditions", "Tracks", "compute_tracks", "field_size_rad", "magnitude_estimate"]


@dataclass(frozen=True)
class Conditions:
    """What makes a moment observable, and the plan's other limits (defaults: the paper's
    camera cycle, 5 s exposures every 8 s, Sec. 3.1)."""

    min_elevation_deg: float = 30.0
    max_sun_elevation_deg: float = -12.0
    min_moon_deg: float = 30.0
    #: the fraction of the solar disc the object must see (1: outside the penumbra too)
    min_sunlit: float = 0.5
    #: the object inside both fields at least this long for a window
    min_track_s: float = 60.0
    #: the track kept this far inside the frame edges (pointing errors)
    edge_margin_px: float = 50.0
    #: position angle of image up from north through east (0: the long side along RA)
    roll_deg: float = 0.0
    min_stars: int = 6
    step_s: float = 8.0
    slew_deg_s: float = 3.0
    settle_s: float = 30.0
    max_visit_s: float = 1200.0
    exptime_s: float = 5.0
    cadence_s: float = 8.0
    #: nominal standard magnitude (1000 km, phase 90 deg) for the brightness estimate
    std_mag: float = 5.0


@dataclass
class Tracks:
    """Targets x times, for stations (first: the left one)."""

    times: Time  # (n_t,)
    t_s: np.ndarray  # seconds from the first time
    tles: list[Tle]
    names: list[str]
    ids: list[str]
    classes: list[str]
    stations: list[StationSpec]
    station_km: np.ndarray  # (n_st, 3) ITRS
    to_itrs: np.ndarray  # (n_t, 3, 3) TEME -> ITRS
    direction: np.ndarray  # (n_st, n_sat, n_t, 3) apparent, TEME axes
    elevation: np.ndarray  # (n_st, n_sat, n_t) rad
    range_km: np.ndarray  # (n_st, n_sat, n_t)
    sunlit: np.ndarray  # (n_sat, n_t) fraction of the solar disc
    phase: np.ndarray  # (n_sat, n_t) rad, Sun-object-left station
    sun_elevation: np.ndarray  # (n_st, n_t) rad
    moon_direction: np.ndarray  # (n_st, n_t, 3) TEME axes
    good: np.ndarray  # (n_sat, n_t) every condition met at every station

    @property
    def step_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0


def field_size_rad(station: StationSpec, margin_px: float) -> tuple[float, float]:
    """Half width and half height (rad, tangent plane) of a station's field, less the
    margin."""
    cam = station.camera
    return ((cam.width_px / 2.0 - margin_px) / cam.focal_px,
            (cam.height_px / 2.0 - margin_px) / cam.focal_px)


def magnitude_estimate(range_km, phase_rad, std_mag: float) -> np.ndarray:
    """Visual magnitude of a diffuse sphere of standard magnitude ``std_mag`` (at 1000 km and
    phase 90 deg): ``std_mag + 5 log10(range / 1000) - 2.5 log10(F(phase) / F(90))``,
    F(p) = ((pi - p) cos p + sin p) / pi."""
    p = np.asarray(phase_rad, float)
    f = ((np.pi - p) * np.cos(p) + np.sin(p)) / np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        return (std_mag + 5.0 * np.log10(np.asarray(range_km, float) / 1000.0)
                - 2.5 * np.log10(np.clip(f, 1e-6, None) * np.pi))


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


#: The Sun and Moon are computed this often and interpolated in TEME (the Moon moves 0.1 deg
#: in 10 min there; the interpolation's error is ~1e-6 of its distance): astropy takes ~2 ms
#: a time for them.
BODY_STEP_S = 600.0


def _body_itrs(times: Time, t_s: np.ndarray, M: np.ndarray, body: str) -> np.ndarray:
    """The Sun or the Moon (ITRS km) at every time, from a coarse grid interpolated in TEME."""
    n = max(2, int(math.ceil(t_s[-1] / BODY_STEP_S)) + 1)
    coarse_s = np.linspace(0.0, max(t_s[-1], 1.0), n)
    coarse_t = times[0] + coarse_s * u.s
    coarse = np.einsum("tji,tj->ti", teme_to_itrs_matrices(coarse_t), body_itrs_km(body, coarse_t))
    teme = np.stack([np.interp(t_s, coarse_s, coarse[:, i]) for i in range(3)], axis=-1)
    return np.einsum("tij,tj->ti", M, teme)


def compute_tracks(tles: list[Tle], stations: list[StationSpec], start: Time, end: Time,
                   cond: Conditions) -> Tracks:
    """Propagate ``tles`` from ``start`` to ``end`` every ``cond.step_s`` and evaluate the
    conditions at ``stations`` (the left one first)."""
    n_t = int(math.floor((end - start).to_value(u.s) / cond.step_s)) + 1
    t_s = np.arange(n_t) * cond.step_s
    times = start + t_s * u.s
    M, Mdot = teme_to_itrs_matrices(times, with_rate=True)
    teme = propagate_teme(tles, times)
    X = np.einsum("tij,stj->sti", M, teme.position_km)
    V = (np.einsum("tij,stj->sti", M, teme.velocity_km_s)
         + np.einsum("tij,stj->sti", Mdot, teme.position_km))
    sites = [Station(s.id, s.lat_deg, s.lon_deg, s.height_m) for s in stations]
    o = np.stack([s.itrs_km for s in sites])
    up = np.stack([s.enu_basis[2] for s in sites])
    sun = _body_itrs(times, t_s, M, "sun")
    moon = _body_itrs(times, t_s, M, "moon")
    n_st = len(sites)
    direction = np.empty((n_st,) + X.shape)
    elevation = np.empty((n_st,) + X.shape[:2])
    rng = np.empty_like(elevation)
    sun_el = np.empty((n_st, n_t))
    moon_dir = np.empty((n_st, n_t, 3))
    for k in range(n_st):
        d_itrs = apparent_direction_itrs(X, V, o[k])
        elevation[k] = elevation_rad(d_itrs, up[k])
        rng[k] = np.linalg.norm(X - o[k], axis=-1)
        direction[k] = np.einsum("tji,stj->sti", M, d_itrs)  # M^T: ITRS -> TEME
        sun_el[k] = elevation_rad(sun - o[k], up[k])
        moon_dir[k] = np.einsum("tji,tj->ti", M, _unit(moon - o[k]))
    sunlit = sunlit_fraction(X, sun[None])
    to_sun = _unit(sun[None] - X)
    to_obs = _unit(o[0] - X)
    phase = np.arccos(np.clip(np.sum(to_sun * to_obs, axis=-1), -1.0, 1.0))
    moon_sep = np.arccos(np.clip(np.einsum("ksti,kti->kst", direction, moon_dir), -1.0, 1.0))
    with np.errstate(invalid="ignore"):
        good = (np.all(elevation >= math.radians(cond.min_elevation_deg), axis=0)
                & np.all(sun_el <= math.radians(cond.max_sun_elevation_deg), axis=0)[None]
                & np.all(moon_sep >= math.radians(cond.min_moon_deg), axis=0)
                & (sunlit >= cond.min_sunlit) & (teme.error == 0))
    return Tracks(times=times, t_s=t_s, tles=list(tles),
                  names=[t.name.strip() or str(t.satnum) for t in tles],
                  ids=[str(t.satnum) for t in tles], classes=[orbit_class(t) for t in tles],
                  stations=list(stations), station_km=o, to_itrs=M, direction=direction,
                  elevation=elevation, range_km=rng, sunlit=sunlit, phase=phase,
                  sun_elevation=sun_el, moon_direction=moon_dir, good=good)
