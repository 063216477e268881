"""Calibrating one frame, and a run of consecutive frames (cold start, then warm).

A frame is calibrated in the first mode that gives a verified match:

* ``warm``: the previous calibrated frame of the run predicts this one (its R turned with the
  Earth, ``R(t) = R_prev Rz(omega (t - t_prev))``: the mount tracks the stars), searched in
  small windows that widen (``warm_ranges_px``) before giving up;
* ``cold``: the header's pointing guess, every angle, both parities, +/- ``cold_range_px``;
* ``asterism``: triangle matching of extracted sources, when the cold search found nothing
  that verifies;
* ``blind``: when the guess is degrees off (or the focal length a few per cent): the frame's
  brightest sources are hashed into star patterns and looked up in an index of the night's
  blind stars (:mod:`.blind`), and the stars of the match give R; the rest of the run then
  refines on the blind stars around that pointing (the region's reference stars may not
  cover it);
* ``sparse``: for a field too sparse for the blind solve's 4-star patterns (a few bright
  stars of a shallow catalog: the embedded one in a 0.7 x 1.3 deg field) with a pointing
  guess but an unknown roll (an alt-az mount) and a focal length from the lens data:
  triangles of the blind stars around the guess against the brightest sources, roll, parity
  and scale free (:func:`.asterism.match_similar_triangles`); the run then goes on as after
  a blind solve. The searches above are skipped for a region with fewer than ``min_stars``
  reference stars, whose frames may still be solved blind or sparse on the blind stars.

Verification is what stands between a placement and an R: the stars are refined where the
placement puts them, R is solved with outlier rejection, the stars re-predicted through R and
refined again, and the match is accepted only if at least ``min_stars`` stars and
``min_fraction`` of the reference stars in view are found within the residual limits with an
rms under ``max_rms_px``. Clouds, a blank frame or another region's sky give "no match".

A run (:func:`split_runs`) is the frames of one station and region in time order without a
gap over ``max_gap_s``; each run starts cold, so runs can be calibrated in parallel.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import Camera, RigidTransform, radec_to_unit, rotation_to_quaternion, unit_to_radec
from geometry.camera import earth_rotation, star_tracking_rotation
from geometry.sensor import SensorView

from .asterism import extract_sources, match_asterisms, match_similar_triangles
from .config import CalibrateConfig
from .project import nominal_camera, predict_pixels, reference_directions
from .refine import OK, image_noise, refine_stars
from .rotation import MIRROR, reproject, solve_rotation
from .search import Pyramid, SearchSpace, coarse_factor, search
from .wcs import WCS_COLUMNS, fit_tan_wcs

__all__ = ["ReferenceStars", "FrameState", "FrameResult", "SkyCache",
           "calibrate_frame", "calibrate_run", "split_runs", "result_tables",
           "CALIBRATION_COLUMNS", "MATCH_COLUMNS"]

OUTLIER, CROWDED = "outlier", "crowded"
_R_COLS = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
CALIBRATION_COLUMNS = [
    "frame_id", "station", "region", "t_mid", "status", "reason", "mode", "run_id", "dx_px",
    "dy_px", "alpha_deg", "mirrored", "score", "stars_predicted", "stars_matched",
    "stars_used", "rms_px", *_R_COLS, "qx", "qy", "qz", "qw", "focal_px", "xc_px", "yc_px",
    *WCS_COLUMNS, "pointing_crb_arcsec"]
MATCH_COLUMNS = ["frame_id", "station", "star_id", "mag", "x_pred_px", "y_pred_px", "x_px",
                 "y_px", "x_fit_px", "y_fit_px", "resid_px", "peak_dnu", "background_dnu",
                 "flag", "used"]
#: what :func:`calibrate_frame` uses when given no config: the stage's defaults, the focal
#: length held (a config's fit_focal 'auto' is decided per camera: CalibrateConfig.for_camera)
_FIXED_FOCAL = CalibrateConfig(fit_focal="no")


@dataclass(frozen=True)
class ReferenceStars:
    star_id: np.ndarray
    ra_deg: np.ndarray
    dec_deg: np.ndarray
    mag: np.ndarray

    @classmethod
    def from_table(cls, table) -> ReferenceStars:
        df = table.to_pandas() if hasattr(table, "to_pandas") else pd.DataFrame(table)
        df = df.sort_values("star_id", kind="stable")
        return cls(df.star_id.to_numpy(np.int64), df.ra_deg.to_numpy(float),
                   df.dec_deg.to_numpy(float), df.mag.to_numpy(np.float32))

    def __len__(self) -> int:
        return len(self.star_id)


@dataclass
class BlindSearch:
    """What a blind solve needs: the night's blind stars, their pattern index (built for this
    camera's field) and, per run, their apparent directions (a sky cache of their own)."""

    stars: ReferenceStars
    index: object  # blind.PatternIndex
    sky: SkyCache = field(default_factory=lambda: SkyCache())

    def around(self, ra_deg: float, dec_deg: float, radius_deg: float) -> ReferenceStars:
        """The blind stars within ``radius_deg`` of a pointing."""
        v = radec_to_unit(np.radians(self.stars.ra_deg), np.radians(self.stars.dec_deg))
        c = radec_to_unit(np.radians(ra_deg), np.radians(dec_deg))
        near = v @ c >= np.cos(np.radians(radius_deg))
        return ReferenceStars(self.stars.star_id[near], self.stars.ra_deg[near],
                              self.stars.dec_deg[near], self.stars.mag[near])


