"""Saturated stars: their blooming, bleed trails and diffraction spikes are not satellites.

A saturated star is the same in both frames only at its core: its bleed trail runs along the
sensor's columns, its spider spikes at the telescope's angles, both fixed to the camera, so
after warping one frame onto the other (which turns by the relative roll of the cameras) they
no longer coincide, and the difference rule (eq. 21) sees bright linear structures present in
one image only: false streaks. The paper's star mask (eq. 19) covers the core only.

A saturated satellite (a flaring Molniya reaches 255 DNU, paper Fig. 15) is saturated too, but
it is no star: a star is in both images at the same place after warping, a satellite is not
(parallax: tens to hundreds of px between the two stations; the other station's streak is
elsewhere). So a group of saturated pixels is a star only when the background has a bright
counterpart at its core: within ``saturation_counterpart_px`` of the group's densest saturated
pixel (the most saturated pixels within 2 px: the core, not a spike or a trail) the background
reaches ``saturation_counterpart_frac`` of the saturation level (both above their sky levels).
Where the background has no data (outside the common field) it is at full scale, so a star
there is a star. A satellite's saturated pixels are left to the difference rule like the rest
of its streak.

Every artifact of a saturated star is radial: it starts at the core and points away from it.
So, per star (a group of at least ``saturation_min_px`` saturated pixels with a counterpart;
smaller groups are hot pixels and cosmic-ray hits, from which nothing spreads):

- candidates within ``saturation_grow_px`` of its saturated pixels are dropped (blooming);
- a connected component of candidates is dropped when it is radial, i.e. it starts at the star
  (a pixel within ``saturation_grow_px + saturation_gap_px + saturation_zone_scale * r^3`` of
  its saturated pixels, r the core radius: the brighter the star, the farther out its spikes
  and trail differ between the frames; ~15 px for r = 2.5 px, ~110 px for r = 7 px) and its
  principal axis passes within ``r + saturation_radial_tol_px`` of the centre; or when it is
  compact and starts at the star;
- a component that starts at the star and is one of its spikes joined to something else (a
  streak that crosses the spike) first loses the spike's pixels, those on the ray from the
  core along which most of its pixels lie (:meth:`SaturatedStars.spike_pixels`); what is
  left is judged as any other component.

A satellite that passes beside a bright star keeps all of its pixels except those on the core;
one whose streak starts at a bright star's core and points away from it is lost (rare), and so
are a saturated satellite's pixels within ``saturation_link_px`` of a saturated star's (they
join the star's group).

Some radial components are parts of a streak all the same, and the shape of the other pixels
about them says so (:meth:`SaturatedStars.rescue`): a streak passing a few px beside a star is
cut by the star's mask into a piece that happens to point at the core and a remnant under the
size filter, which together miss the core; the two halves of a streak across the star lie on
one line through the core, the far one kept. Those are kept *tentatively* (the ``tentative``
column of ``candidates``): the stereo match takes them only beside a confirmed blob of the
other image. A star is at infinite range, out of the range gate, so its artifacts find none.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .blobs import group_fragments, label_pixels
from .config import DifferenceConfig
from .saturation_geometry import background_max, component_moments, densest_pixels

__all__ = ["SaturatedStars", "find_saturated"]


@dataclass
class SaturatedStars:
    """The saturated stars of one image."""

    xy: np.ndarray  # (N, 2) saturated pixels
    star: np.ndarray  # (N,) their star
    centre: np.ndarray  # (K, 2)
    radius: np.ndarray  # (K,) core radius, px
    grow_px: float
    radial_tol_px: float
    gap_px: float
    zone_scale: float
    n_no_counterpart: int = 0  # saturated groups without a background counterpart (no stars)
    flat_frac: float = 0.0  # see radial_components
    _tree: cKDTree | None = None

    def __len__(self) -> int:
        return len(self.centre)

    def _nearest(self, xs, ys, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per pixel: a saturated pixel within ``reach``?, its star (-1: none), and the
        distance to the nearest saturated pixel (inf beyond ``reach``)."""
        if self._tree is None:
            self._tree = cKDTree(self.xy)
        d, i = self._tree.query(np.column_stack([xs, ys]).astype(float),
                                distance_upper_bound=reach + 1e-6)
        hit = np.isfinite(d)
        return hit, np.where(hit, self.star[np.minimum(i, len(self.xy) - 1)], -1), d

    def near_core(self, xs, ys) -> np.ndarray:
        """Pixels within ``grow_px`` of a saturated pixel (the blooming)."""
        if len(self) == 0 or len(xs) == 0:
            return np.zeros(len(xs), bool)
        return self._nearest(xs, ys, self.grow_px)[0]

    def radial_components(self, xs, ys, labels, values=None) -> np.ndarray:
        """Per pixel: is its component an artifact of a saturated star (see the module)?

        With the difference values ``values`` and ``flat_frac`` > 0, a radial component whose far
        half (from the star) is at least ``flat_frac`` as bright as its near half is kept: a
        spike or a bleed trail fades away from the core, a satellite streak that crosses the
        star does not (its surface brightness is the same along its length).
        """
        g = np.asarray(labels, np.int64)
        if len(g) == 0:
            return np.zeros(0, bool)
        return self.radial_stars(xs, ys, g, values)[g] >= 0

    def radial_stars(self, xs, ys, labels, values=None) -> np.ndarray:
        """Per component label (0..max label): the star it is an artifact of, or -1 (see
        :meth:`radial_components`)."""
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        g = np.asarray(labels, np.int64)
        if len(g) == 0:
            return np.zeros(0, np.int64)
        G = int(g.max()) + 1
        out = np.full(G, -1, np.int64)
        if len(self) == 0:
            return out
        mx, my, theta, elongated = component_moments(xs, ys, g, G)
        # which star each component starts at: its pixels' nearest saturated pixels
        hit, star = self._starts(xs, ys)
        for comp, k in sorted(set(zip(g[hit].tolist(), star[hit].tolist(), strict=True))):
            if not elongated[comp]:
                out[comp] = k
                continue
            if self._across(k, mx[comp], my[comp], theta[comp]) <= (
                    self.radius[k] + self.radial_tol_px) and not self._flat(
                    xs, ys, g, comp, k, values):
                out[comp] = k
        return out

    def spike_pixels(self, xs, ys, labels, values=None) -> np.ndarray:
        """Per pixel: on a saturated star's spike inside a component that is more than it.

        A streak that crosses a spike (or a bleed trail) joins it into one component, which
        is then neither radial nor a streak (its centroid lies between them), so the radial
        test cannot drop the spike without the streak. Per component that starts at a star
        (:meth:`_starts`): the spike is the ray from the star's centre along which most of
        its pixels lie (1-degree bins of their direction from the centre), its pixels those
        within ``radial_tol_px`` of that ray. They are dropped only when the ray's pixels
        away from the rest of the component (more than ``radial_tol_px + 1`` px from any
        other pixel) are a spike of their own: at least ``_SPIKE_MIN_PX`` of them, spanning
        at least ``_SPIKE_MIN_LEN`` times the ray's full width along it, and starting within
        the star's zone; and the rest of the component is at least ``_SPIKE_MIN_PX`` pixels;
        and, with the difference ``values``, the ray fades away from the star (a streak
        through the core does not: the flat test of :meth:`radial_components`).
        A streak that merely points near a star, or crosses its zone with nothing else,
        keeps all of its pixels (the rest of its treatment is :meth:`radial_stars`').
        """
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        g = np.asarray(labels, np.int64)
        out = np.zeros(len(g), bool)
        if len(self) == 0 or len(g) == 0:
            return out
        hit, star = self._starts(xs, ys)
        if not hit.any():
            return out
        zone = self.grow_px + self.gap_px + self.zone_scale * self.radius ** 3
        tol = float(self.radial_tol_px)
        for comp, k in sorted(set(zip(g[hit].tolist(), star[hit].tolist(), strict=True))):
            mine = np.flatnonzero(g == comp)
            if len(mine) < 2 * _SPIKE_MIN_PX:
                continue
            dx = xs[mine] - self.centre[k, 0]
            dy = ys[mine] - self.centre[k, 1]
            phi = np.arctan2(dy, dx)
            hist = np.bincount(np.floor(np.degrees(phi) + 180.0).astype(np.int64) % 360,
                               minlength=360)
            peak = int(np.argmax(hist))
            near = np.abs(np.angle(np.exp(1j * (phi - np.radians(peak + 0.5 - 180.0))))
                          ) <= np.radians(1.5)
            ray = np.angle(np.mean(np.exp(1j * phi[near])))
            along = dx * np.cos(ray) + dy * np.sin(ray)
            across = np.abs(-dx * np.sin(ray) + dy * np.cos(ray))
            band = (along > 0) & (across <= tol)
            rest = ~band
            if band.sum() < _SPIKE_MIN_PX or rest.sum() < _SPIKE_MIN_PX:
                continue
            d, _ = cKDTree(np.column_stack([xs[mine][rest], ys[mine][rest]])).query(
                np.column_stack([xs[mine][band], ys[mine][band]]))
            alone = d > tol + 1.0
            if alone.sum() < _SPIKE_MIN_PX:
                continue
            a = along[band][alone]
            if (a.max() - a.min() < _SPIKE_MIN_LEN * (2 * tol + 1)
                    or along[band].min() > zone[k]):
                continue
            if self._flat(xs[mine], ys[mine], band.astype(np.int64), 1, k,
                          None if values is None else np.asarray(values)[mine]):
                continue
            out[mine[band]] = True
        return out

    def _starts(self, xs, ys) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel: is it in a star's zone (see the module), and that star (-1: none)."""
        r3 = self.radius ** 3
        reach = self.grow_px + self.gap_px + self.zone_scale * float(r3.max())
        # the distance to the nearest saturated pixel: within reach, the bounded query's
        hit, star, dist = self._nearest(xs, ys, reach)
        zone = self.grow_px + self.gap_px + self.zone_scale * r3
        hit &= dist <= zone[np.maximum(star, 0)]
        return hit, np.where(hit, star, -1)

    def _across(self, k: int, mx: float, my: float, theta: float) -> float:
        """Distance of star ``k``'s centre from the line through (mx, my) at angle theta."""
        ox, oy = self.centre[k, 0] - mx, self.centre[k, 1] - my
        return float(abs(ox * np.sin(theta) - oy * np.cos(theta)))

    def rescue(self, xs, ys, labels, values, big, star_of, merge_px: float,
               fragment_px: int, along_tol_px: float,
               along_turn_deg: float = 30.0) -> tuple[np.ndarray, list]:
        """The parts of satellite streaks among the radial components, to keep tentatively.

        ``xs, ys, labels, values``: every candidate pixel (before the size filter), ``big``
        per pixel: its component passed the size filter; ``star_of`` per label: the star a
        big component is an artifact of (:meth:`radial_stars`) or -1. A radial component is
        a part of a streak that passes near the star, not an artifact, when

        - *beside the star*: with the fragments of at least ``fragment_px`` pixels that the
          size filter dropped within ``merge_px`` of it (the star's mask cut the streak there),
          it is elongated and its axis misses the core (by more than the core radius plus
          ``radial_tol_px``): the piece alone pointed at the core by chance;
        - *across the star*: a kept component on the far side of the star starts at the star
          too, its axis passes by the core as the piece's does (within the core radius plus
          ``radial_tol_px``) and within ``along_tol_px`` of the piece's pixel mean, and the
          two axes agree within ``along_turn_deg``: the two halves of a streak through the
          core (the flat test could not tell, see :meth:`radial_components`).

        Returns (per pixel: rescued, i.e. kept although a radial component or a dropped
        fragment; the (piece, far half) label pairs to merge into one object). Neither is a
        proof: these pixels are tentative, for the stereo match to confirm.
        """
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        g = np.asarray(labels, np.int64)
        rescued = np.zeros(len(g), bool)
        links: list[tuple[int, int]] = []
        radial = np.flatnonzero(star_of >= 0)
        if len(radial) == 0:
            return rescued, links
        G = int(g.max()) + 1
        size = np.bincount(g, minlength=G)
        mx, my, theta, elongated = component_moments(xs, ys, g, G)
        small = ~big & (size[g] >= max(int(fragment_px), 1))
        small_tree = cKDTree(np.column_stack([xs[small], ys[small]])) if small.any() else None
        small_idx = np.flatnonzero(small)
        far = self._far_halves(xs, ys, g, big, star_of, elongated)
        for comp in radial.tolist():
            k = int(star_of[comp])
            mine = g == comp
            # beside the star: the piece and the remnants the size filter dropped
            if small_tree is not None:
                union = self._beside(xs, ys, g, mine, k, small_tree, small_idx, merge_px)
                if union is not None:
                    rescued |= union
                    continue
            # across the star: the far half of the same streak
            other = self._across_half(comp, k, far.get(k, []), mx, my, theta, along_tol_px,
                                      along_turn_deg)
            if other is not None:
                rescued |= mine
                links.append((comp, other))
        return rescued, links

    def _far_halves(self, xs, ys, g, big, star_of, elongated) -> dict:
        """Per star: the kept, elongated big components that start at it (far halves)."""
        # kept big components that start at a star: candidate far halves
        kept = big & (star_of[g] < 0)
        hit, star = self._starts(xs, ys)
        far = {}
        for comp, k in sorted(set(zip(g[kept & hit].tolist(), star[kept & hit].tolist(),
                                      strict=True))):
            if elongated[comp]:
                far.setdefault(k, []).append(comp)
        return far

    def _beside(self, xs, ys, g, mine, k: int, small_tree, small_idx, merge_px: float):
        """The piece ``mine`` of star ``k``'s zone with the dropped fragments within
        ``merge_px`` of it, if together they make a streak that misses the core; else None."""
        near = small_tree.query_ball_point(
            np.column_stack([xs[mine], ys[mine]]), float(merge_px))
        frag = np.unique(g[small_idx[np.unique(np.concatenate(
            [np.asarray(n, np.int64) for n in near]))]]) if len(near) else []
        if len(frag):
            union = mine | np.isin(g, frag)
            ux, uy = xs[union], ys[union]
            one = np.zeros(len(ux), np.int64)
            umx, umy, uth, uel = component_moments(ux, uy, one, 1)
            if uel[0] and self._across(k, umx[0], umy[0], uth[0]) > (
                    self.radius[k] + self.radial_tol_px):
                return union
        return None

    def _across_half(self, comp: int, k: int, far: list, mx, my, theta, along_tol_px: float,
                     along_turn_deg: float):
        """The far half (a component of ``far``) of the streak whose piece ``comp`` crosses
        star ``k``, or None."""
        for other in far:
            side_a = ((mx[comp] - self.centre[k, 0]) * np.cos(theta[other])
                      + (my[comp] - self.centre[k, 1]) * np.sin(theta[other]))
            side_b = ((mx[other] - self.centre[k, 0]) * np.cos(theta[other])
                      + (my[other] - self.centre[k, 1]) * np.sin(theta[other]))
            off = abs((mx[comp] - mx[other]) * np.sin(theta[other])
                      - (my[comp] - my[other]) * np.cos(theta[other]))
            turn = abs(np.sin(theta[comp] - theta[other]))
            through = self._across(k, mx[other], my[other], theta[other]) <= (
                self.radius[k] + self.radial_tol_px)
            if (side_a * side_b < 0 and off <= along_tol_px and through
                    and turn <= np.sin(np.radians(along_turn_deg))):
                return other
        return None

    def _flat(self, xs, ys, g, comp: int, k: int, values) -> bool:
        """Is component ``comp`` as bright far from star ``k`` as near it (a streak)?"""
        if values is None or not self.flat_frac > 0:
            return False
        mine = g == comp
        if np.count_nonzero(mine) < 40:  # too few pixels to tell a profile
            return False
        r = np.hypot(xs[mine] - self.centre[k, 0], ys[mine] - self.centre[k, 1])
        v = np.asarray(values, float)[mine]
        near = r <= np.median(r)
        if near.all() or not near.any():
            return False
        return bool(np.mean(v[~near]) >= self.flat_frac * np.mean(v[near]))


