"""The MTM impedance controller (eqs. 20-22): one sample against the plant's own dynamics, and closed loops."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import DiscreteContactApproximation, MultibodyPlant
from pydrake.systems.analysis import Simulator

from drake_suture.station.arms import add_mtm, add_psm
from drake_suture.haptics import handle_displacement, simulate_mtm_loop
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import (
    homogeneous, rotation_exp, rotation_log, so3_left_jacobian, so3_left_jacobian_inverse,
    so3_left_jacobian_inverse_rate,
)
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.systems.human import handle_spatial_force
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose, mtm_handle_pose_and_jacobian
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController
from drake_suture.systems.observer import ForceObserver


def _mtm_plant(time_step, lagged: bool = False):
    plant = MultibodyPlant(time_step)
    if lagged:
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kLagged)  # the simulated plant's
    instance = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    return plant, instance


def _driven(plant, instance, q, v, u, w_h):
    """A Context of ``plant`` at ``(q, v)`` with the MTM actuated by ``u`` and the hand's wrench ``w_h``."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, instance, q)
    plant.SetVelocities(ctx, instance, v)
    plant.get_actuation_input_port(instance).FixValue(ctx, u)
    force = handle_spatial_force(plant, plant.GetFrameByName("handle", instance), w_h)
    plant.get_applied_spatial_force_input_port().FixValue(ctx, AbstractValue.Make([force]))
    return ctx


@pytest.fixture(scope="module")
def discrete():
    return _mtm_plant(0.001)


@pytest.fixture(scope="module")
def continuous():
    return _mtm_plant(0.0)


def test_ports_defaults_and_validation(discrete):
    plant, instance = discrete
    ctrl = MtmImpedanceController(plant, instance)
    sizes = {ctrl.get_input_port(i).get_name(): ctrl.get_input_port(i).size() for i in range(ctrl.num_input_ports())}
    assert sizes == {"mtm_state": 14, "handle_pose_desired": 0, "human_wrench": 6, "operator_present": 1}
    outs = {ctrl.get_output_port(i).get_name(): ctrl.get_output_port(i).size() for i in range(ctrl.num_output_ports())}
    assert outs == {"mtm_torque": 7, "rendered_wrench": 6, "torque_saturated": 7, "input_fault": 1,
                    "mtm_torque_demand": 7}
    g = ctrl.gains  # Table I
    np.testing.assert_array_equal(g.M_d, 1.5)
    np.testing.assert_array_equal(g.K_p, 100.0)
    np.testing.assert_array_equal(g.K_d, 20.0)
    assert ctrl.period == 0.005
    with pytest.raises(ValueError, match="K_p must be > 0"):
        ImpedanceGains(K_p=[100, 100, 100, 100, 100, -1])
    with pytest.raises(ValueError, match="M_d must be a scalar or the 6 diagonal"):
        ImpedanceGains(M_d=[1.0, 2.0])
    with pytest.raises(ValueError, match="null_space_damping must be >= 0"):
        ImpedanceGains(null_space_damping=-1.0)
    with pytest.raises(ValueError, match="period must be > 0"):
        MtmImpedanceController(plant, instance, period=0.0)
    with pytest.raises(ValueError, match="prediction_horizon must lie in"):
        MtmImpedanceController(plant, instance, prediction_horizon=0.01)
    with pytest.raises(ValueError, match="plant_time_step must lie in"):
        MtmImpedanceController(plant, instance, plant_time_step=-0.001)
    with pytest.raises(ValueError, match="plant_time_step must contain only finite"):
        MtmImpedanceController(plant, instance, plant_time_step=float("nan"))


def _chart(q, R_d):
    """Pose coordinates x = [p; log(R R_dᵀ)] from the NumPy FK (independent of the controller)."""
    X = mtm_handle_pose(q)
    return np.r_[X[:3, 3], rotation_log(X[:3, :3] @ R_d.T)]


