"""Sky directions: unit vectors, angular separations, apparent star directions in ITRS.

DESIGN "Conventions": catalog ICRS positions become unit vectors in ITRS at the frame's
mid-exposure time through astropy's rigorous chain (precession-nutation, Earth rotation, polar
motion, light deflection and aberration). The paper's ``HA_0 = LST_0 - RA`` (eq. 13) with the
direction cosines of eq. 14 is the simplified form of this, and mirrored in y: the ITRS
direction is (cos DEC cos HA_0, -cos DEC sin HA_0, sin DEC) (see :mod:`geometry.camera`).

Stars come out *aberrated*: their apparent places include annual aberration (up to 20.5
arcsec, about 8 px with f = 79,800 px) and, when ``location`` is given, the diurnal aberration
of the observer (up to 0.3 arcsec). A camera rotation calibrated on these apparent places
therefore maps pixels to *geometric* directions of Earth-bound objects (satellites, which share
the Earth's orbital motion). Refraction is ignored.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.coordinates import ICRS, ITRS, UnitSphericalRepresentation
from astropy.time import Time

__all__ = [
    "angular_separation",
    "itrs_to_radec_deg",
    "radec_to_unit",
    "star_unit_vectors_itrs",
    "unit_to_radec",
]

_MAS_TO_RAD = np.pi / (180.0 * 3600.0 * 1000.0)


def radec_to_unit(ra_rad, dec_rad):
    """Spherical (longitude, latitude) in radians -> unit vectors, shape ``(..., 3)``.

    Scalars give shape (3,), arrays of shape (N,) give (N, 3).
    """
    ra, dec = np.broadcast_arrays(np.asarray(ra_rad, float), np.asarray(dec_rad, float))
    cd = np.cos(dec)
    return np.stack([cd * np.cos(ra), cd * np.sin(ra), np.sin(dec)], axis=-1)


def unit_to_radec(u_vec):
    """Vectors ``(..., 3)`` (need not be unit) -> (ra, dec) in radians, ra in [0, 2 pi)."""
    v = np.asarray(u_vec, float)
    ra = np.mod(np.arctan2(v[..., 1], v[..., 0]), 2.0 * np.pi)
    dec = np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))
    return ra, dec


def angular_separation(u1, u2):
    """Angle between direction vectors ``(..., 3)``, radians (atan2 of |u1 x u2| and u1.u2).

    Accurate at all angles, including tiny ones where ``arccos`` of the dot product fails.
    """
    a = np.asarray(u1, float)
    b = np.asarray(u2, float)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def _as_location(location):
    if location is None:
        return None
    return getattr(location, "location", location)  # accept a geometry Station too


def _as_epoch(epoch) -> Time:
    if isinstance(epoch, Time):
        return epoch
    if isinstance(epoch, str):
        return Time(epoch, scale="tt")  # e.g. "J2000", "J2016.0"
    return Time(np.asarray(epoch, float), format="jyear", scale="tt")


def _apply_proper_motion(ra, dec, pm_ra_cosdec, pm_dec, ref_epoch, obstime):
    """Rectilinear space motion at zero parallax and zero radial velocity.

    The star moves along its tangent plane by ``mu * dt`` (dt in Julian years, TT), then the
    direction is renormalised: the rigorous propagation (as ERFA ``pmsafe`` with zero
    parallax) without the negligible light-time terms.
    """
    dt_yr = (obstime.tt - _as_epoch(ref_epoch).tt).to_value(u.yr)
    mu_a = np.asarray(0.0 if pm_ra_cosdec is None else pm_ra_cosdec, float) * _MAS_TO_RAD
    mu_d = np.asarray(0.0 if pm_dec is None else pm_dec, float) * _MAS_TO_RAD
    sa, ca, sd, cd = np.sin(ra), np.cos(ra), np.sin(dec), np.cos(dec)
    p = np.stack([cd * ca, cd * sa, sd], axis=-1)
    e_ra = np.stack([-sa, ca, np.zeros_like(sa)], axis=-1)
    e_dec = np.stack([-sd * ca, -sd * sa, cd], axis=-1)
    dt = np.asarray(dt_yr, float)[..., None]
    p = p + dt * (mu_a[..., None] * e_ra + mu_d[..., None] * e_dec)
    return unit_to_radec(p)


def star_unit_vectors_itrs(
    ra_deg,
    dec_deg,
    obstime,
    *,
    pm_ra_cosdec_mas_yr=None,
    pm_dec_mas_yr=None,
    ref_epoch=None,
    location=None,
):
    """Apparent unit directions in ITRS of catalog (ICRS) stars at ``obstime``.

    Parameters
    ----------
    ra_deg, dec_deg : array_like
        ICRS right ascension and declination, degrees (at ``ref_epoch`` when proper motions
        are given).
    obstime : Time
        Scalar, or an array broadcastable to the rows (one epoch per star, e.g. for a
        simulator). Should be the mid-exposure time.
    pm_ra_cosdec_mas_yr, pm_dec_mas_yr : array_like, optional
        Proper motions (mu_alpha* = mu_alpha cos(dec), mu_delta), mas/yr; a missing one is 0.
    ref_epoch : Time, float or str, optional
        Catalog epoch of the positions (``Time``, Julian year such as 2000.0 or 2016.0, or
        "J2000"). Required when proper motions are given.
    location : EarthLocation or Station, optional
        Observer. When given the directions are topocentric (diurnal aberration, ~0.3 arcsec,
        included); otherwise geocentric. Stars are at infinite distance: no parallax.

    Returns
    -------
    ndarray
        Unit vectors, shape ``(N, 3)`` (``(3,)`` for scalar inputs), ITRS axes. These include
        annual (and diurnal) aberration and gravitational light deflection, not refraction.
    """
    obstime = obstime if isinstance(obstime, Time) else Time(obstime, scale="utc")
    ra = np.radians(np.asarray(ra_deg, float))
    dec = np.radians(np.asarray(dec_deg, float))
    if pm_ra_cosdec_mas_yr is not None or pm_dec_mas_yr is not None:
        if ref_epoch is None:
            raise ValueError("proper motions given without ref_epoch")
        ra, dec = _apply_proper_motion(
            ra, dec, pm_ra_cosdec_mas_yr, pm_dec_mas_yr, ref_epoch, obstime
        )
    ra, dec = np.broadcast_arrays(ra, dec)
    if obstime.shape and obstime.shape != ra.shape:
        ra, dec = np.broadcast_arrays(ra, dec, np.empty(obstime.shape))[:2]
    icrs = ICRS(UnitSphericalRepresentation(lon=ra * u.rad, lat=dec * u.rad, copy=False))
    loc = _as_location(location)
    frame = ITRS(obstime=obstime) if loc is None else ITRS(obstime=obstime, location=loc)
    xyz = icrs.transform_to(frame).cartesian.xyz.value
    xyz = np.moveaxis(np.asarray(xyz, float), 0, -1)
    return xyz / np.linalg.norm(xyz, axis=-1, keepdims=True)


def itrs_to_radec_deg(u_itrs, obstime, *, location=None):
    """Inverse of :func:`star_unit_vectors_itrs`: apparent ITRS directions -> ICRS (deg).

    The direction is treated as the apparent place of a distant star (aberration and light
    deflection are removed), which is what a star-calibrated WCS or a FITS ``RA``/``DEC``
    header needs. Use the same ``location`` as in the forward call.

    Returns
    -------
    ra_deg, dec_deg : ndarray or float
        ra in [0, 360).
    """
    obstime = obstime if isinstance(obstime, Time) else Time(obstime, scale="utc")
    lon, lat = unit_to_radec(u_itrs)
    rep = UnitSphericalRepresentation(lon=lon * u.rad, lat=lat * u.rad, copy=False)
    loc = _as_location(location)
    frame = ITRS(rep, obstime=obstime) if loc is None else ITRS(
        rep, obstime=obstime, location=loc
    )
    icrs = frame.transform_to(ICRS())
    ra = np.mod(icrs.spherical.lon.to_value(u.deg), 360.0)
    dec = icrs.spherical.lat.to_value(u.deg)
    return ra, dec
