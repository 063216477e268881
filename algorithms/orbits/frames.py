"""Frame conversions for orbit work, all through astropy: ITRS (ECEF) <-> GCRS, GCRS -> TEME
(the element sets' frame), station positions and velocities in GCRS, and the Moon's and the
Sun's GCRS positions for the force model.

Rotations are evaluated once per time by transforming the basis vectors (as
:func:`geometry.teme_to_itrs_matrices` does), so many positions at one time cost one
transform.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.coordinates import GCRS, ITRS, TEME, CartesianRepresentation, EarthLocation, get_body
from astropy.time import Time
from scipy.interpolate import CubicSpline

from .dynamics import ThirdBodies

__all__ = ["gcrs_to_teme_matrices", "itrs_to_gcrs_matrices", "station_gcrs", "third_bodies"]


def _basis_rotations(frame_from, frame_to, t: Time) -> np.ndarray:
    """(n, 3, 3) matrices M with v_to = M v_from, from transformed basis vectors."""
    t = t.reshape(-1)
    basis = np.broadcast_to(np.eye(3), (len(t), 3, 3))
    rep = CartesianRepresentation(np.moveaxis(basis, -1, 0) * u.km, copy=False)
    src = frame_from(rep, obstime=t[:, None])
    if frame_to is GCRS:  # a direction: the GCRS origin is the geocentre, as ITRS's and TEME's
        dst = src.transform_to(GCRS(obstime=t[:, None]))
    else:
        dst = src.transform_to(frame_to(obstime=t[:, None]))
    out = dst.cartesian.xyz.to_value(u.km)
    return np.moveaxis(out, 0, -2)


def itrs_to_gcrs_matrices(times: Time) -> np.ndarray:
    """Rotations ITRS -> GCRS per time (n, 3, 3): polar motion, Earth rotation,
    precession-nutation (IAU 2006/2000A in astropy)."""
    return _basis_rotations(ITRS, GCRS, times)


def gcrs_to_teme_matrices(times: Time) -> np.ndarray:
    """Rotations GCRS -> TEME per time (n, 3, 3) (astropy's TEME frame: the true equator
    and mean equinox of date that SGP4 uses)."""
    return np.swapaxes(_basis_rotations(TEME, GCRS, times), -1, -2)


def station_gcrs(lat_deg: float, lon_deg: float, height_m: float, times: Time):
    """A station's GCRS position (n, 3) km and velocity (n, 3) km/s at ``times`` (WGS84)."""
    loc = EarthLocation.from_geodetic(lon_deg * u.deg, lat_deg * u.deg, height_m * u.m,
                                      ellipsoid="WGS84")
    pos, vel = loc.get_gcrs_posvel(times.reshape(-1))
    return (pos.xyz.to_value(u.km).T.copy(), vel.xyz.to_value(u.km / u.s).T.copy())


def third_bodies(epoch: Time, t0_s: float, t1_s: float, step_s: float = 1800.0) -> ThirdBodies:
    """The Moon's and the Sun's geocentric GCRS positions (km) from ``t0_s`` to ``t1_s``
    seconds after ``epoch``, splined through astropy's ephemeris every ``step_s`` (the Moon
    moves ~1 deg per 2 h: the spline is good to metres at 30 min)."""
    n = max(int(np.ceil((t1_s - t0_s) / step_s)), 3) + 1
    grid = np.linspace(t0_s - step_s, t1_s + step_s, n + 2)
    times = epoch + grid * u.s
    out = []
    for name in ("moon", "sun"):
        xyz = get_body(name, times).cartesian.xyz.to_value(u.km).T
        out.append(CubicSpline(grid, xyz, axis=0))
    return ThirdBodies(moon=out[0], sun=out[1])
