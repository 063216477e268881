"""One direction of the stereo search: every couple's points, sigmas and checks (paper Sec. 6).

:class:`Directional` takes one side's centroids (A) to epipolar segments in the other image
(B) and computes, for every couple (A, B) at once, the point matched on B (the axis
intersection or the centroid, whichever is better conditioned), the disparity sigmas of both
points and the per-couple checks; :func:`.match.match_pair` runs it both ways.
"""

from __future__ import annotations

import numpy as np

from geometry import epipolar_segment

from .blobs import Blobs, timing_sigma_px
from .config import TriangulateConfig

__all__ = ["Directional"]


class Directional:
    """One direction of the search (A = the side whose centroids give epipolar lines)."""

    def __init__(self, A: Blobs, B: Blobs, cam_a, o_a, cam_b, o_b, p: TriangulateConfig,
                 sig_cal_a: float, sig_cal_b: float, dt_s: float, time_unc_a: float,
                 time_unc_b: float, exptime_s: float):
        nA, nB = len(A), len(B)
        e, seg_dist, cross, sin_t, cos_t, s, xb_axis, yb_axis = _epipolar_geometry(
            A, B, cam_a, o_a, cam_b, o_b, p)
        elong_a = (A.length >= p.min_axis_length_px) & (A.length >= 1.5 * A.width)
        elong_b = (B.length >= p.min_axis_length_px) & (B.length >= 1.5 * B.width)
        both = elong_a[:, None] & elong_b[None, :]
        perp_a_blob, perp_b_blob, (tdx, tdy), scale, axis_b, ax_a, ax_b, sigma_axis_disp = \
            _axis_sigmas(A, B, cam_a, cam_b, p, s, sin_t, elong_b, sig_cal_a, sig_cal_b)
        la, lb, self.rate_px_s, cen_a, cen_b, sigma_cen_disp = _centroid_sigmas(
            A, B, p, scale, elong_a, elong_b, perp_a_blob, perp_b_blob, sin_t, cos_t,
            sig_cal_a, sig_cal_b, dt_s, time_unc_a, time_unc_b, exptime_s)
        use_axis = axis_b & (sigma_axis_disp < sigma_cen_disp) & np.isfinite(xb_axis)
        self.within = np.abs(s) <= B.length[None, :] / 2.0 + p.max_crossing_px + 3 * ax_b
        use_axis &= self.within
        self.xa = np.broadcast_to(A.x[:, None], (nA, nB))
        self.ya = np.broadcast_to(A.y[:, None], (nA, nB))
        self.xb = np.where(use_axis, xb_axis, B.x[None, :])
        self.yb = np.where(use_axis, yb_axis, B.y[None, :])
        self.sig_a = np.where(use_axis, ax_a, cen_a)
        self.sig_b = np.where(use_axis, ax_b, cen_b)
        self.use_axis = use_axis
        self.seg_dist = seg_dist
        self.cross = cross
        self.theta_deg = np.degrees(np.arcsin(np.clip(sin_t, 0, 1)))
        self._shape_checks(A, B, p, tdx, tdy, la, lb, both)
        self.e = e
        self.elong_a, self.elong_b = elong_a, elong_b
        self._line_checks(A, B, p, seg_dist, cross, elong_a, elong_b, sig_cal_a, sig_cal_b)

    def _shape_checks(self, A: Blobs, B: Blobs, p: TriangulateConfig, tdx, tdy, la, lb, both):
        """Orientation and length consistency of every couple."""
        # shape consistency: orientation (mod 180 deg) and length, A's axis carried into B's
        # image through the directions (the cameras' rolls, scales and mirroring differ); a
        # short blob's axis is uncertain, and the tolerance says so
        cos_ab = np.abs(tdx[:, None] * B.ux[None, :] + tdy[:, None] * B.uy[None, :])
        ang = np.degrees(np.arccos(np.clip(np.nan_to_num(cos_ab, nan=1.0), 0.0, 1.0)))
        ang_tol = np.maximum(p.max_angle_diff_deg, 3 * np.degrees(
            np.hypot(A.angle()[:, None], B.angle()[None, :])))
        self.la = la
        self.ratio = np.minimum(la, lb) / np.maximum(np.maximum(la, lb), 1e-9)
        self.short = np.maximum(la, lb) < 2 * p.min_axis_length_px
        self.a_shorter = la <= lb
        self.angle_ok = (~both) | (ang <= ang_tol)
        # a part of a streak has no length to compare: its direction must agree within what
        # the two axes' uncertainties allow
        self.angle_tight_ok = (~both) | (ang <= np.maximum(
            p.min_angle_tol_deg, 3 * np.degrees(np.hypot(A.angle()[:, None],
                                                         B.angle()[None, :]))))
        self.length_ok = (self.ratio >= p.min_length_ratio) | self.short

    def _line_checks(self, A: Blobs, B: Blobs, p: TriangulateConfig, seg_dist, cross, elong_a,
                     elong_b, sig_cal_a: float, sig_cal_b: float):
        """Nearness to the segment, crossing of the line, and brightness of every couple."""
        nA, nB = len(A), len(B)
        self.near = seg_dist <= p.max_epipolar_px
        cal = 3 * np.hypot(sig_cal_a, sig_cal_b)
        # a point-like blob has no extent to cross: its centroid must lie on the line, within
        # its own position error
        point = ~(elong_a[:, None] & elong_b[None, :])
        point_tol = p.max_point_offset_sigmas * np.sqrt(2) * p.sigma_point_px + cal
        self.crosses = np.where(point, cross <= np.minimum(point_tol, p.max_crossing_px + cal),
                                cross <= p.max_crossing_px + cal)
        # the same object in the same exposure: comparable surface brightness on both sides
        self.bright_ok = np.ones((nA, nB), bool)
        if A.brightness is not None and B.brightness is not None:
            ba, bb = A.brightness[:, None], B.brightness[None, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio_b = np.maximum(ba, bb) / np.minimum(ba, bb)
            self.bright_ok = ~(ratio_b > p.max_brightness_ratio)


def _epipolar_geometry(A: Blobs, B: Blobs, cam_a, o_a, cam_b, o_b, p: TriangulateConfig):
    """Each A's gated epipolar segment in B's image against each B: the segment's direction,
    B's centroid distance to it, the line's miss of B's axis segment, the angle between B's
    axis and the line, and the intersection of the two (s px along B's axis)."""
    seg = epipolar_segment(cam_a, o_a, A.x, A.y, cam_b, o_b, p.range_min_km,
                           p.range_max_km)
    start, end, line = seg.start, seg.end, seg.line  # (nA, 2), (nA, 2), (nA, 3)
    d = end - start
    seg_len = np.hypot(d[:, 0], d[:, 1])
    e = d / np.where(seg_len > 0, seg_len, 1.0)[:, None]
    # centroid of B to the segment of A
    rel_x = B.x[None, :] - start[:, 0:1]
    rel_y = B.y[None, :] - start[:, 1:2]
    t = np.clip(rel_x * e[:, 0:1] + rel_y * e[:, 1:2], 0.0, seg_len[:, None])
    seg_dist = np.hypot(rel_x - t * e[:, 0:1], rel_y - t * e[:, 1:2])
    seg_dist = np.where(np.isfinite(seg_dist), seg_dist, np.inf)
    a_, b_, c_ = line[:, 0:1], line[:, 1:2], line[:, 2:3]
    # does the epipolar line cross blob B (its axis segment)?
    d0 = a_ * B.x0[None, :] + b_ * B.y0[None, :] + c_
    d1 = a_ * B.x1[None, :] + b_ * B.y1[None, :] + c_
    dc = a_ * B.x[None, :] + b_ * B.y[None, :] + c_
    ends_ok = np.isfinite(d0) & np.isfinite(d1)
    cross = np.where(d0 * d1 <= 0, 0.0, np.minimum(np.abs(d0), np.abs(d1)))
    cross = np.where(ends_ok, np.minimum(cross, np.abs(dc)), np.abs(dc))
    # axis of B and the epipolar line
    sin_t = np.abs(e[:, 0:1] * B.uy[None, :] - e[:, 1:2] * B.ux[None, :])
    cos_t = np.sqrt(np.clip(1.0 - sin_t**2, 0.0, 1.0))
    denom = a_ * B.ux[None, :] + b_ * B.uy[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -dc / denom  # along B's axis from its centroid
    xb_axis = B.x[None, :] + s * B.ux[None, :]
    yb_axis = B.y[None, :] + s * B.uy[None, :]
    return e, seg_dist, cross, sin_t, cos_t, s, xb_axis, yb_axis


def _axis_sigmas(A: Blobs, B: Blobs, cam_a, cam_b, p: TriangulateConfig, s, sin_t, elong_b,
                 sig_cal_a: float, sig_cal_b: float):
    """Disparity sigmas (px) of the axis match of every couple, with A's axis carried into B's
    image and the px scale there."""
    nA, nB = len(A), len(B)
    # uncertainties (px): each blob's centroid across its axis; B's axis at the
    # intersection, s px from its centroid, also by its direction's uncertainty
    perp_a_blob, perp_b_blob = A.perp(p), B.perp(p)
    s_fin = np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0)
    perp_b_at = np.hypot(perp_b_blob[None, :], s_fin * B.angle()[None, :])
    # a blob much wider than its counterpart on the other side (the same object, the
    # same exposure) has taken in other pixels (a star's residual, a hot pixel) that may
    # pull its axis sideways: by up to a quarter of the excess width
    (tdx, tdy), scale = _transfer_scale(A, cam_a, cam_b)  # A's axis in B's image
    wa, wb = (A.width * np.nan_to_num(scale, nan=1.0))[:, None], B.width[None, :]
    excess_a = np.maximum(wa - p.width_excess * wb, 0.0) / 4.0
    excess_b = np.maximum(wb - p.width_excess * wa, 0.0) / 4.0
    perp_a = np.sqrt(perp_a_blob[:, None] ** 2 + excess_a**2 + sig_cal_a**2)
    perp_b = np.sqrt(perp_b_at**2 + excess_b**2 + sig_cal_b**2)
    # B's axis is what the match needs; a compact A (a short streak blurred round, a
    # saturated flare) still has its centroid on the track, and it is placed across the
    # track (the direction that B's axis gives) as well as its pixels allow
    axis_b = np.broadcast_to(elong_b[None, :], (nA, nB))
    with np.errstate(divide="ignore"):
        ax_a = np.where(axis_b, perp_a / sin_t, np.inf)
        ax_b = np.where(axis_b, perp_b / sin_t, np.inf)
    sigma_axis_disp = np.hypot(ax_a, ax_b)
    return perp_a_blob, perp_b_blob, (tdx, tdy), scale, axis_b, ax_a, ax_b, sigma_axis_disp


def _centroid_sigmas(A: Blobs, B: Blobs, p: TriangulateConfig, scale, elong_a, elong_b,
                     perp_a_blob, perp_b_blob, sin_t, cos_t, sig_cal_a: float,
                     sig_cal_b: float, dt_s: float, time_unc_a: float, time_unc_b: float,
                     exptime_s: float):
    """Disparity sigmas (px) of the centroid match of every couple, and the apparent rate."""
    la = (A.length * np.nan_to_num(scale, nan=1.0))[:, None]
    lb = B.length[None, :]
    # a centroid moves along the track when pixels are lost: by half the length for a
    # blob cut by the image edge, by about half the length difference otherwise
    loss = 0.5 * np.abs(la - lb)
    # (the streak cut by the edge may have lost up to the other side's whole length)
    whole = np.maximum(la, lb) / 2.0
    half_a = np.where(A.edge[:, None], whole, loss)
    half_b = np.where(B.edge[None, :], whole, loss)
    along_a = np.where(elong_a[:, None], np.hypot(p.sigma_centroid_px, half_a),
                       p.sigma_point_px)
    along_b = np.where(elong_b[None, :], np.hypot(p.sigma_centroid_px, half_b),
                       p.sigma_point_px)
    # each frame's time uncertainty moves its points along the track (apparent rate x
    # TIMEUNC; the couple's longer streak gives the rate, the shorter may be cut): it joins
    # the along-track error, independently per station (hypot(x, 0) is x, to the bit)
    longest = np.maximum(la, lb)
    rate_px_s = timing_sigma_px(longest, exptime_s, 1.0)  # px/s
    along_a = np.hypot(along_a, timing_sigma_px(longest, exptime_s, time_unc_a))
    along_b = np.hypot(along_b, timing_sigma_px(longest, exptime_s, time_unc_b))
    pt_a = np.where(elong_a, perp_a_blob, p.sigma_point_px)
    pt_b = np.where(elong_b, perp_b_blob, p.sigma_point_px)
    speed = np.maximum(A.length, 0.0) / max(exptime_s, 1e-9)  # px/s
    motion = np.abs(dt_s) * speed[:, None] * cos_t
    cen_a = np.sqrt((along_a * cos_t) ** 2 + (pt_a[:, None] * sin_t) ** 2
                    + sig_cal_a**2 + 0.5 * motion**2)
    cen_b = np.sqrt((along_b * cos_t) ** 2 + (pt_b[None, :] * sin_t) ** 2
                    + sig_cal_b**2 + 0.5 * motion**2)
    sigma_cen_disp = np.hypot(cen_a, cen_b)
    return la, lb, rate_px_s, cen_a, cen_b, sigma_cen_disp


def _transfer_scale(A: Blobs, cam_a, cam_b):
    """A's axis directions carried into B's image (unit vectors) and the px scale there."""
    tx0, ty0, _ = cam_b.project(cam_a.unproject(A.x - A.ux, A.y - A.uy))
    tx1, ty1, _ = cam_b.project(cam_a.unproject(A.x + A.ux, A.y + A.uy))
    tdx, tdy = tx1 - tx0, ty1 - ty0
    scale = np.hypot(tdx, tdy) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return (tdx / (2.0 * scale), tdy / (2.0 * scale)), scale

