"""The summary's figures of the PSM against the dVRK hardware (issue 11): joint range and stitch speeds.

:func:`limit_summary` reads a run's logs only (``{name: (times, data)}``, as
:func:`drake_suture.run.run_scenario` keeps them) and its scenario, and returns
the summary keys below, whatever limit set the run used:

- ``psm_joint_limits``, ``stitch_timing``: the scenario's choices;
- ``hardware_limit_excursion`` (6): how far each PSM joint went beyond the dVRK's
  range (``psm.DVRK``) over the whole run, from the plant's joint positions
  (rad; joint 3 in m; 0 when inside);
- ``stitch_speed_fraction_of_limit`` (6): the peak joint speed of the plant over
  the stitch proper (after the post-grasp alignment) over the dVRK's joint
  velocity limit ``psm.VELOCITY_LIMITS`` (0 when there was no stitch);
- ``stitch_duration_s``: the duration the stitch executor chose (the scene's for
  ``fixed`` timing; None when there was no stitch).
"""

from __future__ import annotations

import numpy as np

from drake_suture import psm


def limit_summary(logs: dict, scenario) -> dict:
    """The hardware-limit keys of a run's summary (see the module docstring)."""
    _, x_psm = logs["psm_state"]
    q, v = x_psm[:, :6], x_psm[:, 6:]
    stitching = logs["stitching"][1][:, 0] > 0.5
    active = logs["stitch_active"][1][:, 0] > 0.5
    peak_speed = np.abs(v[stitching]).max(axis=0) if stitching.any() else np.zeros(6)
    durations = logs["stitch_duration"][1][:, 0]
    excursion = psm.DVRK.excursion(q).max(axis=0) if len(q) else np.zeros(6)
    return {
        "psm_joint_limits": scenario.psm_joint_limits,
        "stitch_timing": scenario.stitch_timing,
        "stitch_duration_s": float(durations[-1]) if active.any() and len(durations) else None,
        "hardware_limit_excursion": excursion.tolist(),
        "stitch_speed_fraction_of_limit": (peak_speed / psm.VELOCITY_LIMITS).tolist() if stitching.any() else None,
    }


__all__ = ["limit_summary"]
