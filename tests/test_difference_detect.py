"""Differencing (Sec. 5, eq. 15-21): the pure functions, on synthetic frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.diffim import (
    DifferenceConfig,
    candidate_pixels,
    detect_side,
    difference_rule,
    fit_registration,
    group_fragments,
    label_pixels,
    measure_objects,
    stereo_background,
)
from algorithms.diffim.detect import AffineRegion, levels_for, sky_and_noise
from geometry import RigidTransform, SimilarityTransform
from pipelines.simulate.render import FrameScene, render_frame

W, H = 640, 480


def _streak(x0, y0, x1, y1, n=80):
    t = (np.arange(n) + 0.5) / n
    return np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])


def _frame(rng, stars_xy, flux, streaks=(), brightness=35.0, spike=0.3, seed=0, sky=None,
           **kw):
    """An 8-bit frame; ``sky`` (e.g. ``{"background_dnu": 16.0}``) changes the paper's sky."""
    sigma = 1.3
    sat_xy, sat_flux = [], []
    for s in streaks:
        length = float(np.hypot(*(s[-1] - s[0])))
        sat_xy.append(s)
        sat_flux.append(brightness * np.sqrt(2 * np.pi) * sigma * (length + 2.5 * sigma))
    scene = FrameScene(width=kw.get("width", W), height=kw.get("height", H), psf_sigma_px=sigma,
                       star_xy=stars_xy, star_flux=flux, sat_xy=sat_xy, sat_flux=sat_flux,
                       spike_angle_rad=spike, elongation_angle_rad=spike, cosmic_rays=0.0,
                       **(sky or {}))
    return render_frame(scene, np.random.default_rng(seed))


@pytest.fixture
def field():
    """Star positions (left frame) over a margin, fluxes mag 11.5-14.5 (DNU): none saturated
    (a streak through a saturated core is lost, see algorithms.diffim.saturation)."""
    rng = np.random.default_rng(3)
    n = 220
    xy = np.column_stack([rng.uniform(-150, W + 150, n), rng.uniform(-150, H + 150, n)])
    flux = 1500.0 * 10 ** (-0.4 * (rng.uniform(11.5, 14.5, n) - 12.0))
    clear = np.ones(n, bool)  # no star on the test streaks: their whole length is detectable
    for seg in CLEAR:
        d = np.min(np.hypot(*(xy[:, None, :] - _streak(*seg)[None]).transpose(2, 0, 1)), axis=1)
        clear &= d > 15
    return xy[clear], flux[clear]


def _on_segment(x, y, seg):
    p = _streak(*seg, n=400)
    return float(np.min(np.hypot(p[:, 0] - x, p[:, 1] - y)))


T_LR = SimilarityTransform(1.0008, np.radians(25.0), 60.0, -35.0)  # left px -> right px
CLEAR = [(200, 300, 240, 270), (290, -25, 320, 20), (100, 100, 140, 130), (450, 300, 490, 330),
         (200, 380, 280, 400), (390, 150, 430, 180)]


def _pair(field, left_streaks=(), right_streaks=(), transform=T_LR, sky=None, **kw):
    xy, flux = field
    left = _frame(None, xy, flux, left_streaks, seed=1, spike=0.3, sky=sky, **kw)
    right = _frame(None, transform.apply(xy), flux, right_streaks, seed=2, spike=1.1, sky=sky,
                   **kw)
    return left, right, xy


def _detect(fg, other, matrix, params=None, **kw):
    params = params or DifferenceConfig()
    bg, region = stereo_background(other, matrix, fg.shape, params)
    return detect_side(fg, bg, region, params, **kw)


# -- eq. 16-21: the fast evaluation is the literal rule -------------------------------------


def _random_scene(seed, dtype=np.uint8, bg_sky=5.0):
    rng = np.random.default_rng(seed)
    fg = rng.poisson(5.0, (120, 160)).astype(np.float64)
    bg = cv2.GaussianBlur(rng.poisson(bg_sky, (120, 160)).astype(np.float64), (0, 0), 1.0)
    for img in (fg, bg):
        for _ in range(25):
            x, y = rng.integers(0, 160), rng.integers(0, 120)
            cv2.circle(img, (int(x), int(y)), int(rng.integers(1, 5)), float(rng.uniform(8, 200)),
                       -1)
    cv2.line(fg, (20, 20), (90, 60), 40.0, 2)
    if dtype == np.uint8:
        return np.clip(fg, 0, 255).astype(np.uint8), np.clip(bg, 0, 255).astype(np.uint8)
    return (fg * 37 + 900).astype(dtype), (bg * 37 + 880).astype(dtype)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dtype,mode,bg_sky", [
    (np.uint8, "paper", 5.0), (np.uint8, "noise", 5.0), (np.uint16, "noise", 5.0),
    (np.float32, "noise", 5.0),
    (np.uint8, "noise", 1.0),  # 8-bit, the background's sky darker than the foreground's
    (np.uint8, "noise", 30.0)])  # ... and much brighter (a cloud or the moon at one station)
