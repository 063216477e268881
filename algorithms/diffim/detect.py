"""Satellite pixels by foreground/background difference analysis (paper Sec. 5, eq. 15-21).

For the left side the foreground is the left image and the background the right image warped
onto it (stars on stars) and smoothed; for the right side the roles swap:

    I_F = I_L,   I_B = I_RL * G                                              (15)
    I_T(x, y) = eta max(I_F(x, y), I_B(x, y))                                (16)
    M_F = (I_F > T),   M_B = (I_B > T)                                       (17)
    M_FD = M_F (+) D,  M_BD = M_B (+) D     (D: a disc of radius 4 px)      (18)
    M = M_FD AND M_BD                                                        (19)
    I_Delta = I_F - I_B                                                      (20)
    I_R = (I_Delta > I_T) AND (I_Delta > T) AND NOT M                        (21)

(The paper's eq. 18 reads M_FD = M_B (+) D, M_BD = M_D (+) D: a typo for the above.)

:func:`difference_rule` is eq. 16-21 literally. :func:`candidate_pixels` computes the same set
faster: ``I_Delta > T`` over the image (for 8-bit frames one integer comparison on the raw
uint8 arrays, whatever the sky offsets), the rest of the rule only at the few pixels that
pass; ``M_FD`` holds wherever the pixel itself is in ``M_F``, so eq. 19 mostly reduces to
``M_BD`` there.

Thresholds (eq. 17, 21): the paper's T = 10 DNU is for its 8-bit frames of a 5 DNU sky, whose
noise is about 2.45 DNU (Poisson and read noise): there the star masks' T lies 2 sigma above the
sky and the difference's T is 4 sigma. The default (``threshold_mode="noise"``) keeps such
margins on any sky and camera: each image has its own sky level (median) subtracted, the star
masks' T is ``noise_mask_sigma`` (2) times the foreground's measured sky noise and the
difference's ``noise_diff_sigma`` (4.8) times it. On the paper's sky that is the paper's T for
the masks and 11.8 DNU for the difference: 4.8 rather than 4 measured best over 24 simulated
nights (the Molniya ranges' MAE 10-30 km lower on most; on a 16 DNU sky a 22 DNU streak, peak
5 sigma, is then lost). With the fixed T = 10 a sky of 8 DNU (noise 3.5) lies 2 DNU under the
mask threshold, which the smoothed background reaches wherever noise or a faint star lifts it,
and the dilated mask eats into streaks (Molniya ranges off by 600-740 km); a sky above 10 DNU
is masked whole. ``"paper"`` is the literal rule (T in DNU, no sky subtracted), ``"auto"`` the
paper's for 8-bit frames and the noise rule otherwise.

Pixels without a warped counterpart (the fields only partly overlap) are never candidates; nor
are saturated stars' blooming, bleed trails and spider spikes, which sit at camera-fixed angles
and so do not align between the two cameras (:mod:`.saturation`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .background import (
    gaussian_background,
    kernel_radius,
    no_data_value,
    outline_window,
    warp_to,
    warp_window,
)
from .config import DifferenceConfig

__all__ = ["Levels", "disc", "warp_to", "warp_window", "no_data_value", "gaussian_background",
           "threshold_image", "star_mask", "difference_rule", "candidate_pixels",
           "levels_for", "sky_and_noise", "saturation_level",
           "AffineRegion", "MaskRegion", "kernel_radius"]


@dataclass(frozen=True)
class Levels:
    """Where eq. 16-21 are evaluated: ``F - fg_offset``, ``B - bg_offset``; thresholds."""

    fg_offset: float
    bg_offset: float
    mask_threshold: float  # T of eq. 17
    diff_threshold: float  # T of eq. 21
    mode: str


@lru_cache(maxsize=8)
def disc(radius: int) -> np.ndarray:
    """The structuring element D of eq. 18: pixels within ``radius`` of the centre."""
    r = int(radius)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return ((xx * xx + yy * yy) <= r * r).astype(np.uint8)


def sky_and_noise(image: np.ndarray, step: int = 7,
                  exclude: float | None = None) -> tuple[float, float]:
    """Robust sky level and noise of an image: the median and the clipped standard deviation
    of a pixel subsample.

    The noise starts from 1.4826 MAD and is refined as the standard deviation of the pixels
    within 3 sigma of the median (three rounds, divided by 0.9866, a clipped Gaussian's
    deficit): the MAD of an 8-bit sky is an integer or a half (on the paper's 5 DNU sky, 2:
    3.0 DNU for a noise of 2.45), the clipped deviation is not quantised, and the clip
    leaves the stars out. Pixels equal to ``exclude`` (a warped background's
    :func:`no_data_value`: most of the frame where the fields overlap little) and non-finite
    ones are left out.
    """
    sample = np.ascontiguousarray(image[::step, ::step])
    if sample.dtype == np.uint8 and sample.size:
        # the histogram, by OpenCV (numpy's bincount first widens the sample to int64)
        counts = cv2.calcHist([sample], [0], None, [256], [0, 256]).ravel().astype(np.float64)
        values = np.arange(256, dtype=np.float64)
    elif sample.dtype in (np.uint8, np.uint16):
        sample = sample.ravel()
        # the histogram: a tenth of the cost of sorting (four calls a pair)
        counts = np.bincount(sample).astype(np.float64)
        values = np.arange(counts.size, dtype=np.float64)
    else:
        sample = sample.ravel()
        sample = sample[np.isfinite(sample)].astype(np.float64)
        values, n = np.unique(sample, return_counts=True)
        counts = n.astype(np.float64)
    if exclude is not None:
        counts[values == exclude] = 0.0
    keep = counts > 0
    return _sky_and_noise_of(values[keep], counts[keep])


def _weighted_median(values: np.ndarray, counts: np.ndarray) -> float:
    """np.median of the sample in which ``values`` (sorted) occur ``counts`` times."""
    n = int(counts.sum())
    cum = np.cumsum(counts)
    lo = values[np.searchsorted(cum, (n - 1) // 2, side="right")]
    hi = values[np.searchsorted(cum, n // 2, side="right")]
    return (float(lo) + float(hi)) / 2.0


def _sky_and_noise_of(values: np.ndarray, counts: np.ndarray) -> tuple[float, float]:
    """:func:`sky_and_noise` of the sample in which ``values`` (sorted, distinct) occur
    ``counts`` times."""
    if values.size == 0:
        return 0.0, 1.0
    med = _weighted_median(values, counts)
    dev = np.abs(values - med)
    order = np.argsort(dev, kind="stable")
    sigma = _weighted_median(dev[order], counts[order]) * 1.4826
    if not sigma > 0:  # a flat or nearly flat image
        sigma = max(_weighted_std(values, counts), 1e-6)
    for _ in range(3):
        core = dev <= 3.0 * sigma
        if counts[core].sum() < 2:
            break
        sigma = max(_weighted_std(values[core], counts[core]) / 0.9866, 1e-6)
    return med, sigma


def _weighted_std(values: np.ndarray, counts: np.ndarray) -> float:
    mean = float(np.dot(values, counts) / counts.sum())
    return float(np.sqrt(np.dot((values - mean) ** 2, counts) / counts.sum()))


def levels_for(fg: np.ndarray, bg: np.ndarray, params: DifferenceConfig) -> Levels:
    """The offsets and thresholds of eq. 16-21 for this foreground/background."""
    mode = params.threshold_mode
    if mode == "auto":
        mode = "paper" if fg.dtype == np.uint8 else "noise"
    if mode == "paper":
        t = float(params.static_threshold_dnu)
        return Levels(0.0, 0.0, t, t, "paper")
    if mode != "noise":
        raise ValueError(f"threshold_mode {params.threshold_mode!r}: use auto, paper or noise")
    sky_f, sig_f = sky_and_noise(fg)
    sky_b, _ = sky_and_noise(bg, exclude=no_data_value(bg))
    return Levels(sky_f, sky_b, params.noise_mask_sigma * sig_f,
                  params.noise_diff_sigma * sig_f, "noise")


def threshold_image(fg: np.ndarray, bg: np.ndarray, eta: float) -> np.ndarray:
    """I_T = eta max(I_F, I_B) (eq. 16), float32."""
    return eta * np.maximum(fg, bg).astype(np.float32)


def star_mask(fg: np.ndarray, bg: np.ndarray, threshold: float, radius: int) -> np.ndarray:
    """M = (M_F (+) D) AND (M_B (+) D) (eq. 17-19), bool."""
    k = disc(radius)
    mf = cv2.dilate((fg > threshold).astype(np.uint8), k)
    mb = cv2.dilate((bg > threshold).astype(np.uint8), k)
    return (mf & mb).astype(bool)


def difference_rule(fg: np.ndarray, bg: np.ndarray, levels: Levels,
                    params: DifferenceConfig) -> np.ndarray:
    """I_R of eq. 20-21, literally (the reference for :func:`candidate_pixels`), bool."""
    f = fg.astype(np.float32) - np.float32(levels.fg_offset)
    b = bg.astype(np.float32) - np.float32(levels.bg_offset)
    delta = f - b  # eq. 20
    it = threshold_image(f, b, params.eta)
    m = star_mask(f, b, levels.mask_threshold, params.dilate_radius_px)
    return (delta > it) & (delta > levels.diff_threshold) & ~m


@lru_cache(maxsize=8)
def _disc_offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    dy, dx = np.nonzero(disc(radius))
    return dy - radius, dx - radius


def _dilated_at(mask_of, image: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                radius: int) -> np.ndarray:
    """``(mask_of(image) (+) D)`` at the pixels (xs, ys) only (eq. 18 where it is needed).

    Offsets falling outside the image are clipped onto it; a clipped offset is still inside
    the disc, so this equals ``cv2.dilate`` (whose border never dilates) at those pixels.
    """
    h, w = image.shape
    r = int(radius)
    dy, dx = _disc_offsets(r)
    out = np.zeros(len(xs), bool)
    # every (pixel, offset) at once; a pixel a disc away from the border by flat index
    inner = (xs >= r) & (xs < w - r) & (ys >= r) & (ys < h - r)
    if image.flags.c_contiguous and inner.any():
        base = ys[inner] * w + xs[inner]
        out[inner] = mask_of(image.ravel().take(base[:, None] + (dy * w + dx)[None, :])
                             ).any(axis=1)
    else:
        inner[:] = False
    edge = ~inner
    if edge.any():
        yy = np.clip(ys[edge][:, None] + dy[None, :], 0, h - 1)
        xx = np.clip(xs[edge][:, None] + dx[None, :], 0, w - 1)
        out[edge] = mask_of(image[yy, xx]).any(axis=1)
    return out


def candidate_pixels(fg: np.ndarray, bg: np.ndarray, levels: Levels,
                     params: DifferenceConfig, within: tuple[int, int, int, int] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels of I_R (eq. 21): (xs, ys, I_Delta there), in row-major order.

    Same set as :func:`difference_rule`, faster: the difference ``I_Delta > T`` is computed
    over the image (it leaves a sparse set: the satellites, noise peaks, star cores), the rest
    of eq. 16-21 only at those pixels. For 8-bit frames the image-wide step is one integer
    comparison ``I_F - I_B > floor(T + sky_F - sky_B) - 1`` (a superset of the pixels that
    pass in floating point), whatever the sky offsets; ``M_F (+) D`` is true wherever the
    pixel itself passes ``M_F`` and is evaluated over the disc only otherwise.

    ``within`` (rows ``y0:y1``, columns ``x0:x1``): only there is the image-wide step taken,
    the pixels outside are not looked for (a detection region's
    :meth:`~AffineRegion.window`, outside which every candidate would be dropped).
    """
    tmask, tdiff = levels.mask_threshold, levels.diff_threshold
    f_off, b_off = np.float32(levels.fg_offset), np.float32(levels.bg_offset)
    y0, y1, x0, x1 = within if within is not None else (0, fg.shape[0], 0, fg.shape[1])
    if fg.dtype == np.uint8 and bg.dtype == np.uint8:
        c = float(np.floor(tdiff + float(f_off) - float(b_off))) - 1.0
        fw, bw = fg[y0:y1, x0:x1], bg[y0:y1, x0:x1]
        if c >= 0:
            delta = cv2.subtract(fw, bw)  # saturates at 0: differences <= c never pass
            above = cv2.compare(delta, min(c, 255.0), cv2.CMP_GT)
        else:
            above = cv2.compare(cv2.subtract(fw, bw, dtype=cv2.CV_16S), c, cv2.CMP_GT)
        pts = cv2.findNonZero(above) if above.size else None
        if pts is None:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        pts = pts.reshape(-1, 2)
        xs, ys = pts[:, 0].astype(np.int64) + x0, pts[:, 1].astype(np.int64) + y0
        fv = fg[ys, xs].astype(np.float32) - f_off
        bv = bg[ys, xs].astype(np.float32) - b_off
        dv = fv - bv  # eq. 20, in the same arithmetic as difference_rule
        keep = (dv > tdiff) & (dv > np.float32(params.eta) * np.maximum(fv, bv))  # eq. 16, 21
        # M_F, M_B of eq. 17 for every 8-bit value, in the arithmetic of difference_rule
        over_f = (np.arange(256, dtype=np.uint8).astype(np.float32) - f_off > tmask).take
        over_b = (np.arange(256, dtype=np.uint8).astype(np.float32) - b_off > tmask).take
        fimg, bimg = fg, bg
    else:
        fimg = fg.astype(np.float32) - f_off
        bimg = bg.astype(np.float32) - b_off
        delta = fimg - bimg  # eq. 20
        ys, xs = np.nonzero(delta[y0:y1, x0:x1] > tdiff)
        xs, ys = xs.astype(np.int64) + x0, ys.astype(np.int64) + y0
        fv, bv, dv = fimg[ys, xs], bimg[ys, xs], delta[ys, xs]
        keep = dv > params.eta * np.maximum(fv, bv)  # eq. 16, 21

        def over_f(v):
            return v > tmask
        over_b = over_f
    xs, ys, fv, dvals = xs[keep], ys[keep], fv[keep], dv[keep].astype(np.float64)
    r = params.dilate_radius_px
    masked = _dilated_at(over_b, bimg, xs, ys, r)  # M_BD, eq. 17-18
    unsure = masked & ~(fv > tmask)  # M_FD holds where the pixel itself is in M_F
    if unsure.any():
        idx = np.flatnonzero(unsure)
        masked[idx] = _dilated_at(over_f, fimg, xs[idx], ys[idx], r)  # M_FD
    keep = ~masked  # eq. 19, 21
    return xs[keep], ys[keep], dvals[keep]


