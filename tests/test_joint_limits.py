"""PSM joint-limit sets (paper Table II / dVRK hardware) and the stitch against the dVRK's
velocity limits: the plant, the grasp cost, the saturations, the summary."""

import re

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import LogVectorOutput
from pydrake.systems.framework import DiagramBuilder

from drake_suture.kinematics import grasp, psm
from drake_suture.results.metrics import limit_summary
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.kinematics.profiles import TimeLaw
from drake_suture.run import run_scenario
from drake_suture.diagram import MakeSutureDiagram
from drake_suture.scenario import LoadScenario, SutureScenario
from drake_suture.station import X_W_MTM
from drake_suture.systems.mapping import MTM_HOME, MappingParameters, mtm_handle_pose
from drake_suture.systems.grasp_optimizer import GraspOptimizer
from drake_suture.systems.psm_follower import PsmFollower
from drake_suture.systems.stitch import PLANNED_SPEED_FRACTION, StitchExecutor


# --- the sets -------------------------------------------------------------------------

def test_the_two_sets_hold_table_ii_and_the_dvrk_configuration():
    assert np.array_equal(psm.PAPER.lower, psm.LOWER_LIMITS) and np.array_equal(psm.PAPER.upper, psm.UPPER_LIMITS)
    assert np.rad2deg(psm.PAPER.upper[[0, 1, 3, 4, 5]]) == pytest.approx([60, 90, 180, 90, 90])
    # sawIntuitiveResearchKit kinematic/PSM.json and tool/LARGE_NEEDLE_DRIVER_400006.json
    assert psm.DVRK.upper.tolist() == [1.588, 0.925025, 0.24, 4.53786, 1.39626, 1.39626]
    assert psm.DVRK.lower.tolist() == [-1.588, -0.925025, 0.0, -4.53786, -1.39626, -1.39626]
    assert np.rad2deg(psm.DVRK.upper[[1, 3, 4]]) == pytest.approx([53, 260, 80], abs=0.01)
    assert psm.joint_limit_set("paper") is psm.PAPER and psm.joint_limit_set("dvrk") is psm.DVRK


def test_a_set_is_immutable_and_checked():
    with pytest.raises(ValueError):
        psm.DVRK.lower[0] = 0.0
    with pytest.raises(AttributeError):
        psm.DVRK.name = "x"
    with pytest.raises(ValueError, match="lower < upper"):
        psm.JointLimits("bad", psm.DVRK.upper, psm.DVRK.lower)
    with pytest.raises(ValueError, match="6 entries"):
        psm.JointLimits("bad", [0.0] * 5, [1.0] * 5)
    with pytest.raises(ValueError, match=re.escape("psm_joint_limits must be one of 'paper', 'dvrk'; got 'foo'")):
        psm.joint_limit_set("foo")


def test_excursion_and_margin_against_hand_values():
    q = np.array([[2.0, 0.0, 0.3, 0.0, 0.0, -2.0], [0.0, -1.0, -0.01, 4.6, 0.0, 0.0]])
    assert psm.DVRK.excursion(q) == pytest.approx(np.array(
        [[2.0 - 1.588, 0, 0.06, 0, 0, 2.0 - 1.39626], [0, 1.0 - 0.925025, 0.01, 4.6 - 4.53786, 0, 0]]))
    centre = (psm.DVRK.lower + psm.DVRK.upper) / 2
    assert psm.DVRK.margin_fraction(centre) == pytest.approx(np.full(6, 0.5))
    assert psm.DVRK.excursion(centre).tolist() == [0.0] * 6


@pytest.mark.parametrize("overrides, fragment", [
    ("psm_joint_limits: foo", "psm_joint_limits must be one of 'paper', 'dvrk'; got 'foo'"),
    ("stitch_timing: slow", "stitch_timing must be one of 'fixed', 'velocity_limited'; got 'slow'"),
    ("stitch_profile: linear", "stitch_profile must be one of 'constant', 'trapezoid', 'quintic'; got 'linear'"),
])
def test_bad_choice_names_the_field_and_the_allowed_values(overrides, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)):
        LoadScenario(scenario_name="exp1", scenario_text=overrides)
    with pytest.raises(ValueError, match=re.escape(fragment)):
        SutureScenario(**{overrides.split(":")[0]: overrides.split(": ")[1]}).validate()


