"""Observing stations: geodetic coordinates (WGS84) and their ITRS (ECEF) positions in km.

The paper (Sec. 4.1, 7) places the cameras at the stations' GPS coordinates through "the
geodesic model of the Earth": that is WGS84 here, via astropy ``EarthLocation``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import astropy.units as u
import numpy as np
from astropy.coordinates import EarthLocation

__all__ = ["Station", "dms_to_deg", "enu_basis_itrs", "geodetic_to_itrs_km"]


def dms_to_deg(d, m=0.0, s=0.0, sign=None):
    """Degrees, minutes, seconds -> decimal degrees (vectorised).

    Parameters
    ----------
    d, m, s : array_like
        Degrees (integer-valued or not), minutes and seconds; ``m`` and ``s`` are magnitudes
        in [0, 60).
    sign : array_like of {+1, -1} or {"+", "-"}, optional
        Sign of the angle. By default the sign of ``d``, where ``-0`` counts as negative
        (``np.signbit``), so ``dms_to_deg(-0.0, 30)`` is -0.5. Pass ``sign`` when ``d`` is an
        integer zero that cannot carry a sign.

    Returns
    -------
    float or ndarray
    """
    d = np.asarray(d, dtype=float)
    m = np.asarray(m, dtype=float)
    s = np.asarray(s, dtype=float)
    if np.any((m < 0) | (m >= 60)) or np.any((s < 0) | (s >= 60)):
        raise ValueError("minutes and seconds must lie in [0, 60)")
    if sign is None:
        sgn = np.where(np.signbit(d), -1.0, 1.0)
    else:
        sign = np.asarray(sign)
        if sign.dtype.kind in "US":
            if not np.all(np.isin(sign, ["+", "-"])):
                raise ValueError("sign strings must be '+' or '-'")
            sgn = np.where(sign == "-", -1.0, 1.0)
        else:
            sgn = np.sign(sign.astype(float))
            if np.any(sgn == 0):
                raise ValueError("sign must be +1 or -1")
    out = sgn * (np.abs(d) + m / 60.0 + s / 3600.0)
    return out[()] if out.ndim == 0 else out


def geodetic_to_itrs_km(lat_deg, lon_deg, height_m):
    """WGS84 geodetic latitude, east longitude (deg) and ellipsoidal height (m) -> ITRS km.

    Returns an array of shape ``broadcast(...).shape + (3,)``.
    """
    lat, lon, h = np.broadcast_arrays(
        np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(height_m, float)
    )
    loc = EarthLocation.from_geodetic(lon * u.deg, lat * u.deg, h * u.m, ellipsoid="WGS84")
    return np.stack(
        [loc.x.to_value(u.km), loc.y.to_value(u.km), loc.z.to_value(u.km)], axis=-1
    )


@functools.lru_cache(maxsize=256)
def _station_itrs_km(lat_deg: float, lon_deg: float, height_m: float) -> tuple[float, ...]:
    # astropy takes ~1 ms a location: a night's units ask for the same two stations
    return tuple(geodetic_to_itrs_km(lat_deg, lon_deg, height_m).tolist())


def enu_basis_itrs(lat_deg, lon_deg):
    """Local East-North-Up unit vectors in ITRS for geodetic (WGS84) latitude/longitude.

    Returns an array ``(..., 3, 3)`` whose rows are east, north and up (the ellipsoid normal):
    ``enu = basis @ v`` expresses an ITRS vector ``v`` in the local frame.
    """
    lat = np.radians(np.asarray(lat_deg, float))
    lon = np.radians(np.asarray(lon_deg, float))
    lat, lon = np.broadcast_arrays(lat, lon)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    east = np.stack([-so, co, zero], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-2)


@dataclass(frozen=True)
class Station:
    """An observing station (WGS84 geodetic coordinates).

    Attributes
    ----------
    name : str
    lat_deg : float
        Geodetic latitude, degrees north.
    lon_deg : float
        Longitude, degrees east.
    height_m : float
        Height above the WGS84 ellipsoid, metres (the paper's "elevation"; the geoid
        undulation, ~40 m in Romania, is below the paper's precision and ignored).
    """

    name: str
    lat_deg: float
    lon_deg: float
    height_m: float

    def __post_init__(self):
        for attr in ("lat_deg", "lon_deg", "height_m"):
            value = float(getattr(self, attr))
            if not np.isfinite(value):
                raise ValueError(f"Station {self.name!r}: {attr} must be finite")
            object.__setattr__(self, attr, value)
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"Station {self.name!r}: latitude {self.lat_deg} out of range")

    @property
    def location(self) -> EarthLocation:
        """astropy ``EarthLocation`` (WGS84)."""
        return EarthLocation.from_geodetic(
            self.lon_deg * u.deg, self.lat_deg * u.deg, self.height_m * u.m, ellipsoid="WGS84"
        )

    @property
    def itrs_km(self) -> np.ndarray:
        """ITRS (ECEF) position, km, shape (3,) (a new array: the caller may change it)."""
        return np.array(_station_itrs_km(float(self.lat_deg), float(self.lon_deg),
                                         float(self.height_m)))

    @property
    def enu_basis(self) -> np.ndarray:
        """(3, 3) rows east, north, up in ITRS (see :func:`enu_basis_itrs`)."""
        return enu_basis_itrs(self.lat_deg, self.lon_deg)
