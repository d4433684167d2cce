"""The foundation's end-to-end run: both arms on a 1 ms plant, the PSM tracking a joint path.

The PSM starts at the experiment-1 grasp configuration (IK of the grasp pose at
the stitch start) and follows a smooth joint path to the configuration 30 % into
the stitch; the MTM holds still against gravity. Writes a plot of commanded vs
simulated joints and a JSON summary, every signal taken from Drake log sinks.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_suture.kinematics import psm
from drake_suture.results.files import OutputFolder, dumps
from drake_suture.scenario.scene import Scene
from drake_suture.station import (MTM_HANDLE_WRENCH, MTM_MEASURED_JS, MTM_SERVO_JF, PSM_MEASURED_JS, PSM_SERVO_JP,
                                  GetPlant, MakeDvrkStation)

#: Passive joint damping of the MTM hold in the arms demo [N·m·s/rad].
MTM_HOLD_DAMPING = 0.01


def MakeArmsDemo(scene: Scene, time_step: float = 0.001):
    """The station with the MTM held still (C++ gravity compensation + a passive damping) and no hand.

    Exported ports: inputs ``psm.servo_jp`` (12) and ``mtm.servo_jf`` (7, added to the
    hold); outputs ``psm.measured_js`` (12), ``mtm.measured_js`` (14). Subsystem
    ``station`` (:func:`~drake_suture.station.MakeDvrkStation`) holds the plant.
    """
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.controllers import InverseDynamics
    from pydrake.systems.primitives import Adder, MatrixGain

    from drake_suture.station.arms import add_mtm
    from drake_suture.kinematics.mtm import NUM_JOINTS, X_W_MTM
    from drake_suture.scenario import SutureScenario

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeDvrkStation(SutureScenario(scene=scene,
                                                                               plant_time_step=time_step)))
    control = MultibodyPlant(0.0)
    add_mtm(control, X_W_MTM)
    control.Finalize()
    hold = builder.AddNamedSystem("mtm_hold", InverseDynamics(
        control, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    damping = builder.AddNamedSystem("mtm_hold_damping", MatrixGain(
        np.hstack([np.zeros((NUM_JOINTS, NUM_JOINTS)), -MTM_HOLD_DAMPING * np.eye(NUM_JOINTS)])))
    total = builder.AddNamedSystem("mtm_torque_sum", Adder(3, NUM_JOINTS))
    for k, system in enumerate((hold, damping)):
        builder.Connect(station.GetOutputPort(MTM_MEASURED_JS), system.get_input_port(0))
        builder.Connect(system.get_output_port(0), total.get_input_port(k))
    builder.Connect(total.get_output_port(), station.GetInputPort(MTM_SERVO_JF))
    no_hand = builder.AddNamedSystem("no_hand", ConstantVectorSource(np.zeros(6)))
    builder.Connect(no_hand.get_output_port(), station.GetInputPort(MTM_HANDLE_WRENCH))
    builder.ExportInput(station.GetInputPort(PSM_SERVO_JP), PSM_SERVO_JP)
    builder.ExportInput(total.get_input_port(2), MTM_SERVO_JF)
    builder.ExportOutput(station.GetOutputPort(PSM_MEASURED_JS), PSM_MEASURED_JS)
    builder.ExportOutput(station.GetOutputPort(MTM_MEASURED_JS), MTM_MEASURED_JS)
    diagram = builder.Build()
    diagram.set_name("arms_demo")
    diagram._mtm_control_plant = control  # InverseDynamics holds a reference: keep the plant alive
    return diagram


def grasp_configurations(scene: Scene, s_end: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """PSM configurations holding the scene's grasp at the stitch start and at ``s_end``."""
    stitch = scene.stitch_geometry()
    z = scene.grasp if scene.grasp is not None else scene.z0
    X = scene.tool_tip_pose_in_rcm(stitch.grasp_pose(np.linspace(0.0, s_end, 31), z))
    q_start = psm.inverse_kinematics(X[0])
    sol = psm.inverse_kinematics_trajectory(X, q_start)
    return sol.q[0], sol.q[-1]


