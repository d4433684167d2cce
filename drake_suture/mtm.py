"""Kinematic facts of the dVRK Master Tool Manipulator (MTMR), standard DH.

Per row: ``T_i = RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)``,
``theta_i = q_i + offset_i``. Joint i turns about ``z_{i-1}``. The MTM's dynamics
(masses, inertias, damping) live in ``models/mtm.sdf`` (written by
:mod:`drake_suture.model_writer`); the controller reads them from that plant.
"""

from __future__ import annotations

import numpy as np

from drake_suture._checks import batch_of
from drake_suture.spatial import homogeneous, rot_x, rot_z

JOINT_NAMES = ("outer_yaw", "shoulder_pitch", "elbow_pitch", "wrist_platform", "wrist_pitch", "wrist_yaw", "wrist_roll")
NUM_JOINTS = 7

DH_ALPHA = np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
DH_A = np.array([0.0, 0.2794, 0.3645, 0.0, 0.0, 0.0, 0.0])
DH_D = np.array([0.0, 0.0, 0.0, 0.1506, 0.0, 0.0, 0.0])
DH_OFFSET = np.array([-np.pi / 2, -np.pi / 2, np.pi / 2, 0.0, 0.0, -np.pi / 2, np.pi / 2])

#: MTMR joint limits [rad].
LOWER_LIMITS = np.array([-1.134, -0.314, -0.873, -1.658, -1.658, -0.785, -8.378])
UPPER_LIMITS = np.array([0.698, 1.134, 0.611, 3.578, 3.229, 0.785, 7.854])
#: dVRK MTM joint velocity limits [rad/s].
VELOCITY_LIMITS = np.array([np.deg2rad(90)] * 6 + [np.deg2rad(360)])


def forward_kinematics(q) -> np.ndarray:
    """Pose of DH frame 7 (the handle) in the MTM base frame 0; (4, 4) or (N, 4, 4)."""
    qb, single = batch_of(q, "q", (NUM_JOINTS,))
    X = np.broadcast_to(np.eye(4), (len(qb), 4, 4))
    for i in range(NUM_JOINTS):
        theta = qb[:, i] + DH_OFFSET[i]
        R = rot_z(theta) @ rot_x(np.full_like(theta, DH_ALPHA[i]))
        p = np.stack([DH_A[i] * np.cos(theta), DH_A[i] * np.sin(theta), np.full_like(theta, DH_D[i])], -1)
        X = X @ homogeneous(R, p)
    return X[0] if single else X
