"""The simulated PSM served over CRTK, in loopback: ``drake-suture bridge exp3 --mtm sim
--psm-server`` as a process, a fake client (``fake_psm_client.py``, a process of its own) moving
it with ``servo_jp`` and ``servo_cp`` and reading ``measured_js`` / ``measured_cp`` back, sending a
NaN, an out-of-range and a wrong-size command on the way; the session is then ended with
Ctrl-C (SIGINT) and writes its summary. Times are the messages' stamps (simulated)."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")

import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from drake_suture.kinematics import psm

HERE = Path(__file__).parent
DQ = [0.08, -0.05, 0.01, 0.2, 0.1, -0.1]
RAMP = (0.1, 0.3)
BAD = [[0.55, "nan"], [0.6, "range"], [0.65, "size"]]
CP = [0.8, 0.004, -0.003, 0.002]
JAW = [0.85, 0.6]
STOP, END = 0.9, 1.2


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    folder = tmp_path_factory.mktemp("psm_server")
    (folder / "targets.json").write_text(json.dumps({"dq": DQ, "ramp": list(RAMP), "bad": BAD, "cp": CP, "jaw": JAW,
                                                     "stop": STOP, "end": END}))
    domain = random.Random().randint(1, 100)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    bridge = subprocess.Popen([sys.executable, "-m", "drake_suture.cli", "bridge", "exp3", "--mtm", "sim", "--psm-server",
                               "--domain-id", str(domain), "--out", str(folder / "out"), "--record",
                               str(folder / "record.jsonl"), "--no-plots"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    client = subprocess.Popen([sys.executable, str(HERE / "fake_psm_client.py"), str(folder / "targets.json"),
                               str(folder / "client.json"), "--domain-id", str(domain)])
    try:
        client.wait(timeout=240)
        bridge.send_signal(signal.SIGINT)  # the session ends as a person ends it
        out, err = bridge.communicate(timeout=120)
    finally:
        for p in (client, bridge):
            if p.poll() is None:
                p.kill()
    return {"code": bridge.returncode, "stdout": out, "stderr": err, "log": json.loads((folder / "client.json").read_text()),
            "summary": json.loads((folder / "out" / "summary.json").read_text()),
            "record": [json.loads(line) for line in (folder / "record.jsonl").read_text().splitlines()]}


def test_ctrl_c_ends_the_session_with_its_summary(served):
    assert served["code"] == 0, served["stderr"]
    s = served["summary"]
    assert s["bridge"]["ended_by"] == "interrupted"
    assert s["sim_time_s"] >= END
    assert served["stdout"].strip().splitlines()[-1].startswith("outcome: ")


def test_servo_jp_moves_the_arm_and_measured_js_reads_it_back(served):
    js = np.array(served["log"]["js"])
    q1 = np.array(served["log"]["q1"])
    assert np.all(np.diff(js[:, 0]) > 0)
    assert np.max(np.diff(js[:, 0])) <= 0.010 + 1e-9  # 100 Hz, by the stamps
    before = js[js[:, 0] < RAMP[0]]
    assert np.max(np.abs(before[:, 1:] - before[0, 1:])) < 1e-3  # holding where it started
    held = js[(js[:, 0] > RAMP[0] + RAMP[1] + 0.05) & (js[:, 0] < BAD[0][0])]
    assert len(held) > 5
    np.testing.assert_allclose(held[:, 1:], np.broadcast_to(q1, held[:, 1:].shape), atol=2e-3)


def test_bad_commands_are_refused_and_the_arm_holds(served):
    js = np.array(served["log"]["js"])
    q1 = np.array(served["log"]["q1"])
    after = js[(js[:, 0] >= BAD[0][0]) & (js[:, 0] < CP[0])]
    assert len(after) > 5 and np.all(np.isfinite(after[:, 1:]))
    np.testing.assert_allclose(after[:, 1:], np.broadcast_to(q1, after[:, 1:].shape), atol=2e-3)
    refused = [e for e in served["record"] if e["topic"] == "/PSM1/servo_jp" and not e["accepted"]]
    assert len(refused) == 3
    reasons = " | ".join(e["reason"] for e in refused)
    assert "not finite" in reasons and "joint 1 at 2 lies beyond its limits" in reasons and "5 positions" in reasons
    server = served["summary"]["bridge"]["psm_server"]
    assert server["commands_refused"] == 3 and len(server["refusals"]) == 3
    assert served["stdout"].count("refused /PSM1/servo_jp") == 3  # each logged with its reason


def test_servo_cp_moves_the_tool_tip_and_measured_cp_agrees_with_the_kinematics(served):
    log = served["log"]
    js, cp = np.array(log["js"]), np.array(log["cp"])
    target = np.array(log["cp_sent"][1:])
    late = cp[cp[:, 0] > CP[0] + 0.2]
    assert len(late) > 3
    np.testing.assert_allclose(late[:, 1:4], np.broadcast_to(target[:3], late[:, 1:4].shape), atol=1e-3)
    # measured_cp is the forward kinematics of measured_js (same stamps)
    by_stamp = {round(r[0], 6): r[1:] for r in js}
    for row in cp[:: max(1, len(cp) // 20)]:
        X = psm.forward_kinematics(np.array(by_stamp[round(row[0], 6)]))
        np.testing.assert_allclose(row[1:4], X[:3, 3], atol=1e-12)


def test_the_jaw_and_the_operating_state(served):
    jaw = np.array(served["log"]["jaw"])
    assert np.all(jaw[jaw[:, 0] < JAW[0], 1] == jaw[0, 1]) and np.all(jaw[jaw[:, 0] > JAW[0] + 0.05, 1] == JAW[1])
    state = served["log"]["state"]
    assert state and all(s[1:] == ["ENABLED", True, False] for s in state)