# --- the plant, the grasp cost, the saturations -------------------------------------

@pytest.mark.parametrize("name", ["paper", "dvrk"])
def test_the_plant_joints_carry_the_chosen_limits(name):
    diagram = MakeSutureDiagram(LoadScenario(scenario_name="exp1", scenario_text=f"psm_joint_limits: {name}"))
    plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
    arm = plant.GetModelInstanceByName("psm")
    expected = psm.JOINT_LIMIT_SETS[name]
    lower = [plant.GetJointByName(j, arm).position_lower_limits()[0] for j in psm.JOINT_NAMES]
    upper = [plant.GetJointByName(j, arm).position_upper_limits()[0] for j in psm.JOINT_NAMES]
    assert lower == expected.lower.tolist() and upper == expected.upper.tolist()
    # and the plant's own vectors (what the SAP solver enforces)
    assert plant.GetPositionLowerLimits()[plant.GetJointByName("outer_pitch", arm).position_start()] == \
        expected.lower[1]


def test_grasp_cost_uses_the_chosen_limits():
    lam = grasp.DEFAULT_LAMBDA
    centre = (psm.DVRK.lower + psm.DVRK.upper) / 2
    h, _ = grasp.joint_limit_cost(centre, lam, psm.DVRK)
    assert h == pytest.approx(4 * 6 / lam)  # each term span² / (λ (span/2)²) = 4/λ
    q = centre.copy()
    q[1] = 1.0  # beyond the dVRK's pitch (0.925), inside Table II's (1.571)
    assert np.isinf(grasp.joint_limit_cost(q, lam, psm.DVRK)[0])
    assert np.isfinite(grasp.joint_limit_cost(q, lam, psm.PAPER)[0])
    # the gradient under the dVRK set against central differences
    q = centre + np.array([0.3, 0.4, 0.05, -2.0, 0.7, -0.9])
    _, g = grasp.joint_limit_cost(q, lam, psm.DVRK)
    fd = [(grasp.joint_limit_cost(q + e, lam, psm.DVRK)[0] - grasp.joint_limit_cost(q - e, lam, psm.DVRK)[0]) / 2e-7
          for e in 1e-7 * np.eye(6)]
    assert g == pytest.approx(fd, rel=1e-5)
    # the whole problem: the shipped scene's experiment-1 grasp is feasible under Table II, not on the hardware
    scene = LoadScenario(scenario_name="exp1").scene
    assert grasp.GraspProblem(scene).evaluate(scene.z0, gradient=False).feasible
    ev = grasp.GraspProblem(scene, limits=psm.DVRK).evaluate(scene.z0, gradient=False)
    assert not ev.feasible and "joint 2" in ev.reason


def test_grasp_optimizer_system_optimizes_under_its_limits():
    scene = LoadScenario(scenario_name="exp3").scene
    lower, upper = psm.PAPER.lower.copy(), psm.PAPER.upper.copy()
    lower[1], upper[1] = np.deg2rad([-65.0, 65.0])  # the pitch narrowed: exp 3's optimum takes it to -61 deg
    narrow = psm.JointLimits("narrow", lower, upper)
    z_paper = grasp.optimize(scene).z_star
    z_narrow = grasp.optimize(scene, limits=narrow).z_star
    assert abs(z_narrow[1] - z_paper[1]) > 0.05  # the limits move the optimum
    for limits, z_expected in ((psm.PAPER, z_paper), (narrow, z_narrow)):
        system = GraspOptimizer(scene, iterations_per_tick=5, limits=limits)
        context = system.CreateDefaultContext()
        system.GetInputPort("needle_pose").FixValue(context, RigidTransform())
        Simulator(system, context).AdvanceTo(0.1)
        assert system.status_name(context) == "converged"
        assert system.GetOutputPort("grasp").Eval(context) == pytest.approx(z_expected, abs=1e-6)
    # under the dVRK's range no grasp of the shipped stitch is feasible: no valid target, no guidance
    system = GraspOptimizer(scene, limits=psm.DVRK)
    context = system.CreateDefaultContext()
    system.GetInputPort("needle_pose").FixValue(context, RigidTransform())
    assert system.status_name(context) == "infeasible_start"
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0


