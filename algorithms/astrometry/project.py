"""Projection of the reference stars into the image (paper Sec. 4.3, eq. 4-9).

The paper projects catalog (RA, Dec) onto a tangent plane around the stars' mean position and
scales by f (eq. 4-9): only the relative geometry of the star set matters, since the search
(eq. 10-12) absorbs the unknown offset and rotation. We do the same with the rigorous model:
the stars' *apparent* ITRS directions at mid-exposure (aberration included: ~20 arcsec = 8 px
at f ~ 79,800 px) projected through a *nominal camera* that looks at the header's pointing
guess (RA/DEC) with roll 0 and the header's focal length. The nominal camera's principal point
is the image centre, so the search's (dx, dy) is the pointing error in pixels and alpha the
roll of the camera (about the image centre).
"""

from __future__ import annotations

import numpy as np

from geometry import Camera, rotation_from_radec, rotation_look_at, star_unit_vectors_itrs
from geometry.camera import boresight_and_north_radec

__all__ = ["reference_directions", "nominal_camera", "directions_and_nominal_camera",
           "predict_pixels", "tangent_plane_pixels"]


def reference_directions(ra_deg, dec_deg, t_mid, location) -> np.ndarray:
    """Apparent topocentric ITRS unit vectors (N, 3) of catalog stars at ``t_mid``.

    Positions are taken at the epoch the reference-star table gives them (the catalog stage
    applies proper motions); the rest is the rigorous astropy chain.
    """
    return star_unit_vectors_itrs(np.asarray(ra_deg, float), np.asarray(dec_deg, float),
                                  t_mid, location=location).reshape(-1, 3)


def nominal_camera(ra_deg: float, dec_deg: float, t_mid, location, focal_px: float,
                   width: int, height: int) -> Camera:
    """Camera looking at the header's pointing guess, roll 0, not mirrored."""
    R = rotation_from_radec(ra_deg, dec_deg, 0.0, t_mid, location=location)
    return Camera(R, focal_px, width, height)


def directions_and_nominal_camera(ra_deg, dec_deg, pointing, t_mid, location,
                                  focal_px: float, width: int, height: int):
    """:func:`reference_directions` of the stars and :func:`nominal_camera` of ``pointing``
    (ICRS ra, dec deg; None: no camera) in one astropy transform: its fixed cost (~3 ms) is
    paid once, and each direction is computed element by element as it would be alone."""
    if pointing is None:
        return reference_directions(ra_deg, dec_deg, t_mid, location), None
    ra, dec = np.asarray(ra_deg, float).ravel(), np.asarray(dec_deg, float).ravel()
    ras, decs = boresight_and_north_radec(*pointing)
    u = star_unit_vectors_itrs(np.concatenate([ra, ras]), np.concatenate([dec, decs]), t_mid,
                               location=location).reshape(-1, 3)
    # each part laid out as its own transform returns it (column-major rows of 3)
    stars, axes = np.asfortranarray(u[:len(ra)]), np.asfortranarray(u[len(ra):])
    R = rotation_look_at(axes[0], axes[1] - axes[0], np.radians(0.0), mirrored=False)
    return stars, Camera(R, focal_px, width, height)


def predict_pixels(camera: Camera, u_itrs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (N, 2) of directions through ``camera`` and the in-front mask."""
    x, y, front = camera.project(u_itrs)
    return np.stack([x, y], axis=-1), front


def tangent_plane_pixels(ra_deg, dec_deg, focal_px: float, width: int,
                         height: int) -> np.ndarray:
    """The paper's eq. 4-9: tangent-plane approximation around the mean (RA, Dec).

    Kept for comparison: RA grows to the east, i.e. to -x in a normal (not mirrored) view of
    the sky, which the paper's eq. 8 ignores (its search absorbs the reflection only if it
    also tries mirrored patterns). Returns (N, 2) pixels.
    """
    ra = np.radians(np.asarray(ra_deg, float))
    dec = np.radians(np.asarray(dec_deg, float))
    ra_m = np.angle(np.mean(np.exp(1j * ra)))  # eq. 4, on the circle
    dec_m = np.mean(dec)  # eq. 5 (the paper writes a sum; it means the mean)
    gamma = np.angle(np.exp(1j * (ra - ra_m))) * np.cos(dec_m)  # eq. 6
    phi = dec - dec_m  # eq. 7
    return np.stack([gamma * focal_px + width / 2.0, phi * focal_px + height / 2.0], axis=-1)
