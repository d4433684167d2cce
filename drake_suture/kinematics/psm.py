"""Kinematics of the dVRK Patient Side Manipulator (large needle driver), in NumPy.

Everything here is vectorized over a batch of configurations: a ``q`` of shape
``(6,)`` gives single results, ``(N, 6)`` gives stacked ones.

Frames (``DVRK_KINEMATICS.md``): frame 0 is the remote centre of motion (RCM);
frames 1–6 follow the modified (Craig) DH table below, with
``T_i = RotX(alpha_i) TransX(a_i) RotZ(theta_i) TransZ(d_i)``; the tool-tip frame
``T`` is frame 6 rotated by :data:`R_6T` (the dVRK control point at the jaw pivot;
``z_T`` along the jaws, ``x_T`` along minus the jaw hinge axis).

Twists and Jacobian rows are ordered ``[v; ω]`` (see :mod:`drake_suture.kinematics.spatial`).
Joint 3 (insertion) is prismatic, in metres; the rest are revolute, in radians.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drake_suture._checks import batch_of, finite_array
from drake_suture.kinematics.spatial import (compose12, cross, homogeneous, inverse_pose, matrix_of_pose12, pose12, pose_error,
                                             rotation_error9, solve)

JOINT_NAMES = ("outer_yaw", "outer_pitch", "outer_insertion", "outer_roll", "wrist_pitch", "wrist_yaw")
NUM_JOINTS = 6
PRISMATIC = np.array([False, False, True, False, False, False])

# Modified DH table of the PSM with the large needle driver: columns alpha, a, d, offset.
# For revolute joints theta = q + offset (d fixed); for the prismatic joint 3,
# d = q + offset (theta fixed at 0).
DH_ALPHA = np.array([np.pi / 2, -np.pi / 2, np.pi / 2, 0.0, -np.pi / 2, -np.pi / 2])
DH_A = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0091])
DH_D = np.array([0.0, 0.0, 0.0, 0.4162, 0.0, 0.0])
DH_OFFSET = np.array([np.pi / 2, -np.pi / 2, -0.4318, 0.0, -np.pi / 2, -np.pi / 2])

#: Rotation of the tool-tip frame in frame 6 (``R_6T``), no translation.
R_6T = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
#: Jaw length beyond the tool tip (jaw pivot), along ``z_T`` [m].
JAW_LENGTH = 0.0102
#: The jaws' visual shape (the model's and the teleop page's ghosts): each jaw a plate
#: JAW_LENGTH long along ``z_T``, :data:`JAW_WIDTH` wide along the hinge (``x_T``) and
#: :data:`JAW_THICKNESS` thick, the two either side of a :data:`JAW_GAP` gap along ``y_T``
#: where the needle's wire sits [m].
JAW_WIDTH = 0.0024
JAW_THICKNESS = 0.0010
JAW_GAP = 0.0016

#: Joint limits of the paper's Table II (deg → rad; joint 3 in m).
LOWER_LIMITS = np.array([np.deg2rad(-60), np.deg2rad(-90), 0.05, np.deg2rad(-180), np.deg2rad(-90), np.deg2rad(-90)])
UPPER_LIMITS = np.array([np.deg2rad(60), np.deg2rad(90), 0.25, np.deg2rad(180), np.deg2rad(90), np.deg2rad(90)])
#: dVRK joint-trajectory velocity limits (rad/s; joint 3 m/s): the PSM's ``m_trajectory_j.v_max``
#: in sawIntuitiveResearchKit's ``core/components/code/mtsIntuitiveResearchKitPSM.cpp``
#: (``Init``): 90°/s on joints 1–2, 0.2 m/s on the insertion, 3 · 360°/s on joints 4–7.
VELOCITY_LIMITS = np.array([np.deg2rad(90), np.deg2rad(90), 0.2, np.deg2rad(1080), np.deg2rad(1080), np.deg2rad(1080)])
#: dVRK joint-trajectory acceleration limits (rad/s²; joint 3 m/s²), beside the velocity limits in the
#: same source (``m_trajectory_j.a_max``): 90°/s² on joints 1–2, 0.2 m/s² on the insertion,
#: 2 · 360°/s² on joints 4–7. The arm's joint trajectories (Reflexxes Type II) respect both.
ACCELERATION_LIMITS = np.array([np.deg2rad(90), np.deg2rad(90), 0.2, np.deg2rad(720), np.deg2rad(720),
                                np.deg2rad(720)])
#: The dVRK's maximum joint efforts [N·m; N for the PSM's insertion], the one table
#: both models' ``<effort>`` limits are written from (sources: the docstring of ``models/writer.py``, the models' generator).
#: Drake (>= 1.51) clamps each actuator's total effort — the PSM's implicit PD plus its
#: feedforward, the MTM's commanded torque — to these.
DVRK_EFFORT_LIMITS = {
    "psm": (3.32, 3.32, 9.88, 0.33, 0.25, 0.20),
    "mtm": (1.86, 3.22, 1.96, 0.309, 0.097, 0.097, 0.0229),
}

#: The PSM joints' PD gains ``(K_p, K_d)`` (plausible values: roughly 25 Hz closed-loop joint
#: bandwidth, near critical damping), written into the model's ``<drake:controller_gains>``.
PD_GAINS = ((2000.0, 25.0), (2000.0, 25.0), (20000.0, 200.0), (20.0, 0.27), (20.0, 0.27), (20.0, 0.27))

#: Default offset of the paper's gripper frame F_e along the jaws from the tool tip
#: (jaw pivot): the middle of the 10.2 mm jaws, where the needle is held [m].
GRIPPER_DEPTH = JAW_LENGTH / 2
#: Rotation of F_e in the tool-tip frame T: x_E = z_T (approach, along the jaws),
#: y_E = x_T (the needle tangent lies along the jaw hinge), z_E = y_T.
R_TE = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: The dVRK PSM's hardware joint range (rad; joint 3 in m), from sawIntuitiveResearchKit:
#: ``share/kinematic/PSM.json`` (yaw ±1.588, pitch ±0.925025, insertion 0–0.24 m) and
#: ``share/arm/LARGE_NEEDLE_DRIVER_400006.json`` (roll ±4.53786, wrist pitch/yaw ±1.39626).
DVRK_LOWER_LIMITS = np.array([-1.588, -0.925025, 0.0, -4.53786, -1.39626, -1.39626])
DVRK_UPPER_LIMITS = np.array([1.588, 0.925025, 0.24, 4.53786, 1.39626, 1.39626])


@dataclass(frozen=True, eq=False)
class JointLimits:
    """An immutable set of PSM joint position limits (rad; joint 3 in m).

    Attributes:
      name: the set's name (``"paper"``, ``"dvrk"``): what a scenario's ``psm_joint_limits`` says.
      lower, upper: (6,) read-only arrays, ``lower < upper``.
    """

    name: str
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = np.array(self.lower, dtype=float)
        upper = np.array(self.upper, dtype=float)
        if lower.shape != (NUM_JOINTS,) or upper.shape != (NUM_JOINTS,):
            raise ValueError(f"joint limits must have 6 entries each; got {lower.shape} and {upper.shape}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
            raise ValueError(f"joint limits must be finite with lower < upper; got {lower} and {upper}")
        lower.flags.writeable = False
        upper.flags.writeable = False
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def span(self) -> np.ndarray:
        """Each joint's range ``upper − lower``."""
        return self.upper - self.lower

    def clip(self, q) -> np.ndarray:
        """``q`` clipped into the range."""
        return np.clip(q, self.lower, self.upper)

    def margin_fraction(self, q) -> np.ndarray:
        """Distance of ``q`` to the nearer limit, as a fraction of each range (negative outside)."""
        q = np.asarray(q, dtype=float)
        return np.minimum(self.upper - q, q - self.lower) / self.span

    def excursion(self, q) -> np.ndarray:
        """How far ``q`` lies beyond the range, per joint (0 inside)."""
        q = np.asarray(q, dtype=float)
        return np.maximum(np.maximum(q - self.upper, self.lower - q), 0.0)

    def __eq__(self, other) -> bool:
        return (isinstance(other, JointLimits) and self.name == other.name
                and np.array_equal(self.lower, other.lower) and np.array_equal(self.upper, other.upper))

    def __hash__(self) -> int:
        return hash((self.name, self.lower.tobytes(), self.upper.tobytes()))


