"""Small geometry of unit vectors shared by the blind solve's codes, index and solver."""

from __future__ import annotations

import numpy as np

from geometry.sky import radec_to_unit


def unit_vectors_deg(ra_deg, dec_deg) -> np.ndarray:
    """ICRS unit vectors (..., 3) of places in degrees."""
    return radec_to_unit(np.radians(np.asarray(ra_deg, float)),
                         np.radians(np.asarray(dec_deg, float)))


def chord(angle_rad):
    """Chord length on the unit sphere of an angle (radians): the distance a k-d tree of unit
    vectors compares."""
    return 2.0 * np.sin(0.5 * np.asarray(angle_rad, float))


def normalize(v):
    """Vectors ``v`` (..., 3) scaled to unit length."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def tangent_basis(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal e1, e2 of the planes tangent at unit vectors ``m`` (..., 3), with
    (e1, e2, m) right-handed."""
    ref = np.where(np.abs(m[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]),
                   np.array([1.0, 0.0, 0.0]))
    e1 = normalize(np.cross(ref, m))
    return e1, np.cross(m, e1)