def test_follower_saturates_at_the_chosen_limits():
    scene = LoadScenario(scenario_name="exp3").scene
    # a mapping that puts the MTM's home on a PSM configuration with the pitch at -63 deg:
    # inside Table II's +-90 deg, beyond the hardware's +-53 deg
    q_target = np.array([0.3, np.deg2rad(-63.0), 0.12, 0.5, 0.2, -0.3])
    X_WE = scene.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(q_target) @ scene.X_TE
    X_m = mtm_handle_pose(MTM_HOME, X_W_MTM)
    R_c = X_m[:3, :3] @ X_WE[:3, :3].T
    mapping = MappingParameters(R_c=R_c, x_c=X_m[:3, 3] - R_c @ X_WE[:3, 3])
    out = {}
    for limits in (psm.PAPER, psm.DVRK):
        follower = PsmFollower(scene, mapping, q_initial=q_target, X_W_Mtm=X_W_MTM, limits=limits)
        X_0T, _ = follower.tool_tip_target(MTM_HOME, np.zeros(7))
        assert psm.inverse_kinematics(X_0T, q_target) == pytest.approx(q_target, abs=1e-9)
        context = follower.CreateDefaultContext()
        follower.GetInputPort("mtm_state").FixValue(context, np.concatenate([MTM_HOME, np.zeros(7)]))
        Simulator(follower, context).AdvanceTo(0.5)
        out[limits.name] = (follower.GetOutputPort("psm_desired_state").Eval(context)[:6],
                            follower.GetOutputPort("saturated").Eval(context))
    q_paper, sat_paper = out["paper"]
    assert q_paper == pytest.approx(q_target, abs=1e-9) and sat_paper.tolist() == [0.0] * 6
    q_dvrk, sat_dvrk = out["dvrk"]
    assert q_dvrk[1] == psm.DVRK.lower[1] and sat_dvrk.tolist() == [0, 1, 0, 0, 0, 0]
    assert np.delete(q_dvrk, 1) == pytest.approx(np.delete(q_target, 1), abs=1e-9)


def _run_executor(executor, z, q0, duration):
    builder = DiagramBuilder()
    builder.AddSystem(executor)
    logs = {name: LogVectorOutput(executor.GetOutputPort(name), builder, 0.001)
            for name in ("psm_desired_state", "saturated", "stitch_duration")}
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    executor.start(executor.GetMyMutableContextFromRoot(context), 0.0, z, q0)
    Simulator(diagram, context).AdvanceTo(duration)
    return {name: log.FindLog(context).data().T for name, log in logs.items()}


def test_stitch_executor_saturates_at_the_chosen_limits():
    scene = LoadScenario(scenario_name="exp1").scene
    z = np.asarray(scene.grasp)
    for limits in (psm.PAPER, psm.DVRK):
        executor = StitchExecutor(scene, limits=limits)
        q0 = executor.start_configuration(z)
        log = _run_executor(executor, z, q0, 1.0)
        q = log["psm_desired_state"][:, :6]
        assert np.all(q >= limits.lower - 1e-12) and np.all(q <= limits.upper + 1e-12)
        if limits is psm.DVRK:  # the pitch at -62.8 deg under Table II is held at the hardware's -53 deg
            assert q[:, 1].min() == psm.DVRK.lower[1] and log["saturated"][:, 1].max() == 1.0
        else:
            assert q[:, 1].min() < psm.DVRK.lower[1] - 0.1 and log["saturated"][:, 1].max() == 0.0


# --- the velocity-limited stitch ------------------------------------------------------

