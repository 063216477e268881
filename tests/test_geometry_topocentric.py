"""The topocentric RA/Dec of a satellite's camera ray, against astropy's own chain.

The camera ray is the apparent direction the simulator and the predictions use
(:func:`geometry.apparent_direction_itrs`: light time, diurnal aberration). The independent
figure: the object's SGP4 position at the emission time t - tau and the station's position at
the reception time t, each carried to GCRS by astropy at its own epoch, subtracted.
"""

from __future__ import annotations

from pathlib import Path

import astropy.units as u
import numpy as np
import pytest
from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
from astropy.time import Time

from geometry import Station, apparent_direction_itrs, parse_tles, propagate_itrs
from geometry.orbits import C_KM_S
from geometry.sky import angular_separation, radec_to_unit
from geometry.topocentric import (
    itrs_to_gcrs_matrices,
    remove_diurnal_aberration,
    topocentric_radec_deg,
)

TLE = Path(__file__).resolve().parents[1] / "../shared/testdata/tle_2012-10-22_gnss_molniya.txt"
FELEACU = Station("feleacu", 46.7101, 23.5935, 743.0)


def _gcrs_km(xyz_km, t: Time) -> np.ndarray:
    rep = CartesianRepresentation(np.asarray(xyz_km, float).T * u.km)
    g = ITRS(rep, obstime=t).transform_to(GCRS(obstime=t)).cartesian.xyz.to_value(u.km)
    return np.asarray(g, float).T


def _case():
    if not TLE.is_file():
        pytest.skip(f"{TLE} absent: the night's real element sets live outside the repository "
                    "(CI has them)")
    tles = parse_tles(TLE.read_text().splitlines())[:6]
    t = Time("2012-10-22T20:15:00", scale="utc") + np.arange(3) * 600 * u.s
    st = propagate_itrs(tles, t)
    O = FELEACU.itrs_km
    return tles, t, st, O


def test_rotation_is_orthonormal_and_a_pure_rotation():
    t = Time(["2012-10-22T20:15:00", "2024-01-01T00:00:00"], scale="utc")
    M = itrs_to_gcrs_matrices(t)
    assert M.shape == (2, 3, 3)
    np.testing.assert_allclose(M @ np.swapaxes(M, 1, 2), np.broadcast_to(np.eye(3), M.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-12)


def test_camera_ray_gives_the_light_time_direction_in_gcrs_to_a_milliarcsec():
    tles, t, st, O = _case()
    for k in range(len(t)):
        X, V = st.position_km[:, k], st.velocity_km_s[:, k]
        ray = apparent_direction_itrs(X, V, O)
        ra, dec = topocentric_radec_deg(ray, O, Time([t[k]] * len(X)))
        # independent: astropy positions at emission (object) and reception (station)
        tau = np.linalg.norm(X - O, axis=-1) / C_KM_S
        for n, tle in enumerate(tles):
            te = t[k] - tau[n] * u.s
            Xe = propagate_itrs([tle], te).position_km[0, 0]
            rho = _gcrs_km(Xe[None], te)[0] - _gcrs_km(O[None], t[k])[0]
            got = radec_to_unit(np.radians(ra[n]), np.radians(dec[n]))
            err = np.degrees(angular_separation(got, rho)) * 3600
            assert err < 1e-3, (tle.name, err)


def test_diurnal_aberration_is_the_station_velocity_over_c():
    # a ray perpendicular to the station's velocity is turned by |v|/c (0.3" at 46 deg N)
    O = FELEACU.itrs_km
    v = np.cross([0, 0, 7.292115e-5], O)
    perp = np.cross(v, O)
    perp /= np.linalg.norm(perp)
    g = remove_diurnal_aberration(perp, O)
    turn = np.degrees(angular_separation(g, perp)) * 3600
    np.testing.assert_allclose(turn, np.degrees(np.linalg.norm(v) / C_KM_S) * 3600, rtol=1e-6)
    assert 0.2 < turn < 0.3
