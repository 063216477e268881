"""Identification of stereo detections against predicted catalog positions.

Directions are a hundred times more precise than stereo ranges (1 px is 2.5 arcsec; the range
sigma is ~1 % at 20,000 km), so a detection is identified mainly by the angular distance
between its measured and predicted pixel positions, in each image, with only a loose range
gate. Assignment is one to one within a pair (Hungarian, on the angular distances).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from .config import TriangulateConfig

__all__ = ["identify", "RANGE_SIGMAS"]

ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0
#: the range gate's allowance for the detection's own range sigma, on top of
#: ``ident_range_frac`` of the predicted range
RANGE_SIGMAS = 5.0


def identify(x_left, y_left, x_right, y_right, range_km, sigma_km, pred, focal_left_px,
             focal_right_px, params: TriangulateConfig | None = None):
    """Identify detections of one pair against that pair's ``predictions`` rows, within
    ``params.ident_max_arcsec`` in each image and ``params.ident_range_frac`` of the range.

    Returns (object_id (object array, None where unidentified), left and right angular
    distances in arcsec, range error measured - predicted in km; NaN where unidentified).
    """
    p = params or TriangulateConfig()
    n = len(x_left)
    ids = np.full(n, None, dtype=object)
    dl = np.full(n, np.nan)
    dr = np.full(n, np.nan)
    de = np.full(n, np.nan)
    if n == 0 or pred is None or len(pred) == 0:
        return ids, dl, dr, de
    px_l = pred.x_left_px.to_numpy(float)
    py_l = pred.y_left_px.to_numpy(float)
    px_r = pred.x_right_px.to_numpy(float)
    py_r = pred.y_right_px.to_numpy(float)
    pr = pred.range_left_lt_km.to_numpy(float)
    a_l = np.hypot(np.asarray(x_left)[:, None] - px_l, np.asarray(y_left)[:, None] - py_l)
    a_r = np.hypot(np.asarray(x_right)[:, None] - px_r, np.asarray(y_right)[:, None] - py_r)
    a_l = a_l / focal_left_px * ARCSEC_PER_RAD
    a_r = a_r / focal_right_px * ARCSEC_PER_RAD
    err = np.asarray(range_km)[:, None] - pr[None, :]
    sig = np.nan_to_num(np.asarray(sigma_km, float), nan=0.0)[:, None]
    ok = (a_l <= p.ident_max_arcsec) & (a_r <= p.ident_max_arcsec)
    ok &= np.abs(err) <= p.ident_range_frac * pr[None, :] + RANGE_SIGMAS * sig
    if not ok.any():
        return ids, dl, dr, de
    cost = np.where(ok, np.hypot(a_l, a_r), 1e9)
    rows, cols = linear_sum_assignment(cost)
    names = pred.object_id.to_numpy(object)
    for r, c in zip(rows, cols, strict=True):
        if ok[r, c]:
            ids[r], dl[r], dr[r], de[r] = names[c], a_l[r, c], a_r[r, c], err[r, c]
    # a detection left over within the gates of an object already identified in the pair is
    # another piece of it (differencing cut the streak on both sides where a star crosses it)
    taken = {c for r, c in zip(rows, cols, strict=True) if ok[r, c]}
    for r in range(n):
        if ids[r] is None:
            cands = [c for c in sorted(taken) if ok[r, c]]
            if cands:
                c = min(cands, key=lambda c: cost[r, c])
                ids[r], dl[r], dr[r], de[r] = names[c], a_l[r, c], a_r[r, c], err[r, c]
    return ids, dl, dr, de