def test_candidate_pixels_equal_the_literal_rule(seed, dtype, mode, bg_sky):
    fg, bg = _random_scene(seed, dtype, bg_sky)
    params = DifferenceConfig(threshold_mode=mode)
    levels = levels_for(fg, bg, params)
    ref = difference_rule(fg, bg, levels, params)
    xs, ys, d = candidate_pixels(fg, bg, levels, params)
    got = np.zeros_like(ref)
    got[ys, xs] = True
    assert ref.sum() > 20
    assert np.array_equal(got, ref)
    f = fg[ys, xs].astype(float) - levels.fg_offset
    b = bg[ys, xs].astype(float) - levels.bg_offset
    assert np.allclose(d, f - b, atol=1e-3)


def test_eta_rule_exact_on_every_8bit_value():
    f, b = np.meshgrid(np.arange(256), np.arange(256), indexing="ij")
    fg, bg = f.astype(np.uint8), b.astype(np.uint8)
    params = DifferenceConfig(dilate_radius_px=0, static_threshold_dnu=300)  # no star mask
    levels = levels_for(fg, bg, params)
    levels = type(levels)(0.0, 0.0, 300.0, 10.0, "paper")
    ref = difference_rule(fg, bg, levels, params)
    xs, ys, _ = candidate_pixels(fg, bg, levels, params)
    got = np.zeros_like(ref)
    got[ys, xs] = True
    assert np.array_equal(got, ref)
    # and the rule is eq. 16/21: F - B > 0.4 F and > T
    assert np.array_equal(ref, ((f - b) > 0.4 * f + 1e-9) & ((f - b) > 10))


# -- thresholds relative to the sky ---------------------------------------------------------


def test_default_thresholds_on_the_papers_sky_are_near_the_papers_T():
    # the paper's frames: 8-bit, a 5 DNU sky (Poisson) and ~1 DNU read noise; T = 10 DNU
    fg = _frame(None, np.zeros((0, 2)), np.zeros(0), seed=1)
    bg = _frame(None, np.zeros((0, 2)), np.zeros(0), seed=2)
    lv = levels_for(fg, bg, DifferenceConfig())
    assert lv.mode == "noise"
    assert lv.fg_offset == pytest.approx(5.0, abs=0.5)
    assert lv.fg_offset + lv.mask_threshold == pytest.approx(10.0, abs=0.5)  # M_F: I_F > T
    assert lv.diff_threshold == pytest.approx(4.8 * 2.45, abs=0.5)  # I_Delta > 11.8 DNU


def test_the_sky_noise_of_an_8bit_frame_is_not_quantised():
    # the MAD of integer pixels is an integer or a half (2 here: 3.0 DNU); the noise is 2.45
    fg = _frame(None, np.zeros((0, 2)), np.zeros(0), seed=1)
    assert sky_and_noise(fg)[1] == pytest.approx(np.sqrt(5.0 + 1.0), rel=0.05)


def test_a_brighter_sky_gives_the_same_candidates(field):
    # the sky 6 DNU brighter over the whole pair (moonlight), its noise unchanged: the star
    # masks and the difference thresholds move with it
    segs = [CLEAR[0], CLEAR[2], CLEAR[3]]
    left, right, _ = _pair(field, [_streak(*s) for s in segs])
    base = _detect(left, right, T_LR.matrix).objects.sort_values("x_px")
    lit = [cv2.add(img, 6) for img in (left, right)]
    moon = _detect(lit[0], lit[1], T_LR.matrix).objects.sort_values("x_px")
    assert len(base) == len(moon) == 3
    assert np.allclose(moon[["x_px", "y_px"]], base[["x_px", "y_px"]], atol=0.05)
    assert np.allclose(moon.n_px, base.n_px, atol=2)
    # the paper's fixed T = 10 DNU: now 1 DNU over the sky, the smoothed background reaches
    # it wherever noise or a faint star lifts it, and the dilated star masks eat the streaks
    fixed = DifferenceConfig(threshold_mode="paper")
    cut = _detect(lit[0], lit[1], T_LR.matrix, fixed).objects
    assert cut.n_px.sum() < 0.8 * base.n_px.sum()