def test_one_sample_renders_eq22_on_the_plant_dynamics(discrete, continuous):
    """u from the law, applied to the continuous plant's forward dynamics, gives M_d ẍ = K_p x̃ + K_d x̃̇ + w_A."""
    plant, instance = discrete
    cplant, cinstance = continuous
    rng = np.random.default_rng(11)
    q = MTM_HOME + rng.uniform(-0.2, 0.2, 7)
    v = rng.uniform(-0.5, 0.5, 7)
    X_d = mtm_handle_pose(q) @ homogeneous(rotation_exp([0.01, -0.015, 0.005]), [0.01, -0.02, 0.015])
    w_h = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-0.02, 0.02, 3)]
    # rotational gains at the scenario's 0.1 m lever arm: the dVRK's wrist motors (<= 0.097 N·m) can render them
    g = ImpedanceGains(M_d=[1.5, 1.2, 1.8, 0.015, 0.014, 0.016], K_p=[100, 80, 120, 1.0, 0.9, 1.1],
                       K_d=[20, 20, 20, 0.2, 0.2, 0.2])
    qdd = {}
    for damping in (20.0, 0.0):
        # plant_time_step = 0: the law for a continuous plant (no implicit-damping term).
        ctrl = MtmImpedanceController(plant, instance, g if damping else ImpedanceGains(
            g.M_d, g.K_p, g.K_d, null_space_damping=0.0), prediction_horizon=0.0, plant_time_step=0.0)
        u, w_rendered, sat = ctrl.compute(q, v, X_d, w_h)
        assert not np.any(sat)
        # The plant's own forward dynamics (masses, rotor inertias, joint damping, gravity).
        ctx = _driven(cplant, cinstance, q, v, u, w_h)
        qdd[damping] = cplant.EvalTimeDerivatives(ctx).get_vector().CopyToVector()[7:]
    R_d = X_d[:3, :3]
    h = 1e-4

    def x_at(tau, a):
        return _chart(q + v * tau + 0.5 * a * tau**2, R_d)

    for damping, a in qdd.items():
        x0 = x_at(0.0, a)
        xdot = (x_at(h, a) - x_at(-h, a)) / (2 * h)
        xddot = (x_at(h, a) - 2 * x0 + x_at(-h, a)) / h**2
        # The chart's wrench w_A = T⁻ᵀ w with T from finite differences of the chart (ṙ = G ω).
        G = np.column_stack([(rotation_log(rotation_exp(e * 1e-7) @ mtm_handle_pose(q)[:3, :3] @ R_d.T)
                              - rotation_log(rotation_exp(-e * 1e-7) @ mtm_handle_pose(q)[:3, :3] @ R_d.T)) / 2e-7
                             for e in np.eye(3)])
        w_A = np.r_[w_h[:3], np.linalg.solve(G.T, w_h[3:])]
        x_err = np.r_[X_d[:3, 3], 0, 0, 0] - x0
        np.testing.assert_allclose(g.M_d * xddot, g.K_p * x_err - g.K_d * xdot + w_A, atol=2e-5)
    # The null-space damping changes the joint motion, not the task.
    assert np.linalg.norm(qdd[20.0] - qdd[0.0]) > 1e-3
    # Static part of the rendered wrench with Table I's isotropic gains: K_p x̃ (at v = 0).
    ctrl = MtmImpedanceController(plant, instance, prediction_horizon=0.0, plant_time_step=0.0)
    _, w_rendered, _ = ctrl.compute(q, np.zeros(7), X_d, w_h)
    x_err = np.r_[X_d[:3, 3] - mtm_handle_pose(q)[:3, 3], -_chart(q, R_d)[3:]]
    np.testing.assert_allclose(w_rendered, 100.0 * x_err, atol=1e-12)


def test_one_discrete_plant_step_realizes_the_commanded_acceleration(discrete):
    """Drake's discrete plant applies the joint damping implicitly: with (M + h B) in the law, one 1 ms
    step gives (v⁺ − v)/h = q̈_cmd to 1e-4 of it; with M alone (h = 0) the wrist falls short by h B / M."""
    plant, instance = _mtm_plant(0.001, lagged=True)
    rng = np.random.default_rng(5)
    q = MTM_HOME + rng.uniform(-0.2, 0.2, 7)
    v = rng.uniform(-0.5, 0.5, 7)
    X_d = mtm_handle_pose(q) @ homogeneous(rotation_exp([0.02, -0.01, 0.03]), [0.005, -0.004, 0.003])
    w_h = np.r_[0.5, -0.3, 0.2, 0.01, 0.0, -0.01]
    realized = {}
    for h in (0.001, 0.0):
        ctrl = MtmImpedanceController(plant, instance, prediction_horizon=0.0, plant_time_step=h)
        qdd = ctrl.compute(q, v, X_d, w_h, return_acceleration=True)
        u, _, sat = ctrl.compute(q, v, X_d, w_h)
        assert not np.any(sat)
        ctx = _driven(plant, instance, q, v, u, w_h)
        Simulator(plant, ctx).AdvanceTo(0.001)  # one plant step
        realized[h] = ((plant.GetVelocities(ctx, instance) - v) / 0.001, qdd)
    a, qdd = realized[0.001]
    np.testing.assert_allclose(a, qdd, atol=1e-4 * np.abs(qdd).max())
    a0, qdd0 = realized[0.0]
    # without the term the wrist (4-7) falls short by about h B_j / M_jj of its acceleration
    assert np.abs(a0 - qdd0).max() > 100 * np.abs(a - qdd).max()


