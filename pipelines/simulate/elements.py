"""Synthetic element sets that put an object of a given orbit class at a given point.

The simulator needs objects that cross a field at a time, as the paper pointed its telescopes at
predicted apparitions. A state vector is built at the point (circular for MEO/GEO, a Molniya
ellipse otherwise), converted to elements, and the elements are corrected until SGP4 itself puts
the object at the point: the TLE file, not the construction, is the ground truth.
"""

from __future__ import annotations

import numpy as np
from astropy.time import Time
from sgp4.api import WGS72, Satrec
from sgp4.exporter import export_tle
from sgp4.ext import rv2coe

from geometry import Tle, parse_tles, propagate_teme, teme_to_itrs_matrices

__all__ = ["ORBIT_CLASSES", "element_set_through", "tle_text"]

MU_WGS72 = 398600.8  # km^3/s^2, the constant SGP4 uses
_JD_1949 = 2433281.5  # sgp4init counts epoch days from 1949 December 31 0h UT

#: class -> (inclination deg, semi-major axis km or None for circular, eccentricity)
ORBIT_CLASSES = {
    "MEO-GPS": (55.0, None, 0.0),
    "MEO-GLONASS": (64.8, None, 0.0),
    "HEO-MOLNIYA": (63.4, 26562.0, 0.72),
    "GEO": (0.05, None, 0.0),
}


def _state_at(r: np.ndarray, orbit_class: str, rng: np.random.Generator) -> np.ndarray:
    """A TEME velocity (km/s) for an object of ``orbit_class`` at TEME position ``r``."""
    incl_deg, a, e = ORBIT_CLASSES[orbit_class]
    rn = np.linalg.norm(r)
    rhat = r / rn
    zhat = np.array([0.0, 0.0, 1.0])
    north = zhat - rhat[2] * rhat
    cos_lat = np.linalg.norm(north)
    if orbit_class == "GEO":
        return np.cross([0.0, 0.0, 7.2921159e-5], r)
    cos_i = np.cos(np.radians(incl_deg))
    if cos_lat < cos_i:
        raise ValueError(f"{orbit_class}: a point at latitude "
                         f"{np.degrees(np.arccos(cos_lat)):.1f} deg cannot lie on an orbit "
                         f"inclined {incl_deg} deg")
    north /= cos_lat
    west = np.cross(rhat, north)
    cos_phi = cos_i / cos_lat
    sin_phi = np.sqrt(max(0.0, 1.0 - cos_phi**2)) * (1 if rng.random() < 0.5 else -1)
    normal = cos_phi * north + sin_phi * west
    that = np.cross(normal, rhat)  # prograde transverse direction
    if a is None:
        return np.sqrt(MU_WGS72 / rn) * that
    e = max(e, rn / a - 1.0 + 1e-3)
    p = a * (1 - e**2)
    cos_nu = np.clip((p / rn - 1.0) / e, -1.0, 1.0)
    nu = np.arccos(cos_nu) * (1 if rng.random() < 0.5 else -1)
    h = np.sqrt(MU_WGS72 / p)
    return h * e * np.sin(nu) * rhat + h * (1 + e * np.cos(nu)) * that


def _satrec(r, v, epoch: Time, satnum: int) -> Satrec:
    _, a, ecc, incl, node, argp, _, m, arglat, truelon, lonper = rv2coe(list(r), list(v),
                                                                          MU_WGS72)
    undefined = 999999.0  # rv2coe's marker for angles a circular/equatorial orbit lacks
    if node >= undefined:  # equatorial: measure from the x axis
        node = 0.0
        argp = 0.0 if lonper >= undefined else lonper
        if argp == 0.0:
            m = truelon
    if argp >= undefined:  # circular: perigee at the node, mean = true = argument of latitude
        argp, m = 0.0, arglat
    if not (a > 0 and 0 <= ecc < 1):
        raise ValueError(f"state gives no bound orbit (a={a}, e={ecc})")
    n = np.sqrt(MU_WGS72 / a**3) * 60.0  # rad/min
    sat = Satrec()
    sat.sgp4init(WGS72, "i", satnum, float(epoch.utc.jd - _JD_1949), 0.0, 0.0, 0.0, ecc,
                 argp % (2 * np.pi), incl, m % (2 * np.pi), n, node % (2 * np.pi))
    return sat


def element_set_through(point_itrs_km: np.ndarray, epoch: Time, orbit_class: str, *,
                        satnum: int, name: str, rng: np.random.Generator,
                        iterations: int = 30, tolerance_km: float = 0.005) -> Tle:
    """An element set whose SGP4 position at ``epoch`` is ``point_itrs_km``.

    Exact up to the TLE text's precision (angles to 1e-4 deg: under 0.2 km at 40,000 km).

    Raises
    ------
    ValueError
        The point cannot lie on an orbit of that class (too far from the equator for the
        inclination, or no bound orbit).
    """
    if orbit_class not in ORBIT_CLASSES:
        raise ValueError(f"unknown orbit class {orbit_class!r}; known: {sorted(ORBIT_CLASSES)}")
    m = teme_to_itrs_matrices(epoch)[0]
    r_target = m.T @ np.asarray(point_itrs_km, float)
    v_target = _state_at(r_target, orbit_class, rng)
    r_try, v_try = r_target.copy(), v_target.copy()
    for _ in range(iterations):
        sat = _satrec(r_try, v_try, epoch, satnum)
        err, r_got, v_got = sat.sgp4(epoch.utc.jd1, epoch.utc.jd2)
        if err:
            raise ValueError(f"SGP4 error {err} for a {orbit_class} element set")
        miss = r_target - np.asarray(r_got)
        if np.linalg.norm(miss) < tolerance_km:
            break
        r_try = r_try + miss
        v_try = v_try + (v_target - np.asarray(v_got))
    line1, line2 = export_tle(sat)
    (tle,) = parse_tles([name, line1, line2], source=f"synthetic {name}")
    pos = propagate_teme([tle], epoch).position_km[0, 0]
    if np.linalg.norm(pos - r_target) > 0.5:  # the TLE text rounds (4 decimals of a degree)
        raise ValueError(f"{name}: synthetic elements miss the target by "
                         f"{np.linalg.norm(pos - r_target):.3f} km")
    return tle


def tle_text(tles: list[Tle]) -> str:
    """The three-line text of element sets, as a TLE file holds them."""
    return "".join(f"{t.name}\n{t.line1}\n{t.line2}\n" for t in tles)
