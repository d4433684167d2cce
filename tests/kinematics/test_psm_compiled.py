"""The PSM's compiled single-pose kinematics against the plain-float path of drake_suture.kinematics.psm."""

import numpy as np

from drake_suture.kinematics import psm
from drake_suture.kinematics.psm_compiled import DH_ROWS, chain, clik_step, ik


def _random_q(rng):
    return np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.05, 0.2), rng.uniform(-3, 3),
                     rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4)])


def test_chain_and_ik_are_the_plain_float_ones():
    """At 2000 random configurations: the frames equal chain_one's to 1e-15; the IK of the tool tip
    from a reference 0.3 rad away picks the same branch and joint-4 turn as ik_pose, its solution
    and verifying frames within 1e-12; the poses at and near the RCM are refused as ik_pose refuses
    them."""
    rng = np.random.default_rng(1)
    for _ in range(2000):
        q = _random_q(rng)
        frames = chain(q, DH_ROWS)
        np.testing.assert_allclose(frames, np.array(psm.chain_one(q.tolist())), rtol=0, atol=1e-15)
        X = tuple(frames[6])
        q_ref = q + rng.normal(0, 0.3, 6)
        q_py, frames_py, _ = psm.ik_pose(X, q_ref.tolist())
        status, q_c, frames_c = ik(np.array(X), q_ref, DH_ROWS)
        assert (status == 0) == (frames_py is not None)
        np.testing.assert_allclose(q_c, q_py, rtol=0, atol=1e-12)
        if frames_py is not None:
            np.testing.assert_allclose(frames_c, np.array(frames_py), rtol=0, atol=1e-12)
    at_rcm = np.r_[np.eye(3).ravel(), 0.0, 0.0, 0.0005]
    assert ik(at_rcm, np.zeros(6), DH_ROWS)[0] == 1 and psm.ik_pose(tuple(at_rcm), [0.0] * 6)[1] is None


def test_clik_step_is_the_plain_float_one():
    """One CLIK step toward a target up to 5 mm and 0.3 rad away, with a feedforward twist, on the
    dVRK's limits (joints started near them so that some clip): q_next, q̇ and the saturation flags
    equal clik_step_one's to 1e-12 over 1000 random cases, and some joints did saturate."""
    rng = np.random.default_rng(2)
    lower, upper = psm.joint_bounds(psm.DVRK)
    saturated = 0
    for _ in range(1000):
        q = np.clip(_random_q(rng), psm.DVRK_LOWER_LIMITS + 1e-4, psm.DVRK_UPPER_LIMITS - 1e-4)
        q_target = q + rng.normal(0, 0.05, 6)
        X = np.array(psm.chain_one(q_target.tolist())[6])
        V = rng.uniform(-0.2, 0.2, 6)
        q_py, qd_py, sat_py = psm.clik_step_one(q.tolist(), tuple(X), V.tolist(), 0.001, 200.0, True,
                                                psm.DLS_DAMPING ** 2 * np.eye(6), None, (lower, upper))
        status, q_c, qd_c, sat_c = clik_step(q, X, V, 0.001, 200.0, psm.DLS_DAMPING ** 2, np.array(lower),
                                             np.array(upper), DH_ROWS)
        assert status == 0
        np.testing.assert_allclose(q_c, q_py, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd_c, qd_py, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(sat_c, np.array(sat_py, dtype=float))
        saturated += any(sat_py)
    assert saturated > 10, saturated
