"""Epipolar geometry between the two stations' cameras (paper Sec. 6).

For a left-image point, the right-image correspondent lies on the projection of the left
ray. The paper computes that line from the fundamental matrix; here the preferred form is the
segment between the projections of the ray's points at the range gate (15,000-50,000 km from
the left station, Sec. 6): it is exact, needs no epipole (which lies far outside the image for
a 36.5 km baseline viewing objects at 20,000 km: all epipolar lines in a frame are nearly
parallel), and bounds where the match may be. ``fundamental_matrix`` gives the same lines for
all depths (see its docstring).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "EpipolarSegment",
    "epipolar_line_from_fundamental",
    "epipolar_segment",
    "fundamental_matrix",
    "line_intersection",
    "point_line_distance",
]


class EpipolarSegment(NamedTuple):
    """Right-image epipolar segment of left-image points."""

    start: np.ndarray  # (N, 2) px: projection of the ray at range_min_km
    end: np.ndarray  # (N, 2) px: projection at range_max_km
    line: np.ndarray  # (N, 3) (a, b, c): a x + b y + c = 0, a^2 + b^2 = 1


def _normalise_lines(lines):
    lines = np.asarray(lines, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return lines / np.hypot(lines[..., 0], lines[..., 1])[..., None]


def epipolar_segment(
    cam_l, o_l_km, x_l, y_l, cam_r, o_r_km, range_min_km=15000.0, range_max_km=50000.0
) -> EpipolarSegment:
    """Projection in the right image of the left ray between two ranges from the left station.

    Returns arrays with a leading axis N (N = 1 for scalars). The line's orientation: (a, b) is
    the unit normal to the left of the direction start -> end (image axes). Points of the ray
    behind the right camera give NaN.
    """
    if not 0 < range_min_km < range_max_km:
        raise ValueError("need 0 < range_min_km < range_max_km")
    x_l, y_l = np.broadcast_arrays(np.atleast_1d(np.asarray(x_l, float)),
                                   np.atleast_1d(np.asarray(y_l, float)))
    o_l = np.asarray(o_l_km, float)
    o_r = np.asarray(o_r_km, float)
    d = cam_l.unproject(x_l, y_l)
    x1, y1, _ = cam_r.project(o_l + range_min_km * d - o_r)
    x2, y2, _ = cam_r.project(o_l + range_max_km * d - o_r)
    line = np.stack([y1 - y2, x2 - x1, x1 * y2 - x2 * y1], axis=-1)
    return EpipolarSegment(
        np.stack([x1, y1], axis=-1), np.stack([x2, y2], axis=-1), _normalise_lines(line)
    )


def point_line_distance(a, b, c, x, y, *, signed=False):
    """Distance from (x, y) to the line ``a x + b y + c = 0`` (any scale of (a, b, c))."""
    a, b, c, x, y = (np.asarray(v, float) for v in (a, b, c, x, y))
    dist = (a * x + b * y + c) / np.hypot(a, b)
    return dist if signed else np.abs(dist)


def line_intersection(line1, line2):
    """Intersection (x, y) of lines given as (..., 3) coefficients (a, b, c).

    Parallel lines give NaN. Used for the epipolar line x the blob's elongation axis (Sec. 6).
    """
    p = np.cross(np.asarray(line1, float), np.asarray(line2, float))
    w = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        bad = np.abs(w) <= 1e-15 * np.maximum(np.abs(p[..., 0]), np.abs(p[..., 1]))
        x = np.where(bad, np.nan, p[..., 0] / w)
        y = np.where(bad, np.nan, p[..., 1] / w)
    return x, y


def _skew(t):
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def fundamental_matrix(cam_l, o_l_km, cam_r, o_r_km):
    """Fundamental matrix F (3x3, Frobenius norm 1): ``[x_r, y_r, 1] F [x_l, y_l, 1]^T = 0``.

    From the camera model ``c = R (X - o)``: ``c_r = R_r R_l^T c_l - R_r (o_r - o_l)``, so with
    the relative rotation ``M = R_r R_l^T``, ``t = -R_r (o_r - o_l)`` (km), the essential
    matrix is ``E = [t]_x M`` and ``F = K_r^-T E K_l^-1``. The right-image epipolar line of a
    left point is ``F x_l`` (:func:`epipolar_line_from_fundamental`). This is exact for points
    at any distance and for mirrored cameras (det R = -1) too; its lines agree with
    :func:`epipolar_segment`'s to ~1e-11 px on the paper's geometry, but carry no range gate,
    which is why the matching stage prefers the segment.
    """
    o_l = np.asarray(o_l_km, float)
    o_r = np.asarray(o_r_km, float)
    M = cam_r.R @ cam_l.R.T
    t = -cam_r.R @ (o_r - o_l)
    E = _skew(t) @ M
    F = np.linalg.inv(cam_r.K).T @ E @ np.linalg.inv(cam_l.K)
    return F / np.linalg.norm(F)


def epipolar_line_from_fundamental(F, x_l, y_l):
    """Right-image epipolar lines ``F [x_l, y_l, 1]``, normalised so a^2 + b^2 = 1: (N, 3)."""
    x_l, y_l = np.broadcast_arrays(np.atleast_1d(np.asarray(x_l, float)),
                                   np.atleast_1d(np.asarray(y_l, float)))
    pts = np.stack([x_l, y_l, np.ones_like(x_l)], axis=-1)
    return _normalise_lines(pts @ np.asarray(F, float).T)
