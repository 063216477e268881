"""Shapes of pixel groups for the saturated-star filter (:mod:`.saturation`): each component's
principal axis, each saturated group's core pixel, the background's maximum about a pixel."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .detect import disc

__all__ = ["background_max", "component_moments", "densest_pixels"]


def component_moments(xs, ys, g, G):
    """Per component: pixel mean, principal axis angle, and elongated (major second moment
    over four times the minor)."""
    n = np.maximum(np.bincount(g, minlength=G), 1).astype(float)  # labels may have gaps
    mx = np.bincount(g, xs, G) / n
    my = np.bincount(g, ys, G) / n
    dx, dy = xs - mx[g], ys - my[g]
    cxx = np.bincount(g, dx * dx, G) / n
    cyy = np.bincount(g, dy * dy, G) / n
    cxy = np.bincount(g, dx * dy, G) / n
    theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    half = 0.5 * (cxx + cyy)
    rad = np.sqrt((0.5 * (cxx - cyy)) ** 2 + cxy ** 2)
    elongated = (half + rad) > 4.0 * np.clip(half - rad, 0, None)
    return mx, my, theta, elongated


def densest_pixels(xs: np.ndarray, ys: np.ndarray, group: np.ndarray, K: int) -> np.ndarray:
    """Per group: the index of its pixel with the most saturated pixels within 2 px (the
    core of a star; the first such pixel in row-major order on ties)."""
    dens = _neighbours_within_2px(np.asarray(xs), np.asarray(ys))
    order = np.lexsort((np.arange(len(xs)), -dens, group))  # by group, densest first
    first = np.ones(len(order), bool)
    first[1:] = group[order][1:] != group[order][:-1]
    out = np.zeros(K, np.int64)
    out[group[order][first]] = order[first]
    return out


def _neighbours_within_2px(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Per pixel: how many of the pixels (itself included) lie within 2 px of it. Integer
    pixels: the 13 offsets of a radius-2 disc looked up in the sorted pixel keys (a tenth of
    the k-d tree's time); other coordinates: the tree."""
    if not (np.issubdtype(xs.dtype, np.integer) and np.issubdtype(ys.dtype, np.integer)) \
            or len(xs) == 0:
        pts = np.column_stack([xs, ys]).astype(float)
        return cKDTree(pts).query_ball_point(pts, 2.0, return_length=True).astype(np.int64)
    xs, ys = xs.astype(np.int64), ys.astype(np.int64)
    x0, y0 = int(xs.min()), int(ys.min())
    width = int(xs.max()) - x0 + 5
    key = np.sort((ys - y0 + 2) * width + (xs - x0 + 2))
    mine = (ys - y0 + 2) * width + (xs - x0 + 2)
    dens = np.zeros(len(xs), np.int64)
    dy, dx = np.nonzero(disc(2))
    for off in ((dy - 2) * width + (dx - 2)).tolist():
        dens += np.searchsorted(key, mine + off, "right") - np.searchsorted(key, mine + off)
    return dens


def background_max(bg: np.ndarray, xs: np.ndarray, ys: np.ndarray, radius: int) -> np.ndarray:
    """The background's largest value within ``radius`` px of each pixel (xs, ys), float."""
    h, w = bg.shape
    dy, dx = np.nonzero(disc(int(radius)))
    yy = np.clip(np.asarray(ys)[:, None] + (dy - radius)[None, :], 0, h - 1)
    xx = np.clip(np.asarray(xs)[:, None] + (dx - radius)[None, :], 0, w - 1)
    if len(xs) == 0:
        return np.full(0, -np.inf)
    return bg[yy, xx].astype(np.float64).max(axis=1)  # one gather: every pixel and offset
