"""Guided teleoperation by a person, in the browser, at real time (``drake-suture teleop``).

The person drives a **virtual hand target**: a pose on the MTM side that the keys (or a
gamepad's sticks) move. The target is coupled to the MTM handle by the simulated
operator's own spring–damper (:func:`drake_suture.systems.human.hand_coupling`, the
scenario's ``operator.stiffness`` and ``operator.damping``, no persistence term)::

    w_h = K_h e + D_h (ẋ_target − ẋ),     e = [p_target − p; log(R_target Rᵀ)]

so the MTM's guidance (rendered by its impedance controller, limits unchanged) visibly
pulls the handle off the target and the person feels it as a lag they must steer out.
The diagram is ``MakeSutureDiagram(scenario, meshcat, operator=None)``: :class:`TeleopHand`
drives its ``mtm.handle_wrench``, ``guidance_enable`` and ``close_request`` inputs; the
build, the monitor and the summary are :mod:`drake_suture.run`'s.

The input model (one path for live keys, recorded sessions and scripts). Everything the
hand system sees is a list of *events* at simulated times: ``{t, press: CODE}``,
``{t, release: CODE}`` (``CODE`` a ``KeyboardEvent.code``), ``{t, gamepad: {axes, buttons}}``
and ``{t, quit: true}``. They are applied at the 5 ms tick at or after ``t``; a held
movement key moves the target at the current speed (slow/fast) along its axis until its
release. Meshcat's key bindings deliver key-*down* clicks only (the browser repeats them
while a key is held, after an initial delay of about 0.5 s, then about 30 per second), so
the live adapter (:class:`MeshcatInput`) turns clicks into these events: the first click
of a key is a press, and the key is released when no click came for
:data:`FIRST_HOLD` (0.55 s, longer than the browser's initial repeat delay) after the
first click, or :data:`REPEAT_HOLD` (0.12 s, four repeat intervals) after a repeat, both in wall
time (the browser's clock: a session slower than real time still sees each tap as the person made it;
two taps of one key closer than 0.55 s count as one). A tap
is therefore a bounded nudge of 0.55 s at the current speed (5.5 mm slow, 16.5 mm fast);
a held key moves the target steadily and stops within 0.12 s of its release. The events
the hand applied are what ``--record`` saves (with the tick times at which they were
applied), so that replaying them (``--input-script``) applies the same events at the same
ticks: the same session, the same summary.

Bounds (safety): the target's speed is at most the fast speed (keys and sticks together,
:data:`SPEEDS`), the target stays within :data:`LEASH` of the handle (so a held key against
the guidance, or a stick stuck at full, cannot wind the spring up), and the hand's wrench
is clipped to :data:`MAX_HAND_FORCE` / :data:`MAX_HAND_TORQUE`. The guidance wrench keeps
the scenario's ``wrench_limits``.

Axes: the movement keys command the gripper's motion in the world frame (the frame of the
scene the page shows): the target moves by ``R_c d / scale`` on the MTM side (eq. 18's map).
The turn keys rotate the jaws about their own axes (the gripper frame F_e: ``x_e`` the
approach, ``y_e`` the needle's tangent when on the needle, so that ``U``/``O`` roll the grasp
angle α); since ``R_m = R_c R_g``, that is the same body-frame rotation of the handle target.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_suture.kinematics.spatial import matrix_of_pose12, pose12, rotation_error9, rotation_exp9, matmul9
from drake_suture.systems.human import hand_coupling

#: Movement keys: code → (kind, axis, sign, label): "move" along the world axes of the scene,
#: "turn" about the jaws' own axes (F_e: x_e the approach, y_e the needle's tangent at a grasp).
MOVE_KEYS = {
    "KeyD": ("move", 0, +1, "+x"), "KeyA": ("move", 0, -1, "-x"),
    "KeyW": ("move", 1, +1, "+y"), "KeyS": ("move", 1, -1, "-y"),
    "KeyE": ("move", 2, +1, "+z (up)"), "KeyQ": ("move", 2, -1, "-z (down)"),
    "KeyI": ("turn", 0, +1, "+x_e (approach)"), "KeyK": ("turn", 0, -1, "-x_e (approach)"),
    "KeyU": ("turn", 1, +1, "+y_e (along the needle)"), "KeyO": ("turn", 1, -1, "-y_e (along the needle)"),
    "KeyJ": ("turn", 2, +1, "+z_e"), "KeyL": ("turn", 2, -1, "-z_e"),
    "KeyR": ("relax", 0, 0, "relax the hand (the guidance leads)"),
}
#: Action keys: code → (action, label); each acts on its press.
ACTION_KEYS = {
    "KeyF": ("fast", "speed slow/fast"),
    "KeyG": ("guidance", "guidance on/off"),
    "Space": ("close", "close the gripper"),
    "Escape": ("quit", "quit (files written)"),
}
KEYS = {**MOVE_KEYS, **ACTION_KEYS}


def key_label(code: str) -> str:
    """What a key does, for the page, the help and docs/teleop.md."""
    spec = KEYS[code]
    if code in ACTION_KEYS:
        return spec[1]
    return {"move": "move ", "turn": "turn about ", "relax": ""}[spec[0]] + spec[3]
_KEY_INDEX = {code: i for i, code in enumerate(MOVE_KEYS)}

#: Target speeds (slow, fast): translation [m/s] and rotation [rad/s], gripper side.
SPEEDS = {"slow": (0.01, 0.25), "fast": (0.03, 0.75)}
#: How far the target may lead the handle: [m], [rad].
LEASH = (0.03, 0.5)
#: The hand's wrench bounds [N], [N·m].
MAX_HAND_FORCE = 10.0
MAX_HAND_TORQUE = 0.3
#: A close request lasts this long [s]: the jaws close if they are within the grasp
#: tolerances (position, angle, speed) at a 5 ms tick in that window.
CLOSE_WINDOW = 0.3
#: The live adapter's hold times [s] (see the module docstring).
FIRST_HOLD = 0.55
REPEAT_HOLD = 0.12
#: Gamepad (the standard mapping): axes 0/1 left stick → x/−y... see :func:`gamepad_command`.
GAMEPAD_TRIGGER = 7  # right trigger: close the gripper
GAMEPAD_DEADZONE = 0.1

# discrete-state layout of TeleopHand
_X = slice(0, 12)          # target pose (12-tuple: rotation row-major, position)
_V = slice(12, 18)         # target twist [v; ω] (MTM side, world)
_HELD = slice(18, 18 + len(MOVE_KEYS))
_PAD = slice(_HELD.stop, _HELD.stop + 6)   # stick command [vx vy vz wx wy wz] in [-1, 1]
_FAST, _GUIDANCE, _CLOSE_UNTIL, _QUIT, _TRIGGER = range(_PAD.stop, _PAD.stop + 5)
_ACTION_HELD = slice(_TRIGGER + 1, _TRIGGER + 1 + len(ACTION_KEYS))
_SIZE = _ACTION_HELD.stop
_ACTION_INDEX = {code: _ACTION_HELD.start + i for i, code in enumerate(ACTION_KEYS)}


def check_events(events, name: str = "--input-script") -> list:
    """The events of a script (a list of dicts) checked and sorted by time (stable); a bad
    one is a ValueError naming it."""
    if events is None:
        return []
    if not isinstance(events, list):
        raise ValueError(f"{name} must be a YAML list of events like '- {{t: 0.5, press: KeyW}}'; "
                         f"got a {type(events).__name__}")
    out = []
    for i, ev in enumerate(events):
        where = f"{name} event {i + 1}"
        if not isinstance(ev, dict) or "t" not in ev:
            raise ValueError(f"{where} must be a mapping with a time t [s]; got {ev!r}")
        try:
            if isinstance(ev["t"], bool):
                raise TypeError
            t = float(ev["t"])
        except (TypeError, ValueError):
            raise ValueError(f"{where}: t must be a number of seconds >= 0; got {ev['t']!r}") from None
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"{where}: t must be a number of seconds >= 0; got {ev['t']!r}")
        kinds = [k for k in ("press", "release", "gamepad", "quit") if k in ev]
        extra = set(ev) - {"t", "press", "release", "gamepad", "quit"}
        if len(kinds) != 1 or extra:
            raise ValueError(f"{where} must have t and exactly one of press, release, gamepad, quit; got {ev!r}")
        kind = kinds[0]
        if kind in ("press", "release"):
            if not isinstance(ev[kind], str) or ev[kind] not in KEYS:
                raise ValueError(f"{where}: unknown key {ev[kind]!r} (KeyboardEvent.code); the keys are "
                                 + ", ".join(KEYS))
            out.append({"t": t, kind: ev[kind]})
        elif kind == "quit":
            if ev["quit"] is not True:
                raise ValueError(f"{where}: quit must be true; got {ev['quit']!r}")
            out.append({"t": t, "quit": True})
        else:
            pad = ev["gamepad"]
            if not isinstance(pad, dict) or set(pad) - {"axes", "buttons"}:
                raise ValueError(f"{where}: gamepad must be {{axes: [...], buttons: [...]}}; got {pad!r}")
            try:
                axes, buttons = pad.get("axes", []), pad.get("buttons", [])
                if not (isinstance(axes, list) and isinstance(buttons, list)) or any(
                        isinstance(x, bool) for x in axes + buttons):
                    raise TypeError
                axes, buttons = [float(a) for a in axes], [float(b) for b in buttons]
            except (TypeError, ValueError):
                raise ValueError(f"{where}: gamepad axes and buttons must be lists of numbers; got {pad!r}") from None
            if not all(math.isfinite(a) and -1 <= a <= 1 for a in axes) or not all(
                    math.isfinite(b) and 0 <= b <= 1 for b in buttons):
                raise ValueError(f"{where}: gamepad axes must lie in [-1, 1] and buttons in [0, 1]; got {pad!r}")
            out.append({"t": t, "gamepad": {"axes": axes, "buttons": buttons}})
    out.sort(key=lambda e: e["t"])
    return out


def load_events(path) -> list:
    """The events of an input-script file (YAML; see the module docstring)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ValueError(f"--input-script {path}: cannot be read ({err.strerror})") from None
    try:
        events = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f"--input-script {path}: not YAML ({str(err).splitlines()[0]})") from None
    return check_events(events, f"--input-script {path}")