#: Table II's limits (the default everywhere).
PAPER = JointLimits("paper", LOWER_LIMITS, UPPER_LIMITS)
#: The dVRK hardware's limits.
DVRK = JointLimits("dvrk", DVRK_LOWER_LIMITS, DVRK_UPPER_LIMITS)
#: The sets a scenario's ``psm_joint_limits`` may name.
JOINT_LIMIT_SETS = {"paper": PAPER, "dvrk": DVRK}


def joint_limit_set(name: str) -> JointLimits:
    """The :class:`JointLimits` called ``name``; ValueError naming the allowed names otherwise."""
    if not isinstance(name, str) or name not in JOINT_LIMIT_SETS:
        raise ValueError(f"psm_joint_limits must be one of {', '.join(map(repr, JOINT_LIMIT_SETS))}; got {name!r}")
    return JOINT_LIMIT_SETS[name]

#: The wrist-pitch point sits at distance ``q3 + INSERTION_TO_WRIST`` from the RCM along the shaft.
INSERTION_TO_WRIST = DH_OFFSET[2] + DH_D[3]  # -0.0156 m
#: The dVRK refuses IK for tool-tip positions this close to the RCM [m].
MIN_TIP_DISTANCE_FROM_RCM = 0.001
#: Below this distance of the RCM from the jaw (yaw) axis the wrist pitch point is
#: not determined by the tool pose (the yaw axis passes through the RCM) [m].
WRIST_DEGENERACY_TOLERANCE = 1e-6
#: Default damping of the damped-least-squares inverse ``Jᵀ (J Jᵀ + damping² I)⁻¹`` (CLIK,
#: the teleoperation velocity feedforward).
DLS_DAMPING = 1e-4
#: |(u_x, u_z)| of the unit shaft direction below which the shaft is taken to lie on the
#: outer-yaw axis (q2 = ±90°, the gimbal pole): q1 is then undetermined by the pose and
#: the reference's q1 is used (the value only rounding noise would otherwise give).
POLE_TOLERANCE = 1e-12

_R_T6 = R_6T.T


def _joint_batch(q) -> tuple[np.ndarray, bool]:
    return batch_of(q, "q", (NUM_JOINTS,))


