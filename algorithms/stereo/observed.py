"""What a detection observed: its time, each station's direction and their uncertainties.

The matched points of a couple (:func:`.match.match_pair`) are the centroid of one blob and
the point of the other blob's axis seen at the same instant. For a whole streak that centroid
is where the object was at the frame's mid-exposure. For a streak cut (by the image edge, by
the border of the two frames' common coverage, or shortened by a star's exclusion zone) it is
the middle of the part seen: up to half the missing length from the mid-exposure point (63"
on the paper's night), and a single frame does not tell which way the object moved, so the
sign of that time offset is unknown. The detection keeps the time of its frame
(``t_obs``) and says how far along the streak its direction may be from the direction at
``t_obs``: ``sigma_along_arcsec`` holds the offset of the matched point from the midpoint of
the couple's whole streak (the longer one; its own matched point lies there when it is the
centroid side, and elsewhere by exactly the cut side's offset when it is the axis side; of
two streaks of about one length, the larger of the two offsets: either may be the cut one,
and a couple whose points lie off each other's middles by more than their noise is cut), in
quadrature with the noise of a centroid along its streak (and of an axis crossing, and the
frames' time uncertainty). Where both streaks are cut that offset is a lower bound: half the
longer streak's length is added (the part seen is at least as long as the part missing in
every case measured on the simulator; see :data:`TriangulateConfig.both_cut_factor`).

The directions are the camera rays of the matched points at ``t_obs`` (the camera of a
star-tracking mount turns with the Earth, :func:`geometry.star_tracking_rotation`), converted
to astrometric topocentric RA/Dec in GCRS (:func:`geometry.topocentric.topocentric_radec_deg`:
light-time position, no aberration). The per-axis sigmas (``sigma_left_arcsec``,
``sigma_right_arcsec``) are the position across the streak: the blob's centroid
(:func:`.blobs.blob_uncertainty`), its axis direction times the distance along it, and the
calibration's pointing sigma, at the camera's pixel scale.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import star_tracking_rotation
from geometry.topocentric import itrs_to_gcrs_matrices, topocentric_radec_deg

from .blobs import Blobs
from .config import TriangulateConfig

__all__ = ["ObservedColumns", "cut_kind", "observed_columns"]


@dataclass(frozen=True)
class ObservedColumns:
    """The ``detections`` columns of :func:`observed_columns`, one array per column."""

    t_obs: np.ndarray
    ra_left_deg: np.ndarray
    dec_left_deg: np.ndarray
    ra_right_deg: np.ndarray
    dec_right_deg: np.ndarray
    sigma_left_arcsec: np.ndarray
    sigma_right_arcsec: np.ndarray
    sigma_along_arcsec: np.ndarray
    cut: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def cut_kind(blobs: Blobs, k: np.ndarray, length_other_px: np.ndarray, cam,
             p: TriangulateConfig) -> np.ndarray:
    """Per blob ``k``: "edge" (touches the image edge), "overlap" (touches the border of the
    other frame's coverage), "star" (shorter than the other side's streak by more than
    :attr:`~TriangulateConfig.cut_length_ratio`: a part lost to a star's zone or a faint
    end) or None. ``length_other_px`` is the other streak's length in this image's px."""
    out = np.full(len(k), None, dtype=object)
    touches = blobs.edge[k]
    m = p.edge_cut_px
    x0, x1 = np.minimum(blobs.x0[k], blobs.x1[k]), np.maximum(blobs.x0[k], blobs.x1[k])
    y0, y1 = np.minimum(blobs.y0[k], blobs.y1[k]), np.maximum(blobs.y0[k], blobs.y1[k])
    at_border = ((x0 < m) | (y0 < m) | (x1 > cam.width - 1 - m) | (y1 > cam.height - 1 - m))
    short = blobs.length[k] < p.cut_length_ratio * length_other_px
    out[short] = "star"
    out[touches & ~at_border] = "overlap"
    out[touches & at_border] = "edge"
    return out


def _along_offset_px(blobs: Blobs, k: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed distance (px) of the points (x, y) from the midpoints of blobs ``k`` along
    their axes."""
    mx, my = 0.5 * (blobs.x0[k] + blobs.x1[k]), 0.5 * (blobs.y0[k] + blobs.y1[k])
    return (x - mx) * blobs.ux[k] + (y - my) * blobs.uy[k]


def _rays_at(cam, x, y, epoch_s: np.ndarray) -> np.ndarray:
    """Camera rays (ITRS) of pixels seen ``epoch_s`` after the camera's epoch (per point)."""
    out = np.empty((len(x), 3))
    for e in np.unique(epoch_s):
        sel = epoch_s == e
        c = cam if e == 0 else dataclasses.replace(cam, R=star_tracking_rotation(cam.R, e))
        out[sel] = c.unproject(x[sel], y[sel])
    return out