def test_a_streak_on_a_sky_brighter_than_the_papers_T_is_detected(field):
    sl = _streak(*CLEAR[0])
    left, right, _ = _pair(field, [sl], brightness=30.0,
                           sky={"background_dnu": 16.0, "read_noise_dnu": 2.0})
    t = _detect(left, right, T_LR.matrix).objects
    assert len(t) == 1
    assert np.hypot(t.iloc[0].x_px - 220, t.iloc[0].y_px - 285) < 1.0
    # the fixed T = 10 DNU lies below this sky: the star masks cover the whole frame
    assert _detect(left, right, T_LR.matrix, DifferenceConfig(threshold_mode="paper")).objects.empty


# -- components, merging, shape ----------------------------------------------------------------


@pytest.mark.parametrize("connectivity", [4, 8])
def test_sparse_labelling_matches_opencv(connectivity):
    rng = np.random.default_rng(5)
    img = (rng.random((90, 130)) < 0.25).astype(np.uint8)
    ys, xs = np.nonzero(img)
    ours = label_pixels(xs, ys, connectivity)
    n, cv = cv2.connectedComponents(img, connectivity=connectivity)
    theirs = cv[ys, xs]
    assert len(np.unique(ours)) == n - 1
    # same partition: a bijection between labels
    pairs = set(zip(ours.tolist(), theirs.tolist(), strict=True))
    assert len(pairs) == n - 1


@pytest.mark.parametrize("seed", range(6))
def test_sparse_labels_are_numbered_in_order_of_each_components_first_pixel(seed):
    """OpenCV numbers components in raster order of their first pixel: so must the sparse
    labelling, given its pixels in any order (the labels order the later steps' loops)."""
    rng = np.random.default_rng(seed)
    img = (rng.random((70, 90)) < 0.3).astype(np.uint8)
    ys, xs = np.nonzero(img)
    order = rng.permutation(len(xs))
    ours = label_pixels(xs[order], ys[order])
    _, cv = cv2.connectedComponents(img, connectivity=8)
    first = {}  # label -> its lowest pixel index in the given order
    for k, lab in enumerate(ours.tolist()):
        first.setdefault(lab, k)
    assert sorted(first, key=first.get) == list(range(len(first)))
    pairs = set(zip(ours.tolist(), cv[ys[order], xs[order]].tolist(), strict=True))
    assert len(pairs) == len(first)


def test_fragments_closer_than_the_merge_distance_are_one_object():
    a = np.array([[x, 10] for x in range(0, 20)])
    b = np.array([[x, 10] for x in range(28, 50)])  # gap of 8 px
    xy = np.vstack([a, b])
    lab = label_pixels(xy[:, 0], xy[:, 1])
    assert len(np.unique(lab)) == 2
    assert len(np.unique(group_fragments(xy[:, 0], xy[:, 1], lab, 12.0))) == 1
    assert len(np.unique(group_fragments(xy[:, 0], xy[:, 1], lab, 5.0))) == 2


def test_principal_axis_endpoints_and_centre_of_a_drawn_streak():
    img = np.zeros((200, 200), np.uint8)
    p0, p1 = np.array([40.0, 150.0]), np.array([160.0, 90.0])
    cv2.line(img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), 1, 3)
    ys, xs = np.nonzero(img)
    lab = label_pixels(xs, ys)
    t = measure_objects(xs, ys, np.full(len(xs), 20.0), lab, lab, np.zeros(len(xs), bool))
    assert len(t) == 1
    c = t.iloc[0]
    true = np.degrees(np.arctan2(p1[1] - p0[1], p1[0] - p0[0]))
    assert abs(c.angle_deg - true) < 0.5
    assert np.hypot(c.x_px - 100, c.y_px - 120) < 0.5
    assert abs(c.length_px - np.hypot(*(p1 - p0))) < 4.0  # + the line's round caps
    assert 2.0 < c.width_px < 5.5
    ends = sorted([(c.x0_px, c.y0_px), (c.x1_px, c.y1_px)])
    assert np.hypot(*(np.array(ends[0]) - p0)) < 2.5 and np.hypot(*(np.array(ends[1]) - p1)) < 2.5
    # a hole cut into one half does not pull the centre along the streak
    hole = (xs > 60) & (xs < 75)
    t2 = measure_objects(xs[~hole], ys[~hole], np.full((~hole).sum(), 20.0), lab[~hole],
                         lab[~hole], np.zeros((~hole).sum(), bool))
    assert np.hypot(t2.iloc[0].x_px - 100, t2.iloc[0].y_px - 120) < 0.5


