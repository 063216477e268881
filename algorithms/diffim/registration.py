"""The transform between the matched reference stars of two frames (paper Sec. 5, first step).

The paper fits a rotation and a translation between the left and the right star positions by
least squares. The two telescopes' focal lengths differ by 0.08 % (Sec. 3.2), about 1 px across
the frame: on the paper's Table 1 the rigid fit leaves 0.59 px rms and a similarity (the scale
free) 0.21 px (``tests/test_geometry_transforms2d.py``), so the similarity is the default. The
fits themselves are :class:`geometry.SimilarityTransform` / :class:`geometry.RigidTransform`;
this module pairs the stars, rejects outliers and judges the registration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from geometry import RigidTransform, SimilarityTransform

__all__ = ["Registration", "RegistrationError", "TRANSFORMS", "frame_stars", "common_stars",
           "fit_registration"]

TRANSFORMS = {"similarity": SimilarityTransform, "rigid": RigidTransform}


class RegistrationError(ValueError):
    """Too few common stars to fit a transform."""


def frame_stars(matches: pd.DataFrame, frame_id: str, flag: str = "ok") -> pd.DataFrame:
    """The refined pixel positions of one frame's matched stars, indexed by ``star_id``.

    ``matches`` has the columns of the ``star_matches`` artifact; only rows with ``flag``
    (the star matching's "found a star here" flag) and finite positions are kept, the first
    row of a star seen twice. (In numpy: the pandas filters cost ~2 ms a frame.)
    """
    x = matches["x_px"].to_numpy(np.float64)
    y = matches["y_px"].to_numpy(np.float64)
    keep = ((matches["frame_id"].to_numpy(object) == frame_id)
            & (matches["flag"].to_numpy(object) == flag) & np.isfinite(x) & np.isfinite(y))
    ids, first = np.unique(matches["star_id"].to_numpy()[keep], return_index=True)
    xy = np.column_stack([x[keep][first], y[keep][first]])
    return pd.DataFrame(xy, columns=_XY, index=pd.Index(ids, name="star_id"))


def common_stars(src: pd.DataFrame, dst: pd.DataFrame) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """Stars found in both frames: (star ids, src positions (N, 2), dst positions (N, 2)).

    ``src``, ``dst`` as :func:`frame_stars` gives them (sorted, unique ``star_id``)."""
    ids, a, b = np.intersect1d(src.index.to_numpy(), dst.index.to_numpy(),
                               return_indices=True)
    return ids, _positions(src)[a], _positions(dst)[b]


_XY = ["x_px", "y_px"]


def _positions(stars: pd.DataFrame) -> np.ndarray:
    """(N, 2) x_px, y_px (selecting the columns costs 0.15 ms where they are the only ones)."""
    return (stars.to_numpy(float) if list(stars.columns) == _XY
            else stars[_XY].to_numpy(float))


@dataclass(frozen=True)
class Registration:
    """A fitted star transform ``dst ~ transform(src)`` and how well it fits."""

    transform: SimilarityTransform
    kind: str
    n_common: int
    inliers: np.ndarray  # bool (n_common,)
    rms_px: float  # over the inliers
    max_px: float  # largest inlier residual

    @property
    def n_used(self) -> int:
        return int(np.count_nonzero(self.inliers))


def fit_registration(src, dst, kind: str = "similarity", *, clip: float = 4.0,
                     floor_px: float = 0.5, max_iter: int = 5) -> Registration:
    """Least-squares transform from ``src`` to ``dst`` star positions, outliers rejected.

    After each fit, stars whose residual exceeds ``max(clip * 1.4826 * median residual,
    floor_px)`` are left out and the fit repeated, until the set is stable (a mismatched
    star, a star blended in one frame only). At least three stars stay in (two when only two
    are given). A mirrored transform is fitted too and kept when it is clearly better (a
    camera that sees the sky mirror-reversed paired with one that does not).

    Raises
    ------
    RegistrationError
        Fewer than two common stars.
    """
    if kind not in TRANSFORMS:
        raise ValueError(f"transform {kind!r}: use one of {sorted(TRANSFORMS)}")
    cls = TRANSFORMS[kind]
    src = np.asarray(src, float).reshape(-1, 2)
    dst = np.asarray(dst, float).reshape(-1, 2)
    n = len(src)
    if n < 2:
        raise RegistrationError(f"{n} common star(s): a transform needs at least 2")
    best = None
    for mirror in (False, True):
        tr, inl, res = _robust_fit(cls, src, dst, mirror, clip, floor_px, max_iter)
        rms = float(np.sqrt(np.mean(res[inl] ** 2)))
        reg = Registration(tr, kind, n, inl, rms, float(np.max(res[inl])))
        # mirrored only when it is clearly the better model: one station's optics reflect
        # the sky an odd number of times, the other's an even number (a diagonal mirror)
        if best is None or (reg.n_used >= best.n_used and reg.rms_px < best.rms_px / 3.0):
            best = reg
    return best


def _robust_fit(cls, src, dst, mirror: bool, clip: float, floor_px: float, max_iter: int):
    n = len(src)
    inl = np.ones(n, bool)
    tr = cls.fit(src, dst, mirror=mirror)
    for _ in range(max_iter):
        tr = cls.fit(src[inl], dst[inl], mirror=mirror)
        res = np.hypot(*tr.residuals(src, dst).T)
        thr = max(clip * 1.4826 * float(np.median(res[inl])), floor_px)
        new = res <= thr
        if np.count_nonzero(new) < min(3, n):
            new = res <= np.sort(res)[min(3, n) - 1]
        if np.array_equal(new, inl):
            break
        inl = new
    tr = cls.fit(src[inl], dst[inl], mirror=mirror)
    return tr, inl, np.hypot(*tr.residuals(src, dst).T)
