"""Where a teleoperation session's input events come from: scripts, recordings and the page.

One input path serves live keys, recorded sessions and scripts: the events of
:mod:`drake_suture.systems.teleop_hand` (``{t, press: CODE}``, ``{t, release: CODE}``,
``{t, gamepad: {axes, buttons}}``, ``{t, quit: true}``), applied by the hand at the 5 ms
tick at or after ``t``. A source has ``poll(t) -> list of events`` and ``request_quit()``.

Meshcat's key bindings deliver key-*down* clicks only (the browser repeats them while a key
is held, after an initial delay of about 0.5 s, then about 30 per second), so the live
adapter (:class:`MeshcatInput`) turns clicks into these events: the first click of a key is
a press, and the key is released when no click came for :data:`FIRST_HOLD` (0.55 s, longer
than the browser's initial repeat delay) after the first click, or :data:`REPEAT_HOLD`
(0.12 s, four repeat intervals) after a repeat, both in wall time (the browser's clock: a
session slower than real time still sees each tap as the person made it; two taps of one
key closer than 0.55 s count as one). A tap is therefore a bounded nudge of 0.55 s at the
current speed (5.5 mm slow, 16.5 mm fast); a held key moves the target steadily and stops
within 0.12 s of its release.

The events the hand applied are what ``--record`` saves (with the tick times at which they
were applied), so that replaying them (``--input-script``, :class:`ScriptInput`) applies the
same events at the same ticks: the same session, the same summary.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from drake_suture.systems.teleop_hand import KEYS, key_label

#: The live adapter's hold times [s], wall time (see the module docstring).
FIRST_HOLD = 0.55
REPEAT_HOLD = 0.12


def check_events(events, name: str = "--input-script") -> list:
    """The events of a script (a list of dicts) checked; a bad one is a ValueError naming it
    by its 1-based index. They must be in time order (equal times keep their order): a script
    is a recording or a person's plan, and one out of order is a mistake, not a shuffle."""
    if events is None:
        return []
    if not isinstance(events, list):
        raise ValueError(f"{name} must be a YAML list of events like '- {{t: 0.5, press: KeyW}}'; "
                         f"got a {type(events).__name__}")
    out = []
    for i, ev in enumerate(events):
        where = f"{name} event {i + 1}"
        if out and isinstance(ev, dict) and _number(ev.get("t")) is not None and _number(ev["t"]) < out[-1]["t"]:
            raise ValueError(f"{where}: t {_number(ev['t']):g} s comes before event {i}'s {out[-1]['t']:g} s; "
                             "a script's events must be in time order")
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
    return out


def _number(value):
    """``value`` as a float when it is a number (not a bool), else None."""
    if isinstance(value, bool):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def load_events(path) -> list:
    """The events of an input-script file (YAML: a list of the events of the module docstring)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ValueError(f"--input-script {path}: cannot be read ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"--input-script {path}: not a text file (byte {err.object[err.start]:#04x} at offset "
                         f"{err.start} is not UTF-8); a script is YAML text") from None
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

    def forget_clicks(self) -> None:
        """Clicks so far are not input (keys pressed before the session started)."""
        for code, label in self._buttons.items():
            self._clicks[code] = self._meshcat.GetButtonClicks(label)

    def delete_buttons(self):
        for label in self._buttons.values():
            self._meshcat.DeleteButton(label)


def check_record_path(path) -> Path:
    """``--record``'s file: its folder must exist and it must not be a folder."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--record {path}: is a folder; give a file name (e.g. session.yaml)")
    if not path.parent.is_dir():
        raise ValueError(f"--record {path}: the folder {path.parent} does not exist")
    return path


__all__ = ["FIRST_HOLD", "REPEAT_HOLD", "MeshcatInput", "ScriptInput", "check_events", "check_record_path",
           "dump_events", "load_events"]
