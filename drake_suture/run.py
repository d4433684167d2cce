"""Running a scenario end to end: phases, logs, summary.json and the paper's figures.

Phases (paper Sec. II): reach-to-grasp (the operator on the MTM, the PSM
following, guidance on or off) → grasp (the gripper closes when the jaws are
within tolerance of the needle manifold and nearly still; the achieved grasp is
the jaw pose projected onto the manifold) → stitch (CLIK at 1 ms, joint
saturation, the needle moving with the jaws). Every number in the summary and
every curve in the plots comes from a Drake log sink of the simulated run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput

from drake_suture import psm
from drake_suture.effort_metrics import effort_summary, spans as _spans
from drake_suture.limit_metrics import limit_summary
from drake_suture.needle_model import NeedleHandles, close_gripper, place_free_needle
from drake_suture.diagram import MakeSutureDiagram
from drake_suture.scenario import SutureScenario, needle_rest_pose
from drake_suture.mtm import X_W_MTM
from drake_suture.systems.grasp_optimizer import STATUS_NAMES
from drake_suture.mtm import LOWER_LIMITS as MTM_LOWER, UPPER_LIMITS as MTM_UPPER
from drake_suture.mtm import VELOCITY_LIMITS as MTM_VELOCITY_LIMITS

#: A run is aborted as ``unstable`` once an MTM joint moves faster than this many times its
#: dVRK velocity limit: a surgeon's reach stays below 1x and a 30 N shove on the handle
#: reaches ~7x (tests/test_safety.py), while a diverging hand-controller loop passes 100x.
UNSTABLE_SPEED_FACTOR = 10.0
#: A PSM joint within this distance of its limit [rad, m] counts as at the limit.
PLANT_LIMIT_CONTACT = 1e-6
from drake_suture.systems.mapping import MTM_HOME
from drake_suture.outputs import OutputFolder, dumps
from drake_suture.verdict import decide

#: Logged signals and their sampling periods (the rate of the system producing them).
_FAST = ["psm_state", "psm_command", "stitch_saturated", "teleop_saturated", "stitch_active", "stitching",
         "applied_wrench", "psm_net_actuation", "psm_feedforward"]
#: Signals for logging only, computed after the run from the logged ones with the systems'
#: own formulas (:func:`derived_signals`), not in the 1 kHz loop.
_DERIVED = ["stitch_progress", "needle_tip_desired", "needle_tip_position", "tov_manipulability"]
_SLOW = ["grasp", "cost", "optimizer_iterations", "optimizer_status", "grasp_valid", "rendered_wrench",
         "human_wrench_estimate", "mtm_state", "estimate_age", "estimate_rejected", "guiding",
         "controller_input_fault", "mtm_torque", "mtm_torque_demand", "mtm_torque_saturated",
         "stitch_duration", "stitch_end_time", "grasp_command", "grasp_check", "phase"]



@dataclass
class RunResult:
    summary: dict
    logs: dict = field(repr=False)
    events: list = field(default_factory=list)
    #: the exception that aborted the run (``outcome: aborted``), else None
    error: BaseException | None = field(default=None, repr=False)


def _needle_handles(plant, radius: float) -> NeedleHandles:
    instance = plant.GetModelInstanceByName("needle")
    (constraint,) = plant.GetConstraintIds()
    return NeedleHandles(instance=instance, body=plant.GetBodyByName("needle", instance),
                         joint=plant.GetJointByName("needle_in_jaws", instance), hold_constraint=constraint,
                         radius=radius)


def run_scenario(scenario: SutureScenario, out_dir=None, meshcat=None, plots: bool = True) -> RunResult:
    """Simulates ``scenario``; writes ``summary.json`` and the figures into ``out_dir``.

    ``out_dir`` (a path or an :class:`~drake_suture.outputs.OutputFolder`) is checked
    before anything is simulated, and filled atomically: the files are written into a
    staging folder beside it and moved into place together at the end, so an
    interrupted or failed run leaves its previous contents untouched.

    A fault during the simulation (a Drake error, a non-finite state, an exception
    in a system) does not raise: the run ends there with ``outcome: aborted`` (its
    reason and time in the summary) and the files of what was simulated are written.
    Bad input raises ValueError before anything is built.
    """
    scenario.validate()
    out = out_dir if isinstance(out_dir, OutputFolder) or out_dir is None else OutputFolder(out_dir)
    try:
        try:
            result = _simulate(scenario, meshcat)
            if out is not None:
                _write_outputs(result, scenario, out.path, meshcat, plots)
                out.commit()
        except ValueError as err:  # the input was validated: this is a failure of the run, not bad input
            raise RuntimeError(f"{type(err).__name__}: {err}") from err
    except BaseException:
        if out is not None:
            out.discard()
        raise
    return result


def _write_outputs(result: RunResult, scenario: SutureScenario, folder: Path, meshcat, plots: bool) -> None:
    (folder / "summary.json").write_text(dumps(result.summary))
    if meshcat is not None:
        (folder / "meshcat.html").write_text(meshcat.StaticHtml())
    if plots:
        from drake_suture.plots import write_figures

        write_figures(result.summary, result.logs, scenario, folder)


def _simulate(scenario: SutureScenario, meshcat=None) -> RunResult:
    scene = scenario.resolved_scene()
    builder = DiagramBuilder()
    suture = builder.AddNamedSystem("suture", MakeSutureDiagram(scenario, meshcat))
    h, g = scenario.plant_time_step, scenario.guidance_period
    loggers = {}
    for name in _FAST:
        loggers[name] = LogVectorOutput(suture.GetOutputPort(name), builder, publish_period=h)
    for name in _SLOW:
        loggers[name] = LogVectorOutput(suture.GetOutputPort(name), builder, publish_period=g)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()

    station = suture.GetSubsystemByName("station")
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    psm_instance = plant.GetModelInstanceByName("psm")
    mtm_instance = plant.GetModelInstanceByName("mtm")
    executor = suture.GetSubsystemByName("stitch_executor")
    follower = suture.GetSubsystemByName("psm_follower")
    radius = scene.radius  # (a property that rebuilds the stitch geometry: read once)
    needle = _needle_handles(plant, radius)

    plant.SetPositions(plant_context, mtm_instance, MTM_HOME)
    supervisor = suture.GetSubsystemByName("supervisor")
    if scenario.start_grasped:
        grasp_z = np.asarray(scene.grasp, dtype=float)
        q0 = executor.start_configuration(grasp_z)
        plant.SetPositions(plant_context, psm_instance, q0)
        close_gripper(plant, plant_context, needle, grasp_z)  # initial conditions: the needle in the jaws
    else:
        q0 = follower.GetOutputPort("psm_desired_state").Eval(follower.GetMyContextFromRoot(context))[:6]
        plant.SetPositions(plant_context, psm_instance, q0)
        place_free_needle(plant_context, needle, needle_rest_pose(scene))

    visualizer = None
    if meshcat is not None:
        visualizer = station.GetSubsystemByName("meshcat_visualizer")
        visualizer.StartRecording()
    simulator = Simulator(diagram, context)
    supervisor_context = supervisor.GetMyContextFromRoot(context)
    check_port = supervisor.GetOutputPort("grasp_check")
    aborted = None
    pending = []  # the grasp the monitor stopped at, for the needle to be locked into the jaws
    t_done = [scenario.reach_timeout]  # the run's end as the supervisor last said (Supervisor.end_time)

    def monitor(root_context):
        """Stops the simulation at the grasp (to lock the needle), at the run's end (the
        supervisor's ``end_time``, read at the 5 ms ticks), or at a non-finite or diverging state."""
        nonlocal aborted
        t_now = root_context.get_time()
        k = t_now / g
        if abs(k - round(k)) < 1e-6:  # the 5 ms tick
            if not np.all(np.isfinite(plant.GetPositionsAndVelocities(plant_context))):
                aborted = {"reason": "non_finite_state", "t": t_now, "message": (
                    "the plant state became non-finite: the closed loop went unstable; lower the operator's "
                    "stiffness, damping or tremor, or the plant_time_step")}
                return EventStatus.ReachedTermination(supervisor, "non-finite state")
            v_mtm = np.abs(plant.GetVelocities(plant_context, mtm_instance))
            over = v_mtm / MTM_VELOCITY_LIMITS
            if over.max() > UNSTABLE_SPEED_FACTOR:
                j = int(np.argmax(over))
                aborted = {"reason": "unstable", "t": t_now, "message": (
                    f"the MTM diverged: joint {j + 1} at {v_mtm[j]:.1f} rad/s, {over[j]:.1f}x its velocity limit "
                    f"(the hand and the impedance controller oscillate on the wrist; "
                    + ("a partly compliant operator (operator.compliance "
                       f"{scenario.operator.compliance:g} < 1) pushing against the guidance is a known unstable case: "
                       "use compliance 1, or --no-guidance" if scenario.guidance and scenario.operator.compliance < 1
                       else "lower the operator's stiffness, damping or tremor") + ")")}
                return EventStatus.ReachedTermination(supervisor, "unstable")
            if supervisor.grasp(supervisor_context) is None:
                check = check_port.Eval(supervisor_context)  # [e_p, e_a, speed, ready, n, α] at the tick
                if check[3] > 0.5 and not needle.joint.is_locked(plant_context):
                    pending.append(np.array(check[4:6]))
                    return EventStatus.ReachedTermination(supervisor, "grasp")
            t_done[0] = supervisor.end_time(supervisor_context)
        if t_now >= t_done[0] - 1e-12:
            return EventStatus.ReachedTermination(supervisor, "done")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    wall = time.perf_counter()
    try:
        try:
            simulator.Initialize()
            t_final = scenario.simulated_time_bound()
            while True:
                simulator.AdvanceTo(t_final)
                if not pending:
                    break
                close_gripper(plant, plant_context, needle, pending.pop())  # what only the outside can do
        except (KeyboardInterrupt, SystemExit) as err:
            err.sim_time = context.get_time()  # for the caller's message
            raise
        except Exception as err:  # a fault stops the run: the verdict says what and when
            first = _first_sentence(err)
            numerical = any(k in str(err) for k in ("NaN", "nan", "converge", "finite", "SAP"))
            hint = ("a smaller plant_time_step or gentler operator settings (stiffness, tremor, shove) may avoid it"
                    if numerical else "this is a fault in a system: run with --debug for its traceback")
            aborted = {"reason": "simulation_error", "t": float(context.get_time()),
                       "message": f"the simulation failed ({type(err).__name__}: {first}); {hint}",
                       "exception": err}
        estimate_error = None
        if supervisor.grasp(supervisor_context) is None and aborted is None:
            pose_filter = suture.GetSubsystemByName("needle_pose_filter")
            X_est = pose_filter.GetOutputPort("needle_pose").Eval(pose_filter.GetMyContextFromRoot(context))
            X_true = plant.EvalBodyPoseInWorld(plant_context, needle.body)
            estimate_error = float(np.linalg.norm(X_est.translation() - X_true.translation()))
    finally:
        wall = time.perf_counter() - wall
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()

    logs = {}
    for name, logger in loggers.items():
        log = logger.FindLog(context)
        logs[name] = (log.sample_times().copy(), log.data().T.copy())
    events, grasp_z, t_grasp, closest = _events(scenario, logs, aborted)
    logs.update(derived_signals(scenario, executor, logs, grasp_z, t_grasp))
    run = {"aborted": aborted, "closest_approach": closest, "estimate_error_m": estimate_error}
    summary = summarize(scenario, logs, events, grasp_z, t_grasp, run, wall)
    summary.update(effort_summary(logs, scenario.plant_time_step))
    summary.update(limit_summary(logs, scenario))
    return RunResult(summary=summary, logs=logs, events=events,
                     error=aborted.get("exception") if aborted is not None else None)