def _dh_transform(alpha: float, a: float, theta: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Modified DH transforms RotX(alpha) TransX(a) RotZ(theta) TransZ(d), batched over theta/d."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(np.shape(theta) + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = ct, -st, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st * ca, ct * ca, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = st * sa, ct * sa, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


#: The DH table as Python floats, per joint: (cos α, sin α, a, d, offset, prismatic).
_DH_ROWS = tuple((float(np.cos(DH_ALPHA[i])), float(np.sin(DH_ALPHA[i])), float(DH_A[i]), float(DH_D[i]),
                  float(DH_OFFSET[i]), bool(PRISMATIC[i])) for i in range(NUM_JOINTS))


def chain_one(q) -> list[tuple]:
    """Frames ``X_01 … X_06`` and ``X_0T`` of one configuration, in plain-float arithmetic.

    The single-pose fast path of :func:`link_frames` (NumPy costs about a microsecond
    per operation on 4×4 arrays; one pose is cheaper in scalars). Each frame is a
    12-tuple ``(r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz)``: the
    rotation row by row, then the origin. ``q`` is any sequence of six floats.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    frames = []
    for (ca, sa, a, d, offset, prismatic), qi in zip(_DH_ROWS, q):
        if prismatic:
            ct, st, d = 1.0, 0.0, qi + offset
        else:
            ct, st = math.cos(qi + offset), math.sin(qi + offset)
        # X_0i = X_0(i-1) T_i, T_i = [[ct, -st, 0, a], [st ca, ct ca, -sa, -sa d], [st sa, ct sa, ca, ca d]]
        sc, ss, cc, cs, ty, tz = st * ca, st * sa, ct * ca, ct * sa, -sa * d, ca * d
        px, py, pz = (r00 * a + r01 * ty + r02 * tz + px, r10 * a + r11 * ty + r12 * tz + py,
                      r20 * a + r21 * ty + r22 * tz + pz)
        r00, r01, r02 = r00 * ct + r01 * sc + r02 * ss, r00 * -st + r01 * cc + r02 * cs, r01 * -sa + r02 * ca
        r10, r11, r12 = r10 * ct + r11 * sc + r12 * ss, r10 * -st + r11 * cc + r12 * cs, r11 * -sa + r12 * ca
        r20, r21, r22 = r20 * ct + r21 * sc + r22 * ss, r20 * -st + r21 * cc + r22 * cs, r21 * -sa + r22 * ca
        frames.append((r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz))
    # R_0T = R_06 R_6T: columns (−z_6, −x_6, y_6)
    frames.append((-r02, -r00, r01, -r12, -r10, r11, -r22, -r20, r21, px, py, pz))
    return frames


def _frames_one(q: np.ndarray) -> np.ndarray:
    """:func:`link_frames` of one configuration (from :func:`chain_one`), shape (7, 4, 4)."""
    rows = []
    for r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz in chain_one(q.tolist()):
        rows += (r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, 0.0, 0.0, 0.0, 1.0)
    return np.array(rows).reshape(7, 4, 4)


def _jacobian_columns(frames: list[tuple], p) -> list[tuple]:
    """Columns ``[z_i × (p − o_i); z_i]`` (``[z_3; 0]`` for the prismatic joint 3) of the
    geometric Jacobian at the point ``p`` (3 floats, RCM frame), from :func:`chain_one`."""
    x, y, z = p
    cols = []
    for i in range(NUM_JOINTS):
        f = frames[i]
        zx, zy, zz = f[2], f[5], f[8]
        if _DH_ROWS[i][5]:
            cols.append((zx, zy, zz, 0.0, 0.0, 0.0))
        else:
            rx, ry, rz = x - f[9], y - f[10], z - f[11]
            cols.append((zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx, zx, zy, zz))
    return cols


def _frames_of_batch(qb: np.ndarray) -> np.ndarray:
    n = qb.shape[0]
    if n == 1:
        return _frames_one(qb[0])[np.newaxis]
    X = np.empty((n, 7, 4, 4))
    for i in range(NUM_JOINTS):
        if PRISMATIC[i]:
            T = _dh_transform(DH_ALPHA[i], DH_A[i], np.zeros(n), qb[:, i] + DH_OFFSET[i])
        else:
            T = _dh_transform(DH_ALPHA[i], DH_A[i], qb[:, i] + DH_OFFSET[i], np.full(n, DH_D[i]))
        X[:, i] = T if i == 0 else X[:, i - 1] @ T
    X[:, 6] = X[:, 5]
    X[:, 6, :3, :3] = X[:, 5, :3, :3] @ R_6T
    return X


def link_frames(q) -> np.ndarray:
    """Poses ``X_0i`` of DH frames 1–6 and the tool tip, shape (N, 7, 4, 4) (or (7, 4, 4))."""
    qb, single = _joint_batch(q)
    X = _frames_of_batch(qb)
    return X[0] if single else X


def forward_kinematics(q) -> np.ndarray:
    """Pose ``X_0T`` of the dVRK tool-tip frame in the RCM frame.

    Args:
      q: joint positions, shape (6,) or (N, 6) [rad, joint 3 in m].
    Returns:
      (4, 4) or (N, 4, 4) homogeneous transforms.
    """
    q_one = _one_configuration(q)
    if q_one is not None:
        return matrix_of_pose12(chain_one(q_one)[6])
    return link_frames(q)[..., 6, :, :]


def _one_configuration(q) -> list | None:
    """``q`` as six plain floats when it is one finite configuration (the fast paths), else None."""
    try:
        q_arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        return None  # the general path reports it
    if q_arr.shape == (NUM_JOINTS,) and np.all(np.isfinite(q_arr)):
        return q_arr.tolist()
    return None


def jacobian(q) -> np.ndarray:
    """Geometric Jacobian of the tool-tip frame in the RCM frame, rows ``[v; ω]``.

    ``v`` is the velocity of the tool-tip origin and ``ω`` the angular velocity, both
    expressed in the RCM frame. Shape (6, 6) or (N, 6, 6).
    """
    q_one = _one_configuration(q)
    if q_one is not None:
        frames = chain_one(q_one)
        return jacobian_at(frames, frames[6][9:])
    X = link_frames(q)
    z = X[:, :6, :3, 2]  # joint axes z_i, (N, 6, 3)
    o = X[:, :6, :3, 3]  # frame origins, (N, 6, 3)
    p_tip = X[:, 6, :3, 3][:, np.newaxis, :]
    J = np.empty((len(X), 6, 6))
    J[:, :3, :] = cross(z, p_tip - o).transpose(0, 2, 1)
    J[:, 3:, :] = z.transpose(0, 2, 1)
    J[:, :3, 2] = z[:, 2]  # joint 3 is prismatic: [z_3; 0]
    J[:, 3:, 2] = 0.0
    return J


def jacobian_at(frames: list[tuple], p) -> np.ndarray:
    """Geometric Jacobian (6×6, ``[v; ω]``, RCM frame) at the point ``p`` from the frames of :func:`chain_one`."""
    return np.array(list(zip(*_jacobian_columns(frames, p))))


def point_on_tool(tip: tuple, p_TF) -> tuple:
    """Position (RCM frame) of the point ``p_TF`` (tool-tip frame) for the tool-tip frame ``tip`` of :func:`chain_one`."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = tip
    x, y, z = p_TF
    return (px + (r00 * x + r01 * y + r02 * z), py + (r10 * x + r11 * y + r12 * z), pz + (r20 * x + r21 * y + r22 * z))


def jacobian_of_frame(q, p_TF) -> np.ndarray:
    """Geometric Jacobian (rows ``[v; ω]``, RCM frame) of a point ``F`` fixed to the tool.

    Args:
      q: (6,) or (N, 6) joint positions.
      p_TF: position of the frame origin in the tool-tip frame, shape (3,).
    """
    q_one = _one_configuration(q)
    if q_one is not None:
        frames = chain_one(q_one)
        return jacobian_at(frames, point_on_tool(frames[6], np.asarray(p_TF, dtype=float).tolist()))
    X = forward_kinematics(q)
    J = jacobian(q)
    r = np.einsum("...ij,j->...i", X[..., :3, :3], np.asarray(p_TF, dtype=float))
    J = J.copy()
    # v_F = v_T + ω × r = v_T − r × ω
    J[..., :3, :] -= np.cross(r[..., np.newaxis, :], np.swapaxes(J[..., 3:, :], -1, -2)).swapaxes(-1, -2)
    return J


def within_limits(q, margin: float = 0.0, limits: JointLimits = PAPER) -> np.ndarray:
    """True where every joint lies strictly inside its range (default Table II) shrunk by ``margin``.

    ``margin`` is a fraction of each joint's range (0 ≤ margin < 0.5).
    """
    qb, single = _joint_batch(q)
    span = limits.span
    ok = np.all((qb > limits.lower + margin * span) & (qb < limits.upper - margin * span), axis=-1)
    return ok[0] if single else ok


class ToolGeometry:
    """The chain from the world to the paper's gripper frame F_e through the PSM,
    ``X_WE = X_W0 · X_0T(q) · X_TE``: the RCM frame 0 in the world, the tool tip T from the
    forward kinematics, F_e on the jaws — its two constant ends and their inverses, as 4×4
    arrays and as the 12-tuples of the plain-float paths (:func:`drake_suture.kinematics.spatial.pose12`).

    Attributes:
      X_W0, X_0W: the RCM frame's pose in the world and its inverse (4×4).
      X_TE, X_ET: F_e's pose in the tool-tip frame and its inverse (4×4).
      X_0W12, X_ET12: ``X_0W`` and ``X_ET`` as 12-tuples.
      p_TE: F_e's origin in the tool-tip frame (3 floats).
      p_TE_E: the same offset expressed in F_e, ``R_ET p_TE`` (3,).
      R_E6: the rotation of DH frame 6 in F_e, ``R_ET R_T6`` (3×3).
    """

    def __init__(self, X_W0, X_TE):
        """``X_W0``: a pydrake ``RigidTransform`` or a 4×4 array; ``X_TE``: a 4×4 array."""
        self.X_W0 = np.asarray(X_W0.GetAsMatrix4() if hasattr(X_W0, "GetAsMatrix4") else X_W0, dtype=float)
        self.X_TE = np.asarray(X_TE, dtype=float)
        self.X_0W = inverse_pose(self.X_W0)
        self.X_ET = inverse_pose(self.X_TE)
        self.X_0W12 = pose12(self.X_0W)
        self.X_ET12 = pose12(self.X_ET)
        R_TE, p_TE = self.X_TE[:3, :3], self.X_TE[:3, 3]
        self.p_TE = tuple(p_TE.tolist())
        self.p_TE_E = R_TE.T @ p_TE
        self.R_E6 = R_TE.T @ _R_T6

    @classmethod
    def at_depth(cls, X_W0, gripper_depth: float) -> "ToolGeometry":
        """The tool with F_e ``gripper_depth`` along the jaws from the tool tip (rotated by :data:`R_TE`)."""
        return cls(X_W0, homogeneous(R_TE, [0.0, 0.0, gripper_depth]))

    def gripper_pose(self, q) -> np.ndarray:
        """World pose(s) ``X_WE`` (4×4 or (N, 4, 4)) of F_e at the PSM configuration(s) ``q``."""
        return self.X_W0 @ forward_kinematics(q) @ self.X_TE

    def tool_tip_pose(self, X_WE) -> np.ndarray:
        """Tool-tip pose(s) ``X_0T = X_0W (X_WE X_ET)`` (RCM frame) that put F_e at the world
        pose(s) ``X_WE`` (..., 4, 4)."""
        return _tool_tip_chain(np.matmul, self.X_0W, np.asarray(X_WE, dtype=float), self.X_ET)[1]

    def tool_tip_poses12(self, X_WE12: tuple) -> tuple[tuple, tuple]:
        """The tool tip that puts F_e at the world pose ``X_WE12`` in the world (``X_WT = X_WE X_ET``)
        and in the RCM frame (``X_0T``, as :meth:`tool_tip_pose`), as 12-tuples."""
        return _tool_tip_chain(compose12, self.X_0W12, X_WE12, self.X_ET12)

    def point_in_rcm(self, p_W) -> np.ndarray:
        """World point(s) ``p_W`` (3,) in the RCM frame."""
        return self.X_0W[:3, :3] @ p_W + self.X_0W[:3, 3]

    def gripper_jacobian_at(self, frames: list) -> np.ndarray:
        """Geometric Jacobian (rows ``[v; ω]``, RCM frame) of F_e's origin, from the frames of :func:`chain_one`."""
        return jacobian_at(frames, point_on_tool(frames[6], self.p_TE))


def _tool_tip_chain(compose, X_0W, X_WE, X_ET):
    """``(X_WT, X_0T)``: the tool tip in the world, ``X_WE X_ET``, and in the RCM frame, ``X_0W X_WT``,
    with ``compose`` the product of the poses' form (arrays or 12-tuples)."""
    X_WT = compose(X_WE, X_ET)
    return X_WT, compose(X_0W, X_WT)


class InverseKinematicsError(ValueError):
    """The requested tool-tip pose has no inverse-kinematics solution."""


@dataclass(frozen=True)
class IkSolution:
    """A batch of inverse-kinematics results.

    Attributes:
      q: (N, 6) joint positions (undefined where ``reachable`` is False).
      reachable: (N,) True where the pose has a solution (limits are *not* checked:
        use :func:`within_limits`).
      reason: (N,) short text for unreachable samples ('' where reachable).
      axes, origins: (N, 6, 3) joint axes and joint-frame origins (RCM frame) at
        ``q``, when asked for (``joint_axes=True``).
    """

    q: np.ndarray
    reachable: np.ndarray
    reason: np.ndarray
    axes: np.ndarray | None = None
    origins: np.ndarray | None = None


def _wrap(angle):
    """``angle`` wrapped into [−π, π) (floats or arrays)."""
    return (angle + math.pi) % _TWO_PI - math.pi


_A6 = float(DH_A[5])
_OFFSET5, _OFFSET6 = float(DH_OFFSET[4]), float(DH_OFFSET[5])
_INSERTION_TO_WRIST = float(INSERTION_TO_WRIST)
_TWO_PI = 2.0 * math.pi

class _Math(NamedTuple):
    """The elementary functions :func:`_ik_closed_form` is written in; ``select(c, a, b)`` is
    ``a`` where ``c`` holds, else ``b``."""

    sqrt: object
    hypot: object
    atan2: object
    cos: object
    sin: object
    select: object


#: On plain floats (the single-pose path) and on arrays (the batches).
_FLOAT_MATH = _Math(math.sqrt, math.hypot, math.atan2, math.cos, math.sin, lambda c, a, b: a if c else b)
_ARRAY_MATH = _Math(np.sqrt, np.hypot, np.arctan2, np.cos, np.sin, np.where)


def _ik_closed_form(p, R06, x5, q1_ref, f):
    """The closed-form IK for one choice of the wrist common-normal direction ``x5``, written
    once for one pose (plain floats, ``f = _FLOAT_MATH``) and for a batch (each component an
    (N,) array, ``f = _ARRAY_MATH``).

    ``p``: the tool-tip position (3 components); ``R06``: the rotation ``R_06`` row by row
    (9 components); ``x5``: the wrist common normal (3 components); ``q1_ref``: q1 where the
    shaft lies on the outer-yaw axis (within :data:`POLE_TOLERANCE`), where the pose does not
    determine it.

    Returns ``(q, parts)``: the six joint values and ``(w, u, x3, y3, c4, s4)`` — the wrist-pitch
    point, the shaft direction ``z_3``, the axes ``x_3`` and ``y_3`` (RCM frame, 3 components
    each) and the cosine and sine of q4, from which :func:`_ik_branch` builds the joint axes.
    """
    sqrt, hypot, atan2, cos, sin, select = f
    wx, wy, wz = p[0] - _A6 * x5[0], p[1] - _A6 * x5[1], p[2] - _A6 * x5[2]  # wrist-pitch point
    length = sqrt(wx * wx + wy * wy + wz * wz)
    ux, uy, uz = wx / length, wy / length, wz / length  # shaft direction z_3 = (s1 c2, -s2, -c1 c2)
    h = hypot(ux, uz)
    q1 = select(h < POLE_TOLERANCE, q1_ref, atan2(ux, -uz))
    q2 = atan2(-uy, h)
    c1, s1, c2, s2 = cos(q1), sin(q1), cos(q2), sin(q2)
    # rows of R_30 = R_03ᵀ: x_3 = (-s1 s2, -c2, c1 s2), y_3 = (-c1, 0, -s1), z_3 = u
    ax, ay, az = -s1 * s2, -c2, c1 * s2
    bx, bz = -c1, -s1
    m00, _, m02, m10, _, m12, m20, _, m22 = R06  # the middle column is not needed
    # the entries of R_36 = R_30 R_06 and x5 in frame 3 that the closed form needs
    r36_00 = ax * m00 + ay * m10 + az * m20
    r36_10 = bx * m00 + bz * m20
    r36_20 = ux * m00 + uy * m10 + uz * m20
    r36_02 = ax * m02 + ay * m12 + az * m22
    r36_12 = bx * m02 + bz * m22
    r36_22 = ux * m02 + uy * m12 + uz * m22
    x5_0 = ax * x5[0] + ay * x5[1] + az * x5[2]
    x5_1 = bx * x5[0] + bz * x5[2]
    x5_2 = ux * x5[0] + uy * x5[1] + uz * x5[2]
    # R_36 = Rz(q4) Rx(-π/2) Rz(θ5) Rx(-π/2) Rz(θ6): its third column is
    # (-s5 c4, -s5 s4, -c5) and x5 in frame 3 is (c5 c4, c5 s4, -s5).
    theta5 = atan2(-x5_2, -r36_22)
    c5, s5 = cos(theta5), sin(theta5)
    q4 = atan2(-s5 * r36_12 + c5 * x5_1, -s5 * r36_02 + c5 * x5_0)
    c4, s4 = cos(q4), sin(q4)
    # Rz(θ6) = (R_35 Rx(-π/2))ᵀ R_36; the first two columns of R_35 Rx(-π/2) are
    # (c4 c5, s4 c5, -s5) and (s4, -c4, 0).
    cos6 = c4 * c5 * r36_00 + s4 * c5 * r36_10 - s5 * r36_20
    sin6 = s4 * r36_00 - c4 * r36_10
    q = (q1, q2, length - _INSERTION_TO_WRIST, q4, _wrap(theta5 - _OFFSET5), _wrap(atan2(sin6, cos6) - _OFFSET6))
    return q, ((wx, wy, wz), (ux, uy, uz), (ax, ay, az), (bx, 0.0, bz), c4, s4)


def _ik_branch(p: np.ndarray, R_06: np.ndarray, x5: np.ndarray, joint_axes: bool = False, q1_ref=0.0):
    """:func:`_ik_closed_form` of a batch: ``p`` and ``x5`` (N, 3), ``R_06`` (N, 3, 3), ``q1_ref``
    scalar or (N,); returns q (N, 6).

    With ``joint_axes`` also returns the joint axes ``z_i`` and the origins of the
    revolute joints' frames (each (N, 6, 3), RCM frame) at the solution: the
    geometric Jacobian's ingredients, without a separate forward-kinematics pass.
    """
    n = len(p)
    q_parts, (w, u, x3, y3, c4, s4) = _ik_closed_form(p.T, R_06.reshape(n, 9).T, x5.T, q1_ref, _ARRAY_MATH)
    q = np.empty((n, NUM_JOINTS))
    for i, qi in enumerate(q_parts):
        q[:, i] = qi
    if not joint_axes:
        return q
    # z_1 = (0, -1, 0); z_2 = y_3; z_3 = z_4 = u; z_5 = y_4 = -s4 x_3 + c4 y_3; z_6 from R_06.
    # Origins: o_1 = o_2 = RCM, o_4 = o_5 = wrist point, o_6 = tool tip (o_3: prismatic, unused).
    axes = np.empty((n, 6, 3))
    axes[:, 0] = (0.0, -1.0, 0.0)
    for k in range(3):
        axes[:, 1, k] = y3[k]
        axes[:, 2, k] = axes[:, 3, k] = u[k]
        axes[:, 4, k] = -s4 * x3[k] + c4 * y3[k]
    axes[:, 5] = R_06[:, :, 2]
    origins = np.zeros((n, 6, 3))
    for k in range(3):
        origins[:, 2, k] = (q[:, 2] + DH_OFFSET[2]) * u[k]
        origins[:, 3, k] = origins[:, 4, k] = w[k]
    origins[:, 5] = p
    return q, axes, origins


def _unwrap_near(angle: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The 2π-equivalent of ``angle`` nearest ``reference``."""
    return angle + 2.0 * np.pi * np.round((reference - angle) / (2.0 * np.pi))


_REVOLUTE = np.flatnonzero(~PRISMATIC)


def _unwrap_columns(a: np.ndarray) -> np.ndarray:
    """Removes 2π jumps between consecutive rows (like np.unwrap, with less overhead)."""
    d = np.diff(a, axis=0)
    correction = np.cumsum(-2.0 * np.pi * np.round(d / (2.0 * np.pi)), axis=0)
    out = a.copy()
    out[1:] += correction
    return out


def _distance(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Squared distance between configurations, revolute differences taken modulo 2π
    (q5 = π and q5 = −π are the same joint angle)."""
    d = np.asarray(q - q_ref, dtype=float)
    d = np.where(PRISMATIC, d, _wrap(d))
    return np.sum(d**2, axis=-1)


def _wrist_geometry(X: np.ndarray):
    """Per pose: tip position, R_06, the unit common normal ±x5, reachability and reason."""
    p = X[:, :3, 3]
    R_06 = X[:, :3, :3] @ _R_T6
    return (p, R_06) + _wrist_normal(p, R_06)


#: Why a pose has no IK solution.
_TIP_TOO_CLOSE = f"tool tip within {MIN_TIP_DISTANCE_FROM_RCM * 1e3:g} mm of the RCM"
_WRIST_UNDETERMINED = "jaw (yaw) axis passes through the RCM: wrist position undetermined"
_NOT_EXACT = "no exact solution (closed form did not reproduce the pose)"


def _wrist_normal(p: np.ndarray, R_06: np.ndarray):
    """The unit common normal ±x5 of the wrist, reachability and the reasons where not."""
    z6 = R_06[:, :, 2]
    w = p - np.einsum("ni,ni->n", p, z6)[:, None] * z6
    w_norm = np.sqrt(np.einsum("ni,ni->n", w, w))
    too_close = np.einsum("ni,ni->n", p, p) < MIN_TIP_DISTANCE_FROM_RCM**2
    degenerate = w_norm < WRIST_DEGENERACY_TOLERANCE
    reachable = ~(too_close | degenerate)
    reason = np.full(len(p), "", dtype=object)
    if not reachable.all():
        reason[degenerate] = _WRIST_UNDETERMINED
        reason[too_close] = _TIP_TOO_CLOSE
        w = np.where(reachable[:, None], w, np.array([1.0, 0.0, 0.0]))
        w_norm = np.where(reachable, w_norm, 1.0)
    return w / w_norm[:, None], reachable, reason


def _both_branches(X: np.ndarray, q1_ref=0.0):
    """IK for both wrist branches; returns (q_plus, q_minus, reachable, reason)."""
    p, R_06, unit, reachable, reason = _wrist_geometry(X)
    return (_ik_branch(p, R_06, unit, q1_ref=q1_ref), _ik_branch(p, R_06, -unit, q1_ref=q1_ref),
            reachable, reason)


def _verify(q: np.ndarray, X: np.ndarray, reachable: np.ndarray, reason: np.ndarray) -> None:
    """Marks samples whose closed-form answer does not reproduce the pose as unreachable."""
    X_fk = forward_kinematics(q)
    bad = reachable & (np.max(np.abs(X_fk[:, :3, :] - X[:, :3, :]), axis=(-1, -2)) > 1e-8)
    reachable &= ~bad
    reason[bad] = _NOT_EXACT


def _pose_batch(X) -> tuple[np.ndarray, bool]:
    Xb, single = batch_of(X, "X", (4, 4))
    if len(Xb) == 1:
        R = Xb[0, :3, :3]
        if (np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0
                or np.max(np.abs(Xb[0, 3] - (0.0, 0.0, 0.0, 1.0))) > 1e-12):
            raise ValueError("X must be rigid transforms (orthonormal rotation, det +1, last row [0 0 0 1])")
        return Xb, single
    R = Xb[:, :3, :3]
    ortho = np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)), axis=(-1, -2))
    det = np.linalg.det(R)
    if np.any(ortho > 1e-6) or np.any(det < 0) or np.any(np.abs(Xb[:, 3] - [0, 0, 0, 1]) > 1e-12):
        raise ValueError("X must be rigid transforms (orthonormal rotation, det +1, last row [0 0 0 1])")
    return Xb, single


