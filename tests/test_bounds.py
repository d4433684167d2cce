"""Magnitude bounds at validation: every magnitude has a documented range, a
value at its bound is accepted, one beyond it is a ValueError naming the field and the
range, and a run's simulated time is bounded (``MAX_SIMULATED_TIME``)."""

import dataclasses
import re
from pathlib import Path
import typing

import numpy as np
import pytest

import drake_suture.haptics as haptics
import drake_suture.diagram as diagram_module
import drake_suture.scenario.config as scenario_module
from drake_suture.kinematics import psm
from drake_suture.cli import main
from drake_suture.haptics import run_step_response
from drake_suture.scenario import (MAX_SIMULATED_TIME, OperatorConfig, SutureScenario, WrenchLimits,
                                   LoadScenario)
from drake_suture.scenario.scene import Scene
from drake_suture.scenario.config import TrackerConfig

STITCH = "stitch: {p_i: [-0.08, -0.08, -0.106], p_e: [0.14, -0.08, -0.106], c: [0.03, -0.08, -0.105]}"


def scene(fields: str) -> str:
    """Overrides giving a complete scene (experiment 1's stitch) with ``fields``."""
    return f"scene: {{{fields}, {STITCH}}}"


# (accepted at the bound, just beyond it, the message's start)
EDGES = [
    ("reach_timeout: 30", "reach_timeout: 30.01", "reach_timeout must lie in (0, 30] s; got 30.01"),
    ("settle_time: 10", "settle_time: 10.01", "settle_time must lie in [0, 10] s"),
    (scene("stitch_duration: 0.05"), scene("stitch_duration: 0.049"), "scene: stitch_duration must lie in [0.05, 30] s"),
    (scene("stitch_duration: 0.1"), scene("stitch_duration: 0"), "scene: stitch_duration must lie in [0.05, 30] s"),
    (scene("stitch_duration: 29"), scene("stitch_duration: 30.5"), "scene: stitch_duration must lie in [0.05, 30] s"),
    ("plant_time_step: 0.0001", "plant_time_step: 0.00009", "plant_time_step must lie in [0.0001, 0.002] s"),
    ("{plant_time_step: 0.002, teleop_period: 0.002, guidance_period: 0.006, tracker: {period: 0.034}}",
     "{plant_time_step: 0.0025, teleop_period: 0.0025, guidance_period: 0.005, tracker: {period: 0.035}}",
     "plant_time_step must lie in [0.0001, 0.002] s"),
    ("{teleop_period: 0.01, clik_gain: 100}", "{teleop_period: 0.011, clik_gain: 100}",
     "teleop_period must lie in (0, 0.01] s"),
    ("guidance_period: 0.02", "guidance_period: 0.021", "guidance_period must lie in (0, 0.02] s"),
    ("clik_gain: 1999", "clik_gain: 2000", "clik_gain must lie in (0, 2000) 1/s (clik_gain * teleop_period < 2"),
    ("grasp_position_tolerance: 0.01", "grasp_position_tolerance: 0.0101", "grasp_position_tolerance must lie in (0, 0.01] m"),
    ("grasp_angle_tolerance: 1.5707", "grasp_angle_tolerance: 1.571", "grasp_angle_tolerance must lie in (0, 1.5708] rad"),
    ("grasp_speed_tolerance: 1", "grasp_speed_tolerance: 1.01", "grasp_speed_tolerance must lie in (0, 1] m/s"),
    ("guidance_length_scale: 0.01", "guidance_length_scale: 0.0099", "guidance_length_scale must lie in [0.01, 1] m"),
    ("guidance_length_scale: 1", "guidance_length_scale: 1.01", "guidance_length_scale must lie in [0.01, 1] m"),
    ("guidance_max_estimate_age: 60", "guidance_max_estimate_age: 60.1", "guidance_max_estimate_age must lie in (0, 60] s"),
    ("guidance_fade_time: 10", "guidance_fade_time: 10.1", "guidance_fade_time must lie in [0, 10] s"),
    ("optimizer_iterations_per_tick: 100", "optimizer_iterations_per_tick: 101",
     "optimizer_iterations_per_tick must be an integer in [1, 100]; got 101"),
    ("num_samples: 1001", "num_samples: 1002", "num_samples must be an integer in [3, 1001]; got 1002"),
    ("lam: 1000", "lam: 1000.5", "lam must lie in (0, 1000]"),
    ("reach_start_offset: [0.1, -0.1, 0]", "reach_start_offset: [0, 0, -0.11]",
     "reach_start_offset[2] must lie in [-0.1, 0.1] m"),
    ("operator: {stiffness: [5000, 20]}", "operator: {stiffness: [5001, 1]}",
     "operator.stiffness[0] (translational) must lie in (0, 5000] N/m"),
    ("operator: {stiffness: [300, 20]}", "operator: {stiffness: [300, 21]}",
     "operator.stiffness[1] (rotational) must lie in (0, 20] N*m/rad"),
    ("operator: {stiffness: [1e300, 1]}", "operator: {stiffness: [1e300, 1.0]}",  # far beyond any hand
     "operator.stiffness[0] (translational) must lie in (0, 5000] N/m; got 1e+300"),
    ("operator: {damping: [100, 0.5]}", "operator: {damping: [101, 0.05]}",
     "operator.damping[0] (translational) must lie in [0, 100] N*s/m"),
    ("operator: {damping: [0, 0]}", "operator: {damping: [10, 0.6]}",
     "operator.damping[1] (rotational) must lie in [0, 0.5] N*m*s/rad"),
    ("operator: {reach_duration: 0.1}", "operator: {reach_duration: 0.09}", "operator.reach_duration must lie in [0.1, 10] s"),
    ("operator: {reach_duration: 10}", "operator: {reach_duration: 10.1}", "operator.reach_duration must lie in [0.1, 10] s"),
    ("operator: {start_time: 10}", "operator: {start_time: 10.1}", "operator.start_time must lie in [0, 10] s"),
    ("operator: {tremor_amplitude: 10}", "operator: {tremor_amplitude: 1e300}",
     "operator.tremor_amplitude must lie in [0, 10] N; got 1e+300"),
    ("operator: {shove: [60, 0, 50, 0, 0]}", "operator: {shove: [60.1, 0, 1, 0, 0]}",
     "operator.shove t_start must lie in [0, 60] s"),
    ("operator: {shove: [0.5, 60, 0, 0, 1]}", "operator: {shove: [0.5, 61, 0, 0, 1]}",
     "operator.shove duration must lie in [0, 60] s"),
    ("operator: {shove: [0.5, 0.1, 40, 30, 0]}", "operator: {shove: [0.5, 0.1, 40, 31, 0]}",
     "operator.shove force |(fx, fy, fz)| must lie in [0, 50] N"),
    ("operator: {shove: [0.5, 0.1, 0, 0, 50]}", "operator: {shove: [0.5, 0.1, 0, 0, 1e300]}",
     "operator.shove force |(fx, fy, fz)| must lie in [0, 50] N; got 1e+300"),
    ("operator: {let_go_time: 60}", "operator: {let_go_time: 60.5}", "operator.let_go_time (or None) must lie in [0, 60] s"),
    ("operator: {let_go_time: 0}", "operator: {let_go_time: -1}", "operator.let_go_time (or None) must lie in [0, 60] s"),
    ("operator: {absent_spans: [[0, 60]]}", "operator: {absent_spans: [[0, 60.5]]}",
     "operator.absent_spans[0] end (start <= end) must lie in [0, 60] s"),
    ("operator: {absent_spans: [[0.5, 0.5]]}", "operator: {absent_spans: [[0.5, 0.4]]}",
     "operator.absent_spans[0] end (start <= end) must lie in [0.5, 60] s"),
    ("operator: {absent_spans: [[0, 1]]}", "operator: {absent_spans: [[-1, 1]]}",
     "operator.absent_spans[0] start must lie in [0, 60] s"),
    ("operator: {pinch_speed: 0.5}", "operator: {pinch_speed: 0}", "operator.pinch_speed must lie in (0, 0.5] m/s"),
    ("operator: {oscillation: [0, 60, 50, 100, 0, 0, 1]}", "operator: {oscillation: [0, 60.1, 5, 10, 0, 0, 1]}",
     "operator.oscillation t_end (>= t_start 0) must lie in [0, 60] s"),
    ("operator: {oscillation: [1, 1, 5, 10, 0, 0, 1]}", "operator: {oscillation: [1, 0.5, 5, 10, 0, 0, 1]}",
     "operator.oscillation t_end (>= t_start 1) must lie in [1, 60] s"),
    ("operator: {oscillation: [0, 1, 0, 10, 0, 0, 1]}", "operator: {oscillation: [0, 1, 51, 10, 0, 0, 1]}",
     "operator.oscillation amplitude must lie in [0, 50] N"),
    ("operator: {oscillation: [0, 1, 5, 100, 1, 1, 0]}", "operator: {oscillation: [0, 1, 5, 101, 0, 0, 1]}",
     "operator.oscillation frequency must lie in (0, 100] Hz"),
    ("operator: {oscillation: [0, 1, 5, 10, 0, 0, 1e-3]}", "operator: {oscillation: [0, 1, 5, 10, 0, 0, 0]}",
     "operator.oscillation direction (ax, ay, az) must be nonzero"),
    ("wrench_limits: {max_force: 20}", "wrench_limits: {max_force: 20.1}", "wrench_limits.max_force must lie in (0, 20] N"),
    ("wrench_limits: {max_torque: 1}", "wrench_limits: {max_torque: 1.1}", "wrench_limits.max_torque must lie in (0, 1] N*m"),
    ("wrench_limits: {max_force_rate: 2000}", "wrench_limits: {max_force_rate: 2001}",
     "wrench_limits.max_force_rate must lie in (0, 2000] N/s"),
    ("wrench_limits: {max_torque_rate: 100}", "wrench_limits: {max_torque_rate: 101}",
     "wrench_limits.max_torque_rate must lie in (0, 100] N*m/s"),
    ("tracker: {period: 0.2}", "tracker: {period: 0.201}", "tracker.period must lie in (0, 0.2] s"),
    ("tracker: {latency: 0.99}", "tracker: {latency: 1.023}", "tracker.latency must lie in [0, 1] s"),
    ("tracker: {position_noise: 0.01}", "tracker: {position_noise: 0.011}", "tracker.position_noise must lie in [0, 0.01] m"),
    ("tracker: {rotation_noise: 0.5}", "tracker: {rotation_noise: 0.51}", "tracker.rotation_noise must lie in [0, 0.5] rad"),
    ("tracker: {dropouts: [[0, 60]]}", "tracker: {dropouts: [[0, 61]]}",
     "tracker.dropouts[0] t_end (t_start <= t_end) must lie in [0, 60] s"),
    ("tracker: {nan_spans: [[0.5, 0.5]]}", "tracker: {nan_spans: [[0.5, 0.4]]}",
     "tracker.nan_spans[0] t_end (t_start <= t_end) must lie in [0.5, 60] s"),
    ("tracker: {wrong_frame_spans: [[0, 1]]}", "tracker: {wrong_frame_spans: [[-1, 1]]}",
     "tracker.wrong_frame_spans[0] t_start must lie in [0, 60] s"),
    ("tracker: {jumps: [[0.1, 0.2, 1, -1, 0]]}", "tracker: {jumps: [[0.1, 0.2, 0, 1e300, 0]]}",
     "tracker.jumps[0] offset[1] (dy) must lie in [-1, 1] m"),
    (scene("rcm_position: [2, -2, 0]"), scene("rcm_position: [0, 0, 2.1]"), "scene: rcm_position[2] must lie in [-2, 2] m"),
    (scene("rcm_rpy_deg: [360, -360, 0]"), scene("rcm_rpy_deg: [0, 361, 0]"),
     "scene: rcm_rpy_deg[1] must lie in [-360, 360] deg"),
    (scene("needle_radius: 0.11"), scene("needle_radius: 0.6"), "scene: needle_radius must lie in (0, 0.5] m"),
    ("scene: {stitch: {p_i: [-0.001, 0, 0], p_e: [0.001, 0, 0], c: [0, 0, 0.0005]}}",
     "scene: {stitch: {p_i: [-0.0005, 0, 0], p_e: [0.0005, 0, 0], c: [0, 0, 0.0002]}}",
     "scene: the stitch's needle radius |p_i - c| must lie in [0.001, 0.5] m"),
    ("scene: {stitch: {p_i: [-2, 0, 0], p_e: [-1.5, 0, 0], c: [-1.75, 0, 0.1]}}",
     "scene: {stitch: {p_i: [-2.1, 0, 0], p_e: [1.5, 0, 0], c: [0, 0, 0.1]}}",
     "scene: stitch.p_i[0] must lie in [-2, 2] m"),
]


