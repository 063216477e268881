"""Stereo triangulation (paper Sec. 6) and range uncertainty on the paper's baseline."""

from __future__ import annotations

import numpy as np
import pytest

from geometry import closest_approach, range_sigma_km, triangulate


def _observe(rig, point):
    xl, yl, fl = rig["cam_l"].project_points(point, rig["o_l"])
    xr, yr, fr = rig["cam_r"].project_points(point, rig["o_r"])
    assert np.all(fl) and np.all(fr)
    return xl, yl, xr, yr


def _args(rig, xl, yl, xr, yr):
    return (rig["cam_l"], rig["o_l"], xl, yl, rig["cam_r"], rig["o_r"], xr, yr)


def test_closest_approach_of_intersecting_rays():
    ca = closest_approach([0, 0, 0.0], [1, 0, 0.0], [10, -5, 0.0], [0, 2, 0.0])
    np.testing.assert_allclose(ca.midpoint, [10, 0, 0], atol=1e-12)
    assert (ca.t1, ca.t2, ca.miss) == pytest.approx((10.0, 5.0, 0.0), abs=1e-12)


def test_closest_approach_of_skew_rays_reports_miss_distance():
    ca = closest_approach(np.zeros((2, 3)), [[1, 0, 0.0]] * 2, [[3, 0, 1.0], [0, 4, 2.0]],
                          [[0, 1, 0.0], [0, 0, 1.0]])
    np.testing.assert_allclose(ca.miss, [1.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(ca.midpoint, [[3, 0, 0.5], [0, 2, 0]], atol=1e-12)


def test_triangulation_recovers_point_at_20000_km_within_1_m(paper_stereo_rig):
    rig = paper_stereo_rig
    # a few points around the target, 15,000-50,000 km
    offsets = np.array([[0, 0, 0], [30, -20, 10], [-5000.0, 2000, 3000], [9000, 9000, 20000]])
    points = rig["target"] + offsets
    obs = _observe(rig, points)
    for refine in (False, True):
        tri = triangulate(*_args(rig, *obs), refine=refine)
        err_m = np.linalg.norm(tri.position_km - points, axis=1) * 1000
        print(f"refine={refine}: max position error {err_m.max():.2e} m")
        assert np.all(err_m < 1.0)
        np.testing.assert_allclose(tri.range_left_km, np.linalg.norm(points - rig["o_l"], axis=1),
                                   atol=1e-3)
        np.testing.assert_allclose(tri.range_right_km,
                                   np.linalg.norm(points - rig["o_r"], axis=1), atol=1e-3)
        assert np.all(tri.miss_km < 1e-3)
    assert tri.range_left_km[0] == pytest.approx(20000.0, abs=1e-3)


def test_triangulate_accepts_scalars(paper_stereo_rig):
    rig = paper_stereo_rig
    xl, yl, xr, yr = (float(v) for v in _observe(rig, rig["target"]))
    tri = triangulate(*_args(rig, xl, yl, xr, yr))
    assert tri.position_km.shape == (1, 3)
    assert tri.range_left_km.shape == (1,)


def test_refinement_lowers_reprojection_error_of_noisy_matches(paper_stereo_rig):
    rig = paper_stereo_rig
    rng = np.random.default_rng(5)
    points = rig["target"] + rng.normal(scale=100.0, size=(20, 3))
    xl, yl, xr, yr = (v + rng.normal(scale=1.0, size=20) for v in _observe(rig, points))

    def reproj(X):
        a = rig["cam_l"].project_points(X, rig["o_l"])
        b = rig["cam_r"].project_points(X, rig["o_r"])
        return np.sum((a[0] - xl) ** 2 + (a[1] - yl) ** 2 + (b[0] - xr) ** 2 + (b[1] - yr) ** 2)

    mid = triangulate(*_args(rig, xl, yl, xr, yr)).position_km
    ref = triangulate(*_args(rig, xl, yl, xr, yr), refine=True).position_km
    assert reproj(ref) <= reproj(mid) + 1e-9


def test_range_sigma_doubles_with_pixel_sigma(paper_stereo_rig):
    rig = paper_stereo_rig
    obs = _observe(rig, rig["target"])
    s1 = range_sigma_km(*_args(rig, *obs), sigma_left_px=1.0)
    s2 = range_sigma_km(*_args(rig, *obs), sigma_left_px=2.0)
    print(f"1-px range sigma at 20,000 km: {s1[0]:.1f} km")
    assert s2[0] == pytest.approx(2.0 * s1[0], rel=1e-6)
    only_right = range_sigma_km(*_args(rig, *obs), sigma_left_px=0.0, sigma_right_px=1.0)
    assert 0 < only_right[0] < s1[0]


def test_range_sigma_matches_the_parallax_estimate(paper_stereo_rig):
    """sigma_r ~ r^2 / (B_perp f) x sqrt(2) px for isotropic 1-px errors in both images."""
    rig = paper_stereo_rig
    obs = _observe(rig, rig["target"])
    sigma = range_sigma_km(*_args(rig, *obs))[0]
    base = rig["o_r"] - rig["o_l"]
    los = (rig["target"] - rig["o_l"]) / np.linalg.norm(rig["target"] - rig["o_l"])
    b_perp = np.linalg.norm(base - np.dot(base, los) * los)
    f = rig["cam_l"].focal_px
    estimate = 20000.0**2 / (b_perp * f) * np.sqrt(2.0)
    print(f"range sigma {sigma:.1f} km vs estimate {estimate:.1f} km (B_perp {b_perp:.2f} km)")
    assert sigma == pytest.approx(estimate, rel=0.02)


def test_range_sigma_grows_as_range_squared(paper_stereo_rig):
    rig = paper_stereo_rig
    los = (rig["target"] - rig["o_l"]) / 20000.0
    near, far = rig["o_l"] + 15000.0 * los, rig["o_l"] + 30000.0 * los
    s = [range_sigma_km(*_args(rig, *_observe(rig, p)))[0] for p in (near, far)]
    assert s[1] / s[0] == pytest.approx(4.0, rel=0.01)
