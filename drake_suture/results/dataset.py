"""A run's logs as an MCAP file of ROS 2 messages under CRTK topic names (``--dataset``).

Every logged signal of a run (:func:`drake_suture.run.summarize`'s ``logs``) is written at its
own rate, one message per logged sample, stamped with the simulated time (``header.stamp``
and the MCAP log time; t = 0 is the epoch). The dVRK's signals go under the names its CRTK
ROS interface uses (:data:`TOPICS`): ``/PSM1/measured_js`` (sensor_msgs/JointState),
``/MTMR/measured_js``, ``/MTMR/measured_cp`` (geometry_msgs/PoseStamped, the handle's pose
from the logged joints), ``/MTMR/body/servo_cf`` (geometry_msgs/WrenchStamped: the rendered
guidance), ``/needle/measured_cp`` and ``/needle/estimate/measured_cp`` (the needle's true and
estimated poses). Every other signal is a ``std_msgs/Float64MultiArray`` on
``/suture/<name>`` (``/suture/phase`` the task's phase). The file's metadata holds the
scenario's YAML (``scenario``), the run's seeds and verdict with its whole summary (``run``)
and each signal's topic and width (``signals``), so that :func:`read_dataset` gives the
logs back exactly and ``drake-suture replay`` redraws the run's figures from them.

The file opens in Foxglove and converts to a ROS 2 bag (``ros2 bag convert``). Needs the
``dataset`` extra (``mcap``, ``mcap-ros2-support``).
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# The message definitions, with the names, fields and defaults of ROS 2's
# ros2/common_interfaces (std_msgs, sensor_msgs, geometry_msgs) and ros2/rcl_interfaces
# (builtin_interfaces), comments left out; each schema is its type's definition followed by
# those it uses, in the ``ros2msg`` layout rosbag2 writes.
_DEFINITIONS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                               "float64[] effort\n"),
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Wrench": "Vector3 force\nVector3 torque\n",
    "geometry_msgs/WrenchStamped": "std_msgs/Header header\nWrench wrench\n",
    "std_msgs/MultiArrayDimension": "string label\nuint32 size\nuint32 stride\n",
    "std_msgs/MultiArrayLayout": "MultiArrayDimension[] dim\nuint32 data_offset\n",
    "std_msgs/Float64MultiArray": "MultiArrayLayout layout\nfloat64[] data\n",
}
_USES = {
    "std_msgs/Header": ["builtin_interfaces/Time"],
    "sensor_msgs/JointState": ["std_msgs/Header", "builtin_interfaces/Time"],
    "geometry_msgs/Pose": ["geometry_msgs/Point", "geometry_msgs/Quaternion"],
    "geometry_msgs/PoseStamped": ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
                                  "geometry_msgs/Point", "geometry_msgs/Quaternion"],
    "geometry_msgs/Wrench": ["geometry_msgs/Vector3"],
    "geometry_msgs/WrenchStamped": ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench",
                                    "geometry_msgs/Vector3"],
    "std_msgs/MultiArrayLayout": ["std_msgs/MultiArrayDimension"],
    "std_msgs/Float64MultiArray": ["std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension"],
}
_SEPARATOR = "=" * 80 + "\n"


def schema_text(datatype: str) -> str:
    """The ``ros2msg`` schema of ``datatype``: its definition, then each type it uses."""
    text = _DEFINITIONS[datatype]
    for used in _USES.get(datatype, []):
        text += _SEPARATOR + f"MSG: {used}\n" + _DEFINITIONS[used]
    return text


def _joint_names(arm: str) -> list[str]:
    from drake_suture.kinematics import mtm, psm

    return list((psm if arm == "PSM1" else mtm).JOINT_NAMES)


#: Signal -> (topic, message type, how its columns fill the message). JointState: the fields its
#: columns fill in order (``position``, ``velocity``, ``effort``, one joint per column of each);
#: WrenchStamped: ``[f; τ]``; PoseStamped: ``[x, y, z, qw, qx, qy, qz]``. A signal not named here
#: is a Float64MultiArray on ``/suture/<name>``.
TOPICS = {
    "psm_state": ("/PSM1/measured_js", "sensor_msgs/JointState", ("PSM1", "position", "velocity")),
    "psm_command": ("/PSM1/servo_jp", "sensor_msgs/JointState", ("PSM1", "position", "velocity")),
    "mtm_state": ("/MTMR/measured_js", "sensor_msgs/JointState", ("MTMR", "position", "velocity")),
    "mtm_torque": ("/MTMR/servo_jf", "sensor_msgs/JointState", ("MTMR", "effort")),
    "rendered_wrench": ("/MTMR/body/servo_cf", "geometry_msgs/WrenchStamped", None),
    "human_wrench_estimate": ("/MTMR/body/measured_cf", "geometry_msgs/WrenchStamped", None),
    "needle_pose": ("/needle/measured_cp", "geometry_msgs/PoseStamped", None),
    "needle_pose_estimate": ("/needle/estimate/measured_cp", "geometry_msgs/PoseStamped", None),
}
#: The MTM handle's pose, from the logged MTM joints (forward kinematics, world frame): a topic
#: of the dataset that is not a logged signal (readers get the joints back from measured_js).
HANDLE_TOPIC = "/MTMR/measured_cp"
ARRAY_TYPE = "std_msgs/Float64MultiArray"
FRAME = "world"


def topic_of(name: str) -> tuple[str, str]:
    """The topic and message type of logged signal ``name``."""
    topic, datatype, _ = TOPICS.get(name, (f"/suture/{name}", ARRAY_TYPE, None))
    return topic, datatype


def _stamp(t: float) -> tuple[dict, int]:
    ns = int(round(float(t) * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, ns


def _pose_message(header, x) -> dict:
    return {"header": header, "pose": {"position": {"x": x[0], "y": x[1], "z": x[2]},
                                       "orientation": {"x": x[4], "y": x[5], "z": x[6], "w": x[3]}}}


def _encode(name: str, datatype: str, header: dict, row: np.ndarray) -> dict:
    x = [float(v) for v in row]
    if datatype == "sensor_msgs/JointState":
        arm, *fields = TOPICS[name][2]
        names = _joint_names(arm)
        n = len(names)
        message = {"header": header, "name": names, "position": [], "velocity": [], "effort": []}
        for k, f in enumerate(fields):
            message[f] = x[k * n:(k + 1) * n]
        return message
    if datatype == "geometry_msgs/WrenchStamped":
        return {"header": header, "wrench": {"force": dict(zip("xyz", x[:3])), "torque": dict(zip("xyz", x[3:]))}}
    if datatype == "geometry_msgs/PoseStamped":
        return _pose_message(header, x)
    return {"layout": {"dim": [{"label": name, "size": len(x), "stride": len(x)}], "data_offset": 0}, "data": x}


def _decode(name: str, datatype: str, message) -> list[float]:
    if datatype == "sensor_msgs/JointState":
        return [v for f in TOPICS[name][2][1:] for v in getattr(message, f)]
    if datatype == "geometry_msgs/WrenchStamped":
        f, tau = message.wrench.force, message.wrench.torque
        return [f.x, f.y, f.z, tau.x, tau.y, tau.z]
    if datatype == "geometry_msgs/PoseStamped":
        p, q = message.pose.position, message.pose.orientation
        return [p.x, p.y, p.z, q.w, q.x, q.y, q.z]
    return list(message.data)


def require() -> None:
    """Raises ValueError (with the install line) unless the ``dataset`` extra is installed."""
    try:
        import mcap  # noqa: F401
        import mcap_ros2  # noqa: F401
    except ImportError as err:
        raise ValueError(f"--dataset needs the dataset extra ({err.name} is not installed): "
                         "pip install 'drake_suture[dataset]'") from None


def check_path(path, option: str = "--dataset", out=None) -> Path:
    """``path`` as a Path, checked before anything is simulated: a ``.mcap`` file name in a
    writable folder (created when the file is written), not a folder itself, and not inside
    ``out`` (the run's output folder, which its files replace as a whole). Raises ValueError."""
    require()
    path = Path(os.fspath(path)).expanduser()
    if path.suffix != ".mcap":
        raise ValueError(f"{option} must name a .mcap file; got {str(path)!r}")
    if out is not None and Path(os.fspath(out)).expanduser().resolve() in path.resolve().parents:
        raise ValueError(f"{option} {str(path)!r} is inside --out {str(out)!r}, which the run's files replace "
                         "as a whole: put the dataset elsewhere")
    if path.is_dir():
        raise ValueError(f"{option} {str(path)!r} is a folder, not a file")
    probe = path.absolute().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {str(path)!r}: {str(probe)!r} is not a writable folder")
    return path


def write_dataset(path, logs: dict, summary: dict, scenario) -> Path:
    """Writes ``logs`` (name -> (times (N,), values (N, k))) as ``path`` (see the module
    docstring), atomically: into a hidden file beside it, renamed into place when complete."""
    from mcap_ros2.writer import Writer
    from pydrake.common.yaml import yaml_dump_typed
    from pydrake.math import RigidTransform

    from drake_suture.results.files import dumps
    from drake_suture.systems.mapping import mtm_handle_pose

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    signals = {}
    try:
        with open(partial, "wb") as f:
            writer = Writer(f)
            schemas = {}

            def schema(datatype):
                if datatype not in schemas:
                    package, name = datatype.split("/")  # registered by ROS 2's full type name, pkg/msg/Type
                    schemas[datatype] = writer.register_msgdef(f"{package}/msg/{name}", schema_text(datatype))
                return schemas[datatype]

            for name, (times, values) in logs.items():
                values = np.asarray(values, dtype=float).reshape(len(times), -1)
                topic, datatype = topic_of(name)
                signals[name] = {"topic": topic, "type": datatype, "width": int(values.shape[1])}
                s = schema(datatype)
                for k, t in enumerate(times):
                    header, ns = _stamp(t)
                    writer.write_message(topic, s, _encode(name, datatype, {"stamp": header, "frame_id": FRAME},
                                                           values[k]), log_time=ns, publish_time=ns, sequence=k)
            if "mtm_state" in logs:
                times, values = logs["mtm_state"]
                s = schema("geometry_msgs/PoseStamped")
                for k, t in enumerate(times):
                    X = mtm_handle_pose(np.asarray(values[k, :7], dtype=float))
                    q = RigidTransform(X).rotation().ToQuaternion()
                    header, ns = _stamp(t)
                    writer.write_message(HANDLE_TOPIC, s, _pose_message(
                        {"stamp": header, "frame_id": FRAME}, [*X[:3, 3], q.w(), q.x(), q.y(), q.z()]),
                        log_time=ns, publish_time=ns, sequence=k)
            writer.add_metadata("scenario", {"name": str(summary.get("scenario")), "yaml": yaml_dump_typed(scenario)})
            writer.add_metadata("run", {
                "seed": str(scenario.tracker.seed), "operator_seed": str(scenario.operator.seed),
                "outcome": str(summary.get("outcome")), "outcome_reason": str(summary.get("outcome_reason")),
                "outcome_detail": str(summary.get("outcome_detail")), "summary": dumps(summary)})
            writer.add_metadata("signals", {name: json.dumps(v) for name, v in signals.items()})
            writer.finish()
        os.replace(partial, path)
    except BaseException:  # (interrupted or failed: no partial file left behind)
        partial.unlink(missing_ok=True)
        raise
    return path


@dataclass
class Dataset:
    """What :func:`read_dataset` reads: the scenario's YAML, the run's summary, the logs."""

    scenario_yaml: str
    summary: dict
    logs: dict = field(repr=False)
    metadata: dict = field(default_factory=dict, repr=False)

    def scenario(self):
        """The run's scenario (:func:`drake_suture.scenario.load_scenario` of its YAML)."""
        from drake_suture.scenario import load_scenario

        return load_scenario(self.scenario_yaml)


def read_dataset(path) -> Dataset:
    """Reads a file :func:`write_dataset` wrote, with the ``mcap`` reader and its ROS 2 decoder.
    Raises ValueError for a file that is not such a dataset."""
    require()
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{str(path)!r} is not a file")
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            if not {"scenario", "run", "signals"} <= set(metadata):
                raise ValueError(f"{str(path)!r} is not a drake_suture dataset (no scenario, run and signals metadata)")
            signals = {name: json.loads(v) for name, v in metadata["signals"].items()}
            by_topic = {s["topic"]: name for name, s in signals.items()}
            rows = {name: ([], []) for name in signals}
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(by_topic)):
                name = by_topic[channel.topic]
                rows[name][0].append(message.log_time)
                rows[name][1].append(_decode(name, signals[name]["type"], decoded))
    except (McapError, struct.error, EOFError) as err:
        raise ValueError(f"{str(path)!r} is not a readable MCAP file ({err})") from err
    logs = {}
    for name, (ns, values) in rows.items():
        order = np.argsort(np.asarray(ns, dtype=np.int64), kind="stable")
        times = np.asarray(ns, dtype=np.int64)[order] / 1e9
        data = np.asarray(values, dtype=float).reshape(len(ns), signals[name]["width"])[order]
        logs[name] = (times, data)
    summary = json.loads(metadata["run"]["summary"])
    return Dataset(scenario_yaml=metadata["scenario"]["yaml"], summary=summary, logs=logs, metadata=metadata)


def replay(path, out) -> list[Path]:
    """Redraws a dataset's figures (the files ``drake-suture run`` writes) and its
    ``summary.json`` into ``out`` (an :class:`~drake_suture.results.files.OutputFolder`)."""
    from drake_suture.results.files import dumps
    from drake_suture.results.plots import write_figures

    data = read_dataset(path)
    scenario = data.scenario()
    (out.path / "summary.json").write_text(dumps(data.summary))
    written = write_figures(data.summary, data.logs, scenario, out.path)
    out.commit()
    return [out.target / p.name for p in written]


__all__ = ["Dataset", "TOPICS", "check_path", "read_dataset", "replay", "require", "schema_text", "topic_of",
           "write_dataset"]
