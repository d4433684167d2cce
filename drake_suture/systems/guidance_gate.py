"""Decides how much guidance the MTM renders: the target handle pose, faded toward the handle's own."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.kinematics.spatial import interpolate_pose
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.systems.mapping import mtm_handle_pose


class GuidanceGate(LeafSystem):
    """Blends the impedance controller's target between ``x_m,d`` and the handle's own pose.

    A guidance gain ``g ∈ [0, 1]`` lives in discrete state, updated every
    ``period``: it ramps toward 1 at ``1 / fade_time`` per second while guidance is
    wanted and toward 0 otherwise. Guidance is wanted while ``enabled`` (a
    constructor switch: off runs the reach without force cues), the optimizer's grasp
    is ``valid``, the needle estimate is fresher than ``max_estimate_age``, and the
    stitch is not running. The output target is the handle pose moved the fraction
    ``σ(g)`` (smoothstep) of the way to ``x_m,d``, so the spring force fades in and
    out smoothly — no step — and is zero when ``g = 0``: the MTM does not push toward
    an arbitrary pose.

    Two more reasons come from the person: ``hand_on_handle`` reading 0 (a released handle,
    :class:`~drake_suture.systems.hand_contact.HandContact`) fades the guidance out like the
    others, so that it never carries a handle nobody holds to the grasp; ``operator_present``
    reading 0 (the console's operator-present sensor) drops the gain to 0 at once — the
    controller renders nothing then (:class:`~drake_suture.systems.mtm_impedance.MtmImpedanceController`)
    — and the guidance fades back in from the handle's own pose when the operator returns.

    Inputs: ``handle_pose_desired`` (RigidTransform), ``mtm_state`` (14), ``valid`` (1),
    ``stitch_active`` (1), ``estimate_age`` (1, optional: unconnected means fresh),
    ``enable`` (1, optional: a runtime switch, e.g. the teleoperator's guidance key;
    unconnected means on; off fades the guidance out like any other reason),
    ``hand_on_handle`` (1, optional: unconnected means held), ``operator_present`` (1,
    optional: unconnected means present).
    Outputs: ``handle_pose_command`` (RigidTransform), ``guiding`` (1: ``σ(g)``).
    """

    def __init__(self, enabled: bool = True, X_W_Mtm: RigidTransform = X_W_MTM, period: float = 0.005,
                 max_estimate_age: float = 0.25, fade_time: float = 0.3):
        super().__init__()
        for name, value, strict in (("period", period, True), ("max_estimate_age", max_estimate_age, True),
                                    ("fade_time", fade_time, False)):
            if not np.isfinite(value) or value < 0 or (strict and value == 0):
                raise ValueError(f"{name} must be {'> 0' if strict else '>= 0'} s; got {value}")
        self._enabled = bool(enabled)
        self._X_W_Mtm = X_W_Mtm
        self._max_age = float(max_estimate_age)
        self._step = 1.0 if fade_time == 0 else period / fade_time
        self._target = self.DeclareAbstractInputPort("handle_pose_desired", AbstractValue.Make(RigidTransform()))
        self._mtm = self.DeclareVectorInputPort("mtm_state", 14)
        self._valid, self._stitch, self._age, self._enable = (
            self.DeclareVectorInputPort(name, 1) for name in ("valid", "stitch_active", "estimate_age", "enable"))
        self._hand, self._present = (self.DeclareVectorInputPort(name, 1)
                                     for name in ("hand_on_handle", "operator_present"))
        self._gain = self.DeclareDiscreteState(BasicVector([0.0]))  # guidance fades in at the start too
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort("handle_pose_command", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_pose)
        self.DeclareVectorOutputPort("guiding", 1, lambda c, o: o.SetAtIndex(0, self._sigma(c)),
                                     prerequisites_of_calc={self.xd_ticket()})

    def wanted(self, context) -> bool:
        fresh = True
        if self._age.HasValue(context):
            age = self._age.Eval(context)[0]
            fresh = bool(np.isfinite(age) and age <= self._max_age)
        switched_on = not self._enable.HasValue(context) or self._enable.Eval(context)[0] > 0.5
        held = not self._hand.HasValue(context) or self._hand.Eval(context)[0] > 0.5
        return (self._enabled and switched_on and held and fresh and self._valid.Eval(context)[0] > 0.5
                and self._stitch.Eval(context)[0] < 0.5)

    def _update(self, context, discrete_state):
        g = context.get_discrete_state(self._gain).GetAtIndex(0)
        if self._present.HasValue(context) and self._present.Eval(context)[0] < 0.5:
            g = 0.0  # nobody at the console: nothing to guide
        else:
            g = min(1.0, g + self._step) if self.wanted(context) else max(0.0, g - self._step)
        discrete_state.get_mutable_vector(self._gain).SetAtIndex(0, g)

    def _sigma(self, context) -> float:
        g = context.get_discrete_state(self._gain).GetAtIndex(0)
        return g * g * (3.0 - 2.0 * g)

    def _calc_pose(self, context, output):
        sigma = self._sigma(context)
        target = self._target.Eval(context)
        X_d = target.GetAsMatrix4()
        finite = bool(np.all(np.isfinite(X_d)))
        if sigma >= 1.0 and finite:
            output.set_value(target)
            return
        q = np.asarray(self._mtm.Eval(context))[:7]
        X_h = mtm_handle_pose(q, self._X_W_Mtm) if np.all(np.isfinite(q)) else np.eye(4)
        if sigma <= 0.0 or not finite:
            output.set_value(RigidTransform(X_h))
            return
        output.set_value(RigidTransform(interpolate_pose(X_h, X_d, sigma)))