# -- registration -----------------------------------------------------------------------------


def test_similarity_is_the_default_and_outliers_are_rejected(field):
    xy = field[0][:60]
    rng = np.random.default_rng(0)
    dst = T_LR.apply(xy) + rng.normal(0, 0.1, xy.shape)
    dst[:3] += [[30, 0], [0, -12], [5, 5]]  # mismatched stars
    sim = fit_registration(xy, dst, "similarity")
    rig = fit_registration(xy, dst, "rigid")
    assert sim.n_used == 57 and not sim.inliers[:3].any()
    assert sim.rms_px < 0.2 < rig.rms_px  # 0.08 % scale over 900 px: rigid cannot follow
    assert isinstance(rig.transform, RigidTransform)
    assert sim.transform.scale == pytest.approx(1.0008, abs=6e-5)


def test_a_mirror_reversed_star_field_registers_with_a_mirrored_transform(field):
    xy = field[0][:60]
    rng = np.random.default_rng(1)
    mirrored = SimilarityTransform(1.0003, 0.02, 40.0, 1600.0, mirror=True)
    dst = mirrored.apply(xy) + rng.normal(0, 0.1, xy.shape)
    reg = fit_registration(xy, dst, "similarity")
    assert reg.transform.mirror and reg.rms_px < 0.2 and reg.n_used >= 57
    plain = fit_registration(xy, T_LR.apply(xy) + rng.normal(0, 0.1, xy.shape))
    assert not plain.transform.mirror  # a proper field stays proper


def test_overlap_region_matches_a_brute_force_test():
    m = SimilarityTransform(1.0, np.radians(30), 200, -50).matrix
    reg = AffineRegion(m, (300, 400), (300, 400), 4.0)
    yy, xx = np.mgrid[0:300, 0:400]
    q = np.column_stack([xx.ravel(), yy.ravel()]) @ m[:, :2].T + m[:, 2]
    brute = (q[:, 0] >= 4) & (q[:, 0] <= 395) & (q[:, 1] >= 4) & (q[:, 1] <= 295)
    assert np.array_equal(reg.contains(xx.ravel(), yy.ravel()), brute)
    assert reg.fraction() == pytest.approx(brute.mean(), abs=0.01)


@pytest.mark.parametrize("angle_deg, tx, ty", [(30, 200, -50), (-93, 380, 410), (0, 0, 0),
                                               (179, 900, 0)])
def test_the_overlap_regions_window_holds_every_pixel_it_contains(angle_deg, tx, ty):
    m = SimilarityTransform(1.0008, np.radians(angle_deg), tx, ty).matrix
    reg = AffineRegion(m, (300, 400), (300, 400), 4.0)
    yy, xx = np.mgrid[0:300, 0:400]
    inside = reg.contains(xx.ravel(), yy.ravel()).reshape(300, 400)
    y0, y1, x0, x1 = reg.window()
    assert inside[y0:y1, x0:x1].sum() == inside.sum()


# -- one pair, both sides ---------------------------------------------------------------------


def test_streaks_found_on_both_sides_with_their_geometry(field):
    sl = _streak(200, 300, 240, 270)
    sr = T_LR.apply(_streak(320, 200, 360, 170))  # parallax: elsewhere among the stars
    left, right, _ = _pair(field, [sl], [sr])
    res_l = _detect(left, right, T_LR.matrix)
    res_r = _detect(right, left, T_LR.inverse().matrix)
    for res, s in ((res_l, sl), (res_r, sr)):
        assert len(res.objects) == 1, res.objects
        c = res.objects.iloc[0]
        centre = 0.5 * (s[0] + s[-1])
        true = np.degrees(np.arctan2(*(s[-1] - s[0])[::-1]))
        assert np.hypot(c.x_px - centre[0], c.y_px - centre[1]) < 1.0
        assert abs((c.angle_deg - true + 90) % 180 - 90) < 1.5
        assert 15 < c.mean_dnu < 40 < c.peak_dnu and not c.touches_edge