@pytest.mark.parametrize("k", [1, 2])
def test_velocity_limited_plan_peaks_at_the_dvrk_limits(k):
    scene = LoadScenario(scenario_name=f"exp{k}").scene
    z = np.asarray(scene.grasp)
    executor = StitchExecutor(scene, timing="velocity_limited", profile=TimeLaw("constant"))
    q0 = executor.start_configuration(z)
    duration = executor.velocity_limited_duration(z, q0)
    s, q, dq_ds = executor.planned_joint_path(z, q0)
    assert np.all(np.isfinite(q))
    # the plan holds the grasp: the gripper frame on the needle's grasp frame all along the stitch
    stitch = scene.stitch_geometry()
    X_WE = scene.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(q) @ scene.X_TE
    X_WG = stitch.needle_pose(s) @ grasp_transform(z, scene.radius)
    assert np.abs(X_WE - X_WG).max() < 1e-9
    # its speeds by finite differences (independent of the executor's J⁻¹ V), at the chosen duration
    speed = np.abs(np.diff(q, axis=0) / np.diff(s)[:, None]) / duration
    fraction = speed.max(axis=0) / psm.VELOCITY_LIMITS
    assert fraction.max() <= PLANNED_SPEED_FRACTION * (1 + 1e-3)
    # (the shortest duration puts one joint at 95 % of its speed or of its acceleration limit: the
    # acceleration binds here, test_velocity_limited_duration_bounds_speed_and_acceleration)
    assert np.argmax(fraction) == 0  # the outer yaw, the joint that outruns the hardware at 1 s
    assert duration > scene.stitch_duration  # 1 s is too fast for the hardware in this scene
    # the analytic rates agree with the finite differences
    mid = (dq_ds[1:] + dq_ds[:-1]) / 2
    assert np.abs(mid - np.diff(q, axis=0) / np.diff(s)[:, None]).max() < 1e-3 * np.abs(dq_ds).max()


@pytest.mark.parametrize("k,profile", [(1, "trapezoid"), (1, "quintic"), (1, "constant"), (2, "trapezoid")])
def test_velocity_limited_duration_bounds_speed_and_acceleration(k, profile):
    """The plan timed by the law, checked in time: closed-form IK at s = σ(t / D) on a 1 ms-ish grid,
    speeds and accelerations by finite differences in time (independent of the plan's J⁻¹ V and its
    differences in s): both within 95 % of the dVRK's limits, one of them at it."""
    scene = LoadScenario(scenario_name=f"exp{k}").scene
    z = np.asarray(scene.grasp)
    law = TimeLaw(profile)
    executor = StitchExecutor(scene, timing="velocity_limited", profile=law)
    q0 = executor.start_configuration(z)
    D = executor.velocity_limited_duration(z, q0)
    n = 4001
    s = law.samples(np.linspace(0.0, 1.0, n))[0]
    stitch = scene.stitch_geometry()
    X = np.array([scene.tool_tip_pose_in_rcm(stitch.grasp_pose(float(si), z)) for si in s])
    q = psm.inverse_kinematics_trajectory(X, q_start=q0).q
    dt = D / (n - 1)
    speed = np.abs(np.diff(q, axis=0) / dt).max(axis=0) / psm.VELOCITY_LIMITS
    accel = np.abs(np.diff(q, 2, axis=0) / dt**2).max(axis=0) / psm.ACCELERATION_LIMITS
    worst = max(speed.max(), accel.max())
    assert worst <= PLANNED_SPEED_FRACTION * 1.02 and worst >= PLANNED_SPEED_FRACTION * 0.98
    assert D > scene.stitch_duration  # 1 s outruns the hardware here


