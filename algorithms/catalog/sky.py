"""Sky regions of a catalog query: the box and cone tests, where to look for their stars
(declination and RA ranges, RA wrapping at 0/360, all RA at a pole), proper motion to an epoch
and the crowded stars the paper drops (Sec. 4.2). Pure functions on arrays of degrees."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from geometry import radec_to_unit, unit_to_radec

__all__ = ["MAS_PER_DEG", "apply_proper_motion", "box_bounds", "cone_bounds", "crowded_mask",
           "drop_crowded", "in_box"]

MAS_PER_DEG = 3.6e6
_MAS_TO_RAD = math.radians(1.0 / MAS_PER_DEG)


def in_box(ra_deg, dec_deg, ra0_deg: float, dec0_deg: float, width_deg: float,
           height_deg: float) -> np.ndarray:
    """Whether stars lie in the box centred on (ra0, dec0), sizes measured on the sky.

    A star is in when ``|dec - dec0| <= height / 2`` and ``|ra - ra0| cos(dec) <= width / 2``
    (RA difference wrapped to +/-180 deg): the box is ``width`` wide on the sky at every
    declination, so its RA extent grows as 1 / cos(dec) towards the poles, like a camera
    field's. Near a pole use a cone instead: the box is clipped at +/-90 deg.
    """
    dec = np.asarray(dec_deg, dtype=float)
    dra = np.abs((np.asarray(ra_deg, dtype=float) - ra0_deg + 180.0) % 360.0 - 180.0)
    return (np.abs(dec - dec0_deg) <= height_deg / 2.0) & (
        dra * np.cos(np.radians(dec)) <= width_deg / 2.0)


def apply_proper_motion(ra_deg, dec_deg, pm_ra_cosdec_mas_yr, pm_dec_mas_yr, dt_yr
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Move catalog positions by their proper motion over ``dt_yr`` Julian years.

    Linear motion in the tangent plane: ``u' = u + dt (pm_ra* e_ra + pm_dec e_dec)``,
    renormalised, with ``pm_ra*`` = pm in RA * cos(dec). No parallax, no radial velocity: the
    error grows as (pm dt)^2, under 0.2 arcsec for 10 arcsec/yr over 30 years and far less for
    Tycho-2 stars of magnitude 9-12. The tangent-plane form stays valid at the poles, where the
    plain ``ra += pm_ra* dt / cos(dec)`` does not. Stars with a NaN proper motion keep their
    position.
    """
    ra = np.radians(np.asarray(ra_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    pmr = np.asarray(pm_ra_cosdec_mas_yr, dtype=float)
    pmd = np.asarray(pm_dec_mas_yr, dtype=float)
    has_pm = np.isfinite(pmr) & np.isfinite(pmd)
    step = np.broadcast_to(np.asarray(dt_yr, dtype=float), ra.shape) * _MAS_TO_RAD
    sr, cr, sd, cd = np.sin(ra), np.cos(ra), np.sin(dec), np.cos(dec)
    e_ra = np.stack([-sr, cr, np.zeros_like(ra)], axis=-1)
    e_dec = np.stack([-sd * cr, -sd * sr, cd], axis=-1)
    disp = (np.where(has_pm, pmr, 0.0)[..., None] * e_ra
            + np.where(has_pm, pmd, 0.0)[..., None] * e_dec) * step[..., None]
    new_ra, new_dec = unit_to_radec(radec_to_unit(ra, dec) + disp)
    return (np.where(has_pm, np.degrees(new_ra), np.asarray(ra_deg, dtype=float)),
            np.where(has_pm, np.degrees(new_dec), np.asarray(dec_deg, dtype=float)))


def crowded_mask(ra_deg, dec_deg, min_sep_arcsec: float) -> np.ndarray:
    """True for every star that has a neighbour within ``min_sep_arcsec`` (both members)."""
    ra = np.radians(np.asarray(ra_deg, dtype=float))
    dec = np.radians(np.asarray(dec_deg, dtype=float))
    crowded = np.zeros(ra.size, dtype=bool)
    if ra.size < 2 or min_sep_arcsec <= 0:
        return crowded
    chord = 2.0 * math.sin(math.radians(min_sep_arcsec / 3600.0) / 2.0)
    pairs = cKDTree(radec_to_unit(ra, dec)).query_pairs(chord, output_type="ndarray")
    crowded[pairs.ravel()] = True
    return crowded


def drop_crowded(df: pd.DataFrame, min_sep_arcsec: float) -> pd.DataFrame:
    """Remove the stars closer than ``min_sep_arcsec`` to another star (paper Sec. 4.2).

    Both members of a close pair go: either may be matched to the other's image and cause a
    false match. Rows keep their order and index.
    """
    return df.loc[~crowded_mask(df["ra_deg"], df["dec_deg"], min_sep_arcsec)]


def _ra_ranges(ra0: float, half_deg: float) -> tuple[tuple[float, float], ...]:
    if half_deg >= 180.0:
        return ((0.0, 360.0),)
    lo, hi = ra0 - half_deg, ra0 + half_deg
    if lo < 0.0:
        return ((0.0, hi), (lo + 360.0, 360.0))
    if hi > 360.0:
        return ((0.0, hi - 360.0), (lo, 360.0))
    return ((lo, hi),)


def box_bounds(ra_deg: float, dec_deg: float, width_deg: float, height_deg: float,
               margin_deg: float = 0.0
               ) -> tuple[float, float, tuple[tuple[float, float], ...]]:
    """Where to look for the stars of a box: ``(dec_lo, dec_hi, ra_ranges)`` (deg).

    Every position within ``margin_deg`` of the box (:func:`in_box`) has ``dec_lo <= dec <=
    dec_hi`` and an RA in one of ``ra_ranges`` (one or two ranges within [0, 360]: two when the
    box crosses RA 0/360, all RA when it reaches a pole). A superset: the exact test follows.
    ``margin_deg`` is how far proper motion may move a star (0: positions as they are).
    """
    dec_lo = max(dec_deg - height_deg / 2.0 - margin_deg, -90.0)
    dec_hi = min(dec_deg + height_deg / 2.0 + margin_deg, 90.0)
    cos_edge = math.cos(math.radians(max(abs(dec_lo), abs(dec_hi))))
    half = 180.0 if cos_edge <= 1e-12 else (width_deg / 2.0 + margin_deg) / cos_edge
    return dec_lo, dec_hi, _ra_ranges(ra_deg % 360.0, half)


def cone_bounds(ra_deg: float, dec_deg: float, radius_deg: float, margin_deg: float = 0.0
                ) -> tuple[float, float, tuple[tuple[float, float], ...]]:
    """Where to look for the stars of a cone: as :func:`box_bounds`."""
    r = radius_deg + margin_deg
    dec_lo, dec_hi = dec_deg - r, dec_deg + r
    if dec_hi >= 90.0 or dec_lo <= -90.0 or r >= 90.0:
        half = 180.0
    else:
        half = math.degrees(math.asin(min(1.0, math.sin(math.radians(r))
                                          / math.cos(math.radians(dec_deg)))))
    return max(dec_lo, -90.0), min(dec_hi, 90.0), _ra_ranges(ra_deg % 360.0, half)