def test_a_streak_cut_by_the_image_edge_is_detected(field):
    sl = _streak(*CLEAR[1])  # leaves the frame at the top
    left, right, _ = _pair(field, [sl])
    t = _detect(left, right, T_LR.matrix).objects
    assert len(t) == 1 and bool(t.iloc[0].touches_edge)
    c = t.iloc[0]
    assert c.bbox_y0 == 0 and c.length_px > 15
    # the centre of the part in the frame: from the edge to the streak's end
    t_edge = 25 / 45
    part = 0.5 * (np.array([290 + 30 * t_edge, 0.0]) + np.array([320.0, 20.0]))
    assert np.hypot(c.x_px - part[0], c.y_px - part[1]) < 1.0


def test_pixels_without_a_warped_counterpart_are_never_candidates(field):
    shift = SimilarityTransform(1.0, 0.0, 400.0, 0.0)  # the right frame sees left x < 240 only
    inside, outside = _streak(100, 100, 140, 130), _streak(450, 300, 490, 330)
    across = _streak(200, 380, 280, 400)  # crosses the edge of the common field
    left, right, _ = _pair(field, [inside, outside, across], transform=shift)
    res = _detect(left, right, shift.matrix)
    assert res.valid_fraction == pytest.approx((240 - 4 - 0.5) / W, abs=0.01)
    t = res.objects.sort_values("x_px")
    assert len(t) == 2, t  # nothing where the right frame has no data, nor along its border
    assert np.hypot(t.iloc[0].x_px - 120, t.iloc[0].y_px - 115) < 1.0
    assert not t.iloc[0].touches_edge
    assert t.iloc[1].bbox_x1 < 240 and t.iloc[1].touches_edge


def test_saturated_star_spikes_and_bleed_trails_are_not_streaks(field):
    xy, flux = field
    bright = np.array([[320.0, 240.0], [150.0, 120.0]])
    xy2 = np.vstack([xy, bright])
    flux2 = np.concatenate([flux, [1500.0 * 10 ** (-0.4 * (6.0 - 12.0)),
                                   1500.0 * 10 ** (-0.4 * (8.5 - 12.0))]])
    beside = _streak(390, 150, 430, 180)  # passes ~90 px from the brightest star
    left = _frame(None, xy2, flux2, [beside], seed=1, spike=0.3)
    right = _frame(None, T_LR.apply(xy2), flux2, seed=2, spike=1.1)
    assert (left == 255).sum() > 100  # saturated, with spikes and a bleed trail
    res = _detect(left, right, T_LR.matrix)
    t = res.objects
    assert len(t) == 1, t
    assert _on_segment(t.iloc[0].x_px, t.iloc[0].y_px, CLEAR[5]) < 1.0
    assert t.iloc[0].length_px > 30 and not t.iloc[0].tentative
    without = _detect(left, right, T_LR.matrix, DifferenceConfig(saturation_dnu=1e9)).objects
    assert len(without) >= 3  # what the saturated-star handling removes


def test_a_streak_that_crosses_a_saturated_star_is_kept(field):
    """Its halves point at the core like a spike, but they do not fade away from it. (The
    blooming about the core is still cut out of it: two halves when the star is large.)"""
    xy, flux = field
    bright = np.array([[320.0, 240.0]])
    xy2 = np.vstack([xy, bright])
    flux2 = np.concatenate([flux, [1500.0 * 10 ** (-0.4 * (8.0 - 12.0))]])
    across = _streak(270, 240, 370, 240)  # through the star's core
    left = _frame(None, xy2, flux2, [across], brightness=60.0, seed=1, spike=0.3)
    right = _frame(None, T_LR.apply(xy2), flux2, seed=2, spike=1.1)
    assert (left == 255).sum() > 10
    t = _detect(left, right, T_LR.matrix).objects
    assert 1 <= len(t) <= 2, t
    assert (abs(t.y_px - 240) < 1.0).all() and t.length_px.sum() > 70
    assert t.bbox_x0.min() <= 272 and t.bbox_x1.max() >= 368  # both ends
    # every radial component taken for an artifact: all but a stub of the streak is lost
    old = _detect(left, right, T_LR.matrix, DifferenceConfig(saturation_flat_frac=0.0)).objects
    assert old.n_px.sum() < 0.2 * t.n_px.sum()


