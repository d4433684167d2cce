"""Step response of the haptic MTM: does the closed loop still render eq. (22)?

``run_step_response`` simulates the MTM plant (1 ms, SAP) with the
:class:`~drake_suture.systems.mtm_impedance.MtmImpedanceController` (5 ms) from rest
at the home configuration, the desired pose held at the start pose, under a step
wrench ``w_h`` that the hand applies to the handle from t = 0 (through the plant's
externally-applied-spatial-force input). The controller is given the true wrench or,
with ``use_observer``, the :class:`~drake_suture.systems.observer.ForceObserver`'s
estimate. The simulated Cartesian error is the handle's displacement
``δ = [p − p_d; log(R R_dᵀ)]`` (= −x̃), computed from the logged joint states; the
analytic response is the closed form of ``M_d δ̈ + K_d δ̇ + K_p δ = w_h``, δ(0) = δ̇(0) = 0,
per axis (diagonal gains). ``drake-suture step-response`` is the command-line face.

Bounds the tests hold it to (default gains, home configuration): with the true
wrench, deviation < 5 % of the analytic peak and final offset within 2 % of
``K_p⁻¹ w_h``; with the observer's estimate (force steps), deviation < 10 %.

What limits the match (measured on the 1 ms plant with the 5 ms controller).

- Implicit joint damping. Drake's discrete plant applies the joint damping ``B``
  implicitly (at the step's end velocity), so a torque meant to give ``q̈`` gives
  ``(M + h B)⁻¹ M q̈``. The rotational channel renders 1.5 kg·m² on a gimbal of about
  4·10⁻⁴ kg·m² (the reflected rotors), so whatever the arm's translation does to the
  wrist must be cancelled almost exactly; the few-tenths-of-a-percent shortfall of
  the wrist's counter-rotation reads as 28 % of the rotation on a 1.8 N + 0.02 N·m
  step when the law uses ``M`` alone. The law therefore uses ``(M + h B)`` with the
  simulated plant's ``h`` (passed to the controller; here the plant's own step): 2.9 % on
  that step (1.2 % with the hold compensation below); the same loop with ``h = 0`` in the
  law, 19 % (20 % with the hold compensation, whose discrete-step term is then off; the
  identified MTM damping of :mod:`drake_suture.models.writer`).
- The 5 ms hold (the controller's hold compensation). A torque held for 5 ms cannot
  follow the law's torque as it changes within the hold (on the light wrist mostly its damping
  ``B q̇`` and the counter-rotation that keeps the handle's orientation while the arm translates):
  with the hold's mean acceleration right, each hold ends ``(T³/12) M⁻¹ τ̇*`` ahead in position
  (measured −321 nrad on the first hold of a 3 N step against the continuous closed loop,
  predicted −316 nrad), and the heavy rendered rotation does not pull it back, so it adds up with
  the force next to the torque. Averaging the law over the hold does not touch it (the mean
  is right already). The controller carries the velocity offset that cancels it (hidden from
  its velocity feedback) and sets the hold's mean acceleration with the plant's own discrete
  step (see :class:`~drake_suture.systems.mtm_impedance.MtmImpedanceController`). Measured by
  ``python benchmarks/step_sweep.py`` (3 N with 0.02 / 0.03 / 0.05 N·m over 36 axis-aligned and
  32 random direction pairs, two seeds; only steps the motors can render): worst rotation 2.32 / 1.57 / 0.98 % with the compensation,
  5.76 / 3.94 / 2.49 % without (worst: force along ±y, the arm's shoulder yaw); translation
  0.13 % with it, 0.26 % without; pure torque steps 0.13 %, pure force 0.13 %; the
  1.8 N + 0.02 N·m step 1.2 % with it, 2.9 % without. What remains is an absolute error of about
  1.5 µrad per newton of force; the ratio divides it by the torque's own peak, so a 3 N
  push with less than about 0.01 N·m reads over 5 % (3 N + 0.01 N·m: 4.6 %; 3 N + 0.005 N·m:
  9.1 %; 1 N + 0.005 N·m: 3.0 %).
- The dVRK's effort limits (the models carry them; the controller clips to them and
  the summary says ``torque_saturated``). A torque the MTM's motors cannot hold is not
  rendered at all: the roll motor's 0.0229 N·m is below 0.05 N·m about the handle's
  roll axis (mostly world −x at home), so such a step saturates, the handle turns
  away and the deviation is meaningless (of 8 random directions at 0.05 N·m, 7
  saturate). Likewise a push straight down beyond about 2.7 N: with the wrist's
  weight, joints 2 and 3 (3.22 and 1.96 N·m) hold 2.5 N at 0.85× and 0.93× of their
  maxima, 3 N not at all.
- With the observer's estimate, the hand's torque acts on the bare gimbal until the
  estimate catches up (about 5 ms at K_o = 200 /s): the rotation overshoots eq. (22)
  by 116–206× its analytic peak on 0.02–0.05 N·m steps (with the hold compensation;
  115–205× without it, 112–206× with neither it nor the ``h B`` term), while translation
  stays within 8 % (7.4 %); the estimate itself
  converges (its torque part to 0.1 % after 0.1 s, ``tests/systems/test_observer.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, LogVectorOutput

from drake_suture._checks import finite_array, magnitude, number_in
from drake_suture.results.files import OutputFolder, dumps
from drake_suture.station.arms import add_mtm
from drake_suture.kinematics.spatial import rotation_log
from drake_suture.station import X_W_MTM, plant_config
from drake_suture.systems.human import handle_spatial_force
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController
from drake_suture.systems.observer import ForceObserver

#: The deviation is measured over this initial window [s] (the response's first second).
DEVIATION_WINDOW = 1.0
#: Bounds of the step (why: the table in :mod:`drake_suture.scenario`): a firm push of a hand on the
#: handle [N] and on the wrist [N*m] (the MTM's motors saturate well below), the simulated time [s]
#: (the response settles in about 1 s), the plant step [s] (as a scenario's plant_time_step).
MAX_STEP_FORCE, MAX_STEP_TORQUE = 20.0, 2.0
MAX_DURATION = 20.0
MIN_TIME_STEP, MAX_TIME_STEP = 1e-4, 0.002


def second_order_step(t, m, d, k) -> np.ndarray:
    """Unit-step response ``y(t)`` of ``m ÿ + d ẏ + k y = k`` from rest (closed form).

    Args:
      t: times [s] (array).
      m, d, k: positive scalars (inertia, damping, stiffness).
    """
    t = np.asarray(t, dtype=float)
    wn = np.sqrt(k / m)
    zeta = d / (2.0 * np.sqrt(k * m))
    if abs(zeta - 1.0) < 1e-9:
        return 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    if zeta < 1.0:
        wd = wn * np.sqrt(1.0 - zeta**2)
        return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    root = wn * np.sqrt(zeta**2 - 1.0)
    r1, r2 = -zeta * wn + root, -zeta * wn - root
    return 1.0 + (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r1 - r2)


def analytic_step_response(t, wrench, gains: ImpedanceGains | None = None) -> np.ndarray:
    """Eq. (22)'s displacement δ(t) (N, 6) [m; rad] under the step ``wrench`` (6,)."""
    g = gains if gains is not None else ImpedanceGains()
    w = finite_array(wrench, "wrench")
    t = np.asarray(t, dtype=float)
    cols = [w[i] / g.K_p[i] * second_order_step(t, g.M_d[i], g.K_d[i], g.K_p[i]) for i in range(6)]
    return np.stack(cols, axis=-1)


