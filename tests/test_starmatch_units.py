"""Star matching and rotation calibration, piece by piece: each pure module's behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from astropy import units
from astropy.time import Time
from astropy.wcs import WCS

from algorithms.astrometry.asterism import match_asterisms, match_similar_triangles
from algorithms.astrometry.calibrate import split_runs
from algorithms.astrometry.project import nominal_camera, predict_pixels, tangent_plane_pixels
from algorithms.astrometry.refine import psf_fit, refine_paper, refine_stars
from algorithms.astrometry.rotation import (
    gauss_newton_eq14,
    nearest_rotation,
    reproject,
    solve_rotation,
    wahba,
)
from algorithms.astrometry.search import (
    Hypothesis,
    Pyramid,
    SearchSpace,
    correlate_fft,
    correlate_sparse,
    search,
)
from algorithms.astrometry.wcs import fit_tan_wcs, wcs_from_row
from geometry import (
    Camera,
    camera_rays,
    itrs_to_radec_deg,
    rotation_angle_between,
    rotation_look_at,
    star_unit_vectors_itrs,
)
from pipelines.simulate.render import add_gaussian

ARCSEC = np.radians(1 / 3600)


def _camera(mirrored=False, roll=0.3, W=2352, H=1568, f=79800.0):
    R = rotation_look_at([0.3, -0.5, 0.8], [0, 0, 1.0], roll, mirrored=mirrored)
    return Camera(R, f, W, H)


def _stars_in(cam, n, rng):
    x = rng.uniform(20, cam.width - 20, n)
    y = rng.uniform(20, cam.height - 20, n)
    return cam.unproject(x, y), np.stack([x, y], axis=1)


def _render(W, H, xy, flux, rng, sigma=1.4, bg=5.0):
    img = np.zeros((H, W))
    for (x, y), fl in zip(xy, flux, strict=True):
        add_gaussian(img, x, y, fl, sigma)
    return np.clip(rng.poisson(img + bg) + rng.normal(0, 1, img.shape), 0, 255).astype(np.uint8)


# --- rotation -------------------------------------------------------------------------------

@pytest.mark.parametrize("mirrored", [False, True])
def test_wahba_recovers_the_rotation_from_exact_rays(mirrored):
    cam = _camera(mirrored)
    u, xy = _stars_in(cam, 12, np.random.default_rng(1))
    R = wahba(u, camera_rays(xy[:, 0], xy[:, 1], cam.focal_px, cam.xc, cam.yc),
              mirrored=mirrored)
    assert np.linalg.det(R) == pytest.approx(-1.0 if mirrored else 1.0)
    assert np.max(np.abs(R - cam.R)) < 1e-12


def test_solve_rotation_rejects_an_outlier_and_fits_the_rest():
    cam = _camera()
    rng = np.random.default_rng(2)
    u, xy = _stars_in(cam, 20, rng)
    noisy = xy + rng.normal(0, 0.05, xy.shape)
    noisy[3] += (4.0, -3.0)  # a star blended with a neighbour
    fit = solve_rotation(u, noisy, cam.focal_px, cam.xc, cam.yc)
    assert not fit.used[3] and fit.n_used == 19
    assert fit.rms_px < 0.1
    assert np.max(np.hypot(*(reproject(fit.R, u, fit.focal_px, cam.xc, cam.yc) - xy).T)) < 0.1


def test_weighting_by_centroid_uncertainty_brings_r_closer_to_the_truth():
    cam = _camera()
    rng = np.random.default_rng(11)
    sigma = np.r_[np.full(10, 0.01), np.full(30, 0.08)]  # bright stars and faint ones
    err = {False: [], True: []}
    for _ in range(40):
        u, xy = _stars_in(cam, 40, rng)
        noisy = xy + rng.normal(0, 1, xy.shape) * sigma[:, None]
        for weighted in (False, True):
            fit = solve_rotation(u, noisy, cam.focal_px, cam.xc, cam.yc,
                                 sigma_px=sigma if weighted else None)
            err[weighted].append(rotation_angle_between(fit.R, cam.R))
    assert np.median(err[True]) < 0.5 * np.median(err[False])


def test_a_star_many_of_its_own_sigmas_off_is_rejected_under_the_floor():
    cam = _camera()
    rng = np.random.default_rng(12)
    u, xy = _stars_in(cam, 30, rng)
    sigma = np.full(30, 0.03)
    noisy = xy + rng.normal(0, 0.03, xy.shape)
    noisy[5] += (0.3, -0.25)  # blended with an uncatalogued neighbour: 0.4 px, 13 sigma
    plain = solve_rotation(u, noisy, cam.focal_px, cam.xc, cam.yc)
    weighted = solve_rotation(u, noisy, cam.focal_px, cam.xc, cam.yc, sigma_px=sigma)
    assert plain.used[5]  # within reject_floor_px (0.6 px)
    assert not weighted.used[5] and weighted.n_used == 29


def test_solve_rotation_refines_the_focal_length_when_asked():
    cam = _camera()
    u, xy = _stars_in(cam, 20, np.random.default_rng(3))
    fit = solve_rotation(u, xy, cam.focal_px * 1.002, cam.xc, cam.yc, fit_focal=True)
    assert fit.focal_px == pytest.approx(cam.focal_px, rel=1e-6)


def test_papers_eq14_fits_nine_entries_that_are_not_a_rotation():
    cam = _camera()
    rng = np.random.default_rng(4)
    u, xy = _stars_in(cam, 15, rng)
    M = gauss_newton_eq14(u, xy + rng.normal(0, 0.3, xy.shape), cam.focal_px, cam.xc, cam.yc)
    M = M / np.cbrt(np.linalg.det(M))
    assert np.max(np.abs(M @ M.T - np.eye(3))) > 1e-6  # free entries: not orthonormal
    proj = u @ M.T
    px = cam.xc + cam.focal_px * proj[:, 0] / proj[:, 2]
    assert np.sqrt(np.mean((px - xy[:, 0]) ** 2)) < 1.0  # but it reprojects the stars
    # and its nearest rotation does not: the free entries trade off on a narrow field
    polar = reproject(nearest_rotation(M), u, cam.focal_px, cam.xc, cam.yc)
    assert np.sqrt(np.mean(np.sum((polar - xy) ** 2, axis=1))) > 2.0


# --- refinement -----------------------------------------------------------------------------

def test_paper_refinement_averages_the_pixels_within_five_percent_of_the_peak():
    img = np.zeros((20, 20))
    img[10, 10] = img[10, 11] = 100.0
    img[10, 9] = 96.0  # within 5 %
    img[11, 10] = 90.0  # not
    xy, peak, edge = refine_paper(img, np.array([[9.0, 11.0]]))
    assert xy[0] == pytest.approx([10.0, 10.0]) and peak[0] == 100.0 and not edge[0]


def test_windowed_centroid_is_sub_pixel_where_the_papers_step_is_not():
    rng = np.random.default_rng(5)
    true = np.stack([rng.uniform(30, 170, 40), rng.uniform(30, 170, 40)], axis=1)
    true = true[np.min(np.hypot(*(true[:, None] - true[None]).transpose(2, 0, 1))
                       + np.eye(40) * 99, axis=1) > 12]
    img = _render(200, 200, true, np.full(len(true), 1500.0), rng)
    start = true + rng.uniform(-2, 2, true.shape)
    paper = refine_stars(img, start, centroid="paper")
    window = refine_stars(img, start)
    assert np.all(window.ok)
    err_w = np.sqrt(np.mean(np.sum((window.xy - true) ** 2, axis=1)))
    err_p = np.sqrt(np.mean(np.sum((paper.xy - true) ** 2, axis=1)))
    assert err_w < 0.08 < err_p


def test_a_hot_pixel_or_empty_sky_is_not_taken_for_a_star():
    rng = np.random.default_rng(6)
    img = rng.poisson(5.0, (60, 60)).astype(np.uint8)
    img[20, 20] = 200
    meas = refine_stars(img, np.array([[20.0, 21.0], [40.0, 40.0]]))
    assert list(meas.flag) == ["not star-like", "no star"]


def _faint_field(seed, n=40, flux=1500.0, size=200):
    rng = np.random.default_rng(seed)
    true = np.stack([rng.uniform(20, size - 20, n), rng.uniform(20, size - 20, n)], axis=1)
    far = np.min(np.hypot(*(true[:, None] - true[None]).transpose(2, 0, 1)) + np.eye(n) * 99,
                 axis=1) > 14
    true = true[far]
    return true, _render(size, size, true, np.full(len(true), flux), rng), rng


def test_psf_fit_centroids_faint_stars_better_than_the_window_and_knows_its_error():
    err_w, err_p, pulls = [], [], []
    for seed in range(4):
        true, img, rng = _faint_field(20 + seed)
        start = true + rng.uniform(-1.5, 1.5, true.shape)
        window = refine_stars(img, start, centroid="window")
        psf = refine_stars(img, start, centroid="psf")
        assert np.all(psf.ok) and np.all(np.isnan(window.sigma))
        err_w.append(window.xy - true)
        err_p.append(psf.xy - true)
        pulls.append((psf.xy - true) / psf.sigma[:, None])
    rms = [float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for e in (err_w, err_p)]
    assert rms[1] < 0.85 * rms[0]
    assert 0.7 < np.sqrt(np.mean(np.concatenate(pulls) ** 2)) < 1.4  # sigma is the scatter


def test_psf_fit_leaves_saturated_pixels_out():
    rng = np.random.default_rng(21)
    true = np.array([[30.3, 29.6]])
    img = _render(60, 60, true, [20000.0], rng)  # the core clips at 255
    assert (img == 255).sum() >= 5
    p, sigma, _ = psf_fit(img, true + 0.4, np.array([5.0]), noise=2.4)
    assert np.hypot(*(p[0, :2] - true[0])) < 0.05
    assert p[0, 2] == pytest.approx(20000.0, rel=0.1)  # the flux, from the wings


def test_psf_fit_leaves_a_float_frames_nan_pixel_out():
    rng = np.random.default_rng(23)
    img = np.zeros((60, 60))
    add_gaussian(img, 30.3, 29.6, 3000.0, 1.4)
    img = (rng.poisson(img + 5.0) + 0.0).astype(np.float32)
    img[31, 28] = np.nan
    p, sigma, _ = psf_fit(img, np.array([[30.0, 30.0]]), np.array([5.0]), noise=2.4)
    assert np.isfinite(sigma[0]) and np.hypot(p[0, 0] - 30.3, p[0, 1] - 29.6) < 0.1


def test_a_saturated_plateau_across_the_refinement_window_is_not_an_edge():
    img = np.full((40, 40), 5.0)
    img[12:29, 19:22] = 255.0  # a bleed trail taller than the 7 x 7 window
    xy, peak, edge = refine_paper(img, np.array([[20.0, 20.0]]))
    assert not edge[0] and xy[0] == pytest.approx([20.0, 20.0])
    _, _, edge = refine_paper(img, np.array([[20.0, 31.0]]))  # only its end, on the border
    assert edge[0]


def test_a_star_the_gaussian_does_not_describe_keeps_its_windowed_centroid():
    rng = np.random.default_rng(22)
    img = np.clip(rng.poisson(5.0, (60, 60)) + 0.0, 0, 255)
    ys, xs = np.mgrid[0:60, 0:60]
    ring = np.exp(-0.5 * ((np.hypot(xs - 30.2, ys - 29.7) - 3.0) / 0.7) ** 2)  # a doughnut
    img = np.clip(img + 200 * ring, 0, 255).astype(np.uint8)
    start = np.array([[30.0, 30.0]])
    window = refine_stars(img, start, centroid="window")
    psf = refine_stars(img, start, centroid="psf")
    assert psf.xy[0] == pytest.approx(window.xy[0])
    assert psf.sigma[0] > 0.0


# --- search ---------------------------------------------------------------------------------

def test_sparse_and_fft_correlation_compute_the_same_objective():
    rng = np.random.default_rng(7)
    L = rng.random((50, 70)).astype(np.float32)
    pos = np.stack([rng.integers(-10, 80, (5, 9)), rng.integers(-10, 60, (5, 9))], axis=-1)
    np.testing.assert_allclose(correlate_sparse(L, pos, 6), correlate_fft(L, pos, 6),
                               atol=1e-4)
    # and the definition: sum over the stars of L at the shifted positions, 0 off the image
    a, j, i = 2, 3, 8
    expect = sum(L[y + j - 6, x + i - 6] for x, y in pos[a]
                 if 0 <= y + j - 6 < 50 and 0 <= x + i - 6 < 70)
    assert correlate_sparse(L, pos, 6)[a, j, i] == pytest.approx(expect, abs=1e-5)


@pytest.mark.parametrize("alpha_deg, parity", [(0.0, 1), (180.0, 1), (-73.0, -1)])
def test_cold_search_finds_offset_rotation_and_reflection(alpha_deg, parity):
    rng = np.random.default_rng(8)
    W, H = 1176, 784
    pts = np.stack([rng.uniform(-300, W + 300, 60), rng.uniform(-300, H + 300, 60)], axis=1)
    centre = np.array([(W - 1) / 2, (H - 1) / 2])
    truth = Hypothesis(-230.0, 170.0, np.radians(alpha_deg), parity)
    img = _render(W, H, truth.apply(pts, centre), rng.uniform(800, 5000, 60), rng)
    pyr = Pyramid(img, (8, 2, 1))
    best = search(pyr, pts, centre, SearchSpace(300.0, parities=(1, -1)), factors=(8, 2, 1))[0]
    assert best.parity == parity
    placed, want = best.apply(pts, centre), truth.apply(pts, centre)
    inside = (want[:, 0] > 0) & (want[:, 0] < W) & (want[:, 1] > 0) & (want[:, 1] < H)
    assert np.max(np.hypot(*(placed - want)[inside].T)) < 2.0


def test_asterisms_vote_for_the_placement_of_a_rotated_mirrored_pattern():
    rng = np.random.default_rng(9)
    pts = rng.uniform(0, 1000, (15, 2))
    centre = np.array([500.0, 400.0])
    truth = Hypothesis(40.0, -25.0, np.radians(131.0), -1)
    sources = np.concatenate([truth.apply(pts, centre)[:12] + rng.normal(0, 0.5, (12, 2)),
                              rng.uniform(0, 1000, (10, 2))])
    best = match_asterisms(pts, sources, centre)[0]
    assert best.parity == -1
    assert np.max(np.hypot(*(best.apply(pts, centre) - truth.apply(pts, centre)).T)) < 3.0


@pytest.mark.parametrize("parity", [1, -1])
def test_similar_triangles_recover_roll_scale_and_parity_of_a_sparse_field(parity):
    """Six stars, all there is in a sparse field, among 24 sources: turned 58 deg, 0.8 %
    larger than predicted (lens data), shifted 70 px; the placement and its six pairs are
    found."""
    rng = np.random.default_rng(58)
    centre = np.array([539.5, 959.5])
    pts = rng.uniform([0, 0], [1080, 1920], (6, 2))
    scale, a, shift = 1.008, np.radians(58.0), np.array([-67.0, -172.0])
    q = (pts - centre) * np.array([parity, 1.0])
    rot = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    seen = scale * q @ rot + centre + shift + rng.normal(0, 0.3, (6, 2))
    sources = np.concatenate([seen, rng.uniform([0, 0], [1080, 1920], (18, 2))])
    order = rng.permutation(len(sources))
    sources = sources[order]
    best = match_similar_triangles(pts, sources, centre)[0]
    assert best.parity == parity
    assert best.scale == pytest.approx(scale, abs=1e-3)
    assert np.degrees(best.alpha_rad) == pytest.approx(58.0, abs=0.1)
    assert sorted(map(tuple, best.pairs)) == sorted(
        (i, int(np.flatnonzero(order == i)[0])) for i in range(6))


def test_similar_triangles_refuse_a_scale_outside_the_tolerance():
    rng = np.random.default_rng(3)
    centre = np.array([500.0, 500.0])
    pts = rng.uniform(0, 1000, (8, 2))
    sources = 1.2 * (pts - centre) + centre  # 20 % larger: not the lens data's +/- 5 %
    assert match_similar_triangles(pts, sources, centre, scale_tol=0.05) == []
    assert match_similar_triangles(pts, sources, centre, scale_tol=0.25)[0].scale == \
        pytest.approx(1.2)


# --- projection and WCS ----------------------------------------------------------------------

def test_the_nominal_camera_keeps_the_star_set_shape_where_eq_4_9_does_not(paper_feleacu):
    # a field at Dec ~58 deg (the paper's Molniya region): the true image of the stars
    t = Time("2012-10-22T23:40:00", scale="utc")
    cam = _camera()
    u, xy = _stars_in(cam, 10, np.random.default_rng(10))
    ra, dec = itrs_to_radec_deg(u, t)

    def spread(p):
        return np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))

    u_app = star_unit_vectors_itrs(ra, dec, t)
    c_ra, c_dec = itrs_to_radec_deg(cam.boresight, t)
    nominal = nominal_camera(c_ra + 0.05, c_dec - 0.03, t, None, cam.focal_px, 2352, 1568)
    pred, _ = predict_pixels(nominal, u_app)
    assert np.max(np.abs(spread(pred) - spread(xy))) < 0.2  # a rigid move from the truth
    tp = tangent_plane_pixels(ra, dec, cam.focal_px, cam.width, cam.height)
    assert np.max(np.abs(spread(tp) - spread(xy))) > 5.0  # eq. 4-9: cos(mean Dec) distorts


def test_wcs_has_one_based_crpix_and_maps_rays_to_their_pixels(paper_feleacu):
    t = Time("2012-10-22T22:22:04.5", scale="utc")
    cam = _camera()
    cols = fit_tan_wcs(cam, t, paper_feleacu.location)
    assert (cols["wcs_crpix1"], cols["wcs_crpix2"]) == (cam.xc + 1, cam.yc + 1)
    x = np.array([0.0, 1000.0, 2351.0])
    y = np.array([0.0, 700.0, 1567.0])
    ra, dec = itrs_to_radec_deg(cam.unproject(x, y), t, location=paper_feleacu.location)
    w = wcs_from_row(cols)
    assert isinstance(w, WCS)
    px, py = w.world_to_pixel_values(ra, dec)  # astropy's pixel API is 0-based
    assert np.max(np.hypot(px - x, py - y)) < 0.05


def test_a_runs_cached_icrs_transform_gives_the_rigorous_wcs(frame_header):
    import dataclasses

    from algorithms.astrometry.calibrate import ReferenceStars, SkyCache

    rng = np.random.default_rng(13)
    n = 60  # reference stars over the region, as the catalog stage gives them
    stars = ReferenceStars(np.arange(n), frame_header.ra_deg + rng.uniform(-1.2, 1.2, n),
                           frame_header.dec_deg + rng.uniform(-1.0, 1.0, n),
                           np.full(n, 11.0, np.float32))
    cache = SkyCache()
    cache.get(frame_header, stars, 2352, 1568)
    later = dataclasses.replace(frame_header, date_obs=frame_header.date_obs + 40 * units.s)
    cam = _camera()
    cam = Camera(rotation_look_at(star_unit_vectors_itrs(frame_header.ra_deg + 0.3,
                                                         frame_header.dec_deg - 0.2,
                                                         later.t_mid, location=later.location),
                                  [0, 0, 1.0], 0.7), cam.focal_px, 2352, 1568)
    rigorous = fit_tan_wcs(cam, later.t_mid, later.location)
    cached = fit_tan_wcs(cam, later.t_mid, later.location,
                         to_icrs=lambda d: cache.icrs_deg(d, later.t_mid))
    x = np.array([0.0, 1175.5, 2351.0, 300.0])
    y = np.array([0.0, 783.5, 1567.0, 1400.0])
    ra, dec = wcs_from_row(rigorous).pixel_to_world_values(x, y)
    px, py = wcs_from_row(cached).world_to_pixel_values(ra, dec)
    assert np.max(np.hypot(px - x, py - y)) < 0.005  # px: 0.013 arcsec


# --- runs -----------------------------------------------------------------------------------

def test_runs_split_by_station_region_and_time_gaps():
    import pandas as pd

    t0 = pd.Timestamp("2012-10-22T22:00:00", tz="UTC")
    sec = [0, 8, 16, 400, 408, 0, 8]
    frames = pd.DataFrame({
        "frame_id": [f"f{i}" for i in range(7)],
        "station": ["a"] * 5 + ["b"] * 2, "region": ["R"] * 7,
        "t_mid": [t0 + pd.Timedelta(seconds=s) for s in sec]})
    assert split_runs(frames, 120.0) == [[0, 1, 2], [3, 4], [5, 6]]


def test_rotation_angle_of_a_roll_error_is_the_roll():
    # why the rotation-angle figure is dominated by roll: a roll about the boresight of e
    # moves the corner pixels by only r * e
    cam = _camera()
    e = 4 * ARCSEC
    c, s = np.cos(e), np.sin(e)
    R2 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ cam.R
    assert np.degrees(rotation_angle_between(R2, cam.R)) * 3600 == pytest.approx(4.0)
    assert 1413 * e < 0.03  # px at the corner of a 2352 x 1568 frame