def test_a_streak_passing_beside_a_saturated_star_is_kept_tentatively(field):
    """The star's mask cuts a short streak that passes 6 px from the core into a piece that
    points at the core (as a spike does) and a remnant under the size filter; together they
    miss the core: the streak is kept, whole, and flagged tentative for the stereo match."""
    xy, flux = field
    star = np.array([220.0, 285.0])
    u, across = np.array([0.6, 0.8]), np.array([0.8, -0.6])
    p0 = star - 6.0 * across - 12.0 * u
    seg = _streak(*p0, *(p0 + 20.0 * u))
    xy2 = np.vstack([xy, star])
    flux2 = np.concatenate([flux, [1500.0 * 10 ** (-0.4 * (10.5 - 12.0))]])
    left = _frame(None, xy2, flux2, [seg], seed=1, spike=0.3)
    right = _frame(None, T_LR.apply(xy2), flux2, seed=2, spike=1.1)
    assert (left == 255).sum() >= 5  # the star saturates
    t = _detect(left, right, T_LR.matrix).objects
    assert len(t) == 1, t
    c = t.iloc[0]
    assert c.tentative
    assert np.hypot(c.x_px - (p0[0] + 10 * u[0]), c.y_px - (p0[1] + 10 * u[1])) < 1.5
    assert abs(((c.angle_deg - 53.13) + 90) % 180 - 90) < 10
    # without the rescue the piece is taken for the star's artifact and the streak is lost
    assert len(_detect(left, right, T_LR.matrix, DifferenceConfig(saturation_rescue=False))
               .objects) == 0


def _bar(x0, x1, y0, y1):
    yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    return xx.ravel(), yy.ravel()


def test_the_near_half_of_a_streak_across_a_saturated_star_is_joined_to_its_far_half():
    """Across the star: a radial piece (C) whose line a kept component on the far side (D)
    continues is rescued and linked to it; a spike (E) of the same star is not."""
    from algorithms.diffim.saturation import SaturatedStars

    core = np.array([[x, y] for x in range(48, 53) for y in range(48, 53)], float)
    sat = SaturatedStars(core, np.zeros(len(core), np.int64), np.array([[50.0, 50.0]]),
                         np.array([3.0]), 4.0, 2.0, 6.0, 0.3)
    parts = [_bar(36, 43, 49, 51), _bar(57, 95, 49, 51), _bar(49, 51, 64, 80)]  # C, D, E
    xs = np.concatenate([p[0] for p in parts])
    ys = np.concatenate([p[1] for p in parts])
    labels = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(parts)])
    star_of = np.array([0, -1, 0])  # C and E point at the core; D was kept
    rescued, links = sat.rescue(xs, ys, labels, np.full(len(xs), 30.0),
                                np.ones(len(xs), bool), star_of, 12.0, 4, 2.0)
    assert rescued[labels == 0].all() and not rescued[labels > 0].any()
    assert links == [(0, 1)]
    obj = group_fragments(xs, ys, labels, 12.0, links)
    assert obj[labels == 0][0] == obj[labels == 1][0] != obj[labels == 2][0]


def test_a_spike_with_a_noise_hit_beside_it_stays_an_artifact():
    """Beside the star: a spike (radial) and a remnant of a few pixels near it whose union
    still points at the core, or a remnant of 1-2 px (noise): nothing is rescued."""
    from algorithms.diffim.saturation import SaturatedStars

    core = np.array([[x, y] for x in range(48, 53) for y in range(48, 53)], float)
    sat = SaturatedStars(core, np.zeros(len(core), np.int64), np.array([[50.0, 50.0]]),
                         np.array([3.0]), 4.0, 2.0, 6.0, 0.3)
    for extra in (_bar(75, 76, 50, 51), _bar(70, 70, 58, 58)):  # on its line; a noise hit
        parts = [_bar(57, 72, 49, 51), extra]
        xs = np.concatenate([p[0] for p in parts])
        ys = np.concatenate([p[1] for p in parts])
        labels = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(parts)])
        big = labels == 0
        rescued, links = sat.rescue(xs, ys, labels, np.full(len(xs), 30.0), big,
                                    np.array([0, -1]), 12.0, 4, 2.0)
        assert not rescued.any() and links == []