def test_the_hold_model_is_the_discrete_plant(discrete):
    """The hold compensation predicts the velocity after the 5 ms hold with the plant's own step (implicit
    damping, the rest explicit): against Drake's discrete plant over 5 steps under a held torque, to 1e-9."""
    plant, instance = _mtm_plant(0.001, lagged=True)
    rng = np.random.default_rng(7)
    q = MTM_HOME + rng.uniform(-0.2, 0.2, 7)
    v = rng.uniform(-0.5, 0.5, 7)
    w_h = np.r_[1.0, -2.0, 0.5, 0.01, -0.02, 0.005]
    ctrl = MtmImpedanceController(plant, instance)
    u, _, _ = ctrl.compute(q, v, mtm_handle_pose(q), w_h)
    ctx = _driven(plant, instance, q, v, u, w_h)
    simulator = Simulator(plant, ctx)
    for k in range(1, 6):  # five plant steps (stepping to k ms avoids a rounding-skipped step)
        simulator.AdvanceTo(k * 0.001 - 1e-7)
    v_drake = plant.GetVelocities(ctx, instance)
    np.testing.assert_allclose(ctrl._discrete_hold(q, v, u, w_h, 5), v_drake, rtol=0, atol=1e-9)


def test_effort_limits_clip_and_flag(discrete):
    plant, instance = discrete
    ctrl = MtmImpedanceController(plant, instance, prediction_horizon=0.0, hold_compensation=False)
    context = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("mtm_state").FixValue(context, np.r_[MTM_HOME, np.zeros(7)])
    ctrl.GetInputPort("handle_pose_desired").FixValue(context, RigidTransform(mtm_handle_pose(MTM_HOME)))
    w_h = np.array([0.0, 0.0, -8.0, 0.05, 0.0, 0.0])  # cancelling it needs -J^T w_h, beyond the dVRK's efforts
    ctrl.GetInputPort("human_wrench").FixValue(context, w_h)
    Simulator(ctrl, context).Initialize()  # the initialization event computes the first command
    u = ctrl.GetOutputPort("mtm_torque").Eval(context)
    sat = ctrl.GetOutputPort("torque_saturated").Eval(context)
    effort = np.array([plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices(instance)])
    raw, _, _ = ctrl.compute(MTM_HOME, np.zeros(7), mtm_handle_pose(MTM_HOME), w_h, clip=False)
    over = np.abs(raw) > effort
    assert np.any(over) and not np.all(over)
    np.testing.assert_array_equal(sat, over.astype(float))
    np.testing.assert_allclose(u, np.clip(raw, -effort, effort), atol=1e-12)
    assert np.all(np.abs(u) <= effort)
    # the demand output is the law before the clip; the limits are the dVRK's (model table)
    np.testing.assert_allclose(ctrl.GetOutputPort("mtm_torque_demand").Eval(context), raw, atol=1e-12)
    np.testing.assert_array_equal(ctrl.effort_limits, [1.86, 3.22, 1.96, 0.309, 0.097, 0.097, 0.0229])


def test_finite_torques_at_singularity_and_half_turn(discrete):
    plant, instance = discrete
    ctrl = MtmImpedanceController(plant, instance)
    q = MTM_HOME.copy()

    def sigma(q3):
        q[2] = q3
        return np.linalg.svd(mtm_handle_pose_and_jacobian(q)[1][:3, :3], compute_uv=False).min()

    lo, hi = 0.9, 1.2  # the elbow singularity (wrist centre on the shoulder line), outside q3's limits
    for _ in range(80):  # ternary search for the minimum of the smallest singular value
        a, b = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        lo, hi = (lo, b) if sigma(a) < sigma(b) else (a, hi)
    q[2] = 0.5 * (lo + hi)
    X = mtm_handle_pose(q)
    assert np.linalg.svd(mtm_handle_pose_and_jacobian(q)[1][:3, :3], compute_uv=False).min() < 1e-9
    X_d = X @ homogeneous(rotation_exp([np.pi, 0.0, 0.0]), [0.01, 0.0, 0.0])  # a half turn away
    u, w, _ = ctrl.compute(q, np.full(7, 0.1), X_d, np.ones(6))
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(w))


