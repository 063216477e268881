"""Stereo correspondence of candidate blobs and their triangulation (paper Sec. 6).

For each left candidate the epipolar line of its centroid in the right image is limited to the
segment the range gate allows (:func:`geometry.epipolar_segment`); right candidates whose
centroid lies within ``max_epipolar_px`` (50 px) of that segment are tried. The paper's match
is the intersection of the epipolar line with the right blob's elongation axis: it is the point
of the right streak seen at the same instant as the left centroid, whatever pixels the
detection lost, so a displaced left centroid only moves the point along the track, not in
range. Where the streak runs nearly along the epipolar line that intersection is
ill-conditioned; the centroids (both at mid-exposure) are matched instead, whichever of the two
has the smaller disparity uncertainty. The same is done right to left, and a couple is kept
only if both directions agree (symmetric check); competing couples are assigned one to one
(Hungarian assignment on the epipolar residuals).

Beyond the paper, a couple must also pass: the epipolar line actually crosses the right blob
(within ``max_crossing_px``), the two blobs have compatible orientation and length (the same
motion seen from two stations a few tens of km apart), and the triangulated range lies in the
gate seen from both directions.

Tentative blobs. Differencing keeps, tentatively, the parts of streaks that point at a
saturated star's core as its spikes and bleed trails do (``candidates.tentative``). A star is
at infinite range: its place in the other image is where a left ray meets the right image at
infinity, and the range gate starts its epipolar segment well away from there (the paper's
stations, 36 km apart: the 50,000 km end lies 30-58 px from the star's place, the 15,000 km
end 100-194 px, the shorter figures at low elevation east or west), so a star's artifact in
one image and a blob at the star in the other triangulate beyond the gate unless that blob
reaches tens of px along the epipolar line, and two artifacts of one star (both tentative) are
never a couple. A tentative blob is accepted only as the whole counterpart of a confirmed blob
(every check above, symmetric, no part-of-a-streak relaxation); where it competes with a
confirmed blob, the confirmed couple is assigned first.

Uncertainty. The range error is the disparity error along the epipolar line times
d range / d disparity. For the axis match the disparity error is the perpendicular position
error of the two axes (blob fit ``sigma_axis_px`` and calibration ``sigma_cal``) over
sin(theta), theta the angle between axis and epipolar line; for the centroid match it is the
along-track centroid error (``sigma_centroid_px``; half the length for a blob cut by the image
edge; plus the motion during the two stations' mid-exposure difference) projected on the
epipolar line. These effective pixel sigmas go through :func:`geometry.range_sigma_km`.

Timing. A frame whose time tag errs by dt (its TIMEUNC: a camera clock, NMEA) shows the object
where it was dt later: its points shift along the track by the apparent rate times dt (the
rate relative to the stars, which the calibration holds fixed: the streak's length over the
exposure). Each station's TIMEUNC is independent, and joins that frame's along-track centroid
error in quadrature (:func:`timing_sigma_px`, the couple's longer streak giving the rate): the
centroid match, whose two points must be seen at the same instant, takes it on the epipolar
line (cos theta) and straight into the range. The axis match does not: the right axis is the
whole track, so a time-shifted left centroid meets it at the point seen at the shifted
instant, and a time-shifted right streak slides along its own axis; the range moves only by
the range rate times dt (~1 km at 0.5 s for MEO) and the position's epoch by dt. Where the
streak runs along the epipolar line (only the centroids can be matched) a coarse clock is
therefore what limits the range, and the choice of the better conditioned match says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from geometry import epipolar_segment, range_sigma_km, triangulate

from .config import TriangulateConfig

__all__ = ["Blobs", "MatchResult", "blob_uncertainty", "match_pair",
           "timing_sigma_px"]

_BIG = 1e9

#: Scale factors of :func:`blob_uncertainty`, measured on the real chain (rendered paper
#: nights, seeds 1 and 2: 635 candidate blobs of MEO and Molniya streaks against the
#: simulator's true tracks). With these factors, |error| / sigma has its 68th / 95th
#: percentiles at 0.89 / 1.9 across the axis and 0.88 / 1.85 in direction; blobs that touch
#: the image edge (or the border of the other frame's coverage) err 1.3-1.6x more.
PERP_FACTOR = 0.7
ANGLE_FACTOR = 0.6
EDGE_FACTOR = 1.6
PERP_FLOOR_PX = 0.02


def blob_uncertainty(n_px, width_px, length_px, edge=None):
    """Each blob's 1-sigma centroid position across its axis (px) and axis direction (rad).

    The blob's n pixels spread across its axis as a bar of width w (second moment
    l2 = w^2 / 12) and along it over the streak blurred by the same profile (l1 = ((L - w)^2 +
    w^2) / 12, L the detected length). Which edge pixels pass the threshold is a matter of
    noise, so the pixels' perpendicular mean errs by about w / sqrt(12 n) and the principal
    axis by sqrt(l1 l2 / n) / (l1 - l2) (the second-moment noise over the eigenvalue gap:
    w / (L sqrt(n)) for a long streak, growing without bound as the blob turns round). A
    short blob's centroid sits on that uncertain axis: up to sqrt(l1 / (l1 - l2)) more
    across it, at most 1.5x (a round blob's centroid is placed as a point, whatever its
    axis). A blob touching the edge (``edge``) has lost pixels on one side of its
    outline: both are :data:`EDGE_FACTOR` larger. The scale factors are measured against
    the simulator's true tracks.
    """
    n = np.maximum(np.asarray(n_px, float), 1.0)
    w = np.maximum(np.asarray(width_px, float), 1.0)
    L = np.maximum(np.asarray(length_px, float), 1.0)
    l2 = w**2 / 12.0
    l1 = (np.maximum(L - w, 0.5) ** 2 + w**2) / 12.0
    gap = l1 - l2
    tilt = np.minimum(np.sqrt(l1 / gap), 1.5)  # a round blob's centroid errs as a point
    perp = np.hypot(PERP_FACTOR * w / np.sqrt(12.0 * n) * tilt, PERP_FLOOR_PX)
    ang = ANGLE_FACTOR * np.sqrt(l1 * l2 / n) / gap
    if edge is not None:
        k = np.where(np.asarray(edge, bool), EDGE_FACTOR, 1.0)
        perp, ang = perp * k, ang * k
    return perp, np.minimum(ang, np.pi / 2)


def timing_sigma_px(length_px, exptime_s: float, time_unc_s: float):
    """1-sigma shift (px) along the track of a streak's points from its frame's time
    uncertainty: the apparent rate (the streak's length over the exposure, the object's motion
    relative to the stars while the shutter was open, px/s) times ``time_unc_s`` (TIMEUNC, s).

    Parameters
    ----------
    length_px : array_like
        Streak length [px] (negative or NaN lengths count as 0).
    exptime_s : float
        Exposure time [s].
    time_unc_s : float
        The frame's 1-sigma time uncertainty [s]; 0 gives exactly 0.

    Examples
    --------
    >>> float(timing_sigma_px(60.0, 5.0, 0.5))  # 12 px/s for 0.5 s
    6.0
    """
    rate = np.maximum(np.nan_to_num(np.asarray(length_px, float)), 0.0) / max(exptime_s, 1e-9)
    return rate * float(time_unc_s)


@dataclass(frozen=True)
class Blobs:
    """Candidate blobs of one side: arrays of equal length."""

    blob_id: np.ndarray
    x: np.ndarray  # centroid used for the epipolar line
    y: np.ndarray
    ux: np.ndarray  # unit elongation axis
    uy: np.ndarray
    x0: np.ndarray  # axis endpoints
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    length: np.ndarray
    width: np.ndarray
    edge: np.ndarray  # touches the image edge
    brightness: np.ndarray | None = None  # mean DNU (NaN: unknown)
    # the blob's own 1-sigma uncertainties (None: the Config's constants): its centroid across
    # the axis (px) and its axis direction (rad); see :func:`blob_uncertainty`
    sig_perp: np.ndarray | None = None
    sig_angle: np.ndarray | None = None
    # kept by differencing only tentatively (a streak part pointing at a saturated star, like
    # its spikes): matched only to a confirmed blob (None: none is tentative)
    tentative: np.ndarray | None = None

    @classmethod
    def from_frame(cls, df, centroid: str = "geometric", uncertainty: bool = True) -> Blobs:
        """From rows of the ``candidates`` artifact (one side of one pair); with
        ``uncertainty`` each blob's own centroid and axis uncertainty from its pixel count and
        width (:func:`blob_uncertainty`)."""
        if centroid == "weighted":
            x = np.where(np.isfinite(df.xw_px), df.xw_px, df.x_px).astype(float)
            y = np.where(np.isfinite(df.yw_px), df.yw_px, df.y_px).astype(float)
        else:
            x, y = df.x_px.to_numpy(float), df.y_px.to_numpy(float)
        a = np.radians(df.angle_deg.to_numpy(float))
        a = np.where(np.isfinite(a), a, 0.0)
        length = np.nan_to_num(df.length_px.to_numpy(float))
        width = np.nan_to_num(df.width_px.to_numpy(float), nan=1.0)
        perp = ang = None
        if uncertainty:
            perp, ang = blob_uncertainty(df.n_px.to_numpy(float), width, length,
                                         df.touches_edge.to_numpy(bool))
        tentative = (df.tentative.to_numpy(bool) if "tentative" in df.columns
                     else np.zeros(len(df), bool))
        return cls(df.blob_id.to_numpy(np.int64), x, y, np.cos(a), np.sin(a),
                   df.x0_px.to_numpy(float), df.y0_px.to_numpy(float),
                   df.x1_px.to_numpy(float), df.y1_px.to_numpy(float), length, width,
                   df.touches_edge.to_numpy(bool), df.mean_dnu.to_numpy(float), perp, ang,
                   tentative)

    def perp(self, p: TriangulateConfig) -> np.ndarray:
        """1-sigma position across the axis (px) of each blob's centroid."""
        if self.sig_perp is not None:
            return self.sig_perp
        return np.full(len(self), p.sigma_axis_px)

    def angle(self) -> np.ndarray:
        """1-sigma direction of each blob's axis (rad; 0 with the constant model)."""
        return self.sig_angle if self.sig_angle is not None else np.zeros(len(self))

    def is_tentative(self) -> np.ndarray:
        if self.tentative is None:
            return np.zeros(len(self), bool)
        return np.asarray(self.tentative, bool)

    def __len__(self) -> int:
        return len(self.x)


