"""Frame conversions for orbit work, all through astropy: ITRS (ECEF) <-> GCRS, GCRS -> TEME
(the element sets' frame), station positions and velocities in GCRS, and the Moon's and the
Sun's GCRS positions for the force model.

The rotations are geometry's (:func:`geometry.topocentric.itrs_to_gcrs_matrices` and
:func:`~geometry.topocentric.gcrs_to_teme_matrices`: the matrices of astropy's own chains), so
many positions at one time cost one matrix.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.coordinates import EarthLocation, get_body
from astropy.time import Time
from scipy.interpolate import CubicSpline

from geometry.topocentric import gcrs_to_teme_matrices, itrs_to_gcrs_matrices

from .dynamics import ThirdBodies

__all__ = ["gcrs_to_teme_matrices", "itrs_to_gcrs_matrices", "station_gcrs", "third_bodies"]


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
