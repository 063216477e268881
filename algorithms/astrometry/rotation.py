"""Rotation calibration from matched stars (paper Sec. 4.5), done as a rotation.

For matched stars we know the apparent ITRS unit vectors ``u_i`` at mid-exposure and the
refined pixels ``(x_i, y_i)``. With the camera model of DESIGN.md (``c = R u``,
``x = xc + f cx/cz``) each pixel gives a ray ``v_i ~ ((x - xc)/f, (y - yc)/f, 1)`` in camera
axes, and ``v_i = R u_i``. :func:`wahba` finds the orthonormal R minimising
``sum w |v_i - R u_i|^2`` in closed form (SVD, Kabsch/Markley); :func:`refine_rotation` then
minimises the reprojection error in pixels by Gauss-Newton on a small rotation (and f,
optionally); :func:`solve_rotation` rejects outlier stars between fits. Given each star's
centroid uncertainty ``sigma_i`` (px), both fits weigh the stars by ``1 / sigma_i^2`` (a
bright star centroids several times better than a faint one), and a last rejection pass drops
the stars whose residual is improbable for their own uncertainty (a star blended with an
uncatalogued neighbour is typically 0.2-0.5 px off, ten of its sigmas).

:func:`gauss_newton_eq14` is the paper's method, for comparison: eq. 14 with the nine entries
of R free (in our convention: ``(x - xc)/f = r1.u / r3.u``, ``(y - yc)/f = r2.u / r3.u``), from
the linear (DLT) solution. Its result is not a rotation; :func:`nearest_rotation` projects it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.camera import camera_rays, pinhole_pixels, rotation_from_vector

__all__ = ["RotationFit", "wahba", "refine_rotation", "solve_rotation",
           "reproject", "gauss_newton_eq14", "nearest_rotation", "MIRROR"]

MIRROR = np.diag([-1.0, 1.0, 1.0])


@dataclass
class RotationFit:
    R: np.ndarray
    focal_px: float
    used: np.ndarray  # bool (N,)
    residual_px: np.ndarray  # (N,) reprojection distance, all stars
    rms_px: float  # over the used stars

    @property
    def n_used(self) -> int:
        return int(np.count_nonzero(self.used))


def wahba(u: np.ndarray, v: np.ndarray, weights: np.ndarray | None = None, *,
          mirrored: bool = False) -> np.ndarray:
    """Orthonormal R with ``v_i ~ R u_i`` (det +1; det -1 when ``mirrored``)."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    if mirrored:
        v = v @ MIRROR  # MIRROR is symmetric: rows v_i -> M v_i
    w = np.ones(len(u)) if weights is None else np.asarray(weights, float)
    B = (v * w[:, None]).T @ u
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    R = U @ np.diag([1.0, 1.0, d if d != 0 else 1.0]) @ Vt
    return MIRROR @ R if mirrored else R


def reproject(R: np.ndarray, u: np.ndarray, focal_px: float, xc: float, yc: float):
    """Pixels (N, 2) of unit vectors ``u`` (N, 3) through R (eq. 14), in front or not."""
    return np.stack(pinhole_pixels(np.asarray(u, float) @ np.asarray(R).T, focal_px, xc, yc),
                    axis=-1)


