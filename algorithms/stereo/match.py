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

from geometry import range_sigma_km, triangulate

from .blobs import Blobs, blob_uncertainty, timing_sigma_px
from .config import TriangulateConfig
from .directional import Directional
from .overlay import streaks_overlay

__all__ = ["Blobs", "MatchResult", "blob_uncertainty", "match_pair",
           "timing_sigma_px"]

_BIG = 1e9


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
    # the chosen direction: the right-to-left match (the right centroid, the left axis)
    reverse: np.ndarray | None = None
    # the chosen points' disparity sigmas along the epipolar line (px), as in the range sigma
    sigma_left_px: np.ndarray | None = None
    sigma_right_px: np.ndarray | None = None

    @property
    def detections(self) -> np.ndarray:
        return np.flatnonzero(self.outcome == "detection")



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
    nothing = _no_couples()
    if nL == 0 or nR == 0:
        return nothing
    o_l = np.asarray(o_l_km, float)
    o_r = np.asarray(o_r_km, float)
    lr = Directional(left, right, cam_l, o_l, cam_r, o_r, p, sl, sr, dt_s, tl, tr, exptime_s)
    i, j = np.nonzero(lr.near)
    n = len(i)
    if n == 0:
        return nothing
    rl = Directional(right, left, cam_r, o_r, cam_l, o_l, p, sr, sl, -dt_s, tr, tl,
                     exptime_s)
    fwd_pts, rev_pts, tri, tri2, km_per_px = _triangulate_both(lr, rl, i, j, cam_l, o_l,
                                                               cam_r, o_r, p)
    rng1, rng2 = tri.range_left_km, tri2.range_left_km
    in_gate = (rng1 >= p.range_min_km) & (rng1 <= p.range_max_km)
    in_gate2 = (rng2 >= p.range_min_km) & (rng2 <= p.range_max_km)
    sig_disp1, sig_disp2, tol = _symmetric_tolerance(lr, rl, i, j, km_per_px, p)
    ratio, clipped, partial, tent_l, tent_r, tentative = _partial_couples(left, right, lr, rl,
                                                                          i, j, p)
    tol_ov = p.max_overlay_px + 3 * np.hypot(sl, sr)
    overlay_ok = streaks_overlay(left, right, i, j, lr.elong_a, lr.elong_b, cam_l, o_l, cam_r,
                                 o_r, rng1, tol_ov, p, contain=partial)
    overlay_ok2 = streaks_overlay(left, right, i, j, lr.elong_a, lr.elong_b, cam_l, o_l,
                                  cam_r, o_r, rng2, tol_ov, p, contain=partial)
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
    outcome = _first_failed(checks, partial, n)
    # partial couples: left to right as above, or right to left (the right blob's centroid,
    # the left streak's axis), each on its own checks; the better conditioned one is kept
    fwd = partial & (outcome == "detection")
    rev = (partial & rl.near[j, i] & rl.crosses[j, i] & angle & bright & in_gate2
           & overlay_ok2)
    use_rev = _partial_direction(left, right, lr, rl, i, j, p, outcome, partial, ratio,
                                 clipped, fwd, rev, sig_disp1, sig_disp2)
    # the chosen direction's points and range
    xl, yl, xr, yr = (np.where(use_rev, b, a) for a, b in zip(fwd_pts, rev_pts, strict=True))
    rng = np.where(use_rev, rng2, rng1)
    rng_right = np.where(use_rev, tri2.range_right_km, tri.range_right_km)
    pos = np.where(use_rev[:, None], tri2.position_km, tri.position_km)
    sig_left = np.where(use_rev, rl.sig_b[j, i], lr.sig_a[i, j])
    sig_right = np.where(use_rev, rl.sig_a[j, i], lr.sig_b[i, j])
    axis = np.where(use_rev, rl.use_axis[j, i], lr.use_axis[i, j])
    _assign_one_to_one(outcome, i, j, nL, nR, lr, rl, partial, tentative, rng1, rng2, tol)
    sigma = _range_sigmas(outcome, cam_l, o_l, xl, yl, cam_r, o_r, xr, yr, sig_left,
                          sig_right, rng, p)
    method = np.where(axis, "axis", "centroid").astype(object)
    method[use_rev] = method[use_rev] + " right-to-left"
    sigma_time = lr.rate_px_s[i, j] * np.hypot(tl, tr)
    return MatchResult(i, j, xl, yl, xr, yr, lr.seg_dist[i, j], lr.cross[i, j],
                       lr.theta_deg[i, j], method, rng, rng_right, rng2, pos, sigma, outcome,
                       sigma_time, use_rev, sig_left, sig_right)