def _distance_one(q: list, q_ref) -> float:
    """:func:`_distance` of one pair of configurations (plain floats)."""
    total = 0.0
    for i in range(NUM_JOINTS):
        d = q[i] - q_ref[i]
        if not _DH_ROWS[i][5]:
            d = (d + math.pi) % _TWO_PI - math.pi
        total += d * d
    return total




def ik_pose(X: tuple, q_ref) -> tuple[list, list | None, str]:
    """Closed-form IK of one tool-tip pose in plain floats.

    Args:
      X: the pose ``X_0T`` as a 12-tuple (rotation row by row, then the position; the
        layout of :func:`chain_one`).
      q_ref: six floats: the branch nearest them is chosen and joint 4 unwrapped next to them.
    Returns:
      (q as a list of six floats, the frames of :func:`chain_one` at q — the verifying
      forward kinematics — or None when unreachable, '' or the reason it is not).
    """
    t00, t01, t02, t10, t11, t12, t20, t21, t22, px, py, pz = X
    p = (px, py, pz)
    # R_06 = R_0T R_6Tᵀ: columns (−y_T, z_T, −x_T)
    R06 = (-t01, t02, -t00, -t11, t12, -t10, -t21, t22, -t20)
    zx, zy, zz = -t00, -t10, -t20
    pz6 = px * zx + py * zy + pz * zz
    wx, wy, wz = px - pz6 * zx, py - pz6 * zy, pz - pz6 * zz
    w_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    if px * px + py * py + pz * pz < MIN_TIP_DISTANCE_FROM_RCM**2:
        return [0.0] * NUM_JOINTS, None, _TIP_TOO_CLOSE
    if w_norm < WRIST_DEGENERACY_TOLERANCE:
        return [0.0] * NUM_JOINTS, None, _WRIST_UNDETERMINED
    ux, uy, uz = wx / w_norm, wy / w_norm, wz / w_norm
    best, best_d = None, math.inf
    for x5 in ((ux, uy, uz), (-ux, -uy, -uz)):
        q = list(_ik_closed_form(p, R06, x5, q_ref[0], _FLOAT_MATH)[0])
        q[3] += _TWO_PI * round((q_ref[3] - q[3]) / _TWO_PI)
        d = _distance_one(q, q_ref)
        if d < best_d:
            best, best_d = q, d
    frames = chain_one(best)
    tip = frames[6]
    if max(map(abs, map(operator.sub, tip, X))) > 1e-8:
        return best, None, _NOT_EXACT
    return best, frames, ""


