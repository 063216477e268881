"""An SGP4 element set fitted to an orbit: mean elements in TEME (WGS72), the TLE lines.

SGP4's elements are mean elements of its own theory, not the osculating elements of a state:
they are found by least squares (scipy ``least_squares``) of SGP4's TEME positions against
the orbit's at sample times over the pass and hours after it (so that the set extrapolates),
starting from the osculating elements of the epoch state. The parameters are the mean motion,
e cos(w), e sin(w), i, the node and the mean argument of latitude w + M (non-singular for the
near-circular MEO orbits); B* and the mean-motion derivatives stay zero (no drag at MEO). The
set is made with ``Satrec.sgp4init`` (WGS72, improved mode, as ``twoline2rv`` uses) and
written by sgp4's exporter (checksums included); the returned set is the one read back from
the lines, so its rounding (1e-4 deg, 1e-7 in e, 1e-8 rev/day, 1e-8 day: ~50 m at MEO) is in
what is compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from astropy.time import Time
from scipy.optimize import least_squares
from sgp4.api import WGS72, Satrec
from sgp4.exporter import export_tle

__all__ = ["ElementSet", "fit_element_set", "osculating_elements"]

MU_WGS72_KM3_S2 = 398_600.8
SGP4_EPOCH_JD = 2433281.5  # sgp4init's epoch: days since 1949 December 31 00:00 UT
TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class ElementSet:
    line1: str
    line2: str
    satrec: Satrec
    rms_km: float  # SGP4 minus the orbit over the fitted samples


def osculating_elements(r, v, mu: float = MU_WGS72_KM3_S2) -> dict[str, float]:
    """Classical elements of a state (Vallado Algorithm 9, RV2COE): a (km), e, i, node,
    argument of perigee, mean anomaly (radians)."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    h = np.cross(r, v)
    n = np.cross([0.0, 0.0, 1.0], h)
    rn, vn = np.linalg.norm(r), np.linalg.norm(v)
    ev = ((vn ** 2 - mu / rn) * r - (r @ v) * v) / mu
    e = np.linalg.norm(ev)
    a = 1.0 / (2.0 / rn - vn ** 2 / mu)
    inc = np.arccos(h[2] / np.linalg.norm(h))
    node = np.arctan2(n[1], n[0]) % TWO_PI
    argp = np.arctan2(np.cross(n, ev) @ h / np.linalg.norm(h), n @ ev) % TWO_PI
    nu = np.arctan2(np.cross(ev, r) @ h / np.linalg.norm(h), ev @ r) % TWO_PI
    big_e = 2.0 * np.arctan(np.sqrt((1 - e) / (1 + e)) * np.tan(nu / 2.0))
    mean = (big_e - e * np.sin(big_e)) % TWO_PI
    return {"a": a, "e": e, "i": inc, "node": node, "argp": argp, "mean": mean}


def _satrec(p, satnum: int, epoch_days: float) -> Satrec:
    n, ex, ey, inc, node, lam = p
    e = float(np.hypot(ex, ey))
    argp = float(np.arctan2(ey, ex)) % TWO_PI
    s = Satrec()
    s.sgp4init(WGS72, "i", satnum, epoch_days, 0.0, 0.0, 0.0, min(e, 0.99), argp,
               float(inc), float((lam - argp) % TWO_PI), float(n), float(node % TWO_PI))
    return s


def _positions(s: Satrec, times: Time) -> np.ndarray:
    err, r, _ = s.sgp4_array(times.jd1, times.jd2)
    r = np.asarray(r, float)
    r[np.asarray(err) != 0] = np.nan
    return r


def fit_element_set(epoch: Time, times: Time, teme_km: np.ndarray, epoch_state_teme,
                    satnum: int) -> ElementSet:
    """Mean elements at ``epoch`` whose SGP4 positions best match ``teme_km`` (n, 3) at
    ``times``; ``epoch_state_teme`` (6,) starts the search. ``satnum`` 1..99999."""
    jd = epoch.utc.jd1 - SGP4_EPOCH_JD + epoch.utc.jd2
    epoch_days = round(jd, 8)  # the TLE epoch field holds 1e-8 day
    osc = osculating_elements(epoch_state_teme[:3], epoch_state_teme[3:])
    n0 = np.sqrt(MU_WGS72_KM3_S2 / osc["a"] ** 3) * 60.0  # rad/min
    p0 = np.array([n0, osc["e"] * np.cos(osc["argp"]), osc["e"] * np.sin(osc["argp"]),
                   osc["i"], osc["node"], osc["argp"] + osc["mean"]])
    t = times.utc

    def resid(p):
        d = _positions(_satrec(p, satnum, epoch_days), t) - teme_km
        return np.nan_to_num(d, nan=1e6).ravel()

    sol = least_squares(resid, p0, x_scale=np.array([1e-6, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]),
                        diff_step=1e-9, xtol=1e-12, ftol=1e-12, max_nfev=200)
    line1, line2 = export_tle(_satrec(sol.x, satnum, epoch_days))
    back = Satrec.twoline2rv(line1, line2)
    d = _positions(back, t) - teme_km
    return ElementSet(line1, line2, back, float(np.sqrt(np.nanmean(np.sum(d ** 2, 1)))))
