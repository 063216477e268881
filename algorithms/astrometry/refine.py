"""Per-star refinement of the matched positions (paper Sec. 4.4, Fig. 5), and a sub-pixel
centroid after it.

The paper's step: in a 7 x 7 neighbourhood of the position the search put the star at, find
the local maximum, and average the positions of the pixels within 5 % of it. That locks onto
the star but quantises an unsaturated star to its brightest pixel (~0.3 px rms per axis).
Since the rotation solve wants better, a sub-pixel centroid follows, one of:

* ``window``: as SExtractor's XWIN, a Gaussian-weighted first moment of the sky-subtracted
  light, iterated to its fixed point (the centre of any symmetric profile);
* ``psf`` (the default): a least-squares fit of a pixel-integrated circular Gaussian on a flat
  sky, each pixel weighted by its inverse variance (read noise plus photon noise of the
  model), saturated pixels left out; started from the windowed centroid. Faint stars centroid
  about 1.4 times better than with the window (it is close to the Cramer-Rao bound), saturated
  ones are measured on their unsaturated wings, and the fit's covariance gives each star its
  uncertainty ``sigma`` (px per axis), with which the rotation solve weighs the stars.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

__all__ = ["StarMeasure", "refine_paper", "refine_stars", "windowed_centroid", "psf_fit",
           "image_noise", "saturation_level"]

# flags, in the star_matches table
OK, OFF_IMAGE, FAINT, EDGE, SPURIOUS = "ok", "off image", "no star", "edge", "not star-like"


@dataclass
class StarMeasure:
    """Measured stars: refined positions (N, 2), peak and background (DNU), flags, and the
    position uncertainty (N,) in px per axis (NaN when the centroid gives none)."""

    xy: np.ndarray
    peak: np.ndarray
    background: np.ndarray
    flag: np.ndarray  # object array of str
    sigma: np.ndarray | None = None

    def __post_init__(self):
        if self.sigma is None:
            self.sigma = np.full(len(self.xy), np.nan)

    @property
    def ok(self) -> np.ndarray:
        return self.flag == OK


def _median_of_counts(counts: np.ndarray) -> float:
    """The median (as ``np.median``: the mean of the two middle values for an even count) of
    non-negative integers given by their histogram."""
    n = int(counts.sum())
    cum = np.cumsum(counts)
    lo = int(np.searchsorted(cum, (n - 1) // 2 + 1))  # value of order statistic (n-1)//2
    hi = int(np.searchsorted(cum, n // 2 + 1))  # and of n//2
    return 0.5 * (lo + hi)


def image_noise(image: np.ndarray) -> tuple[float, float]:
    """Robust sky level and noise (median, 1.4826 MAD) of a subsample of the image.

    For 8- and 16-bit frames the medians come from histograms (the same numbers as sorting,
    in a fraction of the time); for others, from ``np.median``.
    """
    sub = image[:: max(1, image.shape[0] // 300), :: max(1, image.shape[1] // 300)]
    if sub.dtype in (np.uint8, np.uint16) and sub.size:
        counts = np.bincount(sub.ravel())
        med = _median_of_counts(counts)
        # |x - med| doubled is an integer (med is an integer or a half-integer): its histogram
        # is the values' histogram moved to those integers
        dev2 = np.abs(2 * np.arange(len(counts)) - int(round(2 * med)))
        dev_counts = np.zeros(int(dev2.max()) + 1, np.int64)
        np.add.at(dev_counts, dev2, counts)
        mad = 0.5 * _median_of_counts(dev_counts) * 1.4826
        return med, max(mad, 0.5)
    sub = np.asarray(sub, np.float64)
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    return med, max(mad, 0.5)


def saturation_level(image: np.ndarray) -> float:
    """The value a saturated pixel reads: the integer type's maximum, else the image maximum."""
    image = np.asarray(image)
    if np.issubdtype(image.dtype, np.integer):
        return float(np.iinfo(image.dtype).max)
    return float(np.nanmax(image))


