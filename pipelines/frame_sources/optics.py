"""Optics keywords: the focal length in pixels (FOCALPX, the WCS's scale, the lens and pixel
size), else the station file's camera."""

from __future__ import annotations

import math
from collections.abc import Mapping

from schemas import StationFile

from .values import keyword_number

__all__ = ["focal_px_keywords", "frame_focal"]


def focal_px_keywords(header: Mapping, wcs: tuple[float, float, float], notes: list[str]
                      ) -> tuple[float | None, str | None]:
    """The focal length [px] and where from: FOCALPX, the WCS's pixel scale (noted when the
    lens data disagree by over 5 %), FOCALLEN (mm) over XPIXSZ or PIXSIZE1 x XBINNING (um)."""
    g = header.get
    v = keyword_number(g("FOCALPX"))
    if v is not None:
        return v, "FOCALPX"
    _, _, wcs_focal = wcs
    focal_mm = keyword_number(g("FOCALLEN"))
    pixel_um, pixel_src = keyword_number(g("XPIXSZ")), "XPIXSZ"
    if pixel_um is None and keyword_number(g("PIXSIZE1")) is not None:
        binning = keyword_number(g("XBINNING")) or 1.0
        pixel_um, pixel_src = keyword_number(g("PIXSIZE1")) * binning, "PIXSIZE1 x XBINNING"
    lens = (focal_mm * 1000.0 / pixel_um if focal_mm and pixel_um and focal_mm > 0
            and pixel_um > 0 else None)
    if math.isfinite(wcs_focal):
        if lens is not None and abs(lens / wcs_focal - 1) > 0.05:
            notes.append(f"FOCALLEN/{pixel_src} give {lens:.0f} px, the WCS {wcs_focal:.0f} px: "
                         "the WCS's is used")
        return wcs_focal, "the WCS's pixel scale"
    if lens is not None:
        return lens, f"FOCALLEN / {pixel_src}"
    if focal_mm is not None and pixel_um is None:
        notes.append("FOCALLEN without a pixel size (XPIXSZ or PIXSIZE1)")
    return None, None


def frame_focal(header: Mapping, wcs: tuple[float, float, float], sfile: StationFile | None,
                problems: list[str], notes: list[str]) -> tuple[float | None, str | None]:
    """The frame's focal length [px] and where from: its keywords', else the station file's
    (when it gives one); a missing or implausible one (100 to 2,000,000 px) is a problem."""
    focal, focal_key = focal_px_keywords(header, wcs, notes)
    if focal is None and sfile is not None and sfile.focal_given:
        focal, focal_key = sfile.station.camera.focal_px, f"station file {sfile.path}"
    if focal is None:
        problems.append("focal length: no FOCALPX, WCS or FOCALLEN with XPIXSZ / PIXSIZE1; give "
                        "focal_px (or focal_mm and pixel_um) in the station file's [camera]")
    elif not (100.0 <= focal <= 2.0e6):
        problems.append(f"focal length {focal:.6g} px (from {focal_key}) is not plausible "
                        "(100 to 2,000,000 px)")
        focal = None
    return focal, focal_key
