"""Link one region's detections, pair after pair, into tracks by their motion.

A track predicts where its object is at the next pair: a straight line, fitted by least
squares in the gnomonic plane about its latest direction (the left station's RA/Dec at each
detection's ``t_obs``) and in range, over its last :attr:`~.TracksConfig.history`
detections. Over a few frames an orbit's path on the sky is straight to well under an arcsec
per frame (the gate's floor covers the rest). The prediction's sigma is the fitted line's
(``s sqrt(1/k + (t - t_bar)^2 / S_tt)``, s the detections' own sigma) in quadrature with the
new detection's. A track of one detection has no motion yet: the next detection lies within
:attr:`~.TracksConfig.max_rate_arcsec_s` and :attr:`~.TracksConfig.max_range_rate_km_s`
times the time step.

At each pair the active tracks and the pair's detections are assigned one to one (Hungarian
assignment, :func:`scipy.optimize.linear_sum_assignment`) on the squared normalised distance
in direction and range, within the gate (:attr:`~.TracksConfig.gate_sigmas`); two
detections identified as different catalog objects cost :attr:`~.TracksConfig.ident_penalty`
more, but an identification is never needed. So two objects that cross keep their tracks:
each prediction is nearest its own object before, at and after the crossing, unless they
move alike in direction and range, when there is nothing to tell them apart. A detection left
over beside one just assigned in the same pair, within its along-streak sigma, is another
part of the same streak (a streak cut in two by a star): it joins that track. Any other starts
a track. A track that misses more than :attr:`~.TracksConfig.max_missed_pairs` pairs in a
row, or meets a pause of the region's pairs over :attr:`~.TracksConfig.max_gap_s`, ends.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from geometry.sky import radec_to_unit

from .config import TracksConfig

__all__ = ["link_region"]

_ARCSEC = np.pi / (180.0 * 3600.0)
_BIG = 1e12
_RANGE_FLOOR_KM = 1.0


@dataclass
class _Track:
    members: list[int] = field(default_factory=list)
    last_pair: int = 0


@dataclass(frozen=True)
class _Obs:
    """A region's detections as arrays (directions unit vectors, angles rad)."""

    u: np.ndarray
    t_s: np.ndarray
    range_km: np.ndarray
    sigma_range_km: np.ndarray
    sigma_rad: np.ndarray  # the larger of across and along the streak
    sigma_along_rad: np.ndarray
    object_id: np.ndarray


def _obs(det, t_s: np.ndarray) -> _Obs:
    u = radec_to_unit(np.radians(det.ra_left_deg.to_numpy(float)),
                      np.radians(det.dec_left_deg.to_numpy(float)))
    along = det.sigma_along_arcsec.to_numpy(float) * _ARCSEC
    across = det.sigma_left_arcsec.to_numpy(float) * _ARCSEC
    sr = np.maximum(np.nan_to_num(det.sigma_range_km.to_numpy(float), nan=_RANGE_FLOOR_KM),
                    _RANGE_FLOOR_KM)
    ids = det.object_id.to_numpy(object)
    return _Obs(u.reshape(-1, 3), np.asarray(t_s, float), det.range_left_km.to_numpy(float),
                sr, np.maximum(along, across), along, ids)


