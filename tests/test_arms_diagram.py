"""Both arms on a 1 ms discrete plant (the foundation's diagram and its demo)."""

import json

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_suture.cli import main
from drake_suture.demo import MakeArmsDemo, run_arms_demo
from drake_suture.scenario import LoadScenario
from drake_suture.station import GetPlant


def _plant(diagram):
    return GetPlant(diagram.GetSubsystemByName("station"))


def test_arms_diagram_ports_and_step():
    diagram = MakeArmsDemo(LoadScenario(scenario_name="exp1").scene)
    plant = _plant(diagram)
    assert plant.time_step() == 0.001
    assert diagram.GetInputPort("psm.servo_jp").size() == 12
    assert diagram.GetInputPort("mtm.servo_jf").size() == 7
    assert diagram.GetOutputPort("mtm.measured_js").size() == 14


def test_psm_tracks_a_joint_trajectory_and_mtm_holds(tmp_path):
    summary = run_arms_demo(LoadScenario(scenario_name="exp1").scene, tmp_path, duration=1.0)
    # The PD reaches each 1 ms command at the next step: compare against it.
    assert summary["psm_max_tracking_error_one_step_lag_rad_after_half"] < 1e-3
    assert summary["mtm_max_drift_rad"] < 1e-6
    assert (tmp_path / "arms_demo.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "arms_demo.json").read_text())["duration_s"] == 1.0


def test_psm_settles_on_a_step_command():
    diagram = MakeArmsDemo(LoadScenario(scenario_name="exp1").scene)
    context = diagram.CreateDefaultContext()
    plant = _plant(diagram)
    instance = plant.GetModelInstanceByName("psm")
    q0 = np.array([0.1, 0.1, 0.15, 0.2, 0.1, 0.1])
    plant.SetPositions(plant.GetMyContextFromRoot(context), instance, q0)
    q_goal = q0 + np.array([0.05, -0.05, 0.01, 0.3, -0.2, 0.2])
    diagram.GetInputPort("psm.servo_jp").FixValue(context, np.r_[q_goal, np.zeros(6)])
    diagram.GetInputPort("mtm.servo_jf").FixValue(context, np.zeros(7))
    Simulator(diagram, context).AdvanceTo(0.5)
    q = plant.GetPositions(plant.GetMyContextFromRoot(context), instance)
    np.testing.assert_allclose(q, q_goal, atol=1e-6)  # gravity feedforward: no offset


def test_cli_demo_and_bad_input(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--duration", "0.2"]) == 0
    assert (tmp_path / "arms_demo.png").exists()
    assert main(["demo", "--out", str(tmp_path), "--duration", "-1"]) == 2
    assert "duration must lie in (0, 60] s" in capsys.readouterr().err
