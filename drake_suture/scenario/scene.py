"""The scene: where the PSM stands, the needle, the stitch.

A :class:`Scene` is a plain dataclass (YAML via Drake's ``yaml_load_typed``), part
of a scenario. The three experiments of the paper (SPEC §6) are the shipped
scenarios ``exp1``, ``exp2``, ``exp3`` (``scenarios.yaml``):
``LoadScenario(scenario_name="exp3").scene`` is experiment 3's scene.

The scene chosen for all three experiments (the paper does not give its own):
the RCM at ``[-0.024, 0.085, -0.104]`` m — 16.5 cm from the experiment-1 stitch
plane (y = −0.08) along +y_W, 9.5 cm from experiment 2's, level with the needle
centre and 5.4 cm short of it along x — with its frame at roll-pitch-yaw
``[62.6, 47.5, 196.8]`` deg, so that the un-deflected shaft points across the
stitch planes and the needle's half turn about y_W falls mostly on the roll
joint (joint 4). It was found by a search over RCM poses scored on the three
experiments (see docs/experiments.md): with it the experiment-1 grasp ``z = [0.15, 0]``
drives joint 4 past +180° at the end of the stitch, the optimum of experiment 3
keeps every joint at least 6.5 % of its range from a limit, and experiment 2's
stitch (7 cm closer along y, i.e. along the shaft) passes near the outer
pitch's singularity ``q2 → 90°`` (the shaft along the yaw axis), where the
outer yaw's speed peaks.
"""


import dataclasses
import typing
from importlib import resources
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw

from drake_suture.kinematics import psm
from drake_suture._checks import number_in, numbers, numbers_in
from drake_suture.scenario.fields import check_instance
from drake_suture.kinematics.psm import GRIPPER_DEPTH
from drake_suture.kinematics.needle import Stitch, check_grasp


#: Bounds of a scene's fields (see :class:`Scene`): coordinates [m], needle radius [m], stitch duration [s].
MAX_COORDINATE = 2.0
MIN_RADIUS, MAX_RADIUS = 0.001, 0.5
MIN_STITCH_DURATION, MAX_STITCH_DURATION = 0.05, 30.0


@dataclasses.dataclass
class StitchPoints:
    """Insertion point, exit point and needle centre of a stitch, world frame [m]."""

    p_i: list[float] = dataclasses.field(default_factory=lambda: [-0.08, -0.08, -0.106])
    p_e: list[float] = dataclasses.field(default_factory=lambda: [0.14, -0.08, -0.106])
    c: list[float] = dataclasses.field(default_factory=lambda: [0.03, -0.08, -0.105])


