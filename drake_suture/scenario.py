"""The scenario of a full run: dataclasses, validation and YAML loading.

The diagram a scenario describes is built by
:func:`drake_suture.diagram.MakeSutureDiagram` (on the station of
:func:`drake_suture.station.MakeDvrkStation`).

This module is YAML-typed: no ``from __future__ import annotations`` here.
"""

import dataclasses
import typing
from importlib import resources

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform

from drake_suture import psm
from drake_suture.grasp import DEFAULT_LAMBDA, DEFAULT_NUM_SAMPLES
from drake_suture.needle import check_grasp
from drake_suture.scene import Scene, experiment
from drake_suture.systems.human import HandDisturbance
from drake_suture.systems.mtm_impedance import WrenchLimits
from drake_suture.systems.tracker import TrackerConfig


@dataclasses.dataclass
class OperatorConfig:
    """The simulated surgeon (see :class:`~drake_suture.systems.human.HumanOperator`).

    Attributes:
      intended_grasp: the grasp ``[n, α]`` the operator would choose by eye; the hand
        reaches for the MTM pose that puts the gripper there.
      stiffness, damping: hand impedance ``[translational, rotational]``.
      reach_duration: minimum-jerk reach time [s]; start_time: when it starts [s].
      compliance: 0 ignores the force cues, 1 follows them. It applies to guided
        runs: without guidance (``guidance: false``) there are no cues to yield to,
        and the operator reaches for its own intended grasp (compliance 0).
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
        gripper there (see :func:`drake_suture.diagram.scene_mapping`).
      grasp_position_tolerance [m], grasp_angle_tolerance [rad],
      grasp_speed_tolerance [m/s]: the gripper closes when the jaws are this close to
        the needle manifold and this slow.
      reach_timeout [s]: the reach is abandoned (and the run says so) after this.
      path_tolerance [m]: the stitch is ``completed`` only if the needle tip stays
        this close to the planned path (else ``path_lost``; see :mod:`drake_suture.verdict`).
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
    path_tolerance: float = 0.002
    settle_time: float = 0.2
    clik_gain: float = 200.0
    guidance_length_scale: float = 0.1
    guidance_max_estimate_age: float = 0.25
    guidance_fade_time: float = 0.3
    wrench_limits: WrenchLimitsConfig = dataclasses.field(default_factory=WrenchLimitsConfig)
    optimizer_iterations_per_tick: int = 1
    num_samples: int = DEFAULT_NUM_SAMPLES
    lam: float = DEFAULT_LAMBDA

    def resolved_scene(self) -> Scene:
        return self.scene if self.scene is not None else experiment(self.experiment)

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
                     "reach_timeout", "clik_gain", "guidance_length_scale", "path_tolerance"):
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


__all__ = ["SutureScenario", "OperatorConfig", "WrenchLimitsConfig", "load_scenario", "scenario_preset",
           "needle_rest_pose"]