@pytest.mark.parametrize("accepted, beyond, message", EDGES)
def test_a_value_at_its_bound_is_accepted_and_one_beyond_is_named_with_the_range(accepted, beyond, message):
    if "1e300" not in accepted:  # (the 1e300 cases have no accepted edge)
        LoadScenario(scenario_name="exp3", scenario_text=accepted)
    with pytest.raises(ValueError, match="^" + re.escape(message)):  # the field first, then its range
        LoadScenario(scenario_name="exp3", scenario_text=beyond)


def test_the_run_total_is_capped_at_max_simulated_time():
    assert MAX_SIMULATED_TIME == 60.0
    long_run = f"{{reach_timeout: 30, settle_time: 10, {scene('stitch_duration: 25')}}}"
    with pytest.raises(ValueError, match=re.escape(
            "the run's simulated time (reach_timeout 30 s + alignment 0.25 s + scene.stitch_duration 25 s + "
            "settle_time 10 s = 65.25 s) must be at most 60 s")):
        LoadScenario(scenario_name="exp3", scenario_text=long_run)
    # the same stitch without a reach (start grasped) fits
    s = LoadScenario(scenario_name="exp1", scenario_text=f"{{settle_time: 10, scene: {{stitch_duration: 25, grasp: [0.15, 0.0], {STITCH}}}}}")
    assert s.simulated_time_bound() == pytest.approx(35.25)
    # each part alone at its maximum, the total within the cap
    s = LoadScenario(scenario_name="exp3", scenario_text=f"{{reach_timeout: 30, settle_time: 4.75, {scene('stitch_duration: 25')}}}")
    assert s.simulated_time_bound() == pytest.approx(60.0)


