"""The orbit propagator: two-body against Kepler's equation, its state transition matrix
against finite differences, and the force model's sizes at the 6-hour MEO horizon against
SGP4 of real GPS element sets (the truth the simulator uses)."""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.time import Time
from orbit_truth import element_set, truth_gcrs
from test_orbits_iod import GPS_LIKE, kepler_position

from algorithms.orbits import ForceModel, propagate
from algorithms.orbits.frames import third_bodies

SIX_H = 6 * 3600.0
EPOCH = Time("2012-10-22T22:30:00", scale="utc")


def test_two_body_propagation_follows_keplers_equation_for_six_hours():
    t = np.array([-SIX_H, -600.0, 0.0, 900.0, SIX_H])
    got = propagate(GPS_LIKE, t, ForceModel(with_j2=False))[:, :3]
    want = np.array([kepler_position(GPS_LIKE, x) for x in t])
    assert np.max(np.linalg.norm(got - want, axis=1)) < 1e-5  # km


def test_repeated_and_unsorted_times_get_their_own_states():
    t = np.array([300.0, -300.0, 300.0, 0.0, 100.0])
    got = propagate(GPS_LIKE, t)
    assert np.array_equal(got[0], got[2]) and np.allclose(got[3], GPS_LIKE, atol=0)
    assert np.allclose(got[4], propagate(GPS_LIKE, [100.0])[0], atol=1e-9)


def test_state_transition_matrix_matches_central_differences():
    model = ForceModel(bodies=third_bodies(EPOCH, -100.0, 4000.0))
    t = [-1800.0, 3600.0]
    _, phi = propagate(GPS_LIKE, t, model, with_stm=True)
    steps = np.array([0.01] * 3 + [1e-5] * 3)
    fd = np.empty_like(phi)
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = steps[k]
        fd[:, :, k] = (propagate(GPS_LIKE + dx, t, model)
                       - propagate(GPS_LIKE - dx, t, model)) / (2 * steps[k])
    assert np.allclose(phi, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def test_force_model_sizes_at_six_hours_for_gps_element_sets():
    for satnum in (23953, 25030):
        l1, l2 = element_set(satnum)
        t = np.array([-SIX_H, SIX_H])
        x0 = truth_gcrs(l1, l2, EPOCH.reshape(1))[0]
        sgp4 = truth_gcrs(l1, l2, EPOCH + t * u.s)[:, :3]
        bodies = third_bodies(EPOCH, -SIX_H - 100, SIX_H + 100)
        two_body = propagate(x0, t, ForceModel(with_j2=False))[:, :3]
        j2 = propagate(x0, t, ForceModel())[:, :3]
        full = propagate(x0, t, ForceModel(bodies=bodies))[:, :3]
        size = lambda a, b: np.linalg.norm(a - b, axis=1)  # noqa: E731
        assert np.all((size(j2, two_body) > 2.0) & (size(j2, two_body) < 8.0))
        assert np.all((size(full, j2) > 0.2) & (size(full, j2) < 2.0))
        assert np.all(size(full, sgp4) < 1.5)
