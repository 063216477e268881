"""A blind solve's result: :class:`BlindSolution`, its camera rotation and its FITS TAN WCS
(see the package docstring, "Conventions")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.sky import radec_to_unit, unit_to_radec


@dataclass(frozen=True)
class BlindSolution:
    """Where a frame points (ICRS, gnomonic about the image centre), from :func:`solve_blind`.

    Attributes
    ----------
    ra_deg, dec_deg : float
        ICRS direction of the image centre pixel ((W-1)/2, (H-1)/2).
    roll_deg : float
        Position angle (from north through east, [0, 360)) of the image's +y axis
        (increasing row) at the centre.
    focal_px : float
        Fitted focal length (pixels).
    mirrored : bool
        True when the frame is the mirror image of what a det +1 camera sees (R has det -1;
        the WCS CD matrix has a negative determinant).
    n_matched : int
        Sources matched to index stars.
    matched_source_index, matched_star_index : (n_matched,) int64
        Rows of ``sources_xy`` and of the arrays given to :func:`build_index`.
    rms_px : float
        RMS distance between the matched sources and their projected stars.
    log10_false_alarm : float
        log10 of the chance that so many matches arise at random (times the hypotheses
        tried).
    """

    ra_deg: float
    dec_deg: float
    roll_deg: float
    focal_px: float
    mirrored: bool
    n_matched: int
    matched_source_index: np.ndarray
    matched_star_index: np.ndarray
    rms_px: float
    log10_false_alarm: float = float("nan")


def solution_rotation(sol: BlindSolution) -> np.ndarray:
    """The (3, 3) matrix R mapping an ICRS unit vector u to camera axes ``c = R u`` (DESIGN's
    camera model with ICRS in place of ITRS); det R = -1 for a mirrored frame."""
    a, d, r = np.radians([sol.ra_deg, sol.dec_deg, sol.roll_deg])
    b = radec_to_unit(a, d)
    e = np.array([-np.sin(a), np.cos(a), 0.0])
    n = np.array([-np.sin(d) * np.cos(a), -np.sin(d) * np.sin(a), np.cos(d)])
    y = np.sin(r) * e + np.cos(r) * n
    x = (-1.0 if sol.mirrored else 1.0) * (np.cos(r) * e - np.sin(r) * n)
    return np.stack([x, y, b])


def solution_wcs(sol: BlindSolution, width: int, height: int) -> dict[str, float | str]:
    """FITS TAN WCS keywords of a solution: CTYPE, CRVAL (deg), CRPIX (1-based: the centre
    pixel + 1), CD (deg/px), RADESYS. ``CD = s [[p cos r, sin r], [-p sin r, cos r]]`` with
    ``s = (180/pi)/focal_px``, ``r = roll``, ``p = -1`` if mirrored else +1."""
    s = np.degrees(1.0 / sol.focal_px)
    r = np.radians(sol.roll_deg)
    p = -1.0 if sol.mirrored else 1.0
    return {"CTYPE1": "RA---TAN", "CTYPE2": "DEC--TAN", "RADESYS": "ICRS",
            "CRVAL1": float(sol.ra_deg), "CRVAL2": float(sol.dec_deg),
            "CRPIX1": (width - 1) / 2.0 + 1.0, "CRPIX2": (height - 1) / 2.0 + 1.0,
            "CD1_1": float(s * p * np.cos(r)), "CD1_2": float(s * np.sin(r)),
            "CD2_1": float(-s * p * np.sin(r)), "CD2_2": float(s * np.cos(r))}



def rotation_pointing(R: np.ndarray) -> tuple[float, float, float]:
    """(ra, dec, roll) in degrees of a camera rotation (see :class:`BlindSolution`)."""
    ra, dec = unit_to_radec(R[2])
    e = np.array([-np.sin(ra), np.cos(ra), 0.0])
    n = np.array([-np.sin(dec) * np.cos(ra), -np.sin(dec) * np.sin(ra), np.cos(dec)])
    roll = np.degrees(np.arctan2(R[1] @ e, R[1] @ n)) % 360.0
    return float(np.degrees(ra) % 360.0), float(np.degrees(dec)), float(roll)