def handle_displacement(q, X_desired: np.ndarray, X_W_Base=X_W_MTM) -> np.ndarray:
    """``δ = [p − p_d; log(R R_dᵀ)]`` (N, 6) of the handle for joint samples q (N, 7)."""
    X = np.array([mtm_handle_pose(qk, X_W_Base) for qk in np.atleast_2d(q)])
    dp = X[:, :3, 3] - X_desired[:3, 3]
    dr = rotation_log(X[:, :3, :3] @ X_desired[:3, :3].T)
    return np.hstack([dp, dr])


def _wrench(force, torque) -> np.ndarray:
    f = finite_array(force, "force")
    tq = finite_array(torque if torque is not None else np.zeros(3), "torque")
    if f.shape != (3,):
        raise ValueError(f"force must have 3 components FX FY FZ [N]; got shape {f.shape}")
    if tq.shape != (3,):
        raise ValueError(f"torque must have 3 components TX TY TZ [N*m]; got shape {tq.shape}")
    number_in(magnitude(f), "force |(FX, FY, FZ)|", 0.0, MAX_STEP_FORCE, "N")
    number_in(magnitude(tq), "torque |(TX, TY, TZ)|", 0.0, MAX_STEP_TORQUE, "N*m")
    return np.concatenate([f, tq])


