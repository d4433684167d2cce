"""Bad configuration: every bad scenario / scene YAML fails with a ValueError
naming the field, before any diagram is built or simulated."""

import collections.abc
import copy
import dataclasses
import re
import typing

import numpy as np
import pytest
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

import drake_suture.diagram as diagram_module
import drake_suture.station as station_module
from drake_suture.scenario.fields import check_data, check_yaml
from drake_suture.diagram import MakeSutureDiagram
from drake_suture.scenario import OperatorConfig, SutureScenario, WrenchLimits, load_scenario, LoadScenario
from drake_suture.scenario.scene import Scene, StitchPoints, load_scene
from drake_suture.scenario.config import TrackerConfig

EXP1_STITCH = "{p_i: [-0.08, -0.08, -0.106], p_e: [0.14, -0.08, -0.106], c: [0.03, -0.08, -0.105]}"


def raises_exactly(fragment: str):
    """pytest.raises(ValueError) whose message contains ``fragment`` verbatim."""
    return pytest.raises(ValueError, match=re.escape(fragment))


# --- wrong types ---------------------------------------------------------------------

@pytest.mark.parametrize("yaml, message", [
    ("tracker: {period: fast}", "scenario field 'tracker.period': expected a number, got 'fast'"),
    ("plant_time_step: [0.001]", "scenario field 'plant_time_step': expected a number, got a list [0.001]"),
    ("guidance: maybe", "scenario field 'guidance': expected true or false, got 'maybe'"),
    ("guidance: 1", "scenario field 'guidance': expected true or false, got 1"),
    ("hold_compensation: sometimes", "scenario field 'hold_compensation': expected true or false, got 'sometimes'"),
    ("start_grasped: null", "scenario field 'start_grasped': expected true or false, got null"),
    ("name: 2.5", "scenario field 'name': expected a string, got 2.5"),
    ("num_samples: many", "scenario field 'num_samples': expected an integer, got 'many'"),
    ("lam: true", "scenario field 'lam': expected a number, got true"),
    ("reach_start_offset: 0.04", "scenario field 'reach_start_offset': expected a list of numbers, got 0.04"),
    ("reach_start_offset: [-0.04, a, 0]", "scenario field 'reach_start_offset[1]': expected a number, got 'a'"),
    ("operator: 5", "scenario field 'operator': expected a mapping of OperatorConfig fields, got 5"),
    ("operator: {stiffness: [300, stiff]}", "scenario field 'operator.stiffness[1]': expected a number, got 'stiff'"),
    ("operator: {seed: lucky}", "scenario field 'operator.seed': expected an integer, got 'lucky'"),
    ("tracker: {dropouts: [[0.1, later]]}", "scenario field 'tracker.dropouts[0][1]': expected a number, got 'later'"),
    ("tracker: {dropouts: [0.1, 0.2]}",
     "scenario field 'tracker.dropouts[0]': expected a list of numbers, got 0.1"),
    ("scene: 3", "scenario field 'scene': expected a mapping of Scene fields, got 3"),
    (f"scene: {{stitch_duration: fast, stitch: {EXP1_STITCH}}}",
     "scenario field 'scene.stitch_duration': expected a number, got 'fast'"),
    ("scene: {stitch: {p_i: [0, 0, x], p_e: [1, 0, 0], c: [0.5, 0, 0.1]}}",
     "scenario field 'scene.stitch.p_i[2]': expected a number, got 'x'"),
    (f"scene: {{grasp: [0.1, zero], stitch: {EXP1_STITCH}}}",
     "scenario field 'scene.grasp[1]': expected a number, got 'zero'"),
])
def test_wrong_type_names_the_field_the_type_and_the_value(yaml, message):
    with raises_exactly("invalid scenario YAML: " + message):
        load_scenario(yaml)
    # Drake alone does not say this (it names no field, lets the value through, or
    # for `operator: 5` raises a bare AssertionError).
    try:
        yaml_load_typed(schema=SutureScenario, data=yaml)
    except Exception as err:  # noqa: BLE001 - any error Drake raises
        assert message not in str(err)


