"""Do two streaks of a couple overlay at the triangulated range? (a check of :mod:`.match`)."""

from __future__ import annotations

import numpy as np

from .blobs import Blobs
from .config import TriangulateConfig

__all__ = ["streaks_overlay"]


def streaks_overlay(A: Blobs, B: Blobs, i, j, elong_a, elong_b, cam_a, o_a, cam_b, o_b,
                    range_km, tol_px, p: TriangulateConfig, contain=None):
    """Do the left streaks i, carried into the right image at the triangulated range, and the
    right streaks j lie on one line (the shorter's ends within ``tol_px`` plus 3 sigma of the
    longer's axis, whose direction is uncertain too) with overlapping extents? Where
    ``contain`` (a partial couple) the shorter must lie within the longer's extent, unless
    the longer is cut by the image edge."""
    ok = np.ones(len(i), bool)
    both = elong_a[i] & elong_b[j] & np.isfinite(range_km)
    if not both.any():
        return ok
    k = np.flatnonzero(both)
    ii, jj, r = i[k], j[k], range_km[k][:, None]
    ends = []
    for xe, ye in ((A.x0[ii], A.y0[ii]), (A.x1[ii], A.y1[ii])):
        pts = o_a + r * cam_a.unproject(xe, ye)
        x, y, _ = cam_b.project(pts - o_b)
        ends.append((x, y))
    (ax0, ay0), (ax1, ay1) = ends
    bx0, by0, bx1, by1 = B.x0[jj], B.y0[jj], B.x1[jj], B.y1[jj]
    la = np.hypot(ax1 - ax0, ay1 - ay0)
    lb = np.hypot(bx1 - bx0, by1 - by0)
    a_ref = la >= lb  # the longer one is the reference line
    rx0, ry0 = np.where(a_ref, ax0, bx0), np.where(a_ref, ay0, by0)
    rx1, ry1 = np.where(a_ref, ax1, bx1), np.where(a_ref, ay1, by1)
    qx0, qy0 = np.where(a_ref, bx0, ax0), np.where(a_ref, by0, ay0)
    qx1, qy1 = np.where(a_ref, bx1, ax1), np.where(a_ref, by1, ay1)
    lref = np.maximum(np.where(a_ref, la, lb), 1e-9)
    ux, uy = (rx1 - rx0) / lref, (ry1 - ry0) / lref
    cx, cy = 0.5 * (rx0 + rx1), 0.5 * (ry0 + ry1)
    half = 0.5 * lref
    perp_a, perp_b = A.perp(p)[ii], B.perp(p)[jj]
    ang_a, ang_b = A.angle()[ii], B.angle()[jj]
    ref_perp, ref_ang = np.where(a_ref, perp_a, perp_b), np.where(a_ref, ang_a, ang_b)
    tst_perp, tst_ang = np.where(a_ref, perp_b, perp_a), np.where(a_ref, ang_b, ang_a)
    tst_half = 0.5 * np.where(a_ref, lb, la)
    perps, alongs = [], []
    for qx, qy in ((qx0, qy0), (qx1, qy1)):
        along = (qx - cx) * ux + (qy - cy) * uy
        perp = np.abs((qx - cx) * -uy + (qy - cy) * ux)
        sig = np.sqrt(ref_perp**2 + (along * ref_ang) ** 2 + tst_perp**2
                      + (tst_half * tst_ang) ** 2)
        perps.append(perp <= tol_px + 3 * sig)
        alongs.append(along)
    lo, hi = np.minimum(*alongs), np.maximum(*alongs)
    overlap = np.minimum(hi, half) - np.maximum(lo, -half)
    good = perps[0] & perps[1] & (overlap >= -tol_px)
    if contain is not None:
        ref_edge = np.where(a_ref, A.edge[ii], B.edge[jj])
        margin = 2 * tol_px + 3 * p.sigma_centroid_px + 2.0
        inside = (lo >= -half - margin) & (hi <= half + margin)
        good &= ~contain[k] | ref_edge | inside
    finite = np.isfinite(ax0) & np.isfinite(ax1) & np.isfinite(ay0) & np.isfinite(ay1)
    ok[k] = np.where(finite, good, True)
    return ok
