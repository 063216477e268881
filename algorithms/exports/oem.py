"""A fitted orbit as a CCSDS Orbit Ephemeris Message 2.0, KVN (CCSDS 502.0-B-2).

One segment: CENTER_NAME = EARTH, REF_FRAME = EME2000 (the fit's GCRS states, taken as EME2000:
they differ by the frame bias, 23 mas, metres at GEO), TIME_SYSTEM = UTC; one ephemeris line
per epoch ``epoch x y z x_dot y_dot z_dot`` [km, km/s]; and the fit's covariance at its epoch
as the lower triangle of the 6x6 matrix, row by row (CCSDS 502.0-B-2, 5.2.5; km**2, km**2/s,
km**2/s**2).
"""

from __future__ import annotations

import numpy as np

from .kvn import ccsds_time, comment_lines, kvn

__all__ = ["oem_kvn"]


def _check_states(epochs, states) -> np.ndarray:
    states = np.asarray(states, float)
    if states.ndim != 2 or states.shape[1] != 6:
        raise ValueError(f"OEM states must be (n, 6) [km, km/s], got shape {states.shape}")
    if len(epochs) != len(states) or not len(states):
        raise ValueError(f"OEM: {len(epochs)} epochs for {len(states)} states")
    if not np.isfinite(states).all():
        raise ValueError("OEM states hold values that are not finite")
    return states


def _check_covariance(covariance) -> np.ndarray:
    cov = np.asarray(covariance, float)
    if cov.size == 36:
        cov = cov.reshape(6, 6)
    if cov.shape != (6, 6) or not np.isfinite(cov).all():
        raise ValueError(f"OEM covariance must be 6x6 finite values, got shape {cov.shape}")
    scale = np.sqrt(np.abs(np.outer(np.diag(cov), np.diag(cov)))) + 1e-300
    if np.max(np.abs(cov - cov.T) / scale) > 1e-9:
        raise ValueError("OEM covariance is not symmetric")
    return cov


def oem_kvn(epochs, states, covariance=None, *, covariance_epoch=None, object_name: str,
            object_id: str, creation_utc, originator: str = "SKYRANGE",
            comments: tuple[str, ...] = ()) -> str:
    """The OEM of one orbit: ``states`` (n, 6) [km, km/s] at ``epochs`` (UTC, increasing),
    and, when given, the 6x6 ``covariance`` (or its 36 values row-major) at
    ``covariance_epoch`` (default: the first epoch).

    Positions to 1e-6 km, velocities to 1e-9 km/s, covariances to 11 significant digits.
    """
    states = _check_states(epochs, states)
    times = [ccsds_time(t) for t in epochs]
    if sorted(times) != times or len(set(times)) != len(times):
        raise ValueError(f"object {object_id}: OEM epochs must increase strictly")
    lines = [kvn("CCSDS_OEM_VERS", "2.0"), *comment_lines(comments),
             kvn("CREATION_DATE", ccsds_time(creation_utc)), kvn("ORIGINATOR", originator),
             "META_START", kvn("OBJECT_NAME", object_name), kvn("OBJECT_ID", object_id),
             kvn("CENTER_NAME", "EARTH"), kvn("REF_FRAME", "EME2000"),
             kvn("TIME_SYSTEM", "UTC"), kvn("START_TIME", times[0]),
             kvn("STOP_TIME", times[-1]), "META_STOP"]
    for t, s in zip(times, states, strict=True):
        lines.append(f"{t} " + " ".join(f"{v:.6f}" for v in s[:3]) + " "
                     + " ".join(f"{v:.9f}" for v in s[3:]))
    if covariance is not None:
        cov = _check_covariance(covariance)
        lines += ["COVARIANCE_START",
                  kvn("EPOCH", ccsds_time(epochs[0] if covariance_epoch is None
                                          else covariance_epoch)),
                  kvn("COV_REF_FRAME", "EME2000")]
        lines += [" ".join(f"{cov[i, j]:.10e}" for j in range(i + 1)) for i in range(6)]
        lines.append("COVARIANCE_STOP")
    return "\n".join(lines) + "\n"
