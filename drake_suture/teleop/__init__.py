"""Guided teleoperation by a person, in the browser, at real time (``drake-suture teleop``).

The person's keys (or a gamepad's sticks) move a virtual hand target coupled to the MTM
handle (:mod:`drake_suture.systems.teleop_hand`), so that the MTM's guidance pulls the
handle off the target and the person feels it. The parts:

- :mod:`~drake_suture.teleop.events`: the input events, from a script, a recording or the
  page (Meshcat's key bindings and the gamepad), and their YAML files;
- :mod:`~drake_suture.teleop.view`: what the page shows beyond the arms and the needle;
- :mod:`~drake_suture.teleop.session`: :func:`run_teleop`, a session end to end.
"""

from drake_suture.systems.teleop_hand import (ACTION_KEYS, KEYS, LEASH, MAX_HAND_FORCE, MAX_HAND_TORQUE,
                                              MOVE_KEYS, SPEEDS, TeleopHand, gamepad_command, key_label)
from drake_suture.teleop.events import (FIRST_HOLD, REPEAT_HOLD, MeshcatInput, ScriptInput, check_events,
                                       check_record_path, dump_events, load_events)
from drake_suture.teleop.session import Session, run_teleop

__all__ = ["ACTION_KEYS", "FIRST_HOLD", "KEYS", "LEASH", "MAX_HAND_FORCE", "MAX_HAND_TORQUE",
           "MOVE_KEYS", "REPEAT_HOLD", "SPEEDS", "MeshcatInput", "ScriptInput", "Session", "TeleopHand",
           "check_events", "check_record_path", "dump_events", "gamepad_command", "key_label", "load_events",
           "run_teleop"]
