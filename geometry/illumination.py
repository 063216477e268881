"""The Sun, the Moon and the Earth's shadow: what a night plan needs to know of the sky.

An object is seen only when the Sun lights it and the sky is dark at the station (the paper's
passes were all predicted so, Sec. 7). Positions are ITRS (ECEF) km, as every position here
(DESIGN.md conventions); the Sun and Moon come from astropy's ephemerides (``get_body``,
geocentric, transformed to ITRS). Elevations are geometric (no refraction) above the WGS84
ellipsoid normal, as astropy's ``AltAz`` with zero pressure.

The shadow is the conical one: the Sun is a disc of radius :data:`SUN_RADIUS_KM`, the Earth a
sphere of radius :data:`EARTH_RADIUS_KM`; :func:`sunlit_fraction` gives the fraction of the
solar disc seen from the object (0 in the umbra, between 0 and 1 in the penumbra, 1 in full
sunlight). :func:`in_cylindrical_shadow` is the simpler cylinder, for comparison.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.coordinates import ITRS, get_body
from astropy.time import Time

__all__ = ["EARTH_RADIUS_KM", "SUN_RADIUS_KM", "body_itrs_km", "elevation_rad",
           "in_cylindrical_shadow", "sunlit_fraction"]

#: IAU 2015 nominal solar radius.
SUN_RADIUS_KM = 695_700.0
#: WGS84 equatorial radius: the shadow of the equatorial bulge, the widest (the polar radius
#: is 21 km less; that is the size of the error of a spherical Earth in the shadow's edge).
EARTH_RADIUS_KM = 6378.137


def body_itrs_km(body: str, times) -> np.ndarray:
    """Geocentric ITRS position (km) of ``"sun"`` or ``"moon"`` at ``times``, shape (n, 3)."""
    t = times if isinstance(times, Time) else Time(times, scale="utc")
    t = t.reshape(-1) if t.shape else t.reshape((1,))
    xyz = get_body(body, t).transform_to(ITRS(obstime=t)).cartesian.xyz.to_value(u.km)
    return np.asarray(xyz, float).T


def elevation_rad(direction, up) -> np.ndarray:
    """Elevation (rad) of ``direction`` (..., 3) above the plane normal to ``up`` (..., 3)."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.arcsin(np.clip(np.sum(d * np.asarray(up, float), axis=-1), -1.0, 1.0))


def in_cylindrical_shadow(pos_km, sun_km, radius_km: float = EARTH_RADIUS_KM) -> np.ndarray:
    """True where ``pos_km`` is in the Earth's cylindrical shadow: behind the Earth (seen from
    the Sun) and within ``radius_km`` of the Earth-Sun line (a Sun at infinity)."""
    r = np.asarray(pos_km, float)
    s = np.asarray(sun_km, float)
    s_hat = s / np.linalg.norm(s, axis=-1, keepdims=True)
    along = np.sum(r * s_hat, axis=-1)
    off = np.linalg.norm(r - along[..., None] * s_hat, axis=-1)
    return (along < 0) & (off < radius_km)


def _disc_overlap(a, b, c):
    """Area of the intersection of discs of radii ``a`` and ``b`` whose centres are ``c``
    apart (all angles, small-angle plane geometry), for ``|a - b| < c < a + b``."""
    x = (c**2 + a**2 - b**2) / (2.0 * c)
    y = np.sqrt(np.clip(a**2 - x**2, 0.0, None))
    return (a**2 * np.arccos(np.clip(x / a, -1.0, 1.0))
            + b**2 * np.arccos(np.clip((c - x) / b, -1.0, 1.0)) - c * y)


def sunlit_fraction(pos_km, sun_km, *, earth_radius_km: float = EARTH_RADIUS_KM,
                    sun_radius_km: float = SUN_RADIUS_KM) -> np.ndarray:
    """Fraction of the solar disc that the object at ``pos_km`` sees past the Earth.

    Seen from the object, the Sun is a disc of angular radius a = asin(R_sun / |S - r|) and
    the Earth one of radius b = asin(R_E / |r|), their centres theta apart. theta >= a + b:
    1 (sunlit); theta <= b - a: 0 (umbra); b < a and theta <= a - b: an annulus,
    1 - b^2 / a^2; otherwise the penumbra, 1 - overlap / (pi a^2), the overlap of two discs.
    """
    r = np.asarray(pos_km, float)
    s = np.asarray(sun_km, float)
    to_sun = s - r
    d_sun = np.linalg.norm(to_sun, axis=-1)
    d_earth = np.linalg.norm(r, axis=-1)
    a = np.arcsin(np.clip(sun_radius_km / d_sun, 0.0, 1.0))
    b = np.arcsin(np.clip(earth_radius_km / d_earth, 0.0, 1.0))
    cos_t = np.sum(to_sun * -r, axis=-1) / (d_sun * d_earth)
    theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        overlap = _disc_overlap(a, b, np.maximum(theta, 1e-300))
        out = np.where(theta >= a + b, 1.0,
                       np.where(theta <= b - a, 0.0,
                                np.where(theta <= a - b, 1.0 - b**2 / a**2,
                                         1.0 - overlap / (np.pi * a**2))))
    return np.where(np.isfinite(d_earth), np.clip(out, 0.0, 1.0), np.nan)
