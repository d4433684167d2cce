"""``MakeSutureDiagram``: the dVRK station plus the task systems of the paper — wiring only.

The diagram (named systems; rates in brackets)::

    station  MakeDvrkStation: plant [1 ms, SAP] PSM (joint PD + C++ gravity ff), MTM
             (torque), needle; CRTK ports (psm.servo_jp, mtm.servo_jf, mtm.handle_wrench, ...)
    needle_tracker [33 ms camera]  true needle pose → estimate (noise, latency, dropouts)
    needle_pose_filter [5 ms]  rejects bad measurements, holds the last valid pose
    grasp_optimizer [5 ms]  z*, x_g,d from the tracked needle pose
    mapping (eq. 18) → guidance_gate [5 ms] → mtm_controller [5 ms]  impedance (eqs. 20–21)
    human_operator [1 ms]  the simulated surgeon's wrench on the handle, its presence at the console
             and its MTM gripper pinch (operator="simulated"; else the diagram's inputs)
    force_observer [1 ms]  estimate of the human wrench (the controller's, with use_force_observer)
    hand_contact [5 ms]  hands-off detection from the estimate and the handle's motion
    psm_follower [1 ms]  MTM → forward map → PSM IK (teleoperation, reach phase)
    stitch_executor [1 ms]  CLIK along the stitch (post-grasp), started by the supervisor
    supervisor [5 ms]  the task's phase; detects the grasp, starts the stitch, switches the command
    psm_command  Drake's PortSwitch: the follower's or the executor's command to the PSM
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import PassThrough, PortSwitch

from drake_suture.kinematics import psm
from drake_suture.station.arms import add_mtm
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.scenario import SutureScenario, needle_rest_pose
from drake_suture.station import (BuildDvrkStation, StationHandles, MTM_HANDLE_WRENCH, MTM_MEASURED_CP, MTM_MEASURED_CV, MTM_MEASURED_JS, MTM_SERVO_JF, NEEDLE_MEASURED_CP, PSM_FEEDFORWARD_JF,
                                  PSM_MEASURED_CP, PSM_MEASURED_CV, PSM_MEASURED_JF, PSM_MEASURED_JS, PSM_SERVO_JP,
                                  )
from drake_suture.systems.grasp_optimizer import GraspOptimizer
from drake_suture.systems.guidance_gate import GuidanceGate
from drake_suture.systems.hand_contact import HandContact
from drake_suture.systems.human import GraspGoal, HumanOperator
from drake_suture.systems.mapping import MTM_HOME, MasterSlaveMapping, calibrate, grasp_handle_pose, mtm_handle_pose
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController
from drake_suture.systems.observer import ForceObserver
from drake_suture.systems.pose_filter import NeedlePoseFilter
from drake_suture.systems.psm_follower import PsmFollower
from drake_suture.systems.stitch import StitchExecutor
from drake_suture.systems.supervisor import STITCH_PORT, TELEOP_PORT, Supervisor
from drake_suture.systems.tracker import NeedleTracker

#: ``operator`` choices of :func:`MakeSutureDiagram`.
OPERATORS = ("simulated", None)
#: ``psm_command`` choices of :func:`BuildSutureDiagram`.
PSM_COMMANDS = ("task", "input")
#: The console's inputs of an ``operator=None`` diagram: the operator-present sensor (1: 1 or 0, as
#: the dVRK console publishes it) and the MTM gripper's angle (1, rad, CRTK ``gripper/measured_js``).
OPERATOR_PRESENT = "console.operator_present"
MTM_GRIPPER = "mtm.gripper"


@dataclass(frozen=True)
class SutureHandles:
    """A built task diagram and the parts of it a run reaches into (the station's handles, the
    stitch executor's and the follower's formulas) without looking them up by name."""

    diagram: Diagram
    station: StationHandles
    executor: StitchExecutor
    follower: PsmFollower


def MakeSutureDiagram(scenario: SutureScenario, meshcat=None, operator: str | None = "simulated") -> Diagram:
    """Builds the whole system of the paper as one Drake diagram (see the module docstring).

    Args:
      scenario: the run's configuration (validated here).
      meshcat: an optional Meshcat to visualize the station in.
      operator: ``"simulated"`` wires the :class:`HumanOperator` to the station's
        ``mtm.handle_wrench``; ``None`` exports ``mtm.handle_wrench`` (6: the
        operator's wrench ``[f; τ]`` on the handle, world frame) as the diagram's
        input, so that any source can drive the MTM, with two optional inputs
        ``guidance_enable`` (1: the guidance gate's runtime switch) and the console's two,
        :data:`OPERATOR_PRESENT` (1: 1 present, 0 away — unconnected, present) and
        :data:`MTM_GRIPPER` (1: the MTM gripper's angle [rad], CRTK ``gripper/measured_js``; the
        jaws close when it is pinched to 0 — unconnected, they close by themselves within the
        grasp tolerances), and two
        more outputs, ``mtm_handle_pose`` (RigidTransform) and ``mtm_handle_velocity``
        (6, ``[v; ω]`` world) — what :mod:`drake_suture.teleop` connects.

    Exported outputs: ``psm_state``, ``mtm_state``, ``psm_command``, ``grasp``, ``cost``,
    ``rendered_wrench``, ``applied_wrench`` (the operator's wrench), ``needle_tip_desired``,
    ``stitch_saturated``, ``teleop_saturated``,
    ``stitch_active``, ``stitching``, ``stitch_progress``, ``tov_manipulability``, ``stitch_duration``,
    ``alignment`` (the post-grasp alignment's plan: mode, duration, blocking joint),
    ``estimate_age``, ``estimate_rejected``, ``guiding``, ``optimizer_iterations``,
    ``optimizer_status``, ``grasp_valid``, ``human_wrench_estimate`` (the wrench the controller is
    told), ``observed_hand_wrench`` (the force observer's estimate), ``hand_on_handle`` (1: the
    hands-off detection), ``operator_present`` (1), ``jaws`` (3: closed on nothing, how many times,
    the gripper angle), ``controller_input_fault``,
    ``mtm_torque`` (applied, within the effort limits), ``mtm_torque_demand`` (before the
    clip), ``mtm_torque_saturated``, ``psm_net_actuation`` (the plant's applied PSM efforts, PD
    included, after its effort-limit clamp), ``psm_feedforward`` (the PSM's gravity
    feedforward), ``needle_pose`` (the needle's true pose, RigidTransform), ``needle_pose_estimate``
    (the filtered tracker estimate the guidance uses, RigidTransform), ``query_object``. Subsystem ``station`` holds the plant.
    """
    return BuildSutureDiagram(scenario, meshcat, operator).diagram


def BuildSutureDiagram(scenario: SutureScenario, meshcat=None, operator: str | None = "simulated",
                       psm_command: str = "task") -> SutureHandles:
    """:func:`MakeSutureDiagram`'s diagram with its :class:`SutureHandles`.

    ``psm_command``: ``"task"`` drives the PSM's ``psm.servo_jp`` from the task (the follower, then
    the stitch executor); ``"input"`` exports ``psm.servo_jp`` (12, ``[q_d; q̇_d]``) as the
    diagram's input instead, for an outside controller (a CRTK client of
    :mod:`drake_suture.bridge`): the task's systems run as before, their command unused."""
    if not isinstance(scenario, SutureScenario):
        raise TypeError(f"scenario must be a drake_suture.scenario.SutureScenario; got {type(scenario).__name__}")
    if operator not in OPERATORS:
        raise ValueError(f"operator must be one of {OPERATORS}; got {operator!r}")
    if psm_command not in PSM_COMMANDS:
        raise ValueError(f"psm_command must be one of {PSM_COMMANDS}; got {psm_command!r}")
    scenario.validate()
    scene = scenario.resolved_scene()
    limits = scenario.joint_limits()
    builder = DiagramBuilder()

    def add(name, system):
        return builder.AddNamedSystem(name, system)

    hardware = BuildDvrkStation(scenario, meshcat)
    station = add("station", hardware.diagram)
    plant, mtm_instance, needle_body = hardware.plant, hardware.mtm, hardware.needle.body
    mtm_state = station.GetOutputPort(MTM_MEASURED_JS)

    # The controllers' model of the MTM: the same model file in a plant of its own (7 DoF:
    # its M, C, g, J cost a fraction of the full plant's), as Drake's controllers do.
    control_plant = MultibodyPlant(0.0)
    control_mtm = add_mtm(control_plant, X_W_MTM)
    control_plant.Finalize()

    # PSM: teleoperation (follower) or the stitch (executor), routed to psm.servo_jp.
    mapping_params, _ = calibrate(scene, scenario.operator.intended_grasp, scenario.reach_start_offset)
    probe_follower = PsmFollower(scene, mapping_params, X_W_Mtm=X_W_MTM)
    X_0T_home, _ = probe_follower.tool_tip_target(MTM_HOME, np.zeros(7))
    q_reach_start = limits.clip(psm.inverse_kinematics(X_0T_home))
    follower = add("psm_follower", PsmFollower(scene, mapping_params, q_initial=q_reach_start,
                                               period=scenario.teleop_period, X_W_Mtm=X_W_MTM, limits=limits))
    executor = add("stitch_executor", StitchExecutor(scene, period=scenario.teleop_period, gain=scenario.clik_gain,
                                                     limits=limits, timing=scenario.stitch_timing,
                                                     max_align_time=scenario.align_time_bound(),
                                                     profile=scenario.stitch_time_law()))
    # The task's phase: the supervisor detects the grasp, starts the executor, switches the command.
    supervisor = add("supervisor", Supervisor(
        scene.radius, period=scenario.guidance_period, position_tolerance=scenario.grasp_position_tolerance,
        angle_tolerance=scenario.grasp_angle_tolerance, speed_tolerance=scenario.grasp_speed_tolerance,
        reach_timeout=scenario.reach_timeout, settle_time=scenario.settle_time,
        start_grasp=scene.grasp if scenario.start_grasped else None))
    builder.Connect(station.GetOutputPort(PSM_MEASURED_CP), supervisor.GetInputPort("gripper_pose"))
    builder.Connect(station.GetOutputPort(PSM_MEASURED_CV), supervisor.GetInputPort("gripper_velocity"))
    builder.Connect(station.GetOutputPort(NEEDLE_MEASURED_CP), supervisor.GetInputPort("needle_pose"))
    builder.Connect(station.GetOutputPort(PSM_MEASURED_JS), supervisor.GetInputPort("psm_state"))
    for name in ("stitching", "stitch_progress", "stitch_end_time"):
        builder.Connect(executor.GetOutputPort(name), supervisor.GetInputPort(name))
    builder.Connect(supervisor.GetOutputPort("stitch_command"), executor.GetInputPort("grasp_command"))
    builder.Connect(station.GetOutputPort(PSM_MEASURED_JS), executor.GetInputPort("psm_state"))
    builder.Connect(supervisor.GetOutputPort("operator_present"), executor.GetInputPort("operator_present"))
    stitch_active = supervisor.GetOutputPort("stitch_active")
    switch = add("psm_command", PortSwitch(12))
    teleop_in = switch.DeclareInputPort("teleop")
    stitch_in = switch.DeclareInputPort("stitch")
    assert (int(teleop_in.get_index()), int(stitch_in.get_index())) == (TELEOP_PORT, STITCH_PORT)
    builder.Connect(supervisor.GetOutputPort("control_mode"), switch.get_port_selector_input_port())
    builder.Connect(mtm_state, follower.GetInputPort("mtm_state"))
    handle_pose, handle_velocity = station.GetOutputPort(MTM_MEASURED_CP), station.GetOutputPort(MTM_MEASURED_CV)
    builder.Connect(handle_pose, follower.GetInputPort("handle_pose"))
    builder.Connect(handle_velocity, follower.GetInputPort("handle_velocity"))
    builder.Connect(follower.GetOutputPort("psm_desired_state"), teleop_in)
    builder.Connect(executor.GetOutputPort("psm_desired_state"), stitch_in)
    builder.Connect(supervisor.GetOutputPort("teleop_hold"), follower.GetInputPort("hold"))
    command = switch.get_output_port()
    if psm_command == "input":  # passed through, so that the outside command is logged as the task's would be
        outside = add("psm_command_input", PassThrough(12))
        builder.ExportInput(outside.get_input_port(), PSM_SERVO_JP)
        command = outside.get_output_port()
    builder.Connect(command, station.GetInputPort(PSM_SERVO_JP))

    # Guidance: tracker → pose filter → optimizer → mapping → gate → impedance controller.
    tracker = add("needle_tracker", NeedleTracker(needle_body, scenario.tracker, needle_rest_pose(scene),
                                                  radius=scene.radius))
    builder.Connect(station.GetOutputPort("body_poses"), tracker.GetInputPort("body_poses"))
    pose_filter = add("needle_pose_filter", NeedlePoseFilter(needle_rest_pose(scene), period=scenario.guidance_period))
    builder.Connect(tracker.GetOutputPort("needle_pose_estimate"), pose_filter.GetInputPort("needle_pose"))
    builder.Connect(tracker.GetOutputPort("estimate_age"), pose_filter.GetInputPort("estimate_age"))
    builder.Connect(stitch_active, pose_filter.GetInputPort("stitch_active"))
    optimizer = add("grasp_optimizer", GraspOptimizer(
        scene, period=scenario.guidance_period, iterations_per_tick=scenario.optimizer_iterations_per_tick,
        num_samples=scenario.num_samples, lam=scenario.lam, limits=limits))
    builder.Connect(pose_filter.GetOutputPort("needle_pose"), optimizer.GetInputPort("needle_pose"))
    mapping = add("mapping", MasterSlaveMapping(mapping_params))
    builder.Connect(optimizer.GetOutputPort("grasp_pose_desired"), mapping.GetInputPort("grasp_pose_desired"))
    gate = add("guidance_gate", GuidanceGate(enabled=scenario.guidance, X_W_Mtm=X_W_MTM,
                                             period=scenario.guidance_period,
                                             max_estimate_age=scenario.guidance_max_estimate_age,
                                             fade_time=scenario.guidance_fade_time))
    builder.Connect(pose_filter.GetOutputPort("estimate_age"), gate.GetInputPort("estimate_age"))
    builder.Connect(mapping.GetOutputPort("handle_pose_desired"), gate.GetInputPort("handle_pose_desired"))
    builder.Connect(mtm_state, gate.GetInputPort("mtm_state"))
    builder.Connect(optimizer.GetOutputPort("valid"), gate.GetInputPort("valid"))
    builder.Connect(stitch_active, gate.GetInputPort("stitch_active"))
    L2 = scenario.guidance_length_scale**2
    gains = ImpedanceGains(M_d=[1.5] * 3 + [1.5 * L2] * 3, K_p=[100.0] * 3 + [100.0 * L2] * 3,
                           K_d=[20.0] * 3 + [20.0 * L2] * 3)
    controller = add("mtm_controller", MtmImpedanceController(control_plant, control_mtm, gains=gains,
                                                              period=scenario.guidance_period,
                                                              limits=scenario.wrench_limits,
                                                              plant_time_step=scenario.plant_time_step,
                                                              hold_compensation=scenario.hold_compensation))
    builder.Connect(mtm_state, controller.GetInputPort("mtm_state"))
    builder.Connect(gate.GetOutputPort("handle_pose_command"), controller.GetInputPort("handle_pose_desired"))
    builder.Connect(controller.GetOutputPort("mtm_torque"), station.GetInputPort(MTM_SERVO_JF))

    # The operator on the MTM handle: the simulated surgeon, or the diagram's input. The person's
    # console signals (presence, the gripper) go to every system that heeds them.
    person = {OPERATOR_PRESENT: [supervisor.GetInputPort("operator_present"), gate.GetInputPort("operator_present"),
                                 controller.GetInputPort("operator_present")],
              MTM_GRIPPER: [supervisor.GetInputPort("mtm_gripper")]}
    exports = {}
    if operator == "simulated":
        op = scenario.operator
        X_W_handle_home = RigidTransform(mtm_handle_pose(MTM_HOME, X_W_MTM))
        # its goal on the needle as the tracker shows it, with its hand's error, yielding to the cue
        handle_pose_of = functools.partial(grasp_handle_pose, radius=scene.radius, params=mapping_params)
        goal = GraspGoal(intended=tuple(op.intended_grasp), handle_pose_of=handle_pose_of,
                         needle_pose=needle_rest_pose(scene).GetAsMatrix4(), yield_time=op.yield_time,
                         period=scenario.guidance_period)
        human = add("human_operator", HumanOperator(
            plant, mtm_instance, None, op,
            compliance=op.compliance if scenario.guidance else 0.0, start_pose=X_W_handle_home, goal=goal))
        builder.Connect(pose_filter.GetOutputPort("needle_pose"), human.GetInputPort("needle_pose"))
        builder.Connect(optimizer.GetOutputPort("grasp"), human.GetInputPort("cue_grasp"))
        builder.Connect(gate.GetOutputPort("guiding"), human.GetInputPort("cue_strength"))
        builder.Connect(stitch_active, human.GetInputPort("stitch_active"))
        exports["operator_goal"] = human.GetOutputPort("goal_grasp")
        builder.Connect(mtm_state, human.GetInputPort("mtm_state"))
        builder.Connect(handle_pose, human.GetInputPort("handle_pose"))
        builder.Connect(handle_velocity, human.GetInputPort("handle_velocity"))
        builder.Connect(human.GetOutputPort("applied_wrench"), station.GetInputPort(MTM_HANDLE_WRENCH))
        hand_wrench = human.GetOutputPort("applied_wrench")
        exports["applied_wrench"] = hand_wrench
        for name, output in ((OPERATOR_PRESENT, "operator_present"), (MTM_GRIPPER, "gripper")):
            for port in person[name]:
                builder.Connect(human.GetOutputPort(output), port)
    else:  # the input, passed through so that it is logged and told to the controller like the simulated hand's
        hand = add("operator_input", PassThrough(6))
        builder.ExportInput(hand.get_input_port(), MTM_HANDLE_WRENCH)
        builder.Connect(hand.get_output_port(), station.GetInputPort(MTM_HANDLE_WRENCH))
        exports["applied_wrench"] = hand.get_output_port()
        # the outside operator's switches (optional inputs: unconnected, guidance stays on and
        # the gripper closes by itself) and the handle as the station measures it
        builder.ExportInput(gate.GetInputPort("enable"), "guidance_enable")
        for name, ports in person.items():
            builder.ExportInput(ports[0], name)
            for port in ports[1:]:
                builder.ConnectInput(name, port)
        exports["mtm_handle_pose"] = handle_pose
        exports["mtm_handle_velocity"] = handle_velocity
        hand_wrench = hand.get_output_port()
    # The observer's estimate of the hand's wrench: what tells a held handle from a released one
    # (and, with use_force_observer, what the controller is told).
    contact = add("hand_contact", HandContact(period=scenario.guidance_period))
    observer = add("force_observer", ForceObserver(control_plant, control_mtm, period=scenario.plant_time_step))
    builder.Connect(mtm_state, observer.GetInputPort("mtm_state"))
    builder.Connect(controller.GetOutputPort("mtm_torque"), observer.GetInputPort("mtm_torque"))
    builder.Connect(observer.GetOutputPort("human_wrench_estimate"), contact.GetInputPort("human_wrench"))
    builder.Connect(handle_velocity, contact.GetInputPort("handle_velocity"))
    builder.Connect(contact.GetOutputPort("hand_on_handle"), gate.GetInputPort("hand_on_handle"))
    exports["hand_on_handle"] = contact.GetOutputPort("hand_on_handle")
    exports["observed_hand_wrench"] = observer.GetOutputPort("human_wrench_estimate")
    if scenario.use_force_observer:
        builder.Connect(observer.GetOutputPort("human_wrench_estimate"), controller.GetInputPort("human_wrench"))
        exports["human_wrench_estimate"] = observer.GetOutputPort("human_wrench_estimate")
    else:  # the controller is told the wrench the hand (simulated or outside) applies
        builder.Connect(hand_wrench, controller.GetInputPort("human_wrench"))
        exports["human_wrench_estimate"] = hand_wrench

    exports.update({
        "psm_state": station.GetOutputPort(PSM_MEASURED_JS),
        "mtm_state": mtm_state,
        "psm_command": command,
        "grasp": optimizer.GetOutputPort("grasp"),
        "cost": optimizer.GetOutputPort("cost"),
        "optimizer_iterations": optimizer.GetOutputPort("iterations"),
        "optimizer_status": optimizer.GetOutputPort("status"),
        "grasp_valid": optimizer.GetOutputPort("valid"),
        "rendered_wrench": controller.GetOutputPort("rendered_wrench"),
        "needle_tip_desired": executor.GetOutputPort("needle_tip_desired"),
        "stitch_saturated": executor.GetOutputPort("saturated"),
        "stitch_active": executor.GetOutputPort("active"),
        "stitching": executor.GetOutputPort("stitching"),
        "stitch_progress": executor.GetOutputPort("stitch_progress"),
        "tov_manipulability": executor.GetOutputPort("tov_manipulability"),
        "stitch_duration": executor.GetOutputPort("stitch_duration"),
        "stitch_end_time": executor.GetOutputPort("stitch_end_time"),
        "alignment": executor.GetOutputPort("alignment"),
        "teleop_saturated": follower.GetOutputPort("saturated"),
        "estimate_age": pose_filter.GetOutputPort("estimate_age"),
        "estimate_rejected": pose_filter.GetOutputPort("rejecting"),
        "controller_input_fault": controller.GetOutputPort("input_fault"),
        "mtm_torque": controller.GetOutputPort("mtm_torque"),
        "mtm_torque_demand": controller.GetOutputPort("mtm_torque_demand"),
        "mtm_torque_saturated": controller.GetOutputPort("torque_saturated"),
        "psm_net_actuation": station.GetOutputPort(PSM_MEASURED_JF),
        "psm_feedforward": station.GetOutputPort(PSM_FEEDFORWARD_JF),
        "guiding": gate.GetOutputPort("guiding"),
        "phase": supervisor.GetOutputPort("phase"),
        "grasp_command": supervisor.GetOutputPort("grasp_command"),
        "grasp_check": supervisor.GetOutputPort("grasp_check"),
        "done": supervisor.GetOutputPort("done"),
        "operator_present": supervisor.GetOutputPort("operator_present"),
        "jaws": supervisor.GetOutputPort("jaws"),
        "needle_pose_estimate": pose_filter.GetOutputPort("needle_pose"),
        "needle_pose": station.GetOutputPort(NEEDLE_MEASURED_CP),
        "query_object": station.GetOutputPort("query_object"),
    })
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    if meshcat is not None:
        # frame the suture: the needle centre from 0.6 m away, above and to the side
        centre = np.asarray(scene.stitch.c, float)
        meshcat.SetCameraPose(camera_in_world=centre + [0.35, -0.4, 0.3], target_in_world=centre)
    diagram = builder.Build()
    diagram.set_name("drake_suture")
    return SutureHandles(diagram=diagram, station=hardware, executor=executor, follower=follower)


__all__ = ["MakeSutureDiagram", "BuildSutureDiagram", "SutureHandles", "OPERATORS", "OPERATOR_PRESENT", "MTM_GRIPPER",
           "PSM_COMMANDS", "graphviz"]


def graphviz(scenario: SutureScenario | None = None, max_depth: int = 1) -> str:
    """The diagram's Graphviz text (``GetGraphvizString``) with its system ids renumbered in
    order of appearance and its edges sorted, so that the same wiring gives the same text
    from build to build."""
    import re

    from drake_suture.scenario import LoadScenario

    text = MakeSutureDiagram(scenario or LoadScenario(scenario_name="exp3")).GetGraphvizString(max_depth=max_depth)
    ids = {}

    def renumber(match):
        return match.group(1) + str(ids.setdefault(match.group(2), len(ids)))

    lines = re.sub(r"(\b_|\bcluster|\bclusters|\bs)(\d+)", renumber, text).splitlines()
    edges = iter(sorted(line for line in lines if " -> " in line))
    return "\n".join(next(edges) if " -> " in line else line for line in lines) + "\n"


def main(argv=None) -> int:
    """``python -m drake_suture.diagram [FOLDER]``: writes ``diagram.dot`` (and ``diagram.png``
    when Graphviz's ``dot`` is installed) of experiment 3's diagram into FOLDER (default docs/)."""
    import argparse
    import shutil
    import subprocess
    from pathlib import Path

    parser = argparse.ArgumentParser(prog="python -m drake_suture.diagram", description=main.__doc__)
    parser.add_argument("folder", nargs="?", default="docs")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "diagram.dot").write_text(graphviz())
    if shutil.which("dot") is None:
        print(f"wrote {folder / 'diagram.dot'} (install Graphviz's dot for the PNG)")
        return 0
    subprocess.run(["dot", "-Tpng", "-Gdpi=80", str(folder / "diagram.dot"), "-o", str(folder / "diagram.png")],
                   check=True)
    print(f"wrote {folder / 'diagram.dot'} and {folder / 'diagram.png'}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