def _ik_one(X: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, bool, str]:
    """Closed-form IK of one pose (fast path of :func:`inverse_kinematics_with_status`)."""
    R, p = X[:3, :3].ravel().tolist(), X[:3, 3].tolist()
    q, frames, why = ik_pose(tuple(R + p), q_ref.tolist())
    return np.array(q), frames is not None, why


def inverse_kinematics_with_status(X, q_near=None) -> IkSolution:
    """Closed-form IK for a batch of tool-tip poses, reporting unreachable samples.

    Args:
      X: (4, 4) or (N, 4, 4) tool-tip poses in the RCM frame.
      q_near: (6,) or (N, 6) reference configuration(s) (default zeros). Of the two
        wrist branches the one nearest ``q_near`` is returned, and joint 4 is the
        2π-equivalent nearest ``q_near[3]`` (never wrapped into [−π, π]).
    Returns:
      :class:`IkSolution` with ``q`` of shape (N, 6).
    """
    Xb, _ = _pose_batch(X)
    n = len(Xb)
    if n == 1 and (q_near is None or np.shape(q_near) in ((6,), (1, 6))):
        q_ref = np.zeros(NUM_JOINTS) if q_near is None else _joint_batch(q_near)[0][0]
        q, ok, why = _ik_one(Xb[0], q_ref)
        return IkSolution(q=q[np.newaxis], reachable=np.array([ok]), reason=np.array([why], dtype=object))
    if q_near is None:
        q_ref = np.zeros((n, NUM_JOINTS))
    else:
        q_ref, _ = _joint_batch(q_near)
        if len(q_ref) not in (1, n):
            raise ValueError(f"q_near must have shape (6,) or ({n}, 6); got {np.shape(q_near)}")
        q_ref = np.broadcast_to(q_ref, (n, NUM_JOINTS))
    q_plus, q_minus, reachable, reason = _both_branches(Xb, q_ref[:, 0])
    for q in (q_plus, q_minus):
        q[:, 3] = _unwrap_near(q[:, 3], q_ref[:, 3])
    use_plus = _distance(q_plus, q_ref) <= _distance(q_minus, q_ref)
    q = np.where(use_plus[:, None], q_plus, q_minus)
    _verify(q, Xb, reachable, reason)
    return IkSolution(q=q, reachable=reachable, reason=reason)


