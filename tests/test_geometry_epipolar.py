"""Epipolar segment / line (paper Sec. 6) on the paper's baseline."""

from __future__ import annotations

import numpy as np
import pytest

from geometry import (
    epipolar_line_from_fundamental,
    epipolar_segment,
    fundamental_matrix,
    line_intersection,
    point_line_distance,
)


def _left_points(rig):
    xl, yl, _ = rig["cam_l"].project_points(
        rig["target"] + np.array([[0, 0, 0], [40.0, -30, 20], [-60, 10, 5]]), rig["o_l"]
    )
    return xl, yl


def test_projection_at_any_gated_range_lies_on_the_epipolar_line(paper_stereo_rig):
    rig = paper_stereo_rig
    xl, yl = _left_points(rig)
    seg = epipolar_segment(rig["cam_l"], rig["o_l"], xl, yl, rig["cam_r"], rig["o_r"])
    rays = rig["cam_l"].unproject(xl, yl)
    worst = 0.0
    for rng_km in np.linspace(15000.0, 50000.0, 36):
        xr, yr, _ = rig["cam_r"].project_points(rig["o_l"] + rng_km * rays, rig["o_r"])
        d = point_line_distance(seg.line[:, 0], seg.line[:, 1], seg.line[:, 2], xr, yr)
        worst = max(worst, float(d.max()))
    print(f"max distance of gated projections to the epipolar line: {worst:.2e} px")
    assert worst < 1e-6


def test_segment_endpoints_are_the_range_gate_projections(paper_stereo_rig):
    rig = paper_stereo_rig
    xl, yl = _left_points(rig)
    seg = epipolar_segment(rig["cam_l"], rig["o_l"], xl, yl, rig["cam_r"], rig["o_r"],
                           range_min_km=18000.0, range_max_km=22000.0)
    ray = rig["cam_l"].unproject(xl, yl)
    for r, end in ((18000.0, seg.start), (22000.0, seg.end)):
        xr, yr, _ = rig["cam_r"].project_points(rig["o_l"] + r * ray, rig["o_r"])
        np.testing.assert_allclose(end, np.stack([xr, yr], axis=-1), atol=1e-9)
    np.testing.assert_allclose(np.hypot(seg.line[:, 0], seg.line[:, 1]), 1.0, atol=1e-15)
    # the target (20,000 km) projects between the endpoints
    xt, yt, _ = rig["cam_r"].project_points(rig["target"], rig["o_r"])
    along = np.dot([xt - seg.start[0, 0], yt - seg.start[0, 1]], seg.end[0] - seg.start[0])
    assert 0 < along < np.sum((seg.end[0] - seg.start[0]) ** 2)


def test_fundamental_matrix_line_agrees_with_the_segment_line(paper_stereo_rig):
    rig = paper_stereo_rig
    xl, yl = _left_points(rig)
    F = fundamental_matrix(rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    assert np.linalg.matrix_rank(F, tol=1e-9) == 2
    lines = epipolar_line_from_fundamental(F, xl, yl)
    seg = epipolar_segment(rig["cam_l"], rig["o_l"], xl, yl, rig["cam_r"], rig["o_r"])
    for end in (seg.start, seg.end):
        d = point_line_distance(lines[:, 0], lines[:, 1], lines[:, 2], end[:, 0], end[:, 1])
        print(f"segment endpoints vs F line: {d.max():.2e} px")
        assert d.max() < 1e-6
    # x_r^T F x_l = 0 for the true correspondence
    xr, yr, _ = rig["cam_r"].project_points(rig["target"], rig["o_r"])
    val = np.array([xr, yr, 1.0]) @ F @ np.array([xl[0], yl[0], 1.0])
    assert abs(val) / np.linalg.norm(F @ [xl[0], yl[0], 1.0]) < 1e-6


def test_point_line_distance_hand_case():
    # line x + y - 2 = 0 scaled by 3; point (2, 2) is sqrt(2) away
    assert point_line_distance(3.0, 3.0, -6.0, 2.0, 2.0) == pytest.approx(np.sqrt(2.0))
    assert point_line_distance(1.0, 1.0, -2.0, 0.0, 0.0, signed=True) == pytest.approx(
        -np.sqrt(2.0)
    )


def test_line_intersection_hand_case_and_parallel_lines():
    x, y = line_intersection([1.0, 0.0, -3.0], [0.0, 1.0, 4.0])  # x = 3, y = -4
    assert (x, y) == pytest.approx((3.0, -4.0))
    x, y = line_intersection(np.array([[1.0, 1, 0], [1, -1, 0]]), np.array([[1.0, 1, 5],
                                                                         [1, 1, -2]]))
    assert np.isnan(x[0]) and np.isnan(y[0])
    assert (x[1], y[1]) == pytest.approx((1.0, 1.0))
