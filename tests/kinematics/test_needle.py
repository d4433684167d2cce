"""Grasp manifold (eqs. 5–6) and stitch geometry."""

import numpy as np
import pytest

from drake_suture.kinematics import needle
from drake_suture.kinematics.needle import Stitch
from drake_suture.kinematics.spatial import pose_error

R = 0.011


def test_grasp_transform_is_rigid_and_on_the_needle():
    z = np.column_stack([np.linspace(0, 1, 21), np.linspace(-np.pi / 2, np.pi / 2, 21)])
    X = needle.grasp_transform(z, R)
    Rm = X[:, :3, :3]
    np.testing.assert_allclose(Rm @ np.swapaxes(Rm, 1, 2), np.broadcast_to(np.eye(3), Rm.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rm), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(X[:, :3, 3], axis=1), R, atol=1e-15)
    np.testing.assert_allclose(X[:, 0, 3], 0.0, atol=1e-15)  # in the needle's y-z plane
    # y_G is the needle tangent dp/dn
    dp = np.gradient(X[:, :3, 3], z[:, 0], axis=0, edge_order=2)
    tangent = dp / np.linalg.norm(dp, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ni,ni->n", tangent, X[:, :3, 1]), 1.0, atol=1e-3)


def test_grasp_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    eps = 1e-7
    for _ in range(20):
        z = rng.uniform([eps, -np.pi / 2 + eps], [1 - eps, np.pi / 2 - eps])
        J = needle.grasp_jacobian(z, R)
        J_fd = np.column_stack([
            pose_error(needle.grasp_transform(z + eps * e, R), needle.grasp_transform(z - eps * e, R)) / (2 * eps)
            for e in np.eye(2)])
        # pose_error gives [p_d - p; log(R_d R^T)]: the twist in N at G's origin
        np.testing.assert_allclose(J, J_fd, atol=1e-8)


@pytest.mark.parametrize("z, match", [
    ([1.2, 0.0], r"n = 1.2 is outside its bound \[0, 1\]"),
    ([-0.1, 0.0], "outside its bound"),
    ([0.5, 2.0], r"alpha = 2 is outside its bound"),
    ([0.5, np.nan], "finite"),
    ([0.5], r"shape \(2\)"),
])
def test_bad_grasp_raises(z, match):
    with pytest.raises(ValueError, match=match):
        needle.grasp_transform(z, R)


@pytest.mark.parametrize("radius", [0.0, -0.01, np.inf])
def test_bad_radius_raises(radius):
    with pytest.raises(ValueError, match="radius"):
        needle.grasp_transform([0.5, 0.0], radius)


def paper_stitch():
    return Stitch.from_points([-0.08, -0.08, -0.106], [0.14, -0.08, -0.106], [0.03, -0.08, -0.105])


def test_stitch_tip_runs_from_insertion_to_exit_on_the_circle():
    st = paper_stitch()
    s = np.linspace(0, 1, 101)
    tip = st.tip_position(s)
    np.testing.assert_allclose(tip[0], st.p_i, atol=1e-12)
    np.testing.assert_allclose(tip[-1], st.p_e, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(tip - st.c, axis=1), st.radius, atol=1e-12)
    assert st.radius == pytest.approx(np.hypot(0.11, 0.001))
    # the tip goes down into the tissue: below the chord in between, deepest at s = 0.5
    assert np.all(tip[1:-1, 2] < -0.106)
    assert tip[50, 2] == pytest.approx(-0.105 - st.radius, abs=1e-9)
    # the arc away from c spans a little under 180 degrees
    assert np.rad2deg(st.sweep) == pytest.approx(180 - 2 * np.rad2deg(np.arcsin(0.001 / st.radius)))
    # the plane is the vertical x-z plane
    np.testing.assert_allclose(np.abs(st.R_WN0[:, 0]), [0, 1, 0], atol=1e-12)


def test_stitch_twist_matches_finite_differences_of_the_grasp_pose():
    st = paper_stitch()
    z = [0.3, 0.4]
    s = np.linspace(0.05, 0.95, 7)
    eps = 1e-6
    V_fd = pose_error(st.grasp_pose(s + eps, z), st.grasp_pose(s - eps, z)) / (2 * eps)
    np.testing.assert_allclose(st.grasp_twist(s, z), V_fd, atol=1e-7)
    xhat = st.grasp_twist_direction(s, z)
    np.testing.assert_allclose(np.linalg.norm(xhat, axis=1), 1.0)


@pytest.mark.parametrize("points, match", [
    (([0, 0, 0], [0, 0, 0], [0, 0, 1]), "coincide"),
    (([-1, 0, 0], [1, 0, 0], [0, 0, 0]), "collinear"),
    (([-1, 0, 0], [2, 0, 0], [0, 0, 1]), "no circle"),
    (([-1, 0, np.nan], [1, 0, 0], [0, 0, 1]), "finite"),
    (([-1, 0], [1, 0, 0], [0, 0, 1]), "3-vector"),
])
def test_bad_stitch_raises(points, match):
    with pytest.raises(ValueError, match=match):
        Stitch.from_points(*points)


def test_stitch_rejects_s_outside_unit_interval():
    with pytest.raises(ValueError, match=r"s must lie in \[0, 1\]"):
        paper_stitch().tip_position(1.5)
