"""A fake CRTK client of the served PSM, for the bridge's tests: a peer process on DDS.

``python fake_psm_client.py TARGETS.json LOG.json --domain-id N``. Its clock is the served
PSM's: the newest ``/PSM1/measured_js`` stamp (the simulated time). It ramps ``servo_jp`` from
the first measured position ``q0`` to ``q1 = q0 + targets["dq"]`` over ``ramp = [start, duration]``
(simulated seconds), holds it, then sends once each command of ``targets["bad"]`` (``[t, kind]``:
``nan`` (q1 with a NaN), ``range`` (q1 with joint 1 at 2 rad), ``size`` (five positions)), then
``servo_cp`` at ``targets["cp"][0]``: the measured tool-tip pose moved by ``targets["cp"][1:]`` [m]
in the RCM frame, and ``jaw/servo_jp`` of ``targets["jaw"]`` (``[t, angle]``), and stops sending at
``targets["stop"]``. It logs every ``measured_js`` and ``measured_cp`` it receives and
exits at ``targets["end"]``, writing LOG.json: ``{"js": [[stamp, q1..q6], ...], "cp": [[stamp, x,
y, z, qx, qy, qz, qw], ...], "jaw": [[stamp, angle], ...], "state": [...]}``.
"""

import argparse
import json
import time

import numpy as np

from drake_suture.bridge import messages as msg
from drake_suture.bridge.transport import Node


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("targets")
    parser.add_argument("log")
    parser.add_argument("--domain-id", type=int, default=0)
    args = parser.parse_args()
    spec = json.loads(open(args.targets).read())
    node = Node(args.domain_id)
    for name, kind in (("/PSM1/measured_js", msg.JointState), ("/PSM1/measured_cp", msg.PoseStamped),
                       ("/PSM1/jaw/measured_js", msg.JointState), ("/PSM1/operating_state", msg.OperatingState)):
        node.reader(name, kind)
    for name, kind in (("/PSM1/servo_jp", msg.JointState), ("/PSM1/servo_cp", msg.PoseStamped),
                       ("/PSM1/jaw/servo_jp", msg.JointState)):
        node.writer(name, kind)
    log = {"js": [], "cp": [], "jaw": [], "state": [], "q1": None, "cp_sent": None}
    q_start, clock = None, None
    sent = set()
    q1 = None
    t0_ramp, ramp = spec["ramp"]
    started = time.perf_counter()
    while clock is None or clock < spec["end"]:
        if time.perf_counter() - started > spec.get("timeout", 120):
            break
        for s in node.take("/PSM1/measured_js"):
            t = s.header.stamp.seconds()
            log["js"].append([t, *s.position])
            if q_start is None:
                q_start = np.asarray(s.position, float)
                q1 = q_start + np.asarray(spec["dq"], float)
                log["q1"] = q1.tolist()
            clock = t if clock is None else max(clock, t)
        for s in node.take("/PSM1/measured_cp"):
            p, q = s.pose.position, s.pose.orientation
            log["cp"].append([s.header.stamp.seconds(), p.x, p.y, p.z, q.x, q.y, q.z, q.w])
        for s in node.take("/PSM1/jaw/measured_js"):
            log["jaw"].append([s.header.stamp.seconds(), *s.position])
        for s in node.take("/PSM1/operating_state"):
            log["state"].append([s.header.stamp.seconds(), s.state, s.is_homed, s.is_busy])
        if clock is not None and clock < spec["stop"]:
            for t_bad, kind in spec["bad"]:
                if clock >= t_bad and kind not in sent:
                    positions = {"nan": np.r_[q1[:2], np.nan, q1[3:]], "range": np.r_[2.0, q1[1:]], "size": q1[:5]}[kind]
                    node.write("/PSM1/servo_jp", msg.JointState(header=msg.header(clock), position=[
                        float(v) for v in positions]))
                    sent.add(kind)
            t_cp = spec["cp"][0]
            if clock >= t_cp:
                if "cp" not in sent and log["cp"]:
                    x = np.r_[np.asarray(log["cp"][-1][1:4]) + spec["cp"][1:], log["cp"][-1][4:]].tolist()
                    log["cp_sent"] = [clock, *x]
                    node.write("/PSM1/servo_cp", msg.PoseStamped(header=msg.header(clock), pose=msg.Pose(
                        position=msg.Point(*x[:3]), orientation=msg.Quaternion(*x[3:]))))
                    sent.add("cp")
            elif clock < spec["bad"][0][0] - 0.02:  # the ramp, then the hold, until the bad commands
                s = min(1.0, max(0.0, (clock - t0_ramp) / ramp))
                q = q_start + s * (q1 - q_start)
                node.write("/PSM1/servo_jp", msg.JointState(header=msg.header(clock), position=q.tolist()))
            if clock >= spec["jaw"][0] and "jaw" not in sent:
                node.write("/PSM1/jaw/servo_jp", msg.JointState(header=msg.header(clock), position=[spec["jaw"][1]]))
                sent.add("jaw")
        time.sleep(0.002)
    node.close()
    with open(args.log, "w") as f:
        json.dump(log, f)


if __name__ == "__main__":
    main()