def test_wrong_type_in_overrides_names_the_field():
    with raises_exactly("invalid scenario overrides YAML: scenario field 'tracker.seed': expected an integer, "
                        "got 'seven'"):
        LoadScenario(scenario_name="exp3", scenario_text="tracker: {seed: seven}")


def test_what_drake_accepts_is_accepted():
    s = load_scenario("lam: 1e-3\noptimizer_iterations_per_tick: 2.0\nnum_samples: '61'\nguidance: 'false'\n"
                      "tracker: {period: 3.3e-2}\n_template: &op {compliance: 0.5}\noperator: *op\n")
    assert (s.lam, s.optimizer_iterations_per_tick, s.num_samples, s.guidance) == (0.001, 2, 61, False)
    assert s.tracker.period == 0.033 and s.operator.compliance == 0.5
    assert isinstance(s.optimizer_iterations_per_tick, int) and isinstance(s.num_samples, int)


# --- unknown fields --------------------------------------------------------------------

@pytest.mark.parametrize("yaml, message", [
    ("operator: {stifness: [300, 1]}",
     "scenario: unknown field 'operator.stifness' (did you mean 'stiffness'? known: intended_grasp, stiffness, "
     "damping,"),
    ("bogus: 1", "scenario: unknown field 'bogus' (known: name, scene, start_grasped,"),
    ("tracker: {perod: 0.033}", "scenario: unknown field 'tracker.perod' (did you mean 'period'? known: period,"),
    (f"scene: {{radius: 0.1, stitch: {EXP1_STITCH}}}", "scenario: unknown field 'scene.radius' ("),
    ("scene: {stitch: {p_i: [0, 0, 0], p_e: [1, 0, 0], c: [0.5, 0, 0.1], centre: [0, 0, 0]}}",
     "scenario: unknown field 'scene.stitch.centre' (known: p_i, p_e, c)"),
])
def test_unknown_field_is_named_with_the_known_ones(yaml, message):
    with raises_exactly(message):
        load_scenario(yaml)


# --- missing fields (a struct given in part) --------------------------------------------

def test_partial_stitch_is_rejected_naming_the_missing_point():
    with raises_exactly("scenario field 'scene.stitch.c' is missing: a stitch needs p_i, p_e and c"):
        load_scenario("scene: {stitch: {p_i: [-0.08, -0.08, -0.106], p_e: [0.14, -0.08, -0.106]}}")
    with raises_exactly("scene field 'stitch.p_e' is missing: a stitch needs p_i, p_e and c"):
        load_scene("stitch: {p_i: [-0.08, -0.08, -0.106], c: [0.03, -0.08, -0.105]}")
    # in overrides too: editing one point of a stitch is not a stitch
    with_scene = yaml_dump_typed(dataclasses.replace(LoadScenario(scenario_name="exp1"), scene=LoadScenario(scenario_name="exp1").scene))
    with raises_exactly("scenario field 'scene.stitch.p_i' is missing"):
        load_scenario(with_scene, "scene: {stitch: {c: [0.03, -0.08, -0.104]}}")


def test_scene_in_a_scenario_must_give_its_stitch():
    message = "scenario field 'scene.stitch' is missing: a scene given in a scenario replaces the default scene"
    with raises_exactly(message):
        load_scenario("scene: {grasp: [0.0, -0.31]}")  # would silently run the default (experiment 1's) stitch
    with raises_exactly(message):
        load_scenario("scene: {}")
    # overrides of a scenario edit its scene: a grasp alone is fine there
    assert LoadScenario(scenario_name="exp2", scenario_text="scene: {grasp: [0.0, -0.3]}").scene.stitch == LoadScenario(scenario_name="exp2").scene.stitch