def inverse_kinematics(X, q_near=None) -> np.ndarray:
    """Closed-form IK of the tool-tip pose ``X`` (in the RCM frame).

    The first three joints form the RCM chain: the wrist-pitch point fixes q1–q3 and
    the tool orientation then fixes q4–q6. Of the two wrist branches, the one
    nearest ``q_near`` (default zeros) is returned; q4 is unwrapped to the
    2π-equivalent nearest ``q_near[3]``. Joint limits are not applied (see
    :func:`within_limits`).

    Raises:
      InverseKinematicsError: (a ValueError) if any pose is unreachable — the tool
        tip within 1 mm of the RCM, or the jaw axis through the RCM.
    Returns:
      (6,) or (N, 6) joint positions.
    """
    _, single = _pose_batch(X)
    sol = inverse_kinematics_with_status(X, q_near)
    if not np.all(sol.reachable):
        k = int(np.argmin(sol.reachable))
        raise InverseKinematicsError(f"pose X[{k}] is unreachable: {sol.reason[k]}")
    return sol.q[0] if single else sol.q


def inverse_kinematics_trajectory(X, q_start=None, verify: bool = True, validate: bool = True,
                                  joint_axes: bool = False) -> IkSolution:
    """IK along a pose trajectory, continuous from the configuration ``q_start``.

    The wrist branch nearest ``q_start`` at the first sample is kept for the whole
    trajectory (the branches only meet where the jaw axis passes through the RCM),
    and the revolute joints are unwrapped along the samples, joint 4 anchored at the
    2π-equivalent nearest ``q_start[3]``. Fully vectorized.

    Args:
      X: (N, 4, 4) tool-tip poses in the RCM frame, consecutive along the path.
      q_start: (6,) configuration the first sample is continued from; ``None``
        starts from the first sample's own solution (the branch nearest zero, every
        angle in (−π, π]) — the grasp configuration of a path that starts grasped.
      verify: check each answer by forward kinematics (unverifiable samples are
        marked unreachable).
      validate: check that X holds rigid transforms (False for trusted callers).
      joint_axes: also return the joint axes and origins (for the Jacobian).
    """
    Xb, _ = _pose_batch(X) if validate else (np.asarray(X), False)
    sol = ik_path(Xb[:, :3, 3], Xb[:, :3, :3] @ _R_T6, q_start, joint_axes)
    if verify:
        _verify(sol.q, Xb, sol.reachable, sol.reason)
    return sol


