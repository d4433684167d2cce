"""Whether a hand holds the MTM handle, from measured signals only.

The MTM has no grip sensor, and the guidance must not carry a released handle to the grasp:
a handle the guidance moves with nobody holding it is exactly the robot moving itself. What
tells the two apart is the wrench the hand applies, as the force observer estimates it from
joint data (:class:`~drake_suture.systems.observer.ForceObserver`), against the handle's
motion (``mtm.measured_cv``): a hand on a moving handle resists it at least with its own
damping (a hand's is 5–50 N·s/m), so ``|f̂| ≥ D_min |v|``; a released handle moves under the
rendered impedance alone, ``f̂ ≈ 0``. Every ``period`` (5 ms):

- *carried*: the handle moves faster than ``min_speed`` and ``|f̂| < D_min |v|`` (translation);
- *held*: ``|f̂| > grip_force`` — somebody pushes or pulls the handle.

The hand reads as off once the handle has been carried for ``detect_time`` without a break,
and as on again at the first tick it is held. A hand resting on a still handle without force
reads as whatever it read last: nothing is moving, and the guidance waits for a push to resume.
A hand so limp that it neither damps nor pushes (zero damping, following the cues completely)
cannot be told from no hand, and reads as off.

Inputs: ``human_wrench`` (6, world ``[f; τ]``: the estimate of the wrench the hand applies),
``handle_velocity`` (6, ``[v; ω]`` world). Output: ``hand_on_handle`` (1: 1 held, 0 off).
"""

from __future__ import annotations

import math

from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.systems.arguments import positive_period

#: The thresholds (see the module docstring): a damping below a human hand's [N·s/m], a
#: speed [m/s] and a force [N] above the observer's error on the MTM's model, the time the
#: handle must be carried [s].
MIN_HAND_DAMPING = 2.0
MIN_SPEED = 0.005
GRIP_FORCE = 0.3
DETECT_TIME = 0.02

_ON, _CARRIED = 0, 1


class HandContact(LeafSystem):
    """Hands-off detection on the MTM handle (see the module docstring).

    Args:
      period: the update period [s] (the guidance's 5 ms).
      min_hand_damping [N·s/m], min_speed [m/s], grip_force [N], detect_time [s]: the thresholds.
    """

    def __init__(self, period: float = 0.005, min_hand_damping: float = MIN_HAND_DAMPING,
                 min_speed: float = MIN_SPEED, grip_force: float = GRIP_FORCE, detect_time: float = DETECT_TIME):
        super().__init__()
        self.set_name("hand_contact")
        self._period = positive_period(period)
        self._damping = positive_period(min_hand_damping, "min_hand_damping", "N*s/m")
        self._speed = positive_period(min_speed, "min_speed", "m/s")
        self._grip = positive_period(grip_force, "grip_force", "N")
        self._ticks = max(1, int(round(positive_period(detect_time, "detect_time") / self._period)))
        self._wrench = self.DeclareVectorInputPort("human_wrench", 6)
        self._twist = self.DeclareVectorInputPort("handle_velocity", 6)
        self._state = self.DeclareDiscreteState(BasicVector([1.0, 0.0]))  # [on, ticks carried]
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareVectorOutputPort("hand_on_handle", 1,
                                     lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._state).GetAtIndex(_ON)),
                                     prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, discrete_state):
        on, carried = context.get_discrete_state(self._state).get_value()
        w = self._wrench.Eval(context)
        v = self._twist.Eval(context)
        force = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if not (math.isfinite(force) and math.isfinite(speed)):
            force, speed = 0.0, math.inf  # nothing trustworthy: as a handle carried by nobody
        if force > self._grip:
            on, carried = 1.0, 0.0
        elif speed > self._speed and force < self._damping * speed:
            carried += 1.0
            if carried >= self._ticks:
                on = 0.0
        else:
            carried = 0.0
        discrete_state.get_mutable_vector(self._state).SetFromVector([on, carried])


__all__ = ["HandContact", "MIN_HAND_DAMPING", "MIN_SPEED", "GRIP_FORCE", "DETECT_TIME"]