def test_time_laws_by_their_definitions():
    tau = np.linspace(0.0, 1.0, 200001)
    h = tau[1] - tau[0]
    for law in (TimeLaw("constant"), TimeLaw("trapezoid", 0.1), TimeLaw("trapezoid", 0.5), TimeLaw("quintic")):
        sigma, rate, accel = law.samples(tau)
        assert sigma[0] == 0.0 and sigma[-1] == pytest.approx(1.0, abs=1e-15)
        assert np.all(np.diff(sigma) >= 0)
        kink = h * law.peak_acceleration if law.name != "constant" else 0.0  # the trapezoid's σ'' steps
        np.testing.assert_allclose(np.gradient(sigma, h)[1:-1], rate[1:-1], atol=1e-6 * law.peak_rate + kink)
        assert rate.max() == pytest.approx(law.peak_rate, rel=1e-6)
        np.testing.assert_allclose(np.array([law.sigma(float(t)) for t in tau[::5000]]),
                                   np.stack([sigma[::5000], rate[::5000]], axis=1), atol=1e-12)
        if law.name != "constant":
            assert rate[0] == 0.0 and rate[-1] == pytest.approx(0.0, abs=1e-12)  # starts and ends at rest
            assert np.abs(accel).max() == pytest.approx(law.peak_acceleration, rel=1e-6)
            steps = np.flatnonzero(np.abs(np.diff(accel)) > 1e-3 * law.peak_acceleration)  # the trapezoid's
            away = np.ones(len(tau), bool)
            away[[0, -1]] = False
            for d in (-1, 0, 1, 2):
                away[np.clip(steps + d, 0, len(tau) - 1)] = False
            np.testing.assert_allclose(np.gradient(rate, h)[away], accel[away], atol=1e-5 * law.peak_acceleration)
    quintic = TimeLaw("quintic").samples(tau)[2]
    assert quintic[0] == 0.0 and quintic[-1] == pytest.approx(0.0, abs=1e-9)  # zero acceleration at both ends
    assert TimeLaw("trapezoid", 0.1).peak_rate == pytest.approx(1 / 0.9)
    assert TimeLaw("trapezoid", 0.1).peak_acceleration == pytest.approx(1 / 0.09)
    for bad, match in ((("linear", 0.1), "stitch_profile must be one of 'constant', 'trapezoid', 'quintic'; got 'linear'"),
                       (("trapezoid", 0.0), "stitch_blend must be in \\(0, 0.5\\]; got 0.0"),
                       (("trapezoid", 0.6), "stitch_blend must be in \\(0, 0.5\\]; got 0.6")):
        with pytest.raises(ValueError, match=match):
            TimeLaw(*bad)


def test_velocity_limited_never_shortens_the_stitch():
    scene = LoadScenario(scenario_name="exp3").scene
    scene.stitch_duration = 30.0  # far slower than the hardware needs
    executor = StitchExecutor(scene, timing="velocity_limited")
    q0 = executor.start_configuration([0.0, 1.0])
    assert executor.velocity_limited_duration([0.0, 1.0], q0) < 30.0
    context = executor.CreateDefaultContext()
    assert executor.start(context, 0.0, [0.0, 1.0], q0) == 0.0  # at the start pose: the stitch begins at once
    assert executor.stitch_duration(context) == 30.0


def test_velocity_limited_run_stays_within_the_hardware_speeds(tmp_path):
    # (the fixed-timing runs' figures: tests/test_experiments.py)
    result = run_scenario(LoadScenario(scenario_name="exp1", scenario_text="stitch_timing: velocity_limited"), tmp_path, plots=False)
    s = result.summary
    assert s["stitch_timing"] == "velocity_limited"
    executor = StitchExecutor(LoadScenario(scenario_name="exp1").scene)
    z = np.asarray(LoadScenario(scenario_name="exp1").scene.grasp)
    assert s["stitch_duration_s"] == pytest.approx(executor.velocity_limited_duration(z, executor.start_configuration(z)))
    # the executed stitch (the plant's joint speeds) stays within the dVRK's velocity limits
    t, x = result.logs["psm_state"]
    stitching = result.logs["stitching"][1][:, 0] > 0.5
    peak = np.abs(x[stitching, 6:]).max(axis=0)
    assert s["stitch_speed_fraction_of_limit"] == pytest.approx((peak / psm.VELOCITY_LIMITS).tolist())
    assert max(s["stitch_speed_fraction_of_limit"]) <= 1.0
    # (the joints 1-2's 90 deg/s² acceleration limit, not their speed, sets this stitch's duration: the
    # planned peak speed is 0.75 of the limit, test_velocity_limited_duration_bounds_speed_and_acceleration)
    assert max(s["stitch_speed_fraction_of_limit"]) > 0.7
    assert result.logs["stitch_progress"][1][:, 0].max() == 1.0  # the whole stitch ran
    assert t[stitching][-1] - t[stitching][0] >= s["stitch_duration_s"] - 1e-9


# --- the summary ----------------------------------------------------------------------

