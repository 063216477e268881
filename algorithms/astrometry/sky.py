"""The sky of a run: the reference stars, the blind stars of a blind solve, and the apparent
directions and nominal camera carried from frame to frame (:class:`SkyCache`); the stars'
pixels through the nominal camera and the stars a search uses."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import Camera, radec_to_unit, unit_to_radec
from geometry.camera import earth_rotation

from .project import directions_and_nominal_camera, predict_pixels

__all__ = ["ReferenceStars", "BlindSearch", "SkyCache", "nominal_pixels", "pick_search_stars"]


@dataclass(frozen=True)
class ReferenceStars:
    star_id: np.ndarray
    ra_deg: np.ndarray
    dec_deg: np.ndarray
    mag: np.ndarray

    @classmethod
    def from_table(cls, table) -> ReferenceStars:
        df = table.to_pandas() if hasattr(table, "to_pandas") else pd.DataFrame(table)
        df = df.sort_values("star_id", kind="stable")
        return cls(df.star_id.to_numpy(np.int64), df.ra_deg.to_numpy(float),
                   df.dec_deg.to_numpy(float), df.mag.to_numpy(np.float32))

    def __len__(self) -> int:
        return len(self.star_id)


@dataclass
class BlindSearch:
    """What a blind solve needs: the night's blind stars, their pattern index (built for this
    camera's field) and, per run, their apparent directions (a sky cache of their own)."""

    stars: ReferenceStars
    index: object  # blind.PatternIndex
    sky: SkyCache = field(default_factory=lambda: SkyCache())

    @functools.cached_property
    def _units(self) -> np.ndarray:
        """ICRS unit vectors of the blind stars (up to the whole sky: computed once)."""
        return radec_to_unit(np.radians(self.stars.ra_deg), np.radians(self.stars.dec_deg))

    def around(self, ra_deg: float, dec_deg: float, radius_deg: float) -> ReferenceStars:
        """The blind stars within ``radius_deg`` of a pointing."""
        v = self._units
        c = radec_to_unit(np.radians(ra_deg), np.radians(dec_deg))
        near = v @ c >= np.cos(np.radians(radius_deg))
        return ReferenceStars(self.stars.star_id[near], self.stars.ra_deg[near],
                              self.stars.dec_deg[near], self.stars.mag[near])


class SkyCache:
    """Apparent star directions and the nominal camera of a run, carried between frames.

    Recomputed rigorously (astropy) when more than ``max_age_s`` from the last computation or
    when the pointing guess changes; in between, rotated with the Earth (ITRS turns under the
    sky at the ERA rate). Over 60 s the neglected change (aberration, precession-nutation,
    polar motion) is under 0.002 arcsec.
    """

    def __init__(self, max_age_s: float = 60.0):
        self.max_age_s = max_age_s
        self.key = None
        self._since = None

    def get(self, header, stars: ReferenceStars, width: int, height: int):
        t = header.t_mid
        # NaN != NaN: a frame with no pointing guess keys on None, or every frame of a blind
        # run would redo the (all-sky) astropy directions
        pointing = ((header.ra_deg, header.dec_deg) if np.isfinite(header.ra_deg)
                    and np.isfinite(header.dec_deg) else None)
        key = (id(stars), pointing, header.focal_px, header.lat_deg,
               header.lon_deg, header.height_m, width, height)
        if self.key == key:
            dt = self._seconds_to(t)
            if abs(dt) <= self.max_age_s:
                rot = earth_rotation(dt)  # ITRS(t) = rz(-w dt) ITRS(t0) for stars
                u = self.u @ rot  # rows: (rz(-w dt) u0)^T = u0^T rz(w dt)
                nominal = (None if self.nominal is None else
                           Camera(self.nominal.R @ rot, self.nominal.focal_px, width, height))
                return u, nominal
        # no pointing guess: no nominal camera (only a blind solve places the stars)
        self.u, self.nominal = directions_and_nominal_camera(
            stars.ra_deg, stars.dec_deg, pointing, t, header.location, float(header.focal_px),
            width, height)
        self.key, self.t, self._since = key, t, None
        self.stars = stars
        self._to_icrs = None
        return self.u, self.nominal

    def _seconds_to(self, t: Time) -> float:
        """``t`` less the last rigorous computation's time, in seconds; the last answer kept
        (a frame asks it for its directions and again for its WCS)."""
        if self._since is None or self._since[0] is not t:
            self._since = (t, float((t - self.t).to_value("s")))
        return self._since[1]

    def icrs_deg(self, u_itrs: np.ndarray, t: Time) -> tuple[np.ndarray, np.ndarray] | None:
        """ICRS (ra, dec) deg of apparent ITRS directions ``u_itrs`` at ``t`` near the
        region, without astropy: turned back with the Earth to the last rigorous computation,
        then through the 3 x 3 map fitted there from the reference stars' apparent directions
        to their catalog places (it holds the rotation and the aberration to first order; over
        a few degrees the rest is under 0.01 arcsec). None before :meth:`get`, or with fewer
        than 6 stars (then the caller uses astropy)."""
        if self.key is None or len(self.u) < 6:
            return None
        if self._to_icrs is None:
            icrs = radec_to_unit(np.radians(self.stars.ra_deg), np.radians(self.stars.dec_deg))
            self._to_icrs = np.linalg.lstsq(self.u, icrs, rcond=None)[0]  # icrs ~ u0 @ M
        dt = self._seconds_to(t)
        u0 = np.asarray(u_itrs, float) @ earth_rotation(dt).T  # rows: rz(w dt) u(t)
        v = u0 @ self._to_icrs
        ra, dec = unit_to_radec(v / np.linalg.norm(v, axis=-1, keepdims=True))
        return np.mod(np.degrees(ra), 360.0), np.degrees(dec)


def nominal_pixels(nominal: Camera | None, u: np.ndarray) -> np.ndarray:
    """The stars' pixels through the nominal camera (the pointing guess), NaN where behind
    it or without a guess."""
    if nominal is None:
        return np.full((len(u), 2), np.nan)
    pts, front = predict_pixels(nominal, u)
    pts[~front] = np.nan
    return pts


def pick_search_stars(pts, mags, centre, reach, n_max):
    """The ``n_max`` brightest stars whose pixels ``pts`` are within ``reach`` px of
    ``centre`` (brightest first)."""
    rel = np.hypot(*(pts - centre).T)
    cand = np.flatnonzero(np.isfinite(rel) & (rel <= reach))
    order = cand[np.argsort(mags[cand], kind="stable")]
    return order[:n_max]