def _patches(image: np.ndarray, cx: np.ndarray, cy: np.ndarray, half: int):
    """(N, 2h+1, 2h+1) float patches centred on integer pixels (clamped at the borders)."""
    H, W = image.shape
    off = np.arange(-half, half + 1)
    ys = np.clip(cy[:, None] + off, 0, H - 1)
    xs = np.clip(cx[:, None] + off, 0, W - 1)
    return np.asarray(image)[ys[:, :, None], xs[:, None, :]].astype(np.float64)


def _box_border(image: np.ndarray, cx: np.ndarray, cy: np.ndarray, half: int) -> np.ndarray:
    """(N, 8 half) float border pixels of the (2h+1)^2 boxes of :func:`_patches` (clamped
    alike): the top row, the bottom row, then the left and the right column between them;
    gathered without the box's inside."""
    H, W = image.shape
    off = np.arange(-half, half + 1)
    ys = np.clip(cy[:, None] + off, 0, H - 1)
    xs = np.clip(cx[:, None] + off, 0, W - 1)
    n, side = len(ys), 2 * half - 1
    rows = np.concatenate([np.broadcast_to(ys[:, :1], xs.shape), np.broadcast_to(ys[:, -1:],
                           xs.shape), ys[:, 1:-1], ys[:, 1:-1]], axis=1)
    cols = np.concatenate([xs, xs, np.broadcast_to(xs[:, :1], (n, side)),
                           np.broadcast_to(xs[:, -1:], (n, side))], axis=1)
    return np.asarray(image)[rows, cols].astype(np.float64)


