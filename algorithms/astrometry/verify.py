"""Verification of a placement of the reference stars: the stars refined where it puts them,
R solved with outlier rejection, re-predicted and refined again, accepted or not
(:func:`verify`); the same after a blind solve (:func:`blind_verify`) and after the sparse
fallback's triangles (:func:`sparse_verify`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .asterism import match_similar_triangles
from .config import CalibrateConfig
from .refine import OK, refine_stars
from .rotation import reproject, solve_rotation
from .search import Pyramid
from .sky import BlindSearch, nominal_pixels, pick_search_stars

__all__ = ["Verified", "verify", "blind_verify", "sparse_verify", "OUTLIER", "CROWDED"]

OUTLIER, CROWDED = "outlier", "crowded"


def _in_view(xy, width, height, margin):
    return ((xy[:, 0] >= margin) & (xy[:, 0] <= width - 1 - margin)
            & (xy[:, 1] >= margin) & (xy[:, 1] <= height - 1 - margin))


def _crowded(xy: np.ndarray, radius: float) -> np.ndarray:
    if len(xy) < 2:
        return np.zeros(len(xy), bool)
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1) < radius


@dataclass
class Verified:
    """What :func:`verify` found of a placement: accepted (``ok``) or why not (``reason``), the
    fitted R and focal length, and per reference star in view its measurement."""

    ok: bool
    reason: str
    R: np.ndarray | None = None
    focal_px: float = float("nan")
    rms: float = float("nan")
    n_pred: int = 0
    n_matched: int = 0
    n_used: int = 0
    idx: np.ndarray | None = None  # reference star indices in view
    xy_pred: np.ndarray | None = None
    xy_meas: np.ndarray | None = None
    xy_fit: np.ndarray | None = None
    resid: np.ndarray | None = None
    peak: np.ndarray | None = None
    bg: np.ndarray | None = None
    flag: np.ndarray | None = None
    used: np.ndarray | None = None
    score: float = float("nan")
    sigma: np.ndarray | None = None  # centroid uncertainty per star (px per axis)


def _mean_contrast(pyr: Pyramid, xy: np.ndarray, k: int) -> float:
    """Eq. 11 per star: the mean log contrast L at the (rounded) positions, at level k."""
    L = pyr[k]
    lx, ly = (xy[:, 0] - (k - 1) / 2) / k, (xy[:, 1] - (k - 1) / 2) / k
    ix, iy = np.rint(lx).astype(np.int64), np.rint(ly).astype(np.int64)
    ok = (ix >= 0) & (ix < L.shape[1]) & (iy >= 0) & (iy < L.shape[0])
    return float(L[iy[ok], ix[ok]].mean()) if ok.any() else 0.0


def verify(image, pyr, k_score, u, xy_placed, mirrored, f, xc, yc, noise,
            s: CalibrateConfig, saturation: float | None = None) -> Verified:
    """Refine at a placement, solve R, re-predict, refine again, solve; accept or not."""
    H, W = image.shape
    margin = s.refine_half_px + 1
    inview = _in_view(xy_placed, W, H, margin)
    idx = np.flatnonzero(inview)
    n_pred = len(idx)
    if n_pred < s.min_stars:
        return Verified(False, f"{n_pred} reference stars in view (need {s.min_stars})",
                         n_pred=n_pred)
    kw = dict(half=s.refine_half_px, frac=s.refine_frac, noise=noise, min_snr=s.min_snr,
              saturation=saturation)
    xy_try = xy_placed
    R, fit, meas = None, None, None
    for it in range(3):
        crowded = _crowded(xy_try[idx], s.crowded_px)
        # at the placement, the windowed centroid is enough to re-predict the stars; the PSF
        # fit (and its sigmas) is for the measurements at the fitted positions
        centroid = "window" if it == 0 and s.centroid == "psf" else s.centroid
        meas = refine_stars(image, xy_try[idx], centroid=centroid, **kw)
        meas.flag[crowded & (meas.flag == OK)] = CROWDED
        good = meas.ok
        weighted = s.weighted and bool(np.isfinite(meas.sigma[good]).any())
        if good.sum() < max(3, s.min_stars // 2):
            return Verified(False, f"{int(good.sum())} of {n_pred} stars found where the best "
                                    f"placement puts them", n_pred=n_pred,
                             n_matched=int(good.sum()))
        fit = solve_rotation(u[idx][good], meas.xy[good], f, xc, yc, mirrored=mirrored,
                             fit_focal=s.fits_focal, reject_floor_px=s.reject_floor_px,
                             solver=s.solver,
                             sigma_px=meas.sigma[good] if weighted else None)
        R, f = fit.R, fit.focal_px
        xy_new = reproject(R, u, f, xc, yc)
        xy_new[(u @ R[2]) <= 0] = np.nan  # stars behind the camera are not in view
        idx_new = np.flatnonzero(_in_view(xy_new, W, H, margin))
        if (it >= 1 and np.array_equal(idx_new, idx)) or it == 2:
            break  # the last measurement was made at the fitted positions of these stars
        idx, xy_try = idx_new, xy_new
        n_pred = len(idx)
        if n_pred < s.min_stars:
            return Verified(False, f"{n_pred} reference stars in view after the fit",
                             n_pred=n_pred)
    # final measurement at the fitted positions, used flags from the last fit
    good = meas.ok
    used = np.zeros(len(idx), bool)
    used[np.flatnonzero(good)] = fit.used
    flag = meas.flag.copy()
    flag[good & ~used] = OUTLIER
    xy_fit = reproject(R, u[idx], f, xc, yc)
    resid = np.where(good, np.hypot(*(xy_fit - meas.xy).T), np.nan)
    n_used, n_matched = int(used.sum()), int(good.sum())
    rms = fit.rms_px
    score = _mean_contrast(pyr, xy_fit, k_score)
    v = Verified(False, "", R, f, rms, n_pred, n_matched, n_used, idx, xy_placed[idx],
                  np.where(good[:, None], meas.xy, np.nan), xy_fit, resid, meas.peak,
                  meas.background, flag, used, score, meas.sigma)
    need = max(s.min_stars, int(np.ceil(s.min_fraction * n_pred)))
    if n_used < need:
        v.reason = (f"{n_used} of {n_pred} reference stars in view matched (need {need})")
    elif not rms <= s.max_rms_px:
        v.reason = f"rms residual {rms:.2f} px over {s.max_rms_px} px"
    elif not score >= s.min_score:
        v.reason = (f"the stars are too faint: mean log contrast {score:.2f} under "
                    f"{s.min_score} (clouds?)")
    else:
        v.ok = True
    return v


def blind_verify(image, pyr, k_score, header, blind: BlindSearch, sources: np.ndarray,
                  noise, s: CalibrateConfig, saturation, W: int, H: int) -> Verified | None:
    """Blind solve (:func:`.blind.solve_blind`), R from the matched stars through the
    rigorous chain (apparent ITRS directions), then the usual verification on the blind
    stars. None when no pattern matched."""
    from .blind import solve_blind

    xc, yc = (W - 1) / 2.0, (H - 1) / 2.0
    if len(sources) < 4:
        return None
    try:
        sol = solve_blind(sources, W, H, blind.index, focal_px=float(header.focal_px),
                          focal_tol=s.blind_focal_tol)
    except ValueError:  # the index was built for another field size
        return None
    if sol is None:
        return None
    u, _ = blind.sky.get(header, blind.stars, W, H)
    f = sol.focal_px if s.fits_focal else float(header.focal_px)
    fit = solve_rotation(u[sol.matched_star_index], sources[sol.matched_source_index], f, xc,
                         yc, mirrored=sol.mirrored, fit_focal=s.fits_focal,
                         reject_floor_px=max(s.reject_floor_px, 2.0))
    xy = reproject(fit.R, u, fit.focal_px, xc, yc)
    xy[(u @ fit.R[2]) <= 0] = np.nan  # the blind stars may be all-sky: none from behind
    return verify(image, pyr, k_score, u, xy, sol.mirrored, fit.focal_px, xc, yc, noise, s,
                   saturation)


def sparse_verify(image, pyr, k_score, header, blind: BlindSearch, sources: np.ndarray,
                   noise, s: CalibrateConfig, saturation, W: int, H: int,
                   reach_px: float) -> Verified | None:
    """The last fallback, for a sparse field (a few bright stars in a shallow catalog, too
    few for the blind solve's quads) whose roll and focal length are uncertain: triangles of
    the 20 brightest blind stars within ``reach_px`` of the guessed centre against the 30
    brightest sources, roll, parity and scale free (:func:`.asterism.match_similar_triangles`),
    R from each placement's pairs, then the usual verification on the blind stars. None
    when no placement has four pairs."""
    xc, yc = (W - 1) / 2.0, (H - 1) / 2.0
    centre = np.array([xc, yc])
    u, nominal = blind.sky.get(header, blind.stars, W, H)
    pts = nominal_pixels(nominal, u)
    sel = pick_search_stars(pts, blind.stars.mag, centre, reach_px, 20)
    if len(sel) < 4 or len(sources) < 4:
        return None
    f0 = float(header.focal_px)
    best = None
    for h in match_similar_triangles(pts[sel], sources[:30], centre,
                                     scale_tol=s.blind_focal_tol):
        star, src = sel[h.pairs[:, 0]], h.pairs[:, 1]
        fit = solve_rotation(u[star], sources[src], f0 * h.scale, xc, yc,
                             mirrored=h.parity < 0, fit_focal=len(star) >= 4,
                             reject_floor_px=max(s.reject_floor_px, 2.0))
        xy = reproject(fit.R, u, fit.focal_px, xc, yc)
        xy[(u @ fit.R[2]) <= 0] = np.nan
        v = verify(image, pyr, k_score, u, xy, h.parity < 0, fit.focal_px, xc, yc, noise, s,
                    saturation)
        if v.ok:
            return v
        if best is None or v.n_used > best.n_used:
            best = v
    return best