def test_dvrk_run_reports_its_set_and_stays_in_the_hardware_range(tmp_path, monkeypatch):
    import drake_suture.results.plots as plots

    limit_lines = {}
    save = plots._save

    def record(fig, path, note=None):  # the joints figure's red (limit) lines, per joint
        if path.name == "joints.png":
            for i, ax in enumerate(fig.axes):
                limit_lines[i] = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_color() == "r")
        return save(fig, path, note)

    monkeypatch.setattr(plots, "_save", record)
    monkeypatch.setenv("DRAKE_SUTURE_FIGURE_WORKERS", "0")  # (drawn in this process, where the patch is)
    result = run_scenario(LoadScenario(scenario_name="exp1", scenario_text="psm_joint_limits: dvrk"), tmp_path)
    for i in range(6):
        scale = 1.0 if psm.PRISMATIC[i] else np.rad2deg(1.0)
        assert limit_lines[i] == pytest.approx([psm.DVRK.lower[i] * scale, psm.DVRK.upper[i] * scale])
    s = result.summary
    _, x = result.logs["psm_state"]
    q = x[:, :6]
    assert s["psm_joint_limits"] == "dvrk"
    assert 2 in s["saturated_joints"]  # the pitch held at the hardware's -53 deg
    assert q[:, 1].min() == pytest.approx(psm.DVRK.lower[1], abs=2e-3)
    assert max(s["hardware_limit_excursion"]) < 2e-3  # the plant's limit constraint is compliant
    assert s["psm_within_limits"]
    stitching = result.logs["stitching"][1][:, 0] > 0.5
    margin = np.minimum(psm.DVRK.upper - q[stitching], q[stitching] - psm.DVRK.lower) / (psm.DVRK.upper - psm.DVRK.lower)
    assert s["min_joint_margin_fraction"] == pytest.approx(margin.min(axis=0).tolist())


def test_limit_summary_on_synthetic_logs():
    t = np.arange(5) * 0.001
    q = np.zeros((5, 6))
    q[2, 1] = -1.1  # 0.174975 beyond the dVRK pitch
    q[3, 3] = 5.0
    q[:, 2] = 0.1
    v = np.zeros((5, 6))
    v[1, 0] = -3.0  # outside the stitch: not counted
    v[3, 0] = 0.5 * np.pi
    v[3, 2] = -0.1
    v[4, 2] = -0.1
    logs = {"psm_state": (t, np.hstack([q, v])),
            "stitching": (t, np.array([[0, 0, 1, 1, 1]], float).T),
            "stitch_active": (t, np.ones((5, 1))),
            "stitch_duration": (t, np.full((5, 1), 2.5))}
    scenario = SutureScenario(psm_joint_limits="dvrk", stitch_timing="velocity_limited")
    out = limit_summary(logs, scenario)
    assert out["psm_joint_limits"] == "dvrk" and out["stitch_timing"] == "velocity_limited"
    assert out["stitch_duration_s"] == 2.5
    assert out["hardware_limit_excursion"] == pytest.approx([0, 1.1 - 0.925025, 0, 5.0 - 4.53786, 0, 0])
    assert out["stitch_speed_fraction_of_limit"] == pytest.approx([1.0, 0, 0.5, 0, 0, 0])
    # accelerations between stitching samples only (1 ms steps): joint 1 0 -> pi/2 -> 0 rad/s, joint 3 0 -> -0.1 m/s
    assert out["stitch_acceleration_fraction_of_limit"] == pytest.approx(
        [0.5 * np.pi / 0.001 / psm.ACCELERATION_LIMITS[0], 0, 0.1 / 0.001 / 0.2, 0, 0, 0])
    assert out["stitch_profile"] == "trapezoid" and out["stitch_blend"] == 0.1
    assert out["psm_acceleration_limits"] == pytest.approx(np.deg2rad([90, 90, 0, 720, 720, 720]) + [0, 0, 0.2, 0, 0, 0])
    logs["stitch_active"] = (t, np.zeros((5, 1)))
    logs["stitching"] = (t, np.zeros((5, 1)))
    out = limit_summary(logs, scenario)
    assert out["stitch_duration_s"] is None and out["stitch_speed_fraction_of_limit"] is None  # no stitch: null
    assert out["stitch_acceleration_fraction_of_limit"] is None