# -- where there is no warped counterpart ---------------------------------------------------


class AffineRegion:
    """Foreground pixels whose warped counterpart lies inside the other image.

    ``matrix`` maps foreground pixels to the other image's; pixels closer than ``margin_px``
    to the other image's edge are out (the Gaussian of eq. 15 would mix in the border). The
    no-data value beyond it also sets the star mask up to ``spread_px`` further in; a blob
    within that of the edge is cut by it (:meth:`boundary_distance`).
    """

    def __init__(self, matrix: np.ndarray, other_shape: tuple[int, int],
                 fg_shape: tuple[int, int], margin_px: float, spread_px: float = 0.0):
        self.A = np.asarray(matrix, float)[:, :2]
        self.t = np.asarray(matrix, float)[:, 2]
        self.scale = float(np.sqrt(abs(np.linalg.det(self.A))))
        self.other_shape = other_shape
        self.fg_shape = fg_shape
        self.margin = float(margin_px)
        self.spread = float(spread_px)

    def _dist_other(self, xs, ys):
        q = np.column_stack([xs, ys]).astype(float) @ self.A.T + self.t
        h, w = self.other_shape
        m = self.margin
        return np.minimum.reduce([q[:, 0] - m, (w - 1 - m) - q[:, 0], q[:, 1] - m,
                                  (h - 1 - m) - q[:, 1]]) / max(self.scale, 1e-12)

    def contains(self, xs, ys) -> np.ndarray:
        return self._dist_other(xs, ys) >= 0

    def window(self) -> tuple[int, int, int, int]:
        """Rows ``y0:y1`` and columns ``x0:x1`` holding every pixel it contains (the other
        image's inner outline mapped back, a pixel of margin more)."""
        ho, wo = self.other_shape
        return outline_window(self.A, self.t, (self.margin - 1.0, wo - self.margin),
                            (self.margin - 1.0, ho - self.margin), self.fg_shape)

    def boundary_distance(self, xs, ys) -> np.ndarray:
        """Distance (foreground px) to the nearest edge of the region or of the image."""
        h, w = self.fg_shape
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        own = np.minimum.reduce([xs, (w - 1) - xs, ys, (h - 1) - ys])
        return np.minimum(own, self._dist_other(xs, ys) - self.spread)

    def fraction(self) -> float:
        """Fraction of the foreground's area inside (exact, by polygon intersection)."""
        h, w = self.fg_shape
        ho, wo = self.other_shape
        m = self.margin
        own = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        corners = np.array([[m, m], [wo - 1 - m, m], [wo - 1 - m, ho - 1 - m],
                            [m, ho - 1 - m]], float)
        back = (corners - self.t) @ np.linalg.inv(self.A).T  # other's region in fg pixels
        e1, e2 = back[1] - back[0], back[2] - back[1]
        if e1[0] * e2[1] - e1[1] * e2[0] < 0:
            back = back[::-1]
        area, _ = cv2.intersectConvexConvex(own.astype(np.float32), back.astype(np.float32))
        return float(max(area, 0.0) / (w * h))


