"""A fake MTM and console for the bridge's tests: a peer process on DDS, no drake.

``python fake_mtm.py SCRIPT.json LOG.json --domain-id N``. It publishes, once for each
``/MTMR/body/servo_cf`` wrench it receives (the bridge's 200 Hz of simulated time; once for the
newest when several came at once), ``/MTMR/measured_cp`` and ``measured_cv`` of a scripted reach (a minimum-jerk move of
the handle from ``start`` to ``end``, both ``[x, y, z, qx, qy, qz, qw]`` in the MTM's base frame,
moving only during the script's ``moves`` spans), ``/MTMR/gripper/measured_js`` and
``/console/operator_present`` (``sensor_msgs/Joy``) as the script's ``gripper`` and ``absent``
say, and falls silent (no pose, no twist) during its ``silent`` spans. Its clock is the bridge's:
the newest stamp of the ``/MTMR/body/servo_cf`` wrenches it receives (the simulated time), so the
script's times are simulated times. It logs every wrench it receives and exits when none came
for ``quiet`` seconds of wall time, writing LOG.json: ``{"wrenches": [[stamp, fx, fy, fz, tx,
ty, tz], ...], "published": [[clock, kind], ...]}``.
"""

import argparse
import json
import math
import time

import numpy as np

from drake_suture.bridge import messages as msg
from drake_suture.bridge.transport import Node


def smoothstep5(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def slerp(q0, q1, s):
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    a = math.acos(d)
    return (math.sin((1 - s) * a) * q0 + math.sin(s * a) * q1) / math.sin(a)


def quat_mul(a, b):  # [x, y, z, w]
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


class Script:
    def __init__(self, data):
        self.start, self.end = np.asarray(data["start"], float), np.asarray(data["end"], float)
        self.moves = data["moves"]
        self.total = sum(b - a for a, b in self.moves)
        self.absent = data.get("absent", [])
        self.silent = data.get("silent", [])
        self.gripper = data.get("gripper", [])

    def progress(self, t):
        done = sum(max(0.0, min(t, b) - a) for a, b in self.moves)
        return smoothstep5(done / self.total)

    def pose(self, t):
        s = self.progress(t)
        return np.r_[self.start[:3] + s * (self.end[:3] - self.start[:3]), slerp(self.start[3:], self.end[3:], s)]

    def twist(self, t, dt=1e-3):
        a, b = self.pose(t - dt), self.pose(t + dt)
        v = (b[:3] - a[:3]) / (2 * dt)
        dq = quat_mul(b[3:], a[3:] * [-1, -1, -1, 1])  # q_b q_a^-1, in the base frame
        w = 2 * dq[:3] / (2 * dt) * (1 if dq[3] >= 0 else -1)
        return np.r_[v, w]

    def within(self, spans, t):
        return any(a <= t < b for a, b in spans)

    def grip(self, t):
        value = None
        for at, angle in self.gripper:
            if t >= at:
                value = angle
        return value


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("script")
    parser.add_argument("log")
    parser.add_argument("--domain-id", type=int, default=0)
    parser.add_argument("--quiet", type=float, default=3.0)
    args = parser.parse_args()
    script = Script(json.loads(open(args.script).read()))
    node = Node(args.domain_id)
    node.reader("/MTMR/body/servo_cf", msg.WrenchStamped)
    for name, kind in (("/MTMR/measured_cp", msg.PoseStamped), ("/MTMR/measured_cv", msg.TwistStamped),
                       ("/MTMR/gripper/measured_js", msg.JointState), ("/console/operator_present", msg.Joy)):
        node.writer(name, kind)
    wrenches, published = [], []
    clock = None
    last_wrench = time.perf_counter()
    present, answered = None, None
    while True:
        for w in node.take("/MTMR/body/servo_cf"):
            f, tau = w.wrench.force, w.wrench.torque
            stamp = w.header.stamp.seconds()
            wrenches.append([stamp, f.x, f.y, f.z, tau.x, tau.y, tau.z])
            clock = stamp if clock is None else max(clock, stamp)
            last_wrench = time.perf_counter()
        if time.perf_counter() - last_wrench > args.quiet:
            break
        if clock is not None and clock != answered:
            t = answered = clock
            now_present = not script.within(script.absent, t)
            if now_present != present:
                node.write("/console/operator_present", msg.Joy(header=msg.header(t), buttons=[1 if now_present else 0]))
                present = now_present
                published.append([t, "present" if now_present else "absent"])
            if not script.within(script.silent, t):
                x = script.pose(t)
                v = script.twist(t)
                node.write("/MTMR/measured_cp", msg.PoseStamped(header=msg.header(t), pose=msg.Pose(
                    position=msg.Point(*x[:3]), orientation=msg.Quaternion(*x[3:]))))
                node.write("/MTMR/measured_cv", msg.TwistStamped(header=msg.header(t), twist=msg.Twist(
                    linear=msg.Vector3(*v[:3]), angular=msg.Vector3(*v[3:]))))
                published.append([t, "cp"])
            angle = script.grip(t)
            if angle is not None:
                node.write("/MTMR/gripper/measured_js", msg.JointState(header=msg.header(t), name=["gripper"],
                                                                      position=[float(angle)]))
        time.sleep(0.0005)
    node.close()
    with open(args.log, "w") as f:
        json.dump({"wrenches": wrenches, "published": published}, f)


if __name__ == "__main__":
    main()
