"""The orbit frames against astropy's own transforms and SGP4's TEME."""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.coordinates import GCRS, ITRS, CartesianRepresentation, EarthLocation
from astropy.time import Time
from orbit_truth import element_set, truth_gcrs
from sgp4.api import Satrec

from algorithms.orbits.frames import gcrs_to_teme_matrices, itrs_to_gcrs_matrices, station_gcrs

TIMES = Time("2012-10-22T22:00:00", scale="utc") + np.array([0.0, 1800.0, 3600.0]) * u.s


def test_gcrs_to_teme_returns_sgp4s_own_teme_positions():
    l1, l2 = element_set(23953)
    gcrs = truth_gcrs(l1, l2, TIMES)[:, :3]  # SGP4 TEME -> GCRS by an astropy SkyCoord
    _, r, _ = Satrec.twoline2rv(l1, l2).sgp4_array(TIMES.jd1, TIMES.jd2)
    got = np.einsum("nij,nj->ni", gcrs_to_teme_matrices(TIMES), gcrs)
    assert np.max(np.linalg.norm(got - r, axis=1)) < 1e-6  # km


def test_itrs_to_gcrs_matches_astropys_position_transform():
    x = np.array([19500.0, 2500.0, 17700.0])
    want = ITRS(CartesianRepresentation(np.tile(x, (3, 1)).T * u.km), obstime=TIMES) \
        .transform_to(GCRS(obstime=TIMES)).cartesian.xyz.to_value(u.km).T
    got = np.einsum("nij,j->ni", itrs_to_gcrs_matrices(TIMES), x)
    assert np.max(np.linalg.norm(got - want, axis=1)) < 1e-6


def test_station_gcrs_is_the_rotated_itrs_position_moving_with_the_earth():
    loc = EarthLocation.from_geodetic(23.6 * u.deg, 46.7 * u.deg, 743.0 * u.m)
    pos, vel = station_gcrs(46.7, 23.6, 743.0, TIMES)
    itrs = loc.itrs.cartesian.xyz.to_value(u.km)
    assert np.max(np.linalg.norm(pos - np.einsum("nij,j->ni", itrs_to_gcrs_matrices(TIMES),
                                                 itrs), axis=1)) < 1e-6
    ahead, behind = (station_gcrs(46.7, 23.6, 743.0, TIMES + dt * u.s)[0] for dt in (0.5, -0.5))
    assert np.max(np.linalg.norm(vel - (ahead - behind), axis=1)) < 1e-6  # km/s
