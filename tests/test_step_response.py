"""Eq. (22) on the simulated MTM: the step-response tool and its closed-form reference."""

import json

import numpy as np
import pytest

from drake_suture.cli import main
from drake_suture.haptics import (analytic_step_response, handle_displacement, run_step_response,
                                  second_order_step, simulate_mtm_loop)
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose_and_jacobian
from drake_suture.systems.mtm_impedance import ImpedanceGains


def _rk4_step_response(t_end, m, d, k, h=1e-4):
    """Independent truth: RK4 integration of m ÿ + d ẏ + k y = k from rest."""
    def f(x):
        return np.array([x[1], (k - d * x[1] - k * x[0]) / m])

    x, out = np.zeros(2), [0.0]
    for _ in range(int(round(t_end / h))):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x[0])
    return np.array(out)


@pytest.mark.parametrize("m, d, k", [(1.5, 20.0, 100.0), (1.0, 20.0, 100.0), (1.5, 40.0, 100.0), (2.0, 1.0, 50.0)])
def test_closed_form_matches_an_ode_integration(m, d, k):
    t = np.linspace(0.0, 1.0, 10001)
    np.testing.assert_allclose(second_order_step(t, m, d, k), _rk4_step_response(1.0, m, d, k), atol=1e-10)


def test_analytic_response_settles_at_the_stiffness_offset():
    w = np.array([2.0, -1.0, 0.5, 0.1, 0.0, -0.2])
    np.testing.assert_allclose(analytic_step_response(20.0, w)[...], w / 100.0, atol=1e-12)


def test_2N_step_follows_eq22(tmp_path):
    summary = run_step_response([2.0, 0.0, 0.0], None, tmp_path)
    assert summary["max_deviation_ratio"] < 0.05
    np.testing.assert_allclose(summary["expected_offset"], [0.02, 0, 0, 0, 0, 0])
    final, expected = np.array(summary["final_offset"]), np.array(summary["expected_offset"])
    assert np.linalg.norm(final - expected) < 0.02 * np.linalg.norm(expected)
    assert not summary["torque_saturated"]
    on_disk = json.loads((tmp_path / "step_response.json").read_text())
    assert {"max_deviation_ratio", "final_offset", "expected_offset"} <= set(on_disk)
    assert on_disk["max_deviation_ratio"] == summary["max_deviation_ratio"]
    assert (tmp_path / "step_response.png").stat().st_size > 20_000


#: Combined steps (3 N with 0.02-0.05 N·m unless noted) the dVRK's motors can render; the rotation ratios
#: measured without -> with the hold compensation (tests below) in the comments.
COMBINED_STEPS = [
    ([0.0, 3.0, 0.0], [0.0, -0.02, 0.0]),      # the sweep's former worst: 5.76 % -> 2.26 %
    ([0.0, 3.0, 0.0], [0.0, 0.0, -0.02]),      # worst after the fix: 5.73 % -> 2.32 %
    ([0.073, 2.986, 0.281], [-0.0096, -0.0057, -0.0166]),  # random direction: 5.75 % -> 2.30 %
    ([1.095, 2.772, -0.342], [0.0175, -0.0085, 0.0045]),   # random direction: 5.54 % -> 2.24 %
    ([0.0, -3.0, 0.0], [0.0, -0.02, 0.0]),     # 5.65 % -> 2.19 %
    ([0.0, 1.5, -1.0], [0.02, 0.0, 0.0]),      # 28 % with the law's M alone, not M + h B: 2.9 % -> 1.1 %
    ([2.0, 0.0, 0.0], [0.0, 0.03, 0.0]),       # a push along x with a wrist torque
    ([0.0, 3.0, 0.0], [0.0, 0.0, -0.05]),
]


@pytest.mark.parametrize("force, torque", COMBINED_STEPS)
def test_combined_force_and_torque_steps_follow_eq22(tmp_path, force, torque):
    """Combined steps up to 3 N and 0.05 N·m that the dVRK's motors can hold: both parts within 5 %
    (measured: rotation <= 2.4 %, translation 0.13 %)."""
    summary = run_step_response(force, torque, tmp_path, duration=1.0, plot=False)
    assert not summary["torque_saturated"]
    assert summary["translation_deviation_ratio"] < 0.003
    assert summary["rotation_deviation_ratio"] < 0.05