def test_a_complete_scene_is_accepted_and_overrides_edit_an_existing_scene():
    s = load_scenario(f"name: mine\nscene: {{grasp: [0.1, 0.0], stitch: {EXP1_STITCH}}}")
    assert s.name == "mine" and s.scene.stitch.c == [0.03, -0.08, -0.105]
    with_scene = yaml_dump_typed(dataclasses.replace(LoadScenario(scenario_name="exp2"), scene=LoadScenario(scenario_name="exp2").scene))
    edited = load_scenario(with_scene, "scene: {grasp: [0.05, -0.2]}")
    assert edited.scene.grasp == [0.05, -0.2]
    assert edited.scene.stitch == LoadScenario(scenario_name="exp2").scene.stitch  # the scene's own stitch, not a default


# --- out of range: negative radius, non-positive / NaN values ----------------------------

@pytest.mark.parametrize("overrides, message", [
    (f"scene: {{needle_radius: -0.1, stitch: {EXP1_STITCH}}}", "scene: needle_radius must lie in (0, 0.5] m; got -0.1"),
    (f"scene: {{needle_radius: 0, stitch: {EXP1_STITCH}}}", "scene: needle_radius must lie in (0, 0.5] m; got 0"),
    (f"scene: {{needle_radius: .nan, stitch: {EXP1_STITCH}}}",
     "scenario field 'scene.needle_radius': expected a number, got NaN"),
    (f"scene: {{stitch_duration: -1, stitch: {EXP1_STITCH}}}", "scene: stitch_duration must lie in [0.05, 30] s; got -1"),
    ("plant_time_step: 0", "plant_time_step must lie in [0.0001, 0.002] s; got 0"),
    ("teleop_period: -0.001", "teleop_period must lie in (0, 0.01] s; got -0.001"),
    ("guidance_period: .nan", "scenario field 'guidance_period': expected a number, got NaN"),
    ("lam: nan", "scenario field 'lam': expected a number, got NaN"),
    ("tracker: {period: 0}", "tracker.period must lie in (0, 0.2] s; got 0"),
    ("tracker: {position_noise: -0.001}", "tracker.position_noise must lie in [0, 0.01] m; got -0.001"),
    ("tracker: {seed: -1}", "tracker.seed must be an integer >= 0; got -1"),
    ("lam: 0", "lam must lie in (0, 1000]; got 0"),
    ("lam: -24", "lam must lie in (0, 1000]; got -24"),
    ("num_samples: 2", "num_samples must be an integer in [3, 1001]; got 2"),
    ("optimizer_iterations_per_tick: 0", "optimizer_iterations_per_tick must be an integer in [1, 100]; got 0"),
    ("operator: {stiffness: [300, 0]}", "operator.stiffness[1] (rotational) must lie in (0, 20] N*m/rad; got 0"),
    ("operator: {stiffness: [-300, 1]}", "operator.stiffness[0] (translational) must lie in (0, 5000] N/m; got -300"),
    ("operator: {stiffness: [300]}", "operator.stiffness must be a list of 2 numbers; got 1 entries: [300.0]"),
    ("operator: {damping: [-1, 0.05]}", "operator.damping[0] (translational) must lie in [0, 100] N*s/m; got -1"),
    ("operator: {damping: [10, .inf]}", "operator.damping[1] (rotational) must lie in [0, 0.5] N*m*s/rad; got inf"),
    ("operator: {reach_duration: 0}", "operator.reach_duration must lie in [0.1, 10] s; got 0"),
    ("operator: {compliance: 1.5}", "operator.compliance must lie in [0, 1]; got 1.5"),
    ("operator: {tremor_amplitude: -1}", "operator.tremor_amplitude must lie in [0, 10] N; got -1"),
    ("operator: {start_time: .inf}", "operator.start_time must lie in [0, 10] s; got inf"),
    ("operator: {seed: -3}", "operator.seed must be an integer >= 0; got -3"),
    ("operator: {intended_grasp: [1.5, 0]}", "operator.intended_grasp: n = 1.5 is outside its bound [0, 1]"),
    ("clik_gain: 2500", "clik_gain must lie in (0, 2000) 1/s (clik_gain * teleop_period < 2 for a stable CLIK); got 2500"),
    ("clik_gain: 0", "clik_gain must lie in (0, 2000) 1/s"),
    ("settle_time: -0.1", "settle_time must lie in [0, 10] s; got -0.1"),
    ("reach_timeout: .inf", "reach_timeout must lie in (0, 30] s; got inf"),
    ("grasp_position_tolerance: 0", "grasp_position_tolerance must lie in (0, 0.01] m; got 0"),
    ("guidance_length_scale: -0.1", "guidance_length_scale must lie in [0.01, 1] m; got -0.1"),
    ("reach_start_offset: [0, 0]", "reach_start_offset must be a list of 3 numbers; got 2 entries: [0.0, 0.0]"),
    ("stitch_blend: 0", "stitch_blend must lie in (0, 0.5]; got 0"),
    ("stitch_blend: 0.75", "stitch_blend must lie in (0, 0.5]; got 0.75"),
    ("name: ' '", "name must be a non-empty string"),
    ("start_grasped: true", "start_grasped needs scene.grasp"),  # experiment 3's grasp is optimized
])
def test_out_of_range_value_names_the_field_and_the_range(overrides, message):
    with raises_exactly(message):
        LoadScenario(scenario_name="exp3", scenario_text=overrides)


