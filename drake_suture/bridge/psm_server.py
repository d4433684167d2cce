"""The simulated PSM served over CRTK, as a dVRK PSM serves itself.

Published every :data:`PUBLISH_PERIOD` (10 ms, 100 Hz, the dVRK ROS bridge's default period),
stamped with the simulated time: ``/PSM1/measured_js`` (``sensor_msgs/JointState``: the six
joints' positions [rad, m], velocities and applied efforts [N·m, N]), ``measured_cp``
(``geometry_msgs/PoseStamped``: the dVRK tool-tip frame in the RCM frame, DH frame 0),
``measured_cv`` (``geometry_msgs/TwistStamped``: its twist in the RCM frame), ``jaw/measured_js``
(the jaw's setpoint: the model has no jaw joint, its jaws are a grasp that closes or not) and
``operating_state`` (``crtk_msgs/OperatingState``: ``ENABLED``, homed, not busy).

Obeyed, read at every 1 ms tick: ``servo_jp`` (``sensor_msgs/JointState``: six positions, and
six velocities as feedforward when given), ``servo_cp`` (``geometry_msgs/PoseStamped``: the
tool tip in the RCM frame, solved by the closed-form IK nearest the held command) and
``jaw/servo_jp`` (one jaw angle: the ``jaw`` output, which the bridge gives the task diagram as
its gripper angle: shut, 0, the jaws close, within the grasp tolerances of the needle). The PSM's command is its
clients' alone: it holds the last accepted one — a client that stops sending leaves the arm
holding there (until the first, where it starts) — and a command that is not finite, has the wrong size, lies beyond the joint
limits (the scenario's set) or the joint velocity limits, or (``servo_cp``) has no IK solution
is refused, with its reason logged and recorded, and the arm holds.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.bridge import messages as msg
from drake_suture.kinematics import psm
from drake_suture.systems.arguments import positive_period

#: How often the measurements are published [s].
PUBLISH_PERIOD = 0.010
#: The jaw setpoint's range [rad] (the opening of the model's jaws; 0 shut).
JAW_RANGE = (0.0, math.radians(80.0))
#: The jaw setpoint before any client command [rad]: open.
JAW_OPEN = math.radians(30.0)

_Q, _V = slice(0, 6), slice(6, 12)
_JAW, _TICKS, _ACCEPTED, _REFUSED = range(12, 16)
_SIZE = 16


def topics(arm: str) -> dict:
    """The ROS 2 topics of the served PSM named ``arm`` (e.g. ``PSM1``), by role."""
    return {role: f"/{arm}/{role}" for role in (
        "measured_js", "measured_cp", "measured_cv", "jaw/measured_js", "operating_state", "servo_jp", "servo_cp",
        "jaw/servo_jp")}


class PsmServer(LeafSystem):
    """The served PSM (see the module docstring).

    Args:
      node: a :class:`~drake_suture.bridge.transport.Node`.
      limits: the joint limits commands are checked against (:class:`~drake_suture.kinematics.psm.JointLimits`).
      arm: the PSM's name on the topics.
      period: the command tick [s] (the plant's 1 ms).
      record: a list the received commands are appended to (``{t, topic, accepted, reason}``), or None.
      log: a callable given each refusal's one-line reason, or None.

    Ports: inputs ``psm_state`` (12, ``[q; v]``), ``psm_effort`` (6); outputs ``psm_command`` (12,
    ``[q_d; q̇_d]``: the station's ``psm.servo_jp``), ``jaw`` (1, rad: the jaw setpoint), ``server`` (3:
    ``[jaw setpoint rad, commands accepted, commands refused]``).
    """

    def __init__(self, node, limits: psm.JointLimits = psm.PAPER, arm: str = "PSM1",
                 period: float = 0.001, record: list | None = None, log=None):
        super().__init__()
        self.set_name("psm_server")
        self._node, self._topics, self._arm = node, topics(arm), arm
        self._h = positive_period(period)
        self._every = max(1, round(PUBLISH_PERIOD / self._h))
        self._limits = limits
        self._record, self._log = record, log
        for role, kind in (("servo_jp", msg.JointState), ("servo_cp", msg.PoseStamped), ("jaw/servo_jp", msg.JointState)):
            node.reader(self._topics[role], kind)
        for role, kind in (("measured_js", msg.JointState), ("measured_cp", msg.PoseStamped),
                           ("measured_cv", msg.TwistStamped), ("jaw/measured_js", msg.JointState),
                           ("operating_state", msg.OperatingState)):
            node.writer(self._topics[role], kind)
        self._state_in = self.DeclareVectorInputPort("psm_state", 12)
        self._effort_in = self.DeclareVectorInputPort("psm_effort", 6)
        x0 = np.zeros(_SIZE)
        x0[_JAW] = JAW_OPEN
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        xd = {self.xd_ticket()}
        self.DeclareVectorOutputPort("psm_command", 12, lambda c, o: o.SetFromVector(self._x(c)[:12]),
                                     prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("jaw", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[_JAW]),
                                     prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("server", 3, lambda c, o: o.SetFromVector(self._x(c)[[_JAW, _ACCEPTED, _REFUSED]]),
                                     prerequisites_of_calc=xd)

    def _x(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()

    def _initialize(self, context, state):
        """Until a client commands it, the arm holds where it starts (at rest)."""
        x = self._x(context).copy()
        x[_Q], x[_V] = np.asarray(self._state_in.Eval(context), dtype=float)[:6], 0.0
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)

    def check_joints(self, position, velocity=()) -> tuple[np.ndarray | None, str]:
        """``([q; v], "")`` of a joint command, or ``(None, why it is refused)``."""
        q = np.asarray(position, dtype=float)
        if q.shape != (6,):
            return None, f"{len(q)} positions (the PSM has 6 joints)"
        v = np.zeros(6) if len(velocity) == 0 else np.asarray(velocity, dtype=float)
        if v.shape != (6,):
            return None, f"{len(v)} velocities (6 or none)"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return None, "a position or velocity is not finite"
        out = np.flatnonzero((q < self._limits.lower) | (q > self._limits.upper))
        if len(out):
            j = int(out[0])
            return None, (f"joint {j + 1} at {q[j]:.6g} lies beyond its limits [{self._limits.lower[j]:.6g}, "
                          f"{self._limits.upper[j]:.6g}] ({self._limits.name})")
        fast = np.flatnonzero(np.abs(v) > psm.VELOCITY_LIMITS)
        if len(fast):
            j = int(fast[0])
            return None, f"joint {j + 1}'s velocity {v[j]:.6g} exceeds its limit {psm.VELOCITY_LIMITS[j]:.6g}"
        return np.r_[q, v], ""

    def _check_pose(self, pose, q_near) -> tuple[np.ndarray | None, str]:
        X = msg.pose_matrix(pose)
        if X is None:
            return None, "the pose is not finite (or its quaternion is zero)"
        solution = psm.inverse_kinematics_with_status(X, q_near)
        if not solution.reachable[0]:
            return None, f"no IK solution: {solution.reason[0]}"
        return self.check_joints(solution.q[0])

    def _accept(self, x, t, role, command, why) -> None:
        if command is None:
            x[_REFUSED] += 1
            if self._log is not None:
                self._log(f"refused /{self._arm}/{role} at t = {t:.3f} s: {why}; the arm holds its last command")
        else:
            x[_ACCEPTED] += 1
        if self._record is not None:
            self._record.append({"t": t, "topic": self._topics[role], "accepted": command is not None, "reason": why})

    def _update(self, context, state):
        t = context.get_time()
        x = self._x(context).copy()
        node, T = self._node, self._topics
        for sample in node.take(T["servo_jp"]):
            command, why = self.check_joints(sample.position, sample.velocity)
            self._accept(x, t, "servo_jp", command, why)
            if command is not None:
                x[:12] = command
        for sample in node.take(T["servo_cp"]):
            command, why = self._check_pose(sample.pose, x[_Q])
            self._accept(x, t, "servo_cp", command, why)
            if command is not None:
                x[:12] = command
        for sample in node.take(T["jaw/servo_jp"]):
            a = sample.position[0] if len(sample.position) == 1 else math.nan
            ok = math.isfinite(a) and JAW_RANGE[0] <= a <= JAW_RANGE[1]
            self._accept(x, t, "jaw/servo_jp", a if ok else None,
                         "" if ok else f"the jaw angle must be one finite number in [{JAW_RANGE[0]:g}, "
                                       f"{JAW_RANGE[1]:.6g}] rad; got {list(sample.position)}")
            if ok:
                x[_JAW] = a
        if int(x[_TICKS]) % self._every == 0:
            self._publish(context, t, x)
        x[_TICKS] += 1
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)

    def _publish(self, context, t, x) -> None:
        s = np.asarray(self._state_in.Eval(context), dtype=float)
        q, v = s[:6], s[6:]
        effort = np.asarray(self._effort_in.Eval(context), dtype=float)
        node, T, frame = self._node, self._topics, f"{self._arm}_base"
        node.write(T["measured_js"], msg.JointState(
            header=msg.header(t), name=list(psm.JOINT_NAMES), position=q.tolist(), velocity=v.tolist(),
            effort=effort.tolist()))
        node.write(T["measured_cp"], msg.PoseStamped(header=msg.header(t, frame),
                                                     pose=msg.pose_of_matrix(psm.forward_kinematics(q))))
        V = psm.jacobian(q) @ v  # [v; ω] of the tool tip, RCM frame
        node.write(T["measured_cv"], msg.TwistStamped(header=msg.header(t, frame), twist=msg.Twist(
            linear=msg.Vector3(*map(float, V[:3])), angular=msg.Vector3(*map(float, V[3:])))))
        node.write(T["jaw/measured_js"], msg.JointState(header=msg.header(t), name=["jaw"],
                                                        position=[float(x[_JAW])], velocity=[0.0], effort=[0.0]))
        node.write(T["operating_state"], msg.OperatingState(header=msg.header(t), state="ENABLED", is_homed=True,
                                                            is_busy=False))


__all__ = ["JAW_OPEN", "JAW_RANGE", "PUBLISH_PERIOD", "PsmServer", "topics"]
