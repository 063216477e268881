"""Pinhole camera with an ITRS rotation, and rotation utilities.

DESIGN "Conventions": ``R`` maps an ITRS direction ``u`` to camera coordinates ``c = R u``; the
optical axis is +z, image x grows with the column and y with the row; a direction projects to

    x = xc + f cx / cz,    y = yc + f cy / cz

with f in pixels, pixels 0-based and the centre of the first pixel at (0, 0). The rows of ``R``
are the camera x, y, z axes expressed in ITRS.

This is the paper's eq. 14 with a different bookkeeping. The paper multiplies the star's
direction cosines ``w = (cos DEC cos HA_0, cos DEC sin HA_0, sin DEC)`` by the columns of its
matrix and writes ``(x - xc)/f * c_z + c_x = 0``, i.e. ``x = xc - f c_x/c_z``. Its ``w`` is
also mirrored in y with respect to ITRS (HA_0 = LST_0 - RA grows westward, eq. 13; the ITRS
direction is ``u = diag(1, -1, 1) w``). Hence ``R = diag(-1, -1, 1) @ R_paper.T @
diag(1, -1, 1)``: port the model, not eq. 14's matrix. The paper's nine free entries absorb
such sign flips; an orthonormal R (DESIGN: solve Wahba's problem) cannot, so directions must
come from :func:`geometry.sky.star_unit_vectors_itrs`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.sky import radec_to_unit, star_unit_vectors_itrs, unit_to_radec

__all__ = [
    "Camera",
    "camera_rays",
    "pinhole_pixels",
    "rotation_from_vector",
    "earth_rotation",
    "star_tracking_rotation",
    "quaternion_to_rotation",
    "rotation_angle_between",
    "rotation_from_radec",
    "boresight_and_north_radec",
    "rotation_look_at",
    "rotation_to_quaternion",
]

_ORTHO_TOL = 1e-6


def _check_orthonormal(R: np.ndarray) -> None:
    err = np.max(np.abs(R @ R.T - np.eye(3)))
    if not err < _ORTHO_TOL:
        raise ValueError(f"R is not orthonormal (max |R R^T - I| = {err:.3g})")


def pinhole_pixels(c, focal_px: float, xc: float, yc: float):
    """Pixels ``(x, y)`` of directions ``c`` ``(..., 3)`` in camera axes (eq. 14):
    ``x = xc + f cx/cz``, ``y = yc + f cy/cz``; no check that ``cz > 0``
    (:meth:`Camera.project` makes it)."""
    c = np.asarray(c, float)
    return xc + focal_px * c[..., 0] / c[..., 2], yc + focal_px * c[..., 1] / c[..., 2]


def camera_rays(x, y, focal_px: float, xc: float, yc: float) -> np.ndarray:
    """Unit rays ``(..., 3)`` in camera axes of pixels ``(x, y)``: ``((x - xc)/f, (y - yc)/f,
    1)`` normalised, the inverse of :func:`pinhole_pixels` (:meth:`Camera.unproject` turns
    them into ITRS)."""
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    c = np.stack([(x - xc) / focal_px, (y - yc) / focal_px, np.ones_like(x)], axis=-1)
    c /= np.linalg.norm(c, axis=-1, keepdims=True)
    return c


def rotation_from_vector(w) -> np.ndarray:
    """The rotation matrix ``exp([w]x)`` of a rotation vector ``w`` (axis times angle, rad;
    Rodrigues' formula); ``I + [w]x`` below 1e-12 rad."""
    w = np.asarray(w, float)
    t = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if t < 1e-12:
        return np.eye(3) + K
    K /= t
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole camera (no distortion) oriented in ITRS.

    Attributes
    ----------
    R : (3, 3) array
        Orthonormal (det +1, or -1 for a mirror-reversed camera): ITRS -> camera.
    focal_px : float
        Focal length in pixels (the paper's f, Sec. 3.2: ~79,800 px).
    width, height : int
        Image size in pixels.
    xc, yc : float, optional
        Principal point; defaults to the image centre ((width-1)/2, (height-1)/2).

    Cameras compare by identity (they hold an array); use ``dataclasses.replace`` to derive
    one with other parameters.
    """

    R: np.ndarray
    focal_px: float
    width: int
    height: int
    xc: float | None = None
    yc: float | None = None

    def __post_init__(self):
        R = np.array(self.R, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError("R must be a finite (3, 3) matrix")
        _check_orthonormal(R)
        R.setflags(write=False)
        object.__setattr__(self, "R", R)
        f = float(self.focal_px)
        if not (np.isfinite(f) and f > 0):
            raise ValueError("focal_px must be positive")
        object.__setattr__(self, "focal_px", f)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError("width and height must be positive")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        xc = (self.width - 1) / 2.0 if self.xc is None else float(self.xc)
        yc = (self.height - 1) / 2.0 if self.yc is None else float(self.yc)
        object.__setattr__(self, "xc", xc)
        object.__setattr__(self, "yc", yc)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix [[f, 0, xc], [0, f, yc], [0, 0, 1]]."""
        return np.array([[self.focal_px, 0.0, self.xc], [0.0, self.focal_px, self.yc],
                         [0.0, 0.0, 1.0]])

    @property
    def boresight(self) -> np.ndarray:
        """ITRS unit vector of the optical axis (+z), shape (3,)."""
        return self.R[2].copy()

    @property
    def pixel_scale_arcsec(self) -> float:
        """Angular size of a pixel at the principal point, arcsec."""
        return float(np.degrees(1.0 / self.focal_px) * 3600.0)

    def project(self, u_itrs):
        """Project ITRS directions ``(..., 3)`` (need not be unit) to pixels (eq. 14).

        Returns
        -------
        x, y : ndarray
            Pixel coordinates; NaN where the direction is not in front of the camera.
        in_front : ndarray of bool
            ``cz > 0``.
        """
        c = np.asarray(u_itrs, float) @ self.R.T
        in_front = c[..., 2] > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = pinhole_pixels(c, self.focal_px, self.xc, self.yc)
            x = np.where(in_front, x, np.nan)
            y = np.where(in_front, y, np.nan)
        return x, y, in_front

    def project_points(self, points_km, origin_km):
        """Project ITRS points (km) seen from ``origin_km`` (the station): see :meth:`project`."""
        return self.project(np.asarray(points_km, float) - np.asarray(origin_km, float))

    def unproject(self, x, y):
        """Pixels -> unit ITRS directions of the rays, shape ``(..., 3)``."""
        return camera_rays(x, y, self.focal_px, self.xc, self.yc) @ self.R

    def in_image(self, x, y, margin=0.0):
        """True where (x, y) lies on the sensor, at least ``margin`` px inside its edges.

        The sensor spans [-0.5, width - 0.5) x [-0.5, height - 0.5) (pixel edges); NaN is
        outside.
        """
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        lo = -0.5 + margin
        return (x >= lo) & (x < self.width - 0.5 - margin) & (y >= lo) & (
            y < self.height - 0.5 - margin
        )


def _unit(v, name="vector"):
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if not n > 0:
        raise ValueError(f"{name} must be non-zero")
    return v / n


def rotation_look_at(boresight_itrs, up_itrs, roll_rad=0.0, *, mirrored=False):
    """Camera rotation with the optical axis along ``boresight_itrs``.

    With ``roll_rad = 0`` the component of ``up_itrs`` perpendicular to the boresight appears
    as image "up", i.e. along -y (toward row 0). A positive roll turns image up away from
    ``up`` toward ``up x boresight`` (on the sky with ``up`` = north: toward east, so
    ``roll_rad`` is the position angle of image up, north through east). The image +x axis
    is ``y x z`` (right-handed camera), which on the sky puts east to the left (-x) of north
    for roll 0: the normal view of the sky. ``mirrored=True`` negates the x axis (det R = -1),
    for optics that show the sky mirror-reversed.

    Returns
    -------
    R : (3, 3) ndarray
        Rows = camera x, y, z axes in ITRS.
    """
    z = _unit(boresight_itrs, "boresight")
    up = np.asarray(up_itrs, float)
    up_perp = up - np.dot(up, z) * z
    nrm = np.linalg.norm(up_perp)
    if not nrm > 1e-12 * max(np.linalg.norm(up), 1e-300):
        raise ValueError("up vector is parallel to the boresight")
    up_perp /= nrm
    left = np.cross(up_perp, z)  # "east" when up = north
    image_up = np.cos(roll_rad) * up_perp + np.sin(roll_rad) * left
    y = -image_up
    x = np.cross(y, z)
    if mirrored:
        x = -x
    return np.vstack([x, y, z])


def rotation_from_radec(ra_deg, dec_deg, roll_deg, obstime, *, mirrored=False, location=None):
    """Rotation of a camera pointing at ICRS (ra, dec) at ``obstime``.

    The apparent place of (ra, dec) (as :func:`geometry.sky.star_unit_vectors_itrs`, aberrated)
    projects to the principal point. ``roll_deg`` is the position angle of image up (-y) on
    the sky, measured from ICRS north (the direction of increasing ICRS declination at the
    boresight) through east: roll 0 puts north at -y (up) and east at -x (left); roll 90
    puts east up and north at +x. ``mirrored=True`` gives det R = -1 (east at +x for roll 0).
    """
    ras, decs = boresight_and_north_radec(ra_deg, dec_deg)
    u = star_unit_vectors_itrs(ras, decs, obstime, location=location)
    return rotation_look_at(u[0], u[1] - u[0], np.radians(roll_deg), mirrored=mirrored)


def boresight_and_north_radec(ra_deg, dec_deg):
    """ICRS (ra, dec) deg, as two arrays, of a boresight and of the point 1e-3 rad north of
    it: their apparent directions give :func:`rotation_from_radec` the camera's axes (a
    caller with more stars to transform at that epoch may do them in the same call)."""
    ra = np.radians(float(ra_deg))
    dec = np.radians(float(dec_deg))
    p0 = radec_to_unit(ra, dec)
    e_dec = np.array([-np.sin(dec) * np.cos(ra), -np.sin(dec) * np.sin(ra), np.cos(dec)])
    delta = 1e-3  # rad: a point just north of the boresight defines "north" there
    ra1, dec1 = unit_to_radec(np.cos(delta) * p0 + np.sin(delta) * e_dec)
    return np.degrees([ra, ra1]), np.degrees([dec, dec1])


def rotation_to_quaternion(R):
    """Proper rotation matrix ``(..., 3, 3)`` -> unit quaternion ``(..., 4)``, scalar last.

    ``q = (x, y, z, w)`` (Hamilton, as scipy ``Rotation.from_matrix(R).as_quat()``) with
    ``w >= 0``; ``quaternion_to_rotation(q)`` returns R. Reflections (det -1) are refused.
    Shepperd's method: pivot on the largest of w, |x|, |y|, |z| (stable for all angles).
    """
    R = np.asarray(R, float)
    if np.any(np.linalg.det(R) < 0):
        raise ValueError("a reflection (det R = -1) has no quaternion")
    m = R.reshape(-1, 3, 3)
    d0, d1, d2 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = d0 + d1 + d2
    # 4 * (w^2, x^2, y^2, z^2) ...
    sq = np.stack([1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2, 1 + tr], axis=1)
    k = np.argmax(sq, axis=1)
    # ... and the off-diagonal combinations 4*x*w, 4*y*w, 4*z*w, 4*x*y, 4*x*z, 4*y*z
    xw = m[:, 2, 1] - m[:, 1, 2]
    yw = m[:, 0, 2] - m[:, 2, 0]
    zw = m[:, 1, 0] - m[:, 0, 1]
    xy = m[:, 0, 1] + m[:, 1, 0]
    xz = m[:, 0, 2] + m[:, 2, 0]
    yz = m[:, 1, 2] + m[:, 2, 1]
    rows = np.stack(
        [
            np.stack([sq[:, 0], xy, xz, xw], axis=1),  # pivot x: 4x * (x, y, z, w)
            np.stack([xy, sq[:, 1], yz, yw], axis=1),  # pivot y
            np.stack([xz, yz, sq[:, 2], zw], axis=1),  # pivot z
            np.stack([xw, yw, zw, sq[:, 3]], axis=1),  # pivot w
        ],
        axis=1,
    )
    q = rows[np.arange(m.shape[0]), k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape(R.shape[:-2] + (4,))


def quaternion_to_rotation(q):
    """Quaternion ``(..., 4)`` scalar last (x, y, z, w) -> rotation matrix ``(..., 3, 3)``.

    The quaternion is normalised first.
    """
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def rotation_angle_between(R1, R2):
    """Angle (rad, in [0, pi]) of the rotation ``R1 @ R2.T`` taking R2 to R1 (vectorised).

    Uses atan2 of the antisymmetric and symmetric parts, accurate for tiny angles.
    """
    M = np.asarray(R1, float) @ np.swapaxes(np.asarray(R2, float), -1, -2)
    cos = (np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0
    axis = np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(axis, axis=-1) / 2.0
    return np.arctan2(sin, cos)



def earth_rotation(dt_s):
    """Active rotation about the ITRS z axis by the Earth's turn in ``dt_s`` seconds.

    Shape ``(..., 3, 3)`` for an array of times. A star's ITRS direction turns by the inverse:
    ``u(t0 + dt) = earth_rotation(dt).T @ u(t0)`` (to first order: nutation and polar motion
    over seconds are negligible).
    """
    from geometry.orbits import EARTH_ROTATION_RAD_S

    a = EARTH_ROTATION_RAD_S * np.asarray(dt_s, float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def star_tracking_rotation(R_mid, dt_s):
    """R of a camera on a star-tracking mount ``dt_s`` after the epoch of ``R_mid``.

    The camera is fixed on the sky, so in ITRS it turns with the Earth:
    ``R(t) = R(t_mid) Rz(omega (t - t_mid))``; stars stay put in its image, a satellite streaks.
    """
    return np.asarray(R_mid, float) @ earth_rotation(dt_s)