def ik_path(p_0T: np.ndarray, R_06: np.ndarray, q_start=None, joint_axes: bool = False) -> IkSolution:
    """Core of :func:`inverse_kinematics_trajectory` on tool-tip positions ``p_0T``
    (N, 3) and frame-6 rotations ``R_06 = R_0T R_6Tᵀ`` (N, 3, 3), unchecked and
    unverified (the closed form is exact wherever it reports a solution)."""
    p = p_0T
    unit, reachable, reason = _wrist_normal(p, R_06)
    # One batch: the + branch at every sample and the − branch at the first.
    both = _ik_branch(np.vstack([p, p[:1]]), np.concatenate([R_06, R_06[:1]]), np.vstack([unit, -unit[:1]]),
                      joint_axes=joint_axes)
    if joint_axes:
        both, axes, origins = both[0], both[1][:-1], both[2][:-1]
    q, first = both[:-1], [both[0].copy(), both[-1].copy()]
    if q_start is None:
        q0 = first[0] if _distance(first[0], 0.0) <= _distance(first[1], 0.0) else first[1]
    else:
        q0 = finite_array(q_start, "q_start")
        if q0.shape != (NUM_JOINTS,):
            raise ValueError(f"q_start must have shape (6,); got {q0.shape}")
    for f in first:
        f[3] = _unwrap_near(f[3], q0[3])
    if not joint_axes:
        axes = origins = None
    if _distance(first[0], q0) > _distance(first[1], q0):
        branch = _ik_branch(p, R_06, -unit, joint_axes=joint_axes)
        q, axes, origins = branch if joint_axes else (branch, None, None)
    q[:, _REVOLUTE] = _unwrap_columns(q[:, _REVOLUTE])
    q[:, 3] += _unwrap_near(q[0, 3], q0[3]) - q[0, 3]
    return IkSolution(q=q, reachable=reachable, reason=reason, axes=axes, origins=origins)


@dataclass(frozen=True)
class ClikResult:
    """A closed-loop IK run: joint trajectory, saturation flags and task errors.

    Attributes:
      q: (N, 6) joint positions at each sample.
      qdot: (N, 6) joint velocities commanded over each step (last row repeats).
      saturated: (N, 6) True where a joint was held at its limit.
      error: (N, 6) task error ``[p_d − p; log(R_d Rᵀ)]`` at each sample.
    """

    q: np.ndarray
    qdot: np.ndarray
    saturated: np.ndarray
    error: np.ndarray