def dump_events(events) -> str:
    """The YAML text of events, one flow mapping a line (times as Python's repr: exact)."""
    lines = []
    for ev in events:
        t = repr(float(ev["t"]))
        if "press" in ev or "release" in ev:
            kind = "press" if "press" in ev else "release"
            lines.append(f"- {{t: {t}, {kind}: {ev[kind]}}}")
        elif "quit" in ev:
            lines.append(f"- {{t: {t}, quit: true}}")
        else:
            pad = ev["gamepad"]
            lines.append(f"- {{t: {t}, gamepad: {{axes: {[float(a) for a in pad['axes']]}, "
                         f"buttons: {[float(b) for b in pad['buttons']]}}}}}")
    return "\n".join(lines) + "\n" if lines else "[]\n"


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


class ScriptInput:
    """Events from a list (a script or a recorded session), each at the first tick at or after its time."""

    def __init__(self, events):
        self._events = check_events(list(events))
        self._next = 0
        self._quit = False

    def request_quit(self) -> None:
        self._quit = True

    def poll(self, t: float) -> list:
        if self._quit:
            self._quit = False
            return [{"t": t, "quit": True}]
        out = []
        while self._next < len(self._events) and self._events[self._next]["t"] <= t + 1e-9:
            out.append(self._events[self._next])
            self._next += 1
        return out


