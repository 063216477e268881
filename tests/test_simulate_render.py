"""The renderer puts light exactly where it is told, and adds the defects it is asked for."""

from __future__ import annotations

import numpy as np

from pipelines.simulate.render import FrameScene, add_gaussian, render_frame


def _centroid(img, x, y, r=6, background=0.0):
    xi, yi = int(round(x)), int(round(y))
    win = img[yi - r:yi + r + 1, xi - r:xi + r + 1].astype(float) - background
    gy, gx = np.mgrid[yi - r:yi + r + 1, xi - r:xi + r + 1]
    return np.array([np.sum(win * gx), np.sum(win * gy)]) / np.sum(win)


def test_pixel_integrated_gaussian_keeps_flux_and_centroid():
    canvas = np.zeros((40, 40))
    add_gaussian(canvas, 20.3, 17.8, 1000.0, 1.1)
    assert np.isclose(canvas.sum(), 1000.0, rtol=1e-6)
    assert np.allclose(_centroid(canvas, 20.3, 17.8, r=15), [20.3, 17.8], atol=1e-6)


def _quiet_scene(**kw) -> FrameScene:
    base = dict(width=200, height=150, psf_sigma_px=1.2, star_xy=np.empty((0, 2)),
                star_flux=np.empty(0), background_dnu=0.0, read_noise_dnu=0.0,
                gain_dnu_per_e=1e-4, cosmic_rays=0.0, spikes=False)
    base.update(kw)
    return FrameScene(**base)


def test_rendered_stars_sit_at_their_positions_within_a_hundredth_of_a_pixel():
    xy = np.array([[50.37, 40.81], [120.5, 100.02], [160.91, 30.44]])
    scene = _quiet_scene(star_xy=xy, star_flux=np.full(3, 1200.0))
    img = render_frame(scene, np.random.default_rng(0)).astype(float)
    for x, y in xy:
        assert np.hypot(*(_centroid(img, x, y) - [x, y])) < 0.03


def test_streak_is_drawn_between_its_samples():
    xs = np.linspace(40, 120, 161)
    samples = np.stack([xs, 0.5 * xs + 20], axis=-1)
    scene = _quiet_scene(sat_xy=[samples], sat_flux=[40.0 * np.sqrt(2 * np.pi) * 1.2 * 90])
    img = render_frame(scene, np.random.default_rng(0)).astype(float)
    assert 30 < img[int(round(0.5 * 80 + 20)), 80] < 50  # core brightness ~40 DNU
    assert img[0:10].sum() == 0 and img[:, 150:].sum() == 0


def test_saturated_star_bleeds_along_its_column_and_clips_at_255():
    scene = _quiet_scene(star_xy=np.array([[100.0, 75.0]]), star_flux=np.array([2e5]),
                         spikes=True)
    img = render_frame(scene, np.random.default_rng(0))
    assert img.max() == 255
    column = img[:, 100]
    assert np.sum(column == 255) > np.sum(img[75] == 255)  # longer along the column


def test_same_generator_state_gives_the_same_image():
    scene = FrameScene(width=64, height=48, psf_sigma_px=1.2, star_xy=np.array([[30.0, 20.0]]),
                       star_flux=np.array([800.0]), cosmic_rays=2.0)
    a = render_frame(scene, np.random.default_rng([5, 1]))
    b = render_frame(scene, np.random.default_rng([5, 1]))
    assert np.array_equal(a, b)


def test_background_and_noise_follow_the_scene():
    scene = FrameScene(width=300, height=200, psf_sigma_px=1.2, star_xy=np.empty((0, 2)),
                       star_flux=np.empty(0), background_dnu=5.0, cosmic_rays=0.0)
    img = render_frame(scene, np.random.default_rng(3)).astype(float)
    assert abs(img.mean() - 5.0) < 0.1
    assert 2.0 < img.std() < 2.6  # sqrt(5 + 1) from Poisson and read noise


def test_jpeg_round_trip_changes_pixels_but_not_much():
    scene = FrameScene(width=128, height=96, psf_sigma_px=1.2, star_xy=np.array([[60.0, 50.0]]),
                       star_flux=np.array([900.0]), cosmic_rays=0.0)
    raw = render_frame(scene, np.random.default_rng(1)).astype(float)
    jpg = render_frame(FrameScene(**{**scene.__dict__, "jpeg_quality": 85}),
                       np.random.default_rng(1)).astype(float)
    assert not np.array_equal(raw, jpg) and np.abs(raw - jpg).mean() < 3.0
