"""The scenario of a full run (YAML), and the diagram factory ``MakeSutureDiagram``.

The diagram (named systems; rates in brackets):

    plant [1 ms, SAP]  PSM (joint PD) + MTM (torque) + needle
    needle_tracker [33 ms camera]  true needle pose → estimate (noise, latency, dropouts)
    grasp_optimizer [5 ms]  z*, x_g,d from the tracked needle pose
    mapping (eq. 18) → guidance_gate → mtm_controller [5 ms]  impedance (eqs. 20–21)
    human_operator  wrench on the MTM handle (applied spatial force)
    force_observer [5 ms, optional]  estimate of the human wrench for the controller
    psm_follower [1 ms]  MTM → forward map → PSM IK (teleoperation, reach phase)
    stitch_executor [1 ms]  CLIK along the stitch (post-grasp)
    psm_command  routes the follower's or the executor's command to the PSM PD
    psm_gravity  gravity feedforward of the PSM
    probe  needle tip and gripper positions for logging

This module is YAML-typed: no ``from __future__ import annotations`` here.
"""

import dataclasses
import typing
from importlib import resources

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_suture import psm
from drake_suture.arms import add_mtm, add_psm
from drake_suture.grasp import DEFAULT_LAMBDA, DEFAULT_NUM_SAMPLES
from drake_suture.needle import check_grasp
from drake_suture.needle_model import add_needle
from drake_suture.scene import Scene, experiment
from drake_suture.station import X_W_MTM, plant_config
from drake_suture.systems.gravity import GravityCompensation
from drake_suture.systems.grasp_optimizer import GraspOptimizer
from drake_suture.systems.guidance_gate import GuidanceGate
from drake_suture.systems.human import HandDisturbance, HumanOperator
from drake_suture.systems.mapping import (MTM_HOME, MappingParameters, MasterSlaveMapping, default_mapping,
                                         inverse_map, mtm_handle_pose)
from drake_suture.systems.mtm_impedance import ImpedanceGains, MtmImpedanceController, WrenchLimits
from drake_suture.systems.observer import ForceObserver
from drake_suture.systems.probe import PlantProbe
from drake_suture.systems.psm_follower import PsmFollower
from drake_suture.systems.stitch import STITCH_TIMINGS, PsmCommandSwitch, StitchExecutor
from drake_suture.systems.pose_filter import NeedlePoseFilter
from drake_suture.systems.tracker import NeedleTracker, TrackerConfig


@dataclasses.dataclass
class OperatorConfig:
    """The simulated surgeon (see :class:`~drake_suture.systems.human.HumanOperator`).

    Attributes:
      intended_grasp: the grasp ``[n, α]`` the operator would choose by eye; the hand
        reaches for the MTM pose that puts the gripper there.
      stiffness, damping: hand impedance ``[translational, rotational]``.
      reach_duration: minimum-jerk reach time [s]; start_time: when it starts [s].
      compliance: 0 ignores the force cues, 1 follows them.
      tremor_amplitude [N], seed: optional seeded tremor.
      shove: ``[t_start, duration, fx, fy, fz]`` extra force [N] (empty: none);
      let_go_time: the hand lets go of the handle then [s] (None: never);
      oscillation: ``[t_start, t_end, amplitude N, frequency Hz, ax, ay, az]``.
    """

    intended_grasp: typing.List[float] = dataclasses.field(default_factory=lambda: [0.15, 0.0])
    stiffness: typing.List[float] = dataclasses.field(default_factory=lambda: [300.0, 1.0])
    damping: typing.List[float] = dataclasses.field(default_factory=lambda: [10.0, 0.05])
    reach_duration: float = 1.5
    start_time: float = 0.1
    compliance: float = 1.0
    tremor_amplitude: float = 0.0
    seed: int = 0
    shove: typing.List[float] = dataclasses.field(default_factory=list)
    let_go_time: typing.Optional[float] = None
    oscillation: typing.List[float] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class WrenchLimitsConfig:
    """Bounds on the rendered guidance wrench (see :class:`~drake_suture.systems.mtm_impedance.WrenchLimits`)."""

    max_force: float = 4.0
    max_torque: float = 0.3
    max_force_rate: float = 40.0
    max_torque_rate: float = 3.0

    def build(self) -> WrenchLimits:
        """The controller's :class:`WrenchLimits` (which checks the values; errors name the field)."""
        try:
            return WrenchLimits(self.max_force, self.max_torque, self.max_force_rate, self.max_torque_rate)
        except ValueError as err:
            raise ValueError(f"wrench_limits.{err}") from err


