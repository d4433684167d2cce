"""A pose as a vector, for the log sinks (which log vector ports only)."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


class PoseVector(LeafSystem):
    """Input ``pose`` (``RigidTransform``); output ``pose_vector`` ``[x, y, z, qw, qx, qy, qz]``
    (the position [m] and the unit quaternion of the rotation, scalar first, as Drake's
    ``Quaternion`` holds it; ROS's ``geometry_msgs/Pose`` orders it x, y, z, w, and the
    dataset writer reorders it so)."""

    def __init__(self):
        super().__init__()
        self._pose = self.DeclareAbstractInputPort("pose", AbstractValue.Make(RigidTransform()))
        self.DeclareVectorOutputPort("pose_vector", 7, self._calc)

    def _calc(self, context, output):
        X = self._pose.Eval(context)
        q = X.rotation().ToQuaternion()
        output.SetFromVector([*X.translation(), q.w(), q.x(), q.y(), q.z()])


__all__ = ["PoseVector"]