@pytest.mark.parametrize("overrides, message", [
    ("wrench_limits: {max_force: 0}", "wrench_limits.max_force must lie in (0, 20] N; got 0"),
    ("wrench_limits: {max_torque_rate: -3}", "wrench_limits.max_torque_rate must lie in (0, 100] N*m/s; got -3"),
    ("wrench_limits: {max_forse: 4}", "unknown field 'wrench_limits.max_forse' (did you mean 'max_force'?"),
    ("guidance_max_estimate_age: 0", "guidance_max_estimate_age must lie in (0, 60] s; got 0"),
    ("guidance_fade_time: -0.3", "guidance_fade_time must lie in [0, 10] s; got -0.3"),
    ("operator: {shove: [0.5, -1, 0, 0, 1]}", "operator.shove duration must lie in [0, 60] s; got -1"),
    ("operator: {let_go_time: .inf}", "operator.let_go_time (or None) must lie in [0, 60] s; got inf"),
    ("operator: {let_go_time: soon}", "scenario field 'operator.let_go_time': expected a number or null, got 'soon'"),
    ("operator: {absent_spans: [[0.5]]}", "operator.absent_spans must be [start, end] lists; operator.absent_spans[0] "
     "must be a list of 2 numbers"),
    ("operator: {absent_spans: [[0.1, .nan]]}", "scenario field 'operator.absent_spans[0][1]': expected a number, got NaN"),
])
def test_safety_settings_are_checked_when_loading(no_diagram, overrides, message):
    with raises_exactly(message):
        LoadScenario(scenario_name="exp3", scenario_text=overrides)
    assert not no_diagram


def test_negative_radius_in_a_scene_yaml():
    with raises_exactly("needle_radius must lie in (0, 0.5] m; got -0.1"):
        load_scene(f"needle_radius: -0.1\nstitch: {EXP1_STITCH}\n")


# --- rates: multiples of the plant step ------------------------------------------------

@pytest.mark.parametrize("overrides, message", [
    ("teleop_period: 0.0015", "teleop_period (0.0015 s) must be a whole multiple of plant_time_step (0.001 s)"),
    ("guidance_period: 0.0055", "guidance_period (0.0055 s) must be a whole multiple of plant_time_step (0.001 s)"),
    ("tracker: {period: 0.0335}", "tracker.period (0.0335 s) must be a whole multiple of plant_time_step (0.001 s)"),
    # a period shorter than the step is not a multiple either
    ("plant_time_step: 0.002", "teleop_period (0.001 s) must be a whole multiple of plant_time_step (0.002 s)"),
    ("{plant_time_step: 0.002, teleop_period: 0.002, guidance_period: 0.005}",
     "guidance_period (0.005 s) must be a whole multiple of plant_time_step (0.002 s)"),
    ("{plant_time_step: 0.002, teleop_period: 0.002, guidance_period: 0.006, tracker: {period: 0.033}}",
     "tracker.period (0.033 s) must be a whole multiple of plant_time_step (0.002 s)"),
])
def test_rate_not_a_multiple_of_the_plant_step(overrides, message):
    with raises_exactly(message):
        LoadScenario(scenario_name="exp3", scenario_text=overrides)


