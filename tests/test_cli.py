"""The command line as a user meets it: the real entry point in a subprocess.

Verdicts and exit codes, strict JSON, output folders checked first and replaced
atomically, interrupted runs, contained faults.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drake_suture import cli
from drake_suture.results.files import OutputFolder, dumps
from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario

EXE = str(Path(sys.executable).with_name("drake-suture"))
FAR_STITCH = ("scene: {stitch: {p_i: [0.92, -0.08, -0.106], p_e: [1.14, -0.08, -0.106], "
              "c: [1.03, -0.08, -0.105]}}")


def _reject_constant(name):
    raise ValueError(f"not strict JSON: {name}")


def strict_loads(text: str):
    """json.loads that rejects NaN / Infinity / -Infinity (RFC 8259)."""
    return json.loads(text, parse_constant=_reject_constant)


def drake_suture(*args, timeout=120):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=timeout)


def test_strict_json_rejects_what_python_writes():
    with pytest.raises(ValueError):
        strict_loads(json.dumps({"x": float("nan")}))
    assert strict_loads(dumps({"x": float("nan"), "y": [float("inf"), 1.0]})) == {"x": None, "y": [None, 1.0]}


def test_experiment_1_verdict_last_line_and_strict_summary(tmp_path):
    r = drake_suture("run", "exp1", "--out", str(tmp_path / "e1"), "--no-plots")
    assert r.returncode == 0, r.stderr  # the run finished: 0 whatever the verdict
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("outcome: joint_limit: held at a joint limit during the stitch (joint 4:")
    s = strict_loads((tmp_path / "e1" / "summary.json").read_text())
    assert s["outcome"] == "joint_limit" and s["saturated_joints"] == [4] and s["stitch_progress_final"] == 1.0


def test_no_grasp_summary_is_strict_json_with_nulls_and_a_reason(tmp_path):
    r = drake_suture("run", "exp3", "--out", str(tmp_path / "far"), "--no-plots",
                     "--override", FAR_STITCH + "\nreach_timeout: 0.5")
    assert r.returncode == 0, r.stderr
    s = strict_loads((tmp_path / "far" / "summary.json").read_text())
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "out_of_reach"
    assert s["min_joint_margin_fraction"] is None and s["max_tip_error_m"] is None
    assert s["optimizer"]["status"] == "infeasible_start"
    assert "no_grasp (out_of_reach)" in r.stdout.strip().splitlines()[-1]


def test_optimize_json_is_strict_for_an_infeasible_start():
    r = drake_suture("optimize", "exp3", "--z0", "1", "0", "--json")
    assert r.returncode == 0, r.stderr
    result = strict_loads(r.stdout)
    assert result["status"] == "infeasible_start" and result["cost"] is None


@pytest.mark.parametrize("make_out, message", [
    (lambda d: "", "--out must name a folder; got an empty path"),
    (lambda d: (d / "file.txt").write_text("x") and str(d / "file.txt"), "is a file, not a folder"),
    (lambda d: "/proc/1/no/such", "cannot"),
])
@pytest.mark.parametrize("command", [["run", "exp3"], ["step-response", "--force", "1", "0", "0"],
                                     ["demo"]])
def test_bad_out_is_refused_before_anything_is_simulated(tmp_path, make_out, message, command, monkeypatch):
    r = drake_suture(*command, "--out", make_out(tmp_path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "--out" in lines[0], r.stderr
    assert not list(tmp_path.glob(".*partial*"))
    # The same command in this process, with every simulator the commands use refused: the check on
    # --out comes before anything is built or simulated.
    from drake_suture import demo, haptics, run

    def no_simulator(*args, **kwargs):
        raise AssertionError("a Simulator was built before --out was checked")

    for module in (run, haptics, demo):
        monkeypatch.setattr(module, "Simulator", no_simulator)
    assert cli.main([*command, "--out", make_out(tmp_path)]) == 2


def _old_run(folder: Path) -> dict:
    folder.mkdir()
    old = {"summary.json": '{"old": true}', "meshcat.html": "old replay"}
    for name, text in old.items():
        (folder / name).write_text(text)
    return old


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_leaves_the_previous_contents_untouched(tmp_path, sig, code):
    out = tmp_path / "out"
    old = _old_run(out)
    # (a 10 s settle makes the run last well beyond the signal, however fast or loaded the machine)
    p = subprocess.Popen([EXE, "run", "exp3", "--out", str(out), "--override", "settle_time: 10"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".out.partial-*")) and time.time() < deadline:  # the run has started
        time.sleep(0.05)
    time.sleep(1.0)  # in the simulation
    p.send_signal(sig)
    outs, err = p.communicate(timeout=60)
    assert p.returncode == code, (err, outs[-600:])
    assert "interrupted" in err and "keeps its previous contents" in err
    assert {f.name for f in out.iterdir()} == set(old)
    assert all((out / name).read_text() == text for name, text in old.items())
    assert not list(tmp_path.glob(".out.*"))  # no staging folder left behind


def test_a_run_replaces_the_previous_set_keeping_the_folders_mode_and_link(tmp_path):
    real = tmp_path / "real"
    _old_run(real)
    real.chmod(0o750)
    (tmp_path / "link").symlink_to(real)
    r = drake_suture("run", "exp1", "--out", str(tmp_path / "link"))
    assert r.returncode == 0, r.stderr
    names = {f.name for f in real.iterdir()}
    # the new set; the old run's replay (not produced by this run) gone
    assert {"summary.json", "joints.png", "tip_error.png", "joint_velocities.png", "tip_path.png"} <= names
    assert "meshcat.html" not in names
    assert strict_loads((real / "summary.json").read_text())["scenario"] == "exp1"
    assert (tmp_path / "link").is_symlink() and (real.stat().st_mode & 0o777) == 0o750
    assert not list(tmp_path.glob(".*partial*"))


def test_a_folder_with_other_files_or_the_current_folder_is_refused(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    r = drake_suture("run", "exp3", "--out", str(mine))
    assert r.returncode == 2 and "holds files this package did not write (notes.txt)" in r.stderr
    assert [f.name for f in mine.iterdir()] == ["notes.txt"]
    r = subprocess.run([EXE, "step-response", "--force", "1", "0", "0", "--out", "."], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "is (or holds) the current folder" in r.stderr
    new = tmp_path / "new"
    assert drake_suture("demo", "--out", str(new), "--duration", "0.05").returncode == 0
    assert (new.stat().st_mode & 0o777) == 0o777 & ~_umask()
    # bad input after the folder is checked leaves nothing behind
    assert drake_suture("step-response", "--force", "1", "0", "0", "--duration", "0.5",
                        "--out", str(tmp_path / "sr")).returncode == 2
    assert drake_suture("demo", "--duration", "0", "--out", str(tmp_path / "d")).returncode == 2
    assert not list(tmp_path.glob(".*partial*"))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_output_folder_commit_and_discard(tmp_path):
    target = tmp_path / "a" / "b"
    out = OutputFolder(target)
    (out.path / "summary.json").write_text("{}")
    assert not target.exists()  # nothing visible before the commit
    out.commit()
    assert (target / "summary.json").read_text() == "{}"
    again = OutputFolder(target)
    (again.path / "summary.json").write_text('{"new": 1}')
    again.discard()
    assert (target / "summary.json").read_text() == "{}" and not list(target.parent.glob(".b.*"))


def _fail_the_stitch_at(monkeypatch, t_fail: float):
    from drake_suture.systems.stitch import StitchExecutor

    update = StitchExecutor._update

    def failing(self, context, discrete_state):
        if context.get_time() >= t_fail:
            raise RuntimeError("injected solver failure. More text that the user need not read.")
        update(self, context, discrete_state)

    monkeypatch.setattr(StitchExecutor, "_update", failing)


def test_a_fault_mid_run_is_an_aborted_verdict_with_what_and_when(tmp_path, monkeypatch):
    _fail_the_stitch_at(monkeypatch, 0.5)
    result = run_scenario(LoadScenario(scenario_name="exp1"), tmp_path / "out", plots=False)
    s = result.summary
    assert s["outcome"] == "aborted" and s["outcome_reason"] == "simulation_error"
    assert 0.5 <= s["aborted_at_s"] < 0.51
    assert "injected solver failure." in s["outcome_detail"] and "More text" not in s["outcome_detail"]
    assert 0.45 < s["stitch_progress_final"] < 0.55
    assert strict_loads((tmp_path / "out" / "summary.json").read_text())["outcome"] == "aborted"


def test_cli_reports_an_aborted_run_in_one_line_and_exits_1(tmp_path, monkeypatch, capsys):
    _fail_the_stitch_at(monkeypatch, 0.2)
    assert cli.main(["run", "exp1", "--out", str(tmp_path / "o"), "--no-plots"]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("outcome: aborted (simulation_error): the simulation failed (RuntimeError: injected")
    assert "(at t = 0.200 s)" in out[-1]


def test_an_internal_error_is_one_line_and_exit_1_with_traceback_under_debug(monkeypatch, capsys):
    import drake_suture.kinematics.grasp as grasp

    def broken(*args, **kwargs):
        raise RuntimeError("something broke\nsecond line")

    monkeypatch.setattr(grasp, "optimize", broken)
    assert cli.main(["optimize", "exp3"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["drake-suture: failed: RuntimeError: something broke (run with --debug for the traceback)"]
    assert cli.main(["optimize", "exp3", "--debug"]) == 1
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_help_documents_the_exit_status():
    r = drake_suture("run", "--help")
    assert r.returncode == 0
    for line in ("exit status:", "0    the run finished", "2    bad input", "130  interrupted (SIGINT); 143"):
        assert line in r.stdout


def test_no_guidance_reaches_for_the_operators_own_grasp(tmp_path):
    r = drake_suture("run", "exp3", "--no-guidance", "--no-plots", "--out", str(tmp_path / "ng"))
    assert r.returncode == 0, r.stderr
    s = strict_loads((tmp_path / "ng" / "summary.json").read_text())
    # the operator's own grasp, [0.15, 0], is experiment 1's: it runs the roll into its limit
    assert s["grasp_z"] == pytest.approx([0.15, 0.0], abs=2e-3)
    assert s["outcome"] == "joint_limit" and s["saturated_joints"] == [4]
    assert s["min_guidance_gain_before_grasp"] == 0.0


def test_a_biased_tracker_says_why_there_was_no_grasp():
    s = run_scenario(LoadScenario(scenario_name="exp3", scenario_text="tracker: {jumps: [[0.0, 60.0, 0.008, 0.0, 0.0]]}\nreach_timeout: 2.0"),
                     None, plots=False).summary
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "jaws_not_within_tolerance"
    c = s["closest_approach"]
    assert 0.004 < c["position_error_m"] < 0.0085  # the jaws went to the biased estimate
    assert f"{c['position_error_m'] * 1e3:.2f} mm" in s["outcome_detail"]
    est = re.search(r"the tracked needle pose was ([0-9.]+) mm from the true one", s["outcome_detail"])
    assert est and 7.0 < float(est.group(1)) < 9.0  # the 8 mm bias, through the camera noise


def test_a_stale_estimate_at_the_end_of_the_reach_is_the_reason():
    """The tracker gone from 0.3 s and an operator whose hand misses the needle by 5 mm (it never
    closes the jaws): the guidance had faded out, and that is the reason given, before the miss."""
    s = run_scenario(LoadScenario(scenario_name="exp3", scenario_text="tracker: {dropouts: [[0.3, 60.0]]}\n"
                                  "reach_timeout: 1.5\noperator: {hand_position_error: [0.005, 0.0, 0.0]}"),
                     None, plots=False).summary
    assert s["outcome"] == "no_grasp" and s["outcome_reason"] == "estimate_stale"


def test_a_too_fast_stitch_is_not_reported_as_a_success():
    scene = ("scene: {grasp: [0.15, 0.0], stitch_duration: 0.1, stitch: {p_i: [-0.08, -0.08, -0.106], "
             "p_e: [0.14, -0.08, -0.106], c: [0.03, -0.08, -0.105]}}")
    s = run_scenario(LoadScenario(scenario_name="exp1", scenario_text=scene), None, plots=False).summary
    assert s["outcome"] in ("joint_limit", "path_lost") and s["max_tip_error_m"] > 0.05
    assert s["stitch_progress_final"] == 1.0
    assert {"1", "2", "3"} <= set(s["speed_limit_excursions_s"])  # the dVRK's velocity limits, exceeded


def test_a_diverging_hand_and_mtm_is_aborted_as_unstable_not_a_no_grasp():
    """An operator fighting the guidance with a rotational persistence beyond the Routh bound
    (300 N*m/(rad*s), 37x the default) drives the MTM wrist into a growing oscillation: the run must say so."""
    s = run_scenario(LoadScenario(scenario_name="exp3", scenario_text="operator: {compliance: 0.5, integral_gain: [2000, 300]}\nreach_timeout: 1.5"),
                     None, plots=False).summary
    assert s["outcome"] == "aborted" and s["outcome_reason"] == "unstable"
    assert "joint 5" in s["outcome_detail"] and "lower operator.integral_gain" in s["outcome_detail"]
    assert 0.5 < s["aborted_at_s"] < 1.0


def test_argument_errors_are_one_line_with_exit_2():
    for argv in (["run", "exp3", "--seed", "abc"], ["step-response", "--out", "x"], []):
        r = drake_suture(*argv)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "error:" in r.stderr and "--help" in r.stderr


def test_a_joint_at_its_plant_limit_is_a_joint_limit_verdict():
    """Experiment 2 at 0.1 s drives the insertion onto its limit in the plant (margin <= 0)
    without the executor's own saturation flag: the verdict still says joint_limit."""
    s = run_scenario(LoadScenario(scenario_name="exp2", scenario_text="scene: {stitch_duration: 0.1}"), None, plots=False).summary
    assert min(s["min_joint_margin_fraction"]) <= 0.0
    assert s["outcome"] == "joint_limit" and 3 in s["saturated_joints"]
