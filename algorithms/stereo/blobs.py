"""Candidate blobs of one side of a pair, and their position uncertainties (paper Sec. 6).

:class:`Blobs` holds one side's candidates as arrays; :func:`blob_uncertainty` gives each
blob's own centroid and axis sigma, :func:`timing_sigma_px` the along-track shift a frame's
time uncertainty makes (see :mod:`.match`, Uncertainty and Timing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import TriangulateConfig

__all__ = ["ANGLE_FACTOR", "EDGE_FACTOR", "PERP_FACTOR", "PERP_FLOOR_PX", "Blobs",
           "blob_uncertainty", "timing_sigma_px"]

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
