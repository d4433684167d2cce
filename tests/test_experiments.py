"""The paper's three experiments, end to end on the full diagram (SPEC §6)."""

import json

import numpy as np
import pytest

from drake_suture.kinematics import psm
from drake_suture.run import run_scenario
from drake_suture.diagram import MakeSutureDiagram
from drake_suture.scenario import LoadScenario

SPAN = psm.UPPER_LIMITS - psm.LOWER_LIMITS


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for k in (1, 2, 3):
        d = tmp_path_factory.mktemp(f"exp{k}")
        out[k] = (run_scenario(LoadScenario(scenario_name=f"exp{k}"), d), d)
    return out


def test_experiment_1_runs_into_the_roll_limit(runs):
    s = runs[1][0].summary
    assert s["outcome"] == "joint_limit" and s["stitch_progress_final"] == 1.0
    assert s["grasp_z"] == [0.15, 0.0]
    # joint 4 (the roll, which carries the needle's half turn in this scene) hits +180 deg
    assert s["saturated_joints"] == [4]
    assert s["max_tip_error_m"] > 0.005


def test_experiment_2_passes_a_singularity_without_saturating(runs):
    s2, s3 = runs[2][0].summary, runs[3][0].summary
    assert s2["saturated_joints"] == [] and s2["stitch_progress_final"] == 1.0
    # The speed peak asks the PSM's outer yaw for ~120x the dVRK's 3.32 N·m: the PD saturates there (the
    # plant clamps it to the hardware's effort) and the tip falls behind by ~29 mm, then recovers: more
    # than the default 2 mm path tolerance.
    spans = s2["psm_effort_saturated"]["1"]
    t_peak = s2["peak_speed_time_s"]
    near = sum(max(0.0, min(b, t_peak + 0.1) - max(a, t_peak - 0.1)) for a, b in spans)
    assert near > 0.1  # saturated for most of the 0.2 s around the speed peak
    assert s2["psm_effort_demand_fraction"][0] > 10
    assert 0.002 < s2["max_tip_error_m"] < 0.04 and s2["outcome"] == "path_lost"
    # the pass near the singularity drives joint 1 beyond the dVRK's velocity limit: flagged, at the peak
    assert any(a < s2["peak_speed_time_s"] < b for a, b in s2["speed_limit_excursions_s"]["1"])
    ratio = max(s2["peak_joint_speed_normalized"]) / max(s3["peak_joint_speed_normalized"])
    # the paper reports ~10x; this scene gives ~3.5x (see docs/experiments.md: the q1 limit of
    # +-60 deg bounds how close a stitch can pass the q2 = 90 deg singularity)
    assert ratio >= 3.5
    # the speed peak sits at the TOV-manipulability minimum (the singularity), the saturated PD's lag behind
    assert 0.0 <= s2["peak_speed_time_s"] - s2["min_tov_time_s"] < 0.05
    assert s2["min_tov_manipulability"] < 0.7 * s3["min_tov_manipulability"]


