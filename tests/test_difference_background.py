"""The background of eq. 15 blurred only where the other frame covers this one: the same bits."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from algorithms.diffim.background import gaussian_background, smoothed_warp, warp_to, warp_window


def _case(seed: int):
    """A random 8-bit frame, a similarity transform (any angle: the paper's cameras are
    turned by ~93 degrees) and a foreground shape that the frame covers in part, whole or
    not at all."""
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(20, 160, 2))
    other = rng.integers(0, 256, tuple(int(v) for v in rng.integers(20, 160, 2)), np.uint8)
    angle, scale = rng.uniform(-np.pi, np.pi), rng.uniform(0.9, 1.1)
    c, s = scale * np.cos(angle), scale * np.sin(angle)
    matrix = np.array([[c, -s, rng.uniform(-150, 150)], [s, c, rng.uniform(-150, 150)]])
    return other, matrix, (h, w)


@pytest.mark.parametrize("seed", range(40))
def test_the_warped_frame_has_no_data_outside_its_window(seed):
    other, matrix, shape = _case(seed)
    warped = warp_to(other, matrix, shape)
    y0, y1, x0, x1 = warp_window(matrix, other.shape, shape)
    outside = np.ones(shape, bool)
    outside[y0:y1, x0:x1] = False
    assert (warped[outside] == 255).all()


@pytest.mark.parametrize("sigma", [0.6, 1.0, 1.7])
@pytest.mark.parametrize("seed", range(40))
def test_blurring_the_window_gives_the_whole_frames_blur_bit_for_bit(seed, sigma):
    other, matrix, shape = _case(seed)
    warped = warp_to(other, matrix, shape)
    whole = cv2.GaussianBlur(warped, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    part = gaussian_background(warped, sigma, warp_window(matrix, other.shape, shape))
    assert part.dtype == np.uint8 and np.array_equal(part, whole)
    assert np.array_equal(smoothed_warp(other, matrix, shape, sigma), whole)


def test_the_window_of_a_frame_that_covers_all_is_the_whole_frame():
    assert warp_window(np.array([[1.0, 0, 0], [0, 1.0, 0]]), (40, 50), (40, 50)) == (0, 40, 0, 50)


@pytest.mark.parametrize("seed", range(10))
def test_a_groups_densest_pixel_is_the_one_a_kd_tree_finds(seed):
    """Integer pixels are counted by their sorted keys, other coordinates by a k-d tree: the
    same core pixels (ties: the first in order), duplicates included."""
    from algorithms.diffim.saturation_geometry import densest_pixels

    rng = np.random.default_rng(seed)
    xs, ys = rng.integers(0, 40, 300), rng.integers(0, 30, 300)
    group = rng.integers(0, 7, 300)
    assert np.array_equal(densest_pixels(xs, ys, group, 7),
                          densest_pixels(xs.astype(float), ys.astype(float), group, 7))