def clik_step(q, X_desired, V_desired, dt: float, gain: float = 100.0, saturate: bool = True,
              damping: float = DLS_DAMPING, limits: JointLimits = PAPER):
    """One step of closed-loop inverse kinematics (first-order, Euler).

    ``q̇ = J⁺ (V_d + K e)``, with ``e = [p_d − p; log(R_d Rᵀ)]`` and ``J⁺`` the damped
    least-squares inverse ``Jᵀ (J Jᵀ + damping² I)⁻¹`` (the damping keeps the step
    finite at a singularity; 1e-4 changes nothing away from one). With ``saturate``,
    joints that would cross a limit of ``limits`` (default Table II) are held at it.

    Returns:
      (q_next, qdot, saturated mask).
    """
    q = finite_array(q, "q")
    if q.shape != (NUM_JOINTS,):
        raise ValueError(f"q must have shape (6,); got {q.shape}")
    V = np.asarray(V_desired, dtype=float)
    if V.shape != (6,):
        raise ValueError(f"V_desired must have shape (6,); got {V.shape}")
    X = np.asarray(X_desired, dtype=float)
    q_next, qdot, sat = clik_step_one(q.tolist(), pose12(X), V.tolist(), dt, gain, saturate, damping**2 * np.eye(6),
                                       bounds=joint_bounds(limits))
    return np.array(q_next), np.array(qdot), np.array(sat)


def clik_step_one(q: list, X_desired: tuple, V_desired: list, dt: float, gain: float, saturate: bool,
                   damping_matrix: np.ndarray, frames: list | None = None,
                   bounds: tuple[list, list] | None = None) -> tuple[list, list, list]:
    """:func:`clik_step` in plain floats (q and the twist as lists, the pose as a 12-tuple;
    ``damping_matrix`` is ``damping² I``; ``frames``: ``chain_one(q)`` if the caller has it;
    ``bounds``: ``(lower, upper)`` as lists, default Table II — see :func:`joint_bounds`).
    Returns lists (q_next, qdot, saturated flags)."""
    if frames is None:
        frames = chain_one(q)
    tip = frames[6]
    J = jacobian_at(frames, tip[9:])
    ex, ey, ez = rotation_error9(X_desired, tip)
    e = (X_desired[9] - tip[9], X_desired[10] - tip[10], X_desired[11] - tip[11], ex, ey, ez)
    task = [v + gain * ei for v, ei in zip(V_desired, e)]
    qdot = (J.T @ solve(J @ J.T + damping_matrix, task)).tolist()
    q_next = [qi + dt * qd for qi, qd in zip(q, qdot)]
    sat = [False] * NUM_JOINTS
    if saturate:
        lower, upper = bounds if bounds is not None else (_LOWER, _UPPER)
        clipped = [min(max(x, lo), hi) for x, lo, hi in zip(q_next, lower, upper)]
        sat = [c != x for c, x in zip(clipped, q_next)]
        q_next = clipped
        qdot = [(x - qi) / dt for x, qi in zip(q_next, q)]
    return q_next, qdot, sat


_LOWER, _UPPER = LOWER_LIMITS.tolist(), UPPER_LIMITS.tolist()


def joint_bounds(limits: JointLimits) -> tuple[list, list]:
    """``(lower, upper)`` of ``limits`` as lists of floats (the plain-float paths' form)."""
    return limits.lower.tolist(), limits.upper.tolist()


def clik_track(X_desired, V_desired, dt: float, q0, gain: float = 100.0, saturate: bool = True,
               limits: JointLimits = PAPER) -> ClikResult:
    """Follows a tool-tip pose trajectory by CLIK from ``q0``.

    Args:
      X_desired: (N, 4, 4) desired tool-tip poses (RCM frame) at times ``k·dt``.
      V_desired: (N, 6) desired twists ``[v; ω]`` (RCM frame) — the feedforward term.
      dt: sample period [s] (> 0).
      q0: (6,) start configuration.
      gain: CLIK error gain K [1/s]; stable for ``gain·dt < 2``.
      limits: the joint limits the saturation holds the joints at (default Table II).
    """
    Xd, _ = _pose_batch(X_desired)
    Vd, _ = batch_of(V_desired, "V_desired", (6,))
    if len(Vd) != len(Xd):
        raise ValueError(f"V_desired must have {len(Xd)} rows like X_desired; got {len(Vd)}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0; got {dt}")
    if not (np.isfinite(gain) and 0 <= gain * dt < 2):
        raise ValueError(f"gain must satisfy 0 <= gain*dt < 2 for a stable CLIK; got gain={gain}, dt={dt}")
    n = len(Xd)
    q = np.empty((n, NUM_JOINTS))
    qdot = np.zeros((n, NUM_JOINTS))
    sat = np.zeros((n, NUM_JOINTS), dtype=bool)
    q[0] = finite_array(q0, "q0")
    for k in range(n - 1):
        q[k + 1], qdot[k], sat[k + 1] = clik_step(q[k], Xd[k], Vd[k], dt, gain, saturate, limits=limits)
    qdot[-1] = qdot[-2] if n > 1 else 0.0
    err = pose_error(Xd, forward_kinematics(q))
    return ClikResult(q=q, qdot=qdot, saturated=sat, error=err)


__all__ = [
    "JOINT_NAMES", "LOWER_LIMITS", "UPPER_LIMITS", "VELOCITY_LIMITS", "ACCELERATION_LIMITS", "R_6T", "JAW_LENGTH",
    "JAW_WIDTH", "JAW_THICKNESS", "JAW_GAP",
    "JointLimits", "PAPER", "DVRK", "JOINT_LIMIT_SETS", "joint_limit_set", "DVRK_LOWER_LIMITS", "DVRK_UPPER_LIMITS",
    "forward_kinematics", "jacobian", "jacobian_of_frame", "link_frames", "within_limits",
    "inverse_kinematics", "inverse_kinematics_with_status", "inverse_kinematics_trajectory",
    "InverseKinematicsError", "IkSolution", "ToolGeometry", "GRIPPER_DEPTH", "R_TE", "clik_step", "clik_track", "ClikResult", "inverse_pose",
    # the single-pose fast paths the systems run on (the batched functions above are cross-tested with them)
    "chain_one", "jacobian_at", "point_on_tool", "ik_pose", "clik_step_one", "joint_bounds",
]
