"""A needle lying anywhere, figures in the stitch's plane, docs/scenarios.md's library example run
verbatim, its fields table generated, and the reachability check before the reach."""

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw

from drake_suture.results import plots
from drake_suture.kinematics import psm
from drake_suture.kinematics.grasp import reachability
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.run import run_scenario
from drake_suture.scenario import FIELD_UNITS, LoadScenario, config_fields, fields_table

SCENARIOS_DOC = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def _block(marker: str) -> str:
    text = SCENARIOS_DOC.read_text()
    return text[text.index(f"<!-- {marker} -->") + len(f"<!-- {marker} -->"):text.index(f"<!-- /{marker} -->")]


def _gripper_world(scene, q) -> np.ndarray:
    """F_e in the world (4×4) at PSM configuration ``q``: the plant's own kinematics chain, X_W0 FK X_TE."""
    return scene.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(q) @ scene.X_TE


def _at(logs, name, t):
    times, data = logs[name]
    return data[int(np.argmin(np.abs(times - t)))]


def _check_carried_and_stitched(result, scenario):
    """The grasp happened on the needle where it lay, the needle was carried, the stitch done."""
    s, logs, scene = result.summary, result.logs, scenario.scene
    X_WN = scene.needle_pose.GetDeterministicValue().GetAsMatrix4()
    rec = s["scene"]["needle_pose"]
    assert rec["default"] is False and np.allclose(rec["translation"], X_WN[:3, 3], atol=1e-12)
    assert np.allclose(RollPitchYaw(np.deg2rad(rec["rpy_deg"])).ToRotationMatrix().matrix(), X_WN[:3, :3], atol=1e-9)
    # the jaws, from the logged PSM joints, at the grasp: on the needle where it lies (within tolerance)
    t_grasp, z = s["grasp_time_s"], np.array(s["grasp_z"])
    assert t_grasp is not None
    X_WE = _gripper_world(scene, _at(logs, "psm_state", t_grasp)[:6])
    X_WE_needle = X_WN @ grasp_transform(z, scene.radius)
    assert np.linalg.norm(X_WE[:3, 3] - X_WE_needle[:3, 3]) < scenario.grasp_position_tolerance + 1e-4
    # ... which is far from the stitch's start (the grasp is not where the stitch begins)
    X_start = scene.stitch_geometry().needle_pose(0.0) @ grasp_transform(z, scene.radius)
    assert np.linalg.norm(X_WE[:3, 3] - X_start[:3, 3]) > 0.05
    # carried: at the stitch's start the jaws hold the needle's start pose, tip at p_i
    # (the hands-off detector's reading of the fully compliant hand is test_experiments')
    events = {e["event"]: e for e in s["events"] if not e["event"].startswith("hands_")}
    assert list(events) == ["grasp", "align_start", "stitch_start", "stitch_end"]
    t0 = events["stitch_start"]["t"]
    assert t0 - t_grasp >= 0.25
    X_held = _gripper_world(scene, _at(logs, "psm_state", t0)[:6]) @ np.linalg.inv(grasp_transform(z, scene.radius))
    tip = X_held[:3, :3] @ [0.0, scene.radius, 0.0] + X_held[:3, 3]
    assert np.linalg.norm(tip - np.asarray(scene.stitch.p_i)) < scenario.path_tolerance
    # the joints inside the limits the whole run, and the stitch completed
    q = logs["psm_state"][1][:, :6]
    limits = scenario.joint_limits()
    assert np.all(q > limits.lower) and np.all(q < limits.upper)
    assert s["outcome"] == "completed", s["outcome_detail"]


