"""Equations of motion of an Earth satellite in GCRS (treated as EME2000): two-body + J2, and
optionally the Moon's and the Sun's tidal (third-body) attraction, with the gradient of the
acceleration for the variational equations.

GCRS and EME2000 (J2000 mean equator and equinox) differ by the frame bias, ~0.02" (23 mas):
below the 1" of the measurements, so the GCRS is used as EME2000 everywhere (the exports say
EME2000). The J2 term is the zonal harmonic of Vallado, Fundamentals of Astrodynamics and
Applications (4th ed.), eq. 8-30, in the GCRS axes: the pole of date moves from the GCRS pole by
precession-nutation, ~0.2 deg in 2012, which changes the J2 acceleration by ~0.4 % (a few
metres over a pass, tens of metres over 6 h at MEO); the third-body term is Vallado eq. 8-36
(the acceleration of the satellite minus that of the Earth).

What matters at the 6-hour MEO horizon, measured by propagating the GCRS state of the real
GPS element sets 23953 and 25030 (2012-10-22) 6 h both ways (``tests/test_orbits_propagate.py``
pins it): J2 moves the position by 3-5 km against two-body, the Moon and the Sun together by
0.3-1.0 km (2-10" from the stations: small against the 0.2 deg target, not against the 1"
measurements, so they are on by default); with both, the numerical orbit stays within 0.2-1.1
km of SGP4 over the 12 h. J3 (~5e-4 of J2 at MEO: metres), solar radiation pressure
(~1e-10 km/s^2: ~30 m in 6 h) and drag (none at 20,000 km) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["EARTH_RADIUS_KM", "GM_EARTH_KM3_S2", "GM_MOON_KM3_S2", "GM_SUN_KM3_S2", "J2",
           "ForceModel", "ThirdBodies", "acceleration", "acceleration_gradient", "bodies_at"]

#: EGM96 / WGS84 constants (Vallado Table D-1); the element sets use WGS72 (elements.py)
GM_EARTH_KM3_S2 = 398_600.4418
EARTH_RADIUS_KM = 6378.137
J2 = 1.08262668e-3
GM_MOON_KM3_S2 = 4902.800066
GM_SUN_KM3_S2 = 1.32712440018e11


@dataclass(frozen=True)
class ThirdBodies:
    """The Moon's and the Sun's GCRS positions (km) over a span, as cubic splines in the
    seconds from the orbit's epoch (built by :func:`algorithms.orbits.frames.third_bodies`)."""

    moon: CubicSpline
    sun: CubicSpline


@dataclass(frozen=True)
class ForceModel:
    """Which accelerations act: central body always, J2 if ``with_j2``, the Moon and the Sun
    if ``bodies`` is given."""

    with_j2: bool = True
    bodies: ThirdBodies | None = None


def _j2_acceleration(r: np.ndarray) -> np.ndarray:
    """J2 acceleration (km/s^2) at GCRS position ``r`` (km), Vallado eq. 8-30."""
    x, y, z = r
    r2 = r @ r
    k = -1.5 * J2 * GM_EARTH_KM3_S2 * EARTH_RADIUS_KM ** 2 / r2 ** 2.5
    f = 5.0 * z * z / r2
    return k * np.array([x * (1.0 - f), y * (1.0 - f), z * (3.0 - f)])


def _third_body(r: np.ndarray, body: np.ndarray, gm: float) -> np.ndarray:
    """Tidal acceleration of a body at ``body`` on a satellite at ``r`` (Vallado eq. 8-36)."""
    d = body - r
    return gm * (d / np.linalg.norm(d) ** 3 - body / np.linalg.norm(body) ** 3)


def bodies_at(t_s: float, model: ForceModel) -> tuple | None:
    """((Moon, GM), (Sun, GM)) at ``t_s`` seconds from the epoch, or None without them:
    evaluated once per time for :func:`acceleration` and :func:`acceleration_gradient`."""
    if model.bodies is None:
        return None
    return ((model.bodies.moon(t_s), GM_MOON_KM3_S2), (model.bodies.sun(t_s), GM_SUN_KM3_S2))


def acceleration(r: np.ndarray, model: ForceModel, bodies: tuple | None) -> np.ndarray:
    """Acceleration (km/s^2) at position ``r``, ``bodies`` from :func:`bodies_at`."""
    a = -GM_EARTH_KM3_S2 * r / np.linalg.norm(r) ** 3
    if model.with_j2:
        a = a + _j2_acceleration(r)
    for body, gm in bodies or ():
        a = a + _third_body(r, body, gm)
    return a


def acceleration_gradient(r: np.ndarray, model: ForceModel, bodies: tuple | None) -> np.ndarray:
    """d(acceleration)/d(position), 3x3 (1/s^2): the central term analytic,
    -mu/r^3 (I - 3 r r^T / r^2); J2 by central differences (0.1 km steps: relative error
    ~1e-8 of a term itself ~1e-3 of the central one); the tidal terms analytic,
    mu_b/d^3 (3 d d^T / d^2 - I) with d the satellite-to-body vector."""
    rn = np.linalg.norm(r)
    g = -GM_EARTH_KM3_S2 / rn ** 3 * (np.eye(3) - 3.0 * np.outer(r, r) / rn ** 2)
    if model.with_j2:
        h = 0.1
        cols = [(_j2_acceleration(r + h * e) - _j2_acceleration(r - h * e)) / (2 * h)
                for e in np.eye(3)]
        g = g + np.array(cols).T
    for body, gm in bodies or ():
        d = body - r
        dn = np.linalg.norm(d)
        g = g + gm / dn ** 3 * (3.0 * np.outer(d, d) / dn ** 2 - np.eye(3))
    return g
