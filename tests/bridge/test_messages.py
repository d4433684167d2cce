"""The bridge's message types against ROS 2's own definitions: every type's DDS name, every
field's name, order and type as the ``.msg`` files give them, and the bytes on the wire
against an independent ROS 2 CDR serializer (mcap_ros2's, built from the same ``.msg`` text)."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")

import typing


from drake_suture.bridge import messages as m

# The .msg files, comments dropped (sources: the module docstring of drake_suture.bridge.messages):
# ros2/rcl_interfaces f6b3741d921ef5414125091b2ccc74b863be3c24 (builtin_interfaces),
# ros2/common_interfaces c0c0bc57f958eb54a142446f0c2a475754367eee (std_msgs, geometry_msgs, sensor_msgs),
# collaborative-robotics/crtk_msgs 14b04fc, 1.3.0 (crtk_msgs).
MSG = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/msg/Bool": "bool data",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\nPose pose",
    "geometry_msgs/msg/Twist": "Vector3  linear\nVector3  angular",
    "geometry_msgs/msg/TwistStamped": "std_msgs/Header header\nTwist twist",
    "geometry_msgs/msg/Wrench": "Vector3  force\nVector3  torque",
    "geometry_msgs/msg/WrenchStamped": "std_msgs/Header header\nWrench wrench",
    "sensor_msgs/msg/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                                   "float64[] effort"),
    "sensor_msgs/msg/Joy": "std_msgs/Header header\nfloat32[] axes\nint32[] buttons",
    "crtk_msgs/msg/OperatingState": "std_msgs/Header header\nstring          state\nbool            is_homed\n"
                                    "bool            is_busy",
}
PRIMITIVES = {"bool": bool, "string": str, "float64": "float64", "float32": "float32", "int32": "int32",
              "uint32": "uint32"}


def fields(ros_type: str) -> list:
    """``[(name, type, default)]`` of a .msg text; types made absolute (``pkg/msg/Type``)."""
    pkg = ros_type.split("/")[0]
    out = []
    for line in MSG[ros_type].splitlines():
        kind, name, *default = line.split()
        array = kind.endswith("[]")
        base = kind[:-2] if array else kind
        if base not in PRIMITIVES:
            base = base.replace("/", "/msg/") if "/" in base else f"{pkg}/msg/{base}"
        out.append((name, base, array, default[0] if default else None))
    return out


def annotation_of(tp) -> tuple:
    """(base, is_sequence) of a cyclonedds field annotation: a primitive's IDL name ('float64'),
    ``str`` or ``bool``, or a message class; sequences must be unbounded (ROS 2's ``T[]``)."""
    meta = getattr(tp, "__metadata__", None)
    if meta:
        x = meta[0]
        if isinstance(x, str):
            return x, False
        assert type(x).__name__ == "sequence" and x.max_length is None, tp
        return annotation_of(x.subtype)[0], True
    return tp, False


def test_every_type_is_named_as_ros2_names_it_on_dds():
    assert set(m.TYPES) == set(MSG)
    for ros_type, cls in m.TYPES.items():
        pkg, kind, name = ros_type.split("/")
        assert cls.__idl_typename__ == f"{pkg}::{kind}::dds_::{name}_"


@pytest.mark.parametrize("ros_type", sorted(MSG))
def test_fields_follow_the_msg_file(ros_type):
    cls = m.TYPES[ros_type]
    hints = typing.get_type_hints(cls, include_extras=True)
    ours = [name for name in hints if not name.startswith("_")]
    theirs = fields(ros_type)
    assert ours == [f[0] for f in theirs]  # names, in order (the CDR layout is the order)
    for name, base, array, default in theirs:
        ours_base, ours_array = annotation_of(hints[name])
        assert ours_array == array, name
        if base in PRIMITIVES:
            assert ours_base == PRIMITIVES[base], (name, ours_base)
        else:
            assert ours_base is m.TYPES[base], (name, ours_base)
        if default is not None:
            assert getattr(cls(), name) == float(default)


def _schema(ros_type: str) -> str:
    """The concatenated definition ROS 2 tools (and mcap_ros2) read: the type, then each dependency."""
    seen, order = set(), []

    def visit(t):
        for _, base, _, _ in fields(t):
            if base not in PRIMITIVES and base not in seen:
                seen.add(base)
                order.append(base)
                visit(base)

    visit(ros_type)
    parts = [MSG[ros_type]]
    for dep in order:
        pkg, _, name = dep.split("/")
        parts.append("=" * 80 + f"\nMSG: {pkg}/{name}\n" + MSG[dep])
    return "\n".join(parts)


SAMPLES = {
    "geometry_msgs/msg/WrenchStamped": m.WrenchStamped(
        header=m.Header(stamp=m.Time(sec=12, nanosec=345_000_000), frame_id="MTMR_base"),
        wrench=m.Wrench(force=m.Vector3(1.5, -2.0, 0.25), torque=m.Vector3(0.01, 0.02, -0.03))),
    "geometry_msgs/msg/PoseStamped": m.PoseStamped(
        header=m.Header(stamp=m.Time(sec=1, nanosec=5), frame_id="x"),
        pose=m.Pose(position=m.Point(0.1, 0.2, 0.3), orientation=m.Quaternion(0.0, 0.6, 0.0, 0.8))),
    "geometry_msgs/msg/TwistStamped": m.TwistStamped(
        header=m.Header(stamp=m.Time(sec=3, nanosec=7), frame_id=""),
        twist=m.Twist(linear=m.Vector3(1, 2, 3), angular=m.Vector3(-1, -2, -3))),
    "sensor_msgs/msg/JointState": m.JointState(
        header=m.Header(stamp=m.Time(sec=0, nanosec=1_000_000), frame_id=""), name=["outer_yaw", "jaw"],
        position=[0.5, -1.25], velocity=[0.0, 2.0], effort=[]),
    "sensor_msgs/msg/Joy": m.Joy(header=m.Header(stamp=m.Time(sec=9, nanosec=0), frame_id="console"),
                                 axes=[0.5, -1.0, 0.25], buttons=[1, 0, 1]),
    "crtk_msgs/msg/OperatingState": m.OperatingState(header=m.Header(stamp=m.Time(sec=2, nanosec=3)),
                                                     state="ENABLED", is_homed=True, is_busy=False),
    "std_msgs/msg/Bool": m.Bool(data=True),
}


def _as_dict(sample):
    import dataclasses

    if dataclasses.is_dataclass(sample):
        return {f.name: _as_dict(getattr(sample, f.name)) for f in dataclasses.fields(sample)}
    if isinstance(sample, list):
        return [_as_dict(v) for v in sample]
    return sample


@pytest.mark.parametrize("ros_type", sorted(SAMPLES))
def test_the_bytes_are_ros2s_cdr(ros_type):
    dynamic = pytest.importorskip("mcap_ros2._dynamic", reason="the byte check needs mcap-ros2-support (the dataset extra)")
    pkg, _, name = ros_type.split("/")
    encode = dynamic.serialize_dynamic(f"{pkg}/{name}", _schema(ros_type))[f"{pkg}/{name}"]
    sample = SAMPLES[ros_type]
    ours = sample.serialize()
    assert ours[:4] == b"\x00\x01\x00\x00"  # XCDR1, little endian: what ROS 2's rmw_cyclonedds_cpp writes
    assert ours == encode(_as_dict(sample))
    assert type(sample).deserialize(ours) == sample


def test_stamps_and_poses_convert_exactly():
    import numpy as np
    from pydrake.math import RigidTransform, RollPitchYaw

    t = m.Time.of_seconds(3.005)
    assert (t.sec, t.nanosec) == (3, 5_000_000)
    assert m.Time.of_seconds(0.0) == m.Time(0, 0)
    X = RigidTransform(RollPitchYaw(0.3, -1.2, 2.5), [0.1, -0.2, 0.3]).GetAsMatrix4()
    np.testing.assert_allclose(m.pose_matrix(m.pose_of_matrix(X)), X, atol=1e-12)
    assert m.pose_matrix(m.Pose(orientation=m.Quaternion(0, 0, 0, 0))) is None
    assert m.pose_matrix(m.Pose(position=m.Point(float("nan"), 0, 0))) is None
