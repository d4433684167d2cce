"""--dataset: a run's logs as an MCAP file of ROS 2 messages, read back with the mcap reader and
its ROS 2 decoder; drake-suture replay redraws the run's figures from it."""

import json
import sys

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from drake_suture.cli import main  # noqa: E402
from drake_suture.results.dataset import check_path, read_dataset, schema_text  # noqa: E402
from drake_suture.run import run_scenario  # noqa: E402
from drake_suture.scenario import LoadScenario  # noqa: E402

FIGURES = {"joints.png", "tip_error.png", "joint_velocities.png", "optimizer_guidance.png", "tip_path.png"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dataset")
    scenario = LoadScenario(scenario_name="exp3")
    result = run_scenario(scenario, folder / "run", plots=True, dataset=folder / "exp3.mcap")
    return scenario, result, folder


def test_the_logs_read_back_equal(recorded):
    scenario, result, folder = recorded
    data = read_dataset(folder / "exp3.mcap")
    assert set(data.logs) == set(result.logs) and {"needle_pose", "needle_pose_estimate"} <= set(data.logs)
    for name, (t, x) in result.logs.items():
        t2, x2 = data.logs[name]
        np.testing.assert_allclose(t2, t, rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(x2, np.asarray(x).reshape(len(t), -1), rtol=0, atol=1e-12, err_msg=name)
    # each signal at its own rate: the 1 kHz joints, the 5 ms guidance
    assert np.allclose(np.diff(data.logs["psm_state"][0]), scenario.plant_time_step)
    assert np.allclose(np.diff(data.logs["rendered_wrench"][0]), scenario.guidance_period)
    assert data.summary["outcome"] == result.summary["outcome"] == "completed"
    assert data.scenario().scene.radius == scenario.scene.radius


def test_the_topics_are_crtk_names_with_ros2_types(recorded):
    scenario, result, folder = recorded
    with open(folder / "exp3.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        first = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=["/PSM1/measured_js", "/MTMR/measured_cp", "/needle/measured_cp"]):
            first.setdefault(channel.topic, (message, decoded))
    assert types["/PSM1/measured_js"] == "sensor_msgs/msg/JointState"
    assert types["/MTMR/measured_js"] == "sensor_msgs/msg/JointState"
    assert types["/MTMR/measured_cp"] == "geometry_msgs/msg/PoseStamped"
    assert types["/MTMR/body/servo_cf"] == "geometry_msgs/msg/WrenchStamped"
    assert types["/needle/measured_cp"] == types["/needle/estimate/measured_cp"] == "geometry_msgs/msg/PoseStamped"
    assert types["/suture/phase"] == "std_msgs/msg/Float64MultiArray"
    message, js = first["/PSM1/measured_js"]
    assert list(js.name) == ["outer_yaw", "outer_pitch", "outer_insertion", "outer_roll", "wrist_pitch", "wrist_yaw"]
    assert len(js.position) == len(js.velocity) == 6 and js.header.frame_id == "world"
    assert js.header.stamp.sec * 10**9 + js.header.stamp.nanosec == message.log_time
    q = first["/needle/measured_cp"][1].pose.orientation
    assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) < 1e-12
    assert metadata["run"]["outcome"] == "completed" and metadata["run"]["seed"] == str(scenario.tracker.seed)
    assert "scene:" in metadata["scenario"]["yaml"] and json.loads(metadata["run"]["summary"])["scenario"] == "exp3"
    assert schema_text("geometry_msgs/PoseStamped").splitlines()[:2] == ["std_msgs/Header header", "Pose pose"]


def test_replay_redraws_the_figures_of_the_run(recorded, tmp_path, capsys):
    _, result, folder = recorded
    assert main(["replay", str(folder / "exp3.mcap"), "--out", str(tmp_path / "replay")]) == 0
    written = {p.name for p in (tmp_path / "replay").iterdir()}
    assert written == FIGURES | {"summary.json"} == {p.name for p in (folder / "run").iterdir()}
    for name in FIGURES:  # the same data through the same plotting code
        assert (tmp_path / "replay" / name).read_bytes() == (folder / "run" / name).read_bytes()


def test_bad_paths_and_files_are_one_line_errors(tmp_path, capsys):
    assert main(["run", "exp3", "--out", str(tmp_path / "o"), "--dataset", str(tmp_path / "x.bag")]) == 2
    assert "--dataset must name a .mcap file" in capsys.readouterr().err
    (tmp_path / "not.mcap").write_text("no")
    assert main(["replay", str(tmp_path / "not.mcap"), "--out", str(tmp_path / "r")]) == 2
    assert "not a readable MCAP file" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_without_the_extra_the_option_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "mcap_ros2", None)  # as if not installed
    with pytest.raises(ValueError, match=r"pip install 'drake_suture\[dataset\]'"):
        check_path(tmp_path / "a.mcap")


def test_a_teleop_session_writes_its_logs_and_the_hands(tmp_path):
    import io

    from drake_suture.teleop import Session, run_teleop

    scenario = LoadScenario(scenario_name="exp3", scenario_text="reach_timeout: 0.3")
    session = Session(headless=True, events=[], out_stream=io.StringIO(), realtime_rate=0.0)
    result = run_teleop(scenario, None, session, plots=False, dataset=tmp_path / "teleop.mcap")
    data = read_dataset(tmp_path / "teleop.mcap")
    assert {"target_velocity", "target_lead", "handle_velocity"} <= set(data.logs)
    for name, (t, x) in result.logs.items():
        np.testing.assert_allclose(data.logs[name][1], np.asarray(x).reshape(len(t), -1), rtol=0, atol=1e-12)
    assert data.summary["teleop"]["ended_by"] == result.summary["teleop"]["ended_by"]


def test_a_dataset_inside_out_is_refused_up_front(tmp_path):
    """--out is replaced as a whole: a dataset inside it would be lost; refused, nothing written."""
    import subprocess
    import sys

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "drake_suture.cli", "run", "exp1", "--no-plots", "--out", str(out),
                        "--dataset", str(out / "run.mcap")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--dataset" in r.stderr and "inside --out" in r.stderr
    assert not out.exists()