def test_experiment_3_guided_grasp_and_clean_stitch(runs):
    result, out = runs[3]
    s = result.summary
    opt = s["optimizer"]
    assert s["outcome"] == "completed" and s["stitch_progress_final"] == 1.0
    events = [e["event"] for e in s["events"] if not e["event"].startswith("hands_")]
    assert events == ["grasp", "align_start", "stitch_start", "stitch_end"]
    # the fully compliant hand moves with the cue and applies almost no force of its own, which
    # the hands-off detector cannot tell from no hand (systems/hand_contact.py): it reads off for
    # a span of the reach, the guidance fades and resumes, and the hand still grasps at z*
    assert all(b - a < 0.3 and b < s["grasp_time_s"] for a, b in s["hands_off_spans_s"])
    t_ev = {e["event"]: e["t"] for e in s["events"]}
    assert t_ev["stitch_start"] == pytest.approx(t_ev["grasp"] + 0.25)  # the alignment, its own phase
    assert t_ev["stitch_end"] == pytest.approx(t_ev["stitch_start"] + 1.0)
    assert s["sim_time_s"] == pytest.approx(t_ev["stitch_end"] + 0.2)  # + settle_time
    assert np.all(np.diff(opt["H"]) <= 1e-12)  # H non-increasing
    assert opt["status"] == "converged"
    # the guided operator ends within 0.01 in n and 0.06 rad in alpha of z* (the rotational cue is capped
    # at 0.12 N·m so that the MTM's wrist stays within its motors: 0.05 rad short of z*'s alpha)
    assert abs(s["grasp_z"][0] - opt["z_star"][0]) < 0.01
    assert abs(s["grasp_z"][1] - opt["z_star"][1]) < 0.06
    # the operator reaches at its own minimum-jerk pace while the capped guidance pulls its rotation
    # ahead (0.2-1.0 s): the controller, compensating the hand's torque on the light gimbal, asks the
    # MTM's joints 3, 5, 7 for up to 1.05x, 1.04x, 1.11x their maxima, and the plant clips them
    # (docs/fidelity.md, the guidance torque cap); the other joints stay inside
    demand = s["mtm_torque_demand_fraction"]
    assert set(s["mtm_torque_saturated"]) == {"3", "5", "7"} and max(demand) < 1.15, demand
    assert max(demand[i] for i in (0, 1, 3, 5)) < 1.0, demand
    assert len(s["mtm_torque_demand_fraction"]) == 7 and len(s["psm_effort_demand_fraction"]) == 6
    assert s["saturated_joints"] == []
    assert min(s["min_joint_margin_fraction"]) > 0.05
    # the trapezoidal stitch starts and stops within the PSM's efforts: no saturation, a sub-millimetre path
    assert s["stitch_profile"] == "trapezoid" and s["stitch_blend"] == 0.1
    assert s["max_tip_error_m"] <= 0.0005 and s["psm_effort_saturated"] == {}
    # guidance strongest early in the reach, decaying as the hand nears the optimum
    t, w = result.logs["rendered_wrench"]
    f = np.linalg.norm(w[:, :3], axis=1)
    reach = t < s["grasp_time_s"]
    k_peak = int(np.argmax(f * reach))
    assert t[k_peak] < 0.3 * s["grasp_time_s"]
    assert f[reach][-1] < 0.2 * f[k_peak]
    for name in ("joints.png", "tip_error.png", "joint_velocities.png", "tip_path.png",
                 "optimizer_guidance.png", "summary.json"):
        assert (out / name).stat().st_size > 1000, name
    assert json.loads((out / "summary.json").read_text())["scenario"] == "exp3"


def test_summaries_report_the_runs_against_the_dvrk_hardware(runs):
    """Table II runs with the paper's 1 s stitch: the pitch beyond the hardware's +-53 deg,
    the outer yaw beyond its velocity limit."""
    for k in (1, 2, 3):
        result = runs[k][0]
        s = result.summary
        assert s["psm_joint_limits"] == "paper" and s["stitch_timing"] == "fixed"
        assert s["stitch_duration_s"] == 1.0
        _, x = result.logs["psm_state"]
        q = x[:, :6]
        excursion = s["hardware_limit_excursion"]
        # the outer pitch goes down to -62.8 / -76.9 / -61.2 deg; the rest stays in the hardware's range
        assert excursion[1] == pytest.approx(psm.DVRK.lower[1] - q[:, 1].min(), abs=1e-12)
        assert excursion[1] == pytest.approx(np.deg2rad({1: 62.8, 2: 76.9, 3: 61.2}[k]) - 0.925025, abs=2e-3)
        assert excursion[:1] + excursion[2:] == [0.0] * 5
        fraction = s["stitch_speed_fraction_of_limit"]
        assert fraction == pytest.approx((np.asarray(s["peak_joint_speed"]) / psm.VELOCITY_LIMITS).tolist())
    # experiment 3's stitch asks the outer yaw for 3.89 rad/s per unit rate, 2.5x the dVRK's 1.57 rad/s (the
    # closed-form IK's figure), times the trapezoid's cruise rate 1 / (1 - 0.1)
    assert runs[3][0].summary["stitch_speed_fraction_of_limit"][0] == pytest.approx(3.89 / 0.9 / (np.pi / 2), rel=0.01)