def test_the_docs_library_example_runs_verbatim(tmp_path, monkeypatch):
    """docs/scenarios.md's block, exec'd as written: a needle 10 cm away and turned 30° about z, a stitch
    turned 37° about z; grasped where it lies, carried, stitched; figures titled with the name; the
    tip path in the stitch's plane has the true radius."""
    code = re.search(r"```python\n(.*?)```", _block("library-example"), re.S).group(1)
    titles = []
    save = plots._save

    def recording_save(fig, path, note=None):
        titles.append((path.name, [fig._suptitle.get_text() if fig._suptitle else ""]
                       + [ax.get_title() for ax in fig.axes]))
        assert note is None  # (a run that simulated something: no "nothing was simulated" note)
        return save(fig, path, note)

    monkeypatch.setattr(plots, "_save", recording_save)
    monkeypatch.setenv("DRAKE_SUTURE_FIGURE_WORKERS", "0")  # (drawn in this process, where the patch is)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "docs/scenarios.md library-example", "exec"), namespace)
    result, scenario = namespace["result"], namespace["scenario"]
    assert (tmp_path / "out" / "my_stitch" / "summary.json").exists()
    assert json.loads((tmp_path / "out" / "my_stitch" / "summary.json").read_text())["scenario"] == "my_stitch"
    _check_carried_and_stitched(result, scenario)
    # every figure names the scenario
    assert {name for name, _ in titles} >= {"joints.png", "tip_error.png", "joint_velocities.png", "tip_path.png"}
    for name, texts in titles:
        assert any("my_stitch" in t for t in texts), (name, texts)
    # tip_path.png's data: the planned arc in the figure's (u, v) has the true radius about c's (u, v)
    path = plots.tip_path_data(result.logs, scenario)
    radius = np.linalg.norm(np.subtract(scenario.scene.stitch.p_i, scenario.scene.stitch.c))
    c_uv = path["points"]["c"][:2]
    assert np.allclose(np.linalg.norm(path["planned_arc"][:, :2] - c_uv, axis=1), radius, rtol=0, atol=1e-12)
    assert np.abs(path["planned_arc"][:, 2]).max() < 1e-12 and np.abs(path["points"]["p_e"][2]) < 1e-12
    assert np.allclose(path["points"]["p_i"], 0.0, atol=1e-15) and path["points"]["p_e"][1] == pytest.approx(0, abs=1e-12)
    # a plot in the world's x-z plane would foreshorten it (the plane is turned 37° about z)
    arc_xz = np.array([scenario.scene.stitch_geometry().tip_position(float(s)) for s in np.linspace(0, 1, 201)])
    assert np.ptp(arc_xz[:, 0]) < 0.85 * np.ptp(path["planned_arc"][:, 0])
    # the logged (desired) tip during the stitch lies on that arc too
    assert np.allclose(np.linalg.norm(path["desired"][:, :2] - c_uv, axis=1), radius, atol=1e-9)


def test_a_needle_on_the_far_side_turned_is_grasped_there_carried_and_stitched():
    """Experiment 3's stitch with the needle lying 10 cm away on the insertion's side (8 cm in -x, 6 cm
    in +y), turned 60° about z (the YAML route)."""
    scenario = LoadScenario(scenario_name="exp3", scenario_text=(
        "scene: {needle_pose: {translation: [-0.05, -0.02, -0.105], rotation: !Rpy {deg: [-179.479, 0, -150]}}}"))
    result = run_scenario(scenario, out_dir=None, plots=False)
    _check_carried_and_stitched(result, scenario)
    # the needle body in the plant lay there before the grasp: the logged tip at t = 0 is its tip
    X_WN = scenario.scene.needle_pose.GetDeterministicValue()
    assert np.allclose(result.logs["needle_tip_position"][1][0], X_WN.multiply([0.0, scenario.scene.radius, 0.0]))


#: The shipped scene on the dVRK's range with the port 0.5 m above the stitch: out of reach.
_OUT_OF_REACH = "psm_joint_limits: dvrk\nscene: {rcm_position: [-0.024, 0.085, 0.4]}"


