"""One side of a pair, end to end: background, difference rule, blobs (Sec. 5 and Sec. 8).

Two backgrounds for the same difference analysis:

- stereo (Sec. 5): the other station's simultaneous frame, warped onto this one by the star
  transform (:func:`stereo_background`);
- running average (Sec. 8, Table 3 last column): this station's own earlier frames, each
  warped onto this one by its own star transform and averaged (:func:`running_background`);
  a single station can detect with it, and both can be compared on the same night.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import pandas as pd

from .background import smoothed_warp
from .blobs import BLOB_COLUMNS, group_fragments, label_pixels, measure_objects
from .config import DifferenceConfig
from .detect import (
    AffineRegion,
    MaskRegion,
    candidate_pixels,
    disc,
    gaussian_background,
    kernel_radius,
    levels_for,
    saturation_level,
)
from .saturation import find_saturated

__all__ = ["SideResult", "detect_side", "stereo_background", "running_background",
           "empty_objects"]


@dataclass
class SideResult:
    """The objects found on one side, and what the report needs to show how."""

    objects: pd.DataFrame
    n_pixels: int  # candidate pixels (eq. 21) inside the usable region
    valid_fraction: float  # of the frame with a background counterpart
    images: dict = field(default_factory=dict)  # only with keep_images


def empty_objects() -> pd.DataFrame:
    """A side's objects when there are none (a copy of one made once: making an empty
    DataFrame of 22 columns takes 0.4 ms, most sides have no object)."""
    return _EMPTY_OBJECTS.copy()


_EMPTY_OBJECTS = pd.DataFrame(columns=BLOB_COLUMNS)


def stereo_background(other: np.ndarray, matrix: np.ndarray, fg_shape: tuple[int, int],
                      params: DifferenceConfig) -> tuple[np.ndarray, AffineRegion]:
    """I_B of eq. 15 from the other station's frame, and where it is defined.

    ``matrix`` maps this frame's pixels to ``other``'s (the star transform).
    """
    k = kernel_radius(params.background_sigma_px, other.dtype)
    return (smoothed_warp(other, matrix, fg_shape, params.background_sigma_px),
            AffineRegion(matrix, other.shape, fg_shape, k + 1.0, params.dilate_radius_px))


def running_background(history: list[tuple[np.ndarray, np.ndarray, float]],
                       fg_shape: tuple[int, int], fg_dtype, params: DifferenceConfig,
                       combine: str = "mean") -> tuple[np.ndarray, MaskRegion]:
    """I_B from earlier frames of the same station: ``[(image, matrix, weight), ...]``.

    Each earlier frame is warped onto this one (``matrix`` maps this frame's pixels to the
    earlier frame's) and they are combined per pixel, over the frames that cover it:
    ``"mean"`` weighted by ``weight`` (the running average of Sec. 8, an exponentially
    decaying weight makes it the recursive ``B <- (1 - a) B + a I``), or ``"median"``
    (ignores a satellite that crossed only some of them). Then smoothed as in eq. 15; pixels
    no earlier frame covers (or within the smoothing kernel of them) have no background
    (:func:`~algorithms.diffim.detect.no_data_value` there).
    """
    if combine not in ("mean", "median"):
        raise ValueError(f"history combine {combine!r}: use mean or median")
    h, w = fg_shape
    warped, cover, weights = [], [], []
    ones = None
    for image, matrix, weight in history:
        m = np.asarray(matrix, np.float64)
        warped.append(cv2.warpAffine(image.astype(np.float32), m, (w, h),
                                     flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_REPLICATE))
        if ones is None or ones.shape != image.shape:
            ones = np.ones(image.shape, np.uint8)
        cover.append(cv2.warpAffine(ones, m, (w, h), flags=cv2.INTER_NEAREST
                                    | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                                    borderValue=0) > 0)
        weights.append(float(weight))
    if not warped:
        raise ValueError("no earlier frames")
    stack = np.stack(warped)
    cov = np.stack(cover)
    valid = cov.any(axis=0)
    if combine == "mean":
        wts = np.asarray(weights, np.float32)[:, None, None] * cov
        wsum = wts.sum(axis=0)
        bg = (stack * wts).sum(axis=0) / np.where(wsum > 0, wsum, 1.0)
    else:
        masked = np.where(cov, stack, np.nan)
        bg = np.nanmedian(masked, axis=0) if len(history) > 1 else masked[0]
        bg = np.where(valid, bg, 0.0).astype(np.float32)
    if np.dtype(fg_dtype) == np.uint8:
        bg = np.where(valid, np.clip(np.rint(bg), 0, 255), 255).astype(np.uint8)
    else:
        bg = np.where(valid, bg, np.inf).astype(np.float32)
    margin = kernel_radius(params.background_sigma_px, bg.dtype) + 1  # the blur spreads it
    inner = cv2.erode(np.pad(valid.astype(np.uint8), 1), disc(margin))[1:-1, 1:-1] > 0
    return (gaussian_background(bg, params.background_sigma_px),
            MaskRegion(inner, params.dilate_radius_px))


def detect_side(fg: np.ndarray, bg: np.ndarray, region, params: DifferenceConfig, *,
                min_pixels: int = 10, merge_distance_px: float = 12.0,
                edge_reach_px: float = 1.5, keep_images: bool = False) -> SideResult:
    """Eq. 16-21 on one foreground/background, then components, merging and measurement.

    ``region`` (an :class:`AffineRegion` or :class:`MaskRegion`) says which foreground pixels
    have a background counterpart; the others are never candidates. With
    ``params.saturation_rescue``, the
    radial components that are parts of a streak passing near a saturated star (and the
    fragments cut off it) are kept as *tentative* objects (``tentative`` column), for the
    stereo match to confirm (:meth:`~.saturation.SaturatedStars.rescue`); without, they are
    dropped with the stars' artifacts.
    """
    levels = levels_for(fg, bg, params)
    xs, ys, d = candidate_pixels(fg, bg, levels, params, region.window())
    keep = region.contains(xs, ys)
    sat = find_saturated(fg, saturation_level(fg, params), params, bg, levels.fg_offset,
                         levels.bg_offset)
    if sat is not None:
        keep &= ~sat.near_core(xs, ys)
    xs, ys, d = xs[keep], ys[keep], d[keep]
    images = {}
    if keep_images:
        images = {"foreground": fg, "background": bg, "candidates": (xs.copy(), ys.copy())}
    labels = label_pixels(xs, ys)
    if sat is not None and len(labels):
        spike = sat.spike_pixels(xs, ys, labels, d)
        if spike.any():  # a streak joined to a star's spike: the spike goes, the rest stays
            xs, ys, d = xs[~spike], ys[~spike], d[~spike]
            labels = label_pixels(xs, ys)
    big = np.bincount(labels, minlength=1)[labels] >= min_pixels if len(labels) else labels > 0
    tentative = np.zeros(len(xs), bool)
    links: list = []
    if sat is not None and big.any():
        star_of = np.full(int(labels.max()) + 1, -1, np.int64)
        got = sat.radial_stars(xs[big], ys[big], labels[big], d[big])
        star_of[:len(got)] = got
        art = big & (star_of[labels] >= 0)
        if params.saturation_rescue:
            tentative, links = sat.rescue(xs, ys, labels, d, big, star_of, merge_distance_px,
                                          params.saturation_fragment_px,
                                          params.saturation_radial_tol_px)
        keep_px = (big & ~art) | tentative
    else:
        keep_px = big
    xs, ys, d, labels = xs[keep_px], ys[keep_px], d[keep_px], labels[keep_px]
    tentative = tentative[keep_px]
    if keep_images:
        images["kept"] = (xs.copy(), ys.copy())
        images["tentative"] = (xs[tentative].copy(), ys[tentative].copy())
    if len(xs) == 0:
        return SideResult(empty_objects(), int(keep.sum()), region.fraction(), images)
    obj = group_fragments(xs, ys, labels, merge_distance_px, links)
    near = region.boundary_distance(xs, ys) <= edge_reach_px
    table = measure_objects(xs, ys, d, obj, labels, near, tentative)
    return SideResult(table, int(keep.sum()), region.fraction(), images)