@dataclass
class FrameState:
    """What the next frame of a run needs from this one (warm mode)."""

    R: np.ndarray
    focal_px: float
    t_mid: Time


@dataclass
class FrameResult:
    row: dict
    matches: pd.DataFrame
    state: FrameState | None = None
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)


def _empty_row(header, status: str, reason: str | None, mode: str | None) -> dict:
    nan = float("nan")
    row = {c: nan for c in CALIBRATION_COLUMNS}
    row.update({"frame_id": header.frame_id, "station": header.station,
                "region": header.region,
                "t_mid": pd.Timestamp(header.t_mid.utc.datetime64, tz="UTC"),
                "status": status, "reason": reason, "mode": mode, "run_id": None,
                "mirrored": None, "stars_predicted": 0, "stars_matched": 0, "stars_used": 0,
                "focal_px": float(header.focal_px)})
    return row


def failed_result(header, status: str, reason: str) -> FrameResult:
    return FrameResult(_empty_row(header, status, reason, None),
                       pd.DataFrame(columns=MATCH_COLUMNS))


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
class _Verified:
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


def _verify(image, pyr, k_score, u, xy_placed, mirrored, f, xc, yc, noise,
            s: CalibrateConfig, saturation: float | None = None) -> _Verified:
    """Refine at a placement, solve R, re-predict, refine again, solve; accept or not."""
    H, W = image.shape
    margin = s.refine_half_px + 1
    inview = _in_view(xy_placed, W, H, margin)
    idx = np.flatnonzero(inview)
    n_pred = len(idx)
    if n_pred < s.min_stars:
        return _Verified(False, f"{n_pred} reference stars in view (need {s.min_stars})",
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
            return _Verified(False, f"{int(good.sum())} of {n_pred} stars found where the best "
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
            return _Verified(False, f"{n_pred} reference stars in view after the fit",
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
    v = _Verified(False, "", R, f, rms, n_pred, n_matched, n_used, idx, xy_placed[idx],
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


def _factor_chain(width: int, height: int) -> tuple[int, ...]:
    """Pyramid levels, coarsest first: k0, k0/4, ... down to 2 for frames whose coarsest
    level is 8 or more (the refinement window and the re-fit absorb +/- 2 px), else to 1."""
    k0 = coarse_factor(width, height)
    last = 2 if k0 >= 8 else 1
    chain = [k0]
    while chain[-1] > last:
        chain.append(max(chain[-1] // 4, last))
    return tuple(chain)


def _pick_search_stars(pts, mags, centre, reach, n_max):
    rel = np.hypot(*(pts - centre).T)
    cand = np.flatnonzero(np.isfinite(rel) & (rel <= reach))
    order = cand[np.argsort(mags[cand], kind="stable")]
    return order[:n_max]


class SkyCache:
    """Apparent star directions and the nominal camera of a run, carried between frames.

    Recomputed rigorously (astropy) when more than ``max_age_s`` from the last computation or
    when the pointing guess changes; in between, rotated with the Earth (ITRS turns under the
    sky at the ERA rate). Over 60 s the neglected change (aberration, precession-nutation,
    polar motion) is under 0.002 arcsec.
    """

    def __init__(self, max_age_s: float = 60.0):
        self.max_age_s = max_age_s
        self.key = None

    def get(self, header, stars: ReferenceStars, width: int, height: int):
        t = header.t_mid
        # NaN != NaN: a frame with no pointing guess keys on None, or every frame of a blind
        # run would redo the (all-sky) astropy directions
        pointing = ((header.ra_deg, header.dec_deg) if np.isfinite(header.ra_deg)
                    and np.isfinite(header.dec_deg) else None)
        key = (id(stars), pointing, header.focal_px, header.lat_deg,
               header.lon_deg, header.height_m, width, height)
        if self.key == key:
            dt = float((t - self.t).to_value("s"))
            if abs(dt) <= self.max_age_s:
                rot = earth_rotation(dt)  # ITRS(t) = rz(-w dt) ITRS(t0) for stars
                u = self.u @ rot  # rows: (rz(-w dt) u0)^T = u0^T rz(w dt)
                nominal = (None if self.nominal is None else
                           Camera(self.nominal.R @ rot, self.nominal.focal_px, width, height))
                return u, nominal
        loc = header.location
        self.u = reference_directions(stars.ra_deg, stars.dec_deg, t, loc)
        self.nominal = (nominal_camera(header.ra_deg, header.dec_deg, t, loc,
                                       float(header.focal_px), width, height)
                        if np.isfinite(header.ra_deg) and np.isfinite(header.dec_deg)
                        else None)  # no pointing guess: only a blind solve places the stars
        self.key, self.t = key, t
        self.stars = stars
        self._to_icrs = None
        return self.u, self.nominal

    def icrs_deg(self, u_itrs: np.ndarray, t: Time) -> tuple[np.ndarray, np.ndarray] | None:
        """ICRS (ra, dec) deg of apparent ITRS directions ``u_itrs`` at ``t`` near the
        region, without astropy: turned back with the Earth to the last rigorous computation,
        then through the 3 x 3 map fitted there from the reference stars' apparent directions
        to their catalog places (it holds the rotation and the aberration to first order; over
        a few degrees the rest is under 0.01 arcsec). None before :meth:`get`, or with fewer
        than 6 stars (then the caller uses astropy)."""
        if self.key is None or len(self.u) < 6:
            return None
        if self._to_icrs is None:
            icrs = radec_to_unit(np.radians(self.stars.ra_deg), np.radians(self.stars.dec_deg))
            self._to_icrs = np.linalg.lstsq(self.u, icrs, rcond=None)[0]  # icrs ~ u0 @ M
        dt = float((t - self.t).to_value("s"))
        u0 = np.asarray(u_itrs, float) @ earth_rotation(dt).T  # rows: rz(w dt) u(t)
        v = u0 @ self._to_icrs
        ra, dec = unit_to_radec(v / np.linalg.norm(v, axis=-1, keepdims=True))
        return np.mod(np.degrees(ra), 360.0), np.degrees(dec)


class _Header:
    """A frame header whose derived ``t_mid`` and ``location`` (astropy objects, costly to
    make) are computed once per frame."""

    def __init__(self, header):
        self._header = getattr(header, "_header", header)
        self.t_mid = self._header.t_mid
        self.location = self._header.location

    def __getattr__(self, name):
        return getattr(self._header, name)


def calibrate_frame(image: np.ndarray, header, stars: ReferenceStars,
                    s: CalibrateConfig = _FIXED_FOCAL, prior: FrameState | None = None,
                    saturation: float | None = None,
                    cache: SkyCache | None = None,
                    blind: BlindSearch | None = None) -> FrameResult:
    """Calibrate one frame: star matching (warm if ``prior``, else cold; asterism, then with
    ``blind`` a blind solve, as fallbacks) and rotation calibration. Never raises for a frame
    that does not match."""
    t0 = _time.perf_counter()
    timings = {}
    header = _Header(header)
    image = np.asarray(image)
    H, W = image.shape
    xc, yc = (W - 1) / 2.0, (H - 1) / 2.0
    centre = np.array([xc, yc])
    f0 = float(header.focal_px)
    # a region too sparse for the searches may still be solved on the blind stars
    sparse = len(stars) < s.min_stars
    if sparse and (blind is None or not s.blind):
        return failed_result(header, "no match",
                             f"{len(stars)} reference stars for the region (need "
                             f"{s.min_stars})")
    t_mid = header.t_mid
    loc = header.location
    sky = cache or SkyCache()
    u, nominal = sky.get(header, stars, W, H)
    bg, noise = image_noise(image)
    chain = _factor_chain(W, H)
    pyr = Pyramid(image, chain, noise=noise)
    timings["prepare"] = _time.perf_counter() - t0
    best_fail: _Verified | None = None
    half_diag = 0.5 * np.hypot(W, H)

    def attempt(hyps, pts, sel, mirrored_of, mode, nominal_pts):
        nonlocal best_fail
        for hyp in hyps:
            xy_placed = np.full((len(stars), 2), np.nan)
            xy_placed[:] = hyp.apply(pts, centre)
            v = _verify(image, pyr, chain[-1], u, xy_placed, mirrored_of(hyp), f0, xc, yc, noise, s,
                        saturation)
            if v.ok:
                return hyp, v
            if best_fail is None or v.n_used > best_fail.n_used:
                best_fail = v
        return None

    found = None
    if prior is not None and not sparse:
        tw = _time.perf_counter()
        dt = float((t_mid - prior.t_mid).to_value("s"))
        Rp = star_tracking_rotation(prior.R, dt)
        pts, front = predict_pixels(Camera(Rp, prior.focal_px, W, H), u)
        pts[~front] = np.nan
        mirrored = bool(np.linalg.det(Rp) < 0)
        for w in s.warm_ranges_px:
            sel = _pick_search_stars(pts, stars.mag, centre, half_diag + w * 1.5,
                                     s.max_search_stars)
            if len(sel) < 3:
                break
            factors = tuple(k for k in chain if w / k >= 3 or k == chain[-1])
            space = SearchSpace(w, np.radians(s.warm_angle_deg), parities=(1,))
            hyps = search(pyr, pts[sel], centre, space, factors=factors, max_peaks=2,
                          method=s.correlation)
            found = attempt(hyps[:2], pts, sel, lambda h, m=mirrored: m, "warm", None)
            if found:
                mode = "warm"
                break
        timings["warm"] = _time.perf_counter() - tw
    npts = _nominal_pixels(nominal, u)
    if found is None and not sparse:
        tc = _time.perf_counter()
        sel = _pick_search_stars(npts, stars.mag, centre, half_diag + s.cold_range_px * 1.5,
                                 s.max_search_stars)
        if len(sel) >= 3:
            space = SearchSpace(s.cold_range_px, np.pi,
                                parities=(1, -1) if s.try_mirrored else (1,))
            hyps = search(pyr, npts[sel], centre, space, factors=chain, max_peaks=s.max_peaks,
                          method=s.correlation)
            found = attempt(hyps, npts, sel, lambda h: h.parity < 0, "cold", None)
            mode = "cold"
        timings["cold"] = _time.perf_counter() - tc
    sources = None  # the brightest sources, extracted once for both fallbacks
    if found is None and (s.asterism or (blind is not None and s.blind)):
        sources = extract_sources(image, bg, noise, max_sources=60)
    if found is None and s.asterism and not sparse:
        ta = _time.perf_counter()
        sel = _pick_search_stars(npts, stars.mag, centre, half_diag, 20)
        hyps = match_asterisms(npts[sel], sources[:30], centre) if len(sel) >= 3 else []
        refined = []
        for h in hyps:
            space = SearchSpace(12.0, np.radians(0.5), h.dx, h.dy, h.alpha_rad,
                                parities=(h.parity,))
            refined += search(pyr, npts[sel], centre, space, factors=chain[-1:], max_peaks=1,
                              method=s.correlation)[:1]
        found = attempt(refined, npts, sel, lambda h: h.parity < 0, "asterism", None)
        mode = "asterism"
        timings["asterism"] = _time.perf_counter() - ta
    if found is None and blind is not None and s.blind:
        tb = _time.perf_counter()
        v = _blind_verify(image, pyr, chain[-1], header, blind, sources, noise, s, saturation,
                          W, H)
        if v is not None and v.ok:
            found, mode, stars = (None, v), "blind", blind.stars
            ub, nominal_b = blind.sky.get(header, blind.stars, W, H)
            npts = _nominal_pixels(nominal_b, ub)
            sky = blind.sky
        elif v is not None and (best_fail is None or v.n_used > best_fail.n_used):
            best_fail = v
        timings["blind"] = _time.perf_counter() - tb
    if found is None and blind is not None and s.asterism and header.has_pointing:
        ta = _time.perf_counter()
        v = _sparse_verify(image, pyr, chain[-1], header, blind, sources, noise, s,
                           saturation, W, H, reach_px=half_diag + s.cold_range_px * 1.5)
        if v is not None and v.ok:
            found, mode, stars = (None, v), "sparse", blind.stars
            ub, nominal_b = blind.sky.get(header, blind.stars, W, H)
            npts = _nominal_pixels(nominal_b, ub)
            sky = blind.sky
        elif v is not None and 0 < v.n_pred < s.min_stars:
            # the star patterns agree but the catalog has too few stars here: say so
            best_fail = dataclasses.replace(v, reason=(
                f"sparse: {v.reason}; the catalog has too few stars in this field (a deeper "
                "one: ingest --catalog, or night.toml catalog_file)"))
        elif v is not None and (best_fail is None or v.n_used > best_fail.n_used):
            best_fail = v
        timings["sparse"] = _time.perf_counter() - ta
    if found is None:
        reason = "no placement of the reference stars verified"
        if best_fail is not None and best_fail.reason:
            reason += f"; best: {best_fail.reason}"
        res = failed_result(header, "no match", reason)
        res.seconds = _time.perf_counter() - t0
        res.timings = timings
        return res
    hyp, v = found
    tr = _time.perf_counter()
    row = _row(header, v, mode, npts, centre, W, H, t_mid, loc, sky)
    matches = pd.DataFrame({
        "frame_id": header.frame_id, "station": header.station,
        "star_id": stars.star_id[v.idx], "mag": stars.mag[v.idx],
        "x_pred_px": v.xy_pred[:, 0], "y_pred_px": v.xy_pred[:, 1],
        "x_px": v.xy_meas[:, 0], "y_px": v.xy_meas[:, 1],
        "x_fit_px": v.xy_fit[:, 0], "y_fit_px": v.xy_fit[:, 1], "resid_px": v.resid,
        "peak_dnu": v.peak, "background_dnu": v.bg, "flag": v.flag.astype(str),
        "used": v.used}, columns=MATCH_COLUMNS)
    res = FrameResult(row, matches, FrameState(v.R, v.focal_px, t_mid))
    timings["result"] = _time.perf_counter() - tr
    res.seconds = _time.perf_counter() - t0
    res.timings = timings
    return res


def pointing_crb_arcsec(sigma_px: np.ndarray, focal_px: float) -> float:
    """The Cramer-Rao bound (1 sigma per axis) of a camera's boresight direction from stars
    measured with independent centroid uncertainties ``sigma_px``: a common shift of all the
    stars is known to ``1 / sqrt(sum 1 / sigma_i^2)`` px (the roll and the focal length,
    fitted too, are nearly uncorrelated with it about the image centre). NaN without sigmas."""
    s = np.asarray(sigma_px, float)
    s = s[np.isfinite(s) & (s > 0)]
    if not len(s):
        return float("nan")
    return float(np.degrees(1.0 / np.sqrt(np.sum(1.0 / s ** 2)) / focal_px) * 3600.0)


def _nominal_pixels(nominal: Camera | None, u: np.ndarray) -> np.ndarray:
    """The stars' pixels through the nominal camera (the pointing guess), NaN where behind
    it or without a guess."""
    if nominal is None:
        return np.full((len(u), 2), np.nan)
    pts, front = predict_pixels(nominal, u)
    pts[~front] = np.nan
    return pts


def _blind_verify(image, pyr, k_score, header, blind: BlindSearch, sources: np.ndarray,
                  noise, s: CalibrateConfig, saturation, W: int, H: int) -> _Verified | None:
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
    return _verify(image, pyr, k_score, u, xy, sol.mirrored, fit.focal_px, xc, yc, noise, s,
                   saturation)


def _sparse_verify(image, pyr, k_score, header, blind: BlindSearch, sources: np.ndarray,
                   noise, s: CalibrateConfig, saturation, W: int, H: int,
                   reach_px: float) -> _Verified | None:
    """The last fallback, for a sparse field (a few bright stars in a shallow catalog, too
    few for the blind solve's quads) whose roll and focal length are uncertain: triangles of
    the 20 brightest blind stars within ``reach_px`` of the guessed centre against the 30
    brightest sources, roll, parity and scale free (:func:`.asterism.match_similar_triangles`),
    R from each placement's pairs, then the usual verification on the blind stars. None
    when no placement has four pairs."""
    xc, yc = (W - 1) / 2.0, (H - 1) / 2.0
    centre = np.array([xc, yc])
    u, nominal = blind.sky.get(header, blind.stars, W, H)
    pts = _nominal_pixels(nominal, u)
    sel = _pick_search_stars(pts, blind.stars.mag, centre, reach_px, 20)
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
        v = _verify(image, pyr, k_score, u, xy, h.parity < 0, fit.focal_px, xc, yc, noise, s,
                    saturation)
        if v.ok:
            return v
        if best is None or v.n_used > best.n_used:
            best = v
    return best


def _row(header, v: _Verified, mode, npts, centre, W, H, t_mid, loc, sky: SkyCache) -> dict:
    row = _empty_row(header, "ok", None, mode)
    R = v.R
    mirrored = bool(np.linalg.det(R) < 0)
    q = rotation_to_quaternion(MIRROR @ R if mirrored else R)
    # (dx, dy, alpha) of the final fit relative to the nominal camera (eq. 10 about the centre)
    ok = np.isfinite(npts[v.idx]).all(axis=1)
    src = (npts[v.idx][ok] - centre) * np.array([-1.0 if mirrored else 1.0, 1.0])
    if ok.sum() >= 2:
        rt = RigidTransform.fit(src, v.xy_fit[ok] - centre)
        dx, dy, alpha = rt.tx, rt.ty, float(np.degrees(rt.angle_rad))
    else:
        dx = dy = alpha = float("nan")  # no pointing guess to be off from
    cam = Camera(R, v.focal_px, W, H)
    row.update({"dx_px": dx, "dy_px": dy, "alpha_deg": alpha,
                "mirrored": mirrored, "score": v.score, "stars_predicted": v.n_pred,
                "stars_matched": v.n_matched, "stars_used": v.n_used, "rms_px": v.rms,
                **{c: float(R.ravel()[i]) for i, c in enumerate(_R_COLS)},
                "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3], "focal_px": v.focal_px,
                "xc_px": cam.xc, "yc_px": cam.yc, **fit_tan_wcs(cam, t_mid, loc,
                                                  to_icrs=lambda d: sky.icrs_deg(d, t_mid)),
                "pointing_crb_arcsec": pointing_crb_arcsec(v.sigma[v.used], v.focal_px)
                if v.sigma is not None else float("nan")})
    return row


def split_runs(frames: pd.DataFrame, max_gap_s: float) -> list[list[int]]:
    """Runs of consecutive frames (row positions of ``frames``): one station and region, in
    time order, a new run after a gap over ``max_gap_s``. ``frames`` has columns station,
    region, t_mid (UTC timestamps), frame_id."""
    runs = []
    if len(frames) == 0:
        return runs
    df = frames.reset_index(drop=True).copy()
    df["_pos"] = np.arange(len(df))
    df["_region"] = df.region.fillna("")
    for _, g in df.sort_values(["station", "_region", "t_mid", "frame_id"],
                               kind="stable").groupby(["station", "_region"], sort=True):
        t = g.t_mid.to_numpy(dtype="datetime64[ns]").astype(np.int64) / 1e9
        start = 0
        for i in range(1, len(g) + 1):
            if i == len(g) or t[i] - t[i - 1] > max_gap_s:
                runs.append([int(p) for p in g._pos.iloc[start:i]])
                start = i
    runs.sort(key=lambda r: (frames.station.iloc[r[0]], frames.frame_id.iloc[r[0]]))
    return runs


def calibrate_run(load_frames, stars: ReferenceStars | None, s: CalibrateConfig,
                  run_id: str, saturation: float | None = None,
                  blind: BlindSearch | None = None) -> list[FrameResult]:
    """Calibrate a run: ``load_frames`` yields (header, image or an error message) in time
    order; the first frame is matched cold, the next ones warm from the last calibrated
    frame (within ``max_gap_s``), falling back to cold. An image may be a
    :class:`geometry.sensor.SensorView` (black level off, mosaic as luminance): its saturation
    level then replaces ``saturation``. With ``blind``, a frame that no search places is
    solved blind, and the run goes on with the blind stars around its pointing; a run without
    reference stars of its own starts on the blind ones."""
    out = []
    prior: FrameState | None = None
    cache = SkyCache()
    if stars is None and blind is not None and s.blind:
        stars = blind.stars
    for header, image in load_frames:
        frame_saturation = saturation
        if isinstance(image, SensorView):
            image, frame_saturation = image.image, image.saturation
        if isinstance(image, str):
            res = failed_result(header, "failed", image)
        elif stars is None:
            res = failed_result(header, "failed", (
                f"no reference stars for region {header.region!r} (see the catalog stage's "
                "catalog_regions)" if header.region is not None else
                "no region: no REGION keyword, no region of night.toml's schedule at its "
                "time and none near its pointing guess"))
        else:
            if prior is not None and abs(float((header.t_mid - prior.t_mid).to_value("s"))) \
                    > s.max_gap_s:
                prior = None
            try:
                res = calibrate_frame(image, header, stars, s, prior, frame_saturation, cache,
                                      blind)
            except (ValueError, np.linalg.LinAlgError) as exc:
                res = failed_result(header, "failed", f"{type(exc).__name__}: {exc}")
            if res.state is not None:
                prior = res.state
            if res.row.get("mode") in ("blind", "sparse"):
                # the region's reference stars may not cover where the frame really points
                H, W = image.shape
                reach = np.degrees(0.75 * np.hypot(W, H) / res.row["focal_px"])
                stars = blind.around(res.row["wcs_crval1_deg"], res.row["wcs_crval2_deg"],
                                     reach)
        res.row["run_id"] = run_id
        out.append(res)
    return out


def result_tables(results: list[FrameResult]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``calibrations`` and ``star_matches`` rows of some frames' results."""
    cal = pd.DataFrame([r.row for r in results], columns=CALIBRATION_COLUMNS)
    parts = [r.matches for r in results if len(r.matches)]
    matches = (pd.concat(parts, ignore_index=True) if parts
               else pd.DataFrame(columns=MATCH_COLUMNS))
    for col in ("stars_predicted", "stars_matched", "stars_used"):
        cal[col] = cal[col].astype("int32")
    return cal, matches