_SPIKE_MIN_PX = 10  # see SaturatedStars.spike_pixels
_SPIKE_MIN_LEN = 4.0


def find_saturated(image: np.ndarray, level: float | None, params: DifferenceConfig,
                   background: np.ndarray | None = None, fg_offset: float = 0.0,
                   bg_offset: float = 0.0) -> SaturatedStars | None:
    """The saturated stars of ``image`` (pixels >= ``level``), or None if there are none.

    Groups of saturated pixels within ``saturation_link_px`` of each other are one star (a
    very bright star saturates along its spikes and bleed trail too); its centre is the mean
    of its saturated pixels, its core radius that of a disc of as many pixels. With a
    ``background`` (I_B of eq. 15 on the same pixel grid; ``fg_offset``/``bg_offset`` the sky
    levels of each), only groups with a bright counterpart in it at their core are stars (see
    the module): a saturated satellite is not.
    """
    if level is None:
        return None
    if image.dtype == np.uint8:
        if level > 255:
            return None
        pts = cv2.findNonZero(cv2.compare(image, int(np.ceil(level)) - 1, cv2.CMP_GT))
        if pts is None:
            return None
        pts = pts.reshape(-1, 2)
        xs, ys = pts[:, 0].astype(np.int64), pts[:, 1].astype(np.int64)
    else:
        ys, xs = np.nonzero(image >= level)
    if len(xs) < max(params.saturation_min_px, 1):
        return None
    labels = label_pixels(xs, ys)
    big = np.bincount(labels)[labels] >= params.saturation_min_px
    if not big.any():
        return None
    xs, ys, labels = xs[big], ys[big], labels[big]
    star = group_fragments(xs, ys, labels, params.saturation_link_px)
    K = int(star.max()) + 1
    n_none = 0
    if background is not None and params.saturation_counterpart_frac > 0:
        core = densest_pixels(xs, ys, star, K)
        peak = background_max(background, xs[core], ys[core],
                               int(params.saturation_counterpart_px)) - bg_offset
        is_star = peak >= params.saturation_counterpart_frac * (float(level) - fg_offset)
        n_none = int((~is_star).sum())
        if not is_star.any():
            return None
        keep = is_star[star]
        xs, ys = xs[keep], ys[keep]
        star = np.cumsum(is_star)[star[keep]] - 1
        K = int(is_star.sum())
    n = np.bincount(star, minlength=K).astype(float)
    cx = np.bincount(star, xs.astype(float), K) / n
    cy = np.bincount(star, ys.astype(float), K) / n
    core_radius = np.sqrt(n / np.pi) + 0.5
    return SaturatedStars(np.column_stack([xs, ys]).astype(float), star,
                          np.column_stack([cx, cy]), core_radius,
                          float(params.saturation_grow_px),
                          float(params.saturation_radial_tol_px),
                          float(params.saturation_gap_px),
                          float(params.saturation_zone_scale), n_none,
                          float(params.saturation_flat_frac))
