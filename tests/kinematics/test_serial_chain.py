"""The MTM's compiled serial-chain model against the MultibodyPlant it was read from."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.kinematics.serial_chain import SerialChain, serial_chain_or_none
from drake_suture.kinematics.spatial import paper_from_drake, paper_jacobian_from_drake
from drake_suture.station.arms import add_mtm, add_psm


def _plant_terms(plant, instance, q, v):
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, instance, np.r_[q, v])
    frame, W = plant.GetFrameByName("handle", instance), plant.world_frame()
    idx = plant.GetVelocitiesFromArray(instance, np.arange(plant.num_velocities())).astype(int)
    J = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, np.zeros(3),
                                                                    W, W))[:, idx]
    Jdv = paper_from_drake(plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, frame, np.zeros(3), W,
                                                             W).get_coeffs())
    return (frame.CalcPoseInWorld(ctx).GetAsMatrix4(), J, Jdv, plant.CalcMassMatrix(ctx)[np.ix_(idx, idx)],
            plant.CalcBiasTerm(ctx)[idx], plant.CalcGravityGeneralizedForces(ctx)[idx])


@pytest.mark.parametrize("with_psm", [False, True])
def test_the_chain_gives_the_plants_pose_jacobians_mass_matrix_bias_and_gravity(with_psm):
    """At 20 random states (joints over ±2.5 rad, speeds ±4 rad/s), on the MTM alone and on a
    plant holding a PSM before it, with the base turned and moved: X, J, J̇q̇, M (reflected
    rotor inertias included), Cq̇ and τ_g equal the plant's to 1e-12 of their size."""
    plant = MultibodyPlant(0.0)
    if with_psm:
        add_psm(plant, RigidTransform([0.3, 0.0, 0.2]))
    X_base = RigidTransform(RollPitchYaw(0.3, -0.2, 0.9), [0.1, -0.4, 0.7]) if with_psm else X_W_MTM
    mtm = add_mtm(plant, X_base)
    plant.Finalize()
    chain = SerialChain(plant, mtm, "handle")
    assert chain.num_joints == 7
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v = rng.uniform(-2.5, 2.5, 7), rng.uniform(-4.0, 4.0, 7)
        expected = _plant_terms(plant, mtm, q, v)
        got = chain.terms(q, v)
        for name, a, b in zip(("X", "J", "Jdv", "M", "Cv", "tau_g"), expected, got):
            assert b.shape == a.shape, name
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1e-3), (name, a, b)
        np.testing.assert_array_equal(chain.mass_matrix(q), got[3])
        X, J, Jdv, M, Cv, tau_g = chain.terms(q, v, forces=False)
        assert Cv is None and tau_g is None
        np.testing.assert_array_equal(M, got[3])


def test_the_mass_matrix_carries_the_rotors_reflected_inertia():
    """The rotors' reflected inertia (rotor inertia · gear ratio², 1e-6 · 50² = 2.5e-3 kg·m² on joint
    1) is in M's diagonal: with it removed from the packed parameters, M's diagonal drops by it."""
    plant = MultibodyPlant(0.0)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    chain = SerialChain(plant, mtm, "handle")
    q = np.full(7, 0.2)
    M = chain.mass_matrix(q)
    reflected = np.array([plant.get_joint_actuator(a).default_reflected_inertia()
                          for a in plant.GetJointActuatorIndices(mtm)])
    assert reflected[0] == pytest.approx(1e-6 * 50**2)
    chain._P[27 + 40::41] = 0.0  # (the per-joint reflected inertia entries)
    np.testing.assert_allclose(M - chain.mass_matrix(q), np.diag(reflected), rtol=0, atol=1e-15)


def test_an_arm_that_is_not_a_revolute_chain_has_no_compiled_model():
    """The PSM's insertion joint is prismatic: no chain (its users evaluate the plant instead)."""
    plant = MultibodyPlant(0.0)
    psm = add_psm(plant, RigidTransform())
    plant.Finalize()
    assert serial_chain_or_none(plant, psm, "tool_tip") is None
    with pytest.raises(ValueError, match="outer_insertion.*prismatic"):
        SerialChain(plant, psm, "tool_tip")
