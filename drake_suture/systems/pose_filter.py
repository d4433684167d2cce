"""Validates the tracked needle pose before the guidance uses it."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem


class NeedlePoseFilter(LeafSystem):
    """Holds the last valid needle estimate through tracker faults.

    Every ``period`` it reads the tracker's estimate. A measurement is rejected when
    it is not a rigid transform of finite numbers, or when it jumps more than
    ``max_jump`` [m] / ``max_jump_angle`` [rad] from the last accepted pose — unless
    the new pose persists (stays within those bounds of itself) for ``confirm_time``
    [s], when it is accepted as a real move. While rejecting, the last accepted pose
    is held and its age keeps growing. While ``stitch_active`` (the needle moves with
    the jaws) the jump test is off.

    Inputs: ``needle_pose`` (RigidTransform), ``estimate_age`` (1), ``stitch_active`` (1,
    optional). Outputs: ``needle_pose`` (the held valid pose), ``estimate_age`` (1:
    seconds since the held pose was captured), ``rejecting`` (1).
    """

    def __init__(self, X_WN_initial: RigidTransform, period: float = 0.005, max_jump: float = 0.01,
                 max_jump_angle: float = 0.2, confirm_time: float = 0.5):
        super().__init__()
        for name, value in (("period", period), ("max_jump", max_jump), ("max_jump_angle", max_jump_angle),
                            ("confirm_time", confirm_time)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0; got {value}")
        self._max_jump, self._max_angle, self._confirm = max_jump, max_jump_angle, confirm_time
        self._pose_in = self.DeclareAbstractInputPort("needle_pose", AbstractValue.Make(RigidTransform()))
        self._age_in = self.DeclareVectorInputPort("estimate_age", 1)
        self._stitch_in = self.DeclareVectorInputPort("stitch_active", 1)
        self._held = self.DeclareAbstractState(AbstractValue.Make(X_WN_initial))
        self._candidate = self.DeclareAbstractState(AbstractValue.Make(X_WN_initial))
        # [capture time of the held pose, candidate start time (nan: none), rejecting]
        self._info = self.DeclareDiscreteState(BasicVector([0.0, np.nan, 0.0]))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "needle_pose", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(c.get_abstract_state(self._held).get_value()),
            prerequisites_of_calc={self.abstract_state_ticket(self._held)})
        self.DeclareVectorOutputPort(
            "estimate_age", 1,
            lambda c, o: o.SetAtIndex(0, c.get_time() - c.get_discrete_state(self._info).GetAtIndex(0)),
            prerequisites_of_calc={self.time_ticket(), self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "rejecting", 1, lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._info).GetAtIndex(2)),
            prerequisites_of_calc={self.xd_ticket()})

    @staticmethod
    def _is_rigid(X: np.ndarray) -> bool:
        """A rigid transform of finite numbers: ``R Rᵀ = I`` to 1e-6, ``det R > 0`` (plain floats)."""
        x = X.ravel().tolist()
        if not all(map(math.isfinite, x)):
            return False
        a, b, c = x[0:3], x[4:7], x[8:11]  # the rows of R

        def dot(u, v):
            return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

        off = max(abs(dot(a, a) - 1.0), abs(dot(b, b) - 1.0), abs(dot(c, c) - 1.0),
                  abs(dot(a, b)), abs(dot(a, c)), abs(dot(b, c)))
        det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
        return off < 1e-6 and det > 0

    def _near(self, A: np.ndarray, B: np.ndarray) -> bool:
        """Within ``max_jump`` in position and ``max_jump_angle`` in orientation (plain floats)."""
        a, b = A[:3].ravel().tolist(), B[:3].ravel().tolist()
        d = math.sqrt((a[3] - b[3]) ** 2 + (a[7] - b[7]) ** 2 + (a[11] - b[11]) ** 2)
        trace = sum(a[i] * b[i] for i in (0, 1, 2, 4, 5, 6, 8, 9, 10))  # tr(A_Rᵀ B_R)
        c = min(max((trace - 1.0) / 2.0, -1.0), 1.0)
        return d <= self._max_jump and math.acos(c) <= self._max_angle

    def _update(self, context, state):
        t = context.get_time()
        X = self._pose_in.Eval(context).GetAsMatrix4()
        age = self._age_in.Eval(context)[0]
        info = context.get_discrete_state(self._info).get_value().copy()
        held = context.get_abstract_state(self._held).get_value().GetAsMatrix4()
        stitching = self._stitch_in.HasValue(context) and self._stitch_in.Eval(context)[0] > 0.5
        capture = t - age if np.isfinite(age) else np.nan
        accept = False
        if self._is_rigid(X) and np.isfinite(capture):
            if stitching or self._near(X, held):
                accept = True
                info[1] = np.nan
            else:  # a jump: accept only once it has persisted
                cand = context.get_abstract_state(self._candidate).get_value().GetAsMatrix4()
                if np.isnan(info[1]) or not self._near(X, cand):
                    info[1] = capture
                    state.get_mutable_abstract_state(self._candidate).set_value(RigidTransform(X))
                elif capture - info[1] >= self._confirm:
                    accept = True
                    info[1] = np.nan
        if accept:
            state.get_mutable_abstract_state(self._held).set_value(RigidTransform(X))
            info[0] = capture
        # not accepted: non-rigid / non-finite, or a jump not yet confirmed (a pose near the
        # held one is always accepted), so the measurement is being rejected
        info[2] = 0.0 if accept else 1.0
        state.get_mutable_discrete_state(self._info).SetFromVector(info)