@dataclass
class MatchResult:
    """Every couple within the epipolar distance, and which became detections."""

    i: np.ndarray  # left index
    j: np.ndarray  # right index
    x_left: np.ndarray
    y_left: np.ndarray
    x_right: np.ndarray
    y_right: np.ndarray
    epipolar_dist_px: np.ndarray
    crossing_dist_px: np.ndarray
    axis_angle_deg: np.ndarray
    method: np.ndarray  # "axis" | "centroid"
    range_left_km: np.ndarray
    range_right_km: np.ndarray
    range_rl_km: np.ndarray  # the right-to-left match's range, NaN if none
    position_km: np.ndarray  # (n, 3)
    sigma_range_km: np.ndarray  # NaN except for detections
    outcome: np.ndarray  # "detection" or the reason of the rejection
    # the couple's along-track shift from the two frames' time uncertainties (px, 1-sigma):
    # the apparent rate times hypot(TIMEUNC left, TIMEUNC right); in sigma_range_km only
    # through a centroid match (see the module's Timing)
    sigma_time_px: np.ndarray | None = None

    @property
    def detections(self) -> np.ndarray:
        return np.flatnonzero(self.outcome == "detection")


class _Directional:
    """One direction of the search (A = the side whose centroids give epipolar lines)."""

    def __init__(self, A: Blobs, B: Blobs, cam_a, o_a, cam_b, o_b, p: TriangulateConfig,
                 sig_cal_a: float, sig_cal_b: float, dt_s: float, time_unc_a: float,
                 time_unc_b: float, exptime_s: float):
        nA, nB = len(A), len(B)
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
        elong_a = (A.length >= p.min_axis_length_px) & (A.length >= 1.5 * A.width)
        elong_b = (B.length >= p.min_axis_length_px) & (B.length >= 1.5 * B.width)
        both = elong_a[:, None] & elong_b[None, :]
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
        self.rate_px_s = timing_sigma_px(longest, exptime_s, 1.0)  # px/s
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
        self.e = e
        self.elong_a, self.elong_b = elong_a, elong_b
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


