"""The simulated operator: parameters, its wrench on the plant, and the closed loop with the MTM."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, LogVectorOutput

from drake_suture.station.arms import add_mtm
from drake_suture.kinematics.spatial import homogeneous, rotation_exp, rotation_log
from drake_suture.station import X_W_MTM, plant_config
from drake_suture.scenario import OperatorConfig
from drake_suture.kinematics.profiles import minimum_jerk
from drake_suture.systems.human import GraspGoal, HumanOperator, handle_spatial_force
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose, mtm_handle_pose_and_jacobian
from drake_suture.systems.mtm_impedance import MtmImpedanceController

X0 = mtm_handle_pose(MTM_HOME)


def hand_config(**fields) -> OperatorConfig:
    """A validated OperatorConfig: a hand with the given fields, holding still from t = 0 by
    default (no compliance, a 1 s reach starting at once)."""
    return OperatorConfig(**({"reach_duration": 1.0, "compliance": 0.0, "start_time": 0.0} | fields)).validate()


@pytest.mark.parametrize("fields, message", [
    ({"compliance": 1.5}, r"operator.compliance must lie in \[0, 1\]"),
    ({"compliance": -0.1}, r"operator.compliance must lie in \[0, 1\]"),
    ({"stiffness": [300.0, 0.0]}, r"operator.stiffness.*rotational.* must lie in \(0, 20\]"),
    ({"stiffness": 300.0}, r"operator.stiffness must be"),
    ({"damping": [-1.0, 0.1]}, r"operator.damping.*translational.* must lie in \[0, 100\]"),
    ({"integral_gain": [1.0, np.nan]}, r"operator.integral_gain"),
    ({"reach_duration": 0.0}, r"operator.reach_duration must lie in \[0.1, 10\]"),
    ({"start_time": -1.0}, r"operator.start_time must lie in \[0, 10\]"),
    ({"tremor_amplitude": -1.0}, r"operator.tremor_amplitude must lie in \[0, 10\]"),
    ({"tremor_band": [12.0, 8.0]}, r"operator.tremor_band must be \[low, high\] with low <= high"),
    ({"seed": -3}, r"operator.seed must be an integer >= 0"),
])
def test_bad_hand_parameters_raise_naming_them(fields, message):
    with pytest.raises(ValueError, match=message):
        hand_config(**fields)


def test_bad_system_arguments_raise_naming_them(mtm_plant):
    plant, instance = mtm_plant
    with pytest.raises(ValueError, match=r"target_pose must be a pydrake RigidTransform"):
        HumanOperator(plant, instance, np.eye(4), hand_config())
    with pytest.raises(ValueError, match=r"operator must be an OperatorConfig"):
        HumanOperator(plant, instance, RigidTransform(X0), {"stiffness": [300.0, 1.0]})
    # its own compliance override is checked here (the config's bounds, with the scenario)
    for bad in (5.0, float("nan")):
        with pytest.raises(ValueError, match=r"compliance must be a number in \[0, 1\]|compliance must lie in"):
            HumanOperator(plant, instance, RigidTransform(X0), hand_config(), compliance=bad)
    with pytest.raises(ValueError, match=r"goal must be a GraspGoal or None"):
        HumanOperator(plant, instance, RigidTransform(X0), hand_config(), goal=(0.1, 0.0))
    with pytest.raises(ValueError, match=r"goal.yield_time must be > 0"):
        HumanOperator(plant, instance, RigidTransform(X0), hand_config(), goal=_line_goal(yield_time=0.0))


def test_minimum_jerk_profile():
    s, ds = minimum_jerk(np.array([0.0, 1.0, -1.0, 2.0]))
    np.testing.assert_allclose(s, [0, 1, 0, 1])
    np.testing.assert_allclose(ds, [0, 0, 0, 0])
    tau = np.linspace(0.05, 0.95, 19)
    h = 1e-6
    np.testing.assert_allclose(minimum_jerk(tau)[1], (minimum_jerk(tau + h)[0] - minimum_jerk(tau - h)[0]) / (2 * h),
                               atol=1e-8)
    assert minimum_jerk(0.5)[0] == pytest.approx(0.5)


def test_reference_reach_and_wrench_at_a_fixed_state(mtm_plant):
    plant, instance = mtm_plant
    goal = homogeneous(rotation_exp([0.0, 0.0, 0.3]) @ X0[:3, :3], X0[:3, 3] + [0.02, -0.01, 0.03])
    hand = HumanOperator(plant, instance, RigidTransform(goal), hand_config(reach_duration=0.5, start_time=0.1))
    # Reference: starts at the start pose, ends at the goal, twist = d/dt of the pose.
    X_ref, V_ref = hand.reference(0.1, X0)
    np.testing.assert_allclose(X_ref, X0, atol=1e-15)
    np.testing.assert_allclose(hand.reference(0.6, X0)[0], goal, atol=1e-12)
    t, h = 0.3, 1e-6
    Xp, Xm = hand.reference(t + h, X0)[0], hand.reference(t - h, X0)[0]
    V_fd = np.r_[(Xp[:3, 3] - Xm[:3, 3]) / (2 * h), rotation_log(Xp[:3, :3] @ Xm[:3, :3].T) / (2 * h)]
    np.testing.assert_allclose(hand.reference(t, X0)[1], V_fd, atol=1e-7)
    # Wrench at rest at the start pose after the reach: K_h (goal − start) (c = 0, persistence z = 0).
    context = hand.CreateDefaultContext()
    hand.GetInputPort("mtm_state").FixValue(context, np.r_[MTM_HOME, np.zeros(7)])
    Simulator(hand, context).Initialize()  # captures the start pose
    context.SetTime(1.0)
    w = hand.GetOutputPort("applied_wrench").Eval(context)
    np.testing.assert_allclose(w, np.r_[300.0 * np.array([0.02, -0.01, 0.03]), 1.0 * np.array([0.0, 0.0, 0.3])],
                               atol=1e-12)
    forces = hand.GetOutputPort("applied_spatial_force").Eval(context)
    assert len(forces) == 1
    assert forces[0].body_index == plant.GetBodyByName("mtm_link7", instance).index()
    np.testing.assert_allclose(forces[0].F_Bq_W.translational(), w[:3])
    np.testing.assert_allclose(forces[0].F_Bq_W.rotational(), w[3:])


def test_spatial_force_is_the_wrench_at_the_handle():
    """The plant's response to the ExternallyAppliedSpatialForce equals that to J_mᵀ w (no torque shortcut)."""
    plant = MultibodyPlant(0.0)
    instance = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    q = MTM_HOME + 0.2
    w = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.05])
    accel = []
    for mode in ("spatial", "generalized"):
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, instance, q)
        plant.get_actuation_input_port(instance).FixValue(ctx, np.zeros(7))
        if mode == "spatial":
            F = handle_spatial_force(plant, plant.GetFrameByName("handle", instance), w)
            plant.get_applied_spatial_force_input_port().FixValue(ctx, AbstractValue.Make([F]))
        else:
            plant.get_applied_generalized_force_input_port().FixValue(ctx, mtm_handle_pose_and_jacobian(q)[1].T @ w)
        accel.append(plant.EvalTimeDerivatives(ctx).get_vector().CopyToVector()[7:])
    np.testing.assert_allclose(accel[0], accel[1], rtol=1e-10, atol=1e-10)


