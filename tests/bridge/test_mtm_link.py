"""A real MTM's CRTK link, in loopback: a fake MTM and console (``fake_mtm.py``, a process of
its own on DDS) replay a scripted reach to the optimizer's grasp, with the operator away for
0.1 s and the pose stream silent for 60 ms on the way, then pinch; the bridge runs experiment 3
on it. One session, every check on its logs: the simulated times of the messages (their
stamps, and the ticks at which the bridge took them in), never the wall clock."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")

import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np

from drake_suture.bridge.mtm import STALE_AFTER
from drake_suture.bridge.session import Bridge, run_bridge
from drake_suture.kinematics.grasp import optimize
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.scenario import LoadScenario
from drake_suture.systems.mapping import MTM_HOME, calibrate, inverse_map, mtm_handle_pose

HERE = Path(__file__).parent
ABSENT = (0.5, 0.6)     # the operator away [s]
SILENT = (0.8, 0.86)    # no measured_cp / measured_cv [s]
PINCH = 1.6             # the gripper closes [s]


def _pose7(X) -> list:
    from pydrake.math import RotationMatrix

    q = RotationMatrix(X[:3, :3]).ToQuaternion()
    return [float(v) for v in X[:3, 3]] + [q.x(), q.y(), q.z(), q.w()]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mtm_link")
    scenario = LoadScenario(scenario_name="exp3")
    scene = scenario.resolved_scene()
    z_star = optimize(scene, np.asarray(scene.z0, float), num_samples=scenario.num_samples, lam=scenario.lam,
                      limits=scenario.joint_limits()).z_star
    # the scripted reach: from the MTM's home to the handle pose that puts the jaws at z* (eq. 18's inverse)
    mapping, _ = calibrate(scene, scenario.operator.intended_grasp, scenario.reach_start_offset)
    X_WE = scene.needle_rest_pose().GetAsMatrix4() @ grasp_transform(z_star, scene.radius)
    X_BW = X_W_MTM.inverse().GetAsMatrix4()
    script = {"start": _pose7(X_BW @ mtm_handle_pose(MTM_HOME, X_W_MTM)), "end": _pose7(X_BW @ inverse_map(X_WE, mapping)),
              "moves": [[0.1, ABSENT[0]], [ABSENT[1] + 0.05, SILENT[0]], [SILENT[1] + 0.04, 1.4]],
              "absent": [list(ABSENT)], "silent": [list(SILENT)], "gripper": [[0.0, 0.5], [PINCH, 0.0]]}
    (folder / "script.json").write_text(json.dumps(script))
    domain = random.Random().randint(1, 100)
    fake = subprocess.Popen([sys.executable, str(HERE / "fake_mtm.py"), str(folder / "script.json"),
                             str(folder / "fake.json"), "--domain-id", str(domain)])
    try:
        result = run_bridge(scenario, None, Bridge(mtm="crtk", domain_id=domain, record=folder / "record.jsonl"),
                            plots=False)
        fake.wait(timeout=60)
    finally:
        if fake.poll() is None:
            fake.kill()
    received = [json.loads(line) for line in (folder / "record.jsonl").read_text().splitlines()]
    fake_log = json.loads((folder / "fake.json").read_text())
    w = np.array(fake_log["wrenches"])
    return {"result": result, "z_star": z_star, "received": received, "wrenches": w[np.argsort(w[:, 0])],
            "scenario": scenario}


def _arrivals(session, topic, **match):
    return np.array([e["t"] for e in session["received"] if e["topic"] == topic
                     and all(e.get(k) == v for k, v in match.items())])


def test_the_scripted_reach_grasps_at_the_pinch_and_completes_the_stitch(session):
    s = session["result"].summary
    assert s["outcome"] == "completed", s["outcome_detail"]
    # the jaws closed near z*, within the grasp angle tolerance of it (a stall of the loaded machine longer
    # than 20 ms mid-reach makes the link stale and the clutch keeps what the hand moved meanwhile as an
    # offset: the grasp is not exactly z*), far from the operator's by-eye grasp that exp. 3 fails with
    z, z_star, by_eye = (np.asarray(v, float) for v in (s["grasp_z"], session["z_star"],
                                                         session["scenario"].operator.intended_grasp))
    assert abs(z[1] - z_star[1]) <= session["scenario"].grasp_angle_tolerance and abs(z[0] - z_star[0]) <= 0.02
    assert np.linalg.norm(z - z_star) < 0.1 * np.linalg.norm(z - by_eye)
    grasp = next(e for e in s["events"] if e["event"] == "grasp")
    pinched = _arrivals(session, "/MTMR/gripper/measured_js", position=0.0)
    assert grasp["t"] >= pinched[0] - 1e-9  # the jaws waited for the MTM's pinch
    assert s["bridge"]["ended_by"] == "done"


def test_the_wrench_stream_is_200_hz_stamped_and_bounded(session):
    w = session["wrenches"]
    stamps = w[:, 0]
    sim_time = session["result"].summary["sim_time_s"]
    assert np.all(np.diff(stamps) > 0)
    assert (len(stamps) - 1) / (stamps[-1] - stamps[0]) >= 190.0
    assert np.max(np.diff(stamps)) <= 0.005 + 1e-9  # none lost
    # (from the first tick after the fake's reader matched the bridge's writer: DDS volatile history,
    # so the first stamp is the discovery's latency on this machine, paced at real time; the stream
    # must be there before the reach is half over and to the session's end)
    assert stamps[0] <= 0.5 and stamps[-1] >= sim_time - 0.010
    # the session's last word to the arm is a zero wrench, one tick after its last update
    assert np.all(w[-1, 1:] == 0.0) and np.linalg.norm(w[-2, 1:4]) > 0.0
    limits = session["scenario"].wrench_limits
    force, torque = np.linalg.norm(w[:, 1:4], axis=1), np.linalg.norm(w[:, 4:7], axis=1)
    assert np.max(force) <= limits.max_force + 1e-9 and np.max(torque) <= limits.max_torque + 1e-9
    assert np.max(force) > 0.5 * limits.max_force  # the guidance was felt
    # what arrived is what the session logged it published, in the MTM base frame's orientation (a log
    # sample at a tick holds the state before that tick's update: the message of the tick before)
    R_BW = X_W_MTM.inverse().rotation().matrix()
    times, rows = session["result"].logs["bridge_published_wrench"]
    bridge_w = {round(t - 0.005, 6): row for t, row in zip(times, rows)}
    for row in w[:-1:max(1, len(w) // 50)]:
        ref = bridge_w[round(row[0], 6)]
        np.testing.assert_allclose(row[1:4], R_BW @ ref[:3], atol=1e-9)
        np.testing.assert_allclose(row[4:7], R_BW @ ref[3:], atol=1e-9)


def test_a_stale_pose_stream_zeroes_the_wrench_within_20_ms(session):
    cp = _arrivals(session, "/MTMR/measured_cp")
    w = session["wrenches"]
    last = cp[cp < SILENT[1] + 0.01]
    gap = np.flatnonzero(np.diff(last) > STALE_AFTER)
    assert len(gap), "the silence did not reach the bridge"
    t_last, t_back = last[gap[-1]], last[gap[-1] + 1]
    force = np.linalg.norm(w[:, 1:4], axis=1)
    at = {round(t, 6): f for t, f in zip(w[:, 0], force)}
    assert at[round(t_last, 6)] > 0.1  # guiding when the stream stopped
    zero = w[(w[:, 0] > t_last) & (force == 0.0), 0]
    assert zero[0] - t_last <= STALE_AFTER + 1e-9
    held = (w[:, 0] >= zero[0]) & (w[:, 0] < t_back)
    assert np.all(np.abs(w[held, 1:]) == 0.0)


def test_operator_absent_zeroes_the_wrench_at_once(session):
    away = _arrivals(session, "/console/operator_present", present=False)
    back = _arrivals(session, "/console/operator_present", present=True)
    t_away = away[0]
    t_back = back[back > t_away][0]
    w = session["wrenches"]
    force = np.linalg.norm(w[:, 1:4], axis=1)
    at = {round(t, 6): f for t, f in zip(w[:, 0], force)}
    assert at[round(t_away - 0.005, 6)] > 0.1
    span = (w[:, 0] >= t_away) & (w[:, 0] < t_back)
    assert span.sum() >= 15 and np.all(np.abs(w[span, 1:]) == 0.0)


def test_the_psm_holds_while_the_operator_is_away(session):
    away = _arrivals(session, "/console/operator_present", present=False)[0]
    back = _arrivals(session, "/console/operator_present", present=True)
    back = back[back > away][0]
    logs = session["result"].logs
    times, command = logs["psm_command"]
    span = (times > away + 1e-9) & (times < back - 1e-9)
    held = command[span]
    assert len(held) > 50
    assert np.all(held == held[0]) and np.all(held[0, 6:] == 0.0)  # one command, at rest
    times, q = logs["psm_state"]
    settled = (times > away + 0.05) & (times < back - 1e-9)
    moved = np.max(np.abs(q[settled, :6] - held[0, :6]), axis=0)
    assert np.all(moved < 1e-3), moved  # within 1 mrad / 1 mm of it 50 ms on (the PD's settling)
