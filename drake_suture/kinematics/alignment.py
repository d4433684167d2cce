"""The post-grasp alignment's plan: carry the grasped needle to the stitch's start, no joint limit crossed.

After the grasp the PSM holds the needle at the configuration ``q_a`` where it was
grasped; the stitch starts from the tool-tip pose ``X_0T(0)`` (RCM frame) that puts
the needle on the stitch's start with that grasp. :func:`plan_alignment` chooses the
path between them and its duration, both timed by a minimum-jerk profile
``σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (peak rate ``dσ/dτ = 15/8`` at ``τ = ½``):

1. ``task``: the straight task-space blend (the tool-tip position linearly, its
   rotation along the geodesic) — the alignment when the needle lies at the stitch's start. Its IK is checked on
   :data:`PATH_SAMPLES` samples of ``σ``, continued from ``q_a``: every sample must
   be reachable and strictly inside the joint limits by :data:`LIMIT_MARGIN` of each
   range. Its duration is the shortest that keeps every joint's planned peak speed
   ``(15/8) max_σ |dq_j/dσ| / T`` within :data:`~drake_suture.systems.stitch.PLANNED_SPEED_FRACTION`
   (0.95) of its velocity limit (``psm.VELOCITY_LIMITS``), and never shorter than
   ``min_duration``.
2. ``joint``: if the task-space path crosses a limit (or a pose on it has no IK, or
   it needs more than ``max_duration``), the straight line in joint space from
   ``q_a`` to the IK solution ``q_s`` of the start pose. The joint limits are a box,
   so a straight line between two configurations inside it stays inside: this path
   crosses no limit whenever ``q_s`` is inside. Of ``q_s``'s roll 2π-equivalents inside the
   limits (the dVRK's roll spans more than a turn, so a start pose may have two), ``q_s`` is
   the one nearest ``q_a``'s roll from which the stitch's own joint path stays inside the
   limits (the caller's ``stitch_fits``): when that one is a turn away from where the
   task-space path ends, this path turns the roll by the turn. Duration: ``(15/8) max_j |q_s,j −
   q_a,j| / (0.95 v_j)`` and ``sqrt((10/√3) |q_s,j − q_a,j| / (0.95 a_j))`` (the acceleration
   limits), at least ``min_duration``.
3. ``blocked``: the start pose has no IK solution, or its solution (any 2π-equivalent
   of the roll) lies outside the limits, or even the joint path needs more than
   ``max_duration``: no path exists, the plan says which joint and why, and the
   PSM holds the needle where it was grasped (the run's verdict: ``joint_limit``,
   reason ``alignment_blocked``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_suture.kinematics import psm
from drake_suture.kinematics.profiles import MIN_JERK_PEAK_ACCELERATION, MIN_JERK_PEAK_RATE
from drake_suture.kinematics.spatial import interpolate_pose

#: Samples of σ on which the task-space path's IK is checked.
PATH_SAMPLES = 51
#: A path sample closer than this fraction of a joint's range to its limit counts as crossing it.
LIMIT_MARGIN = 1e-3
#: Fraction of the velocity limits the plan's fastest joint reaches (the stitch's ``PLANNED_SPEED_FRACTION``).
SPEED_FRACTION = 0.95

#: ``AlignmentPlan.mode`` values and their codes on the stitch executor's ``alignment`` output.
MODES = ("none", "task", "joint", "blocked")
NONE, TASK, JOINT, BLOCKED = range(len(MODES))


@dataclass(frozen=True)
class AlignmentPlan:
    """Attributes:
      mode: one of :data:`MODES` (``none``: already at the start pose, no alignment).
      duration: [s] (0 for ``none`` and ``blocked``).
      q_end: (6,) the configuration at the stitch's start (NaN when blocked without IK).
      joint: 1-based joint that blocks the task-space path (``joint``) or the whole
        alignment (``blocked``); 0 when none does; −4 when the joint-space path turns the
        roll (joint 4) a full turn because the stitch fits only from its other 2π-equivalent.
      reason: one line, for the run's events and verdict.
    """

    mode: int
    duration: float
    q_end: np.ndarray
    joint: int
    reason: str


def _unit(j: int) -> tuple[float, str]:
    return (1.0, "m") if psm.PRISMATIC[j] else (180.0 / math.pi, "deg")


def _outside(q, limits: psm.JointLimits, margin: float = 0.0):
    """The 0-based index of the first joint of ``q`` (6,) not strictly inside the limits shrunk by
    ``margin`` of each range, or None."""
    span = limits.span
    bad = np.flatnonzero(~((q > limits.lower + margin * span) & (q < limits.upper - margin * span)))
    return int(bad[0]) if len(bad) else None


def _start_configuration(X_goal, q_a, limits: psm.JointLimits, stitch_fits=None):
    """``(q_s, 0, "")`` the IK of ``X_goal`` inside the limits (the roll's 2π-equivalents tried): of the
    equivalents from which the stitch stays inside the limits (``stitch_fits(q_s)``; all of them when
    it is None), the one whose roll is nearest ``q_a``'s, else the nearest of all; or
    ``(q or NaN, joint, reason)``."""
    sol = psm.inverse_kinematics_with_status(X_goal, q_a)
    if not sol.reachable[0]:
        return np.full(6, np.nan), 0, f"the stitch's start pose has no IK solution ({sol.reason[0]})"
    q = sol.q[0].copy()
    candidates = []
    for k in (0, -1, 1, -2, 2):
        c = q.copy()
        c[3] += 2.0 * math.pi * k
        if _outside(c, limits) is None:
            candidates.append(c)
    if candidates:
        candidates.sort(key=lambda c: abs(c[3] - q_a[3]))
        fitting = candidates if stitch_fits is None else [c for c in candidates if stitch_fits(c)]
        return (fitting or candidates)[0], 0, ""
    j = _outside(q, limits)
    k, unit = _unit(j)
    return q, j + 1, (f"the stitch's start pose needs joint {j + 1} ({psm.JOINT_NAMES[j]}) at {q[j] * k:.1f} {unit}, "
                      f"outside its {limits.name} range [{limits.lower[j] * k:.1f}, {limits.upper[j] * k:.1f}] {unit}")


def speed_limited_duration(peak_rates, profile_peak: float = 1.0) -> float:
    """The shortest duration [s] of a path whose joints move at most ``peak_rates`` (6, per unit of
    its progress σ) that keeps every joint within :data:`SPEED_FRACTION` of ``psm.VELOCITY_LIMITS``,
    for a time profile whose peak ``dσ/dτ`` is ``profile_peak`` (1: uniform)."""
    return float(profile_peak * np.max(peak_rates / (SPEED_FRACTION * psm.VELOCITY_LIMITS)))


def joint_path_duration(q_a, q_end) -> float:
    """The minimum-jerk duration [s] of the joint-space line ``q_a → q_end`` at 0.95 of the velocity
    limits and of the acceleration limits (``psm.ACCELERATION_LIMITS``; the profile's peak
    acceleration is ``(10/√3) |Δq| / T²``)."""
    delta = np.abs(np.asarray(q_end, float) - np.asarray(q_a, float))
    accel = math.sqrt(float(np.max(MIN_JERK_PEAK_ACCELERATION * delta / (SPEED_FRACTION * psm.ACCELERATION_LIMITS))))
    return max(speed_limited_duration(delta, MIN_JERK_PEAK_RATE), accel)


def roll_turn_time() -> float:
    """The joint-space alignment's duration [s] for a full turn of the roll alone (at 0.95 of its
    velocity and acceleration limits): what the alignment adds when the stitch fits only with the
    roll a turn away (a roll range wider than a turn, as the dVRK's)."""
    return joint_path_duration(np.zeros(6), [0.0, 0.0, 0.0, 2.0 * math.pi, 0.0, 0.0])


def task_path(X_a, X_goal, q_a, num_samples: int = PATH_SAMPLES):
    """``(σ, q)`` the IK (continued from ``q_a``) of the task-space blend ``X_a → X_goal`` at
    ``num_samples`` uniform ``σ ∈ [0, 1]``; rows with no IK are NaN."""
    sigma = np.linspace(0.0, 1.0, int(num_samples))
    X = np.array([interpolate_pose(X_a, X_goal, float(s)) for s in sigma])
    sol = psm.inverse_kinematics_trajectory(X, q_start=np.asarray(q_a, float), validate=False)
    return sigma, np.where(sol.reachable[:, None], sol.q, np.nan)


def plan_alignment(q_a, X_goal, limits: psm.JointLimits, min_duration: float, max_duration: float,
                   tolerance: float = 1e-9, stitch_fits=None) -> AlignmentPlan:
    """The alignment from the grasp configuration ``q_a`` (6,) to the tool-tip pose ``X_goal``
    (4×4, RCM frame) within ``limits``, lasting between ``min_duration`` and ``max_duration``
    [s] (see the module docstring). ``none`` when ``X_goal`` is within ``tolerance`` of ``q_a``'s pose
    and the stitch fits from ``q_a``.

    ``stitch_fits(q_s)`` (optional) says whether the stitch, continued from the start configuration
    ``q_s``, stays inside the limits. The roll's range may span more than a turn (the dVRK's ±260°),
    so one start pose has two roll angles inside it, and the stitch's sweep may fit from one only: the
    alignment then ends at that one, turning the roll a full turn along the joint-space path."""
    q_a = np.asarray(q_a, dtype=float)
    X_a = psm.forward_kinematics(q_a)
    from drake_suture.kinematics.spatial import pose_error

    at_start = np.abs(pose_error(X_goal, X_a)).max() <= tolerance
    if at_start and (stitch_fits is None or stitch_fits(q_a)):
        return AlignmentPlan(NONE, 0.0, q_a.copy(), 0, "")
    q_end, j_block, why = _start_configuration(X_goal, q_a, limits, stitch_fits)
    if why:
        return AlignmentPlan(BLOCKED, 0.0, q_end, j_block, why)
    if at_start and abs(q_end[3] - q_a[3]) < math.pi:  # no turn of the roll fits the stitch better
        return AlignmentPlan(NONE, 0.0, q_a.copy(), 0, "")
    sigma, q = task_path(X_a, X_goal, q_a)
    reachable = np.all(np.isfinite(q), axis=1)
    crossing = None
    why_task = ""
    turn = False
    if reachable.all():
        for row in q:
            crossing = _outside(row, limits, LIMIT_MARGIN)
            if crossing is not None:
                break
        if crossing is None and abs(q[-1][3] - q_end[3]) > math.pi:
            crossing, turn = 3, True
            why_task = ("the stitch from the straight task-space path's end would cross joint 4's limit; "
                        "it fits with the roll a turn away")
        if crossing is None:
            rates = np.abs(np.diff(q, axis=0)) / np.diff(sigma)[:, None]
            T = speed_limited_duration(rates.max(axis=0), MIN_JERK_PEAK_RATE)
            T = max(T, min_duration)
            if T <= max_duration + 1e-12:
                return AlignmentPlan(TASK, min(T, max_duration), q[-1].copy(), 0, "")
            why_task = f"the straight task-space path needs {T:.2f} s > {max_duration:g} s at the velocity limits"
        else:
            why_task = why_task or f"the straight task-space path crosses joint {crossing + 1}'s limit"
    else:
        why_task = "a pose on the straight task-space path has no IK solution"
    T = max(joint_path_duration(q_a, q_end), min_duration)
    if T > max_duration + 1e-12:
        return AlignmentPlan(BLOCKED, 0.0, q_end, 0,
                             f"{why_task}, and the joint-space path needs {T:.2f} s > {max_duration:g} s")
    joint = 0 if crossing is None else -4 if turn else crossing + 1
    return AlignmentPlan(JOINT, T, q_end, joint,
                         f"along a joint-space path ({why_task})")


__all__ = ["AlignmentPlan", "plan_alignment", "task_path", "joint_path_duration", "roll_turn_time", "MODES", "NONE",
           "TASK", "JOINT", "BLOCKED", "PATH_SAMPLES", "LIMIT_MARGIN"]