def test_rates_that_are_multiples_are_accepted():
    s = LoadScenario(scenario_name="exp3", scenario_text="{teleop_period: 0.002, guidance_period: 0.01, tracker: {period: 0.034}}")
    assert (s.teleop_period, s.guidance_period, s.tracker.period) == (0.002, 0.01, 0.034)


# --- before anything is simulated --------------------------------------------------------

@pytest.fixture
def no_diagram(monkeypatch):
    """Fails the test if a diagram builder or a plant is created."""
    built = []

    def forbidden(*args, **kwargs):
        built.append(args)
        raise AssertionError("a diagram was built from a bad scenario")

    monkeypatch.setattr(diagram_module, "DiagramBuilder", forbidden)
    monkeypatch.setattr(station_module, "DiagramBuilder", forbidden)
    monkeypatch.setattr(station_module, "AddMultibodyPlant", forbidden)
    return built


@pytest.mark.parametrize("overrides", [
    "tracker: {period: fast}", "operator: {stifness: [1, 2]}", "scene: {grasp: [2.0, 0]}",
    "teleop_period: 0.0015", "lam: -1",
])
def test_errors_come_from_loading_not_from_building(no_diagram, overrides):
    with pytest.raises(ValueError) as info:
        LoadScenario(scenario_name="exp3", scenario_text=overrides)
    assert not no_diagram
    frames = {entry.name for entry in info.traceback}
    assert "_with_overrides" in frames and "MakeSutureDiagram" not in frames


def test_a_scenario_made_in_python_is_validated_before_building(no_diagram):
    bad = dataclasses.replace(LoadScenario(scenario_name="exp3"), guidance_period=0.0025)
    with raises_exactly("guidance_period (0.0025 s) must be a whole multiple of plant_time_step"):
        MakeSutureDiagram(bad)
    assert not no_diagram


# --- the checker itself -----------------------------------------------------------------

def test_checker_walks_drake_config_structs_and_reports_the_root():
    with raises_exactly("simulator field 'max_step_size': expected a number, got 'big'"):
        check_data({"max_step_size": "big"}, SimulatorConfig, "simulator")
    with raises_exactly("simulator: unknown field 'acuracy' (did you mean 'accuracy'?"):
        check_data({"acuracy": 1e-3}, SimulatorConfig, "simulator")
    check_data({"accuracy": 1e-3, "integration_scheme": "runge_kutta3"}, SimulatorConfig, "simulator")
    with raises_exactly("scene YAML must be a mapping of Scene fields; got null"):
        check_yaml("# nothing but a comment\n", Scene, "scene")
    assert check_yaml("z0: [0.1, 0]\n", Scene, "scene") == {"z0": [0.1, 0]}


# --- duplicate YAML keys -------------------------------------------------------------------

