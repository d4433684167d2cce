"""The person's virtual hand on the MTM handle, driven by input events (teleoperation).

The person drives a **virtual hand target**: a pose on the MTM side that the keys (or a
gamepad's sticks) move. The target is coupled to the MTM handle by the simulated
operator's own spring–damper (:func:`drake_suture.systems.human.hand_coupling`, the
scenario's ``operator.stiffness`` and ``operator.damping``, no persistence term)::

    w_h = K_h e + D_h (ẋ_target − ẋ),     e = [p_target − p; log(R_target Rᵀ)]

so the MTM's guidance (rendered by its impedance controller, limits unchanged) visibly
pulls the handle off the target and the person feels it as a lag they must steer out. A
relaxed hand (``R`` held) lets the target follow the handle and keeps its passive damping,
``D_h (0 − ẋ)``: relaxing the fingers does not take the hand off the handle.

The console. The hand also outputs what the dVRK console reads of the person:
``operator_present`` (1: 1 at the console; ``P`` toggles it, the operator-present sensor) and
``gripper`` (1: the MTM gripper's angle [rad], CRTK ``gripper/measured_js``): ``Space`` held
pinches it closed (:data:`~drake_suture.kinematics.mtm.GRIPPER_CLOSED`), released it springs
open (:data:`~drake_suture.kinematics.mtm.GRIPPER_OPEN`); a gamepad's right trigger pinches in
proportion. The jaws close on the pinch — on the needle within the grasp tolerances, on nothing
outside them (:class:`~drake_suture.systems.supervisor.Supervisor`).

Events. What :class:`TeleopHand` sees is a list of *events* at simulated times, polled from
its source at each 5 ms tick: ``{t, press: CODE}``, ``{t, release: CODE}`` (``CODE`` a
``KeyboardEvent.code`` of :data:`KEYS`), ``{t, gamepad: {axes, buttons}}`` and
``{t, quit: true}``. A held movement key moves the target at the current speed (slow/fast)
along its axis until its release; an action key acts on its press.

Bounds (safety): the target's speed is at most the fast speed (keys and sticks together,
:data:`SPEEDS`), the target stays within :data:`LEASH` of the handle (so a held key against
the guidance, or a stick stuck at full, cannot wind the spring up), and the hand's wrench
is clipped to :data:`MAX_HAND_FORCE` / :data:`MAX_HAND_TORQUE`.

Axes: the movement keys command the gripper's motion in the world frame (the frame of the
scene the page shows): the target moves by ``R_c d / scale`` on the MTM side (eq. 18's map).
The turn keys rotate the jaws about their own axes (the gripper frame F_e: ``x_e`` the
approach, ``y_e`` the needle's tangent when on the needle, so that ``U``/``O`` roll the grasp
angle α); since ``R_m = R_c R_g``, that is the same body-frame rotation of the handle target.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.kinematics.mtm import GRIPPER_CLOSED, GRIPPER_OPEN
from drake_suture.kinematics.spatial import matmul9, matrix_of_pose12, pose12, rotation_error9, rotation_exp9
from drake_suture.systems.human import hand_coupling
from drake_suture.systems.teleop_keys import ACTION_KEYS, KEYS, MOVE_KEYS, key_label

#: Target speeds (slow, fast): translation [m/s] and rotation [rad/s], gripper side.
SPEEDS = {"slow": (0.01, 0.25), "fast": (0.03, 0.75)}
#: How far the target may lead the handle: [m], [rad].
LEASH = (0.03, 0.5)
#: The hand's wrench bounds [N], [N·m].
MAX_HAND_FORCE = 10.0
MAX_HAND_TORQUE = 0.3
#: Gamepad (the standard mapping): axes 0/1 left stick → x/−y... see :func:`gamepad_command`.
GAMEPAD_TRIGGER = 7  # right trigger: pinch the gripper
GAMEPAD_DEADZONE = 0.1

# discrete-state layout of TeleopHand
_KEY_INDEX = {code: i for i, code in enumerate(MOVE_KEYS)}
_X = slice(0, 12)          # target pose (12-tuple: rotation row-major, position)
_V = slice(12, 18)         # target twist [v; ω] (MTM side, world)
_HELD = slice(18, 18 + len(MOVE_KEYS))
_PAD = slice(_HELD.stop, _HELD.stop + 6)   # stick command [vx vy vz wx wy wz] in [-1, 1]
_FAST, _GUIDANCE, _PINCH, _QUIT, _TRIGGER, _PRESENT = range(_PAD.stop, _PAD.stop + 6)
_ACTION_HELD = slice(_PRESENT + 1, _PRESENT + 1 + len(ACTION_KEYS))
_SIZE = _ACTION_HELD.stop
_ACTION_INDEX = {code: _ACTION_HELD.start + i for i, code in enumerate(ACTION_KEYS)}


def gamepad_command(axes, buttons) -> tuple[np.ndarray, float]:
    """The stick command ``[vx vy vz wx wy wz]`` (each in [-1, 1]) and the trigger value of a
    gamepad in the standard mapping: left stick x → x, left stick up → +y, right stick up → +z,
    right stick x → rotation about z; shoulder buttons 4/5 → rotation about −y/+y. Stick
    values within :data:`GAMEPAD_DEADZONE` of 0 count as 0."""
    a = list(axes) + [0.0] * max(0, 4 - len(axes))
    b = list(buttons) + [0.0] * max(0, 8 - len(buttons))

    def dz(x):
        return 0.0 if abs(x) < GAMEPAD_DEADZONE else max(-1.0, min(1.0, x))

    cmd = np.array([dz(a[0]), -dz(a[1]), -dz(a[3]), 0.0, b[5] - b[4], -dz(a[2])])
    return cmd, float(b[GAMEPAD_TRIGGER])



class TeleopHand(LeafSystem):
    """The person's virtual hand on the MTM handle (see the module docstring).

    Args:
      source: the event source (``poll(t) -> list of events``), e.g. the page's
        :class:`~drake_suture.teleop.events.MeshcatInput` or a :class:`~drake_suture.teleop.events.ScriptInput`.
      R_c, scale: eq. (18)'s rotation and scale (gripper motion → handle motion).
      stiffness, damping: the coupling's (translational, rotational) pairs.
      period: the input tick [s] (5 ms).
      guidance: whether guidance starts on.
      record: a list the applied events are appended to (or None).

    Ports: inputs ``handle_pose`` (RigidTransform), ``handle_velocity`` (6); outputs
    ``handle_wrench`` (6, world ``[f; τ]``), ``guidance_enable`` (1), ``operator_present`` (1),
    ``gripper`` (1, rad),
    ``target_pose`` (RigidTransform), ``target_velocity`` (6).
    """

    def __init__(self, source, R_c, scale: float, stiffness, damping, period: float = 0.005, guidance: bool = True,
                 record: list | None = None):
        super().__init__()
        self.set_name("teleop_hand")
        self._source = source
        self._R_c = np.asarray(R_c, dtype=float)
        self._scale = float(scale)
        self._h = float(period)
        K, D = np.asarray(stiffness, float), np.asarray(damping, float)
        self._gains6 = (tuple(np.repeat(K, 3).tolist()), (0.0,) * 6, tuple(np.repeat(D, 3).tolist()))
        self._record = record
        self._pose_in = self.DeclareAbstractInputPort("handle_pose", AbstractValue.Make(RigidTransform()))
        self._twist_in = self.DeclareVectorInputPort("handle_velocity", 6)
        x0 = np.zeros(_SIZE)
        x0[_X] = pose12(np.eye(4))
        x0[_GUIDANCE] = 1.0 if guidance else 0.0
        x0[_PRESENT] = 1.0
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        self.DeclareVectorOutputPort("handle_wrench", 6, self._calc_wrench,
                                     prerequisites_of_calc={self.xd_ticket(), self._pose_in.ticket(),
                                                            self._twist_in.ticket()})
        self.DeclareVectorOutputPort("guidance_enable", 1,
                                     lambda c, o: o.SetAtIndex(0, self._x(c)[_GUIDANCE]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("operator_present", 1,
                                     lambda c, o: o.SetAtIndex(0, self._x(c)[_PRESENT]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("gripper", 1, lambda c, o: o.SetAtIndex(0, self.gripper(self._x(c))),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort("target_pose", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda c, o: o.set_value(RigidTransform(matrix_of_pose12(self._x(c)[_X]))),
                                       prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("target_velocity", 6, lambda c, o: o.SetFromVector(self._x(c)[_V]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("target_lead", 2, self._calc_lead,
                                     prerequisites_of_calc={self.xd_ticket(), self._pose_in.ticket()})

    def _x(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()

    def quit_requested(self, context) -> bool:
        return bool(self._x(context)[_QUIT] > 0.5)

    def guidance_on(self, context) -> bool:
        return bool(self._x(context)[_GUIDANCE] > 0.5)

    @staticmethod
    def gripper(x: np.ndarray) -> float:
        """The MTM gripper's angle [rad] of the state: closed while Space is held, else the trigger's pinch."""
        pinch = 1.0 if x[_PINCH] > 0.5 else min(1.0, max(0.0, x[_TRIGGER]))
        return GRIPPER_OPEN + pinch * (GRIPPER_CLOSED - GRIPPER_OPEN)

    def present(self, context) -> bool:
        return bool(self._x(context)[_PRESENT] > 0.5)

    def fast(self, context) -> bool:
        return bool(self._x(context)[_FAST] > 0.5)

    def _initialize(self, context, state):
        x = self._x(context).copy()
        x[_X] = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)

    def _apply(self, x: np.ndarray, ev: dict, t: float) -> None:
        """One event on the state ``x`` (in place): the one path of every input."""
        if "quit" in ev:
            x[_QUIT] = 1.0
        elif "gamepad" in ev:
            cmd, trigger = gamepad_command(ev["gamepad"]["axes"], ev["gamepad"]["buttons"])
            x[_PAD] = cmd
            x[_TRIGGER] = trigger
        else:
            code = ev.get("press") or ev.get("release")
            down = "press" in ev
            if code in MOVE_KEYS:
                x[_HELD.start + _KEY_INDEX[code]] = 1.0 if down else 0.0
                return
            slot = _ACTION_INDEX[code]
            if ACTION_KEYS[code][0] == "pinch":
                x[_PINCH] = 1.0 if down else 0.0
            elif down and x[slot] < 0.5:  # an action acts on its press, not on a repeated one
                action = ACTION_KEYS[code][0]
                if action == "fast":
                    x[_FAST] = 1.0 - x[_FAST]
                elif action == "guidance":
                    x[_GUIDANCE] = 1.0 - x[_GUIDANCE]
                elif action == "presence":
                    x[_PRESENT] = 1.0 - x[_PRESENT]
                else:
                    x[_QUIT] = 1.0
            x[slot] = 1.0 if down else 0.0

    def command(self, x: np.ndarray) -> np.ndarray:
        """The gripper-side twist command ``[v; ω]`` of the state: the held keys and the sticks,
        each channel's direction of norm at most 1, times the current speed."""
        d = np.zeros(6)
        for code, i in _KEY_INDEX.items():
            kind, axis, sign, _ = MOVE_KEYS[code]
            if x[_HELD.start + i] > 0.5 and kind != "relax":
                d[axis + (3 if kind == "turn" else 0)] += sign
        d += x[_PAD]
        for s in (slice(0, 3), slice(3, 6)):
            n = np.linalg.norm(d[s])
            if n > 1.0:
                d[s] /= n
        v, w = SPEEDS["fast" if x[_FAST] > 0.5 else "slow"]
        return np.r_[v * d[:3], w * d[3:]]

    def _update(self, context, state):
        t = context.get_time()
        x = self._x(context).copy()
        for ev in self._source.poll(t):
            self._apply(x, ev, t)
            if self._record is not None:
                self._record.append({**ev, "t": t})
        X = x[_X]
        X_h = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        p = np.asarray(X[9:12])
        if x[_HELD.start + _KEY_INDEX["KeyR"]] > 0.5:
            # relaxed: the target follows the handle at most at the fast speeds; the other keys wait
            v_max, w_max = SPEEDS["fast"]
            dp = np.asarray(X_h[9:12]) - p
            n = np.linalg.norm(dp)
            if n > v_max / self._scale * self._h:
                dp *= v_max / self._scale * self._h / n
            p = p + dp
            r = np.asarray(rotation_error9(X_h, X))
            a = np.linalg.norm(r)
            if a > w_max * self._h:
                r *= w_max * self._h / a
            R = matmul9(rotation_exp9(tuple(r.tolist())), tuple(X[:9]))
            v_m, w_m = dp / self._h, r / self._h
        else:
            cmd = self.command(x)
            v_m = self._R_c @ cmd[:3] / self._scale
            w_m = np.asarray(X[:9]).reshape(3, 3) @ cmd[3:]  # about the jaws' own axes (R_m = R_c R_g)
            R = matmul9(tuple(X[:9]), rotation_exp9(tuple((cmd[3:] * self._h).tolist())))
            p = p + v_m * self._h
        # the leash: the target stays within LEASH of the handle
        dp = p - np.asarray(X_h[9:12])
        n = np.linalg.norm(dp)
        if n > LEASH[0]:
            p = np.asarray(X_h[9:12]) + dp * (LEASH[0] / n)
        r = np.asarray(rotation_error9(R, X_h))
        a = np.linalg.norm(r)
        if a > LEASH[1]:
            R = matmul9(rotation_exp9(tuple((r * (LEASH[1] / a)).tolist())), X_h[:9])
        x[_X] = tuple(R) + tuple(p.tolist())
        x[_V] = np.r_[v_m, w_m]
        state.get_mutable_discrete_state(int(self._state)).SetFromVector(x)

    def _calc_lead(self, context, output):
        """How far the target leads the handle: ``[|p_target − p|, |log(R_target Rᵀ)|]``."""
        X_t = tuple(self._x(context)[_X].tolist())
        X = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        output.SetFromVector([math.dist(X_t[9:12], X[9:12]), float(np.linalg.norm(rotation_error9(X_t, X)))])

    def _calc_wrench(self, context, output):
        x = self._x(context)
        X = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        relaxed = x[_HELD.start + _KEY_INDEX["KeyR"]] > 0.5  # the passive damping stays: D_h (0 − ẋ)
        output.SetFromVector(target_coupling(tuple(x[_X].tolist()), X, self._twist_in.Eval(context).tolist(),
                                             [0.0] * 6 if relaxed else x[_V].tolist(), self._gains6))


