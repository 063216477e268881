"""2-D similarity / rigid transforms (paper eq. 10) and their fit on Table 1's stars."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from geometry import RigidTransform, SimilarityTransform

RNG = np.random.default_rng(11)
SRC = RNG.uniform(0, 2000, size=(30, 2))


def test_similarity_fit_recovers_known_transform_exactly():
    true = SimilarityTransform(scale=1.0008, angle_rad=0.0912, tx=35.5, ty=-74.2)
    fit = SimilarityTransform.fit(SRC, true.apply(SRC))
    assert fit.scale == pytest.approx(true.scale, rel=1e-12)
    assert fit.angle_rad == pytest.approx(true.angle_rad, abs=1e-12)
    assert (fit.tx, fit.ty) == pytest.approx((true.tx, true.ty), abs=1e-8)


def test_rigid_fit_recovers_known_transform_exactly():
    true = RigidTransform(angle_rad=-2.5, tx=-300.0, ty=120.0)
    fit = RigidTransform.fit(SRC, true.apply(SRC))
    assert isinstance(fit, RigidTransform)
    assert fit.scale == 1.0
    assert fit.angle_rad == pytest.approx(true.angle_rad, abs=1e-12)
    assert (fit.tx, fit.ty) == pytest.approx((true.tx, true.ty), abs=1e-8)


def test_rigid_fit_is_paper_eq10_rotation_about_centroid_plus_shift():
    alpha, dx, dy = np.radians(30.0), 12.0, -7.0
    c = SRC.mean(axis=0)
    rot = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
    dst = (SRC - c) @ rot.T + c + [dx, dy]
    fit = RigidTransform.fit(SRC, dst)
    assert fit.angle_rad == pytest.approx(alpha, abs=1e-12)
    np.testing.assert_allclose(fit.apply(c), c + [dx, dy], atol=1e-9)


def test_inverse_composes_to_identity():
    rigid = RigidTransform(angle_rad=-2.0, tx=10.0, ty=4.0)
    for T in (SimilarityTransform(0.7, 1.2, 5.0, -3.0), rigid):
        np.testing.assert_allclose(T.inverse().apply(T.apply(SRC)), SRC, atol=1e-9)
        ident = T.compose(T.inverse())
        assert type(T.inverse()) is type(T)
        assert ident.scale == pytest.approx(1.0)
        assert ident.angle_rad == pytest.approx(0.0, abs=1e-15)
        assert (ident.tx, ident.ty) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_compose_applies_the_right_operand_first():
    a = SimilarityTransform(2.0, 0.3, 1.0, 2.0)
    b = SimilarityTransform(0.5, -1.0, -4.0, 7.0)
    np.testing.assert_allclose(a.compose(b).apply(SRC), a.apply(b.apply(SRC)), atol=1e-9)


def test_matrix_agrees_with_apply():
    T = SimilarityTransform(1.3, -0.4, 10.0, 20.0)
    M = T.matrix
    assert M.shape == (2, 3) and M.dtype == np.float64
    np.testing.assert_allclose(SRC @ M[:, :2].T + M[:, 2], T.apply(SRC), atol=1e-12)


def test_matrix_follows_opencv_convention():
    cv2 = pytest.importorskip("cv2")
    T = SimilarityTransform(1.3, -0.4, 10.0, 20.0)
    moved = cv2.transform(SRC[None].astype(np.float64), T.matrix)[0]
    np.testing.assert_allclose(moved, T.apply(SRC), atol=1e-9)


def test_weighted_fit_ignores_zero_weight_outlier():
    true = SimilarityTransform(1.01, 0.2, 3.0, 4.0)
    dst = true.apply(SRC)
    dst[0] += 500.0
    w = np.ones(len(SRC))
    w[0] = 0.0
    fit = SimilarityTransform.fit(SRC, dst, weights=w)
    assert fit.scale == pytest.approx(1.01, rel=1e-12)
    assert fit.rms(SRC[1:], dst[1:]) < 1e-9


def test_fit_refuses_degenerate_input():
    with pytest.raises(ValueError):
        SimilarityTransform.fit(np.zeros((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError):
        SimilarityTransform.fit(SRC[:1], SRC[:1])


def test_rigid_transform_refuses_a_scale():
    with pytest.raises(ValueError):
        RigidTransform(scale=1.1)


def _table1(testdata):
    with open(testdata / "paper_table1_reference_stars.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    left = np.array([[float(r["left_x"]), float(r["left_y"])] for r in rows])
    right = np.array([[float(r["right_x"]), float(r["right_y"])] for r in rows])
    return left, right


def test_paper_table1_left_to_right_rigid_fit(testdata):
    left, right = _table1(testdata)
    T = RigidTransform.fit(left, right)
    res = T.residuals(left, right)
    rms = T.rms(left, right)
    max_axis = float(np.abs(res).max())
    max_len = float(np.linalg.norm(res, axis=1).max())
    print(f"rigid left->right: rms {rms:.3f} px, max |dx|,|dy| {max_axis:.3f} px, "
          f"max |r| {max_len:.3f} px, angle {np.degrees(T.angle_rad):.4f} deg, "
          f"t ({T.tx:.2f}, {T.ty:.2f}) px")
    assert rms == pytest.approx(0.59, abs=0.03)
    assert max_axis == pytest.approx(0.96, abs=0.03)


def test_paper_table1_left_to_right_similarity_fit(testdata):
    left, right = _table1(testdata)
    T = SimilarityTransform.fit(left, right)
    rms = T.rms(left, right)
    print(f"similarity left->right: rms {rms:.3f} px, "
          f"max |r| {np.linalg.norm(T.residuals(left, right), axis=1).max():.3f} px, "
          f"scale {T.scale:.6f} (f_R/f_L from Sec. 3.2: {79839.60 / 79772.22:.6f})")
    assert rms == pytest.approx(0.21, abs=0.03)


def test_a_mirrored_similarity_is_fitted_exactly_and_reflects_y_first():
    rng = np.random.default_rng(3)
    src = rng.uniform(0, 2000, (30, 2))
    true = SimilarityTransform(1.0004, 0.3, 12.0, -40.0, mirror=True)
    dst = true.apply(src)
    # hand-derived: x' = s (cos a x + sin a y) + tx, y' = s (sin a x - cos a y) + ty
    s, a = 1.0004, 0.3
    x, y = src[0]
    assert np.allclose(dst[0], [s * (np.cos(a) * x + np.sin(a) * y) + 12.0,
                                s * (np.sin(a) * x - np.cos(a) * y) - 40.0])
    got = SimilarityTransform.fit(src, dst, mirror=True)
    assert got.mirror and np.allclose(got.matrix, true.matrix, atol=1e-9)
    assert SimilarityTransform.fit(src, dst).rms(src, dst) > 100.0  # no proper fit does


def test_a_mirrored_transform_inverts_and_composes_like_its_matrix():
    t = SimilarityTransform(0.999, -1.1, 5.0, 7.0, mirror=True)
    u = SimilarityTransform(1.002, 0.4, -3.0, 2.0)
    p = np.array([[100.0, 200.0], [-50.0, 30.0]])
    assert np.allclose(t.inverse().apply(t.apply(p)), p)
    both = t.compose(t)
    assert not both.mirror and np.allclose(both.apply(p), t.apply(t.apply(p)))
    mixed = u.compose(t)
    assert mixed.mirror and np.allclose(mixed.apply(p), u.apply(t.apply(p)))
