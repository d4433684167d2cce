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
import types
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


def _message(ros_type: str, **fields):
    """The IDL struct of the ROS 2 message ``ros_type`` (``pkg/msg/Type``) with ``fields`` in the
    order of its ``.msg`` file: name → type (a cyclonedds primitive, ``str``, ``bool``, a
    ``sequence[...]`` or another message class), or ``(type, default)``. Defaults are ROS 2's: zero,
    empty, or the nested message's own."""
    annotations, defaults = {}, {}
    for name, kind in fields.items():
        kind, default = kind if isinstance(kind, tuple) else (kind, None)
        annotations[name] = kind
        if default is not None:
            defaults[name] = default
        elif isinstance(kind, type) and issubclass(kind, IdlStruct):
            defaults[name] = field(default_factory=kind)
        elif kind in (str, bool):
            defaults[name] = kind()
        elif getattr(kind, "__metadata__", None) and not isinstance(kind.__metadata__[0], str):
            defaults[name] = field(default_factory=list)  # a sequence
        else:  # a number
            defaults[name] = 0.0 if kind.__metadata__[0].startswith("float") else 0
    name = ros_type.split("/")[-1]

    def body(namespace):
        namespace.update(defaults, __annotations__=annotations, __module__=__name__, __qualname__=name)

    return dataclass(types.new_class(name, (IdlStruct,), {"typename": _name(ros_type)}, body))


Header = _message("std_msgs/msg/Header", stamp=Time, frame_id=str)
Bool = _message("std_msgs/msg/Bool", data=bool)
Point = _message("geometry_msgs/msg/Point", x=float64, y=float64, z=float64)
Quaternion = _message("geometry_msgs/msg/Quaternion", x=float64, y=float64, z=float64, w=(float64, 1.0))
Vector3 = _message("geometry_msgs/msg/Vector3", x=float64, y=float64, z=float64)
Pose = _message("geometry_msgs/msg/Pose", position=Point, orientation=Quaternion)
PoseStamped = _message("geometry_msgs/msg/PoseStamped", header=Header, pose=Pose)
Twist = _message("geometry_msgs/msg/Twist", linear=Vector3, angular=Vector3)
TwistStamped = _message("geometry_msgs/msg/TwistStamped", header=Header, twist=Twist)
Wrench = _message("geometry_msgs/msg/Wrench", force=Vector3, torque=Vector3)
WrenchStamped = _message("geometry_msgs/msg/WrenchStamped", header=Header, wrench=Wrench)
JointState = _message("sensor_msgs/msg/JointState", header=Header, name=sequence[str], position=sequence[float64],
                      velocity=sequence[float64], effort=sequence[float64])
Joy = _message("sensor_msgs/msg/Joy", header=Header, axes=sequence[float32], buttons=sequence[int32])
OperatingState = _message("crtk_msgs/msg/OperatingState", header=Header, state=str, is_homed=bool, is_busy=bool)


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
