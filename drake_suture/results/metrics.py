"""The run's summary: every figure of ``summary.json``, from the logged signals only.

:func:`summarize` (the verdict, the stitch's tip error, margins and speeds, the
optimizer's history, the guidance's peaks and faults), :func:`effort_summary` (the
arms' efforts against the dVRK's limits), :func:`limit_summary` (the PSM against the
dVRK's joint range and speeds), :func:`derived_signals` (the logging-only signals,
computed after the run from the logged plant state with the systems' own formulas)
and :func:`events` (the run's events, its grasp and the reach's closest approach).
Each reads ``logs`` (``{name: (times, data)}``, as :func:`drake_suture.run.run_scenario`
keeps them) and the scenario.

Efforts (:func:`effort_summary`).

Both arms' effort limits are the dVRK's maximum joint efforts
(:data:`drake_suture.kinematics.psm.DVRK_EFFORT_LIMITS`, the table the models are
written from); the plant clamps every actuator to them.

- MTM: the impedance controller logs the torque its law asked for before the clip
  (``mtm_torque_demand``) and which joints it clipped (``mtm_torque_saturated``);
  the torque it outputs, and the plant applies, is the clipped one.
- PSM: its joint PD is Drake's implicit PD on the discrete (SAP) plant, which
  applies ``u = clamp(K_p (q_d − q⁺) + K_d (v_d − v⁺) + u_ff, −e, e)`` with
  ``q⁺ = q + h v⁺``, ``v⁺`` the step's end velocity. The demand before the clamp is
  recomputed here from the logged state, command and gravity feedforward with the
  gains of the model table (exact: where it is inside the limits it equals the
  plant's own ``psm_net_actuation``, which a test checks); the saturation spans are
  where it exceeds the limit.

``effort_summary(logs, h)`` returns ``mtm_torque_demand_fraction`` (7: peak
``|demand| / limit``), ``mtm_torque_saturated`` (joint → [start, end] s spans),
``psm_effort_demand_fraction`` (6) and ``psm_effort_saturated`` (joint → spans).

Joint range and speeds (:func:`limit_summary`), whatever limit set the run used:

- ``psm_joint_limits``, ``stitch_timing``: the scenario's choices;
- ``hardware_limit_excursion`` (6): how far each PSM joint went beyond the dVRK's
  range (``psm.DVRK``) over the whole run, from the plant's joint positions
  (rad; joint 3 in m; 0 when inside);
- ``stitch_speed_fraction_of_limit`` (6): the peak joint speed of the plant over
  the stitch proper (after the post-grasp alignment) over the dVRK's joint
  velocity limit ``psm.VELOCITY_LIMITS`` (0 when there was no stitch);
- ``stitch_duration_s``: the duration the stitch executor chose (the scene's for
  ``fixed`` timing; None when there was no stitch);
- ``stitch_profile``, ``stitch_blend``: the stitch's time law (the blend fraction for the
  trapezoid, else None);
- ``stitch_acceleration_fraction_of_limit`` (6): the peak joint acceleration of the plant
  over the stitch proper (differences of the 1 kHz velocity log between stitching samples) over the dVRK's
  joint acceleration limit ``psm.ACCELERATION_LIMITS`` (None when there was no stitch);
- ``psm_velocity_limits``, ``psm_acceleration_limits`` (6 each): the dVRK limits the
  fractions and a ``velocity_limited`` stitch use (rad/s, rad/s²; joint 3 m/s, m/s²).
"""

from __future__ import annotations

import math

import numpy as np

from drake_suture.kinematics import psm
from drake_suture.kinematics.psm import DVRK_EFFORT_LIMITS
from drake_suture.kinematics.mtm import LOWER_LIMITS as MTM_LOWER, UPPER_LIMITS as MTM_UPPER, X_W_MTM
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.systems.grasp_optimizer import STATUS_NAMES
from drake_suture.results.console import console_summary, spans
from drake_suture.results.verdict import decide

#: A PSM joint within this distance of its limit [rad, m] counts as at the limit.
PLANT_LIMIT_CONTACT = 1e-6


#: The logged signals this module reads (names of MakeSutureDiagram's exports).
MTM_SIGNALS = ("mtm_torque_demand", "mtm_torque_saturated")
PSM_SIGNALS = ("psm_state", "psm_command", "psm_feedforward")