def _line_goal(yield_time=0.3) -> GraspGoal:
    """A goal whose "needle" is the segment from X_OWN (n = 0) to X_GUIDANCE (n = 1): grasp n puts
    the handle at the fraction n of the way (the same orientation)."""
    def handle_pose_of(z, X_WN, X_err):
        return homogeneous(X_OWN[:3, :3], X_OWN[:3, 3] + z[0] * (X_GUIDANCE[:3, 3] - X_OWN[:3, 3]))
    return GraspGoal(intended=(0.0, 0.0), handle_pose_of=handle_pose_of, needle_pose=np.eye(4), yield_time=yield_time)


def _closed_loop(compliance, X_operator, X_guidance, duration=3.0, goal=None):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(plant_config(), builder)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    ctrl = builder.AddSystem(MtmImpedanceController(plant, mtm))
    hand = builder.AddSystem(HumanOperator(plant, mtm, RigidTransform(X_operator),
                                           hand_config(compliance=compliance, reach_duration=0.8), goal=goal))
    if goal is not None:  # the cue points at grasp [1, 0] (X_GUIDANCE), fully rendered
        cue = builder.AddSystem(ConstantVectorSource([1.0, 0.0]))
        builder.Connect(cue.get_output_port(), hand.GetInputPort("cue_grasp"))
        strength = builder.AddSystem(ConstantVectorSource([1.0]))
        builder.Connect(strength.get_output_port(), hand.GetInputPort("cue_strength"))
    goal_log = LogVectorOutput(hand.GetOutputPort("goal_grasp"), builder, 0.005)
    builder.Connect(plant.get_state_output_port(mtm), ctrl.GetInputPort("mtm_state"))
    builder.Connect(plant.get_state_output_port(mtm), hand.GetInputPort("mtm_state"))
    builder.Connect(ctrl.GetOutputPort("mtm_torque"), plant.get_actuation_input_port(mtm))
    builder.Connect(hand.GetOutputPort("applied_wrench"), ctrl.GetInputPort("human_wrench"))
    builder.Connect(hand.GetOutputPort("applied_spatial_force"), plant.get_applied_spatial_force_input_port())
    guidance = builder.AddSystem(ConstantValueSource(Value(RigidTransform(X_guidance))))
    builder.Connect(guidance.get_output_port(), ctrl.GetInputPort("handle_pose_desired"))
    felt = LogVectorOutput(ctrl.GetOutputPort("rendered_wrench"), builder, 0.001)
    applied = LogVectorOutput(hand.GetOutputPort("applied_wrench"), builder, 0.001)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), mtm, MTM_HOME)
    Simulator(diagram, context).AdvanceTo(duration)
    q = plant.GetPositions(plant.GetMyContextFromRoot(context), mtm)
    return (mtm_handle_pose(q), felt.FindLog(context).data()[:, -1], applied.FindLog(context).data()[:, -1],
            goal_log.FindLog(context))