@dataclasses.dataclass
class SutureScenario:
    """Everything one run needs. Presets: ``presets/scenario_exp{1,2,3}.yaml``.

    Attributes:
      experiment: which preset scene (1, 2, 3) when ``scene`` is not given.
      scene: the scene (RCM pose, stitch, grasp); ``None`` takes ``experiment(k)``.
      start_grasped: the run starts with the needle held at ``scene.grasp`` and the
        stitch executing (experiments 1 and 2); otherwise it starts with the reach.
      guidance: render the force cues during the reach (False: the comparison run).
      use_force_observer: the impedance controller uses the observer's estimate of
        the human wrench instead of the true (simulated) one.
      plant_time_step, teleop_period, guidance_period [s]: the paper's 1 ms / 5 ms.
      tracker: the camera model.
      operator: the simulated surgeon.
      reach_start_offset: where the reach starts, in the gripper frame F_e of the
        operator's intended grasp [m] (default 4 cm back along the approach axis x_E).
        The master–slave map is calibrated so that the MTM's home pose puts the
        gripper there (see :func:`scene_mapping`).
      grasp_position_tolerance [m], grasp_angle_tolerance [rad],
      grasp_speed_tolerance [m/s]: the gripper closes when the jaws are this close to
        the needle manifold and this slow.
      reach_timeout [s]: the reach is abandoned (and the run says so) after this.
      settle_time [s]: simulated after the stitch ends.
      clik_gain [1/s]: CLIK error gain of the stitch execution.
      guidance_length_scale [m]: the rotational impedance is Table I's applied at
        this lever arm — ``K_p,rot = K_p ℓ²`` (N·m/rad), likewise ``K_d``, ``M_d`` —
        since Table I states one number for all six axes and 100 N·m/rad would ask
        the MTM's ~1 N·m wrist motors for tens of N·m.
      guidance_max_estimate_age [s]: guidance fades out once the needle estimate is
        older than this (tracker dropout, rejected measurements) and back in after;
      guidance_fade_time [s]: the fade's duration.
      wrench_limits: the rendered guidance wrench's magnitude and rate bounds.
      optimizer_iterations_per_tick, num_samples, lam: grasp optimizer settings.
      psm_joint_limits: the PSM joint-limit set, ``paper`` (Table II, the default) or
        ``dvrk`` (the hardware's range, ``psm.DVRK``): applied to the plant's joints,
        the grasp cost, the follower's and the stitch's saturation and the reach
        start's IK clipping (see :meth:`joint_limits`).
      stitch_timing: ``fixed`` (the scene's ``stitch_duration``, the paper's) or
        ``velocity_limited`` (stretched at the stitch's start so that the planned joint
        speeds stay within the dVRK's velocity limits; see
        :class:`~drake_suture.systems.stitch.StitchExecutor`).
    """

    experiment: int = 3
    scene: typing.Optional[Scene] = None
    start_grasped: bool = False
    guidance: bool = True
    use_force_observer: bool = False
    plant_time_step: float = 0.001
    teleop_period: float = 0.001
    guidance_period: float = 0.005
    tracker: TrackerConfig = dataclasses.field(default_factory=TrackerConfig)
    operator: OperatorConfig = dataclasses.field(default_factory=OperatorConfig)
    reach_start_offset: typing.List[float] = dataclasses.field(default_factory=lambda: [-0.04, 0.0, 0.0])
    grasp_position_tolerance: float = 0.002
    grasp_angle_tolerance: float = 0.15
    grasp_speed_tolerance: float = 0.01
    reach_timeout: float = 6.0
    settle_time: float = 0.2
    clik_gain: float = 200.0
    guidance_length_scale: float = 0.1
    guidance_max_estimate_age: float = 0.25
    guidance_fade_time: float = 0.3
    wrench_limits: WrenchLimitsConfig = dataclasses.field(default_factory=WrenchLimitsConfig)
    optimizer_iterations_per_tick: int = 1
    num_samples: int = DEFAULT_NUM_SAMPLES
    lam: float = DEFAULT_LAMBDA
    psm_joint_limits: str = "paper"
    stitch_timing: str = "fixed"

    def resolved_scene(self) -> Scene:
        return self.scene if self.scene is not None else experiment(self.experiment)

    def joint_limits(self) -> psm.JointLimits:
        """The :class:`~drake_suture.psm.JointLimits` that ``psm_joint_limits`` names."""
        return psm.joint_limit_set(self.psm_joint_limits)

    def validate(self) -> "SutureScenario":
        """Raises ValueError naming the first bad field; returns self."""
        if self.experiment not in (1, 2, 3):
            raise ValueError(f"experiment must be 1, 2 or 3; got {self.experiment!r}")
        try:
            scene = self.resolved_scene().validate()
        except ValueError as err:
            raise ValueError(f"scene: {err}") from err
        h = _positive(self.plant_time_step, "plant_time_step")
        for name in ("teleop_period", "guidance_period"):
            p = _positive(getattr(self, name), name)
            _multiple_of(p, h, name)
        self.tracker.validate()
        _multiple_of(self.tracker.period, h, "tracker.period")

        def integer_at_least(value, name: str, low: int) -> None:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")

        def vector(value, name: str, size: int, low: float | None = None, strict: bool = False) -> None:
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as err:
                raise ValueError(f"{name} must be a list of {size} numbers; got {value!r}") from err
            if arr.shape != (size,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be a list of {size} finite numbers; got {value!r}")
            if low is not None and np.any(arr <= low if strict else arr < low):
                raise ValueError(f"{name} must be {'>' if strict else '>='} {low:g} in every entry; got {value!r}")

        vector(self.reach_start_offset, "reach_start_offset", 3)
        if self.start_grasped and scene.grasp is None:
            raise ValueError("start_grasped needs scene.grasp (the grasp the stitch runs with)")
        op = self.operator
        check_grasp(op.intended_grasp, "operator.intended_grasp")
        for name in ("reach_duration",):
            _positive(getattr(op, name), f"operator.{name}")
        if not 0.0 <= op.compliance <= 1.0:
            raise ValueError(f"operator.compliance must lie in [0, 1]; got {op.compliance}")
        # The hand's impedance: stiffness positive definite (diagonal > 0), damping positive semidefinite.
        vector(op.stiffness, "operator.stiffness", 2, 0.0, strict=True)  # [N/m, N*m/rad]
        vector(op.damping, "operator.damping", 2, 0.0)  # [N*s/m, N*m*s/rad]
        for name in ("start_time", "tremor_amplitude"):
            if not (np.isfinite(getattr(op, name)) and getattr(op, name) >= 0):
                raise ValueError(f"operator.{name} must be >= 0 and finite; got {getattr(op, name)}")
        integer_at_least(op.seed, "operator.seed", 0)
        integer_at_least(self.optimizer_iterations_per_tick, "optimizer_iterations_per_tick", 1)
        integer_at_least(self.num_samples, "num_samples", 3)
        _positive(self.lam, "lam")
        for name in ("grasp_position_tolerance", "grasp_angle_tolerance", "grasp_speed_tolerance",
                     "reach_timeout", "clik_gain", "guidance_length_scale"):
            _positive(getattr(self, name), name)
        self.wrench_limits.build()  # checked here too: nothing is built from a bad scenario
        _positive(self.guidance_max_estimate_age, "guidance_max_estimate_age")
        if not (np.isfinite(self.guidance_fade_time) and self.guidance_fade_time >= 0):
            raise ValueError(f"guidance_fade_time must be >= 0 s and finite; got {self.guidance_fade_time}")
        try:
            HandDisturbance(shove=tuple(op.shove), let_go_time=op.let_go_time, oscillation=tuple(op.oscillation))
        except ValueError as err:
            raise ValueError(f"operator.{err}") from err
        if not (np.isfinite(self.settle_time) and self.settle_time >= 0):
            raise ValueError(f"settle_time must be >= 0 s and finite; got {self.settle_time}")
        if self.clik_gain * self.teleop_period >= 2:
            raise ValueError(f"clik_gain * teleop_period must be < 2 for a stable CLIK; got {self.clik_gain}")
        # --- the PSM joint-limit set and the stitch timing (issue 11) ---
        self.joint_limits()  # ValueError naming psm_joint_limits and the allowed sets
        if self.stitch_timing not in STITCH_TIMINGS:
            raise ValueError(f"stitch_timing must be one of {', '.join(map(repr, STITCH_TIMINGS))}; "
                             f"got {self.stitch_timing!r}")
        return self


def _positive(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a number; got {value!r}") from err
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be > 0; got {value!r}")
    return x


def _multiple_of(value: float, step: float, name: str) -> None:
    k = value / step
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"{name} ({value} s) must be a whole multiple of plant_time_step ({step} s)")


def load_scenario(text: str, overrides: str | None = None) -> SutureScenario:
    """A scenario from YAML text, with an optional second YAML string of overrides.

    Both texts are checked field by field (:mod:`drake_suture.config_check`) before
    Drake reads them, and the result is validated: nothing is built or simulated
    from a bad scenario.

    Raises:
      ValueError: naming the first bad field — wrong type, unknown, missing (a
        ``stitch`` needs ``p_i``, ``p_e`` and ``c``; a ``scene`` needs its ``stitch``)
        or out of range.
    """
    from drake_suture.config_check import REQUIRED_IN_SCENARIO, REQUIRED_IN_SCENARIO_OVERRIDES, check_yaml

    try:
        check_yaml(text, SutureScenario, "scenario", REQUIRED_IN_SCENARIO)
        scenario = yaml_load_typed(schema=SutureScenario, data=text)
    except (RuntimeError, ValueError, TypeError) as err:
        raise ValueError(f"invalid scenario YAML: {err}") from err
    if overrides:
        try:
            # A scene in the overrides edits the scenario's scene if it has one, else replaces the preset's.
            check_yaml(overrides, SutureScenario, "scenario",
                       REQUIRED_IN_SCENARIO if scenario.scene is None else REQUIRED_IN_SCENARIO_OVERRIDES)
            scenario = yaml_load_typed(schema=SutureScenario, data=overrides, defaults=scenario)
        except (RuntimeError, ValueError, TypeError) as err:
            raise ValueError(f"invalid scenario overrides YAML: {err}") from err
    return scenario.validate()


def scenario_preset(k: int, overrides: str | None = None) -> SutureScenario:
    """The shipped scenario of experiment ``k``."""
    if k not in (1, 2, 3):
        raise ValueError(f"experiment number must be 1, 2 or 3; got {k!r}")
    text = resources.files("drake_suture").joinpath(f"presets/scenario_exp{k}.yaml").read_text()
    return load_scenario(text, overrides)


def needle_rest_pose(scene: Scene) -> RigidTransform:
    """Where the needle lies before the grasp: its stitch-start pose (tip at p_i)."""
    return RigidTransform(scene.stitch_geometry().needle_pose(0.0))


def scene_mapping(scene: Scene, intended_grasp, reach_start_offset) -> MappingParameters:
    """Eq. 18's ``R_c``, ``x_c`` calibrated so that the MTM home handle pose maps to the
    reach's start: the intended grasp's F_e moved by ``reach_start_offset`` (in F_e)."""
    X_WE = needle_rest_pose(scene).GetAsMatrix4() @ _grasp_matrix(scene, intended_grasp)
    p_start = X_WE[:3, 3] + X_WE[:3, :3] @ np.asarray(reach_start_offset, dtype=float)
    X_m = mtm_handle_pose(MTM_HOME, X_W_MTM)
    R_c = X_m[:3, :3] @ X_WE[:3, :3].T
    return MappingParameters(R_c=R_c, x_c=X_m[:3, 3] - R_c @ p_start)


def operator_target(scene: Scene, intended_grasp, mapping=None) -> RigidTransform:
    """The MTM handle pose that puts the gripper at the operator's intended grasp."""
    X_WE = needle_rest_pose(scene).GetAsMatrix4() @ _grasp_matrix(scene, intended_grasp)
    return RigidTransform(inverse_map(X_WE, mapping or default_mapping()))


def _grasp_matrix(scene: Scene, z) -> np.ndarray:
    from drake_suture.needle import grasp_transform

    return grasp_transform(z, scene.radius)


def MakeSutureDiagram(scenario: SutureScenario, meshcat=None) -> Diagram:
    """Builds the whole system of the paper as one Drake diagram (see the module docstring).

    Exported outputs: ``psm_state``, ``mtm_state``, ``psm_command``, ``grasp``, ``cost``,
    ``rendered_wrench``, ``applied_wrench``, ``needle_tip_position``, ``needle_tip_desired``,
    ``gripper_position``, ``stitch_saturated``, ``teleop_saturated``, ``stitch_active``,
    ``tov_manipulability``, ``stitch_duration``, ``estimate_age``, ``guiding``, ``optimizer_iterations``,
    ``optimizer_status``, ``human_wrench_estimate``.
    """
    scenario.validate()
    scene = scenario.resolved_scene()
    limits = scenario.joint_limits()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(scenario.plant_time_step), builder)
    psm_instance = add_psm(plant, scene.X_W_RCM, limits=limits)
    mtm_instance = add_mtm(plant, X_W_MTM)
    needle = add_needle(plant, psm_instance, scene.radius, needle_rest_pose(scene))
    plant.Finalize()

    def add(name, system):
        return builder.AddNamedSystem(name, system)

    # The controllers' model of the MTM: the same model file in a plant of its own (7 DoF:
    # its M, C, g, J cost a fraction of the full plant's), as Drake's controllers do.
    control_plant = MultibodyPlant(0.0)
    control_mtm = add_mtm(control_plant, X_W_MTM)
    control_plant.Finalize()

    # PSM: PD on the plant + gravity feedforward; command from the follower or the stitch.
    psm_gravity = add("psm_gravity", GravityCompensation(plant, psm_instance))
    builder.Connect(plant.get_state_output_port(psm_instance), psm_gravity.get_input_port())
    builder.Connect(psm_gravity.get_output_port(), plant.get_actuation_input_port(psm_instance))
    mapping_params = scene_mapping(scene, scenario.operator.intended_grasp, scenario.reach_start_offset)
    probe_follower = PsmFollower(scene, mapping_params, X_W_Mtm=X_W_MTM)
    X_0T_home, _ = probe_follower.tool_tip_target(MTM_HOME, np.zeros(7))
    q_reach_start = limits.clip(psm.inverse_kinematics(X_0T_home))
    follower = add("psm_follower", PsmFollower(scene, mapping_params, q_initial=q_reach_start,
                                               period=scenario.teleop_period, X_W_Mtm=X_W_MTM, limits=limits))
    executor = add("stitch_executor", StitchExecutor(scene, period=scenario.teleop_period, gain=scenario.clik_gain,
                                                     limits=limits, timing=scenario.stitch_timing))
    switch = add("psm_command", PsmCommandSwitch())
    builder.Connect(plant.get_state_output_port(mtm_instance), follower.GetInputPort("mtm_state"))
    builder.Connect(follower.GetOutputPort("psm_desired_state"), switch.GetInputPort("teleop_command"))
    builder.Connect(executor.GetOutputPort("psm_desired_state"), switch.GetInputPort("stitch_command"))
    builder.Connect(executor.GetOutputPort("active"), switch.GetInputPort("stitch_active"))
    builder.Connect(executor.GetOutputPort("active"), follower.GetInputPort("hold"))
    builder.Connect(switch.get_output_port(), plant.get_desired_state_input_port(psm_instance))

    # Guidance: tracker → optimizer → mapping → gate → impedance controller.
    tracker = add("needle_tracker", NeedleTracker(needle.body, scenario.tracker, needle_rest_pose(scene),
                                                  radius=scene.radius))
    builder.Connect(plant.get_body_poses_output_port(), tracker.GetInputPort("body_poses"))
    pose_filter = add("needle_pose_filter", NeedlePoseFilter(needle_rest_pose(scene), period=scenario.guidance_period))
    builder.Connect(tracker.GetOutputPort("needle_pose_estimate"), pose_filter.GetInputPort("needle_pose"))
    builder.Connect(tracker.GetOutputPort("estimate_age"), pose_filter.GetInputPort("estimate_age"))
    builder.Connect(executor.GetOutputPort("active"), pose_filter.GetInputPort("stitch_active"))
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
    builder.Connect(plant.get_state_output_port(mtm_instance), gate.GetInputPort("mtm_state"))
    builder.Connect(optimizer.GetOutputPort("valid"), gate.GetInputPort("valid"))
    builder.Connect(executor.GetOutputPort("active"), gate.GetInputPort("stitch_active"))
    L2 = scenario.guidance_length_scale**2
    gains = ImpedanceGains(M_d=[1.5] * 3 + [1.5 * L2] * 3, K_p=[100.0] * 3 + [100.0 * L2] * 3,
                           K_d=[20.0] * 3 + [20.0 * L2] * 3)
    controller = add("mtm_controller", MtmImpedanceController(control_plant, control_mtm, gains=gains,
                                                              period=scenario.guidance_period,
                                                              limits=scenario.wrench_limits.build()))
    builder.Connect(plant.get_state_output_port(mtm_instance), controller.GetInputPort("mtm_state"))
    builder.Connect(gate.GetOutputPort("handle_pose_command"), controller.GetInputPort("handle_pose_desired"))
    builder.Connect(controller.GetOutputPort("mtm_torque"), plant.get_actuation_input_port(mtm_instance))

    # The simulated surgeon pushes the MTM handle.
    op = scenario.operator
    X_W_handle_home = RigidTransform(mtm_handle_pose(MTM_HOME, X_W_MTM))
    human = add("human_operator", HumanOperator(
        plant, mtm_instance, operator_target(scene, op.intended_grasp, mapping_params),
        stiffness=op.stiffness, damping=op.damping, reach_duration=op.reach_duration,
        compliance=op.compliance, start_time=op.start_time, start_pose=X_W_handle_home,
        tremor_amplitude=op.tremor_amplitude, seed=op.seed,
        disturbance=HandDisturbance(shove=tuple(op.shove), let_go_time=op.let_go_time,
                                    oscillation=tuple(op.oscillation))))
    builder.Connect(plant.get_state_output_port(mtm_instance), human.GetInputPort("mtm_state"))
    builder.Connect(human.GetOutputPort("applied_spatial_force"), plant.get_applied_spatial_force_input_port())
    if scenario.use_force_observer:
        observer = add("force_observer", ForceObserver(control_plant, control_mtm, period=scenario.plant_time_step))
        builder.Connect(plant.get_state_output_port(mtm_instance), observer.GetInputPort("mtm_state"))
        builder.Connect(controller.GetOutputPort("mtm_torque"), observer.GetInputPort("mtm_torque"))
        builder.Connect(observer.GetOutputPort("human_wrench_estimate"), controller.GetInputPort("human_wrench"))
        wrench_estimate = observer.GetOutputPort("human_wrench_estimate")
    else:
        builder.Connect(human.GetOutputPort("applied_wrench"), controller.GetInputPort("human_wrench"))
        wrench_estimate = human.GetOutputPort("applied_wrench")

    probe = add("probe", PlantProbe(plant, needle.body, scene.radius, plant.GetFrameByName("gripper", psm_instance)))
    builder.Connect(plant.get_body_poses_output_port(), probe.GetInputPort("body_poses"))

    exports = {
        "psm_state": plant.get_state_output_port(psm_instance),
        "mtm_state": plant.get_state_output_port(mtm_instance),
        "psm_command": switch.get_output_port(),
        "grasp": optimizer.GetOutputPort("grasp"),
        "cost": optimizer.GetOutputPort("cost"),
        "optimizer_iterations": optimizer.GetOutputPort("iterations"),
        "optimizer_status": optimizer.GetOutputPort("status"),
        "grasp_valid": optimizer.GetOutputPort("valid"),
        "rendered_wrench": controller.GetOutputPort("rendered_wrench"),
        "applied_wrench": human.GetOutputPort("applied_wrench"),
        "human_wrench_estimate": wrench_estimate,
        "needle_tip_position": probe.GetOutputPort("needle_tip_position"),
        "gripper_position": probe.GetOutputPort("gripper_position"),
        "needle_tip_desired": executor.GetOutputPort("needle_tip_desired"),
        "stitch_saturated": executor.GetOutputPort("saturated"),
        "stitch_active": executor.GetOutputPort("active"),
        "stitching": executor.GetOutputPort("stitching"),
        "stitch_progress": executor.GetOutputPort("stitch_progress"),
        "tov_manipulability": executor.GetOutputPort("tov_manipulability"),
        "stitch_duration": executor.GetOutputPort("stitch_duration"),
        "teleop_saturated": follower.GetOutputPort("saturated"),
        "estimate_age": pose_filter.GetOutputPort("estimate_age"),
        "estimate_rejected": pose_filter.GetOutputPort("rejecting"),
        "controller_input_fault": controller.GetOutputPort("input_fault"),
        "mtm_torque": controller.GetOutputPort("mtm_torque"),
        "guiding": gate.GetOutputPort("guiding"),
        "query_object": scene_graph.get_query_output_port(),
    }
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        visualizer.set_name("meshcat_visualizer")
        # frame the suture: the needle centre from 0.6 m away, above and to the side
        centre = np.asarray(scene.stitch.c, float)
        meshcat.SetCameraPose(camera_in_world=centre + [0.35, -0.4, 0.3], target_in_world=centre)
    diagram = builder.Build()
    diagram.set_name("drake_suture")
    return diagram


__all__ = ["SutureScenario", "OperatorConfig", "MakeSutureDiagram", "load_scenario", "scenario_preset",
           "needle_rest_pose", "operator_target", "psm"]
