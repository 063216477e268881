"""Rotation-invariant fallback: triangle (asterism) matching of extracted sources.

Sources are extracted from the image (local maxima of the smoothed image well above the sky,
more than one pixel bright: not a hot pixel); triangles of the brightest sources and of the
brightest predicted reference stars are compared by their sorted side lengths in pixels
(the focal length is known, so the scale is too); each matching pair of triangles votes for a
placement (alpha, dx, dy, parity) of eq. 10, and the placements with the most votes are
returned for the caller to refine and verify like any search result. Triangle orientation
tells the parity, so a mirror-reversed camera is found too.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .search import Hypothesis

__all__ = ["extract_sources", "triangles", "match_asterisms", "Similarity",
           "match_similar_triangles"]


def extract_sources(image: np.ndarray, background: float, noise: float, *,
                    max_sources: int = 30, snr: float = 8.0, sigma_px: float = 1.2,
                    margin: int = 4) -> np.ndarray:
    """Pixel positions (M, 2) of the brightest star-like sources, brightest first."""
    img = np.asarray(image, np.float32)
    g = cv2.GaussianBlur(img, (0, 0), sigma_px)
    thr = background + snr * noise / (2 * np.sqrt(np.pi) * sigma_px) + 2 * noise
    peaks = (g == cv2.dilate(g, np.ones((5, 5), np.uint8))) & (g > thr)
    H, W = img.shape
    peaks[:margin], peaks[-margin:], peaks[:, :margin], peaks[:, -margin:] = (False,) * 4
    ys, xs = np.nonzero(peaks)
    if len(xs) == 0:
        return np.zeros((0, 2))
    above = (img > background + 3 * noise).astype(np.float32)
    count = cv2.boxFilter(above, -1, (3, 3), normalize=False)
    keep = count[ys, xs] >= 3
    xs, ys = xs[keep], ys[keep]
    order = np.argsort(-g[ys, xs], kind="stable")[:max_sources]
    return np.stack([xs[order], ys[order]], axis=1).astype(float)


def triangles(pts: np.ndarray, min_side_px: float = 25.0):
    """All triangles of ``pts``: sorted sides (T, 3), vertex indices ordered opposite the
    shortest, middle and longest side (T, 3), and orientation sign (T,)."""
    idx = np.array(list(combinations(range(len(pts)), 3)), dtype=np.int64).reshape(-1, 3)
    if len(idx) == 0:
        return np.zeros((0, 3)), idx, np.zeros(0)
    P = pts[idx]  # (T, 3, 2)
    opp = np.stack([np.linalg.norm(P[:, 1] - P[:, 2], axis=1),
                    np.linalg.norm(P[:, 0] - P[:, 2], axis=1),
                    np.linalg.norm(P[:, 0] - P[:, 1], axis=1)], axis=1)  # side opposite v_k
    order = np.argsort(opp, axis=1)
    sides = np.take_along_axis(opp, order, axis=1)
    verts = np.take_along_axis(idx, order, axis=1)
    V = pts[verts]
    e1, e2 = V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]
    orient = np.sign(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    ok = (sides[:, 0] >= min_side_px) & (sides[:, 1] - sides[:, 0] > 2.0) & (
        sides[:, 2] - sides[:, 1] > 2.0) & (orient != 0)
    return sides[ok], verts[ok], orient[ok]


def match_asterisms(pred: np.ndarray, sources: np.ndarray, centre, *, tol_px: float = 2.5,
                    max_results: int = 3, bin_deg: float = 1.0,
                    bin_px: float = 10.0) -> list[Hypothesis]:
    """Placements of the predicted star set ``pred`` (N, 2) on ``sources`` (M, 2), by votes."""
    centre = np.asarray(centre, float)
    if len(pred) < 3 or len(sources) < 3:
        return []
    sp, vp, op = triangles(pred)
    ss, vs, os_ = triangles(sources)
    if len(sp) == 0 or len(ss) == 0:
        return []
    tree = cKDTree(ss)
    hits = tree.query_ball_point(sp, tol_px)
    pi = np.repeat(np.arange(len(sp)), [len(h) for h in hits])
    si = np.fromiter((j for h in hits for j in h), dtype=np.int64, count=len(pi))
    if len(pi) == 0:
        return []
    parity = op[pi] * os_[si]  # -1: the image is the reflected pattern
    src = (pred[vp[pi]] - centre) * np.stack([parity, np.ones_like(parity)], -1)[:, None, :]
    dst = sources[vs[si]] - centre
    ms, md = src.mean(axis=1), dst.mean(axis=1)
    s0, d0 = src - ms[:, None], dst - md[:, None]
    dot = (s0 * d0).sum(axis=(1, 2))
    crs = (s0[..., 0] * d0[..., 1] - s0[..., 1] * d0[..., 0]).sum(axis=1)
    alpha = np.arctan2(crs, dot)
    c, s = np.cos(alpha), np.sin(alpha)
    t = md - np.stack([c * ms[:, 0] - s * ms[:, 1], s * ms[:, 0] + c * ms[:, 1]], axis=1)
    # votes in (parity, alpha, dx, dy) bins, counted with their neighbours
    ka = np.floor(np.degrees(alpha) / bin_deg).astype(np.int64)
    kx = np.floor(t[:, 0] / bin_px).astype(np.int64)
    ky = np.floor(t[:, 1] / bin_px).astype(np.int64)
    keys = np.stack([parity.astype(np.int64), ka, kx, ky], axis=1)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    out = []
    for b in np.argsort(-counts, kind="stable")[:max_results]:
        if counts[b] < 2:
            break
        sel = inv.ravel() == b
        a = float(np.angle(np.mean(np.exp(1j * alpha[sel]))))
        out.append(Hypothesis(float(np.median(t[sel, 0])), float(np.median(t[sel, 1])), a,
                              int(uniq[b, 0]), score=float(counts[b])))
    return out


@dataclass(frozen=True)
class Similarity:
    """A placement found by :func:`match_similar_triangles`: ``sources ~ scale * Rot(alpha) *
    P(pred - centre) + centre + (dx, dy)`` with ``P`` the mirror ``x -> -x`` when ``parity``
    is -1, and the (pred row, source row) pairs that it maps within the tolerance."""

    scale: float
    alpha_rad: float
    dx: float
    dy: float
    parity: int
    pairs: np.ndarray  # (K, 2): pred row, source row


def match_similar_triangles(pred: np.ndarray, sources: np.ndarray, centre, *,
                            scale_tol: float = 0.05, shape_tol: float = 0.006,
                            min_side_px: float = 80.0, pair_tol_px: float = 6.0,
                            max_results: int = 3) -> list[Similarity]:
    """Placements of the predicted stars ``pred`` (N, 2) on ``sources`` (M, 2) with the roll,
    the parity and the scale free (the scale within ``1 +/- scale_tol``): for a sparse field,
    where a few bright stars are all there is, and for a focal length known only from the
    lens data.

    Triangles are compared by their shape (the two shorter sides over the longest, which no
    rotation, shift or scale changes); each pair of alike triangles gives a similarity
    (eq. 10 with a scale), and similarities that agree (1 deg, 1 %, 12 px bins) vote
    together. The best few are applied to every predicted star and kept with the pairs they
    map to within ``pair_tol_px``, most pairs first: at least four (three are any triangle).
    """
    centre = np.asarray(centre, float)
    pred, sources = np.asarray(pred, float), np.asarray(sources, float)
    if len(pred) < 4 or len(sources) < 4:
        return []
    sp, vp, op = triangles(pred, min_side_px)
    ss, vs, os_ = triangles(sources, min_side_px)
    if len(sp) == 0 or len(ss) == 0:
        return []
    shape_s = ss[:, :2] / ss[:, 2:]
    hits = cKDTree(shape_s).query_ball_point(sp[:, :2] / sp[:, 2:], shape_tol)
    pi = np.repeat(np.arange(len(sp)), [len(h) for h in hits])
    si = np.fromiter((j for h in hits for j in h), dtype=np.int64, count=len(pi))
    scale = ss[si, 2] / sp[pi, 2]
    ok = np.abs(np.log(scale)) <= np.log1p(scale_tol)
    pi, si, scale = pi[ok], si[ok], scale[ok]
    if len(pi) == 0:
        return []
    parity = op[pi] * os_[si]
    src = (pred[vp[pi]] - centre) * np.stack([parity, np.ones_like(parity)], -1)[:, None, :]
    dst = sources[vs[si]] - centre
    ms, md = src.mean(axis=1), dst.mean(axis=1)
    s0, d0 = src - ms[:, None], dst - md[:, None]
    alpha = np.arctan2((s0[..., 0] * d0[..., 1] - s0[..., 1] * d0[..., 0]).sum(axis=1),
                       (s0 * d0).sum(axis=(1, 2)))
    c, s = np.cos(alpha), np.sin(alpha)
    t = md - scale[:, None] * np.stack([c * ms[:, 0] - s * ms[:, 1],
                                        s * ms[:, 0] + c * ms[:, 1]], axis=1)
    keys = np.stack([parity.astype(np.int64), np.floor(np.degrees(alpha)).astype(np.int64),
                     np.floor(np.log(scale) / 0.01).astype(np.int64),
                     np.floor(t[:, 0] / 12.0).astype(np.int64),
                     np.floor(t[:, 1] / 12.0).astype(np.int64)], axis=1)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    tree = cKDTree(sources)
    out = []
    for b in np.argsort(-counts, kind="stable")[:4 * max_results]:
        sel = inv == b
        k = float(np.exp(np.median(np.log(scale[sel]))))
        a = float(np.angle(np.mean(np.exp(1j * alpha[sel]))))
        dx, dy = float(np.median(t[sel, 0])), float(np.median(t[sel, 1]))
        par = int(uniq[b, 0])
        q = (pred - centre) * np.array([par, 1.0])
        mapped = k * q @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        mapped += centre + np.array([dx, dy])
        d, j = tree.query(mapped, distance_upper_bound=pair_tol_px)
        rows = np.flatnonzero(np.isfinite(d))
        # one source, one star: the nearest star keeps a source two stars fall on
        rows = rows[np.argsort(d[rows], kind="stable")]
        _, first = np.unique(j[rows], return_index=True)
        rows = np.sort(rows[first])
        if len(rows) >= 4:
            out.append(Similarity(k, a, dx, dy, par, np.stack([rows, j[rows]], axis=1)))
    out.sort(key=lambda h: -len(h.pairs))
    return out[:max_results]