X_GUIDANCE = homogeneous(X0[:3, :3], X0[:3, 3] + [0.02, 0.0, -0.01])
X_OWN = homogeneous(X0[:3, :3], X0[:3, 3] + [0.0, 0.03, 0.0])


def _pose_errors(X, X_target):
    return np.linalg.norm(X[:3, 3] - X_target[:3, 3]), np.linalg.norm(rotation_log(X[:3, :3] @ X_target[:3, :3].T))


def test_fully_yielding_operator_settles_at_the_guidance_target():
    X, felt, _, _ = _closed_loop(1.0, X_OWN, X_GUIDANCE, goal=_line_goal())
    dp, dr = _pose_errors(X, X_GUIDANCE)
    assert dp < 0.5e-3 and dr < 5e-3
    assert np.linalg.norm(felt[:3]) < 0.05  # nothing left to feel


def test_operator_ignoring_cues_settles_at_its_own_target_feeling_the_impedance_force():
    X, felt, applied, _ = _closed_loop(0.0, X_OWN, X_GUIDANCE, goal=_line_goal())
    dp, dr = _pose_errors(X, X_OWN)
    assert dp < 0.5e-3 and dr < 5e-3
    impedance_force = 100.0 * (X_GUIDANCE[:3, 3] - X[:3, 3])  # K_p x̃ there (Table I)
    np.testing.assert_allclose(felt[:3], impedance_force, rtol=0.02, atol=0.02)
    np.testing.assert_allclose(felt[:3], 100.0 * (X_GUIDANCE[:3, 3] - X_OWN[:3, 3]), rtol=0.02, atol=0.05)
    np.testing.assert_allclose(applied[:3], -felt[:3], rtol=0.02, atol=0.02)  # the operator holds against it


def test_intermediate_compliance_settles_on_the_needle_at_the_fraction_c():
    """The goal moves along the "needle" to ζ = c (1 − e^{−t/τ_y}) of the way; the persistent hand
    takes the handle there against the rendered impedance (which pulls to X_GUIDANCE)."""
    c = 0.5
    X, _, _, log = _closed_loop(c, X_OWN, X_GUIDANCE, goal=_line_goal())
    np.testing.assert_allclose(X[:3, 3], X_OWN[:3, 3] + c * (X_GUIDANCE[:3, 3] - X_OWN[:3, 3]), atol=0.2e-3)
    t, (n, alpha, zeta) = log.sample_times(), log.data()
    # the update's closed form: ζ(t_k) = c (1 − e^{−t_k/τ_y}) (the log samples before the update at t_k)
    np.testing.assert_allclose(zeta, c * (1 - np.exp(-t / 0.3)), atol=1e-12)
    np.testing.assert_allclose(n, zeta, atol=1e-12)  # z_goal = z_i + ζ (z_cue − z_i), z_i = 0, z_cue = [1, 0]
    np.testing.assert_array_equal(alpha, 0.0)


def test_without_goal_the_compliance_moves_nothing():
    """The fixed target_pose: a fully compliant hand without a GraspGoal still settles at its target."""
    X, _, _, log = _closed_loop(1.0, X_OWN, X_GUIDANCE)
    dp, dr = _pose_errors(X, X_OWN)
    assert dp < 0.5e-3 and dr < 5e-3
    assert np.all(log.data()[2] == 0.0)


def test_tremor_is_seeded_deterministic_and_bounded(mtm_plant):
    plant, instance = mtm_plant
    def make(seed):
        return HumanOperator(plant, instance, RigidTransform(X0), hand_config(tremor_amplitude=0.5, seed=seed))

    a, b, c = make(1), make(1), make(2)
    t = np.linspace(0.0, 2.0, 2001)
    fa = np.array([a.tremor(tk) for tk in t])
    np.testing.assert_array_equal(fa, np.array([b.tremor(tk) for tk in t]))
    assert np.abs(fa - np.array([c.tremor(tk) for tk in t])).max() > 0.05
    assert np.linalg.norm(fa, axis=1).max() <= 0.5
    spectrum = np.abs(np.fft.rfft(fa[:-1, 0]))
    freqs = np.fft.rfftfreq(2000, d=0.001)
    assert 8.0 <= freqs[np.argmax(spectrum)] <= 12.0
    assert np.all(HumanOperator(plant, instance, RigidTransform(X0), hand_config()).tremor(0.37) == 0.0)