@dataclasses.dataclass
class Scene:
    """Everything the grasp cost and the simulations need to know about the task.

    Attributes:
      rcm_position: position of the PSM's RCM (DH frame 0) in the world [m].
      rcm_rpy_deg: orientation of the RCM frame in the world, roll-pitch-yaw [deg]
        (``R = Rz(yaw) Ry(pitch) Rx(roll)``, Drake's convention).
      stitch: the stitch's three points.
      needle_radius: needle radius [m]; ``None`` takes ``|p_i − c|``. When given it
        must agree with the stitch to 0.5 mm.
      grasp: the grasp ``[n, α]`` the stitch is executed with (experiments 1, 2);
        ``None`` when the grasp is to be optimized (experiment 3).
      z0: start of the grasp optimization ``[n, α]``.
      gripper_depth: distance of the gripper frame F_e from the tool tip along the
        jaws, where the needle is held [m], in [0, jaw length].
      stitch_duration: time the stitch takes [s].
      needle_pose: where the needle lies before the grasp, ``X_WN`` (a Drake
        ``schema.Transform``: ``translation`` [m], ``rotation`` e.g. ``!Rpy {deg: [..]}``,
        in the world); ``None`` (the default) is the stitch's start pose (tip at
        ``p_i``, :meth:`needle_rest_pose`). The reach and the grasp happen there; after
        the grasp the PSM carries the needle to the stitch's start.

    Bounds (:meth:`validate`; why: the table in :mod:`drake_suture.scenario`):
    ``rcm_position`` and the stitch points within 2 m of the world origin in every
    coordinate (the operating table; a stitch out of the PSM's reach is still a
    legal, failing experiment); ``rcm_rpy_deg`` in [-360, 360];
    the needle radius (``|p_i − c|``, or ``needle_radius``) in [0.001, 0.5] m;
    ``gripper_depth`` in [0, jaw length 0.0102] m; ``stitch_duration`` in
    [0.05, 30] s — at least 50 CLIK steps of 1 ms, so a too-fast stitch (0.1 s:
    the joints at 3–5× their speed limits) still runs and fails honestly, and at
    most 30 s, which keeps a run within the scenario's 60 s of simulated time;
    ``needle_pose`` deterministic (no random rotation or translation), in the world
    frame, its translation within 2 m of the origin in every coordinate.
    """

    rcm_position: list[float] = dataclasses.field(default_factory=lambda: [-0.024, 0.085, -0.104])
    rcm_rpy_deg: list[float] = dataclasses.field(default_factory=lambda: [62.6, 47.5, 196.8])
    stitch: StitchPoints = dataclasses.field(default_factory=StitchPoints)
    needle_radius: typing.Optional[float] = None
    grasp: typing.Optional[list[float]] = None
    z0: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    gripper_depth: float = GRIPPER_DEPTH
    stitch_duration: float = 1.0
    needle_pose: typing.Optional[Transform] = None

    def __post_init__(self):
        self.validate()

    # Drake's schema.Transform does not pickle; a scene does (the study ships scenarios to Ray
    # workers): the needle pose travels as its YAML, which round-trips exactly.
    def __getstate__(self):
        state = dict(self.__dict__)
        if self.needle_pose is not None:
            state["needle_pose"] = ("schema.Transform YAML", yaml_dump_typed(self.needle_pose))
        return state

    def __setstate__(self, state):
        pose = state.get("needle_pose")
        if isinstance(pose, tuple) and pose[0] == "schema.Transform YAML":
            state = {**state, "needle_pose": yaml_load_typed(schema=Transform, data=pose[1])}
        self.__dict__.update(state)

    # --- validation ------------------------------------------------------------------
    def validate(self) -> "Scene":
        """Raises ValueError naming the first bad field; returns self."""
        check_instance(self)
        numbers_in(self.rcm_position, "rcm_position", 3, -MAX_COORDINATE, MAX_COORDINATE, "m")
        numbers_in(self.rcm_rpy_deg, "rcm_rpy_deg", 3, -360.0, 360.0, "deg")
        for field in ("p_i", "p_e", "c"):
            numbers_in(getattr(self.stitch, field), f"stitch.{field}", 3, -MAX_COORDINATE, MAX_COORDINATE, "m")
        stitch = self.stitch_geometry()  # raises on coincident / collinear points
        number_in(stitch.radius, "the stitch's needle radius |p_i - c|", MIN_RADIUS, MAX_RADIUS, "m")
        if self.needle_radius is not None:
            r = number_in(self.needle_radius, "needle_radius", 0.0, MAX_RADIUS, "m", low_open=True)
            if abs(r - stitch.radius) > 5e-4:
                raise ValueError(
                    f"needle_radius = {r} m disagrees with the stitch (|p_i - c| = {stitch.radius:.6f} m) "
                    "by more than 0.5 mm"
                )
        if self.grasp is not None:
            check_grasp(numbers(self.grasp, "grasp", 2), "grasp")
        check_grasp(numbers(self.z0, "z0", 2), "z0")
        number_in(self.gripper_depth, "gripper_depth", 0.0, psm.JAW_LENGTH, "m")
        number_in(self.stitch_duration, "stitch_duration", MIN_STITCH_DURATION, MAX_STITCH_DURATION, "s")
        if self.needle_pose is not None:
            check_needle_pose(self.needle_pose)
        return self

    def needle_rest_pose(self) -> RigidTransform:
        """Where the needle lies before the grasp: ``needle_pose``, or (None) the stitch's
        start pose (tip at ``p_i``)."""
        if self.needle_pose is None:
            return RigidTransform(self.stitch_geometry().needle_pose(0.0))
        return self.needle_pose.GetDeterministicValue()

    def needle_pose_record(self) -> dict:
        """The needle's rest pose for the summary: ``{"translation": [m], "rpy_deg": [deg],
        "default": True when it is the stitch's start pose}``."""
        X = self.needle_rest_pose()
        return {"translation": X.translation().tolist(),
                "rpy_deg": np.rad2deg(RollPitchYaw(X.rotation()).vector()).tolist(),
                "default": self.needle_pose is None}

    # --- derived geometry --------------------------------------------------------------
    def stitch_geometry(self) -> Stitch:
        """The :class:`~drake_suture.kinematics.needle.Stitch` of this scene."""
        return Stitch.from_points(self.stitch.p_i, self.stitch.p_e, self.stitch.c)

    @property
    def radius(self) -> float:
        """Needle radius [m]."""
        return float(self.needle_radius) if self.needle_radius is not None else self.stitch_geometry().radius

    @property
    def X_W_RCM(self) -> RigidTransform:
        """Pose of the RCM frame (PSM DH frame 0) in the world."""
        return RigidTransform(RollPitchYaw(np.deg2rad(self.rcm_rpy_deg)), np.asarray(self.rcm_position, float))

    @property
    def X_TE(self) -> np.ndarray:
        """Pose (4×4) of the gripper frame F_e in the dVRK tool-tip frame T."""
        return self.tool().X_TE

    def tool(self) -> psm.ToolGeometry:
        """The chain world → RCM → tool tip → F_e of this scene (its RCM pose and ``gripper_depth``)."""
        return psm.ToolGeometry.at_depth(self.X_W_RCM, self.gripper_depth)

    def tool_tip_pose_in_rcm(self, X_WE: np.ndarray) -> np.ndarray:
        """Tool-tip poses ``X_0T`` (RCM frame) that put F_e at world poses ``X_WE`` (..., 4, 4)."""
        return self.tool().tool_tip_pose(X_WE)

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)