def test_diagram_runs_the_papers_rates():
    diagram = MakeSutureDiagram(LoadScenario(scenario_name="exp3"))
    periods = {name: diagram.GetSubsystemByName(name).GetUniquePeriodicDiscreteUpdateAttribute().period_sec()
               for name in ("grasp_optimizer", "mtm_controller", "psm_follower", "stitch_executor")}
    assert periods == {"grasp_optimizer": 0.005, "mtm_controller": 0.005, "psm_follower": 0.001,
                       "stitch_executor": 0.001}
    assert diagram.GetSubsystemByName("station").GetSubsystemByName("plant").time_step() == 0.001


def test_logged_rates(runs):
    logs = runs[3][0].logs
    t, w = logs["rendered_wrench"]
    assert np.allclose(np.diff(t), 0.005)
    # the PSM command changes every 1 ms during the stitch
    t, cmd = logs["psm_command"]
    _, st = logs["stitching"]
    moving = st[1:, 0] > 0.5
    changes = np.any(np.diff(cmd, axis=0) != 0, axis=1)[moving]
    assert np.allclose(np.diff(t), 0.001) and changes.mean() > 0.99


def test_same_seed_same_summary_other_seed_same_outcome(runs):
    base = runs[3][0].summary
    again = run_scenario(LoadScenario(scenario_name="exp3"), None).summary
    other = run_scenario(LoadScenario(scenario_name="exp3", scenario_text="tracker: {seed: 7}"), None).summary
    drop = ("wall_time_s", "real_time_factor")
    assert {k: v for k, v in again.items() if k not in drop} == {k: v for k, v in base.items() if k not in drop}
    assert other["grasp_z"] != base["grasp_z"]  # the noise differs...
    assert abs(other["grasp_z"][0] - base["grasp_z"][0]) < 0.01  # ...the outcome does not
    assert abs(other["grasp_z"][1] - base["grasp_z"][1]) < 0.02
    assert other["saturated_joints"] == [] and other["max_tip_error_m"] < 0.002


def test_psm_effort_demand_is_what_the_plant_applies(runs):
    """The PD demand recomputed from the logs (metrics.effort_summary) clamped to the limits equals the plant's own
    net actuation of the step, to rounding, in every experiment."""
    from drake_suture.results.metrics import psm_effort_demand
    from drake_suture.kinematics.psm import DVRK_EFFORT_LIMITS

    limit = np.array(DVRK_EFFORT_LIMITS["psm"])
    for k in (1, 2, 3):
        logs = runs[k][0].logs
        t, x = logs["psm_state"]
        _, demand = psm_effort_demand(t, x, logs["psm_command"][1], logs["psm_feedforward"][1], 0.001)
        applied = logs["psm_net_actuation"][1][1:]  # reported after the step it was applied over
        np.testing.assert_allclose(np.clip(demand, -limit, limit), applied, atol=1e-9)
        assert np.all(np.abs(applied) <= limit + 1e-12)


def test_effort_metrics_reject_bad_input():
    from drake_suture.results.metrics import effort_summary, psm_effort_demand

    t = np.arange(4) * 0.001
    x, cmd, ff = np.zeros((4, 12)), np.zeros((4, 12)), np.zeros((4, 6))
    with pytest.raises(ValueError, match="h must be > 0"):
        psm_effort_demand(t, x, cmd, ff, 0.0)
    with pytest.raises(ValueError, match="psm logs must be"):
        psm_effort_demand(t, x, cmd, np.zeros((4, 7)), 0.001)
    with pytest.raises(ValueError, match="sampled at the plant step"):
        psm_effort_demand(t * 5, x, cmd, ff, 0.001)
    with pytest.raises(ValueError, match=r"logs is missing \['mtm_torque_demand'"):
        effort_summary({}, 0.001)
    # at rest on target the demand is the feedforward alone
    ff[:, 1] = 0.7
    _, demand = psm_effort_demand(t, x, cmd, ff, 0.001)
    np.testing.assert_array_equal(demand[:, 1], 0.7)


def test_the_committed_diagram_picture_is_the_current_wiring():
    """docs/diagram.dot (and the PNG made from it) are regenerated by `python -m drake_suture.diagram`."""
    from pathlib import Path

    from drake_suture.diagram import graphviz

    committed = (Path(__file__).resolve().parent.parent / "docs" / "diagram.dot").read_text()
    assert graphviz() == committed, "run `python -m drake_suture.diagram docs` to regenerate docs/diagram.*"