def _no_couples() -> MatchResult:
    """The result of a pair without a couple to try."""
    empty = np.empty(0)
    z = np.empty(0, dtype=np.int64)
    return MatchResult(z, z, empty, empty, empty, empty, empty, empty, empty,
                       np.empty(0, dtype=object), empty, empty, empty, np.empty((0, 3)),
                       empty, np.empty(0, dtype=object), empty, np.empty(0, bool), empty, empty)


def _triangulate_both(lr: Directional, rl: Directional, i, j, cam_l, o_l, cam_r, o_r,
                      p: TriangulateConfig):
    """Both directions' points of the couples (i, j), triangulated, and the km of range per px
    of disparity along the epipolar line."""
    n = len(i)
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
    return (xl, yl, xr, yr), (xl2, yl2, xr2, yr2), tri, tri2, km_per_px


def _symmetric_tolerance(lr: Directional, rl: Directional, i, j, km_per_px,
                         p: TriangulateConfig):
    """Both directions' disparity sigmas (px) and the symmetric check's tolerance (km)."""
    # symmetric check: both directions see the same two streaks, so their errors are largely
    # common; the better conditioned direction's disparity sigma sets the tolerance (a
    # direction that had to fall back to a poorly conditioned match does not widen it)
    sig_disp1 = np.hypot(lr.sig_a[i, j], lr.sig_b[i, j])
    sig_disp2 = np.hypot(rl.sig_a[j, i], rl.sig_b[j, i])
    tol = (p.symmetric_k * np.minimum(sig_disp1, sig_disp2) * km_per_px
           + p.symmetric_floor_km)
    return sig_disp1, sig_disp2, tol


def _partial_couples(left: Blobs, right: Blobs, lr: Directional, rl: Directional, i, j,
                     p: TriangulateConfig):
    """Which couples are partial (one blob only a part of the other's streak) and which have
    a tentative blob."""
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
    return ratio, clipped, partial, tent_l, tent_r, tentative


def _first_failed(checks, partial, n: int) -> np.ndarray:
    """Each couple's outcome: "detection", or the first check it fails (partial couples skip
    the right-to-left checks)."""
    outcome = np.full(n, "detection", dtype=object)
    for k, (bad, why) in enumerate(checks):
        if "right-to-left" in why:  # partial couples are judged one direction at a time
            checks[k] = (bad & ~partial, why)
    for bad, why in reversed(checks):  # the first failed check names the outcome
        outcome[bad] = why
    return outcome


def _partial_direction(left: Blobs, right: Blobs, lr: Directional, rl: Directional, i, j,
                       p: TriangulateConfig, outcome, partial, ratio, clipped, fwd, rev,
                       sig_disp1, sig_disp2):
    """Judge the partial couples in the direction that holds (``outcome`` updated in place);
    returns where the right-to-left match is kept."""
    n = len(i)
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
    return use_rev


def _assign_one_to_one(outcome, i, j, nL: int, nR: int, lr: Directional, rl: Directional,
                       partial, tentative, rng1, rng2, tol) -> None:
    """Hungarian assignment of the competing detections on their epipolar residuals, the
    confirmed couples first; the losers' ``outcome`` becomes "outcompeted" (in place)."""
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


def _range_sigmas(outcome, cam_l, o_l, xl, yl, cam_r, o_r, xr, yr, sig_left, sig_right, rng,
                  p: TriangulateConfig) -> np.ndarray:
    """The detections' 1-sigma range (km, NaN elsewhere); a detection over the limit becomes
    "too uncertain" (``outcome`` updated in place)."""
    n = len(outcome)
    sigma = np.full(n, np.nan)
    det = np.flatnonzero(outcome == "detection")
    if len(det):
        sigma[det] = range_sigma_km(
            cam_l, o_l, xl[det], yl[det], cam_r, o_r, xr[det], yr[det],
            sigma_left_px=sig_left[det], sigma_right_px=sig_right[det], refine=p.refine)
        vague = det[sigma[det] > p.max_sigma_range_frac * rng[det]]
        outcome[vague] = "too uncertain (sigma over the limit)"
        sigma[vague] = np.nan
    return sigma
