"""PSM following at 1 ms: MTM -> forward map -> closed-form IK -> the PSM's joint PD, with saturation."""

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_suture.kinematics import mtm, psm
from drake_suture.station.arms import add_psm
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import pose_error
from drake_suture.station import X_W_MTM, plant_config
from drake_suture.systems.gravity import GravityCompensation
from drake_suture.systems.mapping import MTM_HOME, forward_map, mtm_handle_pose
from drake_suture.systems.psm_follower import PsmFollower

# A fixed scene for these tests (independent of the shipped presets' RCM pose): the
# RCM above the experiment-1 stitch, shaft across the stitch plane; the MTM's home
# then maps onto the PSM with the roll at about +55 deg, so a 3.4 rad wrist turn
# carries it past +180 deg.
SCENE = LoadScenario(scenario_name="exp1").scene
SCENE.rcm_position = [0.03, 0.07, -0.055]
SCENE.rcm_rpy_deg = [90.0, 24.0, 180.0]


def _target_tool_tip(q_mtm):
    """The tool-tip pose in the RCM frame the MTM configuration commands (independent of the follower)."""
    X_WE = forward_map(X_W_MTM.GetAsMatrix4() @ mtm.forward_kinematics(q_mtm))
    return SCENE.tool_tip_pose_in_rcm(X_WE)


def _run(mtm_path: PiecewisePolynomial, duration: float):
    q_start = psm.inverse_kinematics(_target_tool_tip(mtm_path.value(0.0).ravel()))
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(plant_config(), builder)
    arm = add_psm(plant, SCENE.X_W_RCM)
    plant.Finalize()
    gravity = builder.AddSystem(GravityCompensation(plant, arm))
    builder.Connect(plant.get_state_output_port(arm), gravity.get_input_port())
    builder.Connect(gravity.get_output_port(), plant.get_actuation_input_port(arm))
    follower = builder.AddSystem(PsmFollower(SCENE, q_initial=q_start))
    builder.Connect(follower.GetOutputPort("psm_desired_state"), plant.get_desired_state_input_port(arm))
    source = builder.AddSystem(TrajectorySource(mtm_path, output_derivative_order=1))
    builder.Connect(source.get_output_port(), follower.GetInputPort("mtm_state"))
    logs = {name: LogVectorOutput(port, builder, 0.001) for name, port in (
        ("psm", plant.get_state_output_port(arm)), ("mtm", source.get_output_port()),
        ("sat", follower.GetOutputPort("saturated")), ("cmd", follower.GetOutputPort("psm_desired_state")))}
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), arm, q_start)
    Simulator(diagram, context).AdvanceTo(duration)
    out = {name: log.FindLog(context).data().T for name, log in logs.items()}
    out["t"] = logs["psm"].FindLog(context).sample_times()
    return out


def test_ports_and_validation():
    follower = PsmFollower(SCENE)
    assert follower.GetInputPort("mtm_state").size() == 14
    assert follower.GetOutputPort("psm_desired_state").size() == 12
    assert follower.GetOutputPort("saturated").size() == 6
    assert follower.GetOutputPort("ik_unreachable").size() == 1
    with pytest.raises(ValueError, match="q_initial must have shape"):
        PsmFollower(SCENE, q_initial=np.zeros(5))
    with pytest.raises(ValueError, match="period must be > 0"):
        PsmFollower(SCENE, period=0.0)


def test_tool_tip_target_matches_the_scene_conversion():
    follower = PsmFollower(SCENE)
    q = MTM_HOME + 0.05
    X, _ = follower.tool_tip_target(q, np.zeros(7))
    np.testing.assert_allclose(X, _target_tool_tip(q), atol=1e-12)
    # The gripper frame lands where the forward map puts it.
    X_WE = SCENE.X_W_RCM.GetAsMatrix4() @ X @ SCENE.X_TE
    np.testing.assert_allclose(X_WE, forward_map(mtm_handle_pose(q)), atol=1e-12)


def test_psm_tool_tip_tracks_a_moving_mtm_within_1mm():
    rates = np.array([0.1, -0.1, 0.1, 0.2, 0.2, -0.2, 0.4])  # rad/s: a steady motion of the hand
    T = 1.0
    path = PiecewisePolynomial.FirstOrderHold([0.0, T], np.column_stack([MTM_HOME, MTM_HOME + rates * T]))
    out = _run(path, T)
    q_psm, x_mtm, t = out["psm"][:, :6], out["mtm"], out["t"]
    tip_speed = []
    err_p, err_r = [], []
    for k in range(len(t)):
        X_target = _target_tool_tip(x_mtm[k, :7])
        e = pose_error(X_target, psm.forward_kinematics(q_psm[k]))
        err_p.append(np.linalg.norm(e[:3]))
        err_r.append(np.linalg.norm(e[3:]))
        tip_speed.append(X_target[:3, 3])
    steady = t >= 0.05
    assert np.max(np.array(err_p)[steady]) < 1e-3
    assert np.max(np.array(err_r)[steady]) < 5e-3
    moved = np.linalg.norm(tip_speed[-1] - tip_speed[0])
    assert moved > 0.03  # the tool tip travelled several cm
    assert not np.any(out["sat"])


def test_roll_beyond_its_limit_saturates_and_flags_without_wrapping():
    """The MTM's wrist platform turns 3.4 rad: the PSM roll (joint 4) would pass +180 deg."""
    T = 1.2
    q_end = MTM_HOME.copy()
    q_end[3] += 3.4
    path = PiecewisePolynomial.FirstOrderHold([0.0, T], np.column_stack([MTM_HOME, q_end]))
    # The unconstrained IK, followed continuously, goes past the limit.
    X_end = _target_tool_tip(q_end)
    q_free = psm.inverse_kinematics_trajectory(
        np.array([_target_tool_tip(MTM_HOME + (q_end - MTM_HOME) * s) for s in np.linspace(0, 1, 200)]),
        psm.inverse_kinematics(_target_tool_tip(MTM_HOME))).q
    assert q_free[-1, 3] > np.pi + 0.2
    np.testing.assert_allclose(psm.forward_kinematics(q_free[-1]), X_end, atol=1e-9)
    out = _run(path, T)
    q4 = out["psm"][:, 3]
    sat = out["sat"]
    assert q4.min() > -0.1  # never wrapped to -180 deg
    assert abs(q4[-1] - np.pi) < 2e-3  # held at the +180 deg limit by the joint PD
    np.testing.assert_array_equal(sat[-1], [0, 0, 0, 1, 0, 0])
    np.testing.assert_allclose(out["cmd"][-1, 3], np.pi, atol=1e-15)
    first = np.argmax(sat[:, 3] > 0)
    assert first > 0 and np.all(sat[first:, 3] == 1.0) and not np.any(sat[:first])