def test_logging_only_signals_computed_after_the_run_match_the_systems(runs, monkeypatch):
    """needle_tip_position (against the plant itself: the station with the logged PSM state and the
    needle locked at the grasp), and the executor's own progress / planned tip / TOV ports logged at
    1 kHz against derived_signals on the same logs."""
    import drake_suture.results.metrics as metrics_module
    import drake_suture.run as run_module
    from drake_suture.station.needle import close_gripper
    from drake_suture.station import BuildDvrkStation

    result = runs[3][0]
    scenario = LoadScenario(scenario_name="exp3")
    station = BuildDvrkStation(scenario)
    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    close_gripper(plant, pc, station.needle, result.summary["grasp_z"])
    t, x = result.logs["psm_state"]
    _, tip = result.logs["needle_tip_position"]
    for k in np.linspace(np.searchsorted(t, result.summary["grasp_time_s"]) + 1, len(t) - 1, 7).astype(int):
        plant.SetPositions(pc, plant.GetModelInstanceByName("psm"), x[k, :6])
        X_WN = station.diagram.GetOutputPort("needle.measured_cp").Eval(context)
        np.testing.assert_allclose(tip[k], X_WN.multiply([0.0, scenario.scene.radius, 0.0]), atol=1e-12)

    extra = ["stitch_progress", "needle_tip_desired", "tov_manipulability"]
    monkeypatch.setattr(run_module, "_FAST", run_module._FAST + extra)
    captured = {}
    derived = metrics_module.derived_signals

    def keep(scenario, executor, logs, grasp_z, t_grasp):
        captured.update({name: logs[name][1].copy() for name in extra})
        return derived(scenario, executor, logs, grasp_z, t_grasp)

    monkeypatch.setattr(metrics_module, "derived_signals", keep)
    again = run_scenario(scenario, None, plots=False)
    for name in extra:
        np.testing.assert_allclose(again.logs[name][1], captured[name], rtol=0, atol=1e-12, equal_nan=True,
                                   err_msg=name)


def test_a_completed_verdict_says_where_the_stitch_went_beyond_the_dvrk(runs):
    """exp3 completes against the paper's limits; its detail says the dVRK could not have made it
    (joint 1 at 2.7x its velocity limit on the trapezoid's cruise, joint 2 past its range), the outcome itself unchanged."""
    s = runs[3][0].summary
    assert s["outcome"] == "completed" and s["outcome_reason"] is None
    assert s["outcome_detail"].endswith("no joint at a limit (beyond the dVRK's limits: speed joint 1 2.7×, "
                                        "joint 2 1.1×; range joint 2 by 8.2°)"), s["outcome_detail"]
    from drake_suture.results.verdict import beyond_dvrk

    assert beyond_dvrk([0.5] * 6, [0.0] * 6) is None
    assert beyond_dvrk(None, [0, 0, 0.004, 0, 0, 0]) == "beyond the dVRK's limits: range joint 3 by 4.0 mm"


def test_the_figures_draw_the_path_tolerance_and_label_the_grasp(runs, tmp_path, monkeypatch):
    from drake_suture.results import plots

    result, _ = runs[3]
    scenario = LoadScenario(scenario_name="exp3")
    seen = {}

    def recording_save(fig, path, note=None):
        seen[path.name] = [(line.get_label(), list(line.get_ydata())) for ax in fig.axes for line in ax.get_lines()]
        return original(fig, path, note)

    original = plots._save
    monkeypatch.setattr(plots, "_save", recording_save)
    plots.write_figures(result.summary, result.logs, scenario, tmp_path)
    tolerance = [y for label, y in seen["tip_error.png"] if label == "path_tolerance (2.00 mm)"]
    assert tolerance and tolerance[0] == [2.0, 2.0]
    grasp = f"grasp (t = {result.summary['grasp_time_s']:.2f} s)"
    assert sum(label == grasp for label, _ in seen["joints.png"]) == 6  # one line a joint, in the legend
