"""The person at the console in a run, from the logs: presence, hands on the handle, the jaws' closes.

:func:`console_summary` gives the summary's keys and the events of the operator-present sensor
(``operator_absent_spans_s``), of the hands-off detection (``hands_off_spans_s``) and of the
jaws (``jaw_closes``: every close the operator commanded, on the needle or on nothing;
``closed_on_nothing``: how many closed on nothing). :func:`closed_on_nothing_message` is the
line a person is told when a pinch closed the jaws on nothing (the teleoperation page shows it).
"""

from __future__ import annotations

import numpy as np


def spans(mask, t) -> list[list[float]]:
    """[start, end] times of the True runs of ``mask`` sampled at ``t``."""
    out, start = [], None
    for ti, m in zip(t, mask):
        if m and start is None:
            start = ti
        if not m and start is not None:
            out.append([float(start), float(ti)])
            start = None
    if start is not None:
        out.append([float(start), float(t[-1])])
    return out


def closed_on_nothing_message(position_error: float, angle_error: float, speed: float, tolerances) -> str:
    """What a person is told when the pinch closed the jaws outside the grasp tolerances
    ``(position m, angle rad, speed m/s)``: how far the jaws were from a grasp, and what to do."""
    tol_p, tol_a, tol_v = tolerances
    misses = []
    if not position_error < tol_p:
        misses.append(f"{position_error * 1e3:.1f} mm from the needle (tolerance {tol_p * 1e3:g} mm)")
    if not angle_error < tol_a:
        misses.append(f"{angle_error:.3f} rad off the needle (tolerance {tol_a:g} rad)")
    if not speed < tol_v:
        misses.append(f"moving at {speed * 1e3:.1f} mm/s (tolerance {tol_v * 1e3:g} mm/s)")
    return ("the jaws closed on nothing: they were " + ", ".join(misses or ["outside the grasp tolerances"])
            + "; open the gripper and pinch again on the needle")


def console_summary(scenario, logs) -> tuple[dict, list]:
    """The summary's console keys and their events (see the module docstring), from the logs."""
    t = logs["operator_present"][0]
    present, on, jaws, command, check, observed = (logs[name][1] for name in (
        "operator_present", "hand_on_handle", "jaws", "grasp_command", "grasp_check", "observed_hand_wrench"))
    tg = logs["grasp_command"][0]
    events = []
    absent = spans(present[:, 0] < 0.5, t)
    for a, b in absent:
        events.append({"t": a, "event": "operator_away", "detail": "the console's operator-present sensor "
                       "reads 0: no guidance rendered, the PSM holds (a carry or stitch under way comes to rest), "
                       "no grasp or stitch starts"})
        if b < t[-1] or present[-1, 0] > 0.5:
            events.append({"t": b, "event": "operator_back"})
    off = spans(on[:, 0] < 0.5, t)
    for a, b in off:
        k = int(np.searchsorted(t, a))
        events.append({"t": a, "event": "hands_off", "detail": "no hand on the MTM handle: the force observer "
                       f"reads {np.linalg.norm(observed[k, :3]):.3f} N while the handle moves "
                       "(detected from the estimate and the handle's motion): the guidance fades out"})
        if on[-1, 0] > 0.5 or b < t[-1]:
            events.append({"t": b, "event": "hands_on"})
    tolerances = (scenario.grasp_position_tolerance, scenario.grasp_angle_tolerance, scenario.grasp_speed_tolerance)
    closes = []
    misses = np.flatnonzero(np.diff(np.r_[0.0, jaws[:, 1]]) > 0.5)
    for k in misses:
        e_p, e_a, v = (float(x) for x in check[k, :3])
        closes.append({"t": float(t[k]), "on_needle": False, "position_error_m": e_p, "angle_error_rad": e_a,
                       "speed_m_s": v})
        events.append({"t": float(t[k]), "event": "jaws_closed_on_nothing",
                       "detail": closed_on_nothing_message(e_p, e_a, v, tolerances)})
    grasped = np.flatnonzero(command[:, 0] > 0.5)
    if len(grasped) and not scenario.start_grasped:
        t_grasp = float(command[grasped[0], 1])
        k = int(np.argmin(np.abs(tg - t_grasp)))
        closes.append({"t": round(t_grasp, 9), "on_needle": True, "position_error_m": float(check[k, 0]),
                       "angle_error_rad": float(check[k, 1]), "speed_m_s": float(check[k, 2])})
    closes.sort(key=lambda c: c["t"])
    keys = {"operator_absent_spans_s": absent, "hands_off_spans_s": off, "jaw_closes": closes,
            "closed_on_nothing": int(len(misses))}
    return keys, events


__all__ = ["closed_on_nothing_message", "console_summary", "spans"]