def _transfer_scale(A: Blobs, cam_a, cam_b):
    """A's axis directions carried into B's image (unit vectors) and the px scale there."""
    tx0, ty0, _ = cam_b.project(cam_a.unproject(A.x - A.ux, A.y - A.uy))
    tx1, ty1, _ = cam_b.project(cam_a.unproject(A.x + A.ux, A.y + A.uy))
    tdx, tdy = tx1 - tx0, ty1 - ty0
    scale = np.hypot(tdx, tdy) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return (tdx / (2.0 * scale), tdy / (2.0 * scale)), scale


def _sigma_cal(value: float | None) -> float:
    return float(value) if value is not None and np.isfinite(value) else 0.0


def _time_unc(value: float | None) -> float:
    """A frame's TIMEUNC [s]; None or NaN (not known) counts as 0."""
    if value is None or not np.isfinite(value):
        return 0.0
    if value < 0:
        raise ValueError(f"a time uncertainty must be >= 0 s, got {value}")
    return float(value)


def match_pair(left: Blobs, right: Blobs, cam_l, o_l_km, cam_r, o_r_km,
               params: TriangulateConfig | None = None, *, exptime_s: float = 5.0,
               sigma_cal_left_px: float = 0.0, sigma_cal_right_px: float = 0.0, dt_s: float = 0.0,
               time_unc_left_s: float = 0.0, time_unc_right_s: float = 0.0) -> MatchResult:
    """Match the candidates of one pair, triangulate, validate, assign one to one.

    ``params`` is the ``triangulate`` stage's Config; ``exptime_s`` the exposure time (a
    streak's length over it is the object's rate, which a time uncertainty turns into a
    position sigma along the track); ``sigma_cal_*_px`` the calibrations' pointing
    uncertainties; ``dt_s`` the right minus left mid-exposure time; ``time_unc_*_s`` each
    frame's 1-sigma time uncertainty (TIMEUNC, s; 0 leaves every sigma as without it).
    Returns every couple whose right centroid lies within ``max_epipolar_px`` of the left
    centroid's gated epipolar segment, with its outcome.
    """
    p = params or TriangulateConfig()
    sl, sr = _sigma_cal(sigma_cal_left_px), _sigma_cal(sigma_cal_right_px)
    tl, tr = _time_unc(time_unc_left_s), _time_unc(time_unc_right_s)
    nL, nR = len(left), len(right)
    empty = np.empty(0)
    z = np.empty(0, dtype=np.int64)
    nothing = MatchResult(z, z, empty, empty, empty, empty, empty, empty, empty,
                          np.empty(0, dtype=object), empty, empty, empty, np.empty((0, 3)),
                          empty, np.empty(0, dtype=object), empty)
    if nL == 0 or nR == 0:
        return nothing
    o_l = np.asarray(o_l_km, float)
    o_r = np.asarray(o_r_km, float)
    lr = _Directional(left, right, cam_l, o_l, cam_r, o_r, p, sl, sr, dt_s, tl, tr, exptime_s)
    i, j = np.nonzero(lr.near)
    n = len(i)
    if n == 0:
        return nothing
    rl = _Directional(right, left, cam_r, o_r, cam_l, o_l, p, sr, sl, -dt_s, tr, tl,
                     exptime_s)
    # left-to-right points, triangulated
    xl, yl = lr.xa[i, j], lr.ya[i, j]
    xr, yr = lr.xb[i, j], lr.yb[i, j]
    # right-to-left points for the same couples (rl is indexed [right, left])
    xr2, yr2 = rl.xa[j, i], rl.ya[j, i]
    xl2, yl2 = rl.xb[j, i], rl.yb[j, i]
    e = lr.e[i]
    # one call: the left-to-right points, the right-to-left points, and the left-to-right
    # points with the right one moved 1 px along the epipolar line (km per px of disparity)
    every = triangulate(cam_l, o_l, np.concatenate([xl, xl2, xl]),
                        np.concatenate([yl, yl2, yl]), cam_r, o_r,
                        np.concatenate([xr, xr2, xr + e[:, 0]]),
                        np.concatenate([yr, yr2, yr + e[:, 1]]), refine=p.refine)
    tri = type(every)(*(v[:n] for v in every))
    tri2 = type(every)(*(v[n:2 * n] for v in every))
    km_per_px = np.abs(every.range_left_km[2 * n:] - tri.range_left_km)
    rng1, rng2 = tri.range_left_km, tri2.range_left_km
    in_gate = (rng1 >= p.range_min_km) & (rng1 <= p.range_max_km)
    in_gate2 = (rng2 >= p.range_min_km) & (rng2 <= p.range_max_km)
    # symmetric check: both directions see the same two streaks, so their errors are largely
    # common; the better conditioned direction's disparity sigma sets the tolerance (a
    # direction that had to fall back to a poorly conditioned match does not widen it)
    sig_disp1 = np.hypot(lr.sig_a[i, j], lr.sig_b[i, j])
    sig_disp2 = np.hypot(rl.sig_a[j, i], rl.sig_b[j, i])
    tol = (p.symmetric_k * np.minimum(sig_disp1, sig_disp2) * km_per_px
           + p.symmetric_floor_km)
    # a couple is partial when one blob is only a part of the other's streak: cut by the image
    # edge, or a fragment (a star's mask, a faint end, the other frame's streak in the
    # background took the rest). The two centroids are then different points of the track:
    # only the direction from the part's centroid to the whole streak's axis finds the
    # corresponding point, so the couple is matched in whichever direction holds, and the
    # symmetric check gives way to the containment of the part in the whole
    ratio = lr.ratio[i, j]
    clipped = left.edge[i] | right.edge[j]
    # (a part matched by its centroid, the streak along the epipolar line, would be matched
    # to the other centroid: a different point of the track; such couples stay symmetric)
    axis_any = lr.use_axis[i, j] | rl.use_axis[j, i]
    partial = (clipped | ((ratio < p.partial_ratio) & axis_any)) & ~lr.short[i, j]
    # a tentative blob (differencing kept it although it points at a saturated star like the
    # star's spikes) is taken only as the whole of a confirmed blob's streak: never as a part
    # of one (the loosest of the checks), never with another tentative one (a star's
    # artifacts in both images)
    tent_l, tent_r = left.is_tentative()[i], right.is_tentative()[j]
    tentative = tent_l | tent_r
    partial &= ~tentative
    tol_ov = p.max_overlay_px + 3 * np.hypot(sl, sr)
    overlay_ok = _overlay(left, right, i, j, lr.elong_a, lr.elong_b, cam_l, o_l, cam_r, o_r,
                          rng1, tol_ov, p, contain=partial)
    overlay_ok2 = _overlay(left, right, i, j, lr.elong_a, lr.elong_b, cam_l, o_l, cam_r, o_r,
                           rng2, tol_ov, p, contain=partial)
    bright = lr.bright_ok[i, j]
    angle = np.where(partial, lr.angle_tight_ok[i, j], lr.angle_ok[i, j])
    checks = [
        (tent_l & tent_r, "both tentative"),
        (~lr.crosses[i, j], "epipolar line misses the right blob"),
        (~(angle & bright & (lr.length_ok[i, j] | partial)), "orientation or length differ"),
        (~in_gate, "range out of gate"),
        (~overlay_ok, "streaks do not overlay at the triangulated range"),
        (~(rl.near[j, i] & rl.crosses[j, i]), "no right-to-left match"),
        (~in_gate2, "right-to-left range out of gate"),
        (~(np.abs(rng1 - rng2) <= tol), "right-to-left range disagrees"),
    ]
    outcome = np.full(n, "detection", dtype=object)
    for k, (bad, why) in enumerate(checks):
        if "right-to-left" in why:  # partial couples are judged one direction at a time
            checks[k] = (bad & ~partial, why)
    for bad, why in reversed(checks):  # the first failed check names the outcome
        outcome[bad] = why
    # partial couples: left to right as above, or right to left (the right blob's centroid,
    # the left streak's axis), each on its own checks; the better conditioned one is kept
    fwd = partial & (outcome == "detection")
    rev = (partial & rl.near[j, i] & rl.crosses[j, i] & angle & bright & in_gate2
           & overlay_ok2)
    # a point-like small part of a long streak has no direction of its own to confirm it
    # lies on the streak (a compact blob of about the streak's length may: a flare); the
    # stretch of sky where a stray blob would pass for it grows with the streak's length:
    # for a streak under three axis lengths it is small, and the part is taken if its
    # brightness agrees closely (its only other sign of being the same object)
    longest = np.maximum(lr.la[i, 0], right.length[j])
    close = np.ones(n, bool)
    if left.brightness is not None and right.brightness is not None:
        bl, br = left.brightness[i], right.brightness[j]
        with np.errstate(divide="ignore", invalid="ignore"):
            close = ~(np.maximum(bl, br) / np.minimum(bl, br) > p.part_brightness_ratio)
    sized = (ratio >= p.min_length_ratio) | (
        (longest < 3 * p.min_axis_length_px) & close)
    rev &= (rl.elong_a[j] | sized) & (rl.use_axis[j, i] | clipped)
    fwd &= (lr.elong_a[i] | ~lr.a_shorter[i, j] | sized) & (lr.use_axis[i, j] | clipped)
    use_rev = rev & (~fwd | (sig_disp2 < sig_disp1))
    outcome[partial & ~fwd & ~rev & (outcome == "detection")] = \
        "a part of a streak that lies on no other"
    outcome[use_rev] = "detection"
    # the chosen direction's points and range
    xl = np.where(use_rev, xl2, xl)
    yl = np.where(use_rev, yl2, yl)
    xr = np.where(use_rev, xr2, xr)
    yr = np.where(use_rev, yr2, yr)
    rng = np.where(use_rev, rng2, rng1)
    rng_right = np.where(use_rev, tri2.range_right_km, tri.range_right_km)
    pos = np.where(use_rev[:, None], tri2.position_km, tri.position_km)
    sig_left = np.where(use_rev, rl.sig_b[j, i], lr.sig_a[i, j])
    sig_right = np.where(use_rev, rl.sig_a[j, i], lr.sig_b[i, j])
    axis = np.where(use_rev, rl.use_axis[j, i], lr.use_axis[i, j])
    ok = np.flatnonzero(outcome == "detection")
    if len(ok) > 1:
        cost = np.full((nL, nR), _BIG)
        cost[i[ok], j[ok]] = (lr.cross[i[ok], j[ok]] + rl.cross[j[ok], i[ok]]
                              + 0.01 * (lr.seg_dist[i[ok], j[ok]] + rl.seg_dist[j[ok], i[ok]])
                              + np.where(partial[ok], 1.0, np.abs(rng1[ok] - rng2[ok])
                                         / np.maximum(tol[ok], 1e-9))
                              + np.where(tentative[ok], 2.0, 0.0))  # the confirmed first
        rows, cols = linear_sum_assignment(cost)
        chosen = {(r, c) for r, c in zip(rows, cols, strict=True) if cost[r, c] < _BIG}
        for k in ok:
            if (i[k], j[k]) not in chosen:
                outcome[k] = "outcompeted"
    sigma = np.full(n, np.nan)
    det = np.flatnonzero(outcome == "detection")
    if len(det):
        sigma[det] = range_sigma_km(
            cam_l, o_l, xl[det], yl[det], cam_r, o_r, xr[det], yr[det],
            sigma_left_px=sig_left[det], sigma_right_px=sig_right[det], refine=p.refine)
        vague = det[sigma[det] > p.max_sigma_range_frac * rng[det]]
        outcome[vague] = "too uncertain (sigma over the limit)"
        sigma[vague] = np.nan
    method = np.where(axis, "axis", "centroid").astype(object)
    method[use_rev] = method[use_rev] + " right-to-left"
    sigma_time = lr.rate_px_s[i, j] * np.hypot(tl, tr)
    return MatchResult(i, j, xl, yl, xr, yr, lr.seg_dist[i, j], lr.cross[i, j],
                       lr.theta_deg[i, j], method, rng, rng_right, rng2, pos, sigma, outcome,
                       sigma_time)


def _overlay(A: Blobs, B: Blobs, i, j, elong_a, elong_b, cam_a, o_a, cam_b, o_b, range_km,
             tol_px, p: TriangulateConfig, contain=None):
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