def test_defaults_and_presets_validate_within_every_bound():
    for k in (1, 2, 3):
        s = LoadScenario(scenario_name=f"exp{k}")
        assert s.validate() is s and s.simulated_time_bound() <= MAX_SIMULATED_TIME
        assert LoadScenario(scenario_name=f"exp{k}").scene.validate() is not None
    for config in (SutureScenario(), OperatorConfig(), TrackerConfig(), WrenchLimits(), Scene()):
        assert config.validate() is config


def _config_classes() -> list:
    found, todo = [], [SutureScenario]
    while todo:
        cls = todo.pop(0)
        if cls not in found:
            found.append(cls)
            todo += [h for hint in typing.get_type_hints(cls).values() for h in (hint,) + typing.get_args(hint)
                     if dataclasses.is_dataclass(h) and isinstance(h, type)]
    return found


def test_every_numeric_field_declares_its_bound_and_the_docs_show_them():
    """Every magnitude a config takes declares its range and why in its dataclass field, once; the
    docs' bounds table is the one generated from those declarations."""
    missing = []
    for cls in _config_classes():
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for name, hint in typing.get_type_hints(cls).items():
            leaf = hint
            while typing.get_args(leaf) and not (dataclasses.is_dataclass(leaf) and isinstance(leaf, type)):
                leaf = [a for a in typing.get_args(leaf) if a is not type(None)][0]
            struct = getattr(leaf, "__fields__", None) is not None  # a Drake struct (scene.needle_pose)
            bound = fields[name].metadata.get("bound")
            if (leaf in (float, int) or struct) and (bound is None or not (bound.checked or bound.text) or not bound.why):
                missing.append(f"{cls.__name__}.{name}")
    assert not missing, f"fields without a declared bound: {missing}"
    docs = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    block = docs[docs.index("<!-- bounds -->") + len("<!-- bounds -->"):docs.index("<!-- /bounds -->")]
    assert block.strip() == scenario_module.bounds_table(), "run `python -m drake_suture.scenario bounds`"
    assert "| `operator.stiffness` | translational (0, 5000] N/m, rotational (0, 20] N·m/rad |" in block


