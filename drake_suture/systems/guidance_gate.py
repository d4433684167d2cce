"""Decides whether the MTM renders guidance: the target handle pose, or the handle's own."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from drake_suture.station import X_W_MTM
from drake_suture.systems.mapping import mtm_handle_pose


class GuidanceGate(LeafSystem):
    """Passes the guidance target ``x_m,d`` to the impedance controller only when guiding.

    Guidance is on while ``enabled`` (a constructor switch: off runs the reach
    without force cues), the optimizer's grasp is ``valid``, and the stitch is not
    running (``stitch_active`` = 0). Otherwise the output is the handle's own
    current pose, so the impedance controller renders no spring force — it does
    not push toward an arbitrary pose.

    Inputs: ``handle_pose_desired`` (RigidTransform), ``mtm_state`` (14), ``valid`` (1),
    ``stitch_active`` (1). Outputs: ``handle_pose_command`` (RigidTransform),
    ``guiding`` (1).
    """

    def __init__(self, enabled: bool = True, X_W_Mtm: RigidTransform = X_W_MTM):
        super().__init__()
        self._enabled = bool(enabled)
        self._X_W_Mtm = X_W_Mtm
        self._target = self.DeclareAbstractInputPort("handle_pose_desired", AbstractValue.Make(RigidTransform()))
        self._mtm = self.DeclareVectorInputPort("mtm_state", 14)
        self._valid = self.DeclareVectorInputPort("valid", 1)
        self._stitch = self.DeclareVectorInputPort("stitch_active", 1)
        self.DeclareAbstractOutputPort("handle_pose_command", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_pose)
        self.DeclareVectorOutputPort("guiding", 1, lambda c, o: o.SetAtIndex(0, float(self._guiding(c))))

    def _guiding(self, context) -> bool:
        return (self._enabled and self._valid.Eval(context)[0] > 0.5 and self._stitch.Eval(context)[0] < 0.5)

    def _calc_pose(self, context, output):
        if self._guiding(context):
            output.set_value(self._target.Eval(context))
        else:
            q = np.asarray(self._mtm.Eval(context))[:7]
            output.set_value(RigidTransform(mtm_handle_pose(q, self._X_W_Mtm)))
