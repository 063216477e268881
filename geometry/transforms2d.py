"""2-D similarity and rigid transforms of image points, fitted in closed form.

The paper moves the predicted star set as a whole by a rotation alpha about its centre of mass
and a translation (dx, dy) (eq. 10): that is a :class:`RigidTransform`. A
:class:`SimilarityTransform` also lets the scale float (a focal-length mismatch). Both map
``dst = s * Rot(angle) @ src + (tx, ty)``, or with ``mirror``, ``dst = s * Rot(angle) @
diag(1, -1) @ src + (tx, ty)``: between a camera that sees the sky mirror-reversed (an odd
number of reflections in its optics) and one that does not, the star field is mirrored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RigidTransform", "SimilarityTransform"]


def _points(p, name):
    p = np.asarray(p, float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {p.shape}")
    return p


@dataclass(frozen=True)
class SimilarityTransform:
    """``dst = scale * Rot(angle_rad) @ [diag(1, -1) if mirror] @ src + (tx, ty)``; the
    default is the identity."""

    scale: float = 1.0
    angle_rad: float = 0.0
    tx: float = 0.0
    ty: float = 0.0
    mirror: bool = False

    def __post_init__(self):
        for attr in ("scale", "angle_rad", "tx", "ty"):
            object.__setattr__(self, attr, float(getattr(self, attr)))
        object.__setattr__(self, "mirror", bool(self.mirror))
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError("scale must be positive and finite")

    _fixed_scale = False

    @classmethod
    def fit(cls, src, dst, weights=None, mirror: bool = False):
        """Weighted least-squares fit of ``dst ~ T(src)`` (Umeyama 1991, closed form in 2-D).

        Minimises ``sum w_i |T(src_i) - dst_i|^2``; for :class:`RigidTransform` the scale is
        fixed to 1; with ``mirror`` the transform includes the reflection ``y -> -y`` first.
        Needs at least two distinct points.
        """
        src = _points(src, "src")
        if mirror:
            src = src * np.array([1.0, -1.0])
        dst = _points(dst, "dst")
        if src.shape != dst.shape:
            raise ValueError("src and dst must have the same shape")
        w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
        if w.shape != (len(src),) or np.any(w < 0) or not np.sum(w) > 0:
            raise ValueError("weights must be (N,), non-negative, not all zero")
        if np.count_nonzero(w) < 2:
            raise ValueError("need at least two weighted points")
        wn = w / np.sum(w)
        ms = wn @ src
        md = wn @ dst
        s0 = src - ms
        d0 = dst - md
        a = np.sum(wn * (s0[:, 0] * d0[:, 0] + s0[:, 1] * d0[:, 1]))  # sum w s.d
        b = np.sum(wn * (s0[:, 0] * d0[:, 1] - s0[:, 1] * d0[:, 0]))  # sum w s x d
        var_s = np.sum(wn * np.sum(s0 * s0, axis=1))
        if not var_s > 0:
            raise ValueError("source points are all identical")
        angle = float(np.arctan2(b, a))
        scale = 1.0 if cls._fixed_scale else float(np.hypot(a, b) / var_s)
        c, s = np.cos(angle), np.sin(angle)
        t = md - scale * np.array([c * ms[0] - s * ms[1], s * ms[0] + c * ms[1]])
        return cls(scale=scale, angle_rad=angle, tx=float(t[0]), ty=float(t[1]),
                   mirror=mirror)

    @property
    def matrix(self) -> np.ndarray:
        """2x3 float64 affine matrix mapping src -> dst (as ``cv2.warpAffine`` expects)."""
        c = self.scale * np.cos(self.angle_rad)
        s = self.scale * np.sin(self.angle_rad)
        f = -1.0 if self.mirror else 1.0
        return np.array([[c, -s * f, self.tx], [s, c * f, self.ty]], dtype=np.float64)

    @classmethod
    def _from_matrix(cls, m: np.ndarray):
        """The transform of a 2x3 matrix that is a (mirrored) similarity of this class."""
        a = np.asarray(m, float)[:, :2]
        mirror = bool(np.linalg.det(a) < 0)
        r = a * np.array([1.0, -1.0]) if mirror else a  # s Rot
        scale = float(np.sqrt(abs(np.linalg.det(r))))
        angle = float(np.arctan2(r[1, 0], r[0, 0]))
        if cls._fixed_scale:
            scale = 1.0
        return cls(scale=scale, angle_rad=angle, tx=float(m[0, 2]), ty=float(m[1, 2]),
                   mirror=mirror)

    def apply(self, pts):
        """Transform points ``(N, 2)`` (or one point ``(2,)``)."""
        p = np.asarray(pts, float)
        M = self.matrix
        return p @ M[:, :2].T + M[:, 2]

    def inverse(self):
        """The inverse transform (same class)."""
        if self.mirror:  # (s Rot F)^-1 = F Rot(-a) / s = Rot(a) F / s
            a = np.linalg.inv(self.matrix[:, :2])
            t = -a @ np.array([self.tx, self.ty])
            return type(self)(scale=1.0 / self.scale, angle_rad=self.angle_rad,
                              tx=float(t[0]), ty=float(t[1]), mirror=True)
        inv_scale = 1.0 / self.scale
        c, s = np.cos(-self.angle_rad), np.sin(-self.angle_rad)
        tx = -inv_scale * (c * self.tx - s * self.ty)
        ty = -inv_scale * (s * self.tx + c * self.ty)
        return type(self)(scale=inv_scale, angle_rad=-self.angle_rad, tx=tx, ty=ty)

    def compose(self, other):
        """``self o other``: apply ``other`` first, then ``self``."""
        cls = type(self) if type(self) is type(other) else SimilarityTransform
        if self.mirror or other.mirror:
            m = np.vstack([self.matrix, [0.0, 0.0, 1.0]]) @ np.vstack([other.matrix,
                                                                       [0.0, 0.0, 1.0]])
            return cls._from_matrix(m[:2])
        scale = self.scale * other.scale
        angle = self.angle_rad + other.angle_rad
        t = self.apply(np.array([other.tx, other.ty]))
        return cls(scale=scale, angle_rad=angle, tx=float(t[0]), ty=float(t[1]))

    def residuals(self, src, dst):
        """``T(src) - dst``, shape (N, 2)."""
        return self.apply(_points(src, "src")) - _points(dst, "dst")

    def rms(self, src, dst) -> float:
        """Root-mean-square residual length, ``sqrt(mean |T(src) - dst|^2)``, px."""
        r = self.residuals(src, dst)
        return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


@dataclass(frozen=True)
class RigidTransform(SimilarityTransform):
    """Rotation + translation (paper eq. 10); ``scale`` is always 1."""

    _fixed_scale = True

    def __post_init__(self):
        super().__post_init__()
        if self.scale != 1.0:
            raise ValueError("RigidTransform has scale 1")
