"""A first orbit from three positions: Gibbs (Vallado, Fundamentals of Astrodynamics and
Applications, 4th ed., Algorithm 54) and Herrick-Gibbs (Algorithm 55) for short arcs.

Gibbs uses the geometry of the three vectors alone (exact for a Keplerian conic) and loses
accuracy as the angles between them shrink (its sums of cross products cancel); Herrick-Gibbs
is a Taylor series in the time steps, accurate for small angles and worse as they grow.
Vallado (Sec. 7.5.2) gives Herrick-Gibbs for separations under ~1 deg and Gibbs above ~5 deg
for exact positions. Triangulated positions carry ~10 km of noise, and then the switch is about
noise, not truncation: on a GPS orbit with 1 km of noise per coordinate (measured, see
``tests/test_orbits_iod.py``) Gibbs's velocity error is 410 m/s at 1 deg, 17 m/s at 5 deg and
1.1 m/s at 20 deg, Herrick-Gibbs's 9.4, 1.8 and 1.2 m/s (its truncation error reaching 1.1 m/s
at 20 deg). :func:`initial_state` takes Herrick-Gibbs while both angles are under
``switch_deg`` (default 20 deg, the stage's ``iod_switch_deg``).
"""

from __future__ import annotations

import numpy as np

from .dynamics import GM_EARTH_KM3_S2

__all__ = ["gibbs", "herrick_gibbs", "initial_state", "separation_deg"]


def separation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees) between two vectors."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def gibbs(r1, r2, r3, mu: float = GM_EARTH_KM3_S2) -> np.ndarray:
    """Velocity (km/s) at ``r2`` of the conic through three coplanar positions (km),
    Vallado Algorithm 54: v2 = (L/r2) D x r2 + L S, L = sqrt(mu / (N D))."""
    r1, r2, r3 = (np.asarray(r, float) for r in (r1, r2, r3))
    z12, z23, z31 = np.cross(r1, r2), np.cross(r2, r3), np.cross(r3, r1)
    m1, m2, m3 = (np.linalg.norm(r) for r in (r1, r2, r3))
    n = m1 * z23 + m2 * z31 + m3 * z12
    d = z12 + z23 + z31
    s = (m2 - m3) * r1 + (m3 - m1) * r2 + (m1 - m2) * r3
    b = np.cross(d, r2)
    lg = np.sqrt(mu / (np.linalg.norm(n) * np.linalg.norm(d)))
    return lg / m2 * b + lg * s


def herrick_gibbs(r1, r2, r3, t1_s: float, t2_s: float, t3_s: float,
                  mu: float = GM_EARTH_KM3_S2) -> np.ndarray:
    """Velocity (km/s) at ``r2`` from three positions (km) at times (s), Vallado
    Algorithm 55 (a Taylor series to the fourth order in the time steps)."""
    r1, r2, r3 = (np.asarray(r, float) for r in (r1, r2, r3))
    dt21, dt31, dt32 = t2_s - t1_s, t3_s - t1_s, t3_s - t2_s
    m1, m2, m3 = (np.linalg.norm(r) for r in (r1, r2, r3))
    c1 = -dt32 * (1.0 / (dt21 * dt31) + mu / (12.0 * m1 ** 3))
    c2 = (dt32 - dt21) * (1.0 / (dt21 * dt32) + mu / (12.0 * m2 ** 3))
    c3 = dt21 * (1.0 / (dt32 * dt31) + mu / (12.0 * m3 ** 3))
    return c1 * r1 + c2 * r2 + c3 * r3


def initial_state(t_s, positions_km, switch_deg: float = 20.0) -> tuple[int, np.ndarray, str]:
    """A first state from the first, the middle and the last of time-sorted positions.

    Returns (index of the middle one, its state (6,), method "gibbs" or "herrick-gibbs"):
    Herrick-Gibbs when both angles between consecutive vectors are under ``switch_deg``.
    """
    t = np.asarray(t_s, float)
    p = np.asarray(positions_km, float)
    if len(t) < 3:
        raise ValueError("a first orbit needs three positions")
    i1, i3 = 0, len(t) - 1
    i2 = int(np.argmin(np.abs(t - 0.5 * (t[i1] + t[i3]))))
    i2 = min(max(i2, 1), len(t) - 2)
    r1, r2, r3 = p[i1], p[i2], p[i3]
    if max(separation_deg(r1, r2), separation_deg(r2, r3)) < switch_deg:
        return i2, np.concatenate([r2, herrick_gibbs(r1, r2, r3, t[i1], t[i2], t[i3])]), \
            "herrick-gibbs"
    return i2, np.concatenate([r2, gibbs(r1, r2, r3)]), "gibbs"
