"""Numerical propagation of a GCRS state with its state transition matrix (STM).

The state (x, y, z km; vx, vy, vz km/s) and the STM Phi = d state(t) / d state(epoch) are
integrated together (the variational equations dPhi/dt = A Phi, A = [[0, I], [G, 0]], G the
acceleration gradient: Montenbruck & Gill, Satellite Orbits, eq. 7.42) by scipy's ``solve_ivp``
(DOP853, an 8th-order Runge-Kutta) with tight tolerances (rtol 1e-12: ~0.1 mm on 26,000 km).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .dynamics import ForceModel, acceleration, acceleration_gradient, bodies_at

__all__ = ["propagate"]

RTOL = 1e-12
ATOL = 1e-9  # km and km/s: ~1 micron, below rtol at these sizes


def _rhs(model: ForceModel, with_stm: bool):
    def f(t, y):
        r, v = y[:3], y[3:6]
        bodies = bodies_at(t, model)
        out = np.empty_like(y)
        out[:3] = v
        out[3:6] = acceleration(r, model, bodies)
        if with_stm:
            phi = y[6:].reshape(6, 6)
            dphi = np.empty((6, 6))
            dphi[:3] = phi[3:]
            dphi[3:] = acceleration_gradient(r, model, bodies) @ phi[:3]
            out[6:] = dphi.ravel()
        return out
    return f


def _one_way(state0, times, model, with_stm):
    """Integrate from t = 0 to the (sorted, all of one sign) ``times``."""
    y0 = np.concatenate([state0, np.eye(6).ravel()]) if with_stm else np.asarray(state0)
    end = times[-1] if times[-1] != 0 else times[0]
    if end == 0:
        return np.repeat(y0[None], len(times), axis=0)
    sol = solve_ivp(_rhs(model, with_stm), (0.0, end), y0, method="DOP853", t_eval=times,
                    rtol=RTOL, atol=ATOL)
    if not sol.success:
        raise RuntimeError(f"propagation failed: {sol.message}")
    return sol.y.T


def propagate(state0, t_s, model: ForceModel | None = None, *, with_stm: bool = False):
    """States (n, 6) at ``t_s`` (seconds from the epoch of ``state0``, any order and sign),
    and with ``with_stm`` also the STMs (n, 6, 6).

    Times before and after the epoch are integrated backwards and forwards from it.
    """
    model = model if model is not None else ForceModel()
    t = np.asarray(t_s, float).ravel()
    width = 42 if with_stm else 6
    out = np.empty((len(t), width))
    for sel in (t >= 0, t < 0):
        idx = np.flatnonzero(sel)
        if not len(idx):
            continue
        # t_eval must be strictly monotonic in the direction of integration: unique times
        uniq, back = np.unique(np.abs(t[idx]), return_inverse=True)
        ys = _one_way(np.asarray(state0, float), np.copysign(uniq, t[idx][0] or 1.0), model,
                      with_stm)
        out[idx] = ys[back]
    states = out[:, :6]
    if with_stm:
        return states, out[:, 6:].reshape(-1, 6, 6)
    return states
