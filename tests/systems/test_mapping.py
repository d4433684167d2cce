"""Master–slave mapping (eq. 18), its inverse, the MTM kinematics and the MTM home configuration."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from drake_suture.kinematics import mtm
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import homogeneous, paper_jacobian_from_drake, pose_error, rotation_exp, rotation_log
from drake_suture.systems.mapping import (
    MTM_HOME, NOMINAL_GRIPPER_POSE, MappingParameters, MasterSlaveMapping, default_mapping, forward_map,
    forward_map_twist, inverse_map, mtm_handle_pose, mtm_handle_pose_and_jacobian, mtm_home_configuration,
)


def _random_rotation(rng):
    q = rng.normal(size=4)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()


def _random_poses(rng, n):
    R = np.array([_random_rotation(rng) for _ in range(n)])
    return homogeneous(R, rng.uniform(-1.0, 1.0, (n, 3)))


def test_forward_map_is_the_exact_inverse_of_eq18():
    rng = np.random.default_rng(4)
    X = _random_poses(rng, 200)
    for params in (default_mapping(), MappingParameters(R_c=_random_rotation(rng), x_c=[0.1, -0.4, 0.9], scale=0.2)):
        np.testing.assert_allclose(forward_map(inverse_map(X, params), params), X, atol=1e-12, rtol=0)
        np.testing.assert_allclose(inverse_map(forward_map(X, params), params), X, atol=1e-12, rtol=0)
        # RigidTransform in, RigidTransform out.
        X_rt = RigidTransform(X[0])
        back = forward_map(inverse_map(X_rt, params), params)
        assert isinstance(back, RigidTransform)
        np.testing.assert_allclose(back.GetAsMatrix4(), X[0], atol=1e-12)


def test_inverse_map_is_eq18():
    rng = np.random.default_rng(5)
    R_c, x_c, scale = _random_rotation(rng), np.array([0.3, 0.2, -0.1]), 0.25
    params = MappingParameters(R_c=R_c, x_c=x_c, scale=scale)
    X_g = _random_poses(rng, 1)[0]
    X_m = inverse_map(X_g, params)
    np.testing.assert_allclose(X_m[:3, 3], R_c @ X_g[:3, 3] / scale + x_c, atol=1e-15)
    np.testing.assert_allclose(X_m[:3, :3], R_c @ X_g[:3, :3], atol=1e-15)


def test_twist_map_matches_finite_differences_of_forward_map():
    rng = np.random.default_rng(6)
    params = MappingParameters(R_c=_random_rotation(rng), x_c=[0.0, 1.0, 0.0], scale=0.2)
    X0 = _random_poses(rng, 1)[0]
    V = rng.normal(size=6)  # [v; w] of the handle in the world

    def handle(t):
        return homogeneous(rotation_exp(V[3:] * t) @ X0[:3, :3], X0[:3, 3] + V[:3] * t)

    h = 1e-6
    Xp, Xm = forward_map(handle(h), params), forward_map(handle(-h), params)
    v_fd = (Xp[:3, 3] - Xm[:3, 3]) / (2 * h)
    w_fd = rotation_log(Xp[:3, :3] @ Xm[:3, :3].T) / (2 * h)
    np.testing.assert_allclose(forward_map_twist(V, params), np.r_[v_fd, w_fd], atol=1e-8)


def test_mapping_system_ports_match_the_functions():
    system = MasterSlaveMapping()
    context = system.CreateDefaultContext()
    X_g = RigidTransform(NOMINAL_GRIPPER_POSE)
    X_h = RigidTransform(mtm_handle_pose(MTM_HOME + 0.1))
    system.GetInputPort("grasp_pose_desired").FixValue(context, X_g)
    system.GetInputPort("handle_pose").FixValue(context, X_h)
    out = system.GetOutputPort("handle_pose_desired").Eval(context)
    np.testing.assert_allclose(out.GetAsMatrix4(), inverse_map(X_g).GetAsMatrix4(), atol=1e-15)
    out = system.GetOutputPort("gripper_pose").Eval(context)
    np.testing.assert_allclose(out.GetAsMatrix4(), forward_map(X_h).GetAsMatrix4(), atol=1e-15)


def test_bad_mapping_parameters_raise():
    with pytest.raises(ValueError, match="scale must be > 0"):
        MappingParameters(scale=0.0)
    with pytest.raises(ValueError, match="R_c must be a rotation matrix"):
        MappingParameters(R_c=np.diag([1.0, 1.0, -1.0]), x_c=np.zeros(3))
    with pytest.raises(ValueError, match="x_c must be a 3-vector"):
        MappingParameters(R_c=np.eye(3), x_c=np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        MappingParameters(R_c=np.eye(3), x_c=[0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="X_WG must be"):
        inverse_map(np.eye(3))


def test_mtm_numpy_kinematics_match_the_plant(mtm_plant):
    plant, instance = mtm_plant
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName("handle", instance)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS)
        plant.SetPositions(context, instance, q)
        X, J = mtm_handle_pose_and_jacobian(q)
        np.testing.assert_allclose(X, frame.CalcPoseInWorld(context).GetAsMatrix4(), atol=1e-12)
        J_plant = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), plant.world_frame(), plant.world_frame()))
        np.testing.assert_allclose(J, J_plant, atol=1e-12)


def test_home_configuration_is_within_limits_and_well_conditioned(mtm_plant):
    q = mtm_home_configuration()
    span = mtm.UPPER_LIMITS - mtm.LOWER_LIMITS
    margin = np.minimum(q - mtm.LOWER_LIMITS, mtm.UPPER_LIMITS - q) / span
    assert margin.min() >= 0.30  # every joint at least 30 % of its range from a limit
    _, J = mtm_handle_pose_and_jacobian(q)
    # The handle (wrist centre) position depends on q1..q3 only: J = [[Jp, 0], [Jo, Jw]].
    np.testing.assert_allclose(J[:3, 3:], 0.0, atol=1e-15)
    sigma_p = np.linalg.svd(J[:3, :3], compute_uv=False).min()
    for dq3 in (-0.1, -0.03, 0.03, 0.1):  # the elbow sits at the best-conditioned angle
        q_alt = q.copy()
        q_alt[2] += dq3
        assert np.linalg.svd(mtm_handle_pose_and_jacobian(q_alt)[1][:3, :3], compute_uv=False).min() < sigma_p
    assert sigma_p > 0.19
    # Wrist: axes orthonormal but for the redundant parallel pair -> singular values (sqrt 2, 1, 1).
    np.testing.assert_allclose(np.linalg.svd(J[3:, 3:], compute_uv=False), [np.sqrt(2), 1.0, 1.0], atol=1e-12)
    # Gravity load at home inside the dVRK's effort limits (read from the plant): 0.56 and 0.52 of
    # joints 2 and 3's maxima with the counterbalanced upper arm and forearm (the wrist's weight).
    plant, instance = mtm_plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instance, q)
    tau_g = plant.CalcGravityGeneralizedForces(context)
    effort = np.array([plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices(instance)])
    assert np.all(np.abs(tau_g) < 0.6 * effort)


def test_default_mapping_puts_the_experiment1_needle_region_in_the_mtm_workspace():
    np.testing.assert_allclose(inverse_map(NOMINAL_GRIPPER_POSE), mtm_handle_pose(MTM_HOME), atol=1e-12)
    stitch = LoadScenario(scenario_name="exp1").scene.stitch_geometry()
    # The nominal pose is the experiment-1 grasp z = [0.15, 0] at the stitch start.
    X_exp1 = stitch.grasp_pose(0.0, np.array([0.15, 0.0]))
    assert np.abs(pose_error(X_exp1, NOMINAL_GRIPPER_POSE)).max() < 1e-3
    # Grasps around it (n up to 0.45, alpha +-0.5 rad) map to MTM poses the arm reaches
    # far from its limits and as well conditioned as at home (numerical IK from home).
    _, J_home = mtm_handle_pose_and_jacobian(MTM_HOME)
    sigma_home = np.linalg.svd(J_home, compute_uv=False).min()
    span = mtm.UPPER_LIMITS - mtm.LOWER_LIMITS
    for n in (0.0, 0.15, 0.3, 0.45):
        for alpha in (-0.5, 0.0, 0.5):
            X_m = inverse_map(stitch.grasp_pose(0.0, np.array([n, alpha])))
            q = MTM_HOME.copy()
            for _ in range(100):
                X, J = mtm_handle_pose_and_jacobian(q)
                e = pose_error(X_m, X)
                if np.abs(e).max() < 1e-12:
                    break
                q = q + J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(6), e)
            assert np.abs(pose_error(X_m, mtm_handle_pose(q))).max() < 1e-10
            margin = np.minimum(q - mtm.LOWER_LIMITS, mtm.UPPER_LIMITS - q) / span
            assert margin.min() > 0.2, (n, alpha, q)
            assert np.linalg.svd(mtm_handle_pose_and_jacobian(q)[1], compute_uv=False).min() > 0.95 * sigma_home


def test_batched_forward_map_is_the_single_pose_map_and_inverts_eq18_exactly():
    """forward_map / forward_map_twist over a batch equal MappingParameters.forward_one pose by pose
    (the follower's 1 ms path), and forward_one undoes inverse_map (eq. 18) to 1e-12."""
    from drake_suture.kinematics.spatial import matrix_of_pose12, pose12, rotation_exp

    rng = np.random.default_rng(7)
    params = MappingParameters(scale=0.4)
    X = np.array([np.block([[rotation_exp(rng.normal(size=3)), rng.normal(size=(3, 1)) * 0.1],
                            [np.zeros((1, 3)), np.ones((1, 1))]]) for _ in range(5)])
    V = rng.normal(size=(5, 6))
    batch, twists = forward_map(X, params), forward_map_twist(V, params)
    for k in range(5):
        X_WE, V_WE = params.forward_one(pose12(X[k]), tuple(V[k]))
        np.testing.assert_array_equal(batch[k], matrix_of_pose12(X_WE))
        np.testing.assert_allclose(V_WE, twists[k], rtol=0, atol=0)
        # independent truth: eq. 18 inverted by hand
        np.testing.assert_allclose(matrix_of_pose12(X_WE)[:3, :3], params.R_c.T @ X[k, :3, :3], atol=1e-15)
        np.testing.assert_allclose(matrix_of_pose12(X_WE)[:3, 3], 0.4 * params.R_c.T @ (X[k, :3, 3] - params.x_c),
                                   atol=1e-15)
        np.testing.assert_allclose(V_WE, np.r_[0.4 * params.R_c.T @ V[k, :3], params.R_c.T @ V[k, 3:]], atol=1e-15)
        back = inverse_map(matrix_of_pose12(X_WE), params)
        np.testing.assert_allclose(back, X[k], atol=1e-12)
