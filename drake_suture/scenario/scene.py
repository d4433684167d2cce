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
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw

from drake_suture.kinematics import psm
from drake_suture._checks import number_in, numbers, numbers_in
from drake_suture.scenario.bounds import Bound, check_bounds, contents, entry
from drake_suture.scenario.fields import check_instance
from drake_suture.kinematics.psm import GRIPPER_DEPTH
from drake_suture.kinematics.needle import Stitch, check_grasp


#: Bounds of a scene's fields (see :class:`Scene`): coordinates [m], needle radius [m], stitch duration [s].
MAX_COORDINATE = 2.0
MIN_RADIUS, MAX_RADIUS = 0.001, 0.5
MIN_STITCH_DURATION, MAX_STITCH_DURATION = 0.05, 30.0
#: A point of the scene lies on the operating table.
_ON_THE_TABLE = Bound(-MAX_COORDINATE, MAX_COORDINATE, "m", size=3,
                      why="the operating table (a stitch out of the PSM's reach still runs, and fails)")
#: A grasp lies on the needle's wire (eq. 12's box), checked by ``check_grasp``.
_GRASP_BOX = Bound(text="eq. 12's box: n in [0, 1], α in [-π/2, π/2]", why="the needle's wire from tail to tip")


@dataclasses.dataclass
class StitchPoints:
    """Insertion point, exit point and needle centre of a stitch, world frame [m]."""

    p_i: list[float] = entry(default_factory=lambda: [-0.08, -0.08, -0.106], unit="m",
                             what="the stitch's insertion point", bound=_ON_THE_TABLE)
    p_e: list[float] = entry(default_factory=lambda: [0.14, -0.08, -0.106], unit="m",
                             what="the stitch's exit point", bound=_ON_THE_TABLE)
    c: list[float] = entry(default_factory=lambda: [0.03, -0.08, -0.105], unit="m",
                           what="the needle's centre during the stitch", bound=_ON_THE_TABLE)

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

    Ranges: each field declares its own (``python -m drake_suture.scenario bounds``).
    """

    rcm_position: list[float] = entry(
        default_factory=lambda: [-0.024, 0.085, -0.104], unit="m",
        what="the PSM's remote centre of motion (DH frame 0) in the world", bound=_ON_THE_TABLE)
    rcm_rpy_deg: list[float] = entry(default_factory=lambda: [62.6, 47.5, 196.8], unit="deg",
                                     what="the RCM frame's roll-pitch-yaw in the world",
                                     bound=Bound(-360.0, 360.0, "deg", size=3, why="angles"))
    stitch: StitchPoints = dataclasses.field(default_factory=StitchPoints)
    needle_radius: typing.Optional[float] = entry(
        None, unit="m", what="the needle's radius (null: \\|p_i − c\\|)",
        bound=Bound(text="null, or (0, 0.5] m within 0.5 mm of |p_i − c|, itself in [0.001, 0.5] m",
                    why="a needle, not a point or a hoop"))
    grasp: typing.Optional[list[float]] = entry(None, unit="[1, rad]",
                                                what="the grasp `[n, α]` a grasped start holds (null: optimized)",
                                                bound=_GRASP_BOX)
    z0: list[float] = entry(default_factory=lambda: [0.0, 0.0], unit="[1, rad]",
                            what="the grasp optimizer's start `[n, α]`", bound=_GRASP_BOX)
    gripper_depth: float = entry(GRIPPER_DEPTH, unit="m", what="where the jaws hold the needle, from the tool tip",
                                 bound=Bound(0.0, psm.JAW_LENGTH, "m", why="on the jaws"))
    stitch_duration: float = entry(1.0, unit="s", what="the stitch's duration (`fixed` timing)", bound=Bound(
        MIN_STITCH_DURATION, MAX_STITCH_DURATION, "s",
        why="≥ 50 CLIK steps of 1 ms; 0.1 s is a legal too-fast stitch (joints at 3–5× their limits, the tip off "
            "the path) that fails honestly; a real throw takes 2–10 s"))
    needle_pose: typing.Optional[Transform] = entry(
        None, unit="m, deg", what="where the needle lies (`translation`, `rotation`; null: the stitch's start)",
        bound=Bound(text="null, or a deterministic world pose, translation each in [-2, 2] m",
                    why="where the needle lies; a pose out of the PSM's reach is legal and ends at once in no_grasp"))

    def __post_init__(self):
        self.validate()

    # Drake's schema.Transform does not pickle; a scene does (the study ships scenarios to Ray
    # workers): the needle pose travels as its YAML, which round-trips exactly.
    def __getstate__(self):
        state = {k: v for k, v in self.__dict__.items() if not k.startswith("_")}  # (not the memos)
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
        """Raises ValueError naming the first bad field; returns self. Checked once for its
        contents (again only once changed; see :meth:`SutureScenario.validate`)."""
        validated = contents(self)
        if self.__dict__.get("_validated") == validated:
            return self
        check_instance(self)
        check_bounds(self)
        check_bounds(self.stitch, "stitch.")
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
        if self.needle_pose is not None:
            check_needle_pose(self.needle_pose)
        self.__dict__["_validated"] = validated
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
        """The :class:`~drake_suture.kinematics.needle.Stitch` of this scene (built once for the
        stitch's points, and again only when they change)."""
        points = (tuple(self.stitch.p_i), tuple(self.stitch.p_e), tuple(self.stitch.c))
        cached = self.__dict__.get("_stitch")
        if cached is None or cached[0] != points:
            stitch = Stitch.from_points(*points)  # (its arrays its own, not the fields')
            for array in (stitch.p_i, stitch.p_e, stitch.c, stitch.R_WN0):
                array.setflags(write=False)  # (shared by every caller: read-only)
            cached = (points, stitch)
            self.__dict__["_stitch"] = cached
        return cached[1]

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
