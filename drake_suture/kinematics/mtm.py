"""Kinematic facts of the dVRK Master Tool Manipulator (MTMR), standard DH.

Per row: ``T_i = RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)``,
``theta_i = q_i + offset_i``. Joint i turns about ``z_{i-1}``. The MTM's dynamics
(masses, inertias, damping) live in ``models/mtm.sdf`` (written by
:mod:`drake_suture.models.writer`); the controller reads them from that plant.
"""

from __future__ import annotations

import math

import numpy as np

from pydrake.math import RigidTransform, RollPitchYaw

from drake_suture._checks import batch_of
from drake_suture.kinematics.spatial import matrix_of_pose12

#: Pose of the MTM's DH frame 0 in the world: the surgeon's console, 1 m from the
#: patient side, joint 1 axis vertical, so the handle at home is in front of the base.
X_W_MTM = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 2), [0.0, 1.0, 0.0])

#: The MTM's gripper (CRTK ``gripper/measured_js``, one joint position [rad]), as the dVRK's
#: teleoperation reads it (dVRK documentation, "PSM teleoperation", Gripper and jaws:
#: github.com/jhu-dvrk/dvrk-readthedocs, docs/pages/software/architecture/components/teleop-psm.rst):
#: held open by two springs; zero is where the second, stronger spring starts, and "a zero angle
#: represents closed gripper and jaws"; squeezed harder it reads negative. Fully open it reads
#: about 60° (the gripper maximum the dVRK's teleoperation scales to the jaws' opening).
GRIPPER_OPEN = math.radians(60.0)
GRIPPER_CLOSED = 0.0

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


_IDENTITY12 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


#: The DH table as Python floats, per joint: (offset, cos α, sin α, a, d).
_DH_ROWS = tuple((float(DH_OFFSET[i]), math.cos(float(DH_ALPHA[i])), math.sin(float(DH_ALPHA[i])),
                  float(DH_A[i]), float(DH_D[i])) for i in range(NUM_JOINTS))


def chain(q, base: tuple = _IDENTITY12) -> list[tuple]:
    """Poses of the MTM's DH frames 0–7 as 12-tuples (see :func:`drake_suture.kinematics.spatial.pose12`),
    in plain-float arithmetic, for seven joint angles ``q`` and the base pose ``base`` (a
    12-tuple; default the base frame itself). The single-configuration kinematics the
    simulation runs on."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = base
    frames = [base]
    for (offset, ca, sa, a, d), qi in zip(_DH_ROWS, q):
        # X_i = X_(i-1) RotZ(θ) TransZ(d) TransX(a) RotX(α):
        # T = [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d]]
        th = qi + offset
        ct, st = math.cos(th), math.sin(th)
        m01, m02, m11, m12, tx, ty = -st * ca, st * sa, ct * ca, -ct * sa, a * ct, a * st
        px, py, pz = (r00 * tx + r01 * ty + r02 * d + px, r10 * tx + r11 * ty + r12 * d + py,
                      r20 * tx + r21 * ty + r22 * d + pz)
        r00, r01, r02 = r00 * ct + r01 * st, r00 * m01 + r01 * m11 + r02 * sa, r00 * m02 + r01 * m12 + r02 * ca
        r10, r11, r12 = r10 * ct + r11 * st, r10 * m01 + r11 * m11 + r12 * sa, r10 * m02 + r11 * m12 + r12 * ca
        r20, r21, r22 = r20 * ct + r21 * st, r20 * m01 + r21 * m11 + r22 * sa, r20 * m02 + r21 * m12 + r22 * ca
        frames.append((r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz))
    return frames


def jacobian_columns(frames: list[tuple]) -> list[tuple]:
    """Columns ``[z_(i-1) × (p − o_(i-1)); z_(i-1)]`` of the handle's geometric Jacobian
    (world, ``[v; ω]``) from the frames of :func:`chain`."""
    x, y, z = frames[7][9:]
    cols = []
    for f in frames[:7]:
        zx, zy, zz = f[2], f[5], f[8]
        rx, ry, rz = x - f[9], y - f[10], z - f[11]
        cols.append((zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx, zx, zy, zz))
    return cols


def forward_kinematics(q) -> np.ndarray:
    """Pose of DH frame 7 (the handle) in the MTM base frame 0; (4, 4) or (N, 4, 4)."""
    qb, single = batch_of(q, "q", (NUM_JOINTS,))
    X = np.array([matrix_of_pose12(chain(qi)[7]) for qi in qb.tolist()])
    return X[0] if single else X
