"""First orbits from three positions: Gibbs and Herrick-Gibbs (Vallado Algorithms 54/55),
against Vallado's textbook examples 7-3 and 7-4 (the conic must pass through the other two
positions) and an analytic Keplerian orbit."""

from __future__ import annotations

import numpy as np

from algorithms.orbits import ForceModel, gibbs, herrick_gibbs, initial_state, propagate

KEPLER = ForceModel(with_j2=False)
GPS_LIKE = np.array([26560.0, 0.0, 0.0, 0.0, 3.874 * np.cos(0.96), 3.874 * np.sin(0.96)])


def kepler_position(state0, t_s, mu=398_600.4418):
    """Two-body position at ``t_s`` from a state, through Kepler's equation (an independent
    path: elements, Newton's method on M = E - e sin E, the perifocal frame)."""
    r0, v0 = state0[:3], state0[3:]
    h = np.cross(r0, v0)
    ev = np.cross(v0, h) / mu - r0 / np.linalg.norm(r0)
    e = np.linalg.norm(ev)
    a = 1.0 / (2.0 / np.linalg.norm(r0) - v0 @ v0 / mu)
    p_hat = ev / e
    q_hat = np.cross(h / np.linalg.norm(h), p_hat)
    nu0 = np.arctan2(r0 @ q_hat, r0 @ p_hat)
    e0 = 2 * np.arctan(np.sqrt((1 - e) / (1 + e)) * np.tan(nu0 / 2))
    m = e0 - e * np.sin(e0) + np.sqrt(mu / a ** 3) * t_s
    big_e = m
    for _ in range(50):
        big_e -= (big_e - e * np.sin(big_e) - m) / (1 - e * np.cos(big_e))
    return a * (np.cos(big_e) - e) * p_hat + a * np.sqrt(1 - e * e) * np.sin(big_e) * q_hat


def conic_miss_km(state, target, mu=398_600.4418):
    """How far ``target`` lies from the conic of ``state``: out of its plane, and from the
    radius r = p / (1 + e cos nu) the conic has at the target's true anomaly."""
    r, v = state[:3], state[3:]
    h = np.cross(r, v)
    ev = np.cross(v, h) / mu - r / np.linalg.norm(r)
    out_of_plane = abs(target @ h) / np.linalg.norm(h)
    nu = np.arctan2(np.cross(ev, target) @ h / np.linalg.norm(h), ev @ target)
    radius = (h @ h / mu) / (1.0 + np.linalg.norm(ev) * np.cos(nu))
    return max(out_of_plane, abs(radius - np.linalg.norm(target)))


def test_gibbs_conic_passes_through_vallado_example_7_3():
    r1, r2, r3 = (np.array(v) for v in ([0.0, 0.0, 6378.137], [0.0, -4464.696, -5102.509],
                                        [0.0, 5740.323, 3189.068]))
    state = np.concatenate([r2, gibbs(r1, r2, r3)])
    assert conic_miss_km(state, r1) < 1e-6 and conic_miss_km(state, r3) < 1e-6


def test_herrick_gibbs_reproduces_vallado_example_7_4_positions():
    r1, r2, r3 = (np.array(v) for v in ([3419.85564, 6019.82602, 2784.60022],
                                        [2935.91195, 6326.18324, 2660.59584],
                                        [2434.95202, 6597.38674, 2521.52311]))
    v2 = herrick_gibbs(r1, r2, r3, 0.0, 76.48, 153.04)
    back, ahead = propagate(np.concatenate([r2, v2]), [-76.48, 76.56], KEPLER)[:, :3]
    # ~4.5 deg of a low orbit: Herrick-Gibbs's truncation leaves ~20 m in 76 s (0.3 m/s)
    assert np.linalg.norm(back - r1) < 0.05 and np.linalg.norm(ahead - r3) < 0.05
    assert np.linalg.norm(v2 - gibbs(r1, r2, r3)) < 1e-3


def test_gibbs_is_exact_on_a_keplerian_orbit_at_wide_angles():
    t = np.array([-3000.0, 0.0, 2500.0])  # ~25 and 21 deg of a GPS orbit
    r = [kepler_position(GPS_LIKE, x) for x in t]
    assert np.allclose(gibbs(*r), GPS_LIKE[3:], atol=1e-9)


def test_herrick_gibbs_beats_gibbs_on_noisy_short_arcs():
    rng = np.random.default_rng(3)
    dt = 1.0 / 360.0 * 43080.0  # 1 deg of a GPS orbit
    r = np.array([kepler_position(GPS_LIKE, x) for x in (-dt, 0.0, dt)])
    err_g, err_h = [], []
    for _ in range(100):
        p = r + rng.normal(0.0, 1.0, r.shape)  # 1 km per coordinate
        err_g.append(np.linalg.norm(gibbs(*p) - GPS_LIKE[3:]))
        err_h.append(np.linalg.norm(herrick_gibbs(*p, -dt, 0.0, dt) - GPS_LIKE[3:]))
    assert np.median(err_h) < 0.05 * np.median(err_g)


def test_initial_state_takes_herrick_gibbs_under_the_switch_and_gibbs_above():
    t = np.linspace(-3600.0, 3600.0, 31)  # +-30 deg
    p = np.array([kepler_position(GPS_LIKE, x) for x in t])
    i2, state, method = initial_state(t, p, switch_deg=20.0)
    assert method == "gibbs" and i2 == 15 and np.allclose(state[3:], GPS_LIKE[3:], atol=1e-8)
    short = np.abs(t) <= 600.0
    assert initial_state(t[short], p[short], switch_deg=20.0)[2] == "herrick-gibbs"