def psm_pd_gains() -> tuple[np.ndarray, np.ndarray]:
    """The PSM's joint PD gains ``(K_p, K_d)`` (6,) of the model table."""
    return (np.array([g[0] for g in psm.PD_GAINS]), np.array([g[1] for g in psm.PD_GAINS]))


def psm_effort_demand(t, x, command, feedforward, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The PSM PD's effort before the plant's clamp, at every logged step but the last.

    Args:
      t: (N,) sample times [s], one per plant step ``h``.
      x: (N, 12) PSM state ``[q; v]``; command: (N, 12) desired ``[q_d; v_d]``;
      feedforward: (N, 6) gravity feedforward [N·m; N]; the command and
        feedforward logged at ``t_k`` act over the step from ``x_k`` to ``x_{k+1}``.
      h: the plant's time step [s].
    Returns:
      (times (N−1,), demand (N−1, 6)).
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    command, feedforward = np.asarray(command, float), np.asarray(feedforward, float)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h must be > 0 s; got {h}")
    if x.ndim != 2 or x.shape[1] != 12 or command.shape != x.shape or feedforward.shape != (len(x), 6):
        raise ValueError(f"psm logs must be (N, 12) state and command and (N, 6) feedforward; got "
                         f"{x.shape}, {command.shape}, {feedforward.shape}")
    if len(t) > 2 and not np.allclose(np.diff(t), h, rtol=0, atol=1e-9):
        raise ValueError(f"the psm logs must be sampled at the plant step h = {h:g} s")
    kp, kd = psm_pd_gains()
    q, v_next = x[:-1, :6], x[1:, 6:]
    demand = kp * (command[:-1, :6] - q - h * v_next) + kd * (command[:-1, 6:] - v_next) + feedforward[:-1]
    return t[:-1], demand


def _by_joint(mask, t) -> dict:
    return {str(i + 1): spans(mask[:, i], t) for i in np.flatnonzero(mask.any(axis=0))}


def effort_summary(logs: dict, h: float) -> dict:
    """The effort keys of a run's summary from its logs (name → (times, data (N, n))).

    Args:
      logs: the run's logs, holding :data:`MTM_SIGNALS` and :data:`PSM_SIGNALS`.
      h: the plant's time step [s] (the PSM logs' sampling period).
    """
    missing = [name for name in MTM_SIGNALS + PSM_SIGNALS if name not in logs]
    if missing:
        raise ValueError(f"logs is missing {missing}")
    mtm_limit = np.array(DVRK_EFFORT_LIMITS["mtm"])
    psm_limit = np.array(DVRK_EFFORT_LIMITS["psm"])
    tm, demand = logs["mtm_torque_demand"]
    _, sat = logs["mtm_torque_saturated"]
    t, x = logs["psm_state"]
    _, command = logs["psm_command"]
    _, feedforward = logs["psm_feedforward"]
    tp, psm_demand = psm_effort_demand(t, x, command, feedforward, h)
    mtm_fraction = np.abs(demand).max(axis=0) / mtm_limit if len(demand) else np.zeros(7)
    psm_fraction = np.abs(psm_demand).max(axis=0) / psm_limit if len(psm_demand) else np.zeros(6)
    return {
        "mtm_torque_demand_fraction": mtm_fraction.tolist(),
        "mtm_torque_saturated": _by_joint(np.asarray(sat) > 0.5, tm),
        "psm_effort_demand_fraction": psm_fraction.tolist(),
        "psm_effort_saturated": _by_joint(np.abs(psm_demand) > psm_limit, tp),
    }


def limit_summary(logs: dict, scenario) -> dict:
    """The hardware-limit keys of a run's summary (see the module docstring)."""
    _, x_psm = logs["psm_state"]
    q, v = x_psm[:, :6], x_psm[:, 6:]
    stitching = logs["stitching"][1][:, 0] > 0.5
    active = logs["stitch_active"][1][:, 0] > 0.5
    peak_speed = np.abs(v[stitching]).max(axis=0) if stitching.any() else np.zeros(6)
    # the measured joint accelerations: the 1 kHz velocity log's differences between stitching samples
    t = logs["psm_state"][0]
    both = stitching[1:] & stitching[:-1]
    a = np.diff(v, axis=0)[both] / np.diff(t)[both][:, None]
    peak_acceleration = np.abs(a).max(axis=0) if len(a) else np.zeros(6)
    durations = logs["stitch_duration"][1][:, 0]
    excursion = psm.DVRK.excursion(q).max(axis=0) if len(q) else np.zeros(6)
    return {
        "psm_joint_limits": scenario.psm_joint_limits,
        "stitch_timing": scenario.stitch_timing,
        "stitch_duration_s": float(durations[-1]) if active.any() and len(durations) else None,
        "hardware_limit_excursion": excursion.tolist(),
        "stitch_speed_fraction_of_limit": (peak_speed / psm.VELOCITY_LIMITS).tolist() if stitching.any() else None,
        "stitch_profile": scenario.stitch_profile,
        "stitch_blend": float(scenario.stitch_blend) if scenario.stitch_profile == "trapezoid" else None,
        "stitch_acceleration_fraction_of_limit": (peak_acceleration / psm.ACCELERATION_LIMITS).tolist()
        if stitching.any() else None,
        "psm_velocity_limits": psm.VELOCITY_LIMITS.tolist(),
        "psm_acceleration_limits": psm.ACCELERATION_LIMITS.tolist(),
    }


def derived_signals(scenario, executor, logs, grasp_z, t_grasp) -> dict:
    """The logging-only signals of :data:`_DERIVED`, at the 1 kHz log's times, from the logs.

    ``stitch_progress`` and ``needle_tip_desired`` are the stitch executor's ``s`` and
    planned tip ``p_WT(s)`` (its plan's start at each sample from the logged end time, which the
    operator's absences move on, and its duration);
    ``tov_manipulability`` is :meth:`StitchExecutor.tov_measure` of the logged command;
    ``needle_tip_position`` is the needle's tip carried by the jaws — ``X_W0 · FK(q) · X_TE ·
    X_NG(z)⁻¹`` applied to ``p_NT = [0, r, 0]``, the needle's joint locked at the grasp — and,
    before the grasp, the tip of the needle at rest (it lies in its holder).
    """
    scene = scenario.scene
    t, x = logs["psm_state"]
    _, command = logs["psm_command"]
    _, active_log = logs["stitch_active"]
    active = active_log[:, 0] > 0.5
    n = len(t)
    progress = np.zeros(n)
    tip_desired = np.zeros((n, 3))
    tov = np.full(n, np.nan)
    stitch = scene.stitch_geometry()
    ts, end = logs["stitch_end_time"]
    _, duration_log = logs["stitch_duration"]
    started = np.flatnonzero(np.isfinite(end[:, 0]))
    if len(started):
        duration = float(duration_log[-1, 0])
        # the stitch's start at each sample: its end then less its duration (the operator's absences
        # move it on: the plan's clock stops while away); the end time is logged with the 1 kHz signals
        end_at = end[np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1), 0]
        z = np.asarray(grasp_z, dtype=float)
        for k in np.flatnonzero(active & np.isfinite(end_at)):
            s_k = executor.stitch_parameter(float(t[k]), float(end_at[k]) - duration, duration)
            progress[k] = s_k
            if t[k] > t_grasp + 1e-12:  # a CLIK step has produced this command
                tov[k] = executor.tov_measure(command[k, :6], s_k, z)
    for k in range(n):
        tip_desired[k] = stitch.tip_position(float(progress[k]))
    if scene.needle_pose is None:
        tip = np.tile(stitch.tip_position(0.0), (n, 1))  # at rest (on the stitch's start), before the grasp
    else:
        X_rest = scene.needle_rest_pose()
        tip = np.tile(X_rest.multiply(np.array([0.0, scene.radius, 0.0])), (n, 1))  # where it lies
    if grasp_z is not None:
        held = t > t_grasp + 1e-12 if not scenario.start_grasped else np.ones(n, bool)
        if held.any():
            X_EN = np.linalg.inv(grasp_transform(np.asarray(grasp_z, dtype=float), scene.radius))
            X = scene.tool().gripper_pose(x[held, :6]) @ X_EN
            tip[held] = X[:, :3, :3] @ np.array([0.0, scene.radius, 0.0]) + X[:, :3, 3]
    return {"stitch_progress": (t, progress[:, None]), "needle_tip_desired": (t, tip_desired),
            "needle_tip_position": (t, tip), "tov_manipulability": (t, tov[:, None])}