@pytest.mark.parametrize("text, key, line, first", [
    ("{guidance: true, guidance: false}", "guidance", 1, 1),
    ("operator: {compliance: 1, compliance: 0}", "operator.compliance", 1, 1),
    ("guidance: true\nreach_timeout: 5\nguidance: false\n", "guidance", 3, 1),
    ("operator:\n  compliance: 1\n  reach_duration: 1.5\n  compliance: 0\n", "operator.compliance", 4, 2),
    ("tracker:\n  dropouts: [[0.1, 0.2]]\n  period: 0.033\ntracker: {period: 0.066}\n", "tracker", 4, 1),
    (f"scene:\n  stitch: {EXP1_STITCH}\n  grasp: [0.1, 0]\n  grasp: [0.2, 0]\n", "scene.grasp", 4, 3),
    ("scene:\n  stitch:\n    p_i: [0, 0, 0]\n    p_e: [1, 0, 0]\n    c: [0.5, 0, 0.1]\n    p_i: [0, 0, 1]\n",
     "scene.stitch.p_i", 6, 3),
    ("tracker: {jumps: [[0.1, 0.2, 0, 0, 0]]}\nwrench_limits:\n  max_force: 4\n  'max_force': 2\n",
     "wrench_limits.max_force", 4, 3),  # quoted or not, the same key
])
def test_duplicate_key_is_an_error_naming_the_key_and_its_line(text, key, line, first):
    # PyYAML alone accepts each of these, the last value silently winning
    yaml.safe_load(text)
    message = f"scenario: duplicate key '{key}' at line {line} (first given at line {first})"
    with raises_exactly("invalid scenario YAML: " + message):
        load_scenario(text)
    with raises_exactly("invalid scenario overrides YAML: " + message):
        LoadScenario(scenario_name="exp3", scenario_text=text)


def test_drake_alone_lets_the_last_duplicate_win():
    """What the check prevents: without it the run would go unguided, silently."""
    assert yaml_load_typed(schema=SutureScenario, data="{guidance: true, guidance: false}").guidance is False


def test_duplicate_key_in_a_scene_yaml_names_the_key_the_line_and_the_file(tmp_path):
    with raises_exactly("invalid scene YAML (text): scene: duplicate key 'name' at line 3 (first given at line 1)"):
        load_scene(f"name: a\nstitch: {EXP1_STITCH}\nname: b\n")
    path = tmp_path / "twice.yaml"
    path.write_text(f"stitch_duration: 2.0\nstitch:\n  p_i: [-0.08, -0.08, -0.106]\n  p_e: [0.14, -0.08, -0.106]\n"
                    f"  c: [0.03, -0.08, -0.105]\n  c: [0.03, -0.08, -0.104]\n")
    with raises_exactly(f"invalid scene YAML ({path}): scene: duplicate key 'stitch.c' at line 6 "
                        "(first given at line 5)"):
        load_scene(path)


def test_keys_that_only_look_alike_and_merge_keys_are_not_duplicates():
    # the same key in different mappings, and a key next to a merge (<<) overriding the merged one
    s = load_scenario("tracker: {seed: 1, period: 0.033}\n"
                      "_template: &op {compliance: 0.5, reach_duration: 2.0, seed: 2}\n"
                      "operator: {<<: *op, compliance: 0.2}\n")
    assert (s.tracker.seed, s.operator.seed, s.operator.compliance, s.operator.reach_duration) == (1, 2, 0.2, 2.0)


