"""Time laws: how a motion's path parameter advances with normalized time.

The minimum-jerk profile ``σ(τ) = 10 τ³ − 15 τ⁴ + 6 τ⁵`` (zero velocity and acceleration at
both ends; its peak rate ``max dσ/dτ = 15/8`` at τ = 1/2) times the simulated hand's reach and
the post-grasp alignment.

The stitch's time law (:class:`TimeLaw`, a scenario's ``stitch_profile``) is one of
:data:`STITCH_PROFILES`, each with ``σ(0) = 0``, ``σ(1) = 1``:

- ``constant``: ``σ = τ`` — the paper's uniform stitch; it starts and stops with a
  velocity step (an unbounded acceleration at both ends);
- ``trapezoid``: constant acceleration over the first and last ``blend`` of the duration,
  constant rate between — the trapezoidal velocity profile the dVRK's own joint
  trajectories follow (sawIntuitiveResearchKit's ``move_jp`` runs Reflexxes Type II, an
  acceleration-limited, time-synchronized trapezoid: ``mtsIntuitiveResearchKitArm.cpp``);
  peak rate ``1 / (1 − b)``, peak acceleration ``1 / (b (1 − b))``;
- ``quintic``: the minimum-jerk profile above (zero velocity and acceleration at both
  ends); peak rate ``15/8``, peak acceleration ``10/√3``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


#: The stitch's time laws (a scenario's ``stitch_profile``).
STITCH_PROFILES = ("constant", "trapezoid", "quintic")
#: The minimum-jerk profile's peak ``|d²σ/dτ²|`` (at τ = 1/2 ∓ √3/6).
MIN_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class TimeLaw:
    """A stitch time law ``σ(τ)`` on ``τ ∈ [0, 1]`` (see the module docstring).

    Attributes:
      name: one of :data:`STITCH_PROFILES`.
      blend: the trapezoid's acceleration (and deceleration) phase, a fraction of the
        duration in ``(0, 0.5]`` (0.5: a triangle); the other profiles ignore it.
    """

    name: str = "trapezoid"
    blend: float = 0.1

    def __post_init__(self):
        if self.name not in STITCH_PROFILES:
            raise ValueError(f"stitch_profile must be one of {', '.join(map(repr, STITCH_PROFILES))}; got {self.name!r}")
        if not (isinstance(self.blend, (int, float)) and math.isfinite(self.blend) and 0.0 < self.blend <= 0.5):
            raise ValueError(f"stitch_blend must be in (0, 0.5]; got {self.blend!r}")

    @property
    def peak_rate(self) -> float:
        """``max dσ/dτ``."""
        return {"constant": 1.0, "trapezoid": 1.0 / (1.0 - self.blend), "quintic": MIN_JERK_PEAK_RATE}[self.name]

    @property
    def peak_acceleration(self) -> float:
        """``max |d²σ/dτ²|`` (inf for ``constant``: its velocity steps at both ends)."""
        b = self.blend
        return {"constant": math.inf, "trapezoid": 1.0 / (b * (1.0 - b)),
                "quintic": MIN_JERK_PEAK_ACCELERATION}[self.name]

    def sigma(self, tau: float) -> tuple[float, float]:
        """``(σ, dσ/dτ)`` at ``tau`` clipped to [0, 1], as plain floats (the 1 kHz loop's path)."""
        t = min(max(float(tau), 0.0), 1.0)
        if self.name == "constant":
            return t, 1.0
        if self.name == "quintic":
            return minimum_jerk(t)
        b = self.blend
        a = 1.0 / (b * (1.0 - b))
        if t < b:
            return 0.5 * a * t * t, a * t
        if t > 1.0 - b:
            r = 1.0 - t
            return 1.0 - 0.5 * a * r * r, a * r
        return (t - 0.5 * b) / (1.0 - b), 1.0 / (1.0 - b)

    def samples(self, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(σ, dσ/dτ, d²σ/dτ²)`` at the array ``tau`` clipped to [0, 1] (``constant``'s
        acceleration reads 0: its steps at the ends are impulses, not samples)."""
        t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
        if self.name == "constant":
            return t.copy(), np.ones_like(t), np.zeros_like(t)
        if self.name == "quintic":
            s, ds = minimum_jerk(t)
            return s, ds, 60 * t - 180 * t**2 + 120 * t**3
        b = self.blend
        a = 1.0 / (b * (1.0 - b))
        head, tail = t < b, t > 1.0 - b
        r = 1.0 - t
        s = np.where(head, 0.5 * a * t * t, np.where(tail, 1.0 - 0.5 * a * r * r, (t - 0.5 * b) / (1.0 - b)))
        ds = np.where(head, a * t, np.where(tail, a * r, 1.0 / (1.0 - b)))
        dds = np.where(head, a, np.where(tail, -a, 0.0))
        return s, ds, dds


__all__ = ["minimum_jerk", "MIN_JERK_PEAK_RATE", "MIN_JERK_PEAK_ACCELERATION", "STITCH_PROFILES", "TimeLaw"]