def alignment_blocked(executor, logs) -> str | None:
    """Why the alignment found no path (the stitch executor's plan, recomputed from the logged
    grasp command), or None."""
    plan = alignment_plan(logs)
    if plan is None or plan["mode"] != "blocked":
        return None
    _, command = logs["grasp_command"]
    k = np.flatnonzero(command[:, 0] > 0.5)[-1]
    return executor.plan_alignment(command[k, 2:4], command[k, 4:10]).reason


def alignment_plan(logs) -> dict | None:
    """The post-grasp alignment's plan from the stitch executor's logged ``alignment`` output:
    ``{"mode", "duration_s", "joint", "reason"}`` (None before a start or without the log)."""
    from drake_suture.kinematics.alignment import MODES

    if "alignment" not in logs or not len(logs["alignment"][1]):
        return None
    mode, duration, joint = logs["alignment"][1][-1]
    name = MODES[int(mode)]
    if name == "none":
        return None
    joint = int(joint)
    reasons = {"task": "along the straight task-space path",
               "joint": "along a joint-space path" + (
                   " (the roll turns a full turn: the stitch fits only from its other 2π-equivalent)" if joint < 0
                   else f" (the straight task-space path crosses joint {joint}'s limit)" if joint
                   else " (the straight task-space path is not plannable)"),
               "blocked": "the needle cannot be carried to the stitch's start: "
                          + (f"its start pose needs joint {joint} outside its range" if joint
                             else "no path within the joint and velocity limits")
                          + "; the PSM held the needle where it was grasped"}
    return {"mode": name, "duration_s": float(duration), "joint": abs(joint), "reason": reasons[name]}