def test_a_declared_bound_is_the_one_checked():
    """The range a field declares is the range validation holds it to (a value just inside each
    end accepted, one just beyond refused naming the field)."""
    checked = 0
    for name, f, _ in scenario_module.leaf_fields(SutureScenario):
        bound = f.metadata.get("bound")
        if bound is None or not bound.checked or bound.size is not None or bound.integer:
            continue
        section, _, leaf = name.rpartition(".")
        lows = [bound.low] if not bound.low_open else []
        for value, ok in [(bound.high, not bound.high_open), (bound.high * 1.001 + 1e-9, False)] + [
                (bound.low - abs(bound.low) * 0.001 - 1e-9, False)] + [(v, True) for v in lows]:
            s = dataclasses.replace(LoadScenario(scenario_name="exp3"))
            target = s
            for part in section.split(".") if section else []:
                target = getattr(target, part)
            setattr(target, leaf, float(value))
            shown = name if not section.startswith("scene") else name.removeprefix("scene.")
            own = re.compile(rf"(^|: ){re.escape(shown)} must (lie|be a number) in ")
            if ok:
                try:
                    s.validate()
                except ValueError as err:  # (a check across fields may object; this field's bound may not)
                    assert not own.search(str(err)), (name, value, err)
            else:
                with pytest.raises(ValueError) as err:
                    s.validate()
                assert own.search(str(err.value)), (name, value, err.value)
        checked += 1
    assert checked >= 25