def check_needle_pose(pose, name: str = "needle_pose") -> RigidTransform:
    """The ``RigidTransform`` of a scene's ``needle_pose`` (a ``schema.Transform``).

    Raises:
      ValueError: naming ``name``: not a ``schema.Transform``, a random (non-deterministic)
        translation or rotation, a ``base_frame`` other than the world, a non-finite value,
        or a translation coordinate outside [-2, 2] m.
    """
    if not isinstance(pose, Transform):
        raise ValueError(f"{name} must be a pydrake.common.schema.Transform (translation, rotation) or None; "
                         f"got {type(pose).__name__}")
    if pose.base_frame not in (None, "", "world"):
        raise ValueError(f"{name}.base_frame must be the world (omit it); got {pose.base_frame!r}")
    if not pose.IsDeterministic():
        raise ValueError(f"{name} must be deterministic (a fixed translation and rotation); got a random one")
    try:
        X = pose.GetDeterministicValue()
    except (RuntimeError, ValueError) as err:
        raise ValueError(f"{name}: {' '.join(str(err).split())}") from err
    M = X.GetAsMatrix4()
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite; got translation {X.translation().tolist()}")
    numbers_in(X.translation(), f"{name}.translation", 3, -MAX_COORDINATE, MAX_COORDINATE, "m")
    return X


def load_scene(source: str | Path) -> Scene:
    """Loads a :class:`Scene` from a YAML file path or YAML text.

    Raises:
      ValueError: a field of the wrong type, unknown, missing (a ``stitch`` needs all of
        ``p_i``, ``p_e`` and ``c``) or out of range; the message names it (the type
        checks: :mod:`drake_suture.scenario.fields`).
    """
    from drake_suture.scenario.fields import REQUIRED_IN_SCENE, check_yaml

    text = Path(source).read_text() if isinstance(source, Path) or str(source).endswith((".yaml", ".yml")) else source
    try:
        check_yaml(text, Scene, "scene", REQUIRED_IN_SCENE)  # names a bad field before Drake reads it
        scene = yaml_load_typed(schema=Scene, data=text)
    except (RuntimeError, ValueError, TypeError) as err:
        raise ValueError(f"invalid scene YAML ({source if isinstance(source, Path) else 'text'}): {err}") from err
    return scene.validate()
