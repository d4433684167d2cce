"""The single-pose fast paths (plain floats, used by the 1 ms systems) against the batched
NumPy paths and against independent truth (finite differences of the forward kinematics)."""

import numpy as np

from drake_suture.kinematics import needle, psm
from drake_suture.kinematics.spatial import matrix_of_pose12, pose12

RNG = np.random.default_rng(12)


def _configurations(n=25):
    lo, hi = psm.PAPER.lower, psm.PAPER.upper
    return lo + (hi - lo) * (0.1 + 0.8 * RNG.random((n, 6)))


def test_chain_one_is_the_batched_forward_kinematics():
    Q = _configurations()
    batch = psm.link_frames(Q)  # (N, 7, 4, 4), the vectorized DH products
    for k, q in enumerate(Q):
        frames = psm.chain_one(q.tolist())
        for i in range(7):
            np.testing.assert_allclose(matrix_of_pose12(frames[i]), batch[k, i], rtol=0, atol=1e-14)


def test_jacobian_at_is_the_batched_jacobian_and_the_derivative_of_fk():
    Q = _configurations(10)
    J_batch = psm.jacobian(Q)
    p_TF = (0.001, -0.002, 0.005)
    h = 1e-6
    for k, q in enumerate(Q):
        frames = psm.chain_one(q.tolist())
        J = psm.jacobian_at(frames, frames[6][9:])
        np.testing.assert_allclose(J, J_batch[k], rtol=0, atol=1e-13)
        # a point fixed to the tool: central differences of its position give J's top rows
        p = psm.point_on_tool(frames[6], p_TF)
        J_F = psm.jacobian_at(frames, p)
        np.testing.assert_allclose(J_F, psm.jacobian_of_frame(q, p_TF), rtol=0, atol=1e-13)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            plus = psm.point_on_tool(psm.chain_one((q + dq).tolist())[6], p_TF)
            minus = psm.point_on_tool(psm.chain_one((q - dq).tolist())[6], p_TF)
            np.testing.assert_allclose((np.array(plus) - np.array(minus)) / (2 * h), J_F[:3, j], atol=1e-8)


def test_ik_pose_is_the_batched_ik_and_inverts_fk():
    Q = _configurations()
    X = psm.forward_kinematics(Q)
    sol = psm.inverse_kinematics_with_status(X, q_near=Q)
    for k, q in enumerate(Q):
        q_one, frames, why = psm.ik_pose(pose12(X[k]), q.tolist())
        assert frames is not None and why == "", why
        np.testing.assert_allclose(q_one, q, atol=1e-9)  # the branch nearest q is q itself
        np.testing.assert_allclose(q_one, sol.q[k], atol=1e-12)
        np.testing.assert_allclose(matrix_of_pose12(frames[6]), X[k], atol=1e-12)


def test_clik_step_one_is_clik_step():
    Q = _configurations(10)
    for q in Q:
        X_d = psm.forward_kinematics(q + 0.01)
        V = RNG.normal(size=6) * 0.01
        a = psm.clik_step(q, X_d, V, 0.001, 200.0)
        frames = psm.chain_one(q.tolist())
        b = psm.clik_step_one(q.tolist(), pose12(X_d), V.tolist(), 0.001, 200.0, True,
                              psm.DLS_DAMPING**2 * np.eye(6), frames, psm.joint_bounds(psm.PAPER))
        for x, y in zip(a, b):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_needle_unchecked_paths_are_the_checked_ones():
    Z = np.column_stack([RNG.uniform(needle.Z_LOWER[0], needle.Z_UPPER[0], 20),
                         RNG.uniform(needle.Z_LOWER[1], needle.Z_UPPER[1], 20)])
    X = needle.grasp_transform(Z, 0.05)
    J = needle.grasp_jacobian(Z, 0.05)
    for k, z in enumerate(Z):
        np.testing.assert_allclose(needle.grasp_transform_unchecked(z, 0.05), X[k], rtol=0, atol=1e-15)
        np.testing.assert_allclose(needle.grasp_jacobian_unchecked(z, 0.05), J[k], rtol=0, atol=1e-15)
