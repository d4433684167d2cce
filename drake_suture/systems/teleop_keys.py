"""The person's key map in guided teleoperation: what each key does (plain data, so that the
command line's help can print it without loading the simulation)."""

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
#: Action keys: code → (action, label); each acts on its press, but the pinch, which lasts while
#: its key is held (the MTM gripper closed, then open again on the release).
ACTION_KEYS = {
    "KeyF": ("fast", "speed slow/fast"),
    "KeyG": ("guidance", "guidance on/off"),
    "Space": ("pinch", "pinch the MTM gripper while held (the jaws close)"),
    "KeyP": ("presence", "at the console ↔ away (the operator-present sensor)"),
    "Escape": ("quit", "quit (files written)"),
}
KEYS = {**MOVE_KEYS, **ACTION_KEYS}


def key_label(code: str) -> str:
    """What a key does, for the page, the help and the docs."""
    spec = KEYS[code]
    if code in ACTION_KEYS:
        return spec[1]
    return {"move": "move ", "turn": "turn about ", "relax": ""}[spec[0]] + spec[3]


__all__ = ["MOVE_KEYS", "ACTION_KEYS", "KEYS", "key_label"]
