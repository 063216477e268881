"""Topocentric right ascension and declination of an Earth-orbiting object seen in a camera.

A camera calibrated on the stars' apparent places (:mod:`geometry.sky`) maps a pixel to the
*apparent* ITRS direction of a satellite there: the light-time position, as seen by the
station moving with the Earth's rotation (diurnal aberration, up to 0.3 arcsec), with no annual
aberration (the satellite shares the Earth's orbital motion; :func:`geometry.
apparent_direction_itrs`). The direction an orbit determination wants is

    rho = X_GCRS(t - tau) - O_GCRS(t),        tau = |rho| / c,

the vector from the station at the reception time ``t`` to the object where it was when the
light left it, in the geocentric celestial frame (Vallado, *Fundamentals of Astrodynamics*,
4th ed., Sec. 4.4 "astrometric" topocentric coordinates, light time included). Here the
diurnal aberration is removed to first order (u = u_app - v/c, renormalised, v = omega x O
the station's velocity in ITRS axes: the neglected terms are (v/c)^2 ~ 2e-12 rad) and the
ITRS components are rotated to GCRS with astropy's rigorous ITRS -> CIRS -> GCRS chain
(polar motion, Earth rotation angle, precession-nutation and frame bias; a rotation: astropy
applies aberration only between the barycentric and geocentric frames), its matrices taken
from the functions that chain calls. GCRS and EME2000
(J2000 mean equator and equinox) differ by the frame bias, 23 mas: below every sigma here.

Times are the reception times (UTC); the light time is the fitter's to model, as for any
astrometric observation.
"""

from __future__ import annotations

import numpy as np
from astropy.coordinates.builtin_frames.intermediate_rotation_transforms import (
    cirs_to_itrs_mat,
    gcrs_to_cirs_mat,
    teme_to_itrs_mat,
)
from astropy.time import Time

from geometry.orbits import C_KM_S, EARTH_ROTATION_RAD_S
from geometry.sky import unit_to_radec

__all__ = ["itrs_to_gcrs_matrices", "gcrs_to_teme_matrices", "remove_diurnal_aberration",
           "topocentric_radec_deg"]


def _times(times) -> Time:
    t = times if isinstance(times, Time) else Time(times, scale="utc")
    return t.reshape(-1)


def itrs_to_gcrs_matrices(times) -> np.ndarray:
    """Rotations ``(n, 3, 3)`` taking ITRS vector components to GCRS at each time;
    ``v_gcrs = M @ v_itrs``.

    The matrices of astropy's own ITRS -> CIRS -> GCRS chain for geocentric vectors (polar
    motion, Earth rotation angle, IAU 2006/2000A precession-nutation and frame bias, with
    astropy's IERS tables), taken from the functions its frame transformations call rather
    than by transforming three axes through the frame machinery: the same rotations to
    1e-16, 30 times faster (2.5 ms, not 84 ms, a call; triangulate asks once a pair).
    """
    t = _times(times)
    return np.swapaxes(cirs_to_itrs_mat(t) @ gcrs_to_cirs_mat(t), -1, -2)


def gcrs_to_teme_matrices(times) -> np.ndarray:
    """Rotations ``(n, 3, 3)`` GCRS -> TEME (the true equator and mean equinox of date that
    SGP4 uses) at each time, through ITRS as astropy's TEME frame goes: the matrices of its
    chain, as :func:`itrs_to_gcrs_matrices`."""
    t = _times(times)
    return np.swapaxes(teme_to_itrs_mat(t), -1, -2) @ cirs_to_itrs_mat(t) @ gcrs_to_cirs_mat(t)


def remove_diurnal_aberration(u_app_itrs, station_itrs_km) -> np.ndarray:
    """Unit directions without the station's diurnal aberration (first order, ITRS axes).

    An observer moving at v sees a direction u at u + v/c minus its component along u
    (Bradley; Vallado Sec. 4.4): subtracting v/c and renormalising undoes it to (v/c)^2.
    """
    u_app = np.asarray(u_app_itrs, float)
    omega = np.array([0.0, 0.0, EARTH_ROTATION_RAD_S])
    v = np.cross(omega, np.asarray(station_itrs_km, float))  # km/s
    g = u_app / np.linalg.norm(u_app, axis=-1, keepdims=True) - v / C_KM_S
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def topocentric_radec_deg(u_app_itrs, station_itrs_km, times, rotations=None):
    """Astrometric topocentric (ra, dec) in degrees, GCRS, of apparent ITRS directions.

    ``u_app_itrs`` ``(n, 3)``: camera rays (apparent directions) at the reception ``times``
    (n of them, UTC) from the station at ``station_itrs_km``. See the module docstring for
    the convention: light-time position, no aberration, GCRS axes. ra in [0, 360).
    ``rotations``: :func:`itrs_to_gcrs_matrices` of ``times`` when the caller has them (both
    stations of a pair share them).
    """
    g = remove_diurnal_aberration(np.atleast_2d(u_app_itrs), station_itrs_km)
    if len(g) == 0:
        return np.empty(0), np.empty(0)
    M = itrs_to_gcrs_matrices(times) if rotations is None else rotations
    ra, dec = unit_to_radec(np.einsum("nij,nj->ni", M, g))
    return np.degrees(ra), np.degrees(dec)