def test_the_cli_reports_a_duplicate_key_in_one_line(tmp_path, capsys, monkeypatch):
    from drake_suture.cli import main

    monkeypatch.setattr(diagram_module, "DiagramBuilder", _forbidden)
    assert main(["run", "exp3", "--out", str(tmp_path / "out"), "--override", "{guidance: true, guidance: false}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "duplicate key 'guidance' at line 1" in err and err.startswith("drake-suture: error:")


def _forbidden(*args, **kwargs):
    raise AssertionError("a diagram was built from a bad scenario")


# --- the Python API: validate() names the field for wrong types ------------------------------

def _config_classes() -> list:
    """SutureScenario and every config dataclass nested in it, walked from the type hints."""
    found, todo = [], [SutureScenario]
    while todo:
        cls = todo.pop(0)
        if cls in found:
            continue
        found.append(cls)
        for hint in typing.get_type_hints(cls).values():
            for h in (hint,) + typing.get_args(hint):
                if dataclasses.is_dataclass(h) and isinstance(h, type):
                    todo.append(h)
    return found


CONFIG_CLASSES = _config_classes()
#: list fields whose empty value means "none" (no shove, no dropouts, ...)
EMPTY_OK = {"shove", "oscillation", "absent_spans", "dropouts", "nan_spans", "jumps", "wrong_frame_spans"}


def _scenario_with(cls, name: str, value) -> SutureScenario:
    """A valid scenario (experiment 3, its scene given) whose ``cls`` section has ``name = value``.

    The value is set on a copy without construction (``Scene.__post_init__`` validates)."""
    def setting(obj):
        obj = copy.copy(obj)
        object.__setattr__(obj, name, value)
        return obj

    s = dataclasses.replace(SutureScenario(), scene=LoadScenario(scenario_name="exp3").scene)
    if cls is SutureScenario:
        return setting(s)
    section = {OperatorConfig: "operator", TrackerConfig: "tracker", WrenchLimits: "wrench_limits",
               Scene: "scene"}.get(cls)
    if section is not None:
        return dataclasses.replace(s, **{section: setting(getattr(s, section))})
    assert cls is StitchPoints, f"a new config class {cls.__name__}: add it here"
    scene = copy.copy(s.scene)
    scene.stitch = setting(scene.stitch)
    return dataclasses.replace(s, scene=scene)


def _wrong_values(hint, name: str) -> list:
    """Values of the wrong type for a field of type ``hint``."""
    origin = typing.get_origin(hint)
    optional = origin is typing.Union and type(None) in typing.get_args(hint)
    inner = [a for a in typing.get_args(hint) if a is not type(None)][0] if optional else hint
    is_list = typing.get_origin(inner) in (list, collections.abc.Sequence)
    wrong = [{}, object()]
    if not optional:
        wrong.append(None)
    if inner is not str:
        wrong.append("abc")
    if inner is not bool:
        wrong.append(True)
    if is_list:
        wrong += [5.0, ["abc"], [None], [{}]]
        if name not in EMPTY_OK:
            wrong.append([])
    else:
        wrong.append([])
    if inner in (float, int):
        wrong += [[1.0], np.array([1.0, 2.0])]
    if inner is int:
        wrong.append(2.5)
    return wrong


def _show_id(value) -> str:
    return "object()" if type(value) is object else repr(value)  # (an object's repr holds its address)


SWEEP = [pytest.param(cls, f.name, value, id=f"{cls.__name__}.{f.name}={_show_id(value)}"[:80])
         for cls in CONFIG_CLASSES
         for f in dataclasses.fields(cls)
         for value in _wrong_values(typing.get_type_hints(cls)[f.name], f.name)]


def test_the_sweep_covers_every_config_class():
    assert {c.__name__ for c in CONFIG_CLASSES} == {"SutureScenario", "OperatorConfig", "TrackerConfig",
                                                    "WrenchLimits", "Scene", "StitchPoints"}
    assert len(SWEEP) > 300
    SutureScenario().validate()  # the base the sweep edits is valid: each error comes from the bad value
    dataclasses.replace(SutureScenario(), scene=LoadScenario(scenario_name="exp3").scene).validate()


@pytest.mark.parametrize("cls, name, value", SWEEP)
def test_wrong_type_in_python_is_a_value_error_naming_the_field(cls, name, value):
    scenario = _scenario_with(cls, name, value)
    with pytest.raises(ValueError) as info:  # never AttributeError / TypeError from inside
        scenario.validate()
    assert name in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("make, name", [
    (lambda v: OperatorConfig(stiffness=v).validate(), "operator.stiffness"),
    (lambda v: TrackerConfig(period=v).validate(), "tracker.period"),
    (lambda v: WrenchLimits(max_force=v).validate(), "wrench_limits.max_force"),
    (lambda v: WrenchLimits(max_torque=v).validate(), "wrench_limits.max_torque"),
    (lambda v: Scene(stitch_duration=v), "stitch_duration"),  # Scene.__post_init__ validates
    (lambda v: Scene(stitch=v), "stitch"),
])
@pytest.mark.parametrize("value", [None, "abc", True, {}])
def test_each_config_class_validates_on_its_own(make, name, value):
    with pytest.raises(ValueError, match=re.escape(name)):
        make(value)


@pytest.mark.parametrize("kwargs, message", [
    (dict(operator=None), "operator must be an OperatorConfig; got None"),
    (dict(tracker=None), "tracker must be a TrackerConfig; got None"),
    (dict(wrench_limits={"max_force": 4.0}), "wrench_limits must be a WrenchLimits; got {'max_force': 4.0} (dict)"),
    (dict(scene="exp1"), "scene must be a Scene; got 'exp1' (str)"),
    (dict(plant_time_step="0.001"), "plant_time_step must be a number; got '0.001' (str)"),
    (dict(guidance=1), "guidance must be True or False; got 1"),
    (dict(name=True), "name must be a string; got True (bool)"),
    (dict(num_samples=51.0), "num_samples must be an integer; got 51.0"),
    (dict(reach_start_offset=[0.0, "a", 0.0]), "reach_start_offset[1] must be a number; got 'a' (str)"),
    (dict(reach_start_offset=[0.0, 0.0]), "reach_start_offset must be a list of 3 numbers; got 2 entries"),
    (dict(operator=OperatorConfig(stiffness=[300.0, 1.0, 1.0])), "operator.stiffness must be a list of 2 numbers"),
    (dict(operator=OperatorConfig(damping=[10.0, True])), "operator.damping[1] must be a number; got True (bool)"),
    (dict(operator=OperatorConfig(shove=[0.1, 0.2])), "operator.shove (t_start, duration, fx, fy, fz) must be a list "
                                                      "of 5 numbers; got 2 entries"),
    (dict(tracker=TrackerConfig(dropouts=[[0.1, "x"]])), "tracker.dropouts[0][1] must be a number; got 'x' (str)"),
    (dict(tracker=TrackerConfig(jumps=[[0.1, 0.2, 0.0]])), "tracker.jumps must be [t_start, t_end, dx, dy, dz] lists"),
    (dict(tracker=TrackerConfig(seed=1.0)), "tracker.seed must be an integer; got 1.0"),
])
def test_python_type_errors_name_the_field_the_type_and_the_value(kwargs, message):
    with raises_exactly(message):
        SutureScenario(**kwargs).validate()


def test_numpy_values_are_numbers_and_lists():
    s = SutureScenario(plant_time_step=np.float64(0.001), num_samples=np.int64(51),
                       reach_start_offset=np.array([-0.04, 0.0, 0.0]),
                       operator=OperatorConfig(stiffness=(300.0, 1.0), seed=np.int32(3)))
    assert s.validate() is s


@pytest.mark.parametrize("text, message", [
    ("a: [1", "scenario YAML does not parse: expected ',' or ']', but got '<stream end>' (while parsing a flow "
              "sequence) at line 1, column 6"),
    ("guidance: true\noperator:\n\tcompliance: 1\n", "scenario YAML does not parse: found character '\\t' that "
                                                    "cannot start any token (while scanning for the next token) at "
                                                    "line 3, column 1"),
    ("x: *nowhere", "scenario YAML does not parse: found undefined alias 'nowhere' at line 1, column 4"),
])
def test_a_yaml_syntax_error_is_one_line_with_its_line_and_column(text, message):
    with pytest.raises(ValueError) as info:
        load_scenario(text)
    assert str(info.value) == "invalid scenario YAML: " + message


@pytest.mark.parametrize("text", ["1: 2", "true: 1", "null: 1", "operator: {3: 1}"])
def test_a_key_that_is_not_a_string_is_a_value_error(text):
    with pytest.raises(ValueError, match="string"):
        load_scenario(text)
    with pytest.raises(ValueError, match="string"):
        LoadScenario(scenario_name="exp3", scenario_text=text)


def test_a_scenario_file_that_is_not_text_or_has_a_number_for_a_name(tmp_path):
    from drake_suture.scenario import LoadScenario

    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="not a YAML text file"):
        LoadScenario(filename=binary, scenario_name="a")
    numbered = tmp_path / "n.yaml"
    numbered.write_text("exp: {guidance: true}\n_x: 1\n")
    assert LoadScenario(filename=numbered, scenario_name="exp").guidance is True