def test_a_streak_that_crosses_a_saturated_stars_spike_is_detected_without_it(field):
    """A streak crossing a spike 60 px from a saturated core (a third of its length from its
    end) joins it into one component,
    which is neither radial nor a streak; the spike's pixels go and the streak is detected
    on its own line, at its own centre, not tentatively."""
    xy, flux = field
    star = np.array([320.0, 240.0])
    ray, across = np.array([np.cos(0.3), np.sin(0.3)]), np.array([-np.sin(0.3), np.cos(0.3)])
    cross = star + 60.0 * ray  # on the left frame's spike at 0.3 rad
    mid = cross - 20.0 * across  # (the right frame's spike passes 21 px from it, on the +)
    seg = _streak(*(mid - 30.0 * across), *(mid + 30.0 * across))
    away = np.min(np.hypot(*(xy[:, None, :] - seg[None]).transpose(2, 0, 1)), axis=1) > 15
    xy2 = np.vstack([xy[away], star])
    flux2 = np.concatenate([flux[away], [1500.0 * 10 ** (-0.4 * (6.0 - 12.0))]])
    left = _frame(None, xy2, flux2, [seg], seed=1, spike=0.3)
    right = _frame(None, T_LR.apply(xy2), flux2, seed=2, spike=1.1)
    assert (left == 255).sum() > 100  # saturated, with spikes
    t = _detect(left, right, T_LR.matrix).objects
    near = t[np.hypot(t.x_px - mid[0], t.y_px - mid[1]) < 40]
    assert len(near) == 1, t
    c = near.iloc[0]
    assert np.hypot(c.x_px - mid[0], c.y_px - mid[1]) < 2.0
    assert abs(((c.angle_deg - np.degrees(0.3 + np.pi / 2)) + 90) % 180 - 90) < 5
    assert 50 < c.length_px < 65 and c.width_px < 6 and not c.tentative


def _spike_and_streak(sat_values):
    """A star at (50, 50) (core radius 3), a 3 px spike from it along +x to x = 110 and a
    streak crossing the spike at x = 90: one component."""
    from algorithms.diffim.saturation import SaturatedStars

    core = np.array([[x, y] for x in range(48, 53) for y in range(48, 53)], float)
    sat = SaturatedStars(core, np.zeros(len(core), np.int64), np.array([[50.0, 50.0]]),
                         np.array([3.0]), 4.0, 2.0, 6.0, 0.3, flat_frac=0.9)
    spike, streak = _bar(54, 110, 49, 51), _bar(89, 91, 20, 80)
    pts = np.unique(np.column_stack([np.concatenate([spike[0], streak[0]]),
                                     np.concatenate([spike[1], streak[1]])]), axis=0)
    xs, ys = pts[:, 0].astype(float), pts[:, 1].astype(float)
    on_spike = (np.abs(ys - 50) <= 1) & (xs >= 54)
    values = np.where(on_spike & ((xs < 89) | (xs > 91)), sat_values(xs), 30.0)
    return sat, xs, ys, values, on_spike


def test_a_spike_joined_to_a_streak_is_cut_from_it():
    """The pixels on the spike's ray (within the radial tolerance) are the spike's; the
    streak keeps all its others."""
    sat, xs, ys, values, on_spike = _spike_and_streak(lambda x: 80.0 * np.exp(-(x - 50) / 20))
    spike = sat.spike_pixels(xs, ys, np.zeros(len(xs), np.int64), values)
    assert spike[on_spike].all()
    assert not spike[np.abs(ys - 50) > 2].any()


def test_a_ray_that_does_not_fade_is_no_spike():
    """The same shape with the ray as bright far from the star as near it (a streak through
    the core, not a spike): nothing is cut."""
    sat, xs, ys, values, _ = _spike_and_streak(lambda x: np.full(len(x), 30.0))
    assert not sat.spike_pixels(xs, ys, np.zeros(len(xs), np.int64), values).any()


def test_a_streak_passing_a_star_alone_keeps_every_pixel():
    """A streak through a star's zone, 9 px from the core, with nothing joined to it: the
    pixels nearest the star lie on a ray, but they are not a spike of their own."""
    from algorithms.diffim.saturation import SaturatedStars

    core = np.array([[x, y] for x in range(48, 53) for y in range(48, 53)], float)
    sat = SaturatedStars(core, np.zeros(len(core), np.int64), np.array([[50.0, 50.0]]),
                         np.array([3.0]), 4.0, 2.0, 6.0, 0.3, flat_frac=0.9)
    xs, ys = _bar(58, 60, 20, 80)
    labels = np.zeros(len(xs), np.int64)
    assert not sat.spike_pixels(xs, ys, labels, np.full(len(xs), 30.0)).any()


