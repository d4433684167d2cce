"""A run's verdict (``outcome``), computed from its measured signals.

The documented set (:data:`OUTCOMES`), in the order they are tested:

``aborted``
    a fault stopped the run before its end (non-finite state, a Drake solver
    error, an exception in a system); ``reason`` says what, ``t`` when.
``no_grasp``
    the gripper never closed on the needle; ``reason`` is one of
    :data:`NO_GRASP_REASONS`, with the closest approach of the jaws to the needle.
``joint_limit``
    a PSM joint was held at its limit while the stitch executor commanded the
    PSM (alignment or stitch): ``saturated_spans_s`` says which and when; or
    (reason ``alignment_blocked``) the grasped needle could not be carried to the
    stitch's start within the joint limits (the stitch's start pose needs a joint
    outside its range with this grasp), so the PSM held it where it was grasped.
``path_lost``
    no joint at a limit, but the needle tip left the planned path by more than
    ``path_tolerance`` during the stitch.
``completed``
    the stitch ran to the end of its plan (``stitch_progress`` 1), no joint
    saturated, and the tip stayed within ``path_tolerance`` of the path.

Joint-speed excursions beyond the dVRK's velocity limits during the stitch are
flagged in the summary (``speed_limit_excursions_s``), not a verdict: experiment
2's point is exactly such a pass near a singularity. A ``completed`` run's detail
says when its stitch went beyond the dVRK's speed limits or its joint range
(:func:`beyond_dvrk`): the verdict judges the run against the scenario's limits,
and a reader should not have to open the summary to learn that the real arm could
not have made it.
"""

from __future__ import annotations

import math

OUTCOMES = {
    "completed": "the stitch ran to its end, no joint at a limit, the tip within path_tolerance of the path",
    "path_lost": "the stitch ran to its end without saturation, but the tip left the path by more than path_tolerance",
    "joint_limit": "a PSM joint was held at its limit while the stitch executor commanded it, or (alignment_blocked) "
                   "the needle could not be carried to the stitch's start within the joint limits",
    "no_grasp": "the gripper never closed on the needle (see reason)",
    "aborted": "a fault stopped the run before its end (see reason and t)",
}

NO_GRASP_REASONS = {
    "out_of_reach": "the grasp cannot be reached: the optimizer found no feasible grasp on this stitch, or the "
                    "PSM was held at a joint limit while the operator reached",
    "estimate_stale": "the guidance was faded out at the end of the reach: the needle estimate was too old",
    "estimate_rejected": "the guidance was faded out at the end of the reach: the pose filter rejected the "
                         "tracker's measurements",
    "jaws_not_within_tolerance": "the jaws never came within the grasp tolerances of the needle (position, "
                                 "angle, speed) before the reach timeout",
    "operator_let_go": "the operator let go of the MTM handle (hands-off detected from the force observer's "
                       "estimate and the handle's motion): the guidance faded out, the released handle was not "
                       "carried to the grasp",
    "operator_absent": "the operator was away from the console at the end of the reach "
                       "(console.operator_present 0): no guidance, no grasp",
    "closed_on_nothing": "the operator's pinch closed the jaws outside the grasp tolerances, and they stayed closed",
}


def _mm(x: float) -> str:
    return f"{x * 1e3:.2f} mm"