class MaskRegion:
    """Foreground pixels where a background image has data (``valid`` bool image); the
    no-data value sets the star mask up to ``spread_px`` into it."""

    def __init__(self, valid: np.ndarray, spread_px: float = 0.0):
        self.valid = np.asarray(valid, bool)
        self.spread = float(spread_px)
        self._inner = None

    def contains(self, xs, ys) -> np.ndarray:
        return self.valid[np.asarray(ys, np.int64), np.asarray(xs, np.int64)]

    def window(self) -> None:
        """The whole frame (see :meth:`AffineRegion.window`)."""
        return None

    def boundary_distance(self, xs, ys) -> np.ndarray:
        """0 within ``spread_px + 2`` px of the region's or the image's edge, else 2."""
        if self._inner is None:
            r = int(np.ceil(self.spread)) + 2
            padded = np.pad(self.valid.astype(np.uint8), r)
            self._inner = cv2.erode(padded, disc(r))[r:-r, r:-r] > 0
        inner = self._inner[np.asarray(ys, np.int64), np.asarray(xs, np.int64)]
        return np.where(inner, 2.0, 0.0)

    def fraction(self) -> float:
        return float(self.valid.mean())


# -- saturated stars ----------------------------------------------------------------------


def saturation_level(image: np.ndarray, params: DifferenceConfig) -> float | None:
    """The saturation level: the parameter, else the full scale of an integer type."""
    if params.saturation_dnu > 0:
        return float(params.saturation_dnu)
    if np.issubdtype(image.dtype, np.integer):
        return float(np.iinfo(image.dtype).max)
    return None
