"""The curved needle as a body of the MultibodyPlant, and how the gripper takes it.

The needle body (frame N at its centre of curvature, the half circle of
:mod:`drake_suture.kinematics.needle`) hangs off the PSM's gripper frame F_e by a 6-DoF
``QuaternionFloatingJoint`` ``needle_in_jaws`` (its pose is ``X_EN``). Before the
grasp a weld constraint holds the needle at its resting pose in the world (to an
anchor body welded there: the needle lies in a holder), and the joint is free, so
the moving jaws exert nothing on it. Closing the gripper (:func:`close_gripper`)
switches the weld off and locks the joint at the grasp's ``X_EN = X_NG(z)⁻¹`` —
the closing jaws centre the wire — so the needle moves rigidly with the jaws from
then on. Joint locking and constraint switching are SAP features: the plant must
be discrete with a SAP-family contact approximation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Cylinder, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    ModelInstanceIndex,
    QuaternionFloatingJoint,
    RigidBody,
    SpatialInertia,
)

from drake_suture.kinematics.needle import grasp_position, grasp_transform

#: Needle wire radius [m] and steel density [kg/m³].
WIRE_RADIUS = 0.0005
STEEL_DENSITY = 7850.0
_VISUAL_SEGMENTS = 24


@dataclass(frozen=True)
class NeedleHandles:
    """Where the needle lives in a plant."""

    instance: ModelInstanceIndex
    body: RigidBody
    joint: QuaternionFloatingJoint
    hold_constraint: object  # MultibodyConstraintId of the resting-pose weld
    radius: float


def needle_spatial_inertia(radius: float) -> SpatialInertia:
    """Mass properties (about N's origin, in N) of a steel half-ring of wire in N's y–z plane."""
    n = 200
    s = (np.arange(n) + 0.5) / n
    pts = grasp_position(s, radius)
    mass = STEEL_DENSITY * np.pi * WIRE_RADIUS**2 * np.pi * radius
    dm = mass / n
    com = pts.mean(axis=0)
    I = np.zeros((3, 3))
    for p in pts:
        I += dm * (p @ p * np.eye(3) - np.outer(p, p))
    return SpatialInertia(mass, com, _unit(I / mass))


def _unit(G: np.ndarray):
    from pydrake.multibody.tree import UnitInertia

    return UnitInertia(G[0, 0], G[1, 1], G[2, 2], G[0, 1], G[0, 2], G[1, 2])


def add_needle(plant: MultibodyPlant, psm_instance: ModelInstanceIndex, radius: float,
               X_WN_rest: RigidTransform) -> NeedleHandles:
    """Adds the needle (before ``Finalize``), held at ``X_WN_rest`` until the gripper closes."""
    if not radius > 0:
        raise ValueError(f"radius must be > 0; got {radius}")
    instance = plant.AddModelInstance("needle")
    body = plant.AddRigidBody("needle", instance, needle_spatial_inertia(radius))
    gripper = plant.GetFrameByName("gripper", psm_instance)
    joint = plant.AddJoint(QuaternionFloatingJoint("needle_in_jaws", gripper, body.body_frame()))
    # An anchor body welded to the world at the resting pose (a weld constraint
    # directly to the world body crashes Drake 1.51's SAP driver).
    anchor = plant.AddRigidBody("needle_holder", instance,
                                SpatialInertia(0.01, np.zeros(3), _unit(1e-6 * np.eye(3) / 0.01)))
    plant.WeldFrames(plant.world_frame(), anchor.body_frame(), X_WN_rest)
    hold = plant.AddWeldConstraint(anchor, RigidTransform(), body, RigidTransform())
    if plant.geometry_source_is_registered():
        colour = np.array([0.85, 0.85, 0.9, 1.0])
        s = np.linspace(0, 1, _VISUAL_SEGMENTS + 1)
        pts = grasp_position(s, radius)
        for k in range(_VISUAL_SEGMENTS):
            a, b = pts[k], pts[k + 1]
            axis = b - a
            length = float(np.linalg.norm(axis))
            R = RotationMatrix.MakeFromOneVector(axis / length, 2)
            plant.RegisterVisualGeometry(body, RigidTransform(R, (a + b) / 2), Cylinder(WIRE_RADIUS * 2, length),
                                         f"needle_segment_{k}", colour)
        plant.RegisterVisualGeometry(body, RigidTransform(pts[-1]), Sphere(WIRE_RADIUS * 3), "needle_tip",
                                     np.array([0.9, 0.2, 0.2, 1.0]))
    return NeedleHandles(instance=instance, body=body, joint=joint, hold_constraint=hold, radius=float(radius))


def close_gripper(plant: MultibodyPlant, plant_context, needle: NeedleHandles, z) -> None:
    """Grasps the needle at ``z``: the needle moves rigidly with the jaws from now on."""
    X_EN = RigidTransform(np.linalg.inv(grasp_transform(z, needle.radius)))
    plant.SetConstraintActiveStatus(plant_context, needle.hold_constraint, False)
    needle.joint.SetPose(plant_context, X_EN)
    needle.joint.set_angular_velocity(plant_context, np.zeros(3))
    needle.joint.set_translational_velocity(plant_context, np.zeros(3))
    needle.joint.Lock(plant_context)


def place_free_needle(plant_context, needle: NeedleHandles, X_WN: RigidTransform) -> None:
    """Sets the free (ungrasped) needle's joint so that the needle sits at ``X_WN``."""
    X_WE = needle.joint.frame_on_parent().CalcPoseInWorld(plant_context)
    needle.joint.SetPose(plant_context, X_WE.inverse() @ X_WN)
