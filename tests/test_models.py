"""The PSM and MTM MultibodyPlant models."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from drake_suture import model_writer, mtm, psm
from drake_suture.arms import add_mtm, add_psm, models_dir


@pytest.mark.parametrize("name", sorted(model_writer.MODEL_FILES))
def test_committed_models_are_what_the_writer_writes(name):
    assert (models_dir() / name).read_text() == model_writer.MODEL_FILES[name](), (
        f"models/{name} is stale: run python -m drake_suture.model_writer models/")


@pytest.fixture(scope="module")
def arms():
    plant = MultibodyPlant(0.0)
    p = add_psm(plant, RigidTransform([0.0, 0.0, 0.2]))
    m = add_mtm(plant, RigidTransform([0.0, 1.0, 0.0]))
    plant.Finalize()
    return plant, p, m, plant.CreateDefaultContext()


def test_psm_joints_carry_the_papers_limits_and_pd_gains(arms):
    plant, p, _, _ = arms
    for i, name in enumerate(psm.JOINT_NAMES):
        joint = plant.GetJointByName(name, p)
        assert joint.position_lower_limits()[0] == pytest.approx(psm.LOWER_LIMITS[i])
        assert joint.position_upper_limits()[0] == pytest.approx(psm.UPPER_LIMITS[i])
    assert plant.num_actuated_dofs(p) == 6
    for a in plant.GetJointActuatorIndices(p):
        assert plant.get_joint_actuator(a).has_controller()
    for frame in ("rcm", "tool_tip", "gripper", "jaw_tip"):
        assert plant.HasFrameNamed(frame, p)


def test_gripper_frame_is_the_fixed_rotation_of_the_tool_tip(arms):
    plant, p, _, context = arms
    plant.SetPositions(context, p, [0.2, -0.1, 0.12, 0.7, 0.3, -0.4])
    X_TE = plant.CalcRelativeTransform(
        context, plant.GetFrameByName("tool_tip", p), plant.GetFrameByName("gripper", p)).GetAsMatrix4()
    np.testing.assert_allclose(X_TE[:3, :3], model_writer.R_TE, atol=1e-12)
    np.testing.assert_allclose(X_TE[:3, 3], [0, 0, model_writer.GRIPPER_DEPTH], atol=1e-12)


def test_mtm_forward_kinematics_matches_plant(arms):
    plant, _, m, context = arms
    rng = np.random.default_rng(0)
    base, handle = plant.GetFrameByName("mtm_base", m), plant.GetFrameByName("handle", m)
    for _ in range(50):
        q = rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS)
        plant.SetPositions(context, m, q)
        X = plant.CalcRelativeTransform(context, base, handle).GetAsMatrix4()
        np.testing.assert_allclose(X, mtm.forward_kinematics(q), atol=1e-12)


def test_mtm_dynamics_are_real(arms):
    plant, _, m, context = arms
    rng = np.random.default_rng(1)
    v_idx = plant.GetVelocitiesFromArray(m, np.arange(plant.num_velocities()).astype(float)).astype(int)
    for _ in range(50):
        q = rng.uniform(mtm.LOWER_LIMITS, mtm.UPPER_LIMITS)
        plant.SetPositions(context, m, q)
        M = plant.CalcMassMatrix(context)[np.ix_(v_idx, v_idx)]
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        eig = np.linalg.eigvalsh(M)
        assert eig.min() > 1e-5  # includes the reflected rotor inertia (>= 4e-4 per joint)
        tau_g = plant.CalcGravityGeneralizedForces(context)[v_idx]
        assert np.linalg.norm(tau_g[:3]) > 0.5  # N·m: the arm has mass
    assert plant.num_actuated_dofs(m) == 7
    for i, name in enumerate(mtm.JOINT_NAMES):
        joint = plant.GetJointByName(name, m)
        assert joint.position_lower_limits()[0] == pytest.approx(mtm.LOWER_LIMITS[i])
        assert joint.position_upper_limits()[0] == pytest.approx(mtm.UPPER_LIMITS[i])
    masses = [plant.GetBodyByName(f"mtm_link{i}", m).default_mass() for i in range(1, 8)]
    assert masses == list(model_writer.MTM_MASSES)
    assert all(0.02 <= mass <= 1.0 for mass in masses)
