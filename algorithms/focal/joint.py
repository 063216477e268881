"""Focal length refined from the matched stars of calibrated frames (paper Sec. 3.2, 2nd mode).

Two estimates of each camera's focal length come from the used stars of every calibrated frame
of a station in a night (:func:`.frames.frame_star_sets`), pooled:

- **star pairs** (paper eq. 1-3): for every pair of used stars of a frame,
  ``f(i, j) = l(i, j) / tan(theta(i, j))`` (:func:`.pairs.paper_pair_focals`). Eq. 1 is exact
  only when one of the two stars sits on the optical axis: a pinhole stretches the image away
  from the axis (``f / cos^2 phi`` pixels per radian at field angle phi), and a pair straddling
  the axis gives ``f (1 - theta^2 / 4)``; the pair values are biased by the square of field
  angles, up to ~1e-4 relative in a 2-degree field (about the 0.01 % wanted).
  :func:`.pairs.pinhole_pair_focals` removes that: it solves, per pair, the f for which the
  rays of the two pixels through the principal point make the stars' angle.
- **joint least squares** (:func:`joint_focal_fit`): one f per camera and one rotation R per
  frame, minimising the pixel reprojection error of all used stars of all frames (Gauss-Newton,
  the frames' rotations eliminated by a Schur complement, outliers rejected between fits). Its
  formal 1-sigma comes from the normal matrix scaled by the residual variance; the scatter of
  single-frame fits (one f per frame) gives an independent check of it.

Output: :class:`StationFocal` per station (:func:`refine_focal_from_frames`). No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry import rotation_from_vector

from .frames import FrameStars
from .pairs import FocalEstimate, paper_pair_focals, pinhole_pair_focals, summarise

__all__ = ["JointFocal", "StationFocal", "joint_focal_fit", "refine_focal_from_frames"]


@dataclass(frozen=True)
class JointFocal:
    """Joint least-squares focal length of one camera over many frames.

    Attributes
    ----------
    focal_px : float
    sigma_px : float
        Formal 1-sigma: ``sqrt(s^2 / S)`` with ``s^2`` the residual variance per coordinate
        and ``S`` the Schur complement of the frames' rotations in the normal matrix.
    frame_scatter_px : float
        Standard deviation of the single-frame estimates over sqrt(frames): an empirical
        1-sigma of the pooled value (NaN with one frame).
    rms_px : float
        Rms reprojection distance of the stars kept.
    stars, rejected, frames : int
        Star measurements kept, rejected as outliers; frames.
    frame_focal_px, frame_sigma_px : numpy.ndarray
        Single-frame estimates (own f and R per frame) and their formal 1-sigma.
    frame_ids : tuple of str
    rotations : tuple of numpy.ndarray
        The refined R of each frame (joint fit).
    """

    focal_px: float
    sigma_px: float
    frame_scatter_px: float
    rms_px: float
    stars: int
    rejected: int
    frames: int
    frame_focal_px: np.ndarray = field(repr=False, compare=False)
    frame_sigma_px: np.ndarray = field(repr=False, compare=False)
    frame_ids: tuple = field(repr=False, compare=False, default=())
    rotations: tuple = field(repr=False, compare=False, default=())

    def summary(self) -> dict:
        return {"focal_px": self.focal_px, "sigma_px": self.sigma_px,
                "frame_scatter_px": self.frame_scatter_px, "rms_px": self.rms_px,
                "stars": self.stars, "rejected": self.rejected, "frames": self.frames}


def _frame_system(R, u, xy, f, xc, yc):
    """Residuals (2n,), rotation Jacobian (2n, 3) and focal Jacobian (2n,) of one frame."""
    c = u @ R.T
    cx, cy, cz = c[:, 0], c[:, 1], c[:, 2]
    r = np.concatenate([xc + f * cx / cz - xy[:, 0], yc + f * cy / cz - xy[:, 1]])
    # R <- exp([w]x) R: dc/dw = -[c]x, i.e. dc = w x c
    zero = np.zeros_like(cx)
    dcx = np.stack([zero, c[:, 2], -c[:, 1]], axis=1)   # d(cx)/dw
    dcy = np.stack([-c[:, 2], zero, c[:, 0]], axis=1)   # d(cy)/dw
    dcz = np.stack([c[:, 1], -c[:, 0], zero], axis=1)   # d(cz)/dw
    jx = f * (dcx / cz[:, None] - (cx / cz**2)[:, None] * dcz)
    jy = f * (dcy / cz[:, None] - (cy / cz**2)[:, None] * dcz)
    return r, np.concatenate([jx, jy]), np.concatenate([cx / cz, cy / cz])


def _solve(frames, keep, f0, iterations):
    """Gauss-Newton on (f, w_1..w_K); returns f, rotations, Schur complement, SSR, dof."""
    Rs = [fr.R.copy() for fr in frames]
    f = float(f0)
    S = np.nan
    for _ in range(iterations):
        S, t, parts = 0.0, 0.0, []
        for fr, R, k in zip(frames, Rs, keep, strict=True):
            r, Jw, Jf = _frame_system(R, fr.u[k], fr.xy[k], f, fr.xc_px, fr.yc_px)
            A, b = Jw.T @ Jw, Jw.T @ Jf
            gw, gf = Jw.T @ r, float(Jf @ r)
            Ainv_b, Ainv_g = np.linalg.solve(A, b), np.linalg.solve(A, gw)
            S += float(Jf @ Jf) - float(b @ Ainv_b)
            t += gf - float(b @ Ainv_g)
            parts.append((Ainv_b, Ainv_g))
        df = -t / S
        f += df
        for n, (Ainv_b, Ainv_g) in enumerate(parts):
            Rs[n] = rotation_from_vector(-(Ainv_g + Ainv_b * df)) @ Rs[n]
        if abs(df) < 1e-9 * f:
            break
    ssr, nobs = 0.0, 0
    res = []
    for fr, R, k in zip(frames, Rs, keep, strict=True):
        r, _, _ = _frame_system(R, fr.u, fr.xy, f, fr.xc_px, fr.yc_px)
        n = len(fr)
        dist = np.hypot(r[:n], r[n:])
        res.append(dist)
        ssr += float(np.sum(dist[k] ** 2))
        nobs += 2 * int(np.count_nonzero(k))
    dof = nobs - 3 * len(frames) - 1
    return f, Rs, S, ssr, dof, res


def joint_focal_fit(frames: list[FrameStars], focal0: float | None = None, *,
                    reject_k: float = 4.0, reject_floor_px: float = 0.6,
                    iterations: int = 20) -> JointFocal:
    """One focal length and one rotation per frame from the stars of ``frames``.

    Minimises ``sum |project(R_k u, f) - xy|^2`` over all used stars of all frames (principal
    point fixed at each frame's ``xc_px, yc_px``), starting from each frame's calibrated R and
    ``focal0`` (default: the median of the frames' ``focal_px``). Between fits, stars whose
    reprojection distance exceeds ``max(reject_k * 1.4826 * median, reject_floor_px)`` are
    dropped (the median over all kept stars), until the set is stable.

    Raises
    ------
    ValueError
        No frames, or too few stars for the parameters.
    """
    if not frames:
        raise ValueError("joint_focal_fit: no frames")
    f0 = float(np.median([fr.focal_px for fr in frames]) if focal0 is None else focal0)
    keep = [np.ones(len(fr), bool) for fr in frames]
    for _ in range(10):
        nobs = 2 * sum(int(k.sum()) for k in keep)
        if nobs <= 3 * len(frames) + 1 or any(k.sum() < 2 for k in keep):
            raise ValueError(f"joint_focal_fit: too few stars ({nobs // 2}) for "
                             f"{len(frames)} frames")
        f, Rs, S, ssr, dof, res = _solve(frames, keep, f0, iterations)
        kept = np.concatenate([d[k] for d, k in zip(res, keep, strict=True)])
        thr = max(reject_k * 1.4826 * float(np.median(kept)), reject_floor_px)
        new = [d <= thr for d in res]
        if all(np.array_equal(a, b) for a, b in zip(new, keep, strict=True)):
            break
        keep = new
    sigma = float(np.sqrt(ssr / dof / S)) if dof > 0 else float("nan")
    per_f, per_s = [], []
    for fr, k in zip(frames, keep, strict=True):
        if 2 * k.sum() > 4:
            fk, _, Sk, ssrk, dofk, _ = _solve([fr], [k], f, iterations)
            per_f.append(fk)
            per_s.append(float(np.sqrt(ssrk / dofk / Sk)) if dofk > 0 else np.nan)
        else:
            per_f.append(np.nan)
            per_s.append(np.nan)
    per_f, per_s = np.array(per_f), np.array(per_s)
    good = np.isfinite(per_f)
    scatter = (float(np.std(per_f[good], ddof=1) / np.sqrt(good.sum())) if good.sum() > 1
               else float("nan"))
    nkeep = sum(int(k.sum()) for k in keep)
    return JointFocal(
        focal_px=f, sigma_px=sigma, frame_scatter_px=scatter,
        rms_px=float(np.sqrt(ssr / nkeep)), stars=nkeep,
        rejected=sum(len(k) - int(k.sum()) for k in keep), frames=len(frames),
        frame_focal_px=per_f, frame_sigma_px=per_s,
        frame_ids=tuple(fr.frame_id for fr in frames), rotations=tuple(Rs))


# --------------------------------------------------------------------------------------------
# Per station
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StationFocal:
    """Focal length of one station's camera refined from a night's calibrated frames.

    Attributes
    ----------
    station : str
    frames : int
        Calibrated frames used.
    pairs : FocalEstimate
        The paper's eq. 1 (``l / tan theta``) over the star pairs of every frame, pooled.
    pinhole : FocalEstimate
        :func:`pinhole_pair_focals` over the same pairs.
    joint : JointFocal
        :func:`joint_focal_fit`.
    calibrations_px : float
        The f the calibrations were made with (their median ``focal_px``).
    pair_frame : numpy.ndarray of int
        Index into ``joint.frame_ids`` of every pair value (for plots).
    """

    station: str
    frames: int
    pairs: FocalEstimate
    pinhole: FocalEstimate
    joint: JointFocal
    calibrations_px: float
    pair_frame: np.ndarray = field(repr=False, compare=False)

    def summary(self) -> dict:
        p = self.pairs.summary()
        p["frames"] = self.frames
        q = self.pinhole.summary()
        q["frames"] = self.frames
        return {"frames": self.frames, "calibrations_px": self.calibrations_px,
                "pairs": p, "pinhole_pairs": q, "joint": self.joint.summary()}


def refine_focal_from_frames(frames: list[FrameStars], **fit_kw) -> dict[str, StationFocal]:
    """:class:`StationFocal` per station of ``frames`` (see the module docstring)."""
    out = {}
    for st in sorted({fr.station for fr in frames}):
        mine = [fr for fr in frames if fr.station == st]
        paper, pin, idx = [], [], []
        for k, fr in enumerate(mine):
            paper.append(paper_pair_focals(fr.u, fr.xy))
            pin.append(pinhole_pair_focals(fr.u, fr.xy, fr.xc_px, fr.yc_px))
            idx.append(np.full(paper[-1].size, k))
        out[st] = StationFocal(
            station=st, frames=len(mine), pairs=summarise(np.concatenate(paper)),
            pinhole=summarise(np.concatenate(pin)), joint=joint_focal_fit(mine, **fit_kw),
            calibrations_px=float(np.median([fr.focal_px for fr in mine])),
            pair_frame=np.concatenate(idx))
    return out
