"""The search for (dx, dy, alpha) that maximises eq. 11 (paper Sec. 4.4), made fast.

The predicted star set ``p`` (pixels, through a nominal or predicted camera) is moved as a
whole by eq. 10, here about a fixed centre ``c`` (the image centre, so that (dx, dy) is the
pointing error and alpha the roll whatever stars are in view), and optionally reflected first
(a mirror-reversed camera, ``parity = -1``)::

    x'_i = Rot(alpha) S (p_i - c) + c + (dx, dy),     S = diag(parity, 1)

and scored by eq. 11, ``M = sum_i log I(x'_i)``. We maximise the same kind of objective,
``sum_i L(x'_i)`` with ``L = log(1 + max(I - b, 0) / (kappa sigma))``: b the median sky of
the level, sigma the frame's sky noise, kappa = :data:`CONTRAST_UNIT_SIGMA`. On the paper's
frames (sky ~5 DNU, noise ~2.5) this is eq. 11's ``log(I / b)`` less a constant (the sky and
kappa sigma are about equal), but unlike it, it does not change with a constant added to the
image (a camera's black level, a bright sky) nor with the gain: a star counts by how many
noise sigmas it stands above its sky. Positions off the image count as sky, 0. On a smoothed
image pyramid:

* at the coarsest level (block means of k x k pixels, Gaussian-smoothed), every angle of the
  range at a step that moves the farthest star by under one level pixel, and for each angle
  the whole (dx, dy) window at once: ``C(d) = sum_i L(q_i + d)`` is a cross-correlation of L
  with the star pattern, computed either by gathering the stars' windows (sparse, cheap for
  tens of stars) or by FFT (cheap for many stars); both give the same numbers;
* the best few distinct peaks are followed down the pyramid with finer angle steps in small
  windows, and ranked by their full-resolution score.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import cv2
import numpy as np
import scipy.fft as sfft
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["Hypothesis", "Pyramid", "SearchSpace", "search", "score_hypothesis",
           "correlate_sparse", "correlate_fft", "coarse_factor", "CONTRAST_UNIT_SIGMA"]

#: The unit of the log contrast L, in sky noise sigmas: a pixel this many sigmas above its sky
#: scores log 2.
CONTRAST_UNIT_SIGMA = 2.0


@dataclass(frozen=True)
class Hypothesis:
    """A placement of the star set (eq. 10 about ``centre``) and its eq. 11 score."""

    dx: float
    dy: float
    alpha_rad: float
    parity: int = 1
    score: float = float("nan")  # sum of L over the stars, at the level it was found
    level: int = 1
    n_in: int = 0  # stars placed inside the image

    def apply(self, pts: np.ndarray, centre) -> np.ndarray:
        """Move points (N, 2) by this hypothesis."""
        q = (np.asarray(pts, float) - centre) * np.array([self.parity, 1.0])
        c, s = np.cos(self.alpha_rad), np.sin(self.alpha_rad)
        return q @ np.array([[c, s], [-s, c]]) + np.asarray(centre) + (self.dx, self.dy)

    @property
    def mean_score(self) -> float:
        return self.score / self.n_in if self.n_in else 0.0


@dataclass(frozen=True)
class SearchSpace:
    """Where to search: shifts within +/- ``shift_px`` of ``(dx0, dy0)``, angles within
    +/- ``angle_half_rad`` of ``alpha0`` (pi: the full circle), the given parities."""

    shift_px: float
    angle_half_rad: float = np.pi
    dx0: float = 0.0
    dy0: float = 0.0
    alpha0: float = 0.0
    parities: tuple[int, ...] = (1,)


def coarse_factor(width: int, height: int, target: int = 100) -> int:
    """The coarsest pyramid factor: a power of 2 leaving about ``target`` px on the short side."""
    return int(2 ** max(0, round(np.log2(min(width, height) / target))))


class Pyramid:
    """Log-contrast images ``L_k`` of an image at block-mean factors ``k`` (1 = full size).

    Level ``k`` pixel ``(j, i)`` is the mean of full-size pixels ``[jk, jk+k) x [ik, ik+k)``,
    smoothed by a Gaussian of ``blur_px`` level pixels, so full-size x maps to
    ``(x - (k - 1) / 2) / k``.
    """

    def __init__(self, image: np.ndarray, factors: tuple[int, ...], blur_px: float = 1.0,
                 blur_full_px: float = 1.0, noise: float | None = None):
        if noise is None:
            from .refine import image_noise

            noise = image_noise(np.asarray(image))[1]
        self.unit = max(CONTRAST_UNIT_SIGMA * float(noise), 1e-6)
        self._raw = np.asarray(image)
        self.height, self.width = self._raw.shape
        self.factors = tuple(sorted(set(factors) | {1}))
        self.blur_px, self.blur_full_px = blur_px, blur_full_px
        self.levels: dict[int, np.ndarray] = {}
        self._means: dict[int, np.ndarray] = {}
        self._padded: dict[int, np.ndarray] = {}

    @functools.cached_property
    def image(self) -> np.ndarray:
        """The full-size image as float32 (made on first use: the levels of a frame whose
        finest factor is 2 are made from its integer pixels)."""
        return np.asarray(self._raw, np.float32)

    def padded(self, k: int, P: int) -> np.ndarray:
        """Level k padded with at least P zeros on every side (kept: the searches of a frame
        correlate the same levels many times)."""
        have = self._padded.get(k)
        if have is None or (have.shape[0] - self[k].shape[0]) // 2 < P:
            have = self._padded[k] = _pad(self[k], max(P, 32))
        return have

    def block_means(self, k: int) -> np.ndarray:
        """Means of the k x k blocks (before smoothing), made from those of the next finer
        factor of the pyramid that divides k (a mean of block means is the block mean), so
        that only the finest level reads the full image."""
        if k == 1:
            return self.image
        if k not in self._means:
            h, w = (self.height // k) * k, (self.width // k) * k
            src = max((j for j in self.factors if j < k and k % j == 0), default=1)
            if k == 2 and self._raw.dtype in (np.uint8, np.uint16):
                self._means[k] = _integer_means_2x2(self._raw[:h, :w])
                return self._means[k]
            img = self.block_means(src)
            self._means[k] = cv2.resize(img[:h // src, :w // src], (w // k, h // k),
                                        interpolation=cv2.INTER_AREA)
        return self._means[k]

    def __getitem__(self, k: int) -> np.ndarray:
        """Level ``k``, computed on first use (a warm search never needs the coarsest)."""
        if k not in self.levels:
            s = self.blur_full_px if k == 1 else self.blur_px
            g = self.image if k == 1 else self.block_means(k)
            # the blurred level is a fresh array: the log contrast is made in it
            self.levels[k] = (_log_contrast(cv2.GaussianBlur(g, (0, 0), s), self.unit, True)
                              if s > 0 else _log_contrast(g, self.unit))
        return self.levels[k]


def _integer_means_2x2(img: np.ndarray) -> np.ndarray:
    """Means of the 2 x 2 blocks of an 8- or 16-bit image (even height and width) as float32:
    the block sums are exact integers and a quarter of one is exact, so these are the very
    numbers the area resize of the float32 image gives, without making that image."""
    if img.dtype == np.uint8:
        # the rows' pairs summed by OpenCV, then the columns' pairs of those 16-bit sums
        rows = cv2.add(img[0::2], img[1::2], dtype=cv2.CV_16U)
        pairs = rows.view(np.uint32)  # two neighbouring 16-bit sums, added below
        sums = pairs & 0xFFFF
        sums += pairs >> 16
    else:
        wide = img.astype(np.uint32)
        sums = wide[:, 0::2] + wide[:, 1::2]
        sums = sums[0::2] + sums[1::2]
    out = sums.astype(np.float32)
    out *= np.float32(0.25)
    return out


def _log_contrast(g: np.ndarray, unit: float, in_place: bool = False) -> np.ndarray:
    """``L = log(1 + max(g - b, 0) / unit)``, b the sky: the median of a grid of about
    100 x 100 pixels (its error, ~1 % of the sky noise, is far under what moves the search).
    ``in_place``: made in ``g`` (a float32 array of the caller's own)."""
    b = float(np.median(g[:: max(1, g.shape[0] // 100), :: max(1, g.shape[1] // 100)]))
    out = np.maximum(g, np.float32(b), out=g if in_place else None)
    out -= np.float32(b - unit)
    out *= np.float32(1.0 / unit)
    return cv2.log(out, dst=out)


def _level_xy(xy: np.ndarray, k: int) -> np.ndarray:
    return (xy - (k - 1) / 2.0) / k


def _pad(L: np.ndarray, P: int) -> np.ndarray:
    Lp = np.zeros((L.shape[0] + 2 * P, L.shape[1] + 2 * P), np.float32)
    Lp[P:P + L.shape[0], P:P + L.shape[1]] = L
    return Lp


def correlate_sparse(L: np.ndarray, pos: np.ndarray, w: int,
                     padded: np.ndarray | None = None) -> np.ndarray:
    """``C[a, j, i] = sum_n L[pos[a, n, 1] + j - w, pos[a, n, 0] + i - w]`` (0 off the image).

    ``pos`` (A, N, 2) integer (x, y) level positions. Returns (A, 2w+1, 2w+1) float32.
    ``padded``: L already padded with ``2w + 1`` zeros on every side (or more: ``_pad``).
    """
    P = 2 * w + 1
    Lp = _pad(L, P) if padded is None else padded
    extra = (Lp.shape[0] - L.shape[0]) // 2 - P  # a wider padding than needed
    if extra:
        Lp = Lp[extra:Lp.shape[0] - extra, extra:Lp.shape[1] - extra]
    win = sliding_window_view(Lp, (2 * w + 1, 2 * w + 1))
    iy = np.clip(pos[..., 1] - w + P, 0, win.shape[0] - 1)
    ix = np.clip(pos[..., 0] - w + P, 0, win.shape[1] - 1)
    A, N = pos.shape[:2]
    out = np.empty((A, 2 * w + 1, 2 * w + 1), np.float32)
    # chunks of angles whose gathered windows (~1 MB) stay in cache: 2x faster than 16 MB
    chunk = max(1, int(250_000 // max(N * (2 * w + 1) ** 2, 1)))
    for a0 in range(0, A, chunk):
        out[a0:a0 + chunk] = win[iy[a0:a0 + chunk], ix[a0:a0 + chunk]].sum(axis=1)
    return out


def correlate_fft(L: np.ndarray, pos: np.ndarray, w: int) -> np.ndarray:
    """The same as :func:`correlate_sparse`, by FFT cross-correlation (one per angle)."""
    P = 2 * w + 1
    H, W = L.shape
    shape = (sfft.next_fast_len(H + 2 * P, real=True), sfft.next_fast_len(W + 2 * P, real=True))
    Lp = np.zeros(shape, np.float32)
    Lp[P:P + H, P:P + W] = L
    FL = sfft.rfft2(Lp)
    A, N = pos.shape[:2]
    out = np.empty((A, 2 * w + 1, 2 * w + 1), np.float32)
    ys = np.arange(-w, w + 1) % shape[0]
    xs = np.arange(-w, w + 1) % shape[1]
    for a0 in range(0, A, 16):
        p = pos[a0:a0 + 16]
        T = np.zeros((len(p),) + shape, np.float32)
        py, px = p[..., 1] + P, p[..., 0] + P
        ok = (py >= P - w) & (py < P + H + w) & (px >= P - w) & (px < P + W + w)
        aa = np.broadcast_to(np.arange(len(p))[:, None], py.shape)
        np.add.at(T, (aa[ok], py[ok], px[ok]), 1.0)
        corr = sfft.irfft2(FL[None] * np.conj(sfft.rfft2(T, workers=2)), s=shape, workers=2)
        out[a0:a0 + 16] = corr[:, ys][:, :, xs]
    return out


def _correlate(L, pos, w, method, padded=None):
    """``padded``: a function giving L padded for the sparse gather (made only if used)."""
    if method == "auto":
        N = pos.shape[1]
        sparse_cost = N * (2 * w + 1) ** 2
        P = 2 * w + 1
        n = (L.shape[0] + 2 * P) * (L.shape[1] + 2 * P)
        # measured (tests/test_starmatch_bench.py): the gather wins below ~500 stars
        method = "sparse" if sparse_cost < 1.2 * n * np.log2(n) else "fft"
    if method == "sparse":
        return correlate_sparse(L, pos, w, padded() if padded else None)
    return correlate_fft(L, pos, w)


def _angles(half: float, step: float, alpha0: float) -> np.ndarray:
    if half >= np.pi - 1e-12:
        n = int(np.ceil(2 * np.pi / step))
        return alpha0 + np.arange(n) * (2 * np.pi / n)
    n = int(np.ceil(half / step))
    return alpha0 + np.arange(-n, n + 1) * (half / max(n, 1))


def _volume(pyr, k, q, centre, angles, d0, w, method):
    """Scores (A, 2w+1, 2w+1) of angles x shifts d0 + k (i - w, j - w) at level k."""
    L = pyr[k]
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x = c * q[:, 0] - s * q[:, 1] + centre[0] + d0[0]
    y = s * q[:, 0] + c * q[:, 1] + centre[1] + d0[1]
    pos = np.rint(np.stack([_level_xy(x, k), _level_xy(y, k)], axis=-1)).astype(np.int64)
    return _correlate(L, pos, w, method, lambda: pyr.padded(k, 2 * w + 1))


def _pick_peaks(vol, angles, max_peaks, min_sep_angle, min_sep_px):
    """Greedy distinct maxima of a score volume: [(score, a, j, i)]."""
    flat = vol.reshape(-1)
    m = min(flat.size, max(2000, 50 * max_peaks))
    idx = np.argpartition(flat, -m)[-m:]
    idx = idx[np.argsort(flat[idx])[::-1]]
    A, J, I = vol.shape
    picked, apart = [], {}
    for f in idx:
        a, rem = divmod(int(f), J * I)
        j, i = divmod(rem, I)
        ok = True
        for _, a2, j2, i2 in picked:
            # the shifts first; the angles' difference (on the circle) only for near ones,
            # once per pair of angles (the candidates near a peak share a few angles)
            if abs(j - j2) < min_sep_px and abs(i - i2) < min_sep_px:
                da = apart.get((a, a2))
                if da is None:
                    da = apart[a, a2] = abs(np.angle(np.exp(1j * (angles[a] - angles[a2]))))
                if da < min_sep_angle:
                    ok = False
                    break
        if ok:
            picked.append((float(flat[f]), a, j, i))
            if len(picked) >= max_peaks:
                break
    return picked


def _n_in(xy, width, height, margin=0.0):
    return int(np.count_nonzero((xy[:, 0] >= -0.5 + margin) & (xy[:, 0] < width - 0.5 - margin)
                                & (xy[:, 1] >= -0.5 + margin)
                                & (xy[:, 1] < height - 0.5 - margin)))


def score_hypothesis(pyr: Pyramid, pts: np.ndarray, centre, hyp: Hypothesis,
                     k: int = 1) -> Hypothesis:
    """Eq. 11 of one hypothesis at level ``k`` (nearest level pixel)."""
    xy = hyp.apply(pts, centre)
    L = pyr[k]
    pos = np.rint(_level_xy(xy, k)).astype(np.int64)
    ok = (pos[:, 0] >= 0) & (pos[:, 0] < L.shape[1]) & (pos[:, 1] >= 0) & (pos[:, 1] < L.shape[0])
    score = float(L[pos[ok, 1], pos[ok, 0]].sum())
    return replace(hyp, score=score, level=k, n_in=_n_in(xy, pyr.width, pyr.height))


def search(pyr: Pyramid, pts: np.ndarray, centre, space: SearchSpace, *,
           factors: tuple[int, ...], max_peaks: int = 6, step_level_px: float = 1.0,
           method: str = "auto") -> list[Hypothesis]:
    """Best hypotheses in ``space``, best first (full-resolution score).

    ``factors`` are the pyramid levels to use, coarsest first, ending at 1. The angle step at
    level k moves the farthest relevant star by ``step_level_px`` level pixels.
    """
    pts = np.asarray(pts, float)
    centre = np.asarray(centre, float)
    if len(pts) == 0:
        return []
    half_diag = 0.5 * np.hypot(pyr.width, pyr.height)
    reach = half_diag + space.shift_px * np.sqrt(2) + np.hypot(space.dx0, space.dy0)
    rel = pts - centre
    near = np.hypot(rel[:, 0], rel[:, 1]) <= reach
    if not np.any(near):
        return []
    rel = rel[near]
    # the angle step is set for a star at the image corner (farther stars are in view only
    # at large offsets, and then the finer levels catch up)
    r_eff = max(min(float(np.max(np.hypot(rel[:, 0], rel[:, 1]))), half_diag), 1.0)
    factors = tuple(factors)
    results = []
    for parity in space.parities:
        q = rel * np.array([parity, 1.0])
        k = factors[0]
        step = step_level_px * k / r_eff
        angles = _angles(space.angle_half_rad, step, space.alpha0)
        w = int(np.ceil(space.shift_px / k)) + 1
        d0 = np.array([space.dx0, space.dy0])
        vol = _volume(pyr, k, q, centre, angles, d0, w, method)
        sep = max(3, int(np.ceil(8.0 / k)))
        peaks = _pick_peaks(vol, angles, max_peaks, 3 * step, sep)
        for _, a, j, i in peaks:
            hyp_a, hyp_d = angles[a], d0 + k * np.array([i - w, j - w])
            prev_k, prev_step = k, step
            for k2 in factors[1:]:
                step2 = step_level_px * k2 / r_eff
                angles2 = _angles(2.0 * prev_step, step2, hyp_a)
                w2 = int(np.ceil(1.5 * prev_k / k2)) + 1
                vol2 = _volume(pyr, k2, q, centre, angles2, hyp_d, w2, method)
                a2, j2, i2 = np.unravel_index(int(np.argmax(vol2)), vol2.shape)
                hyp_a, hyp_d = angles2[a2], hyp_d + k2 * np.array([i2 - w2, j2 - w2])
                prev_k, prev_step = k2, step2
            hyp = Hypothesis(float(hyp_d[0]), float(hyp_d[1]),
                             float(np.angle(np.exp(1j * hyp_a))), parity)
            results.append(score_hypothesis(pyr, pts[near], centre, hyp, factors[-1]))
    results.sort(key=lambda h: -h.score)
    return results