class MeshcatInput:
    """Events from the page: Meshcat key bindings (a button per key, its label the key map)
    and the gamepad. Clicks become press/release events with the hold times of the module
    docstring; the gamepad's changes become gamepad events."""

    def __init__(self, meshcat, clock=None):
        self._meshcat = meshcat
        # The hold times run on the wall clock: the browser repeats a held key in wall time, and a
        # session may run slower than real time (a tap then still lasts FIRST_HOLD of the person's time).
        self._clock = clock if clock is not None else time.monotonic
        self._buttons = {}
        for code, spec in KEYS.items():
            label = f"{code}: {key_label(code)}"
            meshcat.AddButton(label, code)
            self._buttons[code] = label
        self._clicks = {code: 0 for code in KEYS}
        self._release_at = {}  # held key → release time (the clock's)
        self._pad = None
        self._quit = False

    def request_quit(self) -> None:
        """The next poll ends the session with a quit event (e.g. the page was closed), so that
        a recording of the session ends where it did."""
        self._quit = True

    def poll(self, t: float) -> list:
        out = []
        if self._quit:
            self._quit = False
            return [{"t": t, "quit": True}]
        now = self._clock()
        for code, label in self._buttons.items():
            n = self._meshcat.GetButtonClicks(label)
            if n > self._clicks[code]:
                self._clicks[code] = n
                if code in self._release_at:
                    self._release_at[code] = now + REPEAT_HOLD
                else:
                    self._release_at[code] = now + FIRST_HOLD
                    out.append({"t": t, "press": code})
        for code, t_release in list(self._release_at.items()):
            if now >= t_release - 1e-9:
                del self._release_at[code]
                out.append({"t": t, "release": code})
        pad = self._meshcat.GetGamepad()
        if pad.index is not None:
            state = {"axes": [float(a) for a in pad.axes], "buttons": [float(b) for b in pad.button_values]}
            if state != self._pad:
                self._pad = state
                out.append({"t": t, "gamepad": state})
        elif self._pad is not None:  # disconnected: everything back to rest
            self._pad = None
            out.append({"t": t, "gamepad": {"axes": [], "buttons": []}})
        return out

    def delete_buttons(self):
        for label in self._buttons.values():
            self._meshcat.DeleteButton(label)