def decide(*, aborted: dict | None, grasped: bool, no_grasp: dict | None, saturated_joints, saturated_spans,
           max_tip_error, tip_error_exceeded_at, progress_final: float, path_tolerance: float,
           alignment_blocked: str | None = None, stitch_start: float | None = None) -> dict:
    """``{"outcome", "reason", "detail"}`` of a run from its measured signals.

    Args:
      aborted: ``{"reason", "t", "message"}`` when a fault stopped the run, else None.
      grasped: the gripper closed on the needle (or the run started grasped).
      no_grasp: ``{"reason", "detail"}`` when not grasped (see :data:`NO_GRASP_REASONS`).
      saturated_joints, saturated_spans: joints (1-based) held at a limit while the
        stitch executor commanded the PSM, and their ``[start, end]`` spans.
      max_tip_error: max |p_d − p| of the needle tip during the stitch [m].
      tip_error_exceeded_at: first time the tip error exceeded ``path_tolerance`` [s] or None.
      progress_final: the stitch's progress at the end of the run (1: done).
      path_tolerance: [m].
      stitch_start: when the stitch proper began [s] (after the carry), to say where a joint was held.
      alignment_blocked: why the grasped needle could not be carried to the stitch's start
        (the alignment's plan found no path within the joint limits), else None.
    """
    if aborted is not None:
        return {"outcome": "aborted", "reason": aborted["reason"],
                "detail": f"{aborted['message']} (at t = {aborted['t']:.3f} s)"}
    if not grasped:
        return {"outcome": "no_grasp", "reason": no_grasp["reason"], "detail": no_grasp["detail"]}
    if alignment_blocked:
        return {"outcome": "joint_limit", "reason": "alignment_blocked",
                "detail": f"{alignment_blocked}: the needle was held where it was grasped, no stitch"}
    if progress_final < 1.0 - 1e-9:
        return {"outcome": "aborted", "reason": "stitch_incomplete",
                "detail": f"the run ended with the stitch at {100 * progress_final:.1f} % of its plan"}
    if saturated_joints:
        spans = "; ".join(f"joint {j}: {', '.join(f'{a:.3f}–{b:.3f} s' for a, b in saturated_spans[str(j)])}"
                          for j in saturated_joints)
        starts = [a for j in saturated_joints for a, _ in saturated_spans[str(j)]]
        ends = [b for j in saturated_joints for _, b in saturated_spans[str(j)]]
        if stitch_start is None or min(starts) >= stitch_start - 1e-9:
            where = "during the stitch"
        elif max(ends) < stitch_start - 1e-9:
            where = "while carrying the needle to the stitch's start"
        else:
            where = "while carrying the needle to the stitch's start and during the stitch"
        return {"outcome": "joint_limit", "reason": None,
                "detail": f"held at a joint limit {where} ({spans}); max tip error {_mm(max_tip_error)}"}
    if max_tip_error > path_tolerance:
        return {"outcome": "path_lost", "reason": None,
                "detail": f"max tip error {_mm(max_tip_error)} > path_tolerance {_mm(path_tolerance)} "
                          f"(first at t = {tip_error_exceeded_at:.3f} s)"}
    return {"outcome": "completed", "reason": None,
            "detail": f"stitch at 100 %, max tip error {_mm(max_tip_error)} <= path_tolerance "
                      f"{_mm(path_tolerance)}, no joint at a limit"}


def beyond_dvrk(speed_fraction, excursion) -> str | None:
    """How far a run went beyond the dVRK's limits, e.g. ``"beyond the dVRK's limits: speed joint 1
    2.5×; range joint 2 by 8.2°"``, or None when it stayed within them.

    Args:
      speed_fraction: the stitch's peak speed of each joint over the dVRK's velocity limit
        (``stitch_speed_fraction_of_limit``; None: no stitch).
      excursion: how far each joint went beyond the dVRK's range (``hardware_limit_excursion``:
        rad, joint 3 in m).
    """
    from drake_suture.kinematics.psm import PRISMATIC

    parts = []
    speed = [f"joint {j + 1} {f:.1f}×" for j, f in enumerate(speed_fraction or []) if f > 1.0]
    if speed:
        parts.append("speed " + ", ".join(speed))
    rng = [f"joint {j + 1} by " + (f"{e * 1e3:.1f} mm" if PRISMATIC[j] else f"{math.degrees(e):.1f}°")
           for j, e in enumerate(excursion or []) if e > 0.0]
    if rng:
        parts.append("range " + ", ".join(rng))
    return "beyond the dVRK's limits: " + "; ".join(parts) if parts else None


__all__ = ["OUTCOMES", "NO_GRASP_REASONS", "beyond_dvrk", "decide"]
