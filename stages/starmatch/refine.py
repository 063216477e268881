"""Per-star refinement of the matched positions (paper Sec. 4.4, Fig. 5), and a sub-pixel
centroid after it.

The paper's step: in a 7 x 7 neighbourhood of the position the search put the star at, find
the local maximum, and average the positions of the pixels within 5 % of it. That locks onto
the star but quantises an unsaturated star to its brightest pixel (~0.3 px rms per axis).
Since the rotation solve wants better, a windowed centroid follows (as SExtractor's XWIN: a
Gaussian-weighted first moment of the sky-subtracted light, iterated to its fixed point, which
is the exact centre of any symmetric profile, saturated plateaus and spikes included).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["StarMeasure", "refine_paper", "refine_stars", "windowed_centroid",
           "image_noise"]

# flags, in the star_matches table
OK, OFF_IMAGE, FAINT, EDGE, SPURIOUS = "ok", "off image", "no star", "edge", "not star-like"


@dataclass
class StarMeasure:
    """Measured stars: refined positions (N, 2), peak and background (DNU), flags."""

    xy: np.ndarray
    peak: np.ndarray
    background: np.ndarray
    flag: np.ndarray  # object array of str

    @property
    def ok(self) -> np.ndarray:
        return self.flag == OK


def image_noise(image: np.ndarray) -> tuple[float, float]:
    """Robust sky level and noise (median, 1.4826 MAD) of a subsample of the image."""
    sub = np.asarray(image[:: max(1, image.shape[0] // 300), :: max(1, image.shape[1] // 300)],
                     np.float64)
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    return med, max(mad, 0.5)


def _patches(image: np.ndarray, cx: np.ndarray, cy: np.ndarray, half: int):
    """(N, 2h+1, 2h+1) float patches centred on integer pixels (clamped at the borders)."""
    H, W = image.shape
    off = np.arange(-half, half + 1)
    ys = np.clip(cy[:, None] + off, 0, H - 1)
    xs = np.clip(cx[:, None] + off, 0, W - 1)
    return np.asarray(image)[ys[:, :, None], xs[:, None, :]].astype(np.float64)


def refine_paper(image: np.ndarray, xy: np.ndarray, half: int = 3,
                 frac: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's refinement: the mean position of the pixels of the (2h+1)^2 window around
    each ``xy`` whose value is at least ``(1 - frac)`` times the window's maximum.

    Returns refined (N, 2), the window maxima (N,), and whether the maximum lies on the
    window's border (the star is further away than the window reaches).
    """
    xy = np.asarray(xy, float)
    cx, cy = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
    p = _patches(image, cx, cy, half)
    peak = p.reshape(len(p), -1).max(axis=1)
    sel = p >= (1.0 - frac) * peak[:, None, None]
    off = np.arange(-half, half + 1, dtype=float)
    n = sel.sum(axis=(1, 2))
    mx = (sel * off[None, None, :]).sum(axis=(1, 2)) / n
    my = (sel * off[None, :, None]).sum(axis=(1, 2)) / n
    arg = np.argmax(p.reshape(len(p), -1), axis=1)
    aj, ai = np.divmod(arg, 2 * half + 1)
    edge = (aj == 0) | (aj == 2 * half) | (ai == 0) | (ai == 2 * half)
    return np.stack([cx + mx, cy + my], axis=-1), peak, edge


def windowed_centroid(image: np.ndarray, xy0: np.ndarray, background: np.ndarray,
                      sigma_px: float = 1.3, half: int = 5,
                      iterations: int = 8) -> np.ndarray:
    """Gaussian-windowed centroid, iterated from ``xy0`` (N, 2); background (N,) subtracted."""
    xy = np.asarray(xy0, float).copy()
    bg = np.asarray(background, float)
    off = np.arange(-half, half + 1, dtype=float)
    gain = 2.0  # exact in one step for a Gaussian star of width sigma_px
    for _ in range(iterations):
        cx, cy = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
        p = np.maximum(_patches(image, cx, cy, half) - bg[:, None, None], 0.0)
        dx = cx[:, None] + off[None, :] - xy[:, :1]  # (N, 2h+1) along x
        dy = cy[:, None] + off[None, :] - xy[:, 1:]
        wgt = np.exp(-(dy[:, :, None] ** 2 + dx[:, None, :] ** 2) / (2 * sigma_px ** 2)) * p
        s = wgt.sum(axis=(1, 2))
        good = s > 0
        step_x = np.where(good, (wgt * dx[:, None, :]).sum(axis=(1, 2)) / np.where(good, s, 1),
                          0.0)
        step_y = np.where(good, (wgt * dy[:, :, None]).sum(axis=(1, 2)) / np.where(good, s, 1),
                          0.0)
        step = np.clip(gain * np.stack([step_x, step_y], axis=-1), -1.5, 1.5)
        xy += step
        if np.max(np.abs(step), initial=0.0) < 1e-3:
            break
    return xy


def refine_stars(image: np.ndarray, xy_pred: np.ndarray, *, half: int = 3, frac: float = 0.05,
                 noise: float | None = None, min_snr: float = 5.0, min_pixels: int = 3,
                 centroid: str = "window", sigma_px: float = 1.3) -> StarMeasure:
    """Refine every predicted position; flag those that are not a star in the window.

    A star is accepted when its window maximum stands ``min_snr`` noise above the local sky
    (median of a 17 x 17 box's border) with at least ``min_pixels`` pixels above 3 noise (a
    hot pixel or a cosmic-ray hit is a single pixel), and its maximum is not on the window's
    border. ``centroid`` is "paper" (the 5 % average only) or "window" (then the windowed
    centroid, the default).
    """
    xy_pred = np.asarray(xy_pred, float).reshape(-1, 2)
    N = len(xy_pred)
    H, W = image.shape
    if noise is None:
        noise = image_noise(image)[1]
    flag = np.full(N, OK, dtype=object)
    if N == 0:
        return StarMeasure(np.zeros((0, 2)), np.zeros(0), np.zeros(0), flag)
    inside = ((xy_pred[:, 0] >= half) & (xy_pred[:, 0] <= W - 1 - half)
              & (xy_pred[:, 1] >= half) & (xy_pred[:, 1] <= H - 1 - half))
    xy1, peak, edge = refine_paper(image, xy_pred, half, frac)
    cx, cy = np.rint(xy_pred[:, 0]).astype(np.int64), np.rint(xy_pred[:, 1]).astype(np.int64)
    box = _patches(image, cx, cy, 8)
    border = np.concatenate([box[:, 0, :], box[:, -1, :], box[:, 1:-1, 0], box[:, 1:-1, -1]],
                            axis=1)
    bg = np.median(border, axis=1)
    win = _patches(image, cx, cy, half)
    npix = (win > bg[:, None, None] + 3 * noise).sum(axis=(1, 2))
    flag[edge] = EDGE
    flag[(peak - bg) < min_snr * noise] = FAINT
    flag[(npix < min_pixels) & (flag == OK)] = SPURIOUS
    flag[~inside] = OFF_IMAGE
    xy = xy1
    if centroid == "window":
        good = flag == OK
        if np.any(good):
            xy = xy1.copy()
            xy[good] = windowed_centroid(image, xy1[good], bg[good], sigma_px)
            moved = np.hypot(*(xy[good] - xy1[good]).T) > 2.0
            idx = np.flatnonzero(good)[moved]
            flag[idx] = EDGE
    elif centroid != "paper":
        raise ValueError(f"centroid must be 'window' or 'paper', got {centroid!r}")
    return StarMeasure(xy, peak, bg, flag)