def _time_step(time_step) -> float:
    return number_in(float(finite_array(time_step, "time_step")), "time_step", MIN_TIME_STEP, MAX_TIME_STEP, "s")


def _observer_gain(gain, time_step: float) -> float:
    """The observer's K_o: the discrete observer is stable for K_o * time_step < 2."""
    return number_in(float(finite_array(gain, "observer_gain")), "observer_gain", 0.0, 2.0 / time_step,
                     "1/s (observer_gain * time_step < 2 for a stable observer)", low_open=True, high_open=True)


def simulate_mtm_loop(wrench=None, duration: float = 2.0, gains: ImpedanceGains | None = None,
                      use_observer: bool = False, observer_gain: float = 200.0, q0=None, v0=None,
                      X_desired=None, time_step: float = 0.001, **controller_kwargs) -> dict:
    """Simulates MTM plant + impedance controller under a constant hand wrench.

    Args:
      wrench: constant wrench (6,) the hand applies to the handle from t = 0 (default 0);
        force magnitude <= 20 N, torque magnitude <= 2 N·m.
      duration: simulated time [s], in (0, 20].
      gains: impedance gains (default Table I).
      use_observer: feed the controller the ForceObserver's estimate instead of the truth.
      observer_gain: the observer's K_o [1/s].
      q0, v0: initial MTM joint positions (default home) and velocities (default 0).
      X_desired: desired handle pose (4×4 world; default the handle pose at q0).
      time_step: the plant's discrete step [s] (default 1 ms; the observer runs at it), in [0.0001, 0.002].
      controller_kwargs: passed to :class:`MtmImpedanceController`.
    Returns:
      dict with ``t`` (N,), ``q`` (N, 7), ``v`` (N, 7), ``X_desired`` (4, 4), ``torque``
      (N, 7), ``saturated`` (N, 7), ``wrench_estimate`` (N, 6) (zeros without the observer).
    """
    w = np.zeros(6) if wrench is None else finite_array(wrench, "wrench")
    if w.shape != (6,):
        raise ValueError(f"wrench must be a 6-vector [f; tau]; got shape {w.shape}")
    w = _wrench(w[:3], w[3:])  # within the step's force and torque bounds
    duration = number_in(float(finite_array(duration, "duration")), "duration", 0.0, MAX_DURATION, "s",
                         low_open=True)
    time_step = _time_step(time_step)
    if use_observer:
        observer_gain = _observer_gain(observer_gain, time_step)
    q0 = MTM_HOME if q0 is None else finite_array(q0, "q0")
    v0 = np.zeros(7) if v0 is None else finite_array(v0, "v0")

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(plant_config(time_step), builder)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    # The controller drives this 1 ms plant: its (M + h B) term takes the plant's step.
    controller_kwargs.setdefault("plant_time_step", time_step)
    controller = builder.AddSystem(MtmImpedanceController(plant, mtm, gains, **controller_kwargs))
    builder.Connect(plant.get_state_output_port(mtm), controller.GetInputPort("mtm_state"))
    builder.Connect(controller.GetOutputPort("mtm_torque"), plant.get_actuation_input_port(mtm))
    X_desired = mtm_handle_pose(q0) if X_desired is None else np.asarray(X_desired, dtype=float)
    pose = builder.AddNamedSystem("handle_pose_desired", ConstantValueSource(Value(RigidTransform(X_desired))))
    builder.Connect(pose.get_output_port(), controller.GetInputPort("handle_pose_desired"))
    force = handle_spatial_force(plant, plant.GetFrameByName("handle", mtm), w)
    hand = builder.AddNamedSystem("step_wrench", ConstantValueSource(AbstractValue.Make([force])))
    builder.Connect(hand.get_output_port(), plant.get_applied_spatial_force_input_port())
    if use_observer:
        observer = builder.AddSystem(ForceObserver(plant, mtm, gain=observer_gain, period=time_step))
        builder.Connect(plant.get_state_output_port(mtm), observer.GetInputPort("mtm_state"))
        builder.Connect(controller.GetOutputPort("mtm_torque"), observer.GetInputPort("mtm_torque"))
        wrench_port = observer.GetOutputPort("human_wrench_estimate")
    else:
        wrench_port = builder.AddNamedSystem("true_wrench", ConstantVectorSource(w)).get_output_port()
    builder.Connect(wrench_port, controller.GetInputPort("human_wrench"))
    state_log = LogVectorOutput(plant.get_state_output_port(mtm), builder, 0.001)
    torque_log = LogVectorOutput(controller.GetOutputPort("mtm_torque"), builder, 0.001)
    sat_log = LogVectorOutput(controller.GetOutputPort("torque_saturated"), builder, 0.001)
    est_log = LogVectorOutput(wrench_port, builder, 0.001)
    diagram = builder.Build()

    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), mtm, q0)
    plant.SetVelocities(plant.GetMyContextFromRoot(context), mtm, v0)
    Simulator(diagram, context).AdvanceTo(duration)
    logs = {name: log.FindLog(context) for name, log in
            (("state", state_log), ("torque", torque_log), ("sat", sat_log), ("est", est_log))}
    return {
        "t": logs["state"].sample_times(),
        "q": logs["state"].data()[:7].T,
        "v": logs["state"].data()[7:].T,
        "X_desired": X_desired,
        "torque": logs["torque"].data().T,
        "saturated": logs["sat"].data().T,
        "wrench_estimate": logs["est"].data().T if use_observer else np.zeros((len(logs["est"].sample_times()), 6)),
    }