#: The longest demo [s] (the arms diagram runs about real time: a bound on the wait).
MAX_DURATION = 60.0


def run_arms_demo(scene: Scene, out_dir: Path, duration: float = 1.0, name: str = "scene") -> dict:
    """Simulates the arms diagram for ``duration`` s; writes ``arms_demo.png`` / ``.json``."""
    if not (np.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise ValueError(f"duration must lie in (0, {MAX_DURATION:g}] s; got {duration}")
    out = out_dir if isinstance(out_dir, OutputFolder) else OutputFolder(out_dir)  # checked before simulating
    with out:
        summary = _simulate_and_write(scene, out.path, duration, name)
        out.commit()
    return summary


def _simulate_and_write(scene: Scene, out_dir: Path, duration: float, name: str) -> dict:
    q_a, q_b = grasp_configurations(scene)
    T = 0.8 * duration
    path = PiecewisePolynomial.CubicHermite(
        [0.0, T, duration], np.column_stack([q_a, q_b, q_b]), np.zeros((6, 3)))

    builder = DiagramBuilder()
    arms = builder.AddNamedSystem("arms", MakeArmsDemo(scene))
    q_src = builder.AddNamedSystem("psm_path", TrajectorySource(path, output_derivative_order=1))
    builder.Connect(q_src.get_output_port(), arms.GetInputPort(PSM_SERVO_JP))
    zero = builder.AddNamedSystem("mtm_no_torque", ConstantVectorSource(np.zeros(7)))
    builder.Connect(zero.get_output_port(), arms.GetInputPort(MTM_SERVO_JF))
    psm_log = LogVectorOutput(arms.GetOutputPort(PSM_MEASURED_JS), builder, publish_period=0.001)
    cmd_log = LogVectorOutput(q_src.get_output_port(), builder, publish_period=0.001)
    mtm_log = LogVectorOutput(arms.GetOutputPort(MTM_MEASURED_JS), builder, publish_period=0.001)
    diagram = builder.Build()

    context = diagram.CreateDefaultContext()
    plant = GetPlant(arms.GetSubsystemByName("station"))
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, plant.GetModelInstanceByName("psm"), q_a)
    simulator = Simulator(diagram, context)
    wall = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - wall

    t = psm_log.FindLog(context).sample_times()
    q = psm_log.FindLog(context).data()[:6].T
    q_cmd = cmd_log.FindLog(context).data()[:6].T
    q_mtm = mtm_log.FindLog(context).data()[:7].T
    err = np.abs(q - q_cmd)
    # The plant's implicit PD drives q(t_{k+1}) toward the command sampled at t_k: a
    # discrete 1 ms loop tracks its command one step late by construction.
    err_lag = np.abs(q[1:] - q_cmd[:-1])
    late = t >= 0.5 * duration
    summary = {
        "duration_s": duration,
        "wall_time_s": wall,
        "real_time_factor": duration / wall,
        "psm_max_tracking_error_rad_after_half": float(err[late].max()),
        "psm_max_tracking_error_one_step_lag_rad_after_half": float(err_lag[late[1:]].max()),
        "psm_max_tracking_error_per_joint": err.max(axis=0).tolist(),
        "mtm_max_drift_rad": float(np.abs(q_mtm - q_mtm[0]).max()),
        "q_start": q_a.tolist(),
        "q_end": q_b.tolist(),
    }
    _plot(t, q, q_cmd, out_dir / "arms_demo.png", name)
    (out_dir / "arms_demo.json").write_text(dumps(summary))
    return summary


def _plot(t, q, q_cmd, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for i, ax in enumerate(axes.flat):
        scale = 1.0 if psm.PRISMATIC[i] else np.rad2deg(1.0)
        ax.plot(t, q_cmd[:, i] * scale, "k--", label="commanded")
        ax.plot(t, q[:, i] * scale, "C0", label="simulated")
        ax.set_title(f"q{i + 1} {psm.JOINT_NAMES[i]} [{'m' if psm.PRISMATIC[i] else 'deg'}]")
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend()
    fig.suptitle(f"PSM joint PD tracking on the 1 ms plant ({title})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
