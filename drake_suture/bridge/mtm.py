"""A real MTM (or a Touch through its CRTK driver) on the simulated console, over CRTK.

The real arm's ``measured_cp`` / ``measured_cv`` drive the simulated MTM as its *twin*: a stiff
spring–damper (:data:`TWIN_STIFFNESS`, :data:`TWIN_DAMPING`; the hand coupling of
:func:`drake_suture.systems.teleop_hand.target_coupling`) pulls the simulated handle onto the real
handle's pose, so that the whole task diagram — the PSM following the MTM through eq. (18),
the grasp optimizer, the guidance gate, the impedance controller — runs on the simulated arm as
it does in a run. The guidance the simulated controller renders (``rendered_wrench``: eq. (20)'s
``K_p x̃ + K_d x̃̇`` wrench, bounded and rate-limited by ``wrench_limits``, faded by the gate) is
published to the real arm on ``/MTMR/body/servo_cf`` at every 5 ms tick (200 Hz), stamped
with the simulated time, so that the real hand feels what the simulated hand would; eqs.
(20)–(22) on the real arm (its dynamics, its gravity compensation) are that arm's controller's
own business.

Safety: the wrench is zero, at the tick that learns it, while the console's
``/console/operator_present`` (``sensor_msgs/Joy``, ``buttons[0]``: 1 present, 0 absent; absent
until the first message) says absent or the pose stream is stale (no ``measured_cp`` for
:data:`STALE_AFTER`). The link's state is the task diagram's ``console.operator_present``: while
it is not live the simulated controller renders nothing, the PSM holds (no following), no grasp
closes and no stitch starts; the twin's hand target is frozen at the last live pose, and when the
link is live again the frozen pose is kept as an offset (a clutch: the PSM does not jump to where
the real handle went meanwhile). A stale twist stream (no ``measured_cv`` for :data:`STALE_AFTER`,
or none at all from a driver that does not publish it) leaves the link live and sets the twin's
reference twist to zero: the twin follows the pose alone, never a twist the hand has since left.

Frames: ``measured_cp`` / ``measured_cv`` are read in the real arm's base frame, taken as the
simulated MTM's DH frame 0 (``X_W_MTM``); the wrench is published in that frame's orientation
(``body/set_cf_orientation_absolute`` true, written at start and every second).

Close: the MTM gripper's angle (``gripper/measured_js`` position [rad]) is the task diagram's
``mtm.gripper``: the jaws close when it is pinched shut (0, the dVRK's closed gripper), within the
grasp tolerances; open until a gripper message arrives.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.bridge import messages as msg
from drake_suture.kinematics.mtm import GRIPPER_OPEN, X_W_MTM
from drake_suture.kinematics.spatial import matmul9, pose12
from drake_suture.systems.arguments import positive_period
from drake_suture.systems.teleop_hand import target_coupling

#: The twin coupling's stiffness: [N/m, N·m/rad] (a guidance force of 4 N moves the twin 2 mm
#: off the real handle) and damping [N·s/m, N·m·s/rad] (about critical on the handle).
TWIN_STIFFNESS = (2000.0, 10.0)
TWIN_DAMPING = (40.0, 0.1)
#: The pose stream is stale when no ``measured_cp`` came for this long [s] (and the twist stream
#: when no ``measured_cv`` did).
STALE_AFTER = 0.020

# discrete-state layout of CrtkMtm
_X = slice(0, 12)        # the hand target: the real handle's pose in the world (with the clutch offset)
_V = slice(12, 18)       # its twist [v; ω] (world)
_RAW = slice(18, 30)     # the last received real pose (world, no offset)
_OFF_P = slice(30, 33)   # the clutch offset: translation
_OFF_R = slice(33, 42)   # and rotation (row-major)
_T_CP, _PRESENT, _PINCH, _LIVE, _TICKS, _T_RESUME = range(42, 48)
_W = slice(48, 54)       # the wrench published last (world)
_T_CV = 54               # when the last valid measured_cv came
_SIZE = 55


def topics(arm: str) -> dict:
    """The ROS 2 topics of the MTM side, by role, for the arm named ``arm`` (e.g. ``MTMR``)."""
    return {"measured_cp": f"/{arm}/measured_cp", "measured_cv": f"/{arm}/measured_cv",
            "gripper": f"/{arm}/gripper/measured_js", "operator_present": "/console/operator_present",
            "servo_cf": f"/{arm}/body/servo_cf", "cf_absolute": f"/{arm}/body/set_cf_orientation_absolute"}


class CrtkMtm(LeafSystem):
    """The real MTM's CRTK link and the twin coupling (see the module docstring).

    Args:
      node: a :class:`~drake_suture.bridge.transport.Node`.
      arm: the MTM's name on the topics (``MTMR``).
      period: the tick [s] (the guidance's 5 ms): topics read and the wrench written.
      X_W_Base: the simulated MTM's base (DH frame 0) in the world.
      record: a list the received messages are appended to (``{t, topic, ...}``), or None.

    Ports: inputs ``handle_pose`` (RigidTransform: the twin's handle), ``handle_velocity`` (6),
    ``rendered_wrench`` (6: the guidance, world ``[f; τ]``); outputs ``handle_wrench`` (6: the
    coupling on the twin's handle), ``operator_present`` (1: the link is live — the operator present
    and the pose stream fresh — for the task diagram's ``console.operator_present``), ``gripper`` (1,
    rad: the MTM gripper's angle for ``mtm.gripper``; open until one arrives), ``link`` (4:
    ``[live, measured_cp age s, present, pinch rad]``), ``published_wrench`` (6, world).
    """

    def __init__(self, node, arm: str = "MTMR", period: float = 0.005, X_W_Base: RigidTransform = X_W_MTM,
                 record: list | None = None):
        super().__init__()
        self.set_name("crtk_mtm")
        self._node, self._topics = node, topics(arm)
        self._h = positive_period(period)
        X = X_W_Base.GetAsMatrix4()
        self._X_WB, self._R_WB = X, X[:3, :3]
        self._record = record
        self._last_stamp = -np.inf
        self._gains6 = (tuple(np.repeat(TWIN_STIFFNESS, 3).tolist()), (0.0,) * 6,
                        tuple(np.repeat(TWIN_DAMPING, 3).tolist()))
        for role, kind in (("measured_cp", msg.PoseStamped), ("measured_cv", msg.TwistStamped),
                           ("gripper", msg.JointState), ("operator_present", msg.Joy)):
            node.reader(self._topics[role], kind)
        node.writer(self._topics["servo_cf"], msg.WrenchStamped)
        node.writer(self._topics["cf_absolute"], msg.Bool)
        self._pose_in = self.DeclareAbstractInputPort("handle_pose", AbstractValue.Make(RigidTransform()))
        self._twist_in = self.DeclareVectorInputPort("handle_velocity", 6)
        self._wrench_in = self.DeclareVectorInputPort("rendered_wrench", 6)
        x0 = np.zeros(_SIZE)
        x0[_OFF_R] = np.eye(3).ravel()
        x0[_T_CP], x0[_T_CV], x0[_PINCH], x0[_T_RESUME] = -math.inf, -math.inf, math.nan, -math.inf
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        xd = {self.xd_ticket()}
        self.DeclareVectorOutputPort("handle_wrench", 6, self._calc_wrench,
                                     prerequisites_of_calc=xd | {self._pose_in.ticket(), self._twist_in.ticket()})
        self.DeclareVectorOutputPort("operator_present", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[_LIVE]),
                                     prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("gripper", 1, self._calc_gripper, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("link", 4, self._calc_link, prerequisites_of_calc=xd | {self.time_ticket()})
        self.DeclareVectorOutputPort("published_wrench", 6, lambda c, o: o.SetFromVector(self._x(c)[_W]),
                                     prerequisites_of_calc=xd)

    def _x(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()

    def _initialize(self, context, state):
        x = self._x(context).copy()
        x[_X] = x[_RAW] = pose12(self._pose_in.Eval(context).GetAsMatrix4())  # the twin holds where it starts
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)
        self._node.write(self._topics["cf_absolute"], msg.Bool(data=True))

    def _note(self, t: float, role: str, **fields) -> None:
        if self._record is not None:
            self._record.append({"t": t, "topic": self._topics[role], **fields})

    def _update(self, context, state):
        t = context.get_time()
        x = self._x(context).copy()
        node, T = self._node, self._topics
        for sample in node.take(T["operator_present"]):
            present = bool(len(sample.buttons) and sample.buttons[0] == 1)
            x[_PRESENT] = 1.0 if present else 0.0
            self._note(t, "operator_present", present=present)
        for sample in node.take(T["gripper"]):
            p = sample.position[0] if len(sample.position) else math.nan
            if math.isfinite(p):
                x[_PINCH] = p
            self._note(t, "gripper", position=p)
        poses = node.take(T["measured_cp"])
        for sample in poses:
            X_BH = msg.pose_matrix(sample.pose)
            self._note(t, "measured_cp", stamp=sample.header.stamp.seconds(), valid=X_BH is not None)
            if X_BH is not None:
                x[_RAW] = pose12(self._X_WB @ X_BH)
                x[_T_CP] = t
        twists = node.take(T["measured_cv"])
        V = None
        for sample in twists:
            lin, ang = sample.twist.linear, sample.twist.angular
            values = np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
            if np.all(np.isfinite(values)):
                V = np.r_[self._R_WB @ values[:3], self._R_WB @ values[3:]]
                x[_T_CV] = t
        live = x[_PRESENT] > 0.5 and t - x[_T_CP] < STALE_AFTER - 1e-9
        if live and x[_LIVE] < 0.5:  # the link comes back: the clutch keeps the frozen target as an offset
            raw = x[_RAW]
            x[_OFF_R] = matmul9(tuple(x[_X][:9]), _transpose9(raw[:9]))
            R = np.asarray(x[_OFF_R]).reshape(3, 3) @ np.asarray(raw[:9]).reshape(3, 3)
            x[_OFF_P] = np.asarray(x[_X][9:12]) - np.asarray(raw[9:12])
            x[_X] = tuple(R.ravel()) + tuple(x[_X][9:12])
        if live:
            R_off = np.asarray(x[_OFF_R]).reshape(3, 3)
            R = R_off @ np.asarray(x[_RAW][:9]).reshape(3, 3)
            x[_X] = tuple(R.ravel()) + tuple(np.asarray(x[_RAW][9:12]) + x[_OFF_P])
            if V is not None:
                x[_V] = np.r_[V[:3], R_off @ V[3:]]
            elif t - x[_T_CV] >= STALE_AFTER - 1e-9:
                x[_V] = 0.0  # a stale twist stream: the twin follows the pose alone, not the last twist
        else:
            x[_V] = 0.0
        x[_LIVE] = 1.0 if live else 0.0
        w = np.asarray(self._wrench_in.Eval(context), float) if live else np.zeros(6)
        if not np.all(np.isfinite(w)):
            w = np.zeros(6)
        x[_W] = w
        f, tau = self._R_WB.T @ w[:3], self._R_WB.T @ w[3:]
        self._last_stamp = t  # (the session's release follows it)
        node.write(T["servo_cf"], msg.WrenchStamped(
            header=msg.header(t, "base"), wrench=msg.Wrench(force=msg.Vector3(*map(float, f)),
                                                            torque=msg.Vector3(*map(float, tau)))))
        x[_TICKS] += 1
        if x[_TICKS] % round(1.0 / self._h) == 0:  # a late-joining arm learns the wrench's frame too
            node.write(T["cf_absolute"], msg.Bool(data=True))
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)

    def release(self, t: float) -> None:
        """Writes a zero wrench to the arm, stamped at the session's end ``t`` (or one tick after
        the last wrench written, if later), so a real MTM does not go on rendering the last
        setpoint once the session ends, however it ends (reliable QoS delivers it before the
        node closes)."""
        zero = msg.Wrench(force=msg.Vector3(0.0, 0.0, 0.0), torque=msg.Vector3(0.0, 0.0, 0.0))
        stamp = max(t, self._last_stamp + self._h)
        self._node.write(self._topics["servo_cf"], msg.WrenchStamped(header=msg.header(stamp, "base"), wrench=zero))

    def _calc_wrench(self, context, output):
        x = self._x(context)
        X = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        output.SetFromVector(target_coupling(tuple(x[_X].tolist()), X, self._twist_in.Eval(context).tolist(),
                                             x[_V].tolist(), self._gains6))

    def _calc_gripper(self, context, output):
        pinch = self._x(context)[_PINCH]
        output.SetAtIndex(0, pinch if math.isfinite(pinch) else GRIPPER_OPEN)

    def _calc_link(self, context, output):
        x = self._x(context)
        output.SetFromVector([x[_LIVE], context.get_time() - x[_T_CP], x[_PRESENT], x[_PINCH]])


def _transpose9(R) -> tuple:
    r = R[:9]
    return (r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8])


__all__ = ["CrtkMtm", "STALE_AFTER", "TWIN_DAMPING", "TWIN_STIFFNESS", "topics"]
