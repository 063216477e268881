"""A FITS TAN WCS for each calibrated frame, so the frame opens in DS9 or astropy with ICRS
coordinates.

The calibration maps a pixel to an *apparent* ITRS direction (``R``, ``f``, principal point);
a catalog star's ICRS place differs from it by aberration, precession, nutation and Earth
rotation, which over a field of a degree is a rotation plus a few hundredths of a pixel. So the
WCS is built by sampling: a grid of pixels is unprojected through the camera, taken back to
ICRS (:func:`geometry.itrs_to_radec_deg`, which removes the aberration), and the TAN
projection around the principal point's ICRS place is fitted by least squares for its CD
matrix (CRPIX = principal point + 1: FITS pixels are 1-based).
"""

from __future__ import annotations

import numpy as np
from astropy.io import fits
from astropy.wcs import WCS

from geometry import Camera, itrs_to_radec_deg

__all__ = ["fit_tan_wcs", "wcs_columns", "wcs_from_row", "WCS_COLUMNS"]

WCS_COLUMNS = ("wcs_crpix1", "wcs_crpix2", "wcs_crval1_deg", "wcs_crval2_deg",
               "wcs_cd11_deg", "wcs_cd12_deg", "wcs_cd21_deg", "wcs_cd22_deg")


def _tangent(ra, dec, ra0, dec0):
    """Gnomonic standard coordinates (deg) of (ra, dec) around (ra0, dec0), all in deg."""
    ra, dec, ra0, dec0 = (np.radians(v) for v in (ra, dec, ra0, dec0))
    cosc = np.sin(dec0) * np.sin(dec) + np.cos(dec0) * np.cos(dec) * np.cos(ra - ra0)
    xi = np.cos(dec) * np.sin(ra - ra0) / cosc
    eta = (np.cos(dec0) * np.sin(dec) - np.sin(dec0) * np.cos(dec) * np.cos(ra - ra0)) / cosc
    return np.degrees(xi), np.degrees(eta)


def fit_tan_wcs(camera: Camera, t_mid, location, grid: int = 7,
                to_icrs=None) -> dict[str, float]:
    """The TAN WCS of a calibrated camera, as the ``wcs_*`` columns of ``calibrations``.

    ``to_icrs``, if given, maps apparent ITRS directions (N, 3) at ``t_mid`` to ICRS (ra,
    dec) deg in place of astropy (or returns None to leave it to astropy): a run of frames
    reuses one rigorous transform (:meth:`algorithms.astrometry.calibrate.SkyCache.icrs_deg`).
    """
    xs = np.linspace(0, camera.width - 1, grid)
    ys = np.linspace(0, camera.height - 1, grid)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    gx = np.concatenate([[camera.xc], gx])
    gy = np.concatenate([[camera.yc], gy])
    rays = camera.unproject(gx, gy)
    radec = to_icrs(rays) if to_icrs is not None else None
    ra, dec = radec if radec is not None else itrs_to_radec_deg(rays, t_mid,
                                                                  location=location)
    ra0, dec0 = float(ra[0]), float(dec[0])
    xi, eta = _tangent(ra, dec, ra0, dec0)
    A = np.stack([gx - camera.xc, gy - camera.yc], axis=1)
    cd1, *_ = np.linalg.lstsq(A, xi, rcond=None)
    cd2, *_ = np.linalg.lstsq(A, eta, rcond=None)
    return {"wcs_crpix1": camera.xc + 1.0, "wcs_crpix2": camera.yc + 1.0,
            "wcs_crval1_deg": ra0, "wcs_crval2_deg": dec0,
            "wcs_cd11_deg": float(cd1[0]), "wcs_cd12_deg": float(cd1[1]),
            "wcs_cd21_deg": float(cd2[0]), "wcs_cd22_deg": float(cd2[1])}


def wcs_columns(row) -> dict[str, float]:
    return {k: float(row[k]) for k in WCS_COLUMNS}


def wcs_from_row(row, header: bool = False):
    """An astropy ``WCS`` (or, with ``header=True``, FITS cards) from a calibrations row."""
    h = fits.Header()
    h["WCSAXES"] = 2
    h["CTYPE1"], h["CTYPE2"] = "RA---TAN", "DEC--TAN"
    h["CUNIT1"], h["CUNIT2"] = "deg", "deg"
    h["RADESYS"] = "ICRS"
    h["CRPIX1"], h["CRPIX2"] = float(row["wcs_crpix1"]), float(row["wcs_crpix2"])
    h["CRVAL1"], h["CRVAL2"] = float(row["wcs_crval1_deg"]), float(row["wcs_crval2_deg"])
    h["CD1_1"], h["CD1_2"] = float(row["wcs_cd11_deg"]), float(row["wcs_cd12_deg"])
    h["CD2_1"], h["CD2_2"] = float(row["wcs_cd21_deg"]), float(row["wcs_cd22_deg"])
    return h if header else WCS(h)