def events(scenario, logs, aborted, unreachable: str | None = None):
    """The run's events, its grasp ``z`` and time, and the reach's closest approach, from the logs.

    ``unreachable``: the reachability check's detail when no grasp is feasible (the run
    ended at t = 0). Returns ``(events, grasp_z, t_grasp, closest_approach)``.
    """
    events = []
    tg, command = logs["grasp_command"]
    _, check = logs["grasp_check"]
    grasped = np.flatnonzero(command[:, 0] > 0.5)
    grasp_z = t_grasp = None
    if len(grasped):
        t_grasp = round(float(command[grasped[0], 1]), 9)  # the latch's time of the grasp
        if scenario.start_grasped:
            grasp_z = command[grasped[0], 2:4].copy()
            events.append({"t": 0.0, "event": "start_grasped", "z": grasp_z.tolist()})
        else:
            k = int(np.argmin(np.abs(tg - t_grasp)))  # the check at the grasp tick: the jaws' projection
            grasp_z = check[k, 4:6].copy()
            events.append({"t": t_grasp, "event": "grasp", "z": grasp_z.tolist(),
                           "position_error_m": float(check[k, 0]), "angle_error_rad": float(check[k, 1])})
        ts, stitching = logs["stitching"]
        started = np.flatnonzero(stitching[:, 0] > 0.5)
        plan = alignment_plan(logs)
        if plan is not None and plan["mode"] == "blocked":
            events.append({"t": t_grasp, "event": "align_blocked", "detail": plan["reason"]})
        if len(started):
            t0 = round(float(ts[started[0]]), 9)
            # the operator's absences hold the plan and move its end on (the end time is logged with
            # the stitching flag, at 1 kHz): before the stitch's start (in the alignment) and after it
            te, end = logs["stitch_end_time"]  # (logged with `stitching`: the same samples)
            finite = np.flatnonzero(np.isfinite(end[:, 0]))
            first = float(end[finite[0], 0]) if len(finite) else math.nan
            at_start = float(end[started[0], 0])
            held_align = at_start - first if len(finite) else 0.0
            held = float(end[finite[-1], 0]) - at_start if len(finite) else 0.0
            # the executor's start: the grasp's tick, later in a run that starts grasped with the operator away
            t_start = t_grasp if not len(finite) or te[finite[0]] <= t_grasp + 0.0015 else round(float(te[finite[0]]) - 0.001, 9)
            if t0 > t_start:
                carried = plan is not None and (plan["mode"] == "joint" or scenario.scene.needle_pose is not None)
                how = f" {plan['reason']}" if carried else ""  # (the default scene's event text as it was)
                away = f", held {held_align:.3f} s while the operator was away" if held_align > 1e-9 else ""
                events.append({"t": t_start, "event": "align_start", "detail": "the needle is brought onto the "
                               f"stitch's start pose in {t0 - t_start - max(held_align, 0.0):.3f} s{how}{away}"})
            events.append({"t": t0, "event": "stitch_start"})
            duration = float(logs["stitch_duration"][1][-1, 0])
            if held > 1e-9:
                events.append({"t": round(t0 + duration + held, 9), "event": "stitch_end", "duration_s": duration,
                               "held_s": round(held, 9)})
            else:
                events.append({"t": round(t0 + duration, 9), "event": "stitch_end", "duration_s": duration})
    elif unreachable is not None and aborted is None:
        events.append({"t": 0.0, "event": "out_of_reach", "detail": unreachable})
    elif aborted is None:
        t_end = round(float(logs["psm_state"][0][-1]), 9)
        events.append({"t": t_end, "event": "reach_timeout",
                       "detail": f"the jaws did not settle on the needle within {scenario.reach_timeout} s"})
    closest = None
    tol = np.array([scenario.grasp_position_tolerance, scenario.grasp_angle_tolerance, scenario.grasp_speed_tolerance])
    measured = np.flatnonzero(np.all(np.isfinite(check[:, :3]), axis=1))
    if len(measured):
        score = np.max(check[measured, :3] / tol, axis=1)
        k = measured[int(np.argmin(score))]
        closest = {"score": float(score.min()), "t": round(float(tg[k]), 9), "position_error_m": float(check[k, 0]),
                   "angle_error_rad": float(check[k, 1]), "speed_m_s": float(check[k, 2])}
    return events, grasp_z, t_grasp, closest

