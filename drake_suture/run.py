"""Running a scenario end to end: phases, logs, summary.json and the paper's figures.

Phases (paper Sec. II): reach-to-grasp (the operator on the MTM, the PSM
following, guidance on or off) → grasp (the gripper closes when the jaws are
within tolerance of the needle manifold and nearly still; the achieved grasp is
the jaw pose projected onto the manifold) → stitch (CLIK at 1 ms, joint
saturation, the needle moving with the jaws). Every number in the summary and
every curve in the plots comes from a Drake log sink of the simulated run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_suture import psm
from drake_suture.limit_metrics import limit_summary
from drake_suture.needle import project_grasp
from drake_suture.needle_model import NeedleHandles, close_gripper, place_free_needle
from drake_suture.scenario import MakeSutureDiagram, SutureScenario, needle_rest_pose
from drake_suture.station import X_W_MTM
from drake_suture.systems.grasp_optimizer import STATUS_NAMES
from drake_suture.mtm import LOWER_LIMITS as MTM_LOWER, UPPER_LIMITS as MTM_UPPER
from drake_suture.systems.mapping import MTM_HOME

#: Logged signals and their sampling periods (the rate of the system producing them).
_FAST = ["psm_state", "psm_command", "needle_tip_position", "needle_tip_desired", "gripper_position",
         "stitch_saturated", "teleop_saturated", "stitch_active", "stitching", "stitch_progress", "tov_manipulability",
         "applied_wrench"]
_SLOW = ["grasp", "cost", "optimizer_iterations", "optimizer_status", "grasp_valid", "rendered_wrench",
         "human_wrench_estimate", "mtm_state", "estimate_age", "estimate_rejected", "guiding",
         "controller_input_fault", "mtm_torque", "stitch_duration"]


class SimulationError(RuntimeError):
    """The simulation could not be completed; the message says why and when."""


@dataclass
class RunResult:
    summary: dict
    logs: dict = field(repr=False)
    events: list = field(default_factory=list)


def _needle_handles(plant, radius: float) -> NeedleHandles:
    instance = plant.GetModelInstanceByName("needle")
    (constraint,) = plant.GetConstraintIds()
    return NeedleHandles(instance=instance, body=plant.GetBodyByName("needle", instance),
                         joint=plant.GetJointByName("needle_in_jaws", instance), hold_constraint=constraint,
                         radius=radius)


def run_scenario(scenario: SutureScenario, out_dir: Path | None = None, meshcat=None,
                 plots: bool = True) -> RunResult:
    """Simulates ``scenario``; writes ``summary.json`` and the figures into ``out_dir``."""
    scenario.validate()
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

    plant = suture.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    psm_instance = plant.GetModelInstanceByName("psm")
    mtm_instance = plant.GetModelInstanceByName("mtm")
    executor = suture.GetSubsystemByName("stitch_executor")
    executor_context = executor.GetMyMutableContextFromRoot(context)
    follower = suture.GetSubsystemByName("psm_follower")
    radius = scene.radius  # (a property that rebuilds the stitch geometry: read once)
    needle = _needle_handles(plant, radius)
    gripper = plant.GetFrameByName("gripper", psm_instance)

    plant.SetPositions(plant_context, mtm_instance, MTM_HOME)
    events = []
    grasp_z = None
    t_grasp = None
    if scenario.start_grasped:
        grasp_z = np.asarray(scene.grasp, dtype=float)
        q0 = executor.start_configuration(grasp_z)
        plant.SetPositions(plant_context, psm_instance, q0)
        close_gripper(plant, plant_context, needle, grasp_z)
        stitch_duration = executor.start(executor_context, 0.0, grasp_z, q0)
        t_grasp = 0.0
        events.append({"t": 0.0, "event": "start_grasped", "z": grasp_z.tolist()})
    else:
        q0 = follower.GetOutputPort("psm_desired_state").Eval(follower.GetMyContextFromRoot(context))[:6]
        plant.SetPositions(plant_context, psm_instance, q0)
        place_free_needle(plant_context, needle, needle_rest_pose(scene))

    visualizer = None
    if meshcat is not None:
        visualizer = suture.GetSubsystemByName("meshcat_visualizer")
        visualizer.StartRecording()
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    wall = time.perf_counter()
    t = 0.0
    t_end = stitch_duration + scenario.settle_time if scenario.start_grasped else scenario.reach_timeout
    outcome = "completed"
    try:
        while t < t_end - 1e-12:
            t = min(t + g, t_end)
            simulator.AdvanceTo(t)
            if t_grasp is None:
                X_WE = gripper.CalcPoseInWorld(plant_context)
                X_WN = plant.EvalBodyPoseInWorld(plant_context, needle.body)
                z, e_p, e_a = project_grasp((X_WN.inverse() @ X_WE).GetAsMatrix4(), radius)
                speed = np.linalg.norm(gripper.CalcSpatialVelocityInWorld(plant_context).translational())
                if (e_p < scenario.grasp_position_tolerance and e_a < scenario.grasp_angle_tolerance
                        and speed < scenario.grasp_speed_tolerance):
                    close_gripper(plant, plant_context, needle, z)
                    q_now = plant.GetPositions(plant_context, psm_instance)
                    stitch_duration = executor.start(executor_context, t, z, q_now)
                    grasp_z, t_grasp = z, t
                    t_end = t + stitch_duration + scenario.settle_time
                    events.append({"t": t, "event": "grasp", "z": z.tolist(), "position_error_m": e_p,
                                   "angle_error_rad": e_a})
            state = plant.GetPositions(plant_context)
            if not np.all(np.isfinite(state)):
                raise SimulationError(f"the plant state became non-finite at t = {t:.3f} s")
        if t_grasp is None:
            outcome = "no_grasp"
            events.append({"t": t, "event": "reach_timeout",
                           "detail": f"the jaws did not settle on the needle within {scenario.reach_timeout} s"})
    except RuntimeError as err:
        raise SimulationError(f"simulation failed at t = {context.get_time():.4f} s: {err}") from err
    wall = time.perf_counter() - wall
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()

    logs = {}
    for name, logger in loggers.items():
        log = logger.FindLog(context)
        logs[name] = (log.sample_times().copy(), log.data().T.copy())
    summary = summarize(scenario, logs, events, grasp_z, t_grasp, outcome, wall)
    summary.update(limit_summary(logs, scenario))
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        if meshcat is not None:
            (out_dir / "meshcat.html").write_text(meshcat.StaticHtml())
        if plots:
            from drake_suture.plots import write_figures

            write_figures(summary, logs, scenario, out_dir)
    return RunResult(summary=summary, logs=logs, events=events)


def _spans(mask: np.ndarray, t: np.ndarray) -> list[list[float]]:
    """[start, end] times of the True runs of ``mask``."""
    spans, start = [], None
    for ti, m in zip(t, mask):
        if m and start is None:
            start = ti
        if not m and start is not None:
            spans.append([float(start), float(ti)])
            start = None
    if start is not None:
        spans.append([float(start), float(t[-1])])
    return spans


def summarize(scenario, logs, events, grasp_z, t_grasp, outcome, wall) -> dict:
    """The run's summary, computed from the logged signals only."""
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
    k_tov = int(np.nanargmin(np.where(in_stitch, tov[:, 0], np.nan))) if in_stitch.any() else 0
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
    return {
        "experiment": scenario.experiment,
        "outcome": outcome,
        "guidance": scenario.guidance,
        "grasp_z": None if grasp_z is None else [float(x) for x in grasp_z],
        "grasp_time_s": t_grasp,
        "saturated_joints": [int(i + 1) for i in np.flatnonzero(saturated_any)],
        "saturated_spans_s": {str(i + 1): _spans(sat[:, i] > 0.5, t) for i in np.flatnonzero(saturated_any)},
        "max_tip_error_m": float(tip_err[in_stitch].max()) if in_stitch.any() else None,
        "peak_joint_speed": peak_speed.tolist(),
        "peak_joint_speed_normalized": (peak_speed / span).tolist(),
        "peak_speed_time_s": float(t[k_speed]),
        "min_tov_manipulability": float(np.nanmin(tov_stitch)) if np.any(np.isfinite(tov_stitch)) else None,
        "min_tov_time_s": float(t[k_tov]),
        "min_joint_margin_fraction": margin.tolist(),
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
