"""Time laws: how a motion's path parameter advances with normalized time.

The minimum-jerk profile ``σ(τ) = 10 τ³ − 15 τ⁴ + 6 τ⁵`` (zero velocity and acceleration at
both ends; its peak rate ``max dσ/dτ = 15/8`` at τ = 1/2) times the simulated hand's reach and
the post-grasp alignment.
"""

from __future__ import annotations

import numpy as np

#: The minimum-jerk profile's peak rate, ``max dσ/dτ`` (at τ = 1/2).
MIN_JERK_PEAK_RATE = 15.0 / 8.0


def minimum_jerk(tau):
    """``(σ, dσ/dτ)`` of the minimum-jerk profile at ``tau`` clipped to [0, 1]: plain floats for
    a float (the 1 kHz loop's path), arrays for anything else; one formula for both."""
    if isinstance(tau, float):
        t = min(max(tau, 0.0), 1.0)
    else:
        t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return 10 * t**3 - 15 * t**4 + 6 * t**5, 30 * t**2 - 60 * t**3 + 30 * t**4


__all__ = ["minimum_jerk", "MIN_JERK_PEAK_RATE"]