def check_line(scenario, logs, k: int) -> str:
    """The grasp check at log row ``k`` against the tolerances, one phrase."""
    c = logs["grasp_check"][1][k]
    return (f"{c[0] * 1e3:.2f} mm, {c[1]:.3f} rad, {c[2] * 1e3:.1f} mm/s against {scenario.grasp_position_tolerance * 1e3:g}"
            f" mm, {scenario.grasp_angle_tolerance:g} rad, {scenario.grasp_speed_tolerance * 1e3:g} mm/s")


def no_grasp_reason(scenario, logs, run: dict) -> dict:
    """Why the gripper never closed (see :data:`drake_suture.results.verdict.NO_GRASP_REASONS`), from the logs."""
    ta, valid = logs["grasp_valid"]
    _, guiding = logs["guiding"]
    _, age = logs["estimate_age"]
    _, rejected = logs["estimate_rejected"]
    tf, teleop_sat = logs["teleop_saturated"]
    if run.get("unreachable"):
        return {"reason": "out_of_reach", "detail": f"checked before the reach: {run['unreachable']}"}
    if not len(ta):
        return {"reason": "jaws_not_within_tolerance", "detail": "the run ended before the first guidance tick"}
    t_last = ta[-1]
    if scenario.guidance and not (valid[:, 0] > 0.5).any():
        return {"reason": "out_of_reach", "detail": "the optimizer found no feasible grasp on this stitch "
                "(every grasp it tried crosses a joint limit or leaves the workspace): no guidance was rendered"}
    _, present = logs["operator_present"]
    tj, jaws = logs["jaws"]
    _, hand_on = logs["hand_on_handle"]
    if present[-1, 0] < 0.5:
        away = spans(present[:, 0] < 0.5, tj)[-1][0]
        return {"reason": "operator_absent", "detail": f"the operator was away from the console from t = {away:.3f} s "
                "to the end of the reach (console.operator_present 0): no guidance, no grasp"}
    if hand_on[-1, 0] < 0.5:
        off = spans(hand_on[:, 0] < 0.5, tj)[-1][0]
        return {"reason": "operator_let_go", "detail": f"the operator let go of the MTM handle: hands-off detected "
                f"at t = {off:.3f} s from the force observer's estimate and the handle's motion; the guidance "
                "faded out and the released handle was not carried to the grasp"}
    end = tf >= t_last - 0.5  # the reach's last half second
    held = np.flatnonzero((teleop_sat[end] > 0.5).all(axis=0)) if end.any() else []
    if len(held):
        joints = ", ".join(str(j + 1) for j in held)
        return {"reason": "out_of_reach", "detail": f"the PSM was held at a joint limit (joint {joints}) for the "
                "reach's last 0.5 s: the grasp the operator reached for is beyond the PSM's range"}
    if scenario.guidance and guiding[-1, 0] < 0.5:
        if rejected[-1, 0] > 0.5:  # (a rejected measurement also ages the estimate: this first)
            return {"reason": "estimate_rejected", "detail": "the pose filter was rejecting the tracker's "
                    "measurements at the end of the reach: the guidance had faded out"}
        if age[-1, 0] > scenario.guidance_max_estimate_age or not np.isfinite(age[-1, 0]):
            return {"reason": "estimate_stale", "detail": f"the needle estimate was {age[-1, 0]:.3f} s old at the "
                    f"end of the reach (> guidance_max_estimate_age {scenario.guidance_max_estimate_age} s): "
                    "the guidance had faded out"}
    c = run.get("closest_approach")
    if c is None:
        return {"reason": "jaws_not_within_tolerance", "detail": "no approach was measured"}
    detail = (f"closest approach at t = {c['t']:.3f} s: {c['position_error_m'] * 1e3:.2f} mm, "
              f"{c['angle_error_rad']:.3f} rad, {c['speed_m_s'] * 1e3:.1f} mm/s (tolerances "
              f"{scenario.grasp_position_tolerance * 1e3:g} mm, {scenario.grasp_angle_tolerance:g} rad, "
              f"{scenario.grasp_speed_tolerance * 1e3:g} mm/s)")
    err = run.get("estimate_error_m")
    if err is not None and err > max(scenario.grasp_position_tolerance, 0.002):  # beyond the camera's noise
        detail += (f"; the tracked needle pose was {err * 1e3:.1f} mm from the true one at the end of the reach "
                   "(a biased tracker leads the guidance, and the jaws, off the needle)")
    elif jaws[-1, 0] > 0.5:
        k = int(np.flatnonzero(np.diff(np.r_[0.0, jaws[:, 1]]) > 0.5)[-1])
        return {"reason": "closed_on_nothing", "detail": f"the operator's pinch at t = {tj[k]:.3f} s closed the "
                f"jaws outside the grasp tolerances ({check_line(scenario, logs, k)}), and they stayed closed"}
    return {"reason": "jaws_not_within_tolerance", "detail": detail}