def derived_signals(scenario, executor, logs, grasp_z, t_grasp) -> dict:
    """The logging-only signals of :data:`_DERIVED`, at the 1 kHz log's times, from the logs.

    ``stitch_progress`` and ``needle_tip_desired`` are the stitch executor's ``s`` and
    planned tip ``p_WT(s)`` (its plan's start and duration from the 5 ms log);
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
        duration = float(duration_log[started[0], 0])
        t0 = float(end[started[0], 0]) - duration
        z = np.asarray(grasp_z, dtype=float)
        for k in np.flatnonzero(active):
            s_k = min(max((t[k] - t0) / duration, 0.0), 1.0)
            progress[k] = s_k
            if t[k] > t_grasp + 1e-12:  # a CLIK step has produced this command
                tov[k] = executor.tov_measure(command[k, :6], s_k, z, duration)
    for k in range(n):
        tip_desired[k] = stitch.tip_position(float(progress[k]))
    tip = np.tile(stitch.tip_position(0.0), (n, 1))  # at rest, before the grasp
    if grasp_z is not None:
        held = t > t_grasp + 1e-12 if not scenario.start_grasped else np.ones(n, bool)
        if held.any():
            from drake_suture.needle import grasp_transform

            X_EN = np.linalg.inv(grasp_transform(np.asarray(grasp_z, dtype=float), scene.radius))
            X = scene.X_W_RCM.GetAsMatrix4() @ psm.forward_kinematics(x[held, :6]) @ scene.X_TE @ X_EN
            tip[held] = X[:, :3, :3] @ np.array([0.0, scene.radius, 0.0]) + X[:, :3, 3]
    return {"stitch_progress": (t, progress[:, None]), "needle_tip_desired": (t, tip_desired),
            "needle_tip_position": (t, tip), "tov_manipulability": (t, tov[:, None])}


def _events(scenario, logs, aborted):
    """The run's events, its grasp ``z`` and time, and the reach's closest approach, from the logs.

    Returns ``(events, grasp_z, t_grasp, closest_approach)``.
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
        if len(started):
            t0 = round(float(ts[started[0]]), 9)
            if t0 > t_grasp:
                events.append({"t": t_grasp, "event": "align_start", "detail": "the needle is brought onto the "
                               f"stitch's start pose in {t0 - t_grasp:.3f} s"})
            events.append({"t": t0, "event": "stitch_start"})
            duration = float(logs["stitch_duration"][1][-1, 0])
            events.append({"t": round(t0 + duration, 9), "event": "stitch_end", "duration_s": duration})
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