def test_no_feasible_grasp_ends_the_run_at_once_and_optimize_says_so(tmp_path):
    """A port placed 0.5 m above the stitch (every grasp needs more insertion than the dVRK's 0.24 m):
    no feasible grasp, no_grasp at t = 0, not after the timeout."""
    scenario = LoadScenario(scenario_name="exp3", scenario_text=_OUT_OF_REACH)
    check = reachability(scenario.scene, limits=scenario.joint_limits())
    assert not check.feasible and check.evaluated == 1 + 11 * 13
    # independent truth: the cost is infinite at every point of the scan (and the start)
    from drake_suture.kinematics.grasp import GraspProblem
    from drake_suture.kinematics.needle import Z_LOWER, Z_UPPER
    problem = GraspProblem(scenario.scene, limits=scenario.joint_limits())
    assert all(not np.isfinite(problem.cost([n, a])) for n in np.linspace(Z_LOWER[0], Z_UPPER[0], 11)
               for a in np.linspace(Z_LOWER[1], Z_UPPER[1], 13))
    s = run_scenario(scenario, out_dir=None, plots=False).summary
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "out_of_reach"
    assert s["sim_time_s"] == 0.0 and "11 x 13 scan" in s["outcome_detail"]
    assert s["events"][0]["event"] == "out_of_reach"
    r = subprocess.run([sys.executable, "-m", "drake_suture.cli", "optimize", "exp3", "--override",
                        _OUT_OF_REACH], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"outcome: no_grasp (out_of_reach): {check.detail}"
    # the shipped limits: feasible at the start, one evaluation
    ok = reachability(LoadScenario(scenario_name="exp3").scene)
    assert ok.feasible and ok.evaluated == 1


def test_a_needle_pose_out_of_reach_is_found_before_the_reach():
    scenario = LoadScenario(scenario_name="exp3", scenario_text=(
        "scene: {needle_pose: {translation: [1.5, 1.5, 1.5]}}"))
    check = reachability(scenario.scene, limits=scenario.joint_limits())
    assert not check.feasible and "needle's pose" in check.detail


def test_the_default_needle_pose_is_the_stitch_start_and_is_recorded():
    scene = LoadScenario(scenario_name="exp3").scene
    assert scene.needle_pose is None
    X = scene.needle_rest_pose().GetAsMatrix4()
    assert np.array_equal(X, scene.stitch_geometry().needle_pose(0.0))
    assert np.allclose(X[:3, :3] @ [0.0, scene.radius, 0.0] + X[:3, 3], scene.stitch.p_i, atol=1e-12)
    rec = scene.needle_pose_record()
    assert rec["default"] is True and np.allclose(rec["translation"], scene.stitch.c)


@pytest.mark.parametrize("override, message", [
    ("scene: {needle_pose: {translation: [0, 0, 5]}}", "scene: needle_pose.translation[2] must lie in [-2, 2] m; got 5"),
    ("scene: {needle_pose: {translation: [0, 0]}}",
     "scene.needle_pose.translation': expected a list of 3 finite numbers [m], got a list [0, 0]"),
    ("scene: {needle_pose: {translation: [0, a, 0]}}", "scene.needle_pose.translation[1]': expected a number, got 'a'"),
    ("scene: {needle_pose: {translation: [0, 0, 0], rotation: !Uniform {}}}",
     "scene.needle_pose.rotation': expected !Rpy {deg: [roll, pitch, yaw]}, !AngleAxis"),
    ("scene: {needle_pose: {base_frame: psm, translation: [0, 0, 0]}}",
     "scene: needle_pose.base_frame must be the world (omit it); got 'psm'"),
    ("scene: {needle_pose: {translaton: [0, 0, 0]}}", "unknown field 'scene.needle_pose.translaton'"),
    ("scene: {needle_pose: {translation: 5}}",
     "scene.needle_pose.translation': expected a list of 3 finite numbers [m], got 5"),
    ("scene: {needle_pose: {rotation: !Rpy {deg: [0, 0]}}}",
     "scene.needle_pose.rotation.deg': expected a list of 3 finite numbers [deg]"),
    ("scene: {needle_pose: {rotation: !Rpy {deg: [.nan, 0, 0]}}}",
     "scene.needle_pose.rotation.deg': expected a list of 3 finite numbers [deg]"),
    ("scene: {needle_pose: {rotation: !AngleAxis {angle_deg: 30, axis: [0, 0, 0]}}}",
     "scene.needle_pose.rotation.axis': expected a non-zero direction"),
    ("scene: {needle_pose: {rotation: !AngleAxis {angle_deg: 30, axis: [0, 0, 1e-300]}}}",
     "scene.needle_pose.rotation.axis': expected a non-zero direction"),
    ("scene: {needle_pose: {rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}}",
     "scene.needle_pose.rotation': expected !Rpy {deg: [roll, pitch, yaw]}"),
])
def test_a_bad_needle_pose_is_one_line_exit_2(override, message):
    r = subprocess.run([sys.executable, "-m", "drake_suture.cli", "optimize", "exp3", "--override", override],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr


def test_a_scenario_with_a_needle_pose_pickles_for_the_study_workers():
    import copy
    import pickle

    scenario = LoadScenario(scenario_name="exp3", scenario_text=(
        "scene: {needle_pose: {translation: [0.11, -0.02, -0.105], rotation: !Rpy {deg: [-179.5, 0, -60.3]}}}"))
    for other in (pickle.loads(pickle.dumps(scenario)), copy.deepcopy(scenario)):
        X, Y = (s.scene.needle_rest_pose().GetAsMatrix4() for s in (scenario, other))
        assert np.array_equal(X, Y) and other.validate() is other
    assert pickle.loads(pickle.dumps(LoadScenario(scenario_name="exp3"))).scene.needle_pose is None


def test_a_needle_pose_built_in_python_is_checked():
    scene = LoadScenario(scenario_name="exp3").scene
    with pytest.raises(ValueError, match="needle_pose must be a pydrake.common.schema.Transform"):
        dataclasses.replace(scene, needle_pose=RigidTransform())
    t = Transform()
    t.translation = [0.0, 0.0, np.nan]
    with pytest.raises(ValueError, match="needle_pose"):
        dataclasses.replace(scene, needle_pose=t)


def test_the_docs_fields_table_is_the_generated_one():
    assert _block("fields").strip() == fields_table()
    assert set(FIELD_UNITS) == {name for name, _, _ in config_fields()}
    r = subprocess.run([sys.executable, "-m", "drake_suture.scenario", "fields"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == fields_table()
    assert "| `scene.needle_pose` | `null` | m, deg |" in fields_table()



SIMS = Path(__file__).resolve().parents[1] / "sims" / "suture_sim.py"


def test_the_custom_scene_script_runs_and_reports(tmp_path):
    """sims/suture_sim.py: a needle placed by hand in Python, run, summary (no figures, to stay quick)."""
    r = subprocess.run([sys.executable, str(SIMS), "--out", str(tmp_path / "own"), "--no-plots",
                        "--needle", "0.11", "-0.02", "-0.105", "--needle-rpy-deg", "-179.5", "0", "-60"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "own" / "summary.json").read_text())
    assert s["scenario"] == "own_scene" and s["outcome"] == "completed", s["outcome_detail"]
    assert s["scene"]["needle_pose"]["translation"] == [0.11, -0.02, -0.105]
    task = [e["event"] for e in s["events"] if not e["event"].startswith("hands_")]
    assert task == ["grasp", "align_start", "stitch_start", "stitch_end"]
    assert r.stdout.strip().splitlines()[-1].startswith("outcome: completed: stitch at 100 %")
    bad = subprocess.run([sys.executable, str(SIMS), "--out", str(tmp_path / "bad"), "--needle", "0", "0", "9"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip() == (
        "suture_sim.py: error: needle_pose.translation[2] must lie in [-2, 2] m; got 9")


def test_a_joint_held_while_carrying_the_needle_is_named_so_not_the_stitch():
    from drake_suture.results.verdict import decide

    common = dict(aborted=None, grasped=True, no_grasp=None, saturated_joints=[6], max_tip_error=0.001,
                  tip_error_exceeded_at=None, progress_final=1.0, path_tolerance=0.002)
    carry = decide(saturated_spans={"6": [[0.996, 1.009]]}, stitch_start=2.023, **common)
    assert carry["outcome"] == "joint_limit" and "while carrying the needle to the stitch's start (joint 6" in carry["detail"]
    stitch = decide(saturated_spans={"6": [[2.1, 2.2]]}, stitch_start=2.023, **common)
    assert "during the stitch (joint 6" in stitch["detail"]
    both = decide(saturated_spans={"6": [[1.0, 2.2]]}, stitch_start=2.023, **common)
    assert "while carrying the needle to the stitch's start and during the stitch" in both["detail"]


def test_a_needle_pose_with_a_grasped_start_is_refused():
    with pytest.raises(ValueError, match="scene.needle_pose must be null when the run starts grasped"):
        LoadScenario(scenario_name="exp1", scenario_text="scene: {needle_pose: {translation: [0.5, 0.5, 0.5]}}")


def test_the_optimizer_only_takes_grasps_the_psm_can_take_where_the_needle_lies():
    """With a needle_pose, H is +inf where the grasp at the needle's pose needs a joint outside its
    range (checked against the IK of that pose), finite elsewhere; z* is such a grasp."""
    from drake_suture.kinematics import grasp, psm
    from drake_suture.kinematics.needle import grasp_transform

    s = LoadScenario(scenario_name="exp3", scenario_text="scene: {needle_pose: {translation: [0.049, -0.12, -0.113], "
                     "rotation: !Rpy {deg: [-152.7, 8.9, 30.6]}}}")
    scene = s.resolved_scene()
    problem = grasp.GraspProblem(scene, s.num_samples, s.lam, s.joint_limits())

    def takeable(z):
        X_WE = scene.needle_rest_pose().GetAsMatrix4() @ grasp_transform(np.asarray(z, float), scene.radius)
        sol = psm.inverse_kinematics_with_status(scene.tool_tip_pose_in_rcm(X_WE))
        q = sol.q[0]
        return sol.reachable[0] and any(psm.within_limits(q + [0, 0, 0, 2 * np.pi * k, 0, 0]) for k in (-1, 0, 1))

    z0 = [0.0, 0.0]
    assert not takeable(z0) and not np.isfinite(problem.evaluate(z0).cost)
    assert "where the needle lies" in problem.evaluate(z0).reason
    reach = grasp.reachability(scene, num_samples=s.num_samples, lam=s.lam, limits=s.joint_limits())
    assert reach.feasible and takeable(reach.z)
    result = grasp.optimize(scene, reach.z, num_samples=s.num_samples, lam=s.lam, limits=s.joint_limits())
    assert np.isfinite(result.cost) and takeable(result.z_star)


def test_an_infeasible_start_with_a_feasible_scan_grasp_seeds_the_optimizer(capsys):
    """A reversed stitch: z0 = [0, 0] crosses joint 6's limit, the scan finds a feasible grasp; optimize
    (and a run) start the descent there instead of stopping at infeasible_start."""
    from drake_suture.cli import main

    reverse = "scene: {stitch: {p_e: [-0.08, -0.08, -0.106], p_i: [0.14, -0.08, -0.106], c: [0.03, -0.08, -0.105]}}"
    assert main(["optimize", "exp3", "--override", reverse]) == 0
    out = capsys.readouterr().out
    assert "status converged" in out and "H(z*) = inf" not in out and "start: the optimizer's start z0 is infeasible" in out
    from drake_suture.run import prepare

    seeded, state, start = prepare(LoadScenario(scenario_name="exp3", scenario_text=reverse))
    assert state.unreachable is None and "the optimizer starts there" in start
    from drake_suture.kinematics.grasp import GraspProblem

    assert seeded.scene.z0 != [0.0, 0.0]
    assert np.isfinite(GraspProblem(seeded.resolved_scene()).evaluate(seeded.scene.z0).cost)
    untouched, _, none = prepare(LoadScenario(scenario_name="exp3"))  # a feasible z0 is kept
    assert none is None and untouched.scene.z0 == [0.0, 0.0]


def test_the_figures_of_a_run_that_simulated_nothing_say_why(tmp_path, monkeypatch):
    """An unreachable stitch ends at t = 0: every figure is still written (the documented set), each
    axes carrying the verdict, not an unexplained blank."""
    from drake_suture.results import plots
    from drake_suture.run import run_scenario

    notes = {}
    save = plots._save

    def keep(fig, path, note=None):
        notes[path.name] = (note, len(fig.axes))
        return save(fig, path, note)

    monkeypatch.setattr(plots, "_save", keep)
    monkeypatch.setenv("DRAKE_SUTURE_FIGURE_WORKERS", "0")  # (drawn in this process, where the patch is)
    r = run_scenario(LoadScenario(scenario_name="exp3", scenario_text=_OUT_OF_REACH), tmp_path / "o")
    assert r.summary["sim_time_s"] == 0.0 and r.summary["outcome_reason"] == "out_of_reach"
    assert set(notes) >= {"joints.png", "tip_error.png", "joint_velocities.png", "tip_path.png"}
    assert all(n == "nothing was simulated: no_grasp (out_of_reach) at t = 0 s" for n, _ in notes.values()), notes
    notes.clear()
    run_scenario(LoadScenario(scenario_name="exp1"), tmp_path / "e1")  # a run that simulated something
    assert notes and all(n is None for n, _ in notes.values()), notes