@pytest.mark.parametrize("brightness", [240.0, 600.0])
def test_a_saturated_satellite_is_no_star(field, brightness):
    """A flaring satellite saturates (paper Fig. 15) but has no counterpart in the other frame
    (parallax): it is detected whole, while the saturated stars' artifacts stay removed."""
    xy, flux = field
    bright = np.array([[320.0, 240.0], [150.0, 120.0]])
    xy2 = np.vstack([xy, bright])
    flux2 = np.concatenate([flux, [1500.0 * 10 ** (-0.4 * (6.0 - 12.0)),
                                   1500.0 * 10 ** (-0.4 * (8.5 - 12.0))]])
    seg = CLEAR[3]
    sl = _streak(*seg)
    sr = T_LR.apply(_streak(*CLEAR[0]))  # parallax: elsewhere among the stars
    left = _frame(None, xy2, flux2, [sl], brightness=brightness, seed=1, spike=0.3)
    right = _frame(None, T_LR.apply(xy2), flux2, [sr], brightness=brightness, seed=2, spike=1.1)
    on_streak = np.zeros(left.shape, bool)
    cv2.line(on_streak.view(np.uint8), seg[:2], seg[2:], 1, 3)
    assert (left[on_streak] == 255).sum() >= 5  # the streak saturates
    for fg, other, m, s in ((left, right, T_LR.matrix, sl), (right, left,
                                                          T_LR.inverse().matrix, sr)):
        t = _detect(fg, other, m).objects
        assert len(t) == 1, t  # the satellite, nothing of the saturated stars
        c = t.iloc[0]
        centre = 0.5 * (s[0] + s[-1])
        assert np.hypot(c.x_px - centre[0], c.y_px - centre[1]) < 1.0
        assert c.length_px > 45 and c.peak_dnu > 200
    # a filter that takes every saturated group for a star loses the satellite (at most a
    # part of it beside the "star" survives, tentatively, for the stereo match to confirm)
    old = DifferenceConfig(saturation_counterpart_frac=0.0)
    assert _detect(left, right, T_LR.matrix, old).objects.tentative.all()


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_16bit_and_float_frames_use_noise_relative_thresholds(field, dtype):
    sl = _streak(200, 300, 240, 270)
    left, right, _ = _pair(field, [sl])
    # a 16-bit camera: another gain and a pedestal; the paper's T = 10 DNU would be meaningless
    conv = [(img.astype(np.float64) * 40.0 + 2000.0).astype(dtype) for img in (left, right)]
    t = _detect(conv[0], conv[1], T_LR.matrix,
                DifferenceConfig(saturation_dnu=255 * 40.0 + 2000.0)).objects
    assert len(t) == 1
    assert np.hypot(t.iloc[0].x_px - 220, t.iloc[0].y_px - 285) < 1.0


def _sky_and_noise_by_numpy(image, exclude):
    """The statistics of sky_and_noise written out on the raw sample, as its docstring says."""
    sample = np.asarray(image, np.float64).ravel()
    sample = sample[np.isfinite(sample)]
    if exclude is not None:
        sample = sample[sample != exclude]
    med = float(np.median(sample))
    sigma = float(np.median(np.abs(sample - med))) * 1.4826
    if not sigma > 0:
        sigma = max(float(np.std(sample)), 1e-6)
    for _ in range(3):
        core = sample[np.abs(sample - med) <= 3.0 * sigma]
        if core.size < 2:
            break
        sigma = max(float(np.std(core)) / 0.9866, 1e-6)
    return med, sigma


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([np.uint8, np.uint16, np.float32]),
       st.sampled_from([2, 12, 256, 4096]), st.sampled_from(["none", "max", "first"]))
def test_sky_and_noise_are_the_median_and_clipped_deviation_of_the_sample(seed, dtype, hi,
                                                                          exclude):
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 50)), int(rng.integers(1, 50)))
    if dtype == np.float32:
        image = (rng.normal(hi / 4, hi / 16 + 0.5, size=shape)).astype(np.float32)
        top = float(image.max())
    else:
        top = min(hi, np.iinfo(dtype).max + 1)
        image = rng.integers(0, top, size=shape).astype(dtype)
        top = float(np.iinfo(dtype).max)
    ex = {"none": None, "max": top, "first": float(image.flat[0])}[exclude]
    if ex is not None and not (image != ex).any():
        return
    med, sigma = sky_and_noise(image, step=1, exclude=ex)
    want = _sky_and_noise_by_numpy(image, ex)
    assert med == pytest.approx(want[0], rel=1e-12, abs=1e-12)
    assert sigma == pytest.approx(want[1], rel=1e-9)
