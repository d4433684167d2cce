"""Generalized-momentum observer of the hand's wrench on the MTM."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_suture.haptics import simulate_mtm_loop
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose_and_jacobian
from drake_suture.systems.observer import ForceObserver


def test_ports_and_gain_validation(mtm_plant):
    plant, instance = mtm_plant
    obs = ForceObserver(plant, instance)
    assert obs.GetInputPort("mtm_state").size() == 14
    assert obs.GetInputPort("mtm_torque").size() == 7
    assert obs.GetOutputPort("human_wrench_estimate").size() == 6
    assert obs.GetOutputPort("external_torque_estimate").size() == 7
    with pytest.raises(ValueError, match=r"gain must satisfy 0 < gain\*period < 2"):
        ForceObserver(plant, instance, gain=2500.0, period=0.001)
    with pytest.raises(ValueError, match="period must be > 0"):
        ForceObserver(plant, instance, period=-1.0)


def test_kinetic_energy_gradient_matches_finite_differences(mtm_plant):
    """∂T/∂q = Ṁq̇ − Cq̇ (the observer's model term) against the gradient of ½ q̇ᵀ M(q) q̇."""
    plant, instance = mtm_plant
    obs = ForceObserver(plant, instance)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q = MTM_HOME + rng.uniform(-0.3, 0.3, 7)
    v = rng.uniform(-1.0, 1.0, 7)

    def kinetic(qq):
        plant.SetPositions(ctx, instance, qq)
        return 0.5 * v @ plant.CalcMassMatrix(ctx) @ v

    h = 1e-6
    grad = np.array([(kinetic(q + h * e) - kinetic(q - h * e)) / (2 * h) for e in np.eye(7)])
    _, _, dT_dq, _ = obs.momentum_terms(q, v)
    np.testing.assert_allclose(dT_dq, grad, atol=1e-8)


def test_residual_is_the_discrete_first_order_filter_of_the_external_torque(mtm_plant):
    """Arm at rest, torques that hold it against gravity and a wrench: r_k = τ_ext (1 − (1 − K h)^k)."""
    plant, instance = mtm_plant
    K, h = 200.0, 0.001
    obs = ForceObserver(plant, instance, gain=K, period=h)
    context = obs.CreateDefaultContext()
    q = MTM_HOME + 0.1
    w = np.array([1.0, -2.0, 0.5, 0.05, 0.02, -0.03])
    pctx = plant.CreateDefaultContext()
    plant.SetPositions(pctx, instance, q)
    tau_g = plant.CalcGravityGeneralizedForces(pctx)
    _, J = mtm_handle_pose_and_jacobian(q)
    tau_ext = J.T @ w
    # The momentum stays zero: the arm is at rest, so u + τ_g = −τ_ext by the observer's model.
    obs.GetInputPort("mtm_state").FixValue(context, np.r_[q, np.zeros(7)])
    obs.GetInputPort("mtm_torque").FixValue(context, -tau_g - tau_ext)
    simulator = Simulator(obs, context)
    for k in (1, 5, 20, 100):
        simulator.AdvanceTo(k * h)
        r = obs.GetOutputPort("external_torque_estimate").Eval(context)
        # AdvanceTo(k h) has run the updates at 0, h, .., (k − 1) h (r_0 = 0): the state holds r_{k−1}.
        np.testing.assert_allclose(r, tau_ext * (1 - (1 - K * h) ** (k - 1)), atol=1e-12)
    np.testing.assert_allclose(obs.GetOutputPort("human_wrench_estimate").Eval(context),
                               w * (1 - (1 - K * h) ** 99), atol=1e-12)


def test_estimate_converges_to_a_constant_applied_wrench_within_5_percent():
    """Closed loop on the estimate, under a constant push and twist; the arm moves while it converges.

    The twist is within the MTM's wrist motors (its roll-axis part 0.011 N·m of the roll's 0.0229 N·m):
    measured after 0.1 s, the whole estimate within 0.34 % and its torque part within 0.09 %."""
    w = np.array([2.0, -1.0, 1.5, 0.02, 0.0, -0.02])
    sim = simulate_mtm_loop(w, duration=1.0, use_observer=True)
    assert not np.any(sim["saturated"])
    t, w_hat = sim["t"], sim["wrench_estimate"]
    late = t >= 0.1
    rel = np.linalg.norm(w_hat[late] - w, axis=1) / np.linalg.norm(w)
    assert rel.max() < 0.05
    rel_torque = np.linalg.norm(w_hat[late, 3:] - w[3:], axis=1) / np.linalg.norm(w[3:])
    assert rel_torque.max() < 0.01
    assert np.linalg.norm(w_hat[-1] - w) / np.linalg.norm(w) < 1e-3
    moving = np.abs(sim["v"][late]).max()
    assert moving > 0.05  # the estimate holds while the arm moves (not only at rest)
