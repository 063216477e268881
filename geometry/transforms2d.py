"""2-D similarity and rigid transforms of image points, fitted in closed form.

The paper moves the predicted star set as a whole by a rotation alpha about its centre of mass
and a translation (dx, dy) (eq. 10): that is a :class:`RigidTransform`. A
:class:`SimilarityTransform` also lets the scale float (a focal-length mismatch). Both map
``dst = s * Rot(angle) @ src + (tx, ty)``.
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
    """``dst = scale * Rot(angle_rad) @ src + (tx, ty)``; the default is the identity."""

    scale: float = 1.0
    angle_rad: float = 0.0
    tx: float = 0.0
    ty: float = 0.0

    def __post_init__(self):
        for attr in ("scale", "angle_rad", "tx", "ty"):
            object.__setattr__(self, attr, float(getattr(self, attr)))
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError("scale must be positive and finite")

    _fixed_scale = False

    @classmethod
    def fit(cls, src, dst, weights=None):
        """Weighted least-squares fit of ``dst ~ T(src)`` (Umeyama 1991, closed form in 2-D).

        Minimises ``sum w_i |T(src_i) - dst_i|^2``; for :class:`RigidTransform` the scale is
        fixed to 1. Needs at least two distinct points.
        """
        src = _points(src, "src")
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
        return cls(scale=scale, angle_rad=angle, tx=float(t[0]), ty=float(t[1]))

    @property
    def matrix(self) -> np.ndarray:
        """2x3 float64 affine matrix mapping src -> dst (as ``cv2.warpAffine`` expects)."""
        c = self.scale * np.cos(self.angle_rad)
        s = self.scale * np.sin(self.angle_rad)
        return np.array([[c, -s, self.tx], [s, c, self.ty]], dtype=np.float64)

    def apply(self, pts):
        """Transform points ``(N, 2)`` (or one point ``(2,)``)."""
        p = np.asarray(pts, float)
        M = self.matrix
        return p @ M[:, :2].T + M[:, 2]

    def inverse(self):
        """The inverse transform (same class)."""
        inv_scale = 1.0 / self.scale
        c, s = np.cos(-self.angle_rad), np.sin(-self.angle_rad)
        tx = -inv_scale * (c * self.tx - s * self.ty)
        ty = -inv_scale * (s * self.tx + c * self.ty)
        return type(self)(scale=inv_scale, angle_rad=-self.angle_rad, tx=tx, ty=ty)

    def compose(self, other):
        """``self o other``: apply ``other`` first, then ``self``."""
        scale = self.scale * other.scale
        angle = self.angle_rad + other.angle_rad
        t = self.apply(np.array([other.tx, other.ty]))
        cls = type(self) if type(self) is type(other) else SimilarityTransform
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
