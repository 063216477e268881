"""Camera model (DESIGN "Conventions", paper eq. 14) and rotation utilities."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.time import Time
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry import (
    Camera,
    camera_rays,
    pinhole_pixels,
    quaternion_to_rotation,
    rotation_angle_between,
    rotation_from_radec,
    rotation_from_vector,
    rotation_look_at,
    rotation_to_quaternion,
    star_unit_vectors_itrs,
)

T_PAPER = Time("2012-10-22T22:30:00", scale="utc")
W, H = 2352, 1568

quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1
)
vectors = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 0.1
)


@settings(max_examples=200, deadline=None)
@given(
    q=quaternions,
    f=st.floats(500.0, 2e5),
    x=st.floats(-0.5, W - 0.5),
    y=st.floats(-0.5, H - 0.5),
    mirrored=st.booleans(),
)
def test_project_after_unproject_is_identity(q, f, x, y, mirrored):
    R = quaternion_to_rotation(q)
    if mirrored:
        R = np.diag([-1.0, 1.0, 1.0]) @ R
    cam = Camera(R, f, W, H)
    xp, yp, front = cam.project(cam.unproject(x, y))
    assert front
    assert xp == pytest.approx(x, abs=1e-7)
    assert yp == pytest.approx(y, abs=1e-7)


def test_unproject_returns_unit_vectors_and_project_inverts_them():
    cam = Camera(rotation_look_at([1.0, 2.0, 3.0], [0, 0, 1.0], 0.3), 79800.0, W, H)
    xs = np.array([0.0, 100.5, W - 1.0])
    ys = np.array([H - 1.0, 17.25, 0.0])
    u = cam.unproject(xs, ys)
    assert u.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-15)
    xp, yp, front = cam.project(5.0 * u)  # any positive scale
    np.testing.assert_allclose(xp, xs, atol=1e-8)
    np.testing.assert_allclose(yp, ys, atol=1e-8)
    assert front.all()


@settings(max_examples=200, deadline=None)
@given(b=vectors, up=vectors, roll=st.floats(-7.0, 7.0))
def test_rotation_look_at_is_orthonormal(b, up, roll):
    b, up = np.array(b), np.array(up)
    if np.linalg.norm(np.cross(b, up)) < 1e-3 * np.linalg.norm(b) * np.linalg.norm(up):
        return
    R = rotation_look_at(b, up, roll)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[2], b / np.linalg.norm(b), atol=1e-12)


def test_rotation_look_at_hand_derived_case():
    # boresight +X, up +Z: camera z = X, y = -Z (up is -y), x = y cross z = -Y
    R = rotation_look_at([1.0, 0, 0], [0, 0, 1.0])
    np.testing.assert_allclose(R, [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=1e-15)
    # roll 90 deg: image up turns toward up x boresight = +Y, so y = -Y and x = +Z
    R90 = rotation_look_at([1.0, 0, 0], [0, 0, 1.0], np.pi / 2)
    np.testing.assert_allclose(R90, [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-15)


def test_mirrored_rotation_is_an_orthonormal_reflection():
    R = rotation_look_at([1.0, 2.0, 3.0], [0, 0, 1.0], mirrored=True)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(-1.0)
    Camera(R, 79800.0, W, H)  # accepted


def test_boresight_projects_to_principal_point():
    cam = Camera(rotation_look_at([0.3, -0.2, 0.9], [0, 0, 1.0], 1.0), 79800.0, W, H,
                 xc=1100.0, yc=800.0)
    x, y, front = cam.project(cam.boresight)
    assert front
    assert (x, y) == pytest.approx((1100.0, 800.0), abs=1e-9)


def test_principal_point_defaults_to_image_centre():
    cam = Camera(np.eye(3), 79800.0, W, H)
    assert (cam.xc, cam.yc) == ((W - 1) / 2, (H - 1) / 2)
    assert cam.project([0, 0, 1.0])[:2] == pytest.approx(((W - 1) / 2, (H - 1) / 2))


def _project_radec(cam, ra_deg, dec_deg):
    x, y, _ = cam.project(star_unit_vectors_itrs(ra_deg, dec_deg, T_PAPER))
    return float(x), float(y)


@pytest.mark.parametrize("roll_deg, north_dir, east_dir", [
    (0.0, (0, -1), (-1, 0)),     # north up (-y), east left (-x)
    (90.0, (1, 0), (0, -1)),     # east up, north to +x
    (-90.0, (-1, 0), (0, 1)),
])
def test_rotation_from_radec_roll_convention(roll_deg, north_dir, east_dir):
    ra0, dec0 = 16.9, 30.5
    cam = Camera(rotation_from_radec(ra0, dec0, roll_deg, T_PAPER), 79800.0, W, H)
    x0, y0 = _project_radec(cam, ra0, dec0)
    assert (x0, y0) == pytest.approx((cam.xc, cam.yc), abs=1e-6)
    d = 0.1  # deg: ~139 px
    expect = 79800.0 * np.tan(np.radians(d))
    xn, yn = _project_radec(cam, ra0, dec0 + d)
    xe, ye = _project_radec(cam, ra0 + d / np.cos(np.radians(dec0)), dec0)
    np.testing.assert_allclose([xn - x0, yn - y0], np.multiply(north_dir, expect), atol=0.2)
    np.testing.assert_allclose([xe - x0, ye - y0], np.multiply(east_dir, expect), atol=0.2)


def test_rotation_from_radec_mirrored_puts_east_right():
    cam = Camera(rotation_from_radec(16.9, 30.5, 0.0, T_PAPER, mirrored=True), 79800.0, W, H)
    xe, _ = _project_radec(cam, 16.9 + 0.1, 30.5)
    assert xe > cam.xc + 100


@settings(max_examples=200, deadline=None)
@given(q=quaternions)
def test_quaternion_round_trip(q):
    R = quaternion_to_rotation(q)
    q2 = rotation_to_quaternion(R)
    qn = np.array(q) / np.linalg.norm(q)
    assert min(np.abs(q2 - qn).max(), np.abs(q2 + qn).max()) < 1e-9
    np.testing.assert_allclose(quaternion_to_rotation(q2), R, atol=1e-12)


def test_quaternion_is_scalar_last_and_matches_scipy():
    Rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    rng = np.random.default_rng(3)
    qs = rng.normal(size=(50, 4))
    R = quaternion_to_rotation(qs)
    np.testing.assert_allclose(R, Rotation.from_quat(qs).as_matrix(), atol=1e-12)
    q = rotation_to_quaternion(R)
    ref = Rotation.from_matrix(R).as_quat()
    ref[ref[:, 3] < 0] *= -1
    np.testing.assert_allclose(q, ref, atol=1e-12)
    # rotation by 90 deg about z is (0, 0, sin 45, cos 45)
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_to_quaternion(Rz), [0, 0, np.sqrt(0.5), np.sqrt(0.5)])


def test_quaternion_refuses_reflection():
    with pytest.raises(ValueError):
        rotation_to_quaternion(np.diag([-1.0, 1.0, 1.0]))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 1.0, 3.0, np.pi])
def test_rotation_angle_between_known_rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    R2 = rotation_look_at([1.0, 2.0, 3.0], [0, 0, 1.0])
    assert rotation_angle_between(Rz @ R2, R2) == pytest.approx(angle, rel=1e-7, abs=1e-15)


def test_camera_rejects_non_orthonormal_matrix():
    with pytest.raises(ValueError):
        Camera(np.diag([1.0, 1.0, 1.01]), 79800.0, W, H)


def test_in_image_uses_pixel_edges_and_margin():
    cam = Camera(np.eye(3), 100.0, 10, 5)
    x = np.array([-0.5, -0.51, 9.49, 9.5, 5.0, np.nan])
    y = np.array([0.0, 0.0, 0.0, 0.0, 4.49, 0.0])
    np.testing.assert_array_equal(cam.in_image(x, y), [True, False, True, False, True, False])
    assert not cam.in_image(0.0, 2.0, margin=1.0)
    assert cam.in_image(1.0, 2.0, margin=1.0)


def test_project_behind_camera_gives_nan():
    cam = Camera(np.eye(3), 100.0, 10, 5)
    x, y, front = cam.project(np.array([[0, 0, -1.0], [0.01, 0, 1.0]]))
    np.testing.assert_array_equal(front, [False, True])
    assert np.isnan(x[0]) and np.isnan(y[0])
    assert x[1] == pytest.approx(4.5 + 1.0)


def test_star_tracking_rotation_keeps_stars_still_against_astropy(paper_feleacu):
    import astropy.units as u
    from astropy.time import Time

    from geometry import star_tracking_rotation, star_unit_vectors_itrs

    t_mid = Time("2012-10-22T22:22:00", scale="utc")
    R_mid = rotation_from_radec(16.9, 30.5, 30.0, t_mid, location=paper_feleacu.location)
    ra, dec = [16.9, 17.3, 16.5], [30.5, 30.9, 30.2]
    x0, y0, _ = Camera(R_mid, 79800.0, 2352, 1568).project(
        star_unit_vectors_itrs(ra, dec, t_mid, location=paper_feleacu.location))
    for dt in (-2.5, 2.5, 30.0):
        u_t = star_unit_vectors_itrs(ra, dec, t_mid + dt * u.s, location=paper_feleacu.location)
        x, y, _ = Camera(star_tracking_rotation(R_mid, dt), 79800.0, 2352, 1568).project(u_t)
        assert np.max(np.hypot(x - x0, y - y0)) < 0.02


def test_rotation_from_vector_turns_about_the_vector_by_its_length():
    a = 0.3
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotation_from_vector([0.0, 0.0, a]), Rz, atol=1e-15)
    tiny = rotation_from_vector([1e-13, 0.0, 0.0])  # first order below 1e-12 rad
    np.testing.assert_allclose(tiny @ tiny.T, np.eye(3), atol=1e-15)


def test_camera_rays_are_the_pixels_pinhole_pixels_gives_back():
    x, y = np.array([10.0, 1200.5, 2300.0]), np.array([5.0, 780.0, 1500.25])
    rays = camera_rays(x, y, 5000.0, 1176.0, 784.0)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0)
    px, py = pinhole_pixels(rays, 5000.0, 1176.0, 784.0)
    np.testing.assert_allclose(px, x, atol=1e-9)
    np.testing.assert_allclose(py, y, atol=1e-9)