def test_converges_from_2cm_and_0p1rad_offset():
    X0 = mtm_handle_pose(MTM_HOME)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    X_d = homogeneous(rotation_exp(0.1 * axis) @ X0[:3, :3], X0[:3, 3] + 0.02 * np.array([0.6, 0.0, -0.8]))
    sim = simulate_mtm_loop(duration=2.0, X_desired=X_d)
    err = handle_displacement(sim["q"], X_d)
    assert np.linalg.norm(err[0, :3]) == pytest.approx(0.02, rel=1e-9)
    assert np.linalg.norm(err[0, 3:]) == pytest.approx(0.1, rel=1e-9)
    assert np.linalg.norm(err[-1, :3]) < 0.5e-3
    assert np.linalg.norm(err[-1, 3:]) < 5e-3
    assert not np.any(sim["saturated"])


def test_null_space_self_motion_is_damped_and_does_not_drift():
    """Task held, no human: a 0.3 rad/s kick along the self-motion; the platform joint must not drift.

    Stated bound: |Δq4| < 0.03 rad over 10 s (the kick alone, undamped, would move it 3 rad).
    """
    _, J = mtm_handle_pose_and_jacobian(MTM_HOME)
    null = np.linalg.svd(J)[2][-1]
    v0 = 0.3 * null / np.abs(null[3])
    sim = simulate_mtm_loop(duration=10.0, v0=v0)
    drift = np.abs(sim["q"][:, 3] - MTM_HOME[3])
    assert drift.max() < 0.03
    assert np.abs(sim["v"][-1]).max() < 1e-6
    err = handle_displacement(sim["q"], sim["X_desired"])
    assert np.abs(err).max() < 1e-3  # the task barely notices the self-motion
    # Without the damping the self-motion keeps going (the law compensates the joint friction B).
    free = simulate_mtm_loop(duration=0.5, v0=v0, gains=ImpedanceGains(null_space_damping=0.0))
    assert np.abs(free["q"][-1, 3] - MTM_HOME[3]) > 0.1


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.03, 0.07, 1.0, 3.0])
def test_so3_helpers_against_drake_and_finite_differences(angle):
    """exp, the left Jacobian (ω = J_l(r) ṙ), its inverse and the inverse's rate (used by J_A, J̇_A)."""
    rng = np.random.default_rng(int(angle * 1000) + 1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r, r_dot = angle * axis, rng.normal(size=3)
    np.testing.assert_allclose(rotation_exp(r), RotationMatrix(AngleAxis(angle, axis)).matrix(), atol=1e-15)
    h = 1e-6
    W = (rotation_exp(r + h * r_dot) - rotation_exp(r - h * r_dot)) / (2 * h) @ rotation_exp(r).T
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(so3_left_jacobian(r) @ r_dot, omega, atol=1e-9)
    np.testing.assert_allclose(so3_left_jacobian_inverse(r) @ so3_left_jacobian(r), np.eye(3), atol=1e-14)
    G_dot = (so3_left_jacobian_inverse(r + h * r_dot) - so3_left_jacobian_inverse(r - h * r_dot)) / (2 * h)
    np.testing.assert_allclose(so3_left_jacobian_inverse_rate(r, r_dot), G_dot, atol=1e-8)


def test_controller_on_the_full_plant_matches_the_mtm_only_plant(discrete):
    """Only the MTM's state is set in the scratch context: a plant that also holds the PSM changes nothing."""
    full = MultibodyPlant(0.001)
    add_psm(full, LoadScenario(scenario_name="exp1").scene.X_W_RCM)
    mtm_full = add_mtm(full, X_W_MTM)
    full.Finalize()
    plant, instance = discrete
    rng = np.random.default_rng(2)
    q, v = MTM_HOME + rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.3, 0.3, 7)
    X_d = mtm_handle_pose(MTM_HOME)
    w_h = rng.uniform(-1, 1, 6)
    a = MtmImpedanceController(full, mtm_full).compute(q, v, X_d, w_h)
    b = MtmImpedanceController(plant, instance).compute(q, v, X_d, w_h)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, atol=1e-12)
    terms_full = ForceObserver(full, mtm_full).momentum_terms(q, v)
    for x, y in zip(terms_full, ForceObserver(plant, instance).momentum_terms(q, v)):
        np.testing.assert_allclose(x, y, atol=1e-10)
