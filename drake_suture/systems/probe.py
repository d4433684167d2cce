"""Vector signals read off the plant for logging: needle tip and gripper positions."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem


class PlantProbe(LeafSystem):
    """Outputs ``needle_tip_position`` (3) and ``gripper_position`` (3), world frame.

    Input ``body_poses``: the plant's ``get_body_poses_output_port()``.
    """

    def __init__(self, plant: MultibodyPlant, needle_body, radius: float, gripper_frame):
        super().__init__()
        self._needle = int(needle_body.index())
        self._p_NT = np.array([0.0, radius, 0.0])  # the tip is the end n = 1
        self._gripper_body = int(gripper_frame.body().index())
        self._X_BE = gripper_frame.GetFixedPoseInBodyFrame()
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("needle_tip_position", 3, self._calc_tip)
        self.DeclareVectorOutputPort("gripper_position", 3, self._calc_gripper)

    def _calc_tip(self, context, output):
        output.SetFromVector(self._poses.Eval(context)[self._needle].multiply(self._p_NT))

    def _calc_gripper(self, context, output):
        X = self._poses.Eval(context)[self._gripper_body] @ self._X_BE
        output.SetFromVector(X.translation())