class TeleopHand(LeafSystem):
    """The person's virtual hand on the MTM handle (see the module docstring).

    Args:
      source: the event source (``poll(t) -> list of events``): :class:`MeshcatInput` or :class:`ScriptInput`.
      R_c, scale: eq. (18)'s rotation and scale (gripper motion → handle motion).
      stiffness, damping: the coupling's (translational, rotational) pairs.
      period: the input tick [s] (5 ms).
      guidance: whether guidance starts on.
      record: a list the applied events are appended to (or None).

    Ports: inputs ``handle_pose`` (RigidTransform), ``handle_velocity`` (6); outputs
    ``handle_wrench`` (6, world ``[f; τ]``), ``guidance_enable`` (1), ``close_request`` (1),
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
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        self.DeclareVectorOutputPort("handle_wrench", 6, self._calc_wrench,
                                     prerequisites_of_calc={self.xd_ticket(), self._pose_in.ticket(),
                                                            self._twist_in.ticket()})
        self.DeclareVectorOutputPort("guidance_enable", 1,
                                     lambda c, o: o.SetAtIndex(0, self._x(c)[_GUIDANCE]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("close_request", 1,
                                     lambda c, o: o.SetAtIndex(0, float(c.get_time() < self._x(c)[_CLOSE_UNTIL] - 1e-9)),
                                     prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})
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
            if trigger > 0.5 and x[_TRIGGER] < 0.5:
                x[_CLOSE_UNTIL] = t + CLOSE_WINDOW
            x[_TRIGGER] = 1.0 if trigger > 0.5 else 0.0
        else:
            code = ev.get("press") or ev.get("release")
            down = "press" in ev
            if code in MOVE_KEYS:
                x[_HELD.start + _KEY_INDEX[code]] = 1.0 if down else 0.0
                return
            slot = _ACTION_INDEX[code]
            if down and x[slot] < 0.5:  # an action acts on its press, not on a repeated one
                action = ACTION_KEYS[code][0]
                if action == "fast":
                    x[_FAST] = 1.0 - x[_FAST]
                elif action == "guidance":
                    x[_GUIDANCE] = 1.0 - x[_GUIDANCE]
                elif action == "close":
                    x[_CLOSE_UNTIL] = t + CLOSE_WINDOW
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
        X_t = tuple(x[_X].tolist())
        X = pose12(self._pose_in.Eval(context).GetAsMatrix4())
        e = [X_t[9] - X[9], X_t[10] - X[10], X_t[11] - X[11]] + list(rotation_error9(X_t, X))
        V = self._twist_in.Eval(context).tolist()
        w = np.array(hand_coupling(e, V, x[_V].tolist(), self._gains6, (0.0,) * 6, 1.0))
        f, tau = np.linalg.norm(w[:3]), np.linalg.norm(w[3:])
        if f > MAX_HAND_FORCE:
            w[:3] *= MAX_HAND_FORCE / f
        if tau > MAX_HAND_TORQUE:
            w[3:] *= MAX_HAND_TORQUE / tau
        output.SetFromVector(w)


@dataclass
class Session:
    """A teleoperation session's settings (the CLI's options)."""

    headless: bool = False
    events: list | None = None      # an input script: replay it (the page's keys are then ignored)
    record: Path | None = None
    wait_timeout: float | None = None  # [s] for the browser (None: forever)
    close_grace: float = 1.0        # [s] wall time without a page before a live run ends
    realtime_rate: float = 1.0      # the simulator's target rate (0: as fast as it goes; tests)
    out_stream: object = field(default=sys.stdout, repr=False)


#: The jaws' ghost: two plates along the approach axis x_e, either side of the needle (±z_e).
_JAW = (0.008, 0.0016, 0.0008)  # box extents [m] along x_e, y_e, z_e
_GHOST = {"zstar": (0.1, 0.85, 0.2, 0.35), "current": (0.2, 0.45, 1.0, 0.3)}


class _View:
    """What the page shows beyond the arms and needle: the jaws' ghosts at z* and at the
    current grasp, the guidance force arrow at the handle, the hand target, and the cost H,
    the phase and the achieved real-time rate (Meshcat controls). Updated at ~30 Hz."""

    @staticmethod
    def add_controls(meshcat, guidance: bool) -> tuple:
        """The numbers and the status line, below the key map in the page's controls (the
        status is a button whose label is replaced when it changes: it stays last).
        Returns the status labels shown."""
        status = (f"reach | guidance {'on' if guidance else 'off'} | slow",)
        meshcat.AddSlider("H(grasp now)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("H(z*)", 0.0, 1e3, 1e-3, 0.0)
        meshcat.AddSlider("guidance force [N]", 0.0, 50.0, 0.01, 0.0)
        meshcat.AddSlider("real-time rate", 0.0, 5.0, 0.01, 1.0)
        for label in status:
            meshcat.AddButton(label)
        return status

    def __init__(self, meshcat, b, hand, radius: float, mapping, status: tuple):
        from pydrake.geometry import Box, Rgba, Sphere

        self.m, self.b, self.hand, self.radius = meshcat, b, hand, radius
        for name, rgba in _GHOST.items():
            for side in (+1, -1):
                meshcat.SetObject(f"/teleop/{name}/jaw{side:+d}", Box(*_JAW), Rgba(*rgba))
                meshcat.SetTransform(f"/teleop/{name}/jaw{side:+d}", RigidTransform(
                    [-_JAW[0] / 2, 0.0, side * 0.0012]))
            meshcat.SetProperty(f"/teleop/{name}", "visible", False)
        meshcat.SetObject("/teleop/target", Sphere(0.004), Rgba(1.0, 0.6, 0.1, 0.5))
        meshcat.SetObject("/teleop/target_at_jaws", Sphere(0.002), Rgba(1.0, 0.6, 0.1, 0.6))
        self._status = status
        self._mapping = mapping
        self._sent = {}
        self._calls = 0
        from drake_suture.kinematics.grasp import GraspProblem

        sc = b.scenario
        self._problem = GraspProblem(sc.resolved_scene(), sc.num_samples, sc.lam, sc.joint_limits())
        self._window = deque(maxlen=60)
        self.rate = None
        self.min_rate = None
        suture = b.suture
        self._ports = {name: suture.GetOutputPort(name) for name in (
            "grasp", "cost", "rendered_wrench", "phase", "grasp_check", "mtm_handle_pose")}
        self._suture_context = suture.GetMyContextFromRoot(b.context)
        self._hand_context = hand.GetMyContextFromRoot(b.context)

    def _eval(self, name):
        return self._ports[name].Eval(self._suture_context)

    def _changed(self, key, value) -> bool:
        """Whether ``value`` differs from what was last sent under ``key`` (then remembered):
        every message costs the Meshcat thread time on the two shared cores."""
        if self._sent.get(key) == value:
            return False
        self._sent[key] = value
        return True

    def _slider(self, name: str, value: float, digits: int) -> None:
        value = round(value, digits)
        if self._changed(name, value):
            self.m.SetSliderValue(name, value)

    def _pose(self, path: str, X: np.ndarray) -> None:
        if self._changed(path, tuple(np.round(X[:3, :4], 5).ravel())):
            self.m.SetTransform(path, RigidTransform(X))

    def _visible(self, path: str, visible: bool) -> None:
        if self._changed(path + ":visible", visible):
            self.m.SetProperty(path, "visible", visible)

    def update(self, t: float) -> None:
        """The page at this tick: poses every call (~30 Hz), the arrows, the numbers and the
        status every third (~10 Hz); only what changed is sent."""
        from pydrake.geometry import Rgba

        from drake_suture.kinematics.needle import grasp_transform
        from drake_suture.systems.supervisor import PHASES, REACH

        m = self.m
        self._calls += 1
        slow = self._calls % 3 == 1
        now = time.perf_counter()
        self._window.append((now, t))
        phase = int(self._eval("phase")[0])
        reach = phase == REACH
        X_WN = self.b.plant.EvalBodyPoseInWorld(self.b.plant_context, self.b.needle.body).GetAsMatrix4()
        z = np.asarray(self._eval("grasp"))
        show_z = bool(reach and np.all(np.isfinite(z)))
        if show_z:
            self._pose("/teleop/zstar", X_WN @ grasp_transform(np.clip(z, [0, -np.pi / 2], [1, np.pi / 2]), self.radius))
        self._visible("/teleop/zstar", show_z)
        check = np.asarray(self._eval("grasp_check"))
        z_now = np.clip(check[4:6], [0, -np.pi / 2], [1, np.pi / 2]) if reach and np.all(np.isfinite(check[4:6])) else None
        if z_now is not None:
            self._pose("/teleop/current", X_WN @ grasp_transform(z_now, self.radius))
            self._visible("/teleop/current", True)
        elif not reach:
            self._visible("/teleop/current", False)
        R_c, x_c, k = self._mapping.R_c, self._mapping.x_c, self._mapping.scale
        X_t = self.hand.GetOutputPort("target_pose").Eval(self._hand_context).GetAsMatrix4()
        self._pose("/teleop/target", X_t)
        self._pose("/teleop/target_at_jaws", np.vstack([np.c_[np.eye(3), k * R_c.T @ (X_t[:3, 3] - x_c)], [0, 0, 0, 1]]))
        if not slow:
            return
        if len(self._window) >= 2 and self._window[-1][0] - self._window[0][0] > 0.5:
            (w0, t0), (w1, t1) = self._window[0], self._window[-1]
            self.rate = (t1 - t0) / (w1 - w0)
            if len(self._window) == self._window.maxlen:
                self.min_rate = self.rate if self.min_rate is None else min(self.min_rate, self.rate)
            self._slider("real-time rate", self.rate, 2)
            m.SetRealtimeRate(self.rate)
        cost = float(self._eval("cost")[0])
        if math.isfinite(cost):
            self._slider("H(z*)", cost, 3)
        if z_now is not None:  # H of the grasp the jaws would take now
            now_cost = self._problem.evaluate(z_now, gradient=False).cost
            self._slider("H(grasp now)", now_cost if math.isfinite(now_cost) else 1e3, 3)
        f = np.asarray(self._eval("rendered_wrench"))[:3]
        fn = float(np.linalg.norm(f))
        self._slider("guidance force [N]", fn, 2)
        if self._changed("force", tuple(np.round(f, 2))):
            p = self._eval("mtm_handle_pose").translation()
            tip = p + 0.005 * f  # 5 mm per N
            if fn > 1e-3:
                u = f / fn
                side = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
                side *= 0.3 * 0.005 * fn / np.linalg.norm(side)
                back = tip - 0.4 * 0.005 * f
                pts = np.column_stack([p, tip, back + side, tip, back - side])
            else:
                pts = np.column_stack([p, p])
            m.SetLine("/teleop/guidance_force", pts, 3.0, Rgba(0.9, 0.1, 0.1, 1.0))
            # the same arrow on the PSM side (eq. 18's map), where the person looks
            m.SetLine("/teleop/guidance_force_at_jaws", k * R_c.T @ (pts - x_c[:, None]), 3.0, Rgba(0.9, 0.1, 0.1, 1.0))
        behind = self.rate is not None and self.rate < 0.95
        status = (f"{PHASES[phase]} | guidance {'on' if self.hand.guidance_on(self._hand_context) else 'off'}"
                  f" | {'fast' if self.hand.fast(self._hand_context) else 'slow'}",)
        if behind:
            status += (f"BEHIND REAL TIME: {0.1 * math.floor(10 * self.rate):.1f}x",)
        if status != self._status:
            for label in self._status:
                m.DeleteButton(label)
            for label in status:
                m.AddButton(label)
            self._status = status


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def check_record_path(path) -> Path:
    """``--record``'s file: its folder must exist and it must not be a folder."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--record {path}: is a folder; give a file name (e.g. session.yaml)")
    if not path.parent.is_dir():
        raise ValueError(f"--record {path}: the folder {path.parent} does not exist")
    return path