def refine_paper(image: np.ndarray, xy: np.ndarray, half: int = 3,
                 frac: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's refinement: the mean position of the pixels of the (2h+1)^2 window around
    each ``xy`` whose value is at least ``(1 - frac)`` times the window's maximum.

    Returns refined (N, 2), the window maxima (N,), and whether the maximum lies on the
    window's border (the star is further away than the window reaches).
    """
    return _paper_step(image, xy, half, frac)[:3]


def _paper_step(image, xy, half, frac):
    """:func:`refine_paper`, and the windows it read (N, 2h+1, 2h+1) and their centres."""
    xy = np.asarray(xy, float)
    cx, cy = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
    p = _patches(image, cx, cy, half)
    peak = p.reshape(len(p), -1).max(axis=1)
    sel = p >= (1.0 - frac) * peak[:, None, None]
    off = np.arange(-half, half + 1, dtype=float)
    n = sel.sum(axis=(1, 2))
    mx = (sel * off[None, None, :]).sum(axis=(1, 2)) / n
    my = (sel * off[None, :, None]).sum(axis=(1, 2)) / n
    # the maximum on the window's border: the star lies further out. Taken on the mean of the
    # pixels near the maximum, so that a saturated plateau (or bleed trail) crossing the
    # window is judged by its middle, not by the first of its equal pixels
    edge = (np.abs(mx) > half - 0.5) | (np.abs(my) > half - 0.5)
    return np.stack([cx + mx, cy + my], axis=-1), peak, edge, p, cx, cy


def windowed_centroid(image: np.ndarray, xy0: np.ndarray, background: np.ndarray,
                      sigma_px: float = 1.3, half: int = 5,
                      iterations: int = 8) -> np.ndarray:
    """Gaussian-windowed centroid, iterated from ``xy0`` (N, 2); background (N,) subtracted."""
    xy = np.asarray(xy0, float).copy()
    bg = np.asarray(background, float)
    off = np.arange(-half, half + 1, dtype=float)
    gain = 2.0  # exact in one step for a Gaussian star of width sigma_px
    at, p = None, None
    for _ in range(iterations):
        cx, cy = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
        if at is None or not (np.array_equal(cx, at[0]) and np.array_equal(cy, at[1])):
            # the light of the windows, gathered again only when a window moves
            p = np.maximum(_patches(image, cx, cy, half) - bg[:, None, None], 0.0)
            at = cx, cy
        dx = cx[:, None] + off[None, :] - xy[:, :1]  # (N, 2h+1) along x
        dy = cy[:, None] + off[None, :] - xy[:, 1:]
        # the Gaussian window is separable: sums over rows of (light x window along x)
        gx, gy = np.exp(-dx ** 2 / (2 * sigma_px ** 2)), np.exp(-dy ** 2 / (2 * sigma_px ** 2))
        pg = np.einsum("nyx,nx->ny", p, gx)
        s = np.einsum("ny,ny->n", pg, gy)
        good = s > 0
        den = np.where(good, s, 1.0)
        step_x = np.where(good, np.einsum("nyx,nx,ny->n", p, gx * dx, gy) / den, 0.0)
        step_y = np.where(good, np.einsum("ny,ny->n", pg, gy * dy) / den, 0.0)
        step = np.clip(gain * np.stack([step_x, step_y], axis=-1), -1.5, 1.5)
        xy += step
        if np.max(np.abs(step), initial=0.0) < 1e-3:
            break
    return xy


MAX_CHI2 = 4.0
_INV_SQRT2PI = 1.0 / np.sqrt(2.0 * np.pi)


def _gauss_model(xs, ys, p, deriv: bool, edges=None):
    """Pixel-integrated circular Gaussians on a flat sky, for N stars at once.

    ``p`` (N, 5) = (x, y, flux, sigma, sky); ``xs``, ``ys`` (N, P) absolute pixel columns and
    rows of each star's window. Returns the model (N, P, P) [row, column] and, with
    ``deriv``, its Jacobian (N, P, P, 5). ``edges``: the pixels' edges, (4, N, P) =
    ``(xs + 0.5, xs - 0.5, ys + 0.5, ys - 0.5)``, when the caller has them (a fit asks for
    the same windows again and again).
    """
    x, y, A, s, b = (p[:, k, None] for k in range(5))
    if edges is None:
        edges = np.stack([xs + 0.5, xs - 0.5, ys + 0.5, ys - 0.5])
    # the four edge offsets in sigmas (up, um along x; vp, vm along y), each ufunc once
    uv = (edges - p[:, [0, 0, 1, 1]].T[:, :, None]) / s
    up, um, vp, vm = uv
    cdf = ndtr(uv)
    ex, ey = cdf[0] - cdf[1], cdf[2] - cdf[3]
    n, P = ex.shape
    # the Jacobian's columns are written in place (no stacking copy); the profile is its third
    J = np.empty((n, P, P, 5)) if deriv else None
    prof = np.multiply(ey[:, :, None], ex[:, None, :], out=None if J is None else J[..., 2])
    M = b[:, :, None] + A[:, :, None] * prof
    if not deriv:
        return M, None
    pu, pm, qu, qm = np.exp(-0.5 * uv * uv)
    c = _INV_SQRT2PI / s
    dex_dx, dey_dy = -c * (pu - pm), -c * (qu - qm)
    dex_ds, dey_ds = -c * (up * pu - um * pm), -c * (vp * qu - vm * qm)
    Aa = A[:, :, None]
    np.multiply(Aa * ey[:, :, None], dex_dx[:, None, :], out=J[..., 0])
    np.multiply(Aa * dey_dy[:, :, None], ex[:, None, :], out=J[..., 1])
    np.multiply(Aa, dey_ds[:, :, None] * ex[:, None, :] + ey[:, :, None] * dex_ds[:, None, :],
                out=J[..., 3])
    J[..., 4] = 1.0
    return M, J


def psf_fit(image: np.ndarray, xy0: np.ndarray, background: np.ndarray, *, noise: float,
            saturation: float | None = None, sigma0_px: float = 1.3, half: int = 5,
            gain: float = 1.0, iterations: int = 12):
    """Fit a pixel-integrated circular Gaussian plus a flat sky to each star (N at once).

    Levenberg-Marquardt on the ``(2 half + 1)^2`` window around each ``xy0`` (N, 2),
    minimising ``sum w (I - model)^2`` with ``w = 1 / (noise^2 + gain (model - sky))`` (read
    and photon noise; ``gain`` in DNU per photo-electron); pixels at or above 98 % of
    ``saturation`` are left out. Returns ``(params (N, 5) = x, y, flux, sigma_psf, sky,
    sigma_xy (N,), reduced chi^2 (N,))``; ``sigma_xy`` is the fit's position uncertainty per
    axis, scaled up by the reduced chi^2 when the model fits worse than the noise.
    """
    img = np.asarray(image)
    H, W = img.shape
    xy0 = np.asarray(xy0, float).reshape(-1, 2)
    N = len(xy0)
    if N == 0:
        return np.zeros((0, 5)), np.zeros(0), np.zeros(0)
    sat = saturation_level(img) if saturation is None else float(saturation)
    off = np.arange(-half, half + 1)
    cx = np.clip(np.rint(xy0[:, 0]).astype(np.int64), half, W - 1 - half)
    cy = np.clip(np.rint(xy0[:, 1]).astype(np.int64), half, H - 1 - half)
    xs, ys = cx[:, None] + off, cy[:, None] + off
    data = img[ys[:, :, None], xs[:, None, :]].astype(np.float64)
    limit = 0.98 * sat
    mask = (data < limit).astype(np.float64)  # NaN (a float frame's bad pixel) is left out too
    data = np.where(mask > 0, data, 0.0)
    b0 = np.asarray(background, float).reshape(-1)
    flux0 = np.maximum(((data - b0[:, None, None]) * mask).clip(0).sum(axis=(1, 2)), 1.0)
    p = np.stack([xy0[:, 0], xy0[:, 1], flux0, np.full(N, float(sigma0_px)), b0], axis=1)
    eye = np.eye(5)
    data = data.reshape(N, -1)
    mask = mask.reshape(N, -1)
    var0 = noise ** 2
    edges = np.stack([xs + 0.5, xs - 0.5, ys + 0.5, ys - 0.5])
    every = np.arange(N)

    def state(i, p):
        """Model, Jacobian (n, P, 5), weights and chi^2 of stars ``i`` at parameters ``p``."""
        whole = len(i) == N  # i is every star, in order: no gathering
        M, J = _gauss_model(xs if whole else xs[i], ys if whole else ys[i], p, True,
                            edges if whole else edges[:, i])
        M = M.reshape(len(i), -1)
        m, d = (mask, data) if whole else (mask[i], data[i])
        excess = np.maximum(M - p[:, 4, None], 0.0)
        w = m / (var0 + (excess if gain == 1.0 else gain * excess))  # x 1.0 is exact
        return M, J.reshape(len(i), -1, 5), w, ((d - M) ** 2 * w).sum(axis=1)

    M, J, w, chi = state(every, p)
    lam = np.full(N, 1e-3)
    active = every  # stars whose fit has not converged yet
    for _ in range(iterations):
        if len(active) == 0:
            break
        a = active
        whole = len(a) == N
        Ja = J if whole else J[a]
        JW = Ja * (w if whole else w[a])[:, :, None]
        Hm = np.matmul(JW.transpose(0, 2, 1), Ja)
        g = np.matmul(JW.transpose(0, 2, 1),
                      ((data - M) if whole else (data[a] - M[a]))[:, :, None])[..., 0]
        Hd = Hm + lam[a, None, None] * (np.einsum("nii->ni", Hm)[:, :, None] * eye + 1e-9 * eye)
        dp = np.linalg.solve(Hd, g[..., None])[..., 0]
        pn = p[a] + dp
        pn[:, 2] = np.maximum(pn[:, 2], 1e-3)
        pn[:, 3] = np.clip(pn[:, 3], 0.4, 6.0)
        Mn, Jn, wn, chin = state(a, pn)
        better = chin <= chi[a]
        if whole and better.all():
            p, M, J, w, chi = pn, Mn, Jn, wn, chin
        else:
            b = a[better]
            p[b], M[b], J[b], w[b], chi[b] = pn[better], Mn[better], Jn[better], \
                wn[better], chin[better]
        lam[a] = np.where(better, lam[a] * 0.3, lam[a] * 10.0)
        done = (better & (np.max(np.abs(dp[:, :2]), axis=1) < 1e-4)) | (lam[a] > 1e6)
        active = a[~done]
    JW = J * w[:, :, None]
    cov = np.linalg.inv(np.matmul(JW.transpose(0, 2, 1), J) + 1e-12 * eye)
    dof = np.maximum(mask.sum(axis=1) - 5, 1)
    red = chi / dof
    sig = np.sqrt(np.maximum(0.5 * (cov[:, 0, 0] + cov[:, 1, 1]), 0.0) * np.maximum(red, 1.0))
    return p, sig, red


def refine_stars(image: np.ndarray, xy_pred: np.ndarray, *, half: int = 3, frac: float = 0.05,
                 noise: float | None = None, min_snr: float = 5.0, min_pixels: int = 3,
                 centroid: str = "psf", sigma_px: float = 1.3,
                 saturation: float | None = None) -> StarMeasure:
    """Refine every predicted position; flag those that are not a star in the window.

    A star is accepted when its window maximum stands ``min_snr`` noise above the local sky
    (median of a 17 x 17 box's border) with at least ``min_pixels`` pixels above 3 noise (a
    hot pixel or a cosmic-ray hit is a single pixel), and its maximum is not on the window's
    border. ``centroid`` is "paper" (the 5 % average only), "window" (then the windowed
    centroid) or "psf" (then, from the windowed centroid, the Gaussian fit, which also gives
    each star's uncertainty; the default). A centroid that ends more than 2 px from the
    paper's position is flagged "edge" (another star, or one further than the window).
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
    xy1, peak, edge, win, cx, cy = _paper_step(image, xy_pred, half, frac)
    bg = np.median(_box_border(image, cx, cy, 8), axis=1)
    npix = (win > bg[:, None, None] + 3 * noise).sum(axis=(1, 2))
    flag[edge] = EDGE
    flag[(peak - bg) < min_snr * noise] = FAINT
    flag[(npix < min_pixels) & (flag == OK)] = SPURIOUS
    flag[~inside] = OFF_IMAGE
    if centroid not in ("paper", "window", "psf"):
        raise ValueError(f"centroid must be 'psf', 'window' or 'paper', got {centroid!r}")
    xy = xy1
    sigma = np.full(N, np.nan)
    good = flag == OK
    if centroid != "paper" and np.any(good):
        xy = xy1.copy()
        xy[good] = windowed_centroid(image, xy1[good], bg[good], sigma_px)
        if centroid == "psf":
            p, sig, red = psf_fit(image, xy[good], bg[good], noise=noise,
                                  saturation=saturation, sigma0_px=sigma_px)
            # where the Gaussian does not describe the star (a large saturated core with its
            # bleed trail and spikes: reduced chi^2 over MAX_CHI2), the windowed centroid,
            # which assumes only symmetry, is kept; the fit's inflated sigma stays with it
            fits = red <= MAX_CHI2
            xy[np.flatnonzero(good)[fits]] = p[fits, :2]
            sigma[good] = sig
        moved = np.hypot(*(xy[good] - xy1[good]).T) > 2.0
        flag[np.flatnonzero(good)[moved]] = EDGE
    return StarMeasure(xy, peak, bg, flag, sigma)