def _deviation_ratio(delta: np.ndarray, analytic: np.ndarray, rows) -> float | None:
    peak = float(np.max(np.linalg.norm(analytic[:, rows], axis=1)))
    if peak == 0.0:
        return None
    return float(np.max(np.linalg.norm(delta[:, rows] - analytic[:, rows], axis=1)) / peak)


def run_step_response(force, torque=None, out_dir=".", duration: float = 2.0, gains: ImpedanceGains | None = None,
                      use_observer: bool = False, observer_gain: float = 200.0, plot: bool = True,
                      time_step: float = 0.001) -> dict:
    """Runs the step response and writes ``out_dir/step_response.json`` (and ``.png``).

    Args:
      force: step force (3,) [N] the hand applies to the handle, world frame; magnitude <= 20 N.
      torque: step torque (3,) [N·m] (default zero); magnitude <= 2 N·m.
      out_dir: output folder (created).
      duration: simulated time [s], in [1, 20] (the deviation is measured over the first second;
        the final offset is the displacement at the end).
      gains: impedance gains (default Table I).
      use_observer: run the controller on the ForceObserver's estimate instead of the true wrench.
      observer_gain: the observer's K_o [1/s], in (0, 2/time_step).
      plot: write ``step_response.png``.
      time_step: the MTM plant's step [s] (default 1 ms, the project's plant), in [0.0001, 0.002].

    Raises:
      ValueError: an argument out of its range (the message names it and the range).

    Returns:
      The summary written to the JSON file: ``max_deviation_ratio`` (the larger of the
      translational and rotational ratios), ``final_offset`` and ``expected_offset``
      (6-lists, [m; rad], ``K_p⁻¹ w_h``), plus ``translation_deviation_ratio``,
      ``rotation_deviation_ratio`` (None where that part of the step is zero),
      ``final_offset_relative_error``, ``torque_saturated`` (any effort clipping),
      ``wrench``, ``duration``, ``wrench_source``.
    """
    w = _wrench(force, torque)
    duration = number_in(float(finite_array(duration, "duration")), "duration", DEVIATION_WINDOW, MAX_DURATION,
                         f"s (at least the {DEVIATION_WINDOW:g} s deviation window)")
    time_step = _time_step(time_step)
    if use_observer:
        observer_gain = _observer_gain(observer_gain, time_step)
    if not np.any(w != 0):
        raise ValueError("force and torque are all zero: a step response needs a nonzero wrench")
    g = gains if gains is not None else ImpedanceGains()
    out = out_dir if isinstance(out_dir, OutputFolder) else OutputFolder(out_dir)  # checked before simulating
    with out:
        summary = _simulate_and_write(w, duration, g, use_observer, observer_gain, time_step, out.path, plot)
        out.commit()
    return summary


