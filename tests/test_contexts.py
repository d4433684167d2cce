"""State lives in the Context: two Contexts of one diagram, simulated interleaved, give the logs
each gives alone."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_suture.diagram import BuildSutureDiagram
from drake_suture.station.needle import place_free_needle
from drake_suture.scenario import needle_rest_pose, LoadScenario
from drake_suture.systems.mapping import MTM_HOME

LOGGED = ("psm_state", "mtm_state", "psm_command", "grasp", "cost", "rendered_wrench", "applied_wrench",
          "guiding", "estimate_age", "grasp_check", "stitch_active", "tov_manipulability")


def _build():
    scenario = LoadScenario(scenario_name="exp3", scenario_text="tracker: {dropouts: [[0.3, 0.5]]}")
    builder = DiagramBuilder()
    handles = BuildSutureDiagram(scenario)
    suture = builder.AddNamedSystem("suture", handles.diagram)
    loggers = {name: LogVectorOutput(suture.GetOutputPort(name), builder, publish_period=0.005) for name in LOGGED}
    return scenario, handles, builder.Build(), loggers


def _context(scenario, handles, diagram, mtm_offset):
    context = diagram.CreateDefaultContext()
    station, follower = handles.station, handles.follower
    pc = station.plant.GetMyContextFromRoot(context)
    station.plant.SetPositions(pc, station.mtm, MTM_HOME + mtm_offset)
    q0 = follower.GetOutputPort("psm_desired_state").Eval(follower.GetMyContextFromRoot(context))[:6]
    station.plant.SetPositions(pc, station.psm, q0)
    place_free_needle(pc, station.needle, needle_rest_pose(scenario.scene))
    return context


def _logs(loggers, context):
    return {name: logger.FindLog(context).data().copy() for name, logger in loggers.items()}


def test_two_contexts_interleaved_give_the_logs_of_each_alone():
    scenario, suture, diagram, loggers = _build()
    offsets = (np.zeros(7), np.array([0.02, -0.03, 0.02, 0.1, -0.05, 0.05, 0.2]))
    T = 1.2  # the reach, the grasp tick, the start of the alignment
    alone = []
    for offset in offsets:
        context = _context(scenario, suture, diagram, offset)
        Simulator(diagram, context).AdvanceTo(T)
        alone.append(_logs(loggers, context))
    contexts = [_context(scenario, suture, diagram, offset) for offset in offsets]
    simulators = [Simulator(diagram, c) for c in contexts]
    for k in range(1, int(round(T / 0.003)) + 1):  # 3 ms slices: off the 5 ms tick on purpose
        for simulator in simulators:
            simulator.AdvanceTo(min(k * 0.003, T))
    for context, expected in zip(contexts, alone):
        got = _logs(loggers, context)
        for name in LOGGED:
            np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
    # the two runs differ (the check is not of two copies of one run)
    assert np.abs(alone[0]["mtm_state"] - alone[1]["mtm_state"]).max() > 1e-3


def test_no_system_keeps_a_context_or_a_memo_as_a_member():
    """Every system of the diagram keeps its scratch and memos in the Context (cache entries), none
    on itself: no pydrake Context among any system's attributes, nor a dict/list member that holds one."""
    from pydrake.systems.framework import Context

    _, suture, diagram, _ = _build()

    def systems(system):
        yield system
        if hasattr(system, "GetSystems"):
            for child in system.GetSystems():
                yield from systems(child)

    checked = 0
    for system in systems(diagram):
        for name, value in vars(system).items():
            values = list(value.values()) if isinstance(value, dict) else (
                list(value) if isinstance(value, (list, tuple)) else [value])
            for v in values:
                assert not isinstance(v, Context), f"{system.get_name()}.{name} is a Context kept as a member"
        checked += 1
    assert checked > 15  # the station's and the task's systems were all visited
