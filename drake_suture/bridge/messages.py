"""The ROS 2 messages the bridge speaks, as Eclipse Cyclone DDS IDL types.

A ROS 2 node on ``rmw_cyclonedds_cpp`` puts a message ``pkg/msg/Type`` on the wire as the
DDS type ``pkg::msg::dds_::Type_`` (the ROS 2 IDL mapping: the ``.msg`` file's fields in
order, nested messages as nested structs, ``T[]`` as an unbounded sequence, ``string`` as an
unbounded string), serialized in XCDR1 (little-endian plain CDR). Each class below is that
struct, its fields the ``.msg`` file's, so that a ROS 2 node reads what the bridge writes and
the reverse. The definitions they follow:

- ``builtin_interfaces/msg/Time``: ros2/rcl_interfaces, ``builtin_interfaces/msg/Time.msg``
  (commit f6b3741d921ef5414125091b2ccc74b863be3c24);
- ``std_msgs/msg/Header``, ``std_msgs/msg/Bool``, ``geometry_msgs/msg/{Point, Quaternion,
  Vector3, Pose, PoseStamped, Twist, TwistStamped, Wrench, WrenchStamped}``,
  ``sensor_msgs/msg/{JointState, Joy}``: ros2/common_interfaces (commit
  c0c0bc57f958eb54a142446f0c2a475754367eee);
- ``crtk_msgs/msg/OperatingState``: collaborative-robotics/crtk_msgs 1.3.0,
  ``msg/OperatingState.msg`` (commit 14b04fc).

``tests/bridge/test_messages.py`` checks every name and field against those files and the
bytes against an independent ROS 2 CDR serializer.
"""

# (no ``from __future__ import annotations``: cyclonedds reads the field types at run time)

import math
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, float64, int32, sequence, uint32


def _name(ros_type: str) -> str:
    """The DDS type name of a ROS 2 message type ``pkg/msg/Type``: ``pkg::msg::dds_::Type_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@dataclass
class Time(IdlStruct, typename=_name("builtin_interfaces/msg/Time")):
    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def of_seconds(cls, t: float) -> "Time":
        """The stamp of ``t`` seconds (``t >= 0``), nanoseconds rounded."""
        ns = int(round(float(t) * 1e9))
        return cls(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass
class Header(IdlStruct, typename=_name("std_msgs/msg/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Bool(IdlStruct, typename=_name("std_msgs/msg/Bool")):
    data: bool = False


@dataclass
class Point(IdlStruct, typename=_name("geometry_msgs/msg/Point")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=_name("geometry_msgs/msg/Quaternion")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Vector3(IdlStruct, typename=_name("geometry_msgs/msg/Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Pose(IdlStruct, typename=_name("geometry_msgs/msg/Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename=_name("geometry_msgs/msg/PoseStamped")):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Twist(IdlStruct, typename=_name("geometry_msgs/msg/Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename=_name("geometry_msgs/msg/TwistStamped")):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class Wrench(IdlStruct, typename=_name("geometry_msgs/msg/Wrench")):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename=_name("geometry_msgs/msg/WrenchStamped")):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
class JointState(IdlStruct, typename=_name("sensor_msgs/msg/JointState")):
    header: Header = field(default_factory=Header)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


@dataclass
class Joy(IdlStruct, typename=_name("sensor_msgs/msg/Joy")):
    header: Header = field(default_factory=Header)
    axes: sequence[float32] = field(default_factory=list)
    buttons: sequence[int32] = field(default_factory=list)


@dataclass
class OperatingState(IdlStruct, typename=_name("crtk_msgs/msg/OperatingState")):
    header: Header = field(default_factory=Header)
    state: str = ""
    is_homed: bool = False
    is_busy: bool = False


#: Every message type of the module by its ROS 2 name.
TYPES = {cls.__idl_typename__.replace("::dds_::", "/").replace("::", "/")[:-1]: cls for cls in (
    Time, Header, Bool, Point, Quaternion, Vector3, Pose, PoseStamped, Twist, TwistStamped, Wrench, WrenchStamped,
    JointState, Joy, OperatingState)}


def header(t: float, frame_id: str = "") -> Header:
    """A header stamped ``t`` seconds (the simulated time)."""
    return Header(stamp=Time.of_seconds(t), frame_id=frame_id)


def pose_matrix(pose: Pose):
    """The 4×4 homogeneous matrix of a ``Pose`` (its quaternion normalized); None when a number
    in it is not finite or the quaternion is (near) zero."""
    import numpy as np
    from pydrake.common.eigen_geometry import Quaternion as DrakeQuaternion

    p, q = pose.position, pose.orientation
    values = [p.x, p.y, p.z, q.w, q.x, q.y, q.z]
    if not all(math.isfinite(v) for v in values):
        return None
    n = math.sqrt(sum(v * v for v in values[3:]))
    if n < 1e-6:
        return None
    X = np.eye(4)
    X[:3, :3] = DrakeQuaternion(np.array(values[3:]) / n).rotation()
    X[:3, 3] = values[:3]
    return X


def pose_of_matrix(X) -> Pose:
    """The ``Pose`` of a 4×4 homogeneous matrix."""
    from pydrake.math import RotationMatrix

    q = RotationMatrix(X[:3, :3]).ToQuaternion()
    return Pose(position=Point(*(float(v) for v in X[:3, 3])),
                orientation=Quaternion(x=float(q.x()), y=float(q.y()), z=float(q.z()), w=float(q.w())))


__all__ = ["Bool", "Header", "JointState", "Joy", "OperatingState", "Point", "Pose", "PoseStamped", "Quaternion",
           "TYPES", "Time", "Twist", "TwistStamped", "Vector3", "Wrench", "WrenchStamped", "header", "pose_matrix",
           "pose_of_matrix"]