def _first_sentence(err: BaseException) -> str:
    """The first sentence of an error's message (Drake's can run to a paragraph)."""
    text = " ".join(str(err).split())
    if not text:
        return type(err).__name__
    end = text.find(". ")
    return text if end < 0 else text[:end + 1]


def _no_grasp_reason(scenario, logs, run: dict) -> dict:
    """Why the gripper never closed (see :data:`drake_suture.verdict.NO_GRASP_REASONS`), from the logs."""
    ta, valid = logs["grasp_valid"]
    _, guiding = logs["guiding"]
    _, age = logs["estimate_age"]
    _, rejected = logs["estimate_rejected"]
    tf, teleop_sat = logs["teleop_saturated"]
    if not len(ta):
        return {"reason": "jaws_not_within_tolerance", "detail": "the run ended before the first guidance tick"}
    t_last = ta[-1]
    if scenario.guidance and not (valid[:, 0] > 0.5).any():
        return {"reason": "out_of_reach", "detail": "the optimizer found no feasible grasp on this stitch "
                "(every grasp it tried crosses a joint limit or leaves the workspace): no guidance was rendered"}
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
    margin = (np.minimum(limits.upper - q[in_stitch], q[in_stitch] - limits.lower) / span).min(axis=0) \
        if in_stitch.any() else np.full(6, np.nan)
    tg, zlog = logs["grasp"]
    _, cost = logs["cost"]
    _, iters = logs["optimizer_iterations"]
    _, status = logs["optimizer_status"]
    _, wrench = logs["rendered_wrench"]
    force = np.linalg.norm(wrench[:, :3], axis=1)
    reach = tg < (t_grasp if t_grasp is not None else np.inf)
    # the optimizer's iterate history: one entry per accepted iteration count
    it = iters[:, 0].astype(int)
    first = np.r_[True, np.diff(it) != 0]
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
        "stale_estimate": _spans((age[:, 0] > scenario.guidance_max_estimate_age) & before, ta),
        "rejected_measurement": _spans((rejected[:, 0] > 0.5) & before, ta),
        "optimizer_infeasible": _spans((valid[:, 0] < 0.5) & before, ta),
        "controller_input_fault": _spans(ctrl_fault[:, 0] > 0.5, ta),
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
    saturated_spans = {str(i + 1): _spans(sat[:, i] > 0.5, t) for i in np.flatnonzero(saturated_any)}
    grasped = t_grasp is not None
    verdict = decide(aborted=run.get("aborted"), grasped=grasped,
                     no_grasp=None if grasped or run.get("aborted") else _no_grasp_reason(scenario, logs, run),
                     saturated_joints=saturated_joints, saturated_spans=saturated_spans,
                     max_tip_error=max_tip_error if max_tip_error is not None else 0.0,
                     tip_error_exceeded_at=float(t[over_tol[0]]) if len(over_tol) else None,
                     progress_final=progress_final, path_tolerance=scenario.path_tolerance)
    closest = run.get("closest_approach")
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
        "speed_limit_excursions_s": {str(i + 1): _spans(over_speed[:, i], t)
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
        "peak_guidance_force_rate_n_per_s": float(np.linalg.norm(np.diff(wrench[:, :3], axis=0), axis=1).max(initial=0.0)
                                                  / scenario.guidance_period),
        "fault_spans_s": faults,
        "min_guidance_gain_before_grasp": float(guiding[before, 0].min()) if before.any() else None,
        "all_commands_finite": bool(np.all(np.isfinite(torque)) and np.all(np.isfinite(logs["psm_command"][1]))),
        "peak_psm_speed_over_limit_teleop": (np.abs(v[~commanding]) / psm.VELOCITY_LIMITS).max(axis=0).tolist()
        if (~commanding).any() else [0.0] * 6,
        "mtm_max_speed_rad_s": float(np.abs(mtm_x[:, 7:]).max()),
        "mtm_within_limits": bool(np.all(mtm_x[:, :7] >= MTM_LOWER - 1e-3) and np.all(mtm_x[:, :7] <= MTM_UPPER + 1e-3)),
        "psm_within_limits": bool(np.all(q >= limits.lower - 1e-3) and np.all(q <= limits.upper + 1e-3)),
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "events": events,
        "scene": {"rcm_position": scene.rcm_position, "rcm_rpy_deg": scene.rcm_rpy_deg,
                  "stitch": {"p_i": scene.stitch.p_i, "p_e": scene.stitch.p_e, "c": scene.stitch.c}},
        "mtm_base": X_W_MTM.translation().tolist(),
    }
