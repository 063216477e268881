"""Calibrating one frame (:func:`calibrate_frame`): the modes tried in turn (warm, cold,
asterism, blind, sparse; see :mod:`.calibrate`), each a step on the frame's search state
(:class:`_Frame`), until a placement of the reference stars verifies."""

from __future__ import annotations

import dataclasses
import functools
import time as _time
from dataclasses import dataclass

import numpy as np
from astropy.time import Time

from geometry import Camera
from geometry.camera import star_tracking_rotation

from .asterism import extract_sources, match_asterisms
from .config import CalibrateConfig
from .project import predict_pixels
from .refine import image_noise
from .result import FrameResult, FrameState, failed_result, frame_row, match_columns
from .search import Pyramid, SearchSpace, coarse_factor, search
from .sky import BlindSearch, ReferenceStars, SkyCache, nominal_pixels, pick_search_stars
from .verify import Verified, blind_verify, sparse_verify, verify

__all__ = ["calibrate_frame"]

#: what :func:`calibrate_frame` uses when given no config: the stage's defaults, the focal
#: length held (a config's fit_focal 'auto' is decided per camera: CalibrateConfig.for_camera)
_FIXED_FOCAL = CalibrateConfig(fit_focal="no")


def _factor_chain(width: int, height: int) -> tuple[int, ...]:
    """Pyramid levels, coarsest first: k0, k0/4, ... down to 2 for frames whose coarsest
    level is 8 or more (the refinement window and the re-fit absorb +/- 2 px), else to 1."""
    k0 = coarse_factor(width, height)
    last = 2 if k0 >= 8 else 1
    chain = [k0]
    while chain[-1] > last:
        chain.append(max(chain[-1] // 4, last))
    return tuple(chain)

class _Header:
    """A frame header whose derived ``t_mid`` and ``location`` (astropy objects, costly to
    make) are computed once per frame, the location only if asked for (a warm frame between
    two rigorous sky computations never needs it)."""

    def __init__(self, header):
        self._header = getattr(header, "_header", header)
        self.t_mid = self._header.t_mid

    @functools.cached_property
    def location(self):
        return self._header.location

    def __getattr__(self, name):
        if name == "_header":  # not set yet (a copy or an unpickling in progress)
            raise AttributeError(name)
        return getattr(self._header, name)


@dataclass
class _Frame:
    """One frame's search state, from step to step: what every step reads (the image, its
    pyramid and noise, the reference stars' directions and nominal pixels) and what the steps
    hand on (the match ``found``, its ``mode``, the best failed verification)."""

    image: np.ndarray
    header: _Header
    stars: ReferenceStars
    s: CalibrateConfig
    saturation: float | None
    blind: BlindSearch | None
    W: int
    H: int
    xc: float
    yc: float
    centre: np.ndarray
    f0: float
    sparse: bool
    t_mid: Time
    sky: SkyCache
    u: np.ndarray
    nominal: Camera | None
    bg: float
    noise: float
    chain: tuple[int, ...]
    pyr: Pyramid
    timings: dict
    best_fail: Verified | None = None
    half_diag: float = float("nan")
    found: tuple | None = None
    mode: str | None = None
    npts: np.ndarray | None = None
    sources: np.ndarray | None = None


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
    sky = cache or SkyCache()
    u, nominal = sky.get(header, stars, W, H)
    bg, noise = image_noise(image)
    chain = _factor_chain(W, H)
    pyr = Pyramid(image, chain, noise=noise)
    timings["prepare"] = _time.perf_counter() - t0
    fr = _Frame(image, header, stars, s, saturation, blind, W, H, xc, yc, centre, f0, sparse,
                t_mid, sky, u, nominal, bg, noise, chain, pyr, timings)
    fr.half_diag = 0.5 * np.hypot(W, H)
    if prior is not None and not sparse:
        _warm(fr, prior)
    fr.npts = nominal_pixels(nominal, u)
    if fr.found is None and not sparse:
        _cold(fr)
    # the brightest sources, extracted once for both fallbacks
    if fr.found is None and (s.asterism or (blind is not None and s.blind)):
        fr.sources = extract_sources(image, bg, noise, max_sources=60)
    if fr.found is None and s.asterism and not sparse:
        _asterism(fr)
    if fr.found is None and blind is not None and s.blind:
        _blind(fr)
    if fr.found is None and blind is not None and s.asterism and header.has_pointing:
        _sparse(fr)
    if fr.found is None:
        return _no_match(fr, t0)
    return _matched(fr, t0)


def _attempt(fr: _Frame, hyps, pts, mirrored_of):
    """Verify placements in turn: the first that verifies, as (hypothesis, Verified), else
    None; the failure with most stars used is kept in ``fr.best_fail``."""
    for hyp in hyps:
        xy_placed = np.full((len(fr.stars), 2), np.nan)
        xy_placed[:] = hyp.apply(pts, fr.centre)
        v = verify(fr.image, fr.pyr, fr.chain[-1], fr.u, xy_placed, mirrored_of(hyp), fr.f0,
                   fr.xc, fr.yc, fr.noise, fr.s, fr.saturation)
        if v.ok:
            return hyp, v
        if fr.best_fail is None or v.n_used > fr.best_fail.n_used:
            fr.best_fail = v
    return None


def _warm(fr: _Frame, prior: FrameState) -> None:
    """Warm mode: the previous frame's R turned with the Earth predicts the stars, searched in
    windows that widen (``warm_ranges_px``)."""
    s, chain, centre = fr.s, fr.chain, fr.centre
    tw = _time.perf_counter()
    dt = prior.seconds_to(fr.t_mid)
    Rp = star_tracking_rotation(prior.R, dt)
    pts, front = predict_pixels(Camera(Rp, prior.focal_px, fr.W, fr.H), fr.u)
    pts[~front] = np.nan
    mirrored = bool(np.linalg.det(Rp) < 0)
    for w in s.warm_ranges_px:
        sel = pick_search_stars(pts, fr.stars.mag, centre, fr.half_diag + w * 1.5,
                                s.max_search_stars)
        if len(sel) < 3:
            break
        factors = tuple(k for k in chain if w / k >= 3 or k == chain[-1])
        space = SearchSpace(w, np.radians(s.warm_angle_deg), parities=(1,))
        hyps = search(fr.pyr, pts[sel], centre, space, factors=factors, max_peaks=2,
                      method=s.correlation)
        fr.found = _attempt(fr, hyps[:2], pts, lambda h, m=mirrored: m)
        if fr.found:
            fr.mode = "warm"
            break
    fr.timings["warm"] = _time.perf_counter() - tw


def _cold(fr: _Frame) -> None:
    """Cold mode: the header's pointing guess, every angle, both parities, +/-
    ``cold_range_px``."""
    s, npts = fr.s, fr.npts
    tc = _time.perf_counter()
    sel = pick_search_stars(npts, fr.stars.mag, fr.centre, fr.half_diag + s.cold_range_px * 1.5,
                            s.max_search_stars)
    if len(sel) >= 3:
        space = SearchSpace(s.cold_range_px, np.pi,
                            parities=(1, -1) if s.try_mirrored else (1,))
        hyps = search(fr.pyr, npts[sel], fr.centre, space, factors=fr.chain,
                      max_peaks=s.max_peaks, method=s.correlation)
        fr.found = _attempt(fr, hyps, npts, lambda h: h.parity < 0)
        fr.mode = "cold"
    fr.timings["cold"] = _time.perf_counter() - tc


def _asterism(fr: _Frame) -> None:
    """The asterism fallback: triangles of the brightest reference stars against the
    brightest sources, each placement refined by a narrow search."""
    s, npts, centre = fr.s, fr.npts, fr.centre
    ta = _time.perf_counter()
    sel = pick_search_stars(npts, fr.stars.mag, centre, fr.half_diag, 20)
    hyps = match_asterisms(npts[sel], fr.sources[:30], centre) if len(sel) >= 3 else []
    refined = []
    for h in hyps:
        space = SearchSpace(12.0, np.radians(0.5), h.dx, h.dy, h.alpha_rad,
                            parities=(h.parity,))
        refined += search(fr.pyr, npts[sel], centre, space, factors=fr.chain[-1:], max_peaks=1,
                          method=s.correlation)[:1]
    fr.found = _attempt(fr, refined, npts, lambda h: h.parity < 0)
    fr.mode = "asterism"
    fr.timings["asterism"] = _time.perf_counter() - ta


def _on_blind_stars(fr: _Frame, v: Verified, mode: str) -> None:
    """A blind or sparse match: the frame's result is on the blind stars (their sky cache)."""
    blind = fr.blind
    fr.found, fr.mode, fr.stars = (None, v), mode, blind.stars
    ub, nominal_b = blind.sky.get(fr.header, blind.stars, fr.W, fr.H)
    fr.npts = nominal_pixels(nominal_b, ub)
    fr.sky = blind.sky


def _blind(fr: _Frame) -> None:
    """The blind fallback (:func:`.verify.blind_verify`)."""
    tb = _time.perf_counter()
    v = blind_verify(fr.image, fr.pyr, fr.chain[-1], fr.header, fr.blind, fr.sources, fr.noise,
                     fr.s, fr.saturation, fr.W, fr.H)
    if v is not None and v.ok:
        _on_blind_stars(fr, v, "blind")
    elif v is not None and (fr.best_fail is None or v.n_used > fr.best_fail.n_used):
        fr.best_fail = v
    fr.timings["blind"] = _time.perf_counter() - tb


def _sparse(fr: _Frame) -> None:
    """The sparse fallback (:func:`.verify.sparse_verify`); a sparse catalog is named in the
    reason when the star patterns agree but too few stars are in view."""
    s = fr.s
    ta = _time.perf_counter()
    v = sparse_verify(fr.image, fr.pyr, fr.chain[-1], fr.header, fr.blind, fr.sources,
                      fr.noise, s, fr.saturation, fr.W, fr.H,
                      reach_px=fr.half_diag + s.cold_range_px * 1.5)
    if v is not None and v.ok:
        _on_blind_stars(fr, v, "sparse")
    elif v is not None and 0 < v.n_pred < s.min_stars:
        # the star patterns agree but the catalog has too few stars here: say so
        fr.best_fail = dataclasses.replace(v, reason=(
            f"sparse: {v.reason}; the catalog has too few stars in this field (a deeper "
            "one: ingest --catalog, or night.toml catalog_file)"))
    elif v is not None and (fr.best_fail is None or v.n_used > fr.best_fail.n_used):
        fr.best_fail = v
    fr.timings["sparse"] = _time.perf_counter() - ta


def _no_match(fr: _Frame, t0: float) -> FrameResult:
    """The result of a frame no mode placed, with the best failure's reason."""
    reason = "no placement of the reference stars verified"
    if fr.best_fail is not None and fr.best_fail.reason:
        reason += f"; best: {fr.best_fail.reason}"
    res = failed_result(fr.header, "no match", reason)
    res.seconds = _time.perf_counter() - t0
    res.timings = fr.timings
    return res


def _matched(fr: _Frame, t0: float) -> FrameResult:
    """The result of a verified match: its row, its star matches and the state for the next
    frame."""
    hyp, v = fr.found
    tr = _time.perf_counter()
    row = frame_row(fr.header, v, fr.mode, fr.npts, fr.centre, fr.W, fr.H, fr.t_mid, None,
                    fr.sky)
    matches = match_columns(fr.header, fr.stars, v)
    res = FrameResult(row, matches, FrameState(v.R, v.focal_px, fr.t_mid))
    fr.timings["result"] = _time.perf_counter() - tr
    res.seconds = _time.perf_counter() - t0
    res.timings = fr.timings
    return res