def summarize(scenario, logs, events, grasp_z, t_grasp, run, wall) -> dict:
    """The run's summary, computed from the logged signals only.

    ``run`` holds what the run loop measured besides the logs: ``aborted`` (the
    fault that stopped it, or None), ``closest_approach`` (the reach's closest
    approach of the jaws to the needle) and ``estimate_error_m``.
    """
    scene = scenario.resolved_scene()
    t, x_psm = logs["psm_state"]
    q, v = x_psm[:, :6], x_psm[:, 6:]
    _, active = logs["stitch_active"]
    _, stitching_log = logs["stitching"]
    stitching = stitching_log[:, 0] > 0.5  # the stitch proper (after the post-grasp alignment)
    _, sat = logs["stitch_saturated"]
    _, tip = logs["needle_tip_position"]
    _, tip_d = logs["needle_tip_desired"]
    _, tov = logs["tov_manipulability"]
    limits = scenario.joint_limits()
    span = limits.span
    tip_err = np.linalg.norm(tip - tip_d, axis=1)
    in_stitch = stitching.copy()
    commanding = active[:, 0] > 0.5
    # a joint is at its limit while the executor commands the PSM when the executor held it there
    # (its saturation flag) or the plant's own joint reached the limit
    at_limit = (np.minimum(limits.upper - q, q - limits.lower) <= PLANT_LIMIT_CONTACT) & commanding[:, None]
    sat = np.where(at_limit, 1.0, sat)
    saturated_any = (sat[commanding] > 0.5).any(axis=0) if commanding.any() else np.zeros(6, bool)
    peak_speed = np.abs(v[in_stitch]).max(axis=0) if in_stitch.any() else np.zeros(6)
    margin = limits.margin_fraction(q[in_stitch]).min(axis=0) if in_stitch.any() else np.full(6, np.nan)
    tg, zlog = logs["grasp"]
    _, cost = logs["cost"]
    _, iters = logs["optimizer_iterations"]
    _, status = logs["optimizer_status"]
    _, wrench = logs["rendered_wrench"]
    force = np.linalg.norm(wrench[:, :3], axis=1)
    reach = tg < (t_grasp if t_grasp is not None else np.inf)
    # the optimizer's iterate history: one entry per accepted iteration count
    it = iters[:, 0].astype(int)
    first = np.r_[True, np.diff(it) != 0] if len(it) else np.zeros(0, dtype=bool)
    sim_time = float(t[-1]) if len(t) else 0.0
    k_speed = int(np.argmax(np.max(np.abs(v) / span, axis=1) * in_stitch)) if in_stitch.any() else 0
    tov_stitch = tov[in_stitch, 0] if in_stitch.any() else np.array([np.nan])
    tov_valid = in_stitch & np.isfinite(tov[:, 0])
    k_tov = int(np.argmin(np.where(tov_valid, tov[:, 0], np.inf))) if tov_valid.any() else None
    ta, age = logs["estimate_age"]
    _, rejected = logs["estimate_rejected"]
    _, guiding = logs["guiding"]
    _, valid = logs["grasp_valid"]
    _, ctrl_fault = logs["controller_input_fault"]
    _, torque = logs["mtm_torque"]
    before = ta < (t_grasp if t_grasp is not None else np.inf)
    faults = {
        "stale_estimate": spans((age[:, 0] > scenario.guidance_max_estimate_age) & before, ta),
        "rejected_measurement": spans((rejected[:, 0] > 0.5) & before, ta),
        "optimizer_infeasible": spans((valid[:, 0] < 0.5) & before, ta),
        "controller_input_fault": spans(ctrl_fault[:, 0] > 0.5, ta),
    }
    if faults["optimizer_infeasible"] and not any(e.get("event") == "optimizer_infeasible" for e in events):
        events.append({"t": faults["optimizer_infeasible"][0][0], "event": "optimizer_infeasible",
                       "detail": "no feasible grasp on this stitch: no guidance force rendered"})
    _, mtm_x = logs["mtm_state"]
    _, progress = logs["stitch_progress"]
    progress_final = float(progress[-1, 0]) if len(progress) else 0.0
    over_tol = np.flatnonzero(in_stitch & (tip_err > scenario.path_tolerance))
    over_speed = (np.abs(v) > psm.VELOCITY_LIMITS) & in_stitch[:, None]
    max_tip_error = float(tip_err[in_stitch].max()) if in_stitch.any() else None
    saturated_joints = [int(i + 1) for i in np.flatnonzero(saturated_any)]
    saturated_spans = {str(i + 1): spans(sat[:, i] > 0.5, t) for i in np.flatnonzero(saturated_any)}
    grasped = t_grasp is not None
    verdict = decide(aborted=run.get("aborted"), grasped=grasped,
                     no_grasp=None if grasped or run.get("aborted") else no_grasp_reason(scenario, logs, run),
                     saturated_joints=saturated_joints, saturated_spans=saturated_spans,
                     max_tip_error=max_tip_error if max_tip_error is not None else 0.0,
                     tip_error_exceeded_at=float(t[over_tol[0]]) if len(over_tol) else None,
                     progress_final=progress_final, path_tolerance=scenario.path_tolerance,
                     alignment_blocked=run.get("alignment_blocked"),
                     stitch_start=float(t[np.argmax(stitching)]) if stitching.any() else None)
    closest = run.get("closest_approach")
    console, console_events = console_summary(scenario, logs)
    events.extend(console_events)
    return {
        "scenario": scenario.name,
        "outcome": verdict["outcome"],
        "outcome_reason": verdict["reason"],
        "outcome_detail": verdict["detail"],
        "aborted_at_s": run["aborted"]["t"] if run.get("aborted") else None,
        "stitch_progress_final": progress_final,
        "path_tolerance_m": scenario.path_tolerance,
        "guidance": scenario.guidance,
        "grasp_z": None if grasp_z is None else [float(x) for x in grasp_z],
        "grasp_time_s": t_grasp,
        "saturated_joints": saturated_joints,
        "saturated_spans_s": saturated_spans,
        "max_tip_error_m": max_tip_error,
        "speed_limit_excursions_s": {str(i + 1): spans(over_speed[:, i], t)
                                     for i in np.flatnonzero(over_speed.any(axis=0))},
        "closest_approach": None if closest is None else {k: closest[k] for k in (
            "t", "position_error_m", "angle_error_rad", "speed_m_s")},
        "peak_joint_speed": peak_speed.tolist() if in_stitch.any() else None,
        "peak_joint_speed_normalized": (peak_speed / span).tolist() if in_stitch.any() else None,
        "peak_speed_time_s": float(t[k_speed]) if in_stitch.any() else None,
        "min_tov_manipulability": float(np.nanmin(tov_stitch)) if np.any(np.isfinite(tov_stitch)) else None,
        "min_tov_time_s": float(t[k_tov]) if k_tov is not None else None,
        "min_joint_margin_fraction": margin.tolist() if in_stitch.any() else None,
        "optimizer": {
            "z0": [float(x) for x in scene.z0],
            "z_star": zlog[-1].tolist() if len(zlog) else None,
            "z_at_grasp_time": zlog[reach][-1].tolist() if reach.any() else None,
            "H": [float(c) for c in cost[first, 0]],
            "z_history": zlog[first].tolist(),
            "iterations": int(it[-1]) if len(it) else 0,
            "status": STATUS_NAMES.get(int(status[-1, 0]), "unknown") if len(status) else "unknown",
        },
        "peak_guidance_force_n": float(force[reach].max()) if reach.any() else 0.0,
        "peak_guidance_torque_nm": float(np.linalg.norm(wrench[reach, 3:], axis=1).max()) if reach.any() else 0.0,
        # (the drop to zero when the operator leaves the console is the one step the rate bound allows)
        "peak_guidance_force_rate_n_per_s": float(np.linalg.norm(np.diff(wrench[:, :3], axis=0), axis=1)[
            logs["operator_present"][1][1:, 0] > 0.5].max(initial=0.0) / scenario.guidance_period),
        "fault_spans_s": faults,
        **console,
        "min_guidance_gain_before_grasp": float(guiding[before, 0].min()) if before.any() else None,
        "all_commands_finite": bool(np.all(np.isfinite(torque)) and np.all(np.isfinite(logs["psm_command"][1]))),
        "peak_psm_speed_over_limit_teleop": (np.abs(v[~commanding]) / psm.VELOCITY_LIMITS).max(axis=0).tolist()
        if (~commanding).any() else [0.0] * 6,
        "mtm_max_speed_rad_s": float(np.abs(mtm_x[:, 7:]).max()) if len(mtm_x) else None,
        "mtm_within_limits": bool(np.all(mtm_x[:, :7] >= MTM_LOWER - 1e-3) and np.all(mtm_x[:, :7] <= MTM_UPPER + 1e-3)),
        "psm_within_limits": bool(np.all(q >= limits.lower - 1e-3) and np.all(q <= limits.upper + 1e-3)),
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "events": events,
        "scene": {"rcm_position": scene.rcm_position, "rcm_rpy_deg": scene.rcm_rpy_deg,
                  "stitch": {"p_i": scene.stitch.p_i, "p_e": scene.stitch.p_e, "c": scene.stitch.c},
                  "needle_pose": scene.needle_pose_record()},
        "mtm_base": X_W_MTM.translation().tolist(),
    }


__all__ = ["MTM_SIGNALS", "PSM_SIGNALS", "alignment_plan", "derived_signals", "effort_summary", "events",
           "limit_summary", "no_grasp_reason", "psm_effort_demand", "psm_pd_gains", "spans", "summarize"]
