"""The measurement model: what a station sees of an orbit at a reception time t_obs.

The light that reaches the station at t_obs left the object at t_obs - tau, tau = |r(t_obs -
tau) - R(t_obs)| / c (~0.07 s for MEO: the object moves ~0.27 km, ~3" from the stations, so it
matters at 1"). The modelled measurements are the astrometric topocentric direction (GCRS axes)
of d = r(t_obs - tau) - R(t_obs), as RA and Dec, and the range |d| (the triangulated range is
that of the light-time position: DESIGN, Conventions). The diurnal aberration (the station's
~0.3 km/s, <= 0.32") is not in the astrometric direction (issue 18 plan: the detections'
directions are astrometric).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

C_KM_S = 299_792.458

__all__ = ["C_KM_S", "Geometry", "light_time_s", "radec_deg", "tangent_basis", "view"]


def radec_deg(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RA in [0, 360) and Dec (degrees) of vectors ``d`` (n, 3)."""
    ra = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
    dec = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    return ra, dec


def tangent_basis(ra_deg, dec_deg) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (n, 3) of increasing RA and of increasing Dec at (ra, dec): a small
    direction change dv has d_ra cos(dec) = e_ra . dv and d_dec = e_dec . dv (radians)."""
    a, d = np.radians(ra_deg), np.radians(dec_deg)
    e_ra = np.stack([-np.sin(a), np.cos(a), np.zeros_like(a)], axis=-1)
    e_dec = np.stack([-np.sin(d) * np.cos(a), -np.sin(d) * np.sin(a), np.cos(d)], axis=-1)
    return e_ra, e_dec


def light_time_s(r_obj: np.ndarray, r_station: np.ndarray) -> np.ndarray:
    """One-way light time (s) from positions ``r_obj`` to ``r_station`` (n, 3) km."""
    return np.linalg.norm(r_obj - r_station, axis=-1) / C_KM_S


@dataclass(frozen=True)
class Geometry:
    """The modelled view of an orbit from stations at n reception times."""

    ra_deg: np.ndarray
    dec_deg: np.ndarray
    range_km: np.ndarray
    unit: np.ndarray  # (n, 3) unit line of sight
    #: (n, 3) unit vector in the sky's tangent plane along the apparent motion
    along: np.ndarray


def view(states: np.ndarray, r_station: np.ndarray, v_station: np.ndarray) -> Geometry:
    """RA, Dec, range and the apparent motion's direction of objects with GCRS ``states``
    (n, 6: at the emission times t_obs - tau) seen from stations at ``r_station`` /
    ``v_station`` (n, 3: at the reception times)."""
    d = states[:, :3] - r_station
    rng = np.linalg.norm(d, axis=-1)
    unit = d / rng[:, None]
    ra, dec = radec_deg(d)
    rel = states[:, 3:] - v_station
    perp = rel - np.sum(rel * unit, axis=-1, keepdims=True) * unit
    along = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
    return Geometry(ra, dec, rng, unit, along)
