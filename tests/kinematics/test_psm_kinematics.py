"""PSM kinematics in NumPy against the MultibodyPlant model and finite differences."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_suture.kinematics import psm
from drake_suture.station.arms import add_psm
from drake_suture.kinematics.spatial import paper_jacobian_from_drake, pose_error


def random_q(rng, n, roll_span=np.pi):
    q = rng.uniform(psm.LOWER_LIMITS, psm.UPPER_LIMITS, (n, 6))
    q[:, 3] = rng.uniform(-roll_span, roll_span, n)
    return q


@pytest.fixture(scope="module")
def psm_plant():
    plant = MultibodyPlant(0.0)
    instance = add_psm(plant, RigidTransform([0.1, -0.2, 0.3]))
    plant.Finalize()
    return (plant, instance, plant.CreateDefaultContext(), plant.GetFrameByName("rcm", instance),
            plant.GetFrameByName("tool_tip", instance))


def test_forward_kinematics_matches_plant(psm_plant):
    plant, instance, context, rcm, tip = psm_plant
    q = random_q(np.random.default_rng(0), 150)
    X_np = psm.forward_kinematics(q)
    for k in range(len(q)):
        plant.SetPositions(context, instance, q[k])
        X = plant.CalcRelativeTransform(context, rcm, tip).GetAsMatrix4()
        assert np.max(np.abs(X[:3, 3] - X_np[k, :3, 3])) < 1e-9
        assert np.max(np.abs(X[:3, :3] - X_np[k, :3, :3])) < 1e-9
    # single configuration gives a single pose
    assert psm.forward_kinematics(q[0]).shape == (4, 4)


def test_jacobian_matches_plant_and_finite_differences(psm_plant):
    plant, instance, context, rcm, tip = psm_plant
    q = random_q(np.random.default_rng(1), 40)
    J = psm.jacobian(q)
    v0 = plant.GetJointByName("outer_yaw", instance).velocity_start()
    eps = 1e-6
    for k in range(len(q)):
        plant.SetPositions(context, instance, q[k])
        J_drake = plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, tip, np.zeros(3), rcm, rcm)[:, v0:v0 + 6]
        np.testing.assert_allclose(J[k], paper_jacobian_from_drake(J_drake), atol=1e-12)
        J_fd = np.column_stack([
            pose_error(psm.forward_kinematics(q[k] + eps * e), psm.forward_kinematics(q[k] - eps * e)) / (2 * eps)
            for e in np.eye(6)])
        np.testing.assert_allclose(J[k], J_fd, atol=1e-8)


def test_jacobian_of_offset_frame_matches_finite_differences():
    q = random_q(np.random.default_rng(2), 5)
    p_TF = np.array([0.001, -0.002, 0.0051])
    X_TF = np.eye(4)
    X_TF[:3, 3] = p_TF
    J = psm.jacobian_of_frame(q, p_TF)
    eps = 1e-6
    for k in range(len(q)):
        J_fd = np.column_stack([
            pose_error(psm.forward_kinematics(q[k] + eps * e) @ X_TF, psm.forward_kinematics(q[k] - eps * e) @ X_TF)
            / (2 * eps) for e in np.eye(6)])
        np.testing.assert_allclose(J[k], J_fd, atol=1e-8)


def test_inverse_kinematics_round_trip_including_rolls_beyond_pi():
    rng = np.random.default_rng(3)
    q = random_q(rng, 1500, roll_span=2.5 * np.pi)
    X = psm.forward_kinematics(q)
    # keep configurations away from the RCM and from the degenerate wrist
    far = np.linalg.norm(X[:, :3, 3], axis=1) > 0.01
    q, X = q[far], X[far]
    assert len(q) >= 1000
    assert np.any(np.abs(q[:, 3]) > np.pi)
    q_ik = psm.inverse_kinematics(X, q_near=q)
    np.testing.assert_allclose(q_ik, q, atol=1e-9)


def test_inverse_kinematics_unwraps_roll_near_reference():
    q = np.array([0.2, -0.3, 0.15, 3.0, 0.4, -0.2])
    X = psm.forward_kinematics(q)
    q_ref = q.copy()
    q_ref[3] = 3.0 + 2 * np.pi
    q_ik = psm.inverse_kinematics(X, q_near=q_ref)
    assert q_ik[3] == pytest.approx(3.0 + 2 * np.pi, abs=1e-9)
    # principal value with the default reference (zeros)
    assert psm.inverse_kinematics(X)[3] == pytest.approx(3.0, abs=1e-9)


def test_inverse_kinematics_reports_unreachable_poses():
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.0, -0.0005]  # within 1 mm of the RCM
    with pytest.raises(psm.InverseKinematicsError, match="within 1 mm of the RCM"):
        psm.inverse_kinematics(X)
    sol = psm.inverse_kinematics_with_status(np.stack([X, psm.forward_kinematics(np.array([0, 0, 0.1, 0, 0, 0]))]))
    assert list(sol.reachable) == [False, True]
    # the jaw axis through the RCM: x_T (minus the hinge axis) along the tip position
    X2 = np.eye(4)
    X2[:3, 3] = [0.1, 0.0, 0.0]
    with pytest.raises(psm.InverseKinematicsError, match="passes through the RCM"):
        psm.inverse_kinematics(X2)


@pytest.mark.parametrize("bad, match", [
    (np.zeros(5), r"shape \(6\)"),
    (np.zeros((3, 7)), r"shape \(6\)"),
    (np.array([0, 0, np.nan, 0, 0, 0]), "finite"),
    ("abc", "numeric"),
])
def test_bad_joint_input_raises(bad, match):
    with pytest.raises(ValueError, match=match):
        psm.forward_kinematics(bad)
    with pytest.raises(ValueError, match=match):
        psm.jacobian(bad)


def test_bad_pose_input_raises():
    with pytest.raises(ValueError, match="rigid transforms"):
        psm.inverse_kinematics(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        psm.inverse_kinematics(np.full((4, 4), np.inf))
    with pytest.raises(ValueError, match=r"q_near must have shape"):
        psm.inverse_kinematics(np.stack([np.eye(4)] * 3), q_near=np.zeros((2, 6)))


def test_ik_trajectory_is_continuous_through_the_roll_wrap():
    # A path whose roll crosses +pi: principal values would jump by 2 pi.
    s = np.linspace(0, 1, 200)
    q_path = np.column_stack([0.1 * s, -0.2 + 0.1 * s, 0.12 + 0.02 * s, 2.5 + 1.5 * s, 0.3 * s, -0.2 * s])
    sol = psm.inverse_kinematics_trajectory(psm.forward_kinematics(q_path), q_path[0])
    assert sol.reachable.all()
    np.testing.assert_allclose(sol.q, q_path, atol=1e-9)
    assert sol.q[-1, 3] > np.pi  # not wrapped into [-pi, pi]


def test_clik_tracks_a_reachable_path_and_saturates_at_limits():
    dt = 0.001
    t = np.arange(0, 1, dt)
    q_path = np.column_stack([0.2 * np.sin(t), 0.1 * t, 0.15 + 0.02 * t, 1.0 + 1.5 * t, 0.2 * t, -0.1 * t])
    X = psm.forward_kinematics(q_path)
    V = np.einsum("nij,nj->ni", psm.jacobian(q_path), np.gradient(q_path, dt, axis=0))
    res = psm.clik_track(X, V, dt, q_path[0], gain=100.0)
    assert not res.saturated.any()
    assert np.max(np.abs(res.error[:, :3])) < 1e-5
    np.testing.assert_allclose(res.q, q_path, atol=1e-3)
    # Same path continued beyond the roll limit of +180 deg: joint 4 is held there.
    q_far = q_path.copy()
    q_far[:, 3] = 2.5 + 1.5 * t  # reaches 4.0 rad > pi
    res = psm.clik_track(psm.forward_kinematics(q_far),
                         np.einsum("nij,nj->ni", psm.jacobian(q_far), np.gradient(q_far, dt, axis=0)),
                         dt, q_far[0])
    assert res.saturated[:, 3].any()
    assert np.max(res.q[:, 3]) <= psm.UPPER_LIMITS[3] + 1e-12
    assert np.max(np.abs(res.error)) > 1e-2  # the task error grows once saturated


def test_clik_rejects_unstable_gain():
    X = psm.forward_kinematics(np.array([0, 0, 0.1, 0, 0, 0]))[None]
    with pytest.raises(ValueError, match="gain"):
        psm.clik_track(X, np.zeros((1, 6)), 0.01, np.array([0, 0, 0.1, 0, 0, 0]), gain=500.0)


def test_ik_joint_axes_match_forward_kinematics():
    q = random_q(np.random.default_rng(7), 50)
    # one continuous path through these configurations is not needed: check per sample
    for k in range(len(q)):
        sol = psm.inverse_kinematics_trajectory(psm.forward_kinematics(q[k])[None], q[k], joint_axes=True)
        F = psm.link_frames(q[k])
        np.testing.assert_allclose(sol.axes[0], F[:6, :3, 2], atol=1e-12)
        revolute = ~psm.PRISMATIC
        np.testing.assert_allclose(sol.origins[0][revolute], F[:6, :3, 3][revolute], atol=1e-12)


def test_branch_choice_treats_angles_modulo_two_pi():
    """q5 = +π comes back as −π from atan2: the nearest branch must still be this one."""
    q = np.array([-np.pi / 3, 0.5, 0.0307, 3.0, np.pi, -np.pi / 2])
    X = psm.forward_kinematics(q)
    for q_ik in (psm.inverse_kinematics(X, q_near=q), psm.inverse_kinematics(X[None], q_near=q[None])[0]):
        np.testing.assert_allclose(q_ik[:4], q[:4], atol=1e-9)
        np.testing.assert_allclose(np.cos(q_ik[4:] - q[4:]), 1.0, atol=1e-12)


@pytest.mark.parametrize("q", [
    [-np.pi / 3, np.pi / 2, 0.05, np.pi, -np.pi / 2, -np.pi / 2],  # all at Table II limits
    [0.3, -np.pi / 2, 0.15, 0.2, 0.1, -0.2],
])
def test_ik_at_the_outer_pitch_pole_takes_q1_from_q_near(q):
    # q2 = ±90°: the shaft lies on the outer-yaw axis and the pose leaves q1 free (q1 and
    # q4 turn about the same line); the IK must return q_near's q1 and the q4 that goes with it.
    q = np.array(q)
    X = psm.forward_kinematics(q)
    np.testing.assert_allclose(psm.inverse_kinematics(X, q_near=q), q, atol=1e-12)
    np.testing.assert_allclose(psm.inverse_kinematics(np.stack([X, X]), q_near=np.stack([q, q])),
                               np.stack([q, q]), atol=1e-12)
    # another q1 reference: a different joint solution of the same pose
    q_other = psm.inverse_kinematics(X, q_near=q + [0.5, 0, 0, 0, 0, 0])
    assert q_other[0] == pytest.approx(q[0] + 0.5)
    np.testing.assert_allclose(psm.forward_kinematics(q_other), X, atol=1e-12)