def _plane(u0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Gnomonic coordinates (rad) of directions ``u`` (n, 3) about ``u0``."""
    e1 = np.cross([0.0, 0.0, 1.0], u0)
    if np.linalg.norm(e1) < 1e-9:
        e1 = np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u0, e1)
    w = u @ u0
    return np.column_stack([(u @ e1) / w, (u @ e2) / w])


def _line(t: np.ndarray, v: np.ndarray, t_new: float):
    """Least-squares line through (t, v) (v: (k, m)) at ``t_new``, and the factor
    sqrt(1/k + (t_new - t_bar)^2 / S_tt) of its sigma."""
    tb = t.mean()
    stt = np.sum((t - tb) ** 2)
    slope = ((t - tb) @ (v - v.mean(axis=0))) / stt
    pred = v.mean(axis=0) + slope * (t_new - tb)
    return pred, np.sqrt(1.0 / len(t) + (t_new - tb) ** 2 / stt)


def _costs(tr: _Track, rows: np.ndarray, o: _Obs, p: TracksConfig) -> np.ndarray:
    """Normalised squared distance of each detection ``rows`` to the track's prediction (inf
    outside the gate)."""
    m = np.asarray(tr.members[-p.history:])
    last = m[-1]
    t_new = o.t_s[rows[0]]
    dt = t_new - o.t_s[last]
    xy = _plane(o.u[last], o.u[rows])
    dr = o.range_km[rows]
    if len(m) < 2 or np.ptp(o.t_s[m]) <= 0:
        ang = np.hypot(*xy.T)
        s_a = np.hypot(o.sigma_rad[last], o.sigma_rad[rows])
        gate_a = p.max_rate_arcsec_s * _ARCSEC * abs(dt) + p.gate_sigmas * s_a
        s_r = np.hypot(o.sigma_range_km[last], o.sigma_range_km[rows])
        gate_r = p.max_range_rate_km_s * abs(dt) + p.gate_sigmas * s_r
        d_r = np.abs(dr - o.range_km[last])
        z2 = p.gate_sigmas**2 * ((ang / gate_a) ** 2 + (d_r / gate_r) ** 2) / 2.0
        inside = (ang <= gate_a) & (d_r <= gate_r)
    else:
        track_xy = _plane(o.u[last], o.u[m])
        pred, k = _line(o.t_s[m], np.column_stack([track_xy, o.range_km[m]]), t_new)
        s_track = np.max(o.sigma_rad[m]) * k
        s_a = np.sqrt(s_track**2 + o.sigma_rad[rows] ** 2
                      + (p.gate_floor_arcsec * _ARCSEC / p.gate_sigmas) ** 2)
        z_a = np.hypot(xy[:, 0] - pred[0], xy[:, 1] - pred[1]) / s_a
        s_r = np.hypot(np.max(o.sigma_range_km[m]) * k, o.sigma_range_km[rows])
        z_r = np.abs(dr - pred[2]) / s_r
        z2 = z_a**2 + z_r**2
        inside = (z_a <= p.gate_sigmas) & (z_r <= p.gate_sigmas)
    z2 = z2 + p.ident_penalty * _other_object(tr, rows, o)
    return np.where(inside, z2, np.inf)


def _track_object(tr: _Track, o: _Obs):
    ids = [i for i in o.object_id[tr.members] if isinstance(i, str)]
    return max(set(ids), key=ids.count) if ids else None


def _other_object(tr: _Track, rows: np.ndarray, o: _Obs) -> np.ndarray:
    """1 where the detection is identified as another object than the track's, else 0."""
    mine = _track_object(tr, o)
    ids = o.object_id[rows]
    return np.array([mine is not None and isinstance(i, str) and i != mine for i in ids],
                    float)


def _same_streak(r: int, q: int, o: _Obs, p: TracksConfig) -> bool:
    """Is detection ``r`` another part of the streak of detection ``q`` (same pair)?"""
    ang = np.arctan2(np.linalg.norm(np.cross(o.u[r], o.u[q])), o.u[r] @ o.u[q])
    s_a = np.hypot(o.sigma_along_rad[r], o.sigma_along_rad[q])
    d_r = abs(o.range_km[r] - o.range_km[q])
    s_r = np.hypot(o.sigma_range_km[r], o.sigma_range_km[q])
    return bool(ang <= p.gate_sigmas * s_a + p.gate_floor_arcsec * _ARCSEC
                and d_r <= p.gate_sigmas * s_r)


def link_region(det, t_s: np.ndarray, det_pair: np.ndarray, pair_t_s: np.ndarray,
                config: TracksConfig | None = None) -> np.ndarray:
    """Track label (0..K-1, in order of creation) of each of a region's detections.

    ``det`` has the ``detections`` columns ra_left_deg, dec_left_deg, sigma_left_arcsec,
    sigma_along_arcsec, range_left_km, sigma_range_km and object_id; ``t_s`` is each
    detection's ``t_obs`` (s), ``det_pair`` the index of its pair among the region's pairs
    (in time order) and ``pair_t_s`` those pairs' times (s).
    """
    p = config or TracksConfig()
    o = _obs(det, t_s)
    labels = np.full(len(det), -1, np.int64)
    tracks: list[_Track] = []
    active: list[_Track] = []
    det_pair = np.asarray(det_pair)
    for n in range(len(pair_t_s)):
        if n and pair_t_s[n] - pair_t_s[n - 1] > p.max_gap_s:
            active = []  # a new pass
        active = [tr for tr in active if n - tr.last_pair - 1 <= p.max_missed_pairs]
        rows = np.flatnonzero(det_pair == n)
        if not len(rows):
            continue
        cost = np.array([_costs(tr, rows, o, p) for tr in active]).reshape(-1, len(rows))
        taken = _assign(active, rows, cost)
        for r in rows:
            if r in taken:
                continue
            # (the assignment gave every track within reach of r a detection: r's own track,
            # if any, is one of them)
            host = next((tr for q, tr in taken.items() if _same_streak(r, q, o, p)), None)
            if host is None:
                host = _Track()
                tracks.append(host)
                active.append(host)
            host.members.append(int(r))
            host.last_pair = n
        for r, tr in taken.items():
            tr.members.append(int(r))
            tr.last_pair = n
    for k, tr in enumerate(tracks):
        labels[tr.members] = k
    return labels


def _assign(active: list[_Track], rows: np.ndarray, cost: np.ndarray) -> dict:
    """One-to-one assignment of a pair's detections to the active tracks on ``cost``
    (tracks x rows, inf outside the gates): row -> track."""
    if not active:
        return {}
    finite = np.where(np.isfinite(cost), cost, _BIG)
    a, b = linear_sum_assignment(finite)
    return {int(rows[j]): active[i] for i, j in zip(a, b, strict=True) if finite[i, j] < _BIG}