def observed_columns(left: Blobs, right: Blobs, res, det: np.ndarray, cams: dict,
                     t_left: pd.Timestamp, dt_s: float, sig_cal: dict,
                     p: TriangulateConfig) -> ObservedColumns:
    """The detections' ``t_obs``, directions, sigmas and cut (see the module docstring).

    ``res`` is the pair's :class:`.match.MatchResult` and ``det`` its detections' indices;
    ``cams`` per side (camera, station ITRS km) with both cameras at the left frame's
    mid-exposure ``t_left`` (the right one turned there, as the triangulation uses it);
    ``dt_s`` the right minus left mid-exposure; ``sig_cal`` per side the calibration's
    pointing sigma (px).
    """
    (cam_l, o_l), (cam_r, o_r) = cams["left"], cams["right"]
    i, j = res.i[det], res.j[det]
    rev = (np.zeros(len(det), bool) if res.reverse is None else res.reverse[det])
    # a right-to-left couple's centroid is the right one: seen at the right mid-exposure
    epoch = np.where(rev, dt_s, 0.0)
    t_obs = t_left + pd.to_timedelta(np.round(epoch * 1e9).astype(np.int64), unit="ns")
    xl, yl, xr, yr = res.x_left[det], res.y_left[det], res.x_right[det], res.y_right[det]
    scale_l, scale_r = cam_l.pixel_scale_arcsec, cam_r.pixel_scale_arcsec
    ratio = scale_r / scale_l  # px of the right image per px of the left one
    cut_l = cut_kind(left, i, right.length[j] * ratio, cam_l, p)
    cut_r = cut_kind(right, j, left.length[i] / ratio, cam_r, p)
    cut = _combine_cuts(cut_l, cut_r)
    a_l = _along_offset_px(left, i, xl, yl)
    a_r = _along_offset_px(right, j, xr, yr)
    len_l, len_r = left.length[i] * scale_l, right.length[j] * scale_r  # arcsec
    time_px = (np.zeros(len(det)) if res.sigma_time_px is None else res.sigma_time_px[det])
    noise = []
    for scale, disp in ((scale_l, res.sigma_left_px), (scale_r, res.sigma_right_px)):
        d = np.zeros(len(det)) if disp is None else np.nan_to_num(disp[det])
        noise.append(np.sqrt(p.sigma_centroid_px**2 + time_px**2 + d**2) * scale)
    noise = np.maximum(*noise)
    off_l, off_r = np.abs(a_l) * scale_l, np.abs(a_r) * scale_r
    # streaks of about one length: either may be the whole one (or both cut alike), and the
    # matched points off each other's middles by more than their noise say one is cut
    alike = np.minimum(len_l, len_r) >= p.cut_length_ratio * np.maximum(len_l, len_r)
    offset = np.where(alike, np.maximum(off_l, off_r), np.where(len_l >= len_r, off_l, off_r))
    cut[pd.isna(cut) & alike & (offset > p.cut_offset_sigmas * noise)] = "star"
    both = np.array([a is not None and b is not None and a != "star" and b != "star"
                     for a, b in zip(cut_l, cut_r, strict=True)], bool)
    offset = offset + np.where(both, p.both_cut_factor * np.maximum(len_l, len_r) / 2.0, 0.0)
    offset = np.where(pd.isna(cut), 0.0, offset)
    sigma_along = np.hypot(noise, offset)
    sig = {}
    for side, blobs, k, a, scale in (("left", left, i, a_l, scale_l),
                                     ("right", right, j, a_r, scale_r)):
        perp = blobs.perp(p)[k]
        sig[side] = np.sqrt(perp**2 + (a * blobs.angle()[k]) ** 2
                            + sig_cal[side] ** 2) * scale
    times = Time(t_obs.tz_convert(None).to_numpy(dtype="datetime64[ns]"), scale="utc")
    rot = itrs_to_gcrs_matrices(times)  # both stations see at the same times
    ra_l, dec_l = topocentric_radec_deg(_rays_at(cam_l, xl, yl, epoch), o_l, times, rot)
    ra_r, dec_r = topocentric_radec_deg(_rays_at(cam_r, xr, yr, epoch), o_r, times, rot)
    return ObservedColumns(t_obs, ra_l, dec_l, ra_r, dec_r, sig["left"],
                           sig["right"], sigma_along, cut)


def _combine_cuts(cut_l: np.ndarray, cut_r: np.ndarray) -> np.ndarray:
    """One cut per couple: the image edge first, then the overlap border, then a star."""
    out = np.full(len(cut_l), None, dtype=object)
    for kind in ("star", "overlap", "edge"):
        out[(cut_l == kind) | (cut_r == kind)] = kind
    return out