def _simulate_and_write(w, duration, g, use_observer, observer_gain, time_step, out: Path, plot: bool) -> dict:
    sim = simulate_mtm_loop(w, duration, g, use_observer, observer_gain, time_step=time_step)
    t = sim["t"]
    delta = handle_displacement(sim["q"], sim["X_desired"])
    analytic = analytic_step_response(t, w, g)
    window = t <= DEVIATION_WINDOW + 1e-9
    trans = _deviation_ratio(delta[window], analytic[window], slice(0, 3))
    rot = _deviation_ratio(delta[window], analytic[window], slice(3, 6))
    expected = w / g.K_p
    final = delta[-1]
    summary = {
        "max_deviation_ratio": max(r for r in (trans, rot) if r is not None),
        "final_offset": final.tolist(),
        "expected_offset": expected.tolist(),
        "translation_deviation_ratio": trans,
        "rotation_deviation_ratio": rot,
        "final_offset_relative_error": float(np.linalg.norm(final - expected) / np.linalg.norm(expected)),
        "torque_saturated": bool(np.any(sim["saturated"] > 0)),
        "wrench": w.tolist(),
        "duration": duration,
        "wrench_source": "observer" if use_observer else "true",
        "time_step": float(time_step),
    }
    (out / "step_response.json").write_text(dumps(summary))
    if plot:
        _plot(t, delta, analytic, w, summary, out / "step_response.png")
    return summary


def _plot(t, delta, analytic, w, summary, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    labels = ("x", "y", "z")
    for ax, rows, unit, scale, name in ((axes[0], range(3), "mm", 1e3, "position"),
                                        (axes[1], range(3, 6), "mrad", 1e3, "orientation")):
        for k, i in enumerate(rows):
            ax.plot(t, delta[:, i] * scale, f"C{k}", label=f"{labels[k]} simulated")
            ax.plot(t, analytic[:, i] * scale, f"C{k}--", label=f"{labels[k]} eq. (22)")
        ax.set_ylabel(f"{name} displacement [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(ncol=3, fontsize=8)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"MTM step response, w_h = {np.round(w, 4).tolist()} ({summary['wrench_source']} wrench); "
                 f"max deviation {100 * summary['max_deviation_ratio']:.2f} % of peak")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["analytic_step_response", "handle_displacement", "run_step_response",
           "second_order_step", "simulate_mtm_loop"]
