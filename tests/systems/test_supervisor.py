"""The supervisor: the task's phase in the Context, the grasp check and latch, the command routing."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_suture.kinematics.needle import grasp_transform
from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario
from drake_suture.systems.supervisor import (ALIGN, DONE, NO_GRASP, PHASES, REACH, SETTLE, STITCH, STITCH_PORT,
                                             TELEOP_PORT, Supervisor)

RADIUS = 0.11
X_WN = RigidTransform(RollPitchYaw(0.3, -0.2, 1.0), [0.02, -0.05, -0.1])


def _supervisor_context(z, offset=(0.0, 0.0, 0.0), speed=0.0, t=0.0, radial=0.0, **kwargs):
    sup = Supervisor(RADIUS, period=0.005, reach_timeout=2.0, settle_time=0.2, **kwargs)
    context = sup.CreateDefaultContext()
    context.SetTime(t)
    X_WE = X_WN.GetAsMatrix4() @ grasp_transform(z, RADIUS)
    X_WE[:3, 3] += offset
    r = X_WE[:3, 3] - X_WN.translation()
    X_WE[:3, 3] += radial * r / np.linalg.norm(r)  # off the wire, along the needle's radius
    sup.GetInputPort("gripper_pose").FixValue(context, RigidTransform(X_WE))
    sup.GetInputPort("gripper_velocity").FixValue(context, [speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    sup.GetInputPort("needle_pose").FixValue(context, X_WN)
    sup.GetInputPort("psm_state").FixValue(context, np.r_[np.arange(1.0, 7.0) / 10, np.zeros(6)])
    sup.GetInputPort("stitching").FixValue(context, [0.0])
    sup.GetInputPort("stitch_progress").FixValue(context, [0.0])
    sup.GetInputPort("stitch_end_time").FixValue(context, [np.inf])
    return sup, context


def _latch(sup, context):
    """Runs the supervisor's updates at the context's time (its tick) and steps just past it."""
    simulator = Simulator(sup, context)
    simulator.Initialize()
    simulator.AdvanceTo(context.get_time() + 1e-4)


def test_jaws_on_the_manifold_at_a_tick_grasp_there_and_latch():
    z = [0.3, 0.4]
    sup, context = _supervisor_context(z, offset=(0.001, 0.0, 0.0), speed=0.005, t=0.5)
    check = sup.GetOutputPort("grasp_check").Eval(context)
    # the projection of the jaws recovers the grasp they sit at (independent truth: the pose we built)
    np.testing.assert_allclose(check[4:6], z, atol=0.02)
    assert check[3] == 1.0 and 0.0005 < check[0] < 0.0011 and check[2] == pytest.approx(0.005)
    assert sup.GetOutputPort("control_mode").Eval(context) == STITCH_PORT  # the plant's step from this tick
    assert sup.GetOutputPort("stitch_active").Eval(context)[0] == 0.0  # not latched yet
    assert sup.phase(context) == REACH
    _latch(sup, context)
    latch = sup.GetOutputPort("grasp_command").Eval(context)
    assert latch[0] == 1.0 and latch[1] == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(latch[2:4], check[4:6], atol=1e-12)
    np.testing.assert_allclose(latch[4:], np.arange(1.0, 7.0) / 10)  # the PSM's configuration at the grasp
    assert sup.GetOutputPort("stitch_active").Eval(context)[0] == 1.0
    assert sup.phase(context) == ALIGN


@pytest.mark.parametrize("radial, speed, t", [
    (0.003, 0.0, 0.5),  # 3 mm off the wire (tolerance 2 mm)
    (0.0, 0.02, 0.5),  # moving at 20 mm/s (tolerance 10 mm/s)
    (0.0, 0.0, 0.5021),  # between ticks: no check
])
def test_no_grasp_off_the_manifold_too_fast_or_between_ticks(radial, speed, t):
    sup, context = _supervisor_context([0.5, 0.0], radial=radial, speed=speed, t=t)
    if t == 0.5:
        assert sup.GetOutputPort("grasp_check").Eval(context)[0] == pytest.approx(radial, abs=1e-9)
    assert sup.GetOutputPort("control_mode").Eval(context) == TELEOP_PORT
    _latch(sup, context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 0.0 and sup.phase(context) == REACH


def test_phases_follow_the_executor_and_the_time():
    sup, context = _supervisor_context([0.5, 0.0], start_grasp=[0.5, 0.0])
    assert sup.phase(context) == ALIGN
    sup.GetInputPort("stitching").FixValue(context, [1.0])
    sup.GetInputPort("stitch_progress").FixValue(context, [0.4])
    sup.GetInputPort("stitch_end_time").FixValue(context, [1.0])
    assert sup.phase(context) == STITCH
    sup.GetInputPort("stitch_progress").FixValue(context, [1.0])
    context.SetTime(1.1)
    assert sup.phase(context) == SETTLE and sup.GetOutputPort("done").Eval(context)[0] == 0.0
    context.SetTime(1.2)
    assert sup.phase(context) == DONE and sup.GetOutputPort("done").Eval(context)[0] == 1.0
    timeout, c2 = _supervisor_context([0.5, 0.0], offset=(0.01, 0, 0), t=2.0)
    assert timeout.phase(c2) == NO_GRASP and timeout.GetOutputPort("done").Eval(c2)[0] == 1.0


def test_experiment_3_goes_through_the_phases_at_its_events():
    result = run_scenario(LoadScenario(scenario_name="exp3"), None, plots=False)
    t, phase = result.logs["phase"]
    changes = np.flatnonzero(np.diff(phase[:, 0]) != 0) + 1
    sequence = [PHASES[int(phase[0, 0])]] + [PHASES[int(phase[k, 0])] for k in changes]
    assert sequence == ["reach", "align", "stitch", "settle", "done"]
    ev = {e["event"]: e["t"] for e in result.summary["events"]}
    # the 5 ms log shows a phase from the tick after it began (the latch is written at the tick)
    starts = dict(zip(sequence[1:], t[changes]))
    assert starts["align"] == pytest.approx(ev["grasp"] + 0.005)
    assert starts["stitch"] == pytest.approx(ev["stitch_start"], abs=0.0051)
    assert starts["settle"] == pytest.approx(ev["stitch_end"], abs=0.0051)
    assert result.summary["sim_time_s"] == pytest.approx(ev["stitch_end"] + 0.2)
    # the PSM command is the PortSwitch's: the follower's before the grasp, the executor's from its tick
    tc, cmd = result.logs["psm_command"]
    k = int(np.argmin(np.abs(tc - ev["grasp"])))
    _, x = result.logs["psm_state"]
    np.testing.assert_allclose(cmd[k], np.r_[x[k, :6], np.zeros(6)], atol=1e-15)  # hold [q; 0] at the grasp


# --- the operator's close command and presence ---------------------------------------------------

def test_the_jaws_close_only_on_the_pinch_and_outside_the_tolerances_on_nothing():
    """On the manifold and slow, an open MTM gripper closes nothing; the pinch (the dVRK's zero)
    latches the grasp. Off the wire the same pinch closes the jaws on nothing: counted, and closed
    until the gripper opens past REOPEN_ANGLE."""
    from drake_suture.kinematics.mtm import GRIPPER_CLOSED, GRIPPER_OPEN
    from drake_suture.systems.supervisor import REOPEN_ANGLE

    z = [0.3, 0.4]
    sup, context = _supervisor_context(z, t=0.5)
    sup.GetInputPort("mtm_gripper").FixValue(context, [GRIPPER_OPEN])
    assert sup.GetOutputPort("grasp_check").Eval(context)[3] == 0.0
    assert sup.GetOutputPort("control_mode").Eval(context) == TELEOP_PORT
    _latch(sup, context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 0.0
    context.SetTime(0.505)
    sup.GetInputPort("mtm_gripper").FixValue(context, [GRIPPER_CLOSED])
    _latch(sup, context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 1.0

    sup, context = _supervisor_context(z, radial=0.003, t=0.5)  # 3 mm off the wire
    sup.GetInputPort("mtm_gripper").FixValue(context, [GRIPPER_CLOSED])
    _latch(sup, context)
    jaws = sup.GetOutputPort("jaws").Eval(context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 0.0
    np.testing.assert_array_equal(jaws, [1.0, 1.0, GRIPPER_CLOSED])
    sup.GetInputPort("gripper_pose").FixValue(context, RigidTransform(X_WN.GetAsMatrix4() @ grasp_transform(z, RADIUS)))
    context.SetTime(0.505)
    _latch(sup, context)  # on the needle now, but the jaws are already closed: no grasp
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 0.0
    context.SetTime(0.51)
    sup.GetInputPort("mtm_gripper").FixValue(context, [REOPEN_ANGLE + 1e-3])
    _latch(sup, context)
    assert sup.GetOutputPort("jaws").Eval(context)[0] == 0.0  # opened again
    context.SetTime(0.515)
    sup.GetInputPort("mtm_gripper").FixValue(context, [GRIPPER_CLOSED])
    _latch(sup, context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 1.0


def test_while_the_operator_is_away_no_pinch_closes_the_teleop_holds_and_no_stitch_starts():
    from drake_suture.kinematics.mtm import GRIPPER_CLOSED

    z = [0.3, 0.4]
    sup, context = _supervisor_context(z, t=0.5)
    sup.GetInputPort("mtm_gripper").FixValue(context, [GRIPPER_CLOSED])
    sup.GetInputPort("operator_present").FixValue(context, [0.0])
    assert sup.GetOutputPort("teleop_hold").Eval(context)[0] == 1.0
    assert sup.GetOutputPort("operator_present").Eval(context)[0] == 0.0
    _latch(sup, context)
    assert sup.GetOutputPort("grasp_command").Eval(context)[0] == 0.0
    assert sup.GetOutputPort("jaws").Eval(context)[1] == 0.0  # not even a close on nothing
    # a run that starts grasped: the executor's start waits for the operator
    sup, context = _supervisor_context(z, t=0.0, start_grasp=z)
    sup.GetInputPort("operator_present").FixValue(context, [0.0])
    np.testing.assert_array_equal(sup.GetOutputPort("stitch_command").Eval(context), np.zeros(10))
    sup.GetInputPort("operator_present").FixValue(context, [1.0])
    command = sup.GetOutputPort("stitch_command").Eval(context)
    assert command[0] == 1.0 and list(command[2:4]) == z
    assert sup.GetOutputPort("teleop_hold").Eval(context)[0] == 1.0  # grasped: the executor drives
