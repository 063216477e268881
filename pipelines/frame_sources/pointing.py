"""Pointing keywords: where a frame looks (its WCS's centre, else the RA/Dec keywords of the
capture program or mount, else ``--pointing``, else nowhere: solved blind)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from astropy import units as u
from astropy.coordinates import FK5, ICRS, SkyCoord
from astropy.time import Time

from .values import keyword_angle_deg, keyword_number

__all__ = ["wcs_centre", "pointing_keywords", "frame_pointing"]


def wcs_centre(header: Mapping, shape: tuple[int, int] | None) -> tuple[float, float, float]:
    """(ra, dec, focal_px) at the image centre from a FITS WCS (TAN), or NaNs.

    A small gnomonic evaluation of CRVAL/CRPIX/CD (or PC x CDELT): the centre and the scale
    are what ingest needs, and astropy.wcs would choke on the half-written SIP headers some
    programs leave (e.g. keywords with their first letter cut off).
    """
    g = header.get
    nan = (math.nan, math.nan, math.nan)
    ctype1, ctype2 = str(g("CTYPE1", "")), str(g("CTYPE2", ""))
    if not (ctype1.startswith("RA---TAN") and ctype2.startswith("DEC--TAN")) or shape is None:
        return nan
    vals = [keyword_number(g(k)) for k in ("CRVAL1", "CRVAL2", "CRPIX1", "CRPIX2")]
    cd = [keyword_number(g(k)) for k in ("CD1_1", "CD1_2", "CD2_1", "CD2_2")]
    if any(v is None for v in cd):
        pc = [keyword_number(g(k, d)) for k, d in (("PC1_1", 1.0), ("PC1_2", 0.0), ("PC2_1", 0.0),
                                             ("PC2_2", 1.0))]
        cdelt = [keyword_number(g("CDELT1")), keyword_number(g("CDELT2"))]
        if any(v is None for v in pc + cdelt):
            return nan
        cd = [pc[0] * cdelt[0], pc[1] * cdelt[0], pc[2] * cdelt[1], pc[3] * cdelt[1]]
    if any(v is None or not math.isfinite(v) for v in vals + cd):
        return nan
    ra0, dec0, crpix1, crpix2 = (math.radians(vals[0]), math.radians(vals[1]), vals[2], vals[3])
    det = cd[0] * cd[3] - cd[1] * cd[2]
    if det == 0:
        return nan
    # FITS pixels are 1-based: the centre of a (rows, cols) image is ((cols+1)/2, (rows+1)/2)
    dx, dy = (shape[1] + 1) / 2.0 - crpix1, (shape[0] + 1) / 2.0 - crpix2
    xi = math.radians(cd[0] * dx + cd[1] * dy)
    eta = math.radians(cd[2] * dx + cd[3] * dy)
    denom = math.cos(dec0) - eta * math.sin(dec0)
    ra = ra0 + math.atan2(xi, denom)
    dec = math.atan2(math.sin(dec0) + eta * math.cos(dec0), math.hypot(xi, denom))
    focal = 1.0 / math.radians(math.sqrt(abs(det)))
    return math.degrees(ra) % 360.0, math.degrees(dec), focal


def pointing_keywords(header: Mapping, wcs: tuple[float, float, float], problems: list[str],
                      notes: list[str]
                      ) -> tuple[float | None, float | None, str | None]:
    """(RA, Dec) [deg, ICRS] and their keywords: the WCS's centre, RA/DEC, OBJCTRA/OBJCTDEC,
    RA-MNT/DEC-MNT, RA_OBJ/DEC_OBJ (an EQUINOX other than 2000 precessed, FK5, to ICRS);
    (None, None, None) if none is there, (None, None, key) if the one there is not valid."""
    g = header.get
    ra, dec, _ = wcs
    if math.isfinite(ra) and -90 <= dec <= 90:
        return ra, dec, "the frame's WCS (CRVAL, CRPIX, CD)"
    for ra_k, dec_k, hours_if_number in (("RA", "DEC", False), ("OBJCTRA", "OBJCTDEC", True),
                                        ("RA-MNT", "DEC-MNT", False), ("RA_OBJ", "DEC_OBJ",
                                                                       False)):
        if g(ra_k) is None and g(dec_k) is None:
            continue
        ra = keyword_angle_deg(g(ra_k), u.hourangle, u.hourangle if hours_if_number else u.deg)
        dec = keyword_angle_deg(g(dec_k), u.deg, u.deg)
        if ra is None or dec is None or not -90 <= dec <= 90:
            problems.append(f"pointing: {ra_k} = {g(ra_k)!r}, {dec_k} = {g(dec_k)!r} is not a "
                            "valid RA / Dec")
            return None, None, ra_k
        equinox = keyword_number(g("EQUINOX"))
        if equinox is not None and abs(equinox - 2000.0) > 0.01 and 1800 < equinox < 2200:
            c = SkyCoord(ra * u.deg, dec * u.deg, frame=FK5(equinox=Time(equinox,
                                                                          format="jyear")))
            c = c.transform_to(ICRS())
            ra, dec = float(c.ra.deg), float(c.dec.deg)
            notes.append(f"pointing {ra_k}/{dec_k} precessed from equinox {equinox:g} to ICRS")
        return ra % 360.0, dec, f"{ra_k}/{dec_k}"
    return None, None, None


def frame_pointing(header: Mapping, wcs: tuple[float, float, float],
                   pointing: tuple[float, float] | None, problems: list[str],
                   notes: list[str]) -> tuple[float | None, float | None, str | None]:
    """(RA, Dec, where from): the keywords', else ``pointing`` (``--pointing``), else NaNs
    (the frame is solved blind, noted)."""
    ra, dec, pointing_key = pointing_keywords(header, wcs, problems, notes)
    if ra is None and pointing_key is None:
        if pointing is not None:
            ra, dec = pointing
            pointing_key = "--pointing"
        else:
            ra = dec = math.nan
            pointing_key = "nowhere (no pointing guess: the frame will be solved blind)"
            notes.append("pointing: no RA/DEC, OBJCTRA/OBJCTDEC, RA-MNT/DEC-MNT or WCS: the "
                         "frame is solved blind (--pointing RA DEC gives a guess)")
    return ra, dec, pointing_key
