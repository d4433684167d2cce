"""Scene config, YAML loading and the experiment presets."""

import numpy as np
import pytest

from drake_suture.kinematics import psm
from drake_suture.scenario import LoadScenario
from drake_suture.scenario.scene import load_scene


def test_presets_match_the_paper():
    e1, e2, e3 = (LoadScenario(scenario_name=f"exp{k}").scene for k in (1, 2, 3))
    assert e1.grasp == [0.15, 0.0]
    assert e3.grasp is None and e3.z0 == [0.0, 0.0]
    np.testing.assert_allclose(e1.stitch.p_i, [-0.08, -0.08, -0.106])
    np.testing.assert_allclose(e2.stitch.c, [0.03, -0.01, -0.105])
    # one scene (RCM pose) for all three experiments
    for e in (e2, e3):
        assert e.rcm_position == e1.rcm_position and e.rcm_rpy_deg == e1.rcm_rpy_deg
    assert e1.radius == pytest.approx(0.110004545, abs=1e-8)


def test_an_unknown_scenario_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown scenario 'exp4'.*known: exp1, exp2, exp3"):
        LoadScenario(scenario_name="exp4")


def test_yaml_round_trip():
    e1 = LoadScenario(scenario_name="exp1").scene
    again = load_scene(e1.to_yaml())
    assert again == e1


def test_tool_tip_pose_puts_the_gripper_frame_on_the_grasp():
    e1 = LoadScenario(scenario_name="exp1").scene
    X_WE = e1.stitch_geometry().grasp_pose(0.0, e1.grasp)
    q = psm.inverse_kinematics(e1.tool_tip_pose_in_rcm(X_WE))
    X_W_T = e1.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(q)
    np.testing.assert_allclose(X_W_T @ e1.X_TE, X_WE, atol=1e-12)


@pytest.mark.parametrize("yaml, match", [
    ("needle_radius: -0.1\n", r"needle_radius must lie in \(0, 0.5\] m; got -0.1"),
    ("needle_radius: 0.05\n", "disagrees with the stitch"),
    ("grasp: [2.0, 0.0]\n", "grasp: n = 2 is outside"),
    ("z0: [0.5]\n", "z0 must be a list of 2 numbers"),
    ("stitch: {p_i: [0, 0, 0], p_e: [0, 0, 0], c: [0, 0, 1]}\n", "coincide"),
    ("stitch: {p_i: [-1, 0, 0], p_e: [1, 0, 0], c: [0, 0, 0]}\n", "collinear"),
    ("gripper_depth: 0.5\n", "gripper_depth must lie in"),
    ("stitch_duration: 0\n", r"stitch_duration must lie in \[0.05, 30\] s; got 0"),
    ("rcm_position: [0, 0]\n", "rcm_position must be a list of 3 numbers"),
    ("bogus_field: 1\n", "bogus_field"),
    ("stitch_duration: fast\n", "invalid scene YAML"),
    # the schema check names the field, the type expected and the value found
    ("stitch_duration: fast\n", r"scene field 'stitch_duration': expected a number, got 'fast'"),
    ("rcm_position: [0, zero, 0]\n", r"scene field 'rcm_position\[1\]': expected a number, got 'zero'"),
    ("rcm_rpy_deg: 90\n", r"scene field 'rcm_rpy_deg': expected a list of numbers, got 90"),
    ("grasp: 0.15\n", r"scene field 'grasp': expected a list of numbers or null, got 0.15"),
    ("z0: [a, 0]\n", r"scene field 'z0\[0\]': expected a number, got 'a'"),
    ("needle_radius: .nan\n", r"scene field 'needle_radius': expected a number, got NaN"),
    ("stitch: [0, 0, 0]\n", r"scene field 'stitch': expected a mapping of StitchPoints fields, got a list"),
    ("bogus_field: 1\n", r"scene: unknown field 'bogus_field' \(known: rcm_position, rcm_rpy_deg, stitch"),
    ("stitch: {p_i: [0, 0, 0], p_e: [1, 0, 0], c: [0, 1, 0], p_x: [0, 0, 0]}\n", r"unknown field 'stitch.p_x'"),
    # a stitch given in part would take the default (experiment 1) points for the rest
    ("stitch: {p_i: [0, 0, 0], p_e: [1, 0, 0]}\n", r"scene field 'stitch.c' is missing: a stitch needs p_i, p_e and c"),
    ("stitch: {c: [0.03, -0.08, -0.105]}\n", r"scene field 'stitch.p_i' is missing"),
    ("- 1\n", r"scene YAML must be a mapping of Scene fields; got a list \[1\]"),
    ("stitch: {p_i: [0, 0\n", r"scene YAML does not parse"),
])
def test_bad_scene_yaml_raises_naming_the_field(yaml, match):
    with pytest.raises(ValueError, match=match):
        load_scene(yaml)


def test_scene_file_errors_name_the_file_and_the_field(tmp_path):
    path = tmp_path / "bad_scene.yaml"
    path.write_text("stitch:\n  p_i: [-0.08, -0.08, -0.106]\n  p_e: [0.14, -0.08, -0.106]\n  c: [0.03, oops, -0.105]\n")
    with pytest.raises(ValueError, match=r"bad_scene.yaml\): scene field 'stitch.c\[1\]': expected a number, got 'oops'"):
        load_scene(path)
