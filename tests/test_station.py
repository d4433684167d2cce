"""The dVRK station: CRTK ports, their sizes and values against the kinematics and the plant."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from drake_suture.kinematics import psm
from drake_suture.station.arms import add_psm
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.station.needle import place_free_needle
from drake_suture.scenario import needle_rest_pose, LoadScenario
from drake_suture.station import BuildDvrkStation, GetPlant
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose


@pytest.fixture(scope="module")
def station():
    scenario = LoadScenario(scenario_name="exp3")
    handles = BuildDvrkStation(scenario)
    handles.diagram.handles = handles  # (for the tests that place the needle)
    return scenario, handles.diagram


def test_crtk_ports_and_sizes(station):
    _, s = station
    inputs = {s.get_input_port(i).get_name(): s.get_input_port(i).size() for i in range(s.num_input_ports())}
    assert inputs == {"psm.servo_jp": 12, "mtm.servo_jf": 7, "mtm.handle_wrench": 6}
    outputs = {s.get_output_port(i).get_name() for i in range(s.num_output_ports())}
    assert {"psm.measured_js", "psm.measured_jf", "psm.measured_cp", "psm.measured_cv", "psm.feedforward_jf", "mtm.measured_js", "mtm.measured_jf",
            "mtm.measured_cp", "mtm.measured_cv", "needle.measured_cp", "body_poses", "query_object"} == outputs


def _fixed_context(s, q_psm, q_mtm):
    context = s.CreateDefaultContext()
    plant = GetPlant(s)
    pc = plant.GetMyContextFromRoot(context)
    plant.SetPositions(pc, plant.GetModelInstanceByName("psm"), q_psm)
    plant.SetPositions(pc, plant.GetModelInstanceByName("mtm"), q_mtm)
    s.GetInputPort("psm.servo_jp").FixValue(context, np.r_[q_psm, np.zeros(6)])
    s.GetInputPort("mtm.servo_jf").FixValue(context, np.zeros(7))
    s.GetInputPort("mtm.handle_wrench").FixValue(context, np.zeros(6))
    return context, plant, pc


def test_measured_poses_match_the_kinematics(station):
    scenario, s = station
    scene = scenario.resolved_scene()
    q_psm = np.array([0.2, -0.3, 0.12, 0.4, 0.2, -0.1])
    q_mtm = MTM_HOME + 0.1
    context, _, _ = _fixed_context(s, q_psm, q_mtm)
    X_WE = s.GetOutputPort("psm.measured_cp").Eval(context).GetAsMatrix4()
    X_expected = scene.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(q_psm) @ scene.X_TE
    np.testing.assert_allclose(X_WE, X_expected, atol=1e-12)
    np.testing.assert_allclose(s.GetOutputPort("mtm.measured_cp").Eval(context).GetAsMatrix4(),
                               mtm_handle_pose(q_mtm, X_W_MTM), atol=1e-12)
    # the gripper's twist against the NumPy Jacobian at the point F_e (RCM frame, rotated to the world)
    plant = GetPlant(s)
    v = np.array([0.3, -0.2, 0.05, 0.7, -0.4, 0.9])
    plant.SetVelocities(plant.GetMyContextFromRoot(context), plant.GetModelInstanceByName("psm"), v)
    R_W0 = scene.X_W_RCM.rotation().matrix()
    V_0 = psm.jacobian_of_frame(q_psm, scene.X_TE[:3, 3]) @ v
    V_W = s.GetOutputPort("psm.measured_cv").Eval(context)
    np.testing.assert_allclose(V_W, np.r_[R_W0 @ V_0[:3], R_W0 @ V_0[3:]], atol=1e-12)
    # the handle's twist against the MTM's own Jacobian (drake_suture.kinematics.mtm, from its DH table)
    from drake_suture.kinematics import mtm
    from drake_suture.kinematics.spatial import pose12
    v_m = np.array([0.2, -0.1, 0.3, 0.5, -0.4, 0.6, 1.0])
    plant.SetVelocities(plant.GetMyContextFromRoot(context), plant.GetModelInstanceByName("mtm"), v_m)
    J_m = np.array(mtm.jacobian_columns(mtm.chain(q_mtm.tolist(), pose12(X_W_MTM.GetAsMatrix4())))).T
    np.testing.assert_allclose(s.GetOutputPort("mtm.measured_cv").Eval(context), J_m @ v_m, atol=1e-12)
    plant = GetPlant(s)
    pc = plant.GetMyContextFromRoot(context)
    place_free_needle(pc, s.handles.needle, needle_rest_pose(scene))
    np.testing.assert_allclose(s.GetOutputPort("needle.measured_cp").Eval(context).GetAsMatrix4(),
                               needle_rest_pose(scene).GetAsMatrix4(), atol=1e-12)


def test_psm_gravity_feedforward_is_the_psm_models_gravity(station):
    scenario, s = station
    q_psm = np.array([-0.4, 0.5, 0.15, -1.0, 0.3, 0.6])
    context, _, _ = _fixed_context(s, q_psm, MTM_HOME)
    gravity = s.GetSubsystemByName("psm_gravity")
    tau = gravity.get_output_port().Eval(gravity.GetMyContextFromRoot(context))
    alone = MultibodyPlant(0.0)
    add_psm(alone, scenario.resolved_scene().X_W_RCM)
    alone.Finalize()
    c = alone.CreateDefaultContext()
    alone.SetPositions(c, q_psm)
    np.testing.assert_allclose(tau, -alone.CalcGravityGeneralizedForces(c), rtol=1e-12, atol=1e-12)
    assert np.abs(tau).max() > 1e-3  # gravity loads the arm: the check is not on zeros


def test_handle_wrench_accelerates_the_handle_as_the_plant_predicts(station):
    _, s = station
    context, plant, pc = _fixed_context(s, np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0]), MTM_HOME)
    mtm = plant.GetModelInstanceByName("mtm")
    v_idx = plant.GetVelocitiesFromArray(mtm, np.arange(plant.num_velocities(), dtype=float)).astype(int)
    handle = plant.GetFrameByName("handle", mtm)
    # independent truth: with gravity held, a force f at the handle accelerates it by J M⁻¹ Jᵀ f
    M = plant.CalcMassMatrix(pc)[np.ix_(v_idx, v_idx)]
    from pydrake.multibody.tree import JacobianWrtVariable
    J = plant.CalcJacobianTranslationalVelocity(pc, JacobianWrtVariable.kV, handle, [0, 0, 0],
                                                plant.world_frame(), plant.world_frame())[:, v_idx]
    f = np.array([2.0, 0.0, 0.0])
    a = J @ np.linalg.solve(M, J.T @ f)
    X0 = np.array(s.GetOutputPort("mtm.measured_cp").Eval(context).translation())
    s.GetInputPort("mtm.servo_jf").FixValue(context, -plant.CalcGravityGeneralizedForces(pc)[v_idx])
    s.GetInputPort("mtm.handle_wrench").FixValue(context, np.r_[f, 0.0, 0.0, 0.0])
    T = 0.004
    Simulator(s, context).AdvanceTo(T)
    dp = s.GetOutputPort("mtm.measured_cp").Eval(context).translation() - X0
    # the discrete plant's first steps: p moves by a h² (1 + 2 + 3 + 4) = 10 a h² (to the joint damping)
    np.testing.assert_allclose(dp, 10 * a * 0.001**2, rtol=0.1, atol=1e-3 * np.linalg.norm(a) * 1e-5)
    with pytest.raises(Exception, match="mtm.handle_wrench is not finite"):
        s.GetInputPort("mtm.handle_wrench").FixValue(context, [np.nan, 0, 0, 0, 0, 0])
        Simulator(s, context).AdvanceTo(T + 0.001)