def run_teleop(scenario, out, session: Session, meshcat=None, plots: bool = True):
    """Runs a teleoperation session of ``scenario`` (see the module docstring) and writes
    ``summary.json``, the figures and ``inputs.yaml`` (the applied events) into ``out`` (an
    :class:`~drake_suture.results.files.OutputFolder`), and the events into ``session.record``.
    Returns the :class:`~drake_suture.run.RunResult`; its summary has a ``teleop`` section."""
    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator

    from drake_suture import run as run_module
    from drake_suture.diagram import scene_mapping

    scenario.validate()
    scenario, state, optimizer_start = run_module.prepare(scenario)  # as run: the reachability check, z0
    say = session.out_stream
    if meshcat is None:
        meshcat = Meshcat()
    scene = scenario.resolved_scene()
    mapping = scene_mapping(scene, scenario.operator.intended_grasp, scenario.reach_start_offset)
    source = ScriptInput(session.events) if session.events is not None else None
    live = MeshcatInput(meshcat)  # the key map is shown in the page in either case
    status = _View.add_controls(meshcat, scenario.guidance)
    active = source if source is not None else live
    record: list = []
    holder = {}

    def connect(builder, suture):
        hand = builder.AddSystem(TeleopHand(
            active, mapping.R_c, mapping.scale, scenario.operator.stiffness, scenario.operator.damping,
            period=scenario.guidance_period, guidance=scenario.guidance, record=record))
        builder.Connect(suture.GetOutputPort("mtm_handle_pose"), hand.GetInputPort("handle_pose"))
        builder.Connect(suture.GetOutputPort("mtm_handle_velocity"), hand.GetInputPort("handle_velocity"))
        builder.Connect(hand.GetOutputPort("handle_wrench"), suture.GetInputPort("mtm.handle_wrench"))
        builder.Connect(hand.GetOutputPort("guidance_enable"), suture.GetInputPort("guidance_enable"))
        builder.Connect(hand.GetOutputPort("close_request"), suture.GetInputPort("close_request"))
        from pydrake.systems.primitives import LogVectorOutput

        g = scenario.guidance_period
        holder["hand"] = hand
        holder["loggers"] = {
            "target_velocity": LogVectorOutput(hand.GetOutputPort("target_velocity"), builder, publish_period=g),
            "target_lead": LogVectorOutput(hand.GetOutputPort("target_lead"), builder, publish_period=g),
            "handle_velocity": LogVectorOutput(suture.GetOutputPort("mtm_handle_velocity"), builder,
                                               publish_period=g)}

    b = run_module.build(scenario, meshcat, operator=None, connect=connect, record=False)
    hand = holder["hand"]
    hand_context = hand.GetMyContextFromRoot(b.context)
    view = _View(meshcat, b, hand, scene.radius, mapping, status)
    centre = np.asarray(scene.stitch.c, float)  # closer than run's view: the jaws and the needle
    meshcat.SetCameraPose(camera_in_world=centre + [0.12, -0.2, 0.1], target_in_world=centre)
    print(f"teleop: Meshcat at {meshcat.web_url()}", file=say, flush=True)
    print("teleop: keys " + "; ".join(f"{c} {key_label(c)}" for c in KEYS), file=say, flush=True)
    if not session.headless:
        print("teleop: waiting for a browser to open that page ...", file=say, flush=True)
        start = time.perf_counter()
        while meshcat.GetNumActiveConnections() == 0:
            if session.wait_timeout is not None and time.perf_counter() - start > session.wait_timeout:
                raise RuntimeError(f"no browser opened {meshcat.web_url()} within {session.wait_timeout:g} s")
            time.sleep(0.05)
        print("teleop: browser connected; running at real time", file=say, flush=True)

    p_start = b.suture.GetOutputPort("mtm_handle_pose").Eval(b.suture.GetMyContextFromRoot(b.context)).translation().copy()
    simulator = Simulator(b.diagram, b.context)
    simulator.set_target_realtime_rate(session.realtime_rate)
    ended = {"by": None, "t": None}
    ticks = [0]
    page_gone = [None]
    closed = [None]  # when the page was found closed (simulated time)

    def tick(root_context):
        t = root_context.get_time()
        if hand.quit_requested(hand_context):
            ended.update(by="page_closed" if closed[0] is not None else "quit", t=t)
            return EventStatus.ReachedTermination(hand, "quit")
        ticks[0] += 1
        if ticks[0] % 7 == 0:  # 35 ms: the page at ~30 Hz
            view.update(t)
            if not session.headless:
                if meshcat.GetNumActiveConnections() == 0:
                    now = time.perf_counter()
                    page_gone[0] = page_gone[0] or now
                    if now - page_gone[0] > session.close_grace and closed[0] is None:
                        closed[0] = t
                        active.request_quit()  # through the input path: a recording ends here too
                else:
                    page_gone[0] = None
        return None

    simulator.set_monitor(run_module.make_monitor(b, state, tick))
    try:
        wall = run_module.advance(b, simulator, state, stop=lambda: ended["by"] is not None)
    finally:
        if session.record is not None:
            _write_text_atomic(session.record, dump_events(record))
    if ended["by"] is None:
        ended.update(by="aborted" if state.aborted else "done", t=float(b.context.get_time()))
    result = run_module.summarize(b, state, wall)
    result.summary["optimizer"]["start"] = optimizer_start
    s = result.summary
    logs = {name: (lg.FindLog(b.context).sample_times().copy(), lg.FindLog(b.context).data().T.copy())
            for name, lg in holder["loggers"].items()}
    v_target = logs["target_velocity"][1]
    v_handle = logs["handle_velocity"][1]
    applied = result.logs["applied_wrench"][1]
    rendered = result.logs["rendered_wrench"][1]
    rtf = s.get("real_time_factor")
    s["teleop"] = {
        "ended_by": ended["by"], "ended_at_s": ended["t"], "input": "script" if source is not None else "page",
        "input_events": len(record), "target_realtime_rate": session.realtime_rate,
        "kept_real_time": bool(rtf is not None and rtf >= 0.95 * session.realtime_rate),
        "min_windowed_realtime_rate": view.min_rate,
        "max_target_speed_m_s": float(np.max(np.linalg.norm(v_target[:, :3], axis=1))) if len(v_target) else 0.0,
        "max_target_angular_speed_rad_s": float(np.max(np.linalg.norm(v_target[:, 3:], axis=1))) if len(v_target) else 0.0,
        "max_target_lead_m": float(np.max(logs["target_lead"][1][:, 0])) if len(v_target) else 0.0,
        "max_target_lead_rad": float(np.max(logs["target_lead"][1][:, 1])) if len(v_target) else 0.0,
        "max_handle_speed_m_s": float(np.max(np.linalg.norm(v_handle[:, :3], axis=1))) if len(v_handle) else 0.0,
        "max_hand_force_n": float(np.max(np.linalg.norm(applied[:, :3], axis=1))) if len(applied) else 0.0,
        "max_hand_torque_nm": float(np.max(np.linalg.norm(applied[:, 3:], axis=1))) if len(applied) else 0.0,
        "max_rendered_force_n": float(np.max(np.linalg.norm(rendered[:, :3], axis=1))) if len(rendered) else 0.0,
        "max_rendered_torque_nm": float(np.max(np.linalg.norm(rendered[:, 3:], axis=1))) if len(rendered) else 0.0,
        "handle_position_final": b.suture.GetOutputPort("mtm_handle_pose").Eval(
            b.suture.GetMyContextFromRoot(b.context)).translation().tolist(),
        "handle_position_start": p_start.tolist(),
        "handle_displacement_key_axes_m": None,
        "limits": {"target_speed_m_s": SPEEDS["fast"][0] / mapping.scale, "target_angular_speed_rad_s": SPEEDS["fast"][1],
                   "hand_force_n": MAX_HAND_FORCE, "hand_torque_nm": MAX_HAND_TORQUE,
                   "target_lead_m": LEASH[0], "target_lead_rad": LEASH[1],
                   "rendered_force_n": scenario.wrench_limits.max_force,
                   "rendered_torque_nm": scenario.wrench_limits.max_torque},
    }
    tel = s["teleop"]
    tel["handle_displacement_key_axes_m"] = (  # the handle's motion in the keys' (world, gripper-side) axes
        mapping.scale * mapping.R_c.T @ (np.asarray(tel["handle_position_final"]) - p_start)).tolist()
    if ended["by"] in ("quit", "page_closed"):
        s["events"] = [e for e in s["events"] if e.get("event") != "reach_timeout"]
        s["events"].append({"t": ended["t"], "event": ended["by"]})
        s["outcome_detail"] = (f"the session ended ({ended['by'].replace('_', ' ')}) at t = {ended['t']:.3f} s; "
                               + s["outcome_detail"])
    if not s["teleop"]["kept_real_time"] and session.realtime_rate > 0:
        s["teleop"]["warning"] = (f"the machine did not keep real time: {rtf:.2f}x on average (target 1x); "
                                  "the person saw the arms slower than they would move")
    if out is not None:
        folder = out.path
        run_module._write_outputs(result, scenario, folder, None, plots)
        (folder / "inputs.yaml").write_text(dump_events(record))
        out.commit()
    live.delete_buttons()
    return result