# --- bad input on the command line: each a one-line error, exit 2, nothing simulated -------

@pytest.fixture
def nothing_built(monkeypatch):
    """A diagram built (a run or a step response started) fails the test instead of hanging it."""
    def forbidden(*args, **kwargs):
        raise AssertionError("something was built from bad input")

    monkeypatch.setattr(diagram_module, "DiagramBuilder", forbidden)
    monkeypatch.setattr(haptics, "DiagramBuilder", forbidden)


@pytest.mark.parametrize("argv, message", [
    (["run", "exp3", "--override", "operator: {tremor_amplitude: 1e300}"],  # was a Drake SimulationError
     "operator.tremor_amplitude must lie in [0, 10] N; got 1e+300"),
    (["run", "exp3", "--override", scene("stitch_duration: 1e300")],  # was a ZeroDivisionError in stitch.py
     "scene: stitch_duration must lie in [0.05, 30] s; got 1e+300"),
    (["run", "exp3", "--override", "{reach_timeout: 1e300, operator: {let_go_time: 0.2}}"],  # ran forever
     "reach_timeout must lie in (0, 30] s; got 1e+300"),
    (["run", "exp3", "--override", "operator: {stiffness: [1e300, 1.0]}"],  # was accepted silently
     "operator.stiffness[0] (translational) must lie in (0, 5000] N/m; got 1e+300"),
    (["run", "exp1", "--override", "settle_time: 1e300"], "settle_time must lie in [0, 10] s; got 1e+300"),
    (["step-response", "--force", "1e300", "0", "0"],  # was a RuntimeError traceback
     "force |(FX, FY, FZ)| must lie in [0, 20] N; got 1e+300"),
    (["step-response", "--force", "1", "0", "0", "--duration", "1e300"],  # ran forever
     "duration must lie in [1, 20] s"),
    (["step-response", "--force", "1", "0", "0", "--torque", "0", "3", "0"], "torque |(TX, TY, TZ)| must lie in [0, 2] N*m"),
    (["step-response", "--force", "1", "0", "0", "--time-step", "1e-6"], "time_step must lie in [0.0001, 0.002] s"),
    (["step-response", "--force", "1", "0", "0", "--observer", "--observer-gain", "2000"],
     "observer_gain must lie in (0, 2000) 1/s"),
])
def test_out_of_range_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys, nothing_built):
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("drake-suture: error: ")
    assert message in err


