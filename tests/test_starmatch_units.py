"""Star matching and rotation calibration, piece by piece: each pure module's behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.time import Time
from astropy.wcs import WCS

from geometry import (
    Camera,
    itrs_to_radec_deg,
    rotation_angle_between,
    rotation_look_at,
    star_unit_vectors_itrs,
)
from pipelines.simulate.render import add_gaussian
from stages.starmatch.asterism import match_asterisms
from stages.starmatch.calibrate import split_runs
from stages.starmatch.project import nominal_camera, predict_pixels, tangent_plane_pixels
from stages.starmatch.refine import refine_paper, refine_stars
from stages.starmatch.rotation import (
    gauss_newton_eq14,
    nearest_rotation,
    pixel_rays,
    reproject,
    solve_rotation,
    wahba,
)
from stages.starmatch.search import (
    Hypothesis,
    Pyramid,
    SearchSpace,
    correlate_fft,
    correlate_sparse,
    search,
)
from stages.starmatch.wcs import fit_tan_wcs, wcs_from_row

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
    R = wahba(u, pixel_rays(xy, cam.focal_px, cam.xc, cam.yc), mirrored=mirrored)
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
