"""The post-grasp alignment's plan: task-space path, joint-space fallback, blocked."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_suture.kinematics import alignment, psm
from drake_suture.kinematics.alignment import plan_alignment, task_path
from drake_suture.scenario import LoadScenario
from drake_suture.systems.stitch import StitchExecutor


def _min_jerk_peak_fraction(q_path_of_sigma, duration, n=4001):
    """Peak joint speed / velocity limit of a path ``q(σ)`` run on the minimum-jerk profile in
    ``duration``, by finite differences in time (independent of the planner's closed form)."""
    t = np.linspace(0.0, duration, n)
    tau = t / duration
    sigma = tau**3 * (10 - 15 * tau + 6 * tau**2)
    q = np.array([q_path_of_sigma(s) for s in sigma])
    speed = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    return speed.max(axis=0) / psm.VELOCITY_LIMITS


def _min_jerk_peak_acceleration_fraction(q_path_of_sigma, duration, n=4001):
    """Peak joint acceleration / acceleration limit of a path ``q(σ)`` on the minimum-jerk profile in
    ``duration``, by second finite differences in time."""
    t = np.linspace(0.0, duration, n)
    tau = t / duration
    sigma = tau**3 * (10 - 15 * tau + 6 * tau**2)
    q = np.array([q_path_of_sigma(s) for s in sigma])
    acceleration = np.abs(np.diff(q, 2, axis=0)) / (t[1] - t[0]) ** 2
    return acceleration.max(axis=0) / psm.ACCELERATION_LIMITS


def test_a_task_path_through_the_roll_limit_becomes_a_joint_path_inside_the_limits():
    q_goal = np.array([0.1, -0.3, 0.12, 3.0, 0.2, 0.1])  # roll at +172°
    q_a = np.array([0.15, -0.25, 0.13, -3.0, 0.1, 0.0])  # roll at -172°: 16° away through ±180°
    X_goal = psm.forward_kinematics(q_goal)
    # the straight task-space path (continued from q_a) takes the roll past -180°
    _, q_task = task_path(psm.forward_kinematics(q_a), X_goal, q_a)
    assert np.all(np.isfinite(q_task)) and q_task[:, 3].min() < psm.PAPER.lower[3]
    plan = plan_alignment(q_a, X_goal, psm.PAPER, 0.25, 5.0)
    assert alignment.MODES[plan.mode] == "joint" and plan.joint == 4 and "joint 4" in plan.reason
    # the end: the goal pose (forward kinematics), inside the limits
    assert np.abs(psm.forward_kinematics(plan.q_end) - X_goal).max() < 1e-9
    assert np.allclose(plan.q_end, q_goal, atol=1e-9)
    line = lambda s: q_a + s * (plan.q_end - q_a)  # noqa: E731
    path = np.array([line(s) for s in np.linspace(0, 1, 201)])
    assert np.all(psm.within_limits(path))
    # the duration: the roll's 344° sweep at 95 % of its acceleration limit (its velocity stays below)
    accel = _min_jerk_peak_acceleration_fraction(line, plan.duration)
    assert accel.max() == pytest.approx(0.95, rel=1e-3) and int(np.argmax(accel)) == 3
    assert _min_jerk_peak_fraction(line, plan.duration).max() < 0.95


def test_a_task_path_inside_the_limits_is_kept_and_timed_by_the_velocity_limits():
    q_a = np.array([0.0, -0.2, 0.12, 0.3, 0.1, -0.1])
    q_goal = np.array([0.6, -0.6, 0.15, 1.0, 0.3, 0.2])
    X_goal = psm.forward_kinematics(q_goal)
    plan = plan_alignment(q_a, X_goal, psm.PAPER, 0.25, 5.0)
    assert alignment.MODES[plan.mode] == "task" and plan.joint == 0
    sigma, q = task_path(psm.forward_kinematics(q_a), X_goal, q_a, num_samples=2001)
    assert np.all(psm.within_limits(q)) and np.allclose(q[-1], plan.q_end, atol=1e-9)
    fraction = _min_jerk_peak_fraction(lambda s: np.array([np.interp(s, sigma, q[:, j]) for j in range(6)]),
                                       plan.duration)
    assert 0.93 < fraction.max() <= 0.95 * 1.002  # (51 planning samples vs 2001 here)
    # a short carry is never faster than min_duration; nothing to do gives mode none
    near = plan_alignment(q_a, psm.forward_kinematics(q_a + 1e-4), psm.PAPER, 0.25, 5.0)
    assert alignment.MODES[near.mode] == "task" and near.duration == 0.25
    assert alignment.MODES[plan_alignment(q_a, psm.forward_kinematics(q_a), psm.PAPER, 0.25, 5.0).mode] == "none"


def test_a_start_pose_outside_the_range_is_blocked_naming_the_joint():
    q_goal = np.array([0.1, 1.2, 0.12, 0.5, 0.2, 0.1])  # the pitch at 68.8°: beyond the dVRK's 53°
    q_a = np.array([0.15, 0.8, 0.13, 0.3, 0.1, 0.0])
    plan = plan_alignment(q_a, psm.forward_kinematics(q_goal), psm.DVRK, 0.25, 5.0)
    assert alignment.MODES[plan.mode] == "blocked" and plan.joint == 2 and plan.duration == 0.0
    assert plan.reason == ("the stitch's start pose needs joint 2 (outer_pitch) at 68.8 deg, outside its dvrk range "
                           "[-53.0, 53.0] deg")
    assert alignment.MODES[plan_alignment(q_a, psm.forward_kinematics(q_goal), psm.PAPER, 0.25, 5.0).mode] == "task"


def _run(executor, z, q0, duration):
    builder = DiagramBuilder()
    builder.AddSystem(executor)
    names = ("psm_desired_state", "saturated", "stitching", "stitch_end_time", "alignment")
    logs = {name: LogVectorOutput(executor.GetOutputPort(name), builder, 0.001) for name in names}
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    t0 = executor.start(executor.GetMyMutableContextFromRoot(context), 0.0, z, q0)
    Simulator(diagram, context).AdvanceTo(duration)
    return t0, {name: log.FindLog(context).data().T for name, log in logs.items()}


def test_the_executor_carries_along_the_joint_path_without_saturating():
    """Experiment 2's stitch with a grasp whose start has the roll at 172.8°, from a configuration with
    the roll at -170°: the straight task path would take the roll through -180°."""
    scene = LoadScenario(scenario_name="exp2").scene
    z = np.array([1.0, -0.1])
    executor = StitchExecutor(scene, max_align_time=5.0)
    q_start = executor.start_configuration(z)
    q_a = q_start.copy()
    q_a[3] = np.deg2rad(-170.0)
    plan = executor.plan_alignment(z, q_a)
    assert alignment.MODES[plan.mode] == "joint" and plan.joint == 4
    t0, log = _run(executor, z, q_a, plan.duration + 0.1)
    assert t0 == pytest.approx(plan.duration)
    k = int(round(plan.duration / 0.001))  # the alignment's last sample: the stitch's start
    q = log["psm_desired_state"][:k + 1, :6]
    assert np.all(psm.within_limits(q)) and log["saturated"][:k + 1].max() == 0.0  # (this stitch then hits q4's)
    assert np.abs(q[k] - q_start).max() < 1e-3  # on the stitch's start configuration
    assert q[:, 3].min() < -2.9 and q[:, 3].max() > 3.0 and np.abs(q[:, 3]).min() < 0.1  # the roll went round via 0
    assert log["alignment"][-1].tolist() == [alignment.JOINT, pytest.approx(plan.duration), 4]


def test_a_blocked_alignment_holds_the_needle_and_never_stitches():
    scene = LoadScenario(scenario_name="exp3").scene
    z = np.array([0.0, -1.5])  # its start needs the wrist yaw at 131.7°, beyond Table II's 90°
    executor = StitchExecutor(scene, max_align_time=5.0)
    assert not psm.within_limits(executor.start_configuration(z))
    q_a = executor.start_configuration(np.array([0.0, 1.0]))
    plan = executor.plan_alignment(z, q_a)
    assert alignment.MODES[plan.mode] == "blocked" and plan.joint == 6 and "joint 6 (wrist_yaw)" in plan.reason
    _, log = _run(executor, z, q_a, 0.3)
    assert np.abs(log["psm_desired_state"][:, :6] - q_a).max() == 0.0  # held where grasped
    assert log["stitching"].max() == 0.0 and np.all(log["stitch_end_time"][:, 0] == 0.0)
    assert log["alignment"][-1].tolist() == [alignment.BLOCKED, 0.0, 6]