# --- at the bounds, runs are real and end --------------------------------------------------

def test_a_too_fast_stitch_is_accepted_runs_and_ends():
    """A ``stitch_duration: 0.1`` is a legitimate failing experiment: it runs (the
    joints far beyond their speed limits) within its bounded simulated time."""
    from drake_suture.run import run_scenario

    s = LoadScenario(scenario_name="exp1", scenario_text=f"scene: {{stitch_duration: 0.1, grasp: [0.15, 0.0], {STITCH}}}")
    result = run_scenario(s, None, plots=False)
    t, x = result.logs["psm_state"]
    assert 0.1 <= t[-1] <= s.simulated_time_bound() + 1e-9
    assert np.max(np.abs(x[:, 6:]) / psm.VELOCITY_LIMITS) > 2.0  # what makes it fail, for the verdict to see


def test_a_reach_whose_hand_lets_go_ends_at_its_timeout():
    from drake_suture.run import run_scenario

    s = LoadScenario(scenario_name="exp3", scenario_text="{reach_timeout: 0.3, operator: {let_go_time: 0.0}}")
    t, _ = run_scenario(s, None, plots=False).logs["psm_state"]
    assert t[-1] == pytest.approx(0.3, abs=2e-3) and t[-1] <= s.simulated_time_bound()


def test_step_response_at_its_force_and_torque_bounds_runs_and_saturates(tmp_path):
    summary = run_step_response([12.0, 16.0, 0.0], [0.0, 0.0, 2.0], tmp_path, duration=1.0, plot=False)
    assert summary["wrench"] == [12.0, 16.0, 0.0, 0.0, 0.0, 2.0]  # |f| = 20 N exactly: accepted
    assert summary["torque_saturated"] and np.isfinite(summary["max_deviation_ratio"])
    with pytest.raises(ValueError, match=re.escape("force |(FX, FY, FZ)| must lie in [0, 20] N; got 20.0")):
        run_step_response([12.0, 16.0001, 0.0], None, tmp_path, duration=1.0, plot=False)


@pytest.mark.parametrize("kwargs, message", [
    (dict(wrench=[1e300, 0, 0, 0, 0, 0]), "force |(FX, FY, FZ)| must lie in [0, 20] N; got 1e+300"),
    (dict(wrench=[0, 0, 0, 0, 0, -2.5]), "torque |(TX, TY, TZ)| must lie in [0, 2] N*m; got 2.5"),
    (dict(duration=1e300), "duration must lie in (0, 20] s; got 1e+300"),
    (dict(duration=0.0), "duration must lie in (0, 20] s; got 0"),
    (dict(time_step=0.01), "time_step must lie in [0.0001, 0.002] s; got 0.01"),
    (dict(use_observer=True, observer_gain=-1.0), "observer_gain must lie in (0, 2000) 1/s"),
])
def test_the_mtm_loop_simulation_checks_its_arguments_before_building(kwargs, message, nothing_built):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        haptics.simulate_mtm_loop(**kwargs)


def test_a_scenario_changed_after_validation_is_checked_again():
    """validate() checks a scenario once for its contents; any change since — a nested field, an
    array written in place, a needle pose replaced — is checked again, whatever NumPy prints."""
    from pydrake.common.schema import Transform

    s = LoadScenario(scenario_name="exp3")
    s.operator.stiffness = np.array([5000.0, 1.0])
    s.validate()
    with np.printoptions(precision=2):
        s.operator.stiffness[0] = 5000.004  # (prints as 5000.0 at this precision)
        with pytest.raises(ValueError, match=r"operator.stiffness\[0\]"):
            s.validate()
    s = LoadScenario(scenario_name="exp3")
    pose = Transform()
    pose.translation = [2.0, 0.0, -0.1]
    s.scene.needle_pose = pose
    s.validate()
    pose.translation = [2.000000001, 0.0, -0.1]
    with pytest.raises(ValueError, match=r"needle_pose.translation\[0\] must lie in \[-2, 2\] m"):
        s.validate()
