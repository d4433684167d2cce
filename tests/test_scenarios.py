"""Scenarios by name: the shipped scenarios.yaml, LoadScenario, --scenario-file."""

import pytest

from drake_suture.cli import main
from drake_suture.scenario import LoadScenario, scenario_names

STITCH_EXP1 = {"p_i": [-0.08, -0.08, -0.106], "p_e": [0.14, -0.08, -0.106], "c": [0.03, -0.08, -0.105]}


def test_the_shipped_scenarios_are_the_papers_experiments():
    assert scenario_names() == ["exp1", "exp2", "exp3", "exp1_dvrk", "exp2_dvrk", "exp3_dvrk"]
    e1, e2, e3 = (LoadScenario(scenario_name=f"exp{k}") for k in (1, 2, 3))
    assert [s.name for s in (e1, e2, e3)] == ["exp1", "exp2", "exp3"]
    # SPEC §6: experiments 1 and 3 share a stitch, 2 is it moved 7 cm along y; 1 and 2 start grasped
    for s in (e1, e3):
        assert vars(s.scene.stitch) == STITCH_EXP1
    assert e2.scene.stitch.p_i == [-0.08, -0.01, -0.106] and e2.scene.stitch.c == [0.03, -0.01, -0.105]
    assert (e1.start_grasped, e2.start_grasped, e3.start_grasped) == (True, True, False)
    assert (e1.guidance, e2.guidance, e3.guidance) == (False, False, True)
    assert e1.scene.grasp == [0.15, 0.0] and e3.scene.grasp is None and e3.scene.z0 == [0.0, 0.0]
    assert e3.operator.intended_grasp == [0.15, 0.0] and e3.tracker.seed == 1


def test_overrides_edit_the_named_scenario():
    s = LoadScenario(scenario_name="exp1", scenario_text="scene: {stitch_duration: 2.0}\nsettle_time: 0.1")
    assert s.scene.stitch_duration == 2.0 and s.settle_time == 0.1 and s.scene.grasp == [0.15, 0.0]


def _file(tmp_path, text):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    return path


def test_a_users_file_with_anchors_and_its_errors(tmp_path):
    path = _file(tmp_path, f"_stitch: &s {STITCH_EXP1}\n"
                           "slow: {start_grasped: true, guidance: false, scene: {stitch: *s, grasp: [0.0, 1.0], "
                           "stitch_duration: 2.0}}\n"
                           "named: {name: other, scene: {stitch: *s}}\n")
    assert scenario_names(path) == ["slow", "named"]
    slow = LoadScenario(filename=path, scenario_name="slow")
    assert slow.name == "slow" and slow.scene.stitch_duration == 2.0 and vars(slow.scene.stitch) == STITCH_EXP1
    assert LoadScenario(filename=path, scenario_name="named").name == "other"
    with pytest.raises(ValueError, match="unknown scenario 'fast' in .*mine.yaml; known: slow, named"):
        LoadScenario(filename=path, scenario_name="fast")
    with pytest.raises(ValueError, match="scenario_name must name one of the scenarios"):
        LoadScenario(filename=path)
    bad = _file(tmp_path, "a: {guidance: true}\na: {guidance: false}\n")
    with pytest.raises(ValueError, match="duplicate key 'a' at line 2"):
        LoadScenario(filename=bad, scenario_name="a")
    wrong = _file(tmp_path, "a: {scene: {stitch_duration: 2.0}}\n")
    with pytest.raises(ValueError, match="invalid scenario 'a' .*'scene.stitch' is missing"):
        LoadScenario(filename=wrong, scenario_name="a")


def test_cli_runs_a_scenario_of_a_users_file(tmp_path, capsys):
    path = _file(tmp_path, f"slow: {{start_grasped: true, guidance: false, settle_time: 0.0, "
                           f"scene: {{stitch: {STITCH_EXP1}, grasp: [0.0, 1.0], stitch_duration: 0.3}}}}\n")
    assert main(["run", "slow", "--scenario-file", str(path), "--no-plots", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert '"scenario": "slow"' in out and out.strip().splitlines()[-1].startswith("outcome: ")
    assert main(["run", "exp9", "--out", str(tmp_path / "o")]) == 2
    assert "unknown scenario 'exp9' in (shipped); known: exp1, exp2, exp3" in capsys.readouterr().err
    assert main(["run", "slow", "--scenario-file", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "scenario file" in err and "none.yaml': cannot read it" in err


def test_hold_compensation_switch_reaches_the_controller_and_nothing_else():
    """``hold_compensation: false`` changes what the MTM renders, and only that: in experiment 1
    (the needle grasped from the start, the stitch driving the PSM) every PSM-side figure is
    bit-identical and the MTM-side ones differ."""
    import dataclasses

    from drake_suture.run import run_scenario

    timing = {"wall_time_s", "real_time_factor"}
    on = run_scenario(LoadScenario(scenario_name="exp1"), None, plots=False).summary
    off = run_scenario(dataclasses.replace(LoadScenario(scenario_name="exp1"), hold_compensation=False), None,
                       plots=False).summary
    changed = {k for k in on if k not in timing and on[k] != off[k]}
    assert changed and changed <= {"peak_guidance_force_n", "peak_guidance_torque_nm",
                                   "peak_guidance_force_rate_n_per_s", "mtm_max_speed_rad_s",
                                   "mtm_torque_demand_fraction", "mtm_torque_saturated"}
    assert off["outcome"] == on["outcome"] and off["max_tip_error_m"] == on["max_tip_error_m"]
    assert off["mtm_max_speed_rad_s"] != on["mtm_max_speed_rad_s"]
