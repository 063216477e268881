"""Stereo correspondence and triangulation on synthetic streaks (paper Sec. 6)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from algorithms.stereo import Blobs, TriangulateConfig, identify, match_pair
from geometry import Camera, rotation_look_at


def _blobs(segments, edge=None):
    """Blobs from ((x0, y0), (x1, y1)) segments: centroid = midpoint, axis from the ends."""
    seg = np.asarray(segments, float).reshape(-1, 2, 2)
    p0, p1 = seg[:, 0], seg[:, 1]
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(length > 0, length, 1)[:, None]
    u[length == 0] = [1.0, 0.0]
    c = 0.5 * (p0 + p1)
    n = len(seg)
    return Blobs(np.arange(n), c[:, 0], c[:, 1], u[:, 0], u[:, 1], p0[:, 0], p0[:, 1],
                 p1[:, 0], p1[:, 1], length, np.full(n, 2.5),
                 np.zeros(n, bool) if edge is None else np.asarray(edge, bool))


def _streak(rig, X, V, exptime=5.0):
    """Left and right image segments of an object at X (km) moving at V (km/s)."""
    ends = [X - V * exptime / 2, X + V * exptime / 2]
    out = []
    for cam, o in ((rig["cam_l"], rig["o_l"]), (rig["cam_r"], rig["o_r"])):
        pts = [cam.project_points(e, o)[:2] for e in ends]
        out.append(((float(pts[0][0]), float(pts[0][1])), (float(pts[1][0]), float(pts[1][1]))))
    return out


def _rig_velocity(rig, angle_deg, speed=3.0):
    """A velocity perpendicular to the line of sight, at an angle in the left image."""
    cam = rig["cam_l"]
    a = np.radians(angle_deg)
    return speed * (np.cos(a) * cam.R[0] + np.sin(a) * cam.R[1])


def test_a_streak_is_matched_on_its_axis_and_ranged(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    res = match_pair(_blobs([(l0, l1)]), _blobs([(r0, r1)]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert res.method[0] == "axis"
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 0.5
    assert np.linalg.norm(res.position_km[0] - X) < 1.0
    assert 0 < res.sigma_range_km[0] < 100


def test_a_displaced_left_centroid_moves_the_point_along_the_track_not_in_range(
        paper_stereo_rig):
    """The paper's reason for the axis intersection: lost pixels shift the centroid."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    l0 = np.asarray(l0)
    l1 = np.asarray(l1)
    cut = l0 + 0.3 * (l1 - l0)  # a star's mask ate 30 % of the left streak
    res = match_pair(_blobs([(cut, l1)]), _blobs([(r0, r1)]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 2.0


def test_streak_along_the_epipolar_line_uses_the_centroids(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    # direction of the epipolar line in the left image: the baseline's image motion
    cam = rig["cam_l"]
    near = cam.project_points(X + 1e-3 * (rig["o_r"] - rig["o_l"]), rig["o_l"])
    here = cam.project_points(X, rig["o_l"])
    ang = float(np.degrees(np.arctan2(near[1] - here[1], near[0] - here[0])))
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, float(ang) + 1.0))
    res = match_pair(_blobs([(l0, l1)]), _blobs([(r0, r1)]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert res.method[0] == "centroid"
    assert res.axis_angle_deg[0] < 3
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 0.5 + \
        2 * res.sigma_range_km[0]


def test_false_candidates_out_of_gate_and_at_infinity_are_rejected(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    V = _rig_velocity(rig, 30.0)
    o_l = rig["o_l"]
    u = (X - o_l) / np.linalg.norm(X - o_l)
    segs = [_streak(rig, X, V)]
    for dist in (8000.0, 90000.0, 1e9):  # a real object too near, too far, and a star
        segs.append(_streak(rig, o_l + dist * u + np.array([60.0, -40.0, 20.0]) * dist / 2e4,
                            V * dist / 2e4))
    left = _blobs([s[0] for s in segs])
    right = _blobs([s[1] for s in segs])
    res = match_pair(left, right, rig["cam_l"], o_l, rig["cam_r"], rig["o_r"])
    det = res.detections
    assert len(det) == 1 and res.i[det[0]] == 0 and res.j[det[0]] == 0


def test_colocated_geo_streaks_are_assigned_one_to_one(paper_feleacu, paper_marisel):
    """Several GEO satellites within a few tens of px: every one matched to itself."""
    o_l, o_r = paper_feleacu.itrs_km, paper_marisel.itrs_km
    lon = np.radians(23.0)
    geo = 42164.0 * np.array([np.cos(lon), np.sin(lon), 0.0])
    cam_l = Camera(rotation_look_at(geo - o_l, [0, 0, 1.0]), 79772.22, 2352, 1568)
    cam_r = Camera(rotation_look_at(geo - o_r, [0, 0, 1.0], np.radians(3)), 79839.6, 2352, 1568)
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    rig = {"cam_l": cam_l, "cam_r": cam_r, "o_l": o_l, "o_r": o_r}
    v = 2.6 * east  # km/s: a star-tracking mount sees GEO objects drift ~15"/s, all alike
    segs = [_streak(rig, geo + off, v) for off in
            (np.zeros(3), np.array([0, 0, 8.0]), np.array([0, 0, -7.0]), 6.0 * east)]
    left = _blobs([s[0] for s in segs])
    right = _blobs([s[1] for s in segs])
    res = match_pair(left, right, cam_l, o_l, cam_r, o_r)
    det = res.detections
    assert sorted(zip(res.i[det], res.j[det], strict=True)) == [(k, k) for k in range(4)]
    assert np.all(np.abs(res.range_left_km[det] - np.linalg.norm(geo - o_l)) < 60)


def test_a_streak_cut_in_two_on_both_sides_gives_two_detections_of_one_object(
        paper_stereo_rig):
    import pandas as pd

    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    l0, l1, r0, r1 = (np.asarray(v) for v in (l0, l1, r0, r1))
    left = _blobs([(l0, l0 + 0.45 * (l1 - l0)), (l0 + 0.55 * (l1 - l0), l1)])
    right = _blobs([(r0, r0 + 0.6 * (r1 - r0)), (r0 + 0.7 * (r1 - r0), r1)])
    res = match_pair(left, right, rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    det = res.detections
    assert len(det) == 2  # each piece is a valid measurement (at its own instant)
    rng = np.linalg.norm(X - rig["o_l"])
    assert np.all(np.abs(res.range_left_km[det] - rng) < 2)
    xl, yl, _ = rig["cam_l"].project_points(X, rig["o_l"])
    xr, yr, _ = rig["cam_r"].project_points(X, rig["o_r"])
    pred = pd.DataFrame({"object_id": ["a"], "x_left_px": [float(xl)], "y_left_px": [float(yl)],
                         "x_right_px": [float(xr)], "y_right_px": [float(yr)],
                         "range_left_lt_km": [rng]})
    ids = identify(res.x_left[det], res.y_left[det], res.x_right[det], res.y_right[det],
                   res.range_left_km[det], res.sigma_range_km[det], pred, 79772.22, 79839.6)[0]
    assert list(ids) == ["a", "a"]


def test_no_candidates_on_one_side(paper_stereo_rig):
    rig = paper_stereo_rig
    res = match_pair(_blobs(np.zeros((0, 2, 2))), _blobs([((0, 0), (10, 10))]), rig["cam_l"],
                     rig["o_l"], rig["cam_r"], rig["o_r"])
    assert len(res.i) == 0 and len(res.detections) == 0


def test_sigma_is_honest_under_pixel_noise(paper_stereo_rig):
    """|error| <= 2 sigma for >= 90 % of noisy matches when the noise is what sigma assumes."""
    rig = paper_stereo_rig
    rng = np.random.default_rng(3)
    X0 = rig["target"]
    p = TriangulateConfig(sigma_axis_px=0.15, sigma_centroid_px=1.0)  # the noise below
    z = []
    for _ in range(200):
        X = X0 + rng.normal(0, 30.0, 3)
        (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, rng.uniform(0, 180)))
        segs = []
        for a, b in ((l0, l1), (r0, r1)):
            a, b = np.asarray(a), np.asarray(b)
            u = (b - a) / np.linalg.norm(b - a)
            nrm = np.array([-u[1], u[0]])
            shift = rng.normal(0, 0.15) * nrm
            segs.append((a + shift + rng.normal(0, 0.5) * u, b + shift + rng.normal(0, 0.5) * u))
        res = match_pair(_blobs([segs[0]]), _blobs([segs[1]]), rig["cam_l"], rig["o_l"],
                         rig["cam_r"], rig["o_r"], p)
        if len(res.detections):
            k = res.detections[0]
            z.append((res.range_left_km[k] - np.linalg.norm(X - rig["o_l"]))
                     / res.sigma_range_km[k])
    z = np.abs(np.array(z))
    assert len(z) >= 190
    assert np.mean(z <= 2) >= 0.9
    assert np.mean(z <= 1) <= 0.99  # and not grossly inflated


def test_identify_by_direction_with_a_loose_range_gate():
    import pandas as pd

    pred = pd.DataFrame({"object_id": ["a", "b"], "x_left_px": [100.0, 130.0],
                         "y_left_px": [100.0, 100.0], "x_right_px": [300.0, 330.0],
                         "y_right_px": [50.0, 50.0], "range_left_lt_km": [20000.0, 20000.0]})
    ids, dl, dr, de = identify(np.array([128.0, 101.0, 500.0]), np.array([101.0, 99.0, 500.0]),
                               np.array([331.0, 299.0, 700.0]), np.array([50.0, 51.0, 700.0]),
                               np.array([20100.0, 19800.0, 20000.0]),
                               np.array([50.0, 50.0, 50.0]), pred, 79800.0, 79800.0)
    assert list(ids) == ["b", "a", None]
    assert dl[0] < 10 and np.isnan(dl[2])
    far = identify(np.array([100.0]), np.array([100.0]), np.array([300.0]), np.array([50.0]),
                   np.array([40000.0]), np.array([50.0]), pred, 79800.0, 79800.0)[0]
    assert list(far) == [None]  # right direction, impossible range


@pytest.mark.bench
def test_bench_correspondence_and_triangulation_per_pair(paper_stereo_rig):
    """correspondence + triangulation <= 5 ms per pair (2 streaks + 8 false blobs a side)."""
    rig = paper_stereo_rig
    rng = np.random.default_rng(0)
    pairs = []
    for _ in range(50):
        segs = [_streak(rig, rig["target"] + rng.normal(0, 50, 3), _rig_velocity(
            rig, rng.uniform(0, 180))) for _ in range(2)]
        left = [s[0] for s in segs]
        right = [s[1] for s in segs]
        for side in (left, right):
            for _ in range(8):
                c = rng.uniform([0, 0], [2352, 1568])
                d = rng.uniform(1, 15) * np.array([1.0, rng.uniform(-1, 1)])
                side.append((tuple(c - d), tuple(c + d)))
        pairs.append((_blobs(left), _blobs(right)))
    match_pair(*pairs[0], rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    runs = []
    for _ in range(5):  # best of 5: other processes share the two cores
        t0 = time.perf_counter()
        for left, right in pairs:
            match_pair(left, right, rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
        runs.append((time.perf_counter() - t0) / len(pairs) * 1e3)
    ms = min(runs)
    print(f"\ncorrespondence + triangulation: {ms:.2f} ms per pair "
          f"(10 candidates a side; acceptance <= 5 ms)")
    assert ms <= 5.0


def _part(a, b, t0, t1):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + t0 * (b - a), a + t1 * (b - a)


def test_a_fragment_of_the_right_streak_is_matched_from_its_own_centroid(paper_stereo_rig):
    """Only 30 % of the right streak was detected, away from the middle: the left centroid's
    epipolar line misses it, the fragment's own epipolar line crosses the left streak."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    res = match_pair(_blobs([(l0, l1)]), _blobs([_part(r0, r1, 0.6, 0.9)]), rig["cam_l"],
                     rig["o_l"], rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert res.method[0] == "axis right-to-left"
    # the matched instant is the fragment's middle (75 % of the exposure), not mid-exposure;
    # the object moves ~1 km along the track, hardly at all in range
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 2.0
    assert 0 < res.sigma_range_km[0] < 100


def test_a_streak_split_in_two_on_one_side_is_ranged(paper_stereo_rig):
    """A star's mask cut the right streak around its middle, where the left centroid's
    epipolar line falls: each right piece is matched from its own centroid."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    res = match_pair(_blobs([(l0, l1)]), _blobs([_part(r0, r1, 0.0, 0.43),
                                                 _part(r0, r1, 0.58, 1.0)]),
                     rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    det = res.detections
    assert len(det) == 1  # one left blob, assigned one to one
    assert abs(res.range_left_km[det[0]] - np.linalg.norm(X - rig["o_l"])) < 2.0


def test_a_streak_cut_by_the_right_image_edge_is_ranged(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    res = match_pair(_blobs([(l0, l1)]), _blobs([_part(r0, r1, 0.0, 0.25)], edge=[True]),
                     rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 2.0


def test_a_fragment_turned_away_from_the_streak_is_not_matched(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    a, b = _part(r0, r1, 0.6, 0.9)
    c, h = 0.5 * (a + b), 0.5 * (b - a)
    rot = np.radians(45.0)
    h = np.array([np.cos(rot) * h[0] - np.sin(rot) * h[1], np.sin(rot) * h[0] + np.cos(rot) * h[1]])
    res = match_pair(_blobs([(l0, l1)]), _blobs([(c - h, c + h)]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert len(res.detections) == 0


def test_a_point_like_blob_beside_a_streak_is_not_taken_for_a_part_of_it(paper_stereo_rig):
    """A compact blob (hot pixel, cosmic ray) on the other side's streak band has no axis to
    show it belongs to the streak: it is not matched as a fragment."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    a, b = _part(r0, r1, 0.7, 0.74)
    res = match_pair(_blobs([(l0, l1)]), _blobs([(a, b)]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert len(res.detections) == 0


def test_sigma_is_honest_for_fragments_under_pixel_noise(paper_stereo_rig):
    """|error| <= 2 sigma for >= 90 % of fragment matches, with the blobs' own uncertainty
    (axis position and direction) set to the noise actually added."""
    rig = paper_stereo_rig
    rng = np.random.default_rng(5)
    X0 = rig["target"]
    z = []
    sig_perp = 0.08
    for _ in range(200):
        X = X0 + rng.normal(0, 30.0, 3)
        (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, rng.uniform(0, 180)))
        t0 = rng.uniform(0.0, 0.5)
        sides = []
        for a, b in ((l0, l1), _part(r0, r1, t0, t0 + rng.uniform(0.15, 0.4))):
            a, b = np.asarray(a), np.asarray(b)
            length = np.linalg.norm(b - a)
            u = (b - a) / length
            nrm = np.array([-u[1], u[0]])
            # centroid across the axis and axis direction, errors as the blob model says
            ang = sig_perp * np.sqrt(12) / length
            da = rng.normal(0, ang)
            c = 0.5 * (a + b) + rng.normal(0, sig_perp) * nrm
            ur = np.cos(da) * u + np.sin(da) * nrm
            a2, b2 = c - 0.5 * length * ur, c + 0.5 * length * ur
            blob = _blobs([(a2, b2)])
            sides.append(dataclasses.replace(blob, sig_perp=np.array([sig_perp]),
                                             sig_angle=np.array([ang])))
        res = match_pair(sides[0], sides[1], rig["cam_l"], rig["o_l"], rig["cam_r"],
                         rig["o_r"], TriangulateConfig(sigma_centroid_px=0.3))
        if len(res.detections):
            k = res.detections[0]
            z.append((res.range_left_km[k] - np.linalg.norm(X - rig["o_l"]))
                     / res.sigma_range_km[k])
    z = np.abs(np.array(z))
    assert len(z) >= 180
    assert np.mean(z <= 2) >= 0.9
    assert np.mean(z <= 1) <= 0.9  # and not inflated


def test_blob_uncertainty_matches_thresholded_noisy_streaks():
    """The model against an independent computation: Gaussian streaks (FWHM 3.4 px, 30 DNU
    over a noise of 2.5 DNU) thresholded at 10 DNU, their pixel sets' perpendicular mean and
    principal axis (numpy covariance) scattered over 300 noise draws."""
    from algorithms.stereo import blob_uncertainty

    rng = np.random.default_rng(11)
    s = 3.4 / 2.355
    for length, amp in ((60.0, 30.0), (20.0, 40.0)):
        yy, xx = np.mgrid[0:40, 0:length + 30]
        x0 = 15.0
        perp, angs, model = [], [], []
        for _ in range(300):
            yc = 20.0 + rng.uniform(-0.5, 0.5)
            # a segment of length L along x convolved with the PSF
            from scipy.special import erf
            prof = np.exp(-0.5 * ((yy - yc) / s) ** 2)
            along = 0.5 * (erf((xx - x0) / (np.sqrt(2) * s))
                           - erf((xx - x0 - length) / (np.sqrt(2) * s)))
            img = amp * prof * along + rng.normal(0, 2.5, xx.shape)
            ys, xs = np.nonzero(img > 10.0)
            cov = np.cov(np.stack([xs, ys]).astype(float))
            w_, v_ = np.linalg.eigh(cov)
            angs.append(np.arctan2(v_[1, 1], v_[0, 1]))
            perp.append(ys.mean() - yc)
            pmin = np.sqrt(12 * w_[0])
            tproj = xs
            model.append(blob_uncertainty(len(xs), pmin, tproj.max() - tproj.min()))
        angs = np.array(angs)
        angs = (angs + np.pi / 2) % np.pi - np.pi / 2
        m_perp = np.median([m[0] for m in model])
        m_ang = np.median([m[1] for m in model])
        assert 0.6 <= np.std(perp) / m_perp <= 1.4
        assert 0.6 <= np.std(angs) / m_ang <= 1.4


def test_sigma_is_honest_under_calibration_error(paper_stereo_rig):
    """Each image shifted as a whole by a pointing error of 0.2 px (1-sigma per axis, what
    ``sigma_cal_*_px`` says): the range errors follow sigma (rms of error / sigma near 1)."""
    rig = paper_stereo_rig
    rng = np.random.default_rng(8)
    X0 = rig["target"]
    z = []
    for _ in range(300):
        X = X0 + rng.normal(0, 30.0, 3)
        segs = _streak(rig, X, _rig_velocity(rig, rng.uniform(0, 180)))
        blobs = []
        for a, b in segs:
            shift = rng.normal(0, 0.2, 2)
            blob = _blobs([(np.asarray(a) + shift, np.asarray(b) + shift)])
            blobs.append(dataclasses.replace(blob, sig_perp=np.array([0.02]),
                                             sig_angle=np.array([1e-4])))
        res = match_pair(blobs[0], blobs[1], rig["cam_l"], rig["o_l"], rig["cam_r"],
                         rig["o_r"], sigma_cal_left_px=0.2, sigma_cal_right_px=0.2)
        if len(res.detections):
            k = res.detections[0]
            z.append((res.range_left_km[k] - np.linalg.norm(X - rig["o_l"]))
                     / res.sigma_range_km[k])
    z = np.array(z)
    assert len(z) >= 280
    assert 0.85 <= np.sqrt(np.mean(z**2)) <= 1.15
    assert np.mean(np.abs(z) <= 2) >= 0.92


def test_a_blob_wider_than_its_counterpart_is_given_a_wider_sigma(paper_stereo_rig):
    """A right blob that took in a neighbour's pixels (twice the left one's width) and was
    pulled 0.4 px across its axis: the range moves, and sigma says it may."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    r0, r1 = np.asarray(r0), np.asarray(r1)
    u = (r1 - r0) / np.linalg.norm(r1 - r0)
    pull = 0.4 * np.array([-u[1], u[0]])
    sharp = {"sig_perp": np.array([0.03]), "sig_angle": np.array([1e-4])}  # a long streak
    left = dataclasses.replace(_blobs([(l0, l1)]), **sharp)
    clean = dataclasses.replace(_blobs([(r0, r1)]), **sharp)
    wide = dataclasses.replace(_blobs([(r0 + pull, r1 + pull)]), width=np.array([5.0]),
                               **sharp)
    res_clean = match_pair(left, clean, rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    res_wide = match_pair(left, wide, rig["cam_l"], rig["o_l"], rig["cam_r"], rig["o_r"])
    err = abs(res_wide.range_left_km[0] - np.linalg.norm(X - rig["o_l"]))
    assert err > 2 * res_clean.sigma_range_km[0]  # the pull matters at the clean sigma
    assert err <= 2 * res_wide.sigma_range_km[0]


# -- tentative blobs (differencing's streak parts that point at a saturated star) ------------


def _tentative(blobs, flags):
    return dataclasses.replace(blobs, tentative=np.asarray(flags, bool))


def test_a_tentative_blob_is_ranged_beside_a_confirmed_one(paper_stereo_rig):
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    res = match_pair(_blobs([(l0, l1)]), _tentative(_blobs([(r0, r1)]), [True]), rig["cam_l"],
                     rig["o_l"], rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["detection"]
    assert abs(res.range_left_km[0] - np.linalg.norm(X - rig["o_l"])) < 0.5


def test_two_tentative_blobs_are_never_a_couple(paper_stereo_rig):
    rig = paper_stereo_rig
    (l0, l1), (r0, r1) = _streak(rig, rig["target"], _rig_velocity(rig, 30.0))
    res = match_pair(_tentative(_blobs([(l0, l1)]), [True]),
                     _tentative(_blobs([(r0, r1)]), [True]), rig["cam_l"], rig["o_l"],
                     rig["cam_r"], rig["o_r"])
    assert list(res.outcome) == ["both tentative"]


def test_a_star_artifact_is_not_matched_to_a_blob_at_the_same_star(paper_stereo_rig):
    """A star is at infinite range: the range gate starts the epipolar segment of its place in
    one image some 57 px (this rig) from its place in the other, so a blob there triangulates
    beyond the gate."""
    from geometry import epipolar_segment

    rig = paper_stereo_rig
    o_l = rig["o_l"]
    u = (rig["target"] - o_l) / np.linalg.norm(rig["target"] - o_l)
    star = o_l + 1e12 * u
    xl, yl, _ = rig["cam_l"].project_points(star, o_l)
    xr, yr, _ = rig["cam_r"].project_points(star, rig["o_r"])
    seg = epipolar_segment(rig["cam_l"], o_l, np.atleast_1d(xl), np.atleast_1d(yl),
                           rig["cam_r"], rig["o_r"], 15000.0, 50000.0)
    gap = np.hypot(*(np.vstack([seg.start, seg.end]) - [float(xr), float(yr)]).T)
    assert gap.min() > 40.0
    # a spike from the star in the left image, a short blob on the star in the right one
    spike = _tentative(_blobs([((xl + 6, yl + 2), (xl + 26, yl + 8))]), [True])
    blob = _blobs([((xr - 4, yr - 1), (xr + 4, yr + 1))])
    res = match_pair(spike, blob, rig["cam_l"], o_l, rig["cam_r"], rig["o_r"])
    assert len(res.detections) == 0


def test_a_confirmed_blob_is_assigned_before_a_tentative_one(paper_stereo_rig):
    """Two right blobs compete for one left streak: the tentative one lies exactly on the
    left streak's epipolar line, the confirmed one 0.5 px beside it; the confirmed one wins."""
    rig = paper_stereo_rig
    X = rig["target"]
    (l0, l1), (r0, r1) = _streak(rig, X, _rig_velocity(rig, 30.0))
    shift = np.array([0.3, 0.4])
    right = _blobs([(r0, r1), (tuple(np.add(r0, shift)), tuple(np.add(r1, shift)))])
    res = match_pair(_blobs([(l0, l1)]), _tentative(right, [True, False]), rig["cam_l"],
                     rig["o_l"], rig["cam_r"], rig["o_r"])
    det = res.detections
    assert len(det) == 1 and res.j[det[0]] == 1
    assert set(res.outcome) == {"detection", "outcompeted"}
