"""Rendering one frame: stars, streaks, sensor defects and noise. Pure: arrays in, image out.

Point sources are pixel-integrated Gaussians (erf differences), so a rendered star's centroid
is exactly its projected position. Bright stars get a camera-fixed elongation (symmetric, so the
centroid stays put), diffraction spikes from the secondary mirror's spider and, when saturated,
a bleed trail along the column.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.special import erf

__all__ = ["FrameScene", "render_frame", "add_gaussian"]

_SQRT2 = np.sqrt(2.0)


@dataclass
class FrameScene:
    """What one frame sees, in pixel coordinates (0-based, x = column)."""

    width: int
    height: int
    psf_sigma_px: float
    star_xy: np.ndarray  # (N, 2)
    star_flux: np.ndarray  # (N,) total DNU
    sat_xy: list[np.ndarray] = field(default_factory=list)  # per object (K, 2) samples
    sat_flux: list[float] = field(default_factory=list)  # per object, total DNU
    background_dnu: float = 5.0
    gradient_dnu: float = 0.0
    gradient_angle_rad: float = 0.0
    spike_angle_rad: float = 0.0
    elongation_angle_rad: float = 0.0
    spikes: bool = True
    saturation_dnu: int = 255
    read_noise_dnu: float = 1.0
    gain_dnu_per_e: float = 1.0
    hot_pixels: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # rows, cols, values
    cosmic_rays: float = 0.0
    jpeg_quality: int | None = None
    transparency: float = 1.0
    sky_factor: float = 1.0


def add_gaussian(canvas: np.ndarray, x: float, y: float, flux: float, sigma: float,
                 radius: int | None = None) -> None:
    """Add a pixel-integrated circular Gaussian of total ``flux`` centred at (x, y)."""
    if flux <= 0:
        return
    h, w = canvas.shape
    r = radius if radius is not None else int(np.ceil(4.5 * sigma)) + 1
    x0, x1 = max(int(np.floor(x)) - r, 0), min(int(np.floor(x)) + r + 2, w)
    y0, y1 = max(int(np.floor(y)) - r, 0), min(int(np.floor(y)) + r + 2, h)
    if x0 >= x1 or y0 >= y1:
        return
    s = _SQRT2 * sigma
    ex = np.diff(erf((np.arange(x0, x1 + 1) - 0.5 - x) / s)) * 0.5
    ey = np.diff(erf((np.arange(y0, y1 + 1) - 0.5 - y) / s)) * 0.5
    canvas[y0:y1, x0:x1] += (flux * ey)[:, None] * ex[None, :]


def _deposit(canvas: np.ndarray, xs: np.ndarray, ys: np.ndarray, values: np.ndarray) -> None:
    """Bilinear deposit of values at sub-pixel points (for thin features: spikes, trails)."""
    h, w = canvas.shape
    ix, iy = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - ix, ys - iy
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                        (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        cx, cy = ix + dx, iy + dy
        ok = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
        np.add.at(canvas, (cy[ok], cx[ok]), (values * wgt)[ok])


def _bright_star(canvas, x, y, flux, scene: FrameScene) -> None:
    """A bright star: elongated core, spider spikes, and a bleed trail if saturated."""
    sigma = scene.psf_sigma_px
    ca, sa = np.cos(scene.elongation_angle_rad), np.sin(scene.elongation_angle_rad)
    off = 0.9 * sigma
    radius = int(np.ceil(6 * sigma)) + 2
    add_gaussian(canvas, x, y, 0.6 * flux, sigma, radius)
    add_gaussian(canvas, x + off * ca, y + off * sa, 0.2 * flux, sigma, radius)
    add_gaussian(canvas, x - off * ca, y - off * sa, 0.2 * flux, sigma, radius)
    peak = flux / (2 * np.pi * sigma**2)
    if scene.spikes:
        length = min(8.0 * np.sqrt(peak / scene.saturation_dnu) * sigma, 120.0)
        s = np.arange(1.5 * sigma, length, 0.5)
        amp = 0.02 * peak * np.exp(-(s / (0.45 * length)))
        for k in range(4):
            ang = scene.spike_angle_rad + k * np.pi / 2
            _deposit(canvas, x + s * np.cos(ang), y + s * np.sin(ang), amp * 0.5)
    if peak > 2 * scene.saturation_dnu:
        half = min(peak / scene.saturation_dnu, 40.0)
        rows = np.arange(-half, half + 0.5, 0.5)
        profile = 0.5 * scene.saturation_dnu * 1.2 * (1 - np.abs(rows) / (half + 1))
        for dx in (-1.0, 0.0, 1.0):
            _deposit(canvas, np.full_like(rows, x + dx), y + rows,
                     profile * (1.0 if dx == 0 else 0.4))


def _cosmic_rays(img: np.ndarray, rng: np.random.Generator, rate: float) -> None:
    h, w = img.shape
    for _ in range(rng.poisson(rate)):
        length = rng.integers(1, 8)
        ang = rng.random() * 2 * np.pi
        x0, y0 = rng.random() * (w - 1), rng.random() * (h - 1)
        t = np.arange(length)
        xs = np.clip(np.round(x0 + t * np.cos(ang)).astype(int), 0, w - 1)
        ys = np.clip(np.round(y0 + t * np.sin(ang)).astype(int), 0, h - 1)
        img[ys, xs] += rng.uniform(80, 255)


def render_frame(scene: FrameScene, rng: np.random.Generator) -> np.ndarray:
    """The uint8 frame of ``scene``: signal, Poisson and read noise, defects, saturation."""
    h, w = scene.height, scene.width
    signal = np.zeros((h, w), np.float64)
    sigma = scene.psf_sigma_px
    sat_peak = scene.saturation_dnu * 2 * np.pi * sigma**2
    for (x, y), flux in zip(scene.star_xy, scene.star_flux * scene.transparency, strict=True):
        if flux > 0.5 * sat_peak:
            _bright_star(signal, x, y, flux, scene)
        else:
            add_gaussian(signal, x, y, flux, sigma)
    for xy, flux in zip(scene.sat_xy, scene.sat_flux, strict=True):
        per = flux * scene.transparency / max(len(xy), 1)
        for x, y in xy:
            add_gaussian(signal, x, y, per, sigma)
    sky = np.full((h, w), scene.background_dnu * scene.sky_factor)
    if scene.gradient_dnu:
        yy, xx = np.mgrid[0:h, 0:w]
        ramp = (np.cos(scene.gradient_angle_rad) * (xx / w - 0.5)
                + np.sin(scene.gradient_angle_rad) * (yy / h - 0.5))
        sky += scene.gradient_dnu * ramp
    expected = np.clip(signal + sky, 0, None) / scene.gain_dnu_per_e
    img = rng.poisson(expected).astype(np.float64) * scene.gain_dnu_per_e
    img += rng.normal(0.0, scene.read_noise_dnu, size=img.shape)
    if scene.hot_pixels is not None:
        rows, cols, values = scene.hot_pixels
        img[rows, cols] += values
    _cosmic_rays(img, rng, scene.cosmic_rays)
    out = np.clip(np.rint(img), 0, scene.saturation_dnu).astype(np.uint8)
    if scene.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(scene.jpeg_quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out