def test_the_hold_is_what_the_compensation_removes():
    """The mechanism: a torque held for 5 ms cannot follow the law's torque as it changes over the hold
    (the wrist's counter-rotation against the arm's translation, its damping), which leaves a first-moment
    position error each hold. The same loop without the hold compensation deviates 5.8 % on the rotation
    (> 5 %); with it 2.3 % (< 3 %), and on a 1 ms controller (no hold to speak of) < 1 %."""
    w = np.array([0.0, 3.0, 0.0, 0.0, -0.02, 0.0])
    ratios = {}
    for name, kwargs in (("off", dict(hold_compensation=False)), ("on", {}), ("1ms", dict(period=0.001))):
        sim = simulate_mtm_loop(w, duration=1.0, **kwargs)
        delta = handle_displacement(sim["q"], sim["X_desired"])
        analytic = analytic_step_response(sim["t"], w)
        err = np.linalg.norm(delta[:, 3:] - analytic[:, 3:], axis=1).max()
        ratios[name] = err / np.linalg.norm(analytic[:, 3:], axis=1).max()
    assert ratios["off"] > 0.05  # measured 5.8 %
    assert ratios["on"] < 0.03  # measured 2.3 %
    assert ratios["1ms"] < 0.01


def test_without_the_implicit_damping_term_the_rotation_falls_short(tmp_path):
    """The implicit damping: the discrete plant realizes (M + h B)⁻¹ M q̈. The same loop with the law's h set
    to 0 (as if the plant were continuous; the hold compensation's discrete model then off too) deviates on
    the rotation by 19 % (> 10 %); with h = 1 ms, < 5 %."""
    w = np.array([0.0, 1.5, -1.0, 0.02, 0.0, 0.0])
    ratios = {}
    for h in (0.0, 0.001):
        sim = simulate_mtm_loop(w, duration=1.0, plant_time_step=h, prediction_horizon=0.002)
        delta = handle_displacement(sim["q"], sim["X_desired"])
        analytic = analytic_step_response(sim["t"], w)
        err = np.linalg.norm(delta[:, 3:] - analytic[:, 3:], axis=1).max()
        ratios[h] = err / np.linalg.norm(analytic[:, 3:], axis=1).max()
    assert ratios[0.0] > 0.1
    assert ratios[0.001] < 0.05


def test_a_roll_torque_beyond_the_roll_motor_is_flagged(tmp_path):
    """0.05 N·m about the handle's roll axis needs more than the MTM roll motor's 0.0229 N·m to hold
    statically ((Jᵀ w)_7, from the kinematics): the step saturates and the tool says so."""
    w = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])
    _, J = mtm_handle_pose_and_jacobian(MTM_HOME)
    assert abs((J.T @ w)[6]) > 0.0229
    summary = run_step_response(w[:3], w[3:], tmp_path, duration=1.0, plot=False)
    assert summary["torque_saturated"]
    assert summary["final_offset_relative_error"] > 0.5


def test_step_on_the_observer_estimate_stays_within_10_percent(tmp_path):
    """Stated looser bound with the estimate (K_o = 200 /s): the hand's push acts on the arm's real
    inertia (0.37-0.95 kg) until the estimate catches up (about 5 ms), so the handle starts faster."""
    summary = run_step_response([2.0, 0.0, 0.0], None, tmp_path, use_observer=True, plot=False)
    assert summary["wrench_source"] == "observer"
    assert summary["max_deviation_ratio"] < 0.10
    final, expected = np.array(summary["final_offset"]), np.array(summary["expected_offset"])
    assert np.linalg.norm(final - expected) < 0.02 * np.linalg.norm(expected)


def test_gains_other_than_table_I_are_rendered_too(tmp_path):
    gains = ImpedanceGains(M_d=1.0, K_p=200.0, K_d=40.0)
    summary = run_step_response([0.0, 0.0, -3.0], None, tmp_path, gains=gains, duration=1.5, plot=False)
    assert summary["max_deviation_ratio"] < 0.05
    np.testing.assert_allclose(summary["expected_offset"][2], -3.0 / 200.0)


def test_cli_step_response_and_bad_input(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["step-response", "--force", "0", "2", "0", "--torque", "0", "0", "0.05",
                 "--out", str(out), "--duration", "1.2"]) == 0
    summary = json.loads((out / "step_response.json").read_text())
    assert summary["max_deviation_ratio"] < 0.05
    assert (out / "step_response.png").exists()
    assert main(["step-response", "--force", "1", "0", "0", "--out", str(out), "--duration", "0.5"]) == 2
    assert "duration must lie in [1, 20] s (at least the 1 s deviation window); got 0.5" in capsys.readouterr().err
    assert main(["step-response", "--force", "1", "nan", "0", "--out", str(out)]) == 2
    assert "force must contain only finite numbers" in capsys.readouterr().err
    assert main(["step-response", "--force", "0", "0", "0", "--out", str(out)]) == 2
    assert "nonzero wrench" in capsys.readouterr().err