def refine_rotation(R: np.ndarray, u: np.ndarray, xy: np.ndarray, focal_px: float, xc: float,
                    yc: float, *, fit_focal: bool = False, iterations: int = 6,
                    weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Gauss-Newton on the pixel reprojection error: ``R <- exp([w]x) R`` (and f), each
    star's squared residual weighted by ``weights`` (1 / sigma^2; equal when None)."""
    R = np.array(R, float)
    f = float(focal_px)
    u = np.asarray(u, float)
    xy = np.asarray(xy, float)
    n = len(u)
    sw = np.ones(2 * n) if weights is None else np.tile(np.sqrt(np.asarray(weights, float)), 2)
    for _ in range(iterations):
        c = u @ R.T
        cx, cy, cz = c[:, 0], c[:, 1], c[:, 2]
        px, py = xc + f * cx / cz, yc + f * cy / cz
        r = np.concatenate([px - xy[:, 0], py - xy[:, 1]])
        # d(c)/d(w) = -[c]x ; d(px)/dc = f (1/cz, 0, -cx/cz^2)
        dpx_dc = np.stack([f / cz, np.zeros(n), -f * cx / cz**2], axis=1)
        dpy_dc = np.stack([np.zeros(n), f / cz, -f * cy / cz**2], axis=1)
        skew = np.zeros((n, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2] = c[:, 2], -c[:, 1]
        skew[:, 1, 0], skew[:, 1, 2] = -c[:, 2], c[:, 0]
        skew[:, 2, 0], skew[:, 2, 1] = c[:, 1], -c[:, 0]
        # -[c]x = skew^T ... written out: (w x c) = -(c x w) = skew @ w with skew = -[c]x
        jx = np.einsum("ni,nij->nj", dpx_dc, skew)
        jy = np.einsum("ni,nij->nj", dpy_dc, skew)
        J = np.concatenate([jx, jy])
        if fit_focal:
            J = np.concatenate([J, np.concatenate([cx / cz, cy / cz])[:, None]], axis=1)
        delta, *_ = np.linalg.lstsq(J * sw[:, None], -r * sw, rcond=None)
        R = rotation_from_vector(delta[:3]) @ R
        if fit_focal:
            f += float(delta[3])
        if np.max(np.abs(delta[:3])) < 1e-12:
            break
    U, _, Vt = np.linalg.svd(R)  # re-orthonormalise (round-off only)
    return U @ Vt, f


def solve_rotation(u: np.ndarray, xy: np.ndarray, focal_px: float, xc: float, yc: float, *,
                   mirrored: bool = False, fit_focal: bool = False, reject_k: float = 4.0,
                   reject_floor_px: float = 0.6, min_stars: int = 3,
                   solver: str = "wahba", sigma_px: np.ndarray | None = None,
                   sigma_floor_px: float = 0.01) -> RotationFit:
    """R from matched stars with outlier rejection: fit, drop stars whose residual exceeds
    ``max(reject_k * 1.4826 * median residual, reject_floor_px)``, refit, until stable.

    With ``sigma_px`` (N,), each star's centroid uncertainty per axis, the Wahba solve and the
    refinement weigh the stars by ``1 / s_i^2`` (``s_i^2 = sigma_i^2 + sigma_floor_px^2``,
    the floor for what the centroid's own estimate does not see), and then, from the stars
    kept so far, those with ``|residual| > reject_k * c * s_i`` are dropped, ``c >= 1`` the
    robust scale of the normalised residuals (their median over that of a 2-D Gaussian's),
    refit until stable. Stars without a finite sigma count as the least certain one.
    """
    u = np.asarray(u, float)
    xy = np.asarray(xy, float)
    used = np.ones(len(u), bool)
    f = float(focal_px)
    R = np.eye(3)
    weights = s_eff = None
    if sigma_px is not None and solver == "wahba" and len(u):
        sig = np.asarray(sigma_px, float)
        worst = np.nanmax(sig) if np.isfinite(sig).any() else 1.0
        s_eff = np.sqrt(np.where(np.isfinite(sig), sig, worst) ** 2 + sigma_floor_px ** 2)
        weights = 1.0 / s_eff ** 2

    def fit(sel, R, f):
        if solver == "eq14":
            return nearest_rotation(gauss_newton_eq14(u[sel], xy[sel], f, xc, yc)), f
        if solver == "wahba":
            w = None if weights is None else weights[sel]
            rays = camera_rays(xy[sel, 0], xy[sel, 1], f, xc, yc)
            R = wahba(u[sel], rays, w, mirrored=mirrored)
            return refine_rotation(R, u[sel], xy[sel], f, xc, yc, fit_focal=fit_focal,
                                   weights=w)
        raise ValueError(f"solver must be 'wahba' or 'eq14', got {solver!r}")

    for _ in range(8):
        if used.sum() < min_stars:
            break
        R, f = fit(used, R, f)
        res = np.hypot(*(reproject(R, u, f, xc, yc) - xy).T)
        thr = max(reject_k * 1.4826 * float(np.median(res[used])), reject_floor_px)
        new = res <= thr
        if np.array_equal(new, used):
            break
        used = new
    if s_eff is not None and used.sum() >= min_stars:
        kept, R1, f1 = used.copy(), R, f
        for _ in range(8):
            z = np.hypot(*(reproject(R, u, f, xc, yc) - xy).T) / s_eff
            # the median of |residual| / sigma for a 2-D Gaussian is sqrt(2 ln 2) = 1.1774
            c = max(1.0, float(np.median(z[used])) / 1.1774)
            new = kept & (z <= reject_k * c)
            if np.array_equal(new, used) or new.sum() < min_stars:
                break
            used = new
            R, f = fit(used, R, f)
        if used.sum() < min_stars:
            used, R, f = kept, R1, f1
    res = np.hypot(*(reproject(R, u, f, xc, yc) - xy).T)
    rms = float(np.sqrt(np.mean(res[used] ** 2))) if used.any() else float("nan")
    return RotationFit(R, f, used, res, rms)


def gauss_newton_eq14(u: np.ndarray, xy: np.ndarray, focal_px: float, xc: float, yc: float,
                      iterations: int = 10) -> np.ndarray:
    """The paper's solve: the nine entries of R by Gauss-Newton on eq. 14 (not orthonormal).

    Starts from the linear solution of ``(x - xc) r3.u - f r1.u = 0`` and
    ``(y - yc) r3.u - f r2.u = 0`` (the null vector of the stacked system), scaled to
    ``|R|_F^2 = 3``.
    """
    u = np.asarray(u, float)
    a = (np.asarray(xy, float)[:, 0] - xc) / focal_px
    b = (np.asarray(xy, float)[:, 1] - yc) / focal_px
    n = len(u)
    z = np.zeros((n, 3))
    A = np.concatenate([np.concatenate([-u, z, a[:, None] * u], axis=1),
                        np.concatenate([z, -u, b[:, None] * u], axis=1)])
    r = np.linalg.svd(A)[2][-1]
    r *= np.sqrt(3.0) / np.linalg.norm(r)
    if np.mean(u @ r[6:]) < 0:
        r = -r
    for _ in range(iterations):
        r1, r2, r3 = r[:3], r[3:6], r[6:]
        d = u @ r3
        e = np.concatenate([a - (u @ r1) / d, b - (u @ r2) / d])
        J = np.concatenate([
            np.concatenate([u / d[:, None], z, -((u @ r1) / d**2)[:, None] * u], axis=1),
            np.concatenate([z, u / d[:, None], -((u @ r2) / d**2)[:, None] * u], axis=1)])
        step, *_ = np.linalg.lstsq(J, -e, rcond=None)
        r = r + step
        if np.max(np.abs(step)) < 1e-14:
            break
    return r.reshape(3, 3)


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The orthogonal matrix nearest to ``M`` (polar factor), with the sign of det M."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    d = np.sign(np.linalg.det(M)) * np.sign(np.linalg.det(U @ Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt
