"""The GraspOptimizer LeafSystem on the 5 ms guidance clock."""

import json

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_suture.kinematics import grasp
from drake_suture.cli import main
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.scenario import LoadScenario
from drake_suture.systems.grasp_optimizer import STATUS_CODES, GraspOptimizer

X_WN = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.02, -0.05, -0.1])


def make(scene=None, **kwargs):
    system = GraspOptimizer(scene or LoadScenario(scenario_name="exp3").scene, **kwargs)
    context = system.CreateDefaultContext()
    system.GetInputPort("needle_pose").FixValue(context, X_WN)
    return system, context


def test_ports():
    system, context = make()
    names = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert names == ["grasp", "cost", "grasp_pose_desired", "valid", "status", "iterations"]
    assert system.GetOutputPort("grasp").size() == 2
    np.testing.assert_allclose(system.GetOutputPort("grasp").Eval(context), [0.0, 0.0])
    assert system.GetOutputPort("valid").Eval(context)[0] == 1.0


def test_converges_over_ticks_to_the_batch_optimum():
    system, context = make(iterations_per_tick=2)
    simulator = Simulator(system, context)
    costs = []
    for k in range(1, 20):
        simulator.AdvanceTo(0.005 * k)
        costs.append(system.GetOutputPort("cost").Eval(context)[0])
    assert np.all(np.diff(costs) <= 1e-12)
    assert system.status_name(context) == grasp.CONVERGED
    batch = grasp.optimize(LoadScenario(scenario_name="exp3").scene, [0.0, 0.0])
    np.testing.assert_allclose(system.GetOutputPort("grasp").Eval(context), batch.z_star, atol=1e-6)
    # not all at once: the first tick did at most two iterations
    assert costs[0] > batch.cost
    # the desired grasp pose is the tracked needle pose times X_NG(z*)
    X = system.GetOutputPort("grasp_pose_desired").Eval(context).GetAsMatrix4()
    z = system.GetOutputPort("grasp").Eval(context)
    np.testing.assert_allclose(X, X_WN.GetAsMatrix4() @ grasp_transform(z, LoadScenario(scenario_name="exp3").scene.radius), atol=1e-12)


def test_reconverges_when_the_stitch_changes():
    system, context = make()
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)
    z_first = system.GetOutputPort("grasp").Eval(context).copy()
    moved = LoadScenario(scenario_name="exp2").scene  # the same stitch 7 cm along y
    system.GetInputPort("stitch").FixValue(context, np.r_[moved.stitch.p_i, moved.stitch.p_e, moved.stitch.c])
    simulator.AdvanceTo(0.2)
    z_new = system.GetOutputPort("grasp").Eval(context)
    expected = grasp.optimize(moved, z_first)
    assert system.status_name(context) == grasp.CONVERGED
    np.testing.assert_allclose(z_new, expected.z_star, atol=1e-5)
    assert not np.allclose(z_new, z_first, atol=1e-3)


def test_infeasible_start_is_flagged_invalid():
    scene = LoadScenario(scenario_name="exp1").scene
    scene.z0 = [0.15, 0.0]  # runs joint 4 into its limit
    system, context = make(scene)
    Simulator(system, context).AdvanceTo(0.02)
    assert system.GetOutputPort("valid").Eval(context)[0] == 0.0
    assert system.GetOutputPort("status").Eval(context)[0] == STATUS_CODES[grasp.INFEASIBLE_START]
    assert system.GetOutputPort("cost").Eval(context)[0] == np.inf


def test_update_period_is_the_guidance_clock():
    system, context = make(period=0.005)
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    assert attribute.period_sec() == 0.005 and attribute.offset_sec() == 0.0


@pytest.mark.parametrize("kwargs, match", [(dict(period=0.0), "period"), (dict(iterations_per_tick=0), "iterations")])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GraspOptimizer(LoadScenario(scenario_name="exp3").scene, **kwargs)


def test_cli_optimize_json(capsys):
    assert main(["optimize", "exp3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"z_star", "cost", "status", "iterations", "history", "seconds"}
    assert out["status"] == "converged"
    assert out["history"]["cost"][0] >= out["cost"]
    assert main(["optimize", "exp1", "--z0", "0.15", "0"]) == 0
    assert "infeasible_start" in capsys.readouterr().out
