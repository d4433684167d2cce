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

from drake_suture import psm
from drake_suture.outputs import OutputFolder, dumps
from drake_suture.scene import Scene
from drake_suture.station import GetPlant, MakeArmsDiagram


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


def run_arms_demo(scene: Scene, out_dir: Path, duration: float = 1.0) -> dict:
    """Simulates the arms diagram for ``duration`` s; writes ``arms_demo.png`` / ``.json``."""
    if not (np.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise ValueError(f"duration must lie in (0, {MAX_DURATION:g}] s; got {duration}")
    out = out_dir if isinstance(out_dir, OutputFolder) else OutputFolder(out_dir)  # checked before simulating
    with out:
        summary = _simulate_and_write(scene, out.path, duration)
        out.commit()
    return summary


def _simulate_and_write(scene: Scene, out_dir: Path, duration: float) -> dict:
    q_a, q_b = grasp_configurations(scene)
    T = 0.8 * duration
    path = PiecewisePolynomial.CubicHermite(
        [0.0, T, duration], np.column_stack([q_a, q_b, q_b]), np.zeros((6, 3)))

    builder = DiagramBuilder()
    arms = builder.AddNamedSystem("arms", MakeArmsDiagram(scene))
    q_src = builder.AddNamedSystem("psm_path", TrajectorySource(path, output_derivative_order=1))
    builder.Connect(q_src.get_output_port(), arms.GetInputPort("psm_desired_state"))
    zero = builder.AddNamedSystem("mtm_no_torque", ConstantVectorSource(np.zeros(7)))
    builder.Connect(zero.get_output_port(), arms.GetInputPort("mtm_torque"))
    psm_log = LogVectorOutput(arms.GetOutputPort("psm_state"), builder, publish_period=0.001)
    cmd_log = LogVectorOutput(q_src.get_output_port(), builder, publish_period=0.001)
    mtm_log = LogVectorOutput(arms.GetOutputPort("mtm_state"), builder, publish_period=0.001)
    diagram = builder.Build()

    context = diagram.CreateDefaultContext()
    plant = GetPlant(arms)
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
    _plot(t, q, q_cmd, out_dir / "arms_demo.png", scene.name)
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