def _cmd_teleop(args) -> int:
    from drake_suture.cli import _scenario
    from drake_suture.results.files import OutputFolder, dumps

    extra = [f"reach_timeout: {float(args.reach_timeout)!r}"]
    if not (math.isfinite(args.reach_timeout) and 0 < args.reach_timeout <= 30):
        raise ValueError(f"--reach-timeout must lie in (0, 30] s; got {args.reach_timeout:g}")
    if args.no_guidance:
        extra.append("guidance: false")
    scenario = _scenario(args, *extra)
    events = load_events(args.input_script) if args.input_script else None
    record = check_record_path(args.record) if args.record else None
    if record is not None and Path(args.out).resolve() in record.resolve().parents:
        raise ValueError(f"--record {args.record} is inside --out {args.out}, which the session's files replace "
                         "as a whole: put the recording elsewhere (inputs.yaml in --out holds the events anyway)")
    if args.wait_timeout is not None and not (math.isfinite(args.wait_timeout) and args.wait_timeout > 0):
        raise ValueError(f"--wait-timeout must be > 0 s; got {args.wait_timeout:g}")
    if args.port is not None and not 7000 <= args.port <= 7099:
        raise ValueError(f"--port must lie in [7000, 7099] (Meshcat's range); got {args.port}")
    out = OutputFolder(args.out, "--out")  # checked before anything is simulated
    with out:  # (any failure: the folder keeps its previous contents)
        from pydrake.geometry import Meshcat, MeshcatParams

        params = MeshcatParams()
        params.host = "localhost"
        if args.port is not None:
            params.port = args.port
        meshcat = Meshcat(params)
        session = Session(headless=args.headless, events=events, record=record, wait_timeout=args.wait_timeout)
        result = run_teleop(scenario, out, session, meshcat=meshcat, plots=not args.no_plots)
    s = result.summary
    print(dumps({key: s[key] for key in ("scenario", "outcome", "outcome_reason", "grasp_z", "stitch_progress_final",
                                         "sim_time_s", "wall_time_s", "real_time_factor")} | {
        "ended_by": s["teleop"]["ended_by"], "input_events": s["teleop"]["input_events"]}))
    if "warning" in s["teleop"]:
        print(f"teleop: warning: {s['teleop']['warning']}", file=sys.stderr)
    print(f"wrote {out.target / 'summary.json'}, inputs.yaml" + ("" if args.no_plots else " and the figures")
          + f" in {out.target}/" + (f"; the session's events in {record}" if record else ""))
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" and s["outcome_reason"] != "stitch_incomplete" else 0