def target_coupling(X_t: tuple, X: tuple, V, V_ref, gains6) -> np.ndarray:
    """The wrench ``[f; τ]`` (world) of a hand target at pose ``X_t`` moving at ``V_ref`` on the
    handle at ``X`` moving at ``V`` (poses as 12-tuples, twists ``[v; ω]``): the hand coupling
    (:func:`~drake_suture.systems.human.hand_coupling`, gains ``gains6``, no persistence) bounded by
    :data:`MAX_HAND_FORCE` / :data:`MAX_HAND_TORQUE`."""
    e = [X_t[9] - X[9], X_t[10] - X[10], X_t[11] - X[11]] + list(rotation_error9(X_t, X))
    w = np.array(hand_coupling(e, V, V_ref, gains6, (0.0,) * 6, 1.0))
    f, tau = np.linalg.norm(w[:3]), np.linalg.norm(w[3:])
    if f > MAX_HAND_FORCE:
        w[:3] *= MAX_HAND_FORCE / f
    if tau > MAX_HAND_TORQUE:
        w[3:] *= MAX_HAND_TORQUE / tau
    return w



__all__ = ["ACTION_KEYS", "KEYS", "LEASH", "MAX_HAND_FORCE", "MAX_HAND_TORQUE", "MOVE_KEYS", "SPEEDS",
           "TeleopHand", "gamepad_command", "key_label", "target_coupling"]
