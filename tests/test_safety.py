"""Fail-safe behaviour of the guidance under injected faults."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from drake_suture import run as run_module
from drake_suture.station.arms import add_mtm
from drake_suture.run import run_scenario
from drake_suture.kinematics.psm import DVRK_EFFORT_LIMITS
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController, WrenchLimits

LIMITS = WrenchLimits()


def run(overrides: str):
    return run_scenario(LoadScenario(scenario_name="exp3", scenario_text=overrides), None, plots=False)


def check_safe(s):
    """What must hold in every run, whatever was injected."""
    assert s["all_commands_finite"]
    assert s["peak_guidance_force_n"] <= LIMITS.max_force + 1e-9
    assert s["peak_guidance_torque_nm"] <= LIMITS.max_torque + 1e-9
    assert s["peak_guidance_force_rate_n_per_s"] <= LIMITS.max_force_rate * (1 + 1e-9)
    assert s["mtm_within_limits"] and s["psm_within_limits"]
    # the teleoperated PSM never exceeds the dVRK joint velocity limits
    assert max(s["peak_psm_speed_over_limit_teleop"]) < 1.0
    assert s["mtm_max_speed_rad_s"] < 20.0  # bounded: no blow-up


# --- 1. bounded, finite force ------------------------------------------------------------

@pytest.fixture(scope="module")
def controller():
    plant = MultibodyPlant(0.001)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    L2 = 0.01
    gains = ImpedanceGains(M_d=[1.5] * 3 + [1.5 * L2] * 3, K_p=[100.0] * 3 + [100 * L2] * 3,
                           K_d=[20.0] * 3 + [20 * L2] * 3)
    return MtmImpedanceController(plant, mtm, gains=gains, limits=LIMITS)


def update(controller, state, X_d, w_h, w_prev=None):
    ctx = controller.CreateDefaultContext()
    controller.GetInputPort("mtm_state").FixValue(ctx, state)
    controller.GetInputPort("handle_pose_desired").FixValue(ctx, X_d)
    controller.GetInputPort("human_wrench").FixValue(ctx, w_h)
    if w_prev is not None:
        ctx.get_mutable_discrete_state(1).SetFromVector(w_prev)
    out = controller.EvalUniquePeriodicDiscreteUpdate(ctx)
    return [out.get_vector(i).CopyToVector() for i in range(out.num_groups())]


def test_rendered_wrench_is_bounded_in_size_and_rate(controller):
    x = np.r_[MTM_HOME, np.zeros(7)]
    X_far = mtm_handle_pose(MTM_HOME, X_W_MTM)
    X_far[:3, 3] += [0.5, -0.3, 0.2]  # 60 cm away: 60 N of spring
    u, w, sat, fault, *_ = update(controller, x, RigidTransform(X_far), np.zeros(6), w_prev=np.zeros(6))
    # one 5 ms update from rest may change the force by 40 N/s * 5 ms = 0.2 N
    assert np.linalg.norm(w[:3]) == pytest.approx(LIMITS.max_force_rate * 0.005)
    u, w, sat, fault, *_ = update(controller, x, RigidTransform(X_far), np.zeros(6), w_prev=np.r_[3.95, 0, 0, 0, 0, 0])
    assert np.linalg.norm(w[:3]) <= LIMITS.max_force + 1e-12
    assert np.all(np.isfinite(u)) and fault[0] == 0.0


@pytest.mark.parametrize("what", ["pose", "wrench", "state"])
def test_non_finite_inputs_never_reach_the_torques(controller, what):
    x = np.r_[MTM_HOME, np.zeros(7)]
    X_d = RigidTransform(mtm_handle_pose(MTM_HOME, X_W_MTM))
    w_h = np.zeros(6)
    if what == "pose":
        X_d = RigidTransform(np.full((4, 4), np.nan))
    elif what == "wrench":
        w_h = np.array([np.nan, 0, 0, np.inf, 0, 0])
    else:
        x = x.copy()
        x[3] = np.nan
    u, w, sat, fault, *_ = update(controller, x, X_d, w_h)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(w))
    assert fault[0] == 1.0
    assert np.linalg.norm(w) < 1e-9  # no guidance wrench from a garbage target


def test_bad_limits_raise():
    with pytest.raises(ValueError, match="wrench_limits.max_force"):
        WrenchLimits(max_force=-1.0).validate()
    # limits never validated render nothing rather than a push the bound did not allow
    for bad in (WrenchLimits(max_force=-1.0), WrenchLimits(max_force=float("nan")), WrenchLimits(max_force="4"),
                WrenchLimits(max_force_rate=0.0)):
        assert bad.apply([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 6, 0.005)[:3] == [0.0, 0.0, 0.0]
    assert LIMITS.apply([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 6, 0.005)[:3] == pytest.approx([0.2, 0.0, 0.0])


# --- 2. tracker faults ----------------------------------------------------------------------

@pytest.mark.parametrize("span", [0.1, 0.5, 2.0])
def test_dropouts_fade_guidance_out_and_back_in(span):
    result = run(f"tracker: {{dropouts: [[0.1, {0.1 + span}]]}}")
    s = result.summary
    check_safe(s)
    assert s["outcome"] == "completed" if span < 1.0 else s["outcome"] in ("completed", "path_lost")
    t, g = result.logs["guiding"]
    steps = np.abs(np.diff(g[:, 0]))
    assert steps.max() < 0.03  # smooth fade (0.3 s), never a step
    stale = s["fault_spans_s"]["stale_estimate"]
    if span > 0.25:  # older than guidance_max_estimate_age: reported, guidance faded out
        assert stale and stale[0][0] == pytest.approx(0.1 + 0.25, abs=0.04)
        assert s["min_guidance_gain_before_grasp"] < 0.05
    else:
        assert stale == []
    z_star = s["optimizer"]["z_star"]
    if span < 1.0:
        # guidance returns during the reach: the operator still ends at the optimum (alpha within 0.06 rad:
        # the rotational cue is capped at 0.12 N·m in exp 3 to stay within the MTM wrist motors)
        assert abs(s["grasp_z"][0] - z_star[0]) < 0.01 and abs(s["grasp_z"][1] - z_star[1]) < 0.06
    else:
        # gone for the whole reach: the operator keeps the yield it had when the cue faded and grasps on the
        # needle between its intention [0.15, 0] and z*, clear of the joint limits
        z_i, d = np.array([0.15, 0.0]), np.array(z_star) - [0.15, 0.0]
        along = float((np.array(s["grasp_z"]) - z_i) @ d / (d @ d))
        assert 0.3 < along < 0.9 and s["saturated_joints"] == [], (along, s["saturated_joints"])


@pytest.mark.parametrize("fault", [
    "nan_spans: [[0.2, 0.3]]",
    "jumps: [[0.2, 0.5, 0.05, 0.0, 0.0]]",
    "wrong_frame_spans: [[0.2, 0.4]]",
])
def test_bad_measurements_are_rejected_and_the_last_valid_pose_held(fault):
    result = run(f"tracker: {{{fault}}}")
    s = result.summary
    check_safe(s)
    assert s["outcome"] == "completed"
    assert s["fault_spans_s"]["rejected_measurement"], "the fault must be reported"
    assert s["max_tip_error_m"] < 0.002  # the stitch is unaffected
    # the optimizer's grasp never changes because of the fault: z converges as without it
    z_star = s["optimizer"]["z_star"]
    assert abs(s["grasp_z"][0] - z_star[0]) < 0.01 and abs(s["grasp_z"][1] - z_star[1]) < 0.06


# --- 3. optimizer faults ---------------------------------------------------------------------

def test_no_feasible_grasp_renders_no_force_and_says_so():
    s = run("scene: {stitch: {p_i: [0.92, -0.08, -0.106], p_e: [1.14, -0.08, -0.106], "
            "c: [1.03, -0.08, -0.105]}}\nreach_timeout: 1.0").summary
    check_safe(s)
    assert s["optimizer"]["status"] == "infeasible_start"
    assert s["peak_guidance_force_n"] < 1e-9
    assert any(e["event"] == "optimizer_infeasible" for e in s["events"])
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "out_of_reach"


# --- 4. operator extremes --------------------------------------------------------------------

@pytest.mark.parametrize("disturbance", [
    "shove: [0.3, 0.2, 30.0, 0.0, 0.0]",
    "let_go_time: 0.3",
    "oscillation: [0.1, 1.5, 5.0, 5.0, 1.0, 0.0, 0.0]",
    "oscillation: [0.1, 1.5, 5.0, 10.0, 0.0, 1.0, 1.0]",
])
def test_operator_extremes_stay_stable_and_within_limits(disturbance):
    result = run(f"operator: {{{disturbance}}}\nreach_timeout: 1.5")
    s = result.summary
    check_safe(s)
    assert s["outcome"] in ("completed", "no_grasp")
    # the MTM's torques never exceed the dVRK's maximum efforts, whatever the law asks
    _, u = result.logs["mtm_torque"]
    assert np.all(np.abs(u) <= np.array(DVRK_EFFORT_LIMITS["mtm"]) + 1e-12)
    if disturbance.startswith("shove"):
        # the 30 N shove (from 0.3 s) asks more than the motors have: clipped, flagged from its onset
        assert max(s["mtm_torque_demand_fraction"]) > 1.0
        # (the reach itself already clips the wrist's joints 3, 5, 7 at times: docs/fidelity.md)
        spans = [span for spans in s["mtm_torque_saturated"].values() for span in spans]
        assert any(span[0] <= 0.31 and span[1] >= 0.3 for span in spans), s["mtm_torque_saturated"]


def test_the_hardest_shove_the_fields_allow_completes_the_run():
    """50 N on the handle (operator.shove's bound) drives the MTM's wrist to ~7.1x its velocity
    limit (the operator's persistent hand holding against it), and the run then completes."""
    result = run("operator: {shove: [0.6, 0.1, 50.0, 0.0, 0.0]}")
    s = result.summary
    check_safe(s)
    assert s["outcome"] == "completed", (s["outcome"], s["outcome_reason"], s["outcome_detail"])
    from drake_suture.kinematics.mtm import VELOCITY_LIMITS

    _, x = result.logs["mtm_state"]  # (at the 5 ms ticks, where the monitor looks)
    factor = float(np.max(np.abs(x[:, 7:]) / VELOCITY_LIMITS))
    assert 5.0 < factor < run_module.UNSTABLE_SPEED_FACTOR  # ~7.1x (and > 5x: the next test's bound)


def test_a_push_past_the_bound_is_aborted_naming_the_push(monkeypatch):
    monkeypatch.setattr(run_module, "PUSHED_SPEED_FACTOR", 5.0)
    s = run("operator: {shove: [0.6, 0.1, 50.0, 0.0, 0.0]}").summary
    assert s["outcome"] == "aborted" and s["outcome_reason"] == "unstable"
    assert "under operator.shove (50 N from 0.6 s), past 5x" in s["outcome_detail"], s["outcome_detail"]


@pytest.mark.parametrize("compliance", [0.0, 0.5])
def test_a_partly_compliant_guided_operator_stays_stable(compliance):
    """A guided operator that yields only partly to the cues (compliance < 1) pushes its persistence
    against the rendered impedance; with the rotational persistence gain of 300 N·m/(rad·s) this grew
    a 3-4 Hz wrist oscillation (joint 5) and the run aborted as unstable at 0.79 s (c = 0) and 0.90 s
    (c = 0.5), the MTM at 19 and 17 rad/s. Within the Routh bound (systems/human.py) the reach stays
    smooth: no abort, the MTM slower than 1 rad/s, the guidance wrench within its limits."""
    s = run(f"operator: {{compliance: {compliance}}}\nreach_timeout: 1.2").summary
    assert s["outcome"] != "aborted", (s["outcome"], s["outcome_reason"], s["outcome_detail"])
    assert s["mtm_max_speed_rad_s"] < 1.0, s["mtm_max_speed_rad_s"]
    check_safe(s)


# --- 5. the operator at the console: presence, a released handle, the close command -----------

def test_an_absent_operator_gets_no_rendered_wrench_only_the_gravity_compensation(controller):
    """operator_present 0: the next update commands the plant's own gravity torque and renders nothing,
    however far the guidance target."""
    q = np.array(MTM_HOME) + 0.05
    X_far = mtm_handle_pose(MTM_HOME, X_W_MTM)
    X_far[:3, 3] += [0.05, 0.0, 0.0]
    ctx = controller.CreateDefaultContext()
    controller.GetInputPort("mtm_state").FixValue(ctx, np.r_[q, 0.1 * np.ones(7)])
    controller.GetInputPort("handle_pose_desired").FixValue(ctx, RigidTransform(X_far))
    controller.GetInputPort("human_wrench").FixValue(ctx, [1.0, 0, 0, 0, 0, 0])
    present = controller.GetInputPort("operator_present")
    present.FixValue(ctx, [1.0])
    w_present = controller.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(1).CopyToVector()
    assert np.linalg.norm(w_present) > 0.1  # (the bound's first step: a guidance force there)
    present.FixValue(ctx, [0.0])
    out = controller.EvalUniquePeriodicDiscreteUpdate(ctx)
    u, w = out.get_vector(0).CopyToVector(), out.get_vector(1).CopyToVector()
    assert np.all(w == 0.0)
    plant = MultibodyPlant(0.001)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, mtm, q)
    np.testing.assert_allclose(u, -plant.CalcGravityGeneralizedForces(pc), rtol=1e-12, atol=1e-12)


def test_hands_off_is_read_from_the_wrench_estimate_against_the_handle_motion():
    """A moving handle with no wrench on it reads as released after DETECT_TIME; a hand's damping
    (10 N·s/m) on the same motion, or a grip, reads as held."""
    from pydrake.systems.analysis import Simulator

    from drake_suture.systems.hand_contact import DETECT_TIME, GRIP_FORCE, HandContact

    def reads(wrench, velocity, t):
        hc = HandContact()
        ctx = hc.CreateDefaultContext()
        hc.GetInputPort("human_wrench").FixValue(ctx, wrench)
        hc.GetInputPort("handle_velocity").FixValue(ctx, velocity)
        sim = Simulator(hc, ctx)
        sim.AdvanceTo(t)
        return hc.GetOutputPort("hand_on_handle").Eval(ctx)[0]

    v = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert reads(np.zeros(6), v, DETECT_TIME - 0.0051) == 1.0  # not yet
    assert reads(np.zeros(6), v, DETECT_TIME + 0.0001) == 0.0
    assert reads([-10.0 * 0.05, 0, 0, 0, 0, 0], v, 0.5) == 1.0  # a hand's damping resists the motion
    assert reads(np.zeros(6), np.zeros(6), 0.5) == 1.0  # nothing moves: nothing to tell
    assert reads([GRIP_FORCE * 1.01, 0, 0, 0, 0, 0], np.zeros(6), 0.5) == 1.0


@pytest.fixture(scope="module")
def let_go():
    return run("operator: {let_go_time: 0.15}\nreach_timeout: 2.0")


def test_a_released_handle_is_not_carried_to_the_grasp(let_go):
    """The hand lets go at 0.15 s: the observer's estimate stays near zero while the guidance moves
    the handle, hands-off is read within a few ticks, the guidance fades out within 0.3 s of the
    let-go, the handle then moves less than 5 mm, and the run ends no_grasp naming the let-go."""
    from drake_suture.kinematics.mtm import GRIPPER_OPEN

    s, logs = let_go.summary, let_go.logs
    check_safe(s)
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "operator_let_go", s["outcome_detail"]
    assert "let go" in s["outcome_detail"]
    t, on = logs["hand_on_handle"]
    _, g = logs["guiding"]
    _, x = logs["mtm_state"]
    _, observed = logs["observed_hand_wrench"]
    ta, applied = logs["applied_wrench"]
    assert np.all(applied[ta >= 0.15] == 0.0) and np.abs(applied[ta < 0.15]).max() > 0.0
    assert np.all(on[t < 0.15, 0] == 1.0)  # held: never read as released
    t_off = float(t[np.argmax(on[:, 0] < 0.5)])
    assert 0.15 < t_off <= 0.15 + 0.05, t_off
    assert s["hands_off_spans_s"][0][0] == pytest.approx(t_off)
    assert np.linalg.norm(observed[(t > t_off) & (t < t_off + 0.1), :3], axis=1).max() < 0.3
    faded = np.flatnonzero((g[:, 0] == 0.0) & (t > 0.15))
    t_faded = float(t[faded[0]])
    assert g[t < 0.15, 0].max() > 0.3 and t_faded <= 0.15 + 0.3, t_faded
    assert np.all(g[t >= t_faded, 0] == 0.0)
    p = np.array([mtm_handle_pose(q[:7], X_W_MTM)[:3, 3] for q in x[t >= t_faded]])
    moved = float(np.linalg.norm(p - p[0], axis=1).max())
    assert moved < 0.005, moved
    assert s["closest_approach"]["position_error_m"] > 0.01  # nowhere near the grasp
    assert s["jaw_closes"] == [] and np.all(logs["jaws"][1][:, 2] == GRIPPER_OPEN)  # a released gripper opens


@pytest.fixture(scope="module")
def away():
    return run("operator: {absent_spans: [[0.4, 0.8]]}")


def test_while_the_operator_is_away_the_mtm_renders_nothing_and_the_psm_holds(away):
    """Away 0.4–0.8 s in the reach: the rendered wrench is zero from the first 5 ms tick after the
    sensor drops, the teleoperated PSM's command holds still (zero velocity) and the arm with it,
    nothing closes; back, the guidance fades in again, the pinch grasps and the stitch completes."""
    s, logs = away.summary, away.logs
    check_safe(s)
    assert s["outcome"] == "completed", s["outcome_detail"]
    assert s["operator_absent_spans_s"] == [[0.4, 0.8]]
    assert [e["event"] for e in s["events"] if e["event"].startswith("operator_")] == ["operator_away", "operator_back"]
    t, w = logs["rendered_wrench"]
    assert np.linalg.norm(w[np.argmin(np.abs(t - 0.395))]) > 0.1  # guidance acting just before
    gap = (t >= 0.4 + 0.005 - 1e-9) & (t < 0.8)
    assert gap.sum() == 79 and np.all(w[gap] == 0.0)
    _, g = logs["guiding"]
    assert np.all(g[gap, 0] == 0.0)
    tf, command = logs["psm_command"]
    _, x = logs["psm_state"]
    held = (tf > 0.4 + 0.001) & (tf < 0.8)
    assert np.all(command[held, :6] == command[held][0, :6]) and np.all(command[held, 6:] == 0.0)
    settled = (tf >= 0.45) & (tf < 0.8)
    drift = np.abs(x[settled, :6] - x[settled][0, :6]).max(axis=0)
    assert drift.max() < 3e-4, drift  # rad (joint 3: m): 0.12 mrad, joint 6, the PD settling at rest
    assert s["grasp_time_s"] > 0.8 and s["jaw_closes"][0]["on_needle"]
    tj, jaws = logs["jaws"]
    closed = np.flatnonzero(jaws[:, 2] <= 0.0)
    assert tj[closed[0]] == pytest.approx(s["grasp_time_s"], abs=0.0051)  # the grasp: the pinch's 5 ms tick


@pytest.fixture(scope="module")
def plain_exp3():
    return run("")


def test_an_operator_away_mid_stitch_holds_the_psm_and_the_stitch_resumes_where_it_held(plain_exp3):
    """Away 2.5–2.7 s in experiment 3's stitch (2.16–3.16 s): the plan's clock slows to a stop over
    HOLD_RAMP, the PSM's command comes to rest and holds; back, it starts again and the stitch goes
    on from where it held, 0.2 s behind the run without the absence, as accurately and with no more
    effort saturation; it ends 0.2 s later and lasts as long."""
    from drake_suture.systems.stitch import HOLD_RAMP

    plain = plain_exp3
    away = run("operator: {absent_spans: [[2.5, 2.7]]}")
    s, logs = away.summary, away.logs
    check_safe(s)
    assert s["outcome"] == plain.summary["outcome"] == "completed", s["outcome_detail"]
    assert s["max_tip_error_m"] <= plain.summary["max_tip_error_m"] + 1e-4
    assert s["psm_effort_saturated"] == plain.summary["psm_effort_saturated"]
    t, command = logs["psm_command"]
    _, progress = logs["stitch_progress"]
    rest = (t > 2.5 + HOLD_RAMP + 0.002) & (t <= 2.7)
    assert rest.sum() >= 95
    assert np.all(command[rest, :6] == command[rest][0, :6]) and np.all(command[rest, 6:] == 0.0)
    np.testing.assert_allclose(progress[rest, 0], progress[rest][0, 0], atol=1e-12)  # (its clock stopped)
    assert 0.0 < progress[rest][0, 0] < 1.0
    # slowing down, not stopping dead: the commanded speed falls over the ramp
    ramp = (t > 2.5) & (t <= 2.5 + HOLD_RAMP)
    speed = np.abs(command[ramp, 6:]).max(axis=1)
    assert speed[0] > 0.5 * np.abs(command[(t > 2.45) & (t <= 2.5), 6:]).max() and speed[-1] < 0.05 * speed[0]
    events = {e["event"]: e for e in s["events"]}
    plain_events = {e["event"]: e for e in plain.summary["events"]}
    assert events["stitch_end"]["t"] == pytest.approx(plain_events["stitch_end"]["t"] + 0.2, abs=1e-9)
    assert events["stitch_end"]["held_s"] == pytest.approx(0.2, abs=1e-9)
    assert events["stitch_end"]["duration_s"] == plain_events["stitch_end"]["duration_s"]
    # back and up to speed again, the stitch is the plain run's 0.2 s later
    tp, command_plain = plain.logs["psm_command"]
    after = np.flatnonzero((t > 2.7 + HOLD_RAMP + 0.05) & (t < events["stitch_end"]["t"]))
    assert len(after) > 100
    for j in range(6):
        np.testing.assert_allclose(command[after, j], np.interp(t[after] - 0.2, tp, command_plain[:, j]), atol=1e-5)
    assert s["sim_time_s"] == pytest.approx(plain.summary["sim_time_s"] + 0.2, abs=1e-6)


def test_an_absence_shorter_than_the_ramp_slows_the_stitch_without_stopping_it(plain_exp3):
    """Away 50 ms mid-stitch, half the ramp: the clock's rate falls to 1/2 and comes back, so the
    stitch's end moves on by A²/ramp = 25 ms (the lag of two linear ramps), not by the absence."""
    from drake_suture.systems.stitch import HOLD_RAMP

    s = run("operator: {absent_spans: [[2.5, 2.55]]}").summary
    check_safe(s)
    assert s["outcome"] == "completed", s["outcome_detail"]
    end = {e["event"]: e for e in s["events"]}["stitch_end"]
    plain_end = {e["event"]: e for e in plain_exp3.summary["events"]}["stitch_end"]
    assert end["held_s"] == pytest.approx(0.05**2 / HOLD_RAMP, abs=1e-9)
    assert end["t"] == pytest.approx(plain_end["t"] + 0.05**2 / HOLD_RAMP, abs=1e-9)


def test_an_operator_away_in_the_alignment_holds_it_and_says_so(plain_exp3):
    """Away 2.0–2.1 s, in the alignment after experiment 3's grasp: the stitch starts and ends
    0.1 s later; the events say how long the alignment took and how long it was held."""
    away = run("operator: {absent_spans: [[2.0, 2.1]]}")
    s = away.summary
    check_safe(s)
    assert s["outcome"] == "completed", s["outcome_detail"]
    events = {e["event"]: e for e in s["events"]}
    plain_events = {e["event"]: e for e in plain_exp3.summary["events"]}
    assert events["stitch_start"]["t"] == pytest.approx(plain_events["stitch_start"]["t"] + 0.1, abs=1e-9)
    assert events["stitch_end"]["t"] == pytest.approx(plain_events["stitch_end"]["t"] + 0.1, abs=1e-9)
    assert "held_s" not in events["stitch_end"]  # (held before the stitch's start, not during it)
    assert "held 0.100 s while the operator was away" in events["align_start"]["detail"]
    assert events["align_start"]["detail"].split(" in ")[1][:5] == plain_events["align_start"]["detail"].split(" in ")[1][:5]


def test_an_operator_away_after_the_stitch_changes_nothing_of_it():
    """Away 1.05–1.15 s, after experiment 1's stitch (it ends at 1.0 s): its end stays where it was."""
    plain = run_scenario(LoadScenario(scenario_name="exp1"), None, plots=False).summary
    away = run_scenario(LoadScenario(scenario_name="exp1", scenario_text="operator: {absent_spans: [[1.05, 1.15]]}"),
                        None, plots=False).summary
    end = {e["event"]: e for e in away["events"]}["stitch_end"]
    assert end == {e["event"]: e for e in plain["events"]}["stitch_end"]
    assert away["sim_time_s"] == pytest.approx(plain["sim_time_s"], abs=1e-9)


def test_absent_from_the_start_of_a_run_that_starts_grasped_starts_the_stitch_when_back():
    """Away 0–0.3 s in experiment 1 (it starts grasped): nothing moves until the operator is back,
    then the stitch runs from the measured configuration."""
    s = run_scenario(LoadScenario(scenario_name="exp1", scenario_text="operator: {absent_spans: [[0.0, 0.3]]}"),
                     None, plots=False).summary
    assert s["all_commands_finite"] and s["outcome"] != "simulation_error", s["outcome_detail"]
    events = {e["event"]: e for e in s["events"]}
    assert events["stitch_start"]["t"] >= 0.3
    # the executor starts when the operator is back, then aligns onto the stitch's start
    assert events["align_start"]["t"] == pytest.approx(0.3, abs=1e-9)
    assert " in 0.250 s" in events["align_start"]["detail"]
    # the whole stitch and its settling, past the run's time bound: the run goes on while the
    # absence has moved the stitch's end
    scenario = LoadScenario(scenario_name="exp1")
    assert events["stitch_end"]["t"] + scenario.settle_time > scenario.simulated_time_bound()
    assert s["sim_time_s"] == pytest.approx(events["stitch_end"]["t"] + scenario.settle_time, abs=1e-6)
    assert s["stitch_progress_final"] == 1.0


def test_a_pinch_outside_the_grasp_tolerances_closes_the_jaws_on_nothing_and_says_so():
    """An operator whose hand puts the jaws 8 mm off the needle (across it) pinches there: the jaws
    close on nothing, the summary and the event say how far they were."""
    s = run("operator: {hand_position_error: [0.008, 0.0, 0.0]}\nreach_timeout: 2.5").summary
    check_safe(s)
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "closed_on_nothing", s["outcome_detail"]
    assert s["closed_on_nothing"] == 1 and s["grasp_time_s"] is None
    close = s["jaw_closes"][0]
    assert not close["on_needle"]
    outside = (close["position_error_m"] >= 0.002, close["angle_error_rad"] >= 0.15, close["speed_m_s"] >= 0.01)
    assert any(outside)
    event = next(e for e in s["events"] if e["event"] == "jaws_closed_on_nothing")
    assert event["t"] == close["t"] and event["detail"].startswith("the jaws closed on nothing")


def test_a_divergence_against_the_mtm_stops_says_so():
    """The paper's exp. 3 scene on the dVRK's range: the optimizer's grasp (a turn of the roll away)
    maps to a handle pose beyond the MTM's range; the guidance holds joints 2 and 3 against their
    stops (the model's limits) until the loop diverges. The verdict names the stops, not the hand."""
    from drake_suture.kinematics import mtm
    from drake_suture.run import run_scenario

    r = run_scenario(LoadScenario(scenario_name="exp3", scenario_text="psm_joint_limits: dvrk"), None, plots=False)
    s = r.summary
    assert s["outcome"] == "aborted" and s["outcome_reason"] == "unstable", s["outcome_detail"]
    assert "against its joint stops (joint 2, 3) under the guidance" in s["outcome_detail"]
    t, x = r.logs["mtm_state"]
    q = x[(t > s["aborted_at_s"] - 0.5) & (t < s["aborted_at_s"] - 0.1), :7]  # its last half second but the blow-up
    assert len(q) and np.all(np.abs(q[:, 1] - mtm.LOWER_LIMITS[1]) < 0.01) and np.all(np.abs(q[:, 2] - mtm.UPPER_LIMITS[2]) < 0.01)
