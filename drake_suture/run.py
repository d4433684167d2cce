"""Running a scenario end to end: phases, logs, summary.json and the paper's figures.

Phases (paper Sec. II): reach-to-grasp (the operator on the MTM, the PSM
following, guidance on or off) → grasp (the gripper closes when the jaws are
within tolerance of the needle manifold and nearly still; the achieved grasp is
the jaw pose projected onto the manifold) → stitch (CLIK at 1 ms, joint
saturation, the needle moving with the jaws). Every number in the summary and
every curve in the plots comes from a Drake log sink of the simulated run.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig, SimulatorStatus
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from drake_suture.results import metrics
from drake_suture.diagram import BuildSutureDiagram
from drake_suture.kinematics import mtm
from drake_suture.kinematics.mtm import VELOCITY_LIMITS as MTM_VELOCITY_LIMITS
from drake_suture.station.needle import NeedleHandles, close_gripper, place_free_needle
from drake_suture.results.files import OutputFolder, dumps
from drake_suture.results.verdict import beyond_dvrk
from drake_suture.scenario import MAX_SIMULATED_TIME, SutureScenario, needle_rest_pose
from drake_suture.systems.mapping import MTM_HOME

#: A run is aborted as ``unstable`` once an MTM joint moves faster than this many times its
#: dVRK velocity limit: a surgeon's reach stays below 1x and a 30 N shove on the handle
#: reaches ~7x (tests/test_safety.py), while a diverging hand-controller loop passes 100x.
UNSTABLE_SPEED_FACTOR = 10.0
#: The same bound while the simulated hand pushes (``operator.shove``, ``operator.oscillation``)
#: and for :data:`PUSH_SETTLE` after: the push itself drives the handle fast — the hardest shove
#: the fields allow (50 N) reaches ~10.6x on the wrist, and the run then completes
#: (``tests/test_safety.py::test_the_hardest_shove_the_fields_allow_completes_the_run``) — so a fast
#: MTM is the push's doing, not a divergence, until it passes this.
PUSHED_SPEED_FACTOR = 25.0
#: How near an MTM joint's stop [rad] counts as against it, when the MTM diverges.
MTM_STOP_BAND = 0.01
#: How long after a push ends the MTM may still be fast from it [s].
PUSH_SETTLE = 0.5


def _push_at(operator, t: float) -> str | None:
    """What the simulated hand pushes with at ``t`` (within :data:`PUSH_SETTLE` after it ends),
    e.g. ``"operator.shove (50 N from 0.6 s)"``; None when it does not push."""
    if len(operator.shove):
        t0, duration, *force = (float(v) for v in operator.shove)
        if t0 <= t <= t0 + duration + PUSH_SETTLE:
            return f"operator.shove ({float(np.linalg.norm(force)):g} N from {t0:g} s)"
    if len(operator.oscillation):
        t0, t1, amplitude = (float(v) for v in operator.oscillation[:3])
        if t0 <= t <= t1 + PUSH_SETTLE:
            return f"operator.oscillation ({amplitude:g} N from {t0:g} s)"
    return None

#: Logged signals and their sampling periods (the rate of the system producing them).
_FAST = ["psm_state", "psm_command", "stitch_saturated", "teleop_saturated", "stitch_active", "stitching",
         "applied_wrench", "psm_net_actuation", "psm_feedforward", "stitch_end_time"]
#: Signals for logging only, computed after the run from the logged ones with the systems'
#: own formulas (:func:`drake_suture.results.metrics.derived_signals`), not in the 1 kHz loop.
_DERIVED = ["stitch_progress", "needle_tip_desired", "needle_tip_position", "tov_manipulability"]
_SLOW = ["grasp", "cost", "optimizer_iterations", "optimizer_status", "grasp_valid", "rendered_wrench",
         "human_wrench_estimate", "mtm_state", "estimate_age", "estimate_rejected", "guiding",
         "controller_input_fault", "mtm_torque", "mtm_torque_demand", "mtm_torque_saturated",
         "stitch_duration", "grasp_command", "grasp_check", "phase", "alignment",
         "operator_present", "jaws", "hand_on_handle", "observed_hand_wrench"]
#: Logged for a dataset only (``build(..., poses=True)``): the needle's true and estimated
#: poses, ``[x, y, z, qw, qx, qy, qz]`` (:class:`~drake_suture.systems.pose_vector.PoseVector`), at 5 ms.
_POSES = ["needle_pose", "needle_pose_estimate"]



@dataclass
class RunResult:
    summary: dict
    logs: dict = field(repr=False)
    events: list = field(default_factory=list)
    #: the exception that aborted the run (``outcome: aborted``), else None
    error: BaseException | None = field(default=None, repr=False)


def run_scenario(scenario: SutureScenario, out_dir=None, meshcat=None, plots: bool = True,
                 dataset=None) -> RunResult:
    """Simulates ``scenario``; writes ``summary.json`` and the figures into ``out_dir``.

    ``out_dir`` (a path or an :class:`~drake_suture.results.files.OutputFolder`) is checked
    before anything is simulated, and filled atomically: the files are written into a
    staging folder beside it and moved into place together at the end, so an
    interrupted or failed run leaves its previous contents untouched.

    A fault during the simulation (a Drake error, a non-finite state, an exception
    in a system) does not raise: the run ends there with ``outcome: aborted`` (its
    reason and time in the summary) and the files of what was simulated are written.
    ``dataset``: a ``.mcap`` path to write the run's logs to as ROS 2 messages
    (:mod:`drake_suture.results.dataset`; the needle's poses are logged too).

    Bad input raises ValueError before anything is built.
    """
    scenario.validate()
    if dataset is not None:
        from drake_suture.results.dataset import check_path

        dataset = check_path(dataset, out=None if out_dir is None else getattr(out_dir, "target", out_dir))
    out = out_dir if isinstance(out_dir, OutputFolder) or out_dir is None else OutputFolder(out_dir)
    workers = None
    if out is not None and plots and meshcat is None:  # the figures' processes import matplotlib meanwhile
        from drake_suture.results.figure_workers import FigureWorkers

        workers = FigureWorkers.start()
    try:
        try:
            result = _simulate(scenario, meshcat, poses=dataset is not None)
            if dataset is not None:
                from drake_suture.results.dataset import write_dataset

                write_dataset(dataset, result.logs, result.summary, scenario)
            if out is not None:
                write_outputs(result, scenario, out.path, meshcat, plots, workers)
                out.commit()
        except ValueError as err:  # the input was validated: this is a failure of the run, not bad input
            raise RuntimeError(f"{type(err).__name__}: {err}") from err
    except BaseException:
        if workers is not None:
            workers.close()  # (before the staging folder they draw into goes)
        if out is not None:
            out.discard()
        raise
    finally:
        if workers is not None:
            workers.close()
    return result


def write_outputs(result: RunResult, scenario: SutureScenario, folder: Path, meshcat, plots: bool,
                  workers=None) -> None:
    """Writes a run's files into ``folder``: ``summary.json``, with ``meshcat`` its replay
    ``meshcat.html``, with ``plots`` the figures (:func:`drake_suture.results.plots.write_figures`;
    by ``workers``, a :class:`~drake_suture.results.figure_workers.FigureWorkers`, when given)."""
    if plots and workers is not None:
        workers.submit(result.summary, result.logs, scenario, folder)  # they draw while the rest is written
    (folder / "summary.json").write_text(dumps(result.summary))
    if meshcat is not None:
        (folder / "meshcat.html").write_text(meshcat.StaticHtml())
    if plots and workers is not None:
        workers.collect()
    elif plots:
        from drake_suture.results.plots import write_figures

        write_figures(result.summary, result.logs, scenario, folder)


def reach_check(scenario: SutureScenario):
    """The reachability check before the reach (:func:`drake_suture.kinematics.grasp.reachability` on
    the scenario's scene, cost settings and joint limits); None for a run that starts grasped."""
    from drake_suture.kinematics.grasp import reachability

    if scenario.start_grasped:
        return None
    return reachability(scenario.resolved_scene(), num_samples=scenario.num_samples, lam=scenario.lam,
                        limits=scenario.joint_limits())


@dataclass
class Build:
    """A built run: the diagram with its log sinks, its Context in the initial conditions, and
    the handles the monitor and the summary read (:func:`build`)."""

    scenario: SutureScenario
    diagram: object
    context: object
    suture: object
    plant: object
    plant_context: object
    mtm_instance: object
    suture_context: object  #: the task diagram's Context: its exported ports are what the monitor reads
    executor: object
    needle: NeedleHandles
    loggers: dict  #: signal name -> (its VectorLogSink, its rows in that log)
    visualizer: object = None


@dataclass
class RunState:
    """What the monitor learns during a run: the fault that stopped it, the grasp it stopped at
    (for the needle to be locked into the jaws), an interrupt."""

    aborted: dict | None = None
    pending: list = field(default_factory=list)
    estimate_error: float | None = None
    #: why no grasp is feasible at all (:func:`reach_check`): the run ends at t = 0 with no_grasp
    unreachable: str | None = None
    #: an interrupt (SIGINT/SIGTERM) that came during the simulation and its simulated time
    #: (:class:`_SignalWatch`): the monitor stops the simulation at once, the run ends as interrupted
    interrupt: BaseException | None = None
    interrupt_time: float | None = None


def build(scenario: SutureScenario, meshcat=None, operator: str | None = "simulated", connect=None,
          record: bool = True, poses: bool = False, psm_command: str = "task") -> Build:
    """The run's diagram (``MakeSutureDiagram`` in a diagram of its own with the log sinks),
    its Context set to the initial conditions. ``connect(builder, suture)``, when given, wires
    what drives an ``operator=None`` diagram's inputs before the diagram is built.
    ``record``: with a Meshcat, record the visualization for ``meshcat.html``. ``poses``: log the
    needle's true and estimated poses too (:data:`_POSES`, for a dataset). ``psm_command``: see
    :func:`~drake_suture.diagram.BuildSutureDiagram` (``"input"``: ``connect`` drives ``psm.servo_jp``)."""
    scene = scenario.resolved_scene()
    builder = DiagramBuilder()
    handles = BuildSutureDiagram(scenario, meshcat, operator, psm_command)
    suture = builder.AddNamedSystem("suture", handles.diagram)
    if connect is not None:
        connect(builder, suture)
    h, g = scenario.plant_time_step, scenario.guidance_period
    loggers = {}  # name -> (the sink logging it, its rows there)
    groups = [(_FAST, h), (_SLOW, g)]
    if poses:
        from drake_suture.systems.pose_vector import PoseVector

        groups.append((_POSES, g))
    for names, period in groups:
        # one sink per rate, its signals stacked (a publish event and a log per rate, not per signal)
        ports = [suture.GetOutputPort(name) for name in names]
        if names is _POSES:
            vectors = []
            for port in ports:
                pose = builder.AddNamedSystem(f"{port.get_name()}_vector", PoseVector())
                builder.Connect(port, pose.get_input_port())
                vectors.append(pose.get_output_port())
            ports = vectors
        stack = builder.AddSystem(Multiplexer([port.size() for port in ports]))
        for k, port in enumerate(ports):
            builder.Connect(port, stack.get_input_port(k))
        sink = LogVectorOutput(stack.get_output_port(), builder, publish_period=period)
        start = 0
        for name, port in zip(names, ports):
            loggers[name] = (sink, slice(start, start + port.size()))
            start += port.size()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()

    plant, psm_instance, mtm_instance = handles.station.plant, handles.station.psm, handles.station.mtm
    plant_context = plant.GetMyContextFromRoot(context)
    executor, follower = handles.executor, handles.follower
    needle = handles.station.needle

    plant.SetPositions(plant_context, mtm_instance, MTM_HOME)
    if scenario.start_grasped:
        grasp_z = np.asarray(scene.grasp, dtype=float)
        q0 = executor.start_configuration(grasp_z)
        plant.SetPositions(plant_context, psm_instance, q0)
        close_gripper(plant, plant_context, needle, grasp_z)  # initial conditions: the needle in the jaws
    else:
        q0 = follower.GetOutputPort("psm_desired_state").Eval(follower.GetMyContextFromRoot(context))[:6]
        plant.SetPositions(plant_context, psm_instance, q0)
        place_free_needle(plant_context, needle, needle_rest_pose(scene))

    visualizer = handles.station.visualizer
    if visualizer is not None and record:
        visualizer.StartRecording()
    return Build(scenario=scenario, diagram=diagram, context=context, suture=suture, plant=plant,
                 plant_context=plant_context, mtm_instance=mtm_instance,
                 suture_context=suture.GetMyContextFromRoot(context), executor=executor, needle=needle,
                 loggers=loggers, visualizer=visualizer)


def make_monitor(b: Build, state: RunState, tick=None):
    """The simulator monitor of a run: it stops the simulation at the grasp (to lock the needle),
    at the run's end (the supervisor's ``done`` output, read at every step: the run ends at the first
    step at or after the stitch's end plus ``settle_time``), or at a non-finite
    or diverging state, recording why in ``state``. ``tick(root_context)``, when given, is called
    at each 5 ms tick after those checks; an EventStatus it returns ends the simulation."""
    scenario = b.scenario
    g = scenario.guidance_period
    plant, plant_context, mtm_instance = b.plant, b.plant_context, b.mtm_instance
    suture, suture_context, needle = b.suture, b.suture_context, b.needle
    # the supervisor's outputs, as the task diagram exports them
    grasp_port, check_port, done_port = (suture.GetOutputPort(name) for name in ("grasp_command", "grasp_check", "done"))

    def monitor(root_context):
        if state.interrupt is not None:  # (one a callback swallowed: stop here, advance() raises it)
            return EventStatus.ReachedTermination(suture, "interrupted")
        t_now = root_context.get_time()
        k = t_now / g
        if abs(k - round(k)) < 1e-6:  # the 5 ms tick
            if not np.all(np.isfinite(plant.GetPositionsAndVelocities(plant_context))):
                state.aborted = {"reason": "non_finite_state", "t": t_now, "message": (
                    "the plant state became non-finite: the closed loop went unstable; lower the operator's "
                    "stiffness, damping or tremor, or the plant_time_step")}
                return EventStatus.ReachedTermination(suture, "non-finite state")
            v_mtm = np.abs(plant.GetVelocities(plant_context, mtm_instance))
            over = v_mtm / MTM_VELOCITY_LIMITS
            push = _push_at(scenario.operator, t_now)
            if over.max() > (UNSTABLE_SPEED_FACTOR if push is None else PUSHED_SPEED_FACTOR):
                j = int(np.argmax(over))
                q_mtm = plant.GetPositions(plant_context, mtm_instance)
                stops = np.flatnonzero((q_mtm[:6] <= mtm.LOWER_LIMITS[:6] + MTM_STOP_BAND)  # (joint 7 rolls freely)
                                       | (q_mtm[:6] >= mtm.UPPER_LIMITS[:6] - MTM_STOP_BAND))
                if push is not None:
                    cause = (f"under {push}, past {PUSHED_SPEED_FACTOR:g}x: a push larger or longer than the "
                             "wrist takes; lower it")
                elif len(stops) and scenario.guidance:
                    cause = (f"the MTM was against its joint stops (joint {', '.join(str(i + 1) for i in stops)}) under "
                             "the guidance: the handle pose of the grasp it leads to lies beyond the MTM's range, "
                             "and the loop against the stops went unstable; place the scene so that the optimizer's "
                             "grasp maps inside the MTM's workspace")
                elif scenario.guidance and scenario.operator.compliance < 1:
                    cause = ("the hand and the impedance controller oscillate on the wrist; an operator that pushes "
                             f"against the guidance (operator.compliance {scenario.operator.compliance:g} < 1) with "
                             "a persistence beyond the rendered impedance's stability bound: lower "
                             "operator.integral_gain (rotational <= ~33 N*m/(rad*s), see systems/human.py)")
                else:
                    cause = ("the hand and the impedance controller oscillate on the wrist; lower the operator's "
                             "stiffness, damping, integral_gain or tremor")
                state.aborted = {"reason": "unstable", "t": t_now, "message": (
                    f"the MTM diverged: joint {j + 1} at {v_mtm[j]:.1f} rad/s, {over[j]:.1f}x its velocity limit "
                    f"({cause})")}
                return EventStatus.ReachedTermination(suture, "unstable")
            if state.unreachable is not None:
                return EventStatus.ReachedTermination(suture, "no feasible grasp")
            if grasp_port.Eval(suture_context)[0] < 0.5:  # not grasped yet
                check = check_port.Eval(suture_context)  # [e_p, e_a, speed, ready, n, α] at the tick
                if check[3] > 0.5 and not needle.joint.is_locked(plant_context):
                    state.pending.append(np.array(check[4:6]))
                    return EventStatus.ReachedTermination(suture, "grasp")
            if tick is not None:
                status = tick(root_context)
                if status is not None:
                    return status
        if done_port.Eval(suture_context)[0] > 0.5:  # the supervisor's end of the run
            return EventStatus.ReachedTermination(suture, "done")
        return EventStatus.Succeeded()

    return monitor


def _held_end(b: Build, t_final: float) -> float | None:
    """Where the run goes on to when it reached ``t_final`` with its stitch's end (plus the
    settling) later still — the operator's absences held the alignment or the stitch, and its end
    moved on with them — at most :data:`~drake_suture.scenario.config.MAX_SIMULATED_TIME`; None
    when the run ended before ``t_final`` or its stitch ends by then."""
    if b.context.get_time() < t_final - 1e-9:
        return None
    end = float(b.suture.GetOutputPort("stitch_end_time").Eval(b.suture_context)[0]) + float(b.scenario.settle_time)
    if not (math.isfinite(end) and end > t_final + 1e-9):
        return None
    # (at least a guidance period on: a hold near the stitch's end moves it on by little at a time;
    # the supervisor's end of the run stops the simulation where the stitch's settling ends)
    later = min(max(end, t_final + b.scenario.guidance_period), MAX_SIMULATED_TIME)
    return later if later > t_final + 1e-9 else None


def advance(b: Build, simulator: Simulator, state: RunState, stop=None) -> float:
    """Runs ``simulator`` to the run's end, locking the needle into the jaws at the grasp; a
    fault ends the run (``state.aborted`` says what and when). ``stop()``, when given, is asked
    after each stop of the simulation whether the run ends there (e.g. the person quit).
    Returns the wall-clock time [s] spent."""
    context, plant, plant_context, needle = b.context, b.plant, b.plant_context, b.needle
    signals = _SignalWatch(state, context)
    wall = time.perf_counter()
    try:
        try:
            simulator.Initialize()
            t_final = b.scenario.simulated_time_bound() if state.unreachable is None else 0.0
            while True:
                status = simulator.AdvanceTo(t_final)
                if stop is not None and stop():
                    break
                if state.pending:
                    close_gripper(plant, plant_context, needle, state.pending.pop())  # what only the outside can do
                    continue
                reached = status.reason() == SimulatorStatus.ReturnReason.kReachedBoundaryTime
                later = _held_end(b, t_final) if reached and state.aborted is None and state.interrupt is None \
                    else None
                if later is None:
                    break
                t_final = later
            if state.interrupt is not None:  # an interrupt some callback swallowed: the run still ends as interrupted
                raise signals.interrupt()
        except (KeyboardInterrupt, SystemExit) as err:
            err.sim_time = context.get_time() if state.interrupt_time is None else state.interrupt_time
            raise  # (the time is for the caller's message)
        except Exception as err:  # a fault stops the run: the verdict says what and when
            if state.interrupt is not None:  # an interrupt that came out as some other error is still one
                raise signals.interrupt() from err
            first = _first_sentence(err)
            numerical = any(k in str(err) for k in ("NaN", "nan", "converge", "finite", "SAP"))
            hint = ("a smaller plant_time_step or gentler operator settings (stiffness, tremor, shove) may avoid it"
                    if numerical else "this is a fault in a system: run with --debug for its traceback")
            state.aborted = {"reason": "simulation_error", "t": float(context.get_time()),
                             "message": f"the simulation failed ({type(err).__name__}: {first}); {hint}",
                             "exception": err}
        if b.suture.GetOutputPort("grasp_command").Eval(b.suture_context)[0] < 0.5 and state.aborted is None:
            X_est = b.suture.GetOutputPort("needle_pose_estimate").Eval(b.suture_context)
            X_true = plant.EvalBodyPoseInWorld(plant_context, needle.body)
            state.estimate_error = float(np.linalg.norm(X_est.translation() - X_true.translation()))
    finally:
        wall = time.perf_counter() - wall
        signals.close()
    return wall


class _SignalWatch:
    """Watches the SIGINT and SIGTERM handlers while a simulation runs (they act as before).

    A signal's handler raises (KeyboardInterrupt; the CLI's Terminated) in whatever Python code
    runs next, which may be a system's callback inside Drake, where it can come back out as some
    other exception (e.g. when it interrupts a conversion) or be lost. What the handler raised
    and when are kept in the run's ``state`` (``interrupt``, ``interrupt_time``), so that the
    monitor stops the simulation at once and :func:`advance` neither turns the interrupt into a
    fault verdict nor lets the run finish as if none had come (either would write files over the
    user's previous ones). A handler that does not raise is left to its owner. Main thread only
    (elsewhere signals are not delivered)."""

    def __init__(self, state: RunState, context):
        self._state, self._context = state, context
        self._previous = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if callable(previous):  # (SIG_DFL / SIG_IGN: nothing raises in Python, nothing to watch)
                self._previous[signum] = previous
                signal.signal(signum, self._note)

    def _note(self, signum, frame):
        try:
            self._previous[signum](signum, frame)
        except BaseException as raised:  # noted, then raised as the handler meant
            if self._state.interrupt is None:
                self._state.interrupt = raised
                self._state.interrupt_time = float(self._context.get_time())
            raise

    def interrupt(self) -> BaseException:
        """The noted interrupt, to be raised again (``sim_time``: when it came)."""
        raised = self._state.interrupt.with_traceback(None)
        raised.sim_time = self._state.interrupt_time
        return raised

    def close(self) -> None:
        for signum, previous in self._previous.items():
            if signal.getsignal(signum) == self._note:
                signal.signal(signum, previous)
        self._previous = {}


def summarize(b: Build, state: RunState, wall: float) -> RunResult:
    """The run's summary (:mod:`drake_suture.results.metrics`) from its logs."""
    scenario, context, aborted = b.scenario, b.context, state.aborted
    logs = {}
    found = {}
    for name, (sink, rows) in b.loggers.items():
        if sink not in found:
            log = sink.FindLog(context)
            found[sink] = (log.sample_times().copy(), log.data().T.copy())
        times, data = found[sink]
        logs[name] = (times.copy(), data[:, rows].copy())
    events, grasp_z, t_grasp, closest = metrics.events(scenario, logs, aborted, state.unreachable)
    logs.update(metrics.derived_signals(scenario, b.executor, logs, grasp_z, t_grasp))
    run = {"aborted": aborted, "closest_approach": closest, "estimate_error_m": state.estimate_error,
           "unreachable": state.unreachable, "alignment_blocked": metrics.alignment_blocked(b.executor, logs)}
    summary = metrics.summarize(scenario, logs, events, grasp_z, t_grasp, run, wall)
    summary.update(metrics.effort_summary(logs, scenario.plant_time_step))
    summary.update(metrics.limit_summary(logs, scenario))
    if summary["outcome"] == "completed":  # judged against the scenario's limits: say where the dVRK's are passed
        beyond = beyond_dvrk(summary["stitch_speed_fraction_of_limit"], summary["hardware_limit_excursion"])
        if beyond:
            summary["outcome_detail"] += f" ({beyond})"
    return RunResult(summary=summary, logs=logs, events=events,
                     error=aborted.get("exception") if aborted is not None else None)


def prepare(scenario: SutureScenario) -> tuple:
    """The reachability check before a run: ``(scenario to simulate, its RunState, start)``.

    No feasible grasp at all: the state's ``unreachable`` says why (the run ends at t = 0).
    A feasible grasp but an infeasible optimizer start ``z0`` (the descent could not move
    from it): the optimizer starts from the scan's grasp instead (``scene.z0`` replaced in
    the returned scenario) and ``start`` says so (the summary's ``optimizer.start``)."""
    import dataclasses

    reach = reach_check(scenario)
    if reach is None:
        return scenario, RunState(), None
    if not reach.feasible:
        return scenario, RunState(unreachable=reach.detail), None
    scene = scenario.resolved_scene()
    z = [float(x) for x in reach.z]
    if np.array_equal(z, np.asarray(scene.z0, dtype=float)):
        return scenario, RunState(), None
    seeded = dataclasses.replace(scenario, scene=dataclasses.replace(scenario.scene, z0=z))
    return seeded, RunState(), reach.detail + " (the optimizer starts there)"


def make_simulator(b: Build, target_realtime_rate: float = 0.0) -> Simulator:
    """The run's Simulator, configured by Drake's ``SimulatorConfig`` (``target_realtime_rate``:
    0 runs as fast as it can, 1 paces it at real time, as teleoperation does)."""
    simulator = Simulator(b.diagram, b.context)
    ApplySimulatorConfig(SimulatorConfig(target_realtime_rate=float(target_realtime_rate),
                                         publish_every_time_step=False), simulator)
    return simulator


def _simulate(scenario: SutureScenario, meshcat=None, poses: bool = False) -> RunResult:
    scenario, state, start = prepare(scenario)  # no feasible grasp: the run ends at t = 0
    b = build(scenario, meshcat, poses=poses)
    simulator = make_simulator(b)
    simulator.set_monitor(make_monitor(b, state))
    wall = advance(b, simulator, state)
    if b.visualizer is not None:
        b.visualizer.StopRecording()
        b.visualizer.PublishRecording()
    result = summarize(b, state, wall)
    result.summary["optimizer"]["start"] = start
    return result


def _first_sentence(err: BaseException) -> str:
    """The first sentence of an error's message (Drake's can run to a paragraph)."""
    text = " ".join(str(err).split())
    if not text:
        return type(err).__name__
    end = text.find(". ")
    return text if end < 0 else text[:end + 1]
