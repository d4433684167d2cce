"""Vector signals read off the plant for logging: needle tip and gripper positions."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem, ValueProducer


class PlantProbe(LeafSystem):
    """Outputs ``needle_tip_position`` (3) and ``gripper_position`` (3), world frame.

    Input ``body_poses``: the plant's ``get_body_poses_output_port()``. Both outputs
    are read from one cache entry, so the list of body poses is fetched once per
    change of the input.
    """

    def __init__(self, plant: MultibodyPlant, needle_body, radius: float, gripper_frame):
        super().__init__()
        self._needle = int(needle_body.index())
        self._p_NT = np.array([0.0, radius, 0.0])  # the tip is the end n = 1
        self._gripper_body = int(gripper_frame.body().index())
        self._X_BE = gripper_frame.GetFixedPoseInBodyFrame()
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._positions = self.DeclareCacheEntry(
            "needle tip and gripper positions", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(6)),
                                                              calc=self._calc_positions),
            prerequisites_of_calc={self._poses.ticket()})
        self.DeclareVectorOutputPort("needle_tip_position", 3,
                                     lambda c, o: o.SetFromVector(self._positions.Eval(c)[:3]),
                                     prerequisites_of_calc={self._positions.ticket()})
        self.DeclareVectorOutputPort("gripper_position", 3,
                                     lambda c, o: o.SetFromVector(self._positions.Eval(c)[3:]),
                                     prerequisites_of_calc={self._positions.ticket()})

    def _calc_positions(self, context, value):
        poses = self._poses.Eval(context)
        tip = poses[self._needle].multiply(self._p_NT)
        gripper = (poses[self._gripper_body] @ self._X_BE).translation()
        value.set_value(np.concatenate([tip, gripper]))