def register(subparsers) -> None:
    """Adds the ``teleop`` subcommand."""
    import argparse

    keys = "\n".join(f"  {c:8s} {key_label(c)}" for c in KEYS)
    p = subparsers.add_parser(
        "teleop", help="guided teleoperation by a person in the browser (Meshcat), at real time",
        description="Starts Meshcat, prints its URL, waits for a browser and runs the scenario at real time "
                    "with the person's keys (or gamepad) driving a hand target coupled to the MTM handle.",
        epilog="keys (KeyboardEvent.code; moves along the world axes of the scene, turns about the jaws' own axes):\n" + keys,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", metavar="NAME", help="a scenario of the scenarios file (shipped: exp1, exp2, exp3)")
    p.add_argument("--scenario-file", metavar="FILE", help="a YAML file of named scenarios (default: the shipped one)")
    p.add_argument("--override", metavar="YAML", help="YAML overrides of the scenario")
    p.add_argument("--out", default="out_teleop", help="output folder (default: out_teleop)")
    p.add_argument("--record", metavar="FILE", help="save the session's input events (YAML) to FILE")
    p.add_argument("--input-script", metavar="FILE",
                   help="replay input events from FILE (YAML list: - {t: 0.5, press: KeyW}); the page's keys are ignored")
    p.add_argument("--headless", action="store_true", help="do not wait for a browser (tests, replays)")
    p.add_argument("--reach-timeout", type=float, default=30.0,
                   help="the reach's time limit [s], in (0, 30] (default 30: a person takes longer than the script)")
    p.add_argument("--no-guidance", action="store_true", help="start with the guidance off (G toggles it)")
    p.add_argument("--port", type=int, help="Meshcat's port, in [7000, 7099] (default: the first free one)")
    p.add_argument("--wait-timeout", type=float, default=None, help="give up waiting for a browser after this [s]")
    p.add_argument("--no-plots", action="store_true", help="write summary.json only (no figures)")
    p.set_defaults(func=_cmd_teleop)


__all__ = ["ACTION_KEYS", "KEYS", "LEASH", "MAX_HAND_FORCE", "MAX_HAND_TORQUE", "MOVE_KEYS", "MeshcatInput",
           "ScriptInput", "Session", "SPEEDS", "TeleopHand", "check_events", "dump_events", "gamepad_command",
           "load_events", "register", "run_teleop"]
