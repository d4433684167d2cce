"""Kinematics of the dVRK Patient Side Manipulator (large needle driver), in NumPy.

Everything here is vectorized over a batch of configurations: a ``q`` of shape
``(6,)`` gives single results, ``(N, 6)`` gives stacked ones.

Frames (``DVRK_KINEMATICS.md``): frame 0 is the remote centre of motion (RCM);
frames 1–6 follow the modified (Craig) DH table below, with
``T_i = RotX(alpha_i) TransX(a_i) RotZ(theta_i) TransZ(d_i)``; the tool-tip frame
``T`` is frame 6 rotated by :data:`R_6T` (the dVRK control point at the jaw pivot;
``z_T`` along the jaws, ``x_T`` along minus the jaw hinge axis).

Twists and Jacobian rows are ordered ``[v; ω]`` (see :mod:`drake_suture.spatial`).
Joint 3 (insertion) is prismatic, in metres; the rest are revolute, in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_suture._checks import batch_of, finite_array
from drake_suture.spatial import homogeneous, inverse_pose, pose_error, rot_x, rot_z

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

#: Joint limits of the paper's Table II (deg → rad; joint 3 in m).
LOWER_LIMITS = np.array([np.deg2rad(-60), np.deg2rad(-90), 0.05, np.deg2rad(-180), np.deg2rad(-90), np.deg2rad(-90)])
UPPER_LIMITS = np.array([np.deg2rad(60), np.deg2rad(90), 0.25, np.deg2rad(180), np.deg2rad(90), np.deg2rad(90)])
#: dVRK joint-trajectory velocity limits (rad/s; joint 3 m/s).
VELOCITY_LIMITS = np.array([np.deg2rad(90), np.deg2rad(90), 0.2, np.deg2rad(1080), np.deg2rad(1080), np.deg2rad(1080)])

#: The wrist-pitch point sits at distance ``q3 + INSERTION_TO_WRIST`` from the RCM along the shaft.
INSERTION_TO_WRIST = DH_OFFSET[2] + DH_D[3]  # -0.0156 m
#: The dVRK refuses IK for tool-tip positions this close to the RCM [m].
MIN_TIP_DISTANCE_FROM_RCM = 0.001
#: Below this distance of the RCM from the jaw (yaw) axis the wrist pitch point is
#: not determined by the tool pose (the yaw axis passes through the RCM) [m].
WRIST_DEGENERACY_TOLERANCE = 1e-6

_R_T6 = R_6T.T


def _joint_batch(q) -> tuple[np.ndarray, bool]:
    return batch_of(q, "q", (NUM_JOINTS,))


def _dh_transform(alpha: float, a: float, theta: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Modified DH transforms RotX(alpha) TransX(a) RotZ(theta) TransZ(d), batched over theta/d."""
    R = rot_x(np.full_like(theta, alpha)) @ rot_z(theta)
    p = np.stack([np.full_like(theta, a), np.zeros_like(theta), np.zeros_like(theta)], -1) + R[..., :, 2] * d[..., None]
    return homogeneous(R, p)


def link_frames(q) -> np.ndarray:
    """Poses ``X_0i`` of DH frames 1–6 and the tool tip, shape (N, 7, 4, 4) (or (7, 4, 4))."""
    qb, single = _joint_batch(q)
    n = qb.shape[0]
    X = np.empty((n, 7, 4, 4))
    current = np.broadcast_to(np.eye(4), (n, 4, 4))
    for i in range(NUM_JOINTS):
        if PRISMATIC[i]:
            theta, d = np.zeros(n), qb[:, i] + DH_OFFSET[i]
        else:
            theta, d = qb[:, i] + DH_OFFSET[i], np.full(n, DH_D[i])
        current = current @ _dh_transform(DH_ALPHA[i], DH_A[i], theta, d)
        X[:, i] = current
    X[:, 6] = X[:, 5]
    X[:, 6, :3, :3] = X[:, 5, :3, :3] @ R_6T
    return X[0] if single else X


def forward_kinematics(q) -> np.ndarray:
    """Pose ``X_0T`` of the dVRK tool-tip frame in the RCM frame.

    Args:
      q: joint positions, shape (6,) or (N, 6) [rad, joint 3 in m].
    Returns:
      (4, 4) or (N, 4, 4) homogeneous transforms.
    """
    return link_frames(q)[..., 6, :, :]


def jacobian(q) -> np.ndarray:
    """Geometric Jacobian of the tool-tip frame in the RCM frame, rows ``[v; ω]``.

    ``v`` is the velocity of the tool-tip origin and ``ω`` the angular velocity, both
    expressed in the RCM frame. Shape (6, 6) or (N, 6, 6).
    """
    X = link_frames(q)
    single = X.ndim == 3
    if single:
        X = X[np.newaxis]
    z = X[:, :6, :3, 2]  # joint axes z_i, (N, 6, 3)
    o = X[:, :6, :3, 3]  # frame origins, (N, 6, 3)
    p_tip = X[:, 6, :3, 3][:, np.newaxis, :]
    rev = ~PRISMATIC[np.newaxis, :, np.newaxis]
    lin = np.where(rev, np.cross(z, p_tip - o), z)
    ang = np.where(rev, z, 0.0)
    J = np.concatenate([lin, ang], axis=-1).transpose(0, 2, 1)  # (N, 6, 6)
    return J[0] if single else J


def jacobian_of_frame(q, p_TF) -> np.ndarray:
    """Geometric Jacobian (rows ``[v; ω]``, RCM frame) of a point ``F`` fixed to the tool.

    Args:
      q: (6,) or (N, 6) joint positions.
      p_TF: position of the frame origin in the tool-tip frame, shape (3,).
    """
    X = forward_kinematics(q)
    J = jacobian(q)
    r = np.einsum("...ij,j->...i", X[..., :3, :3], np.asarray(p_TF, dtype=float))
    J = J.copy()
    # v_F = v_T + ω × r = v_T − r × ω
    J[..., :3, :] -= np.cross(r[..., np.newaxis, :], np.swapaxes(J[..., 3:, :], -1, -2)).swapaxes(-1, -2)
    return J


def within_limits(q, margin: float = 0.0) -> np.ndarray:
    """True where every joint lies strictly inside its Table II range shrunk by ``margin``.

    ``margin`` is a fraction of each joint's range (0 ≤ margin < 0.5).
    """
    qb, single = _joint_batch(q)
    span = UPPER_LIMITS - LOWER_LIMITS
    ok = np.all((qb > LOWER_LIMITS + margin * span) & (qb < UPPER_LIMITS - margin * span), axis=-1)
    return ok[0] if single else ok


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
    """

    q: np.ndarray
    reachable: np.ndarray
    reason: np.ndarray


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _ik_branch(p: np.ndarray, R_06: np.ndarray, x5: np.ndarray) -> np.ndarray:
    """Closed-form IK for one choice of the wrist common-normal direction ``x5``."""
    p_w = p - DH_A[5] * x5  # wrist-pitch point
    length = np.linalg.norm(p_w, axis=-1)
    u = p_w / length[:, None]  # shaft direction z_3 = (s1 c2, -s2, -c1 c2)
    q1 = np.arctan2(u[:, 0], -u[:, 2])
    q2 = np.arctan2(-u[:, 1], np.hypot(u[:, 0], u[:, 2]))
    q3 = length - INSERTION_TO_WRIST
    R_03 = (
        rot_x(np.full_like(q1, DH_ALPHA[0])) @ rot_z(q1 + DH_OFFSET[0])
        @ rot_x(np.full_like(q1, DH_ALPHA[1])) @ rot_z(q2 + DH_OFFSET[1])
        @ rot_x(np.full_like(q1, DH_ALPHA[2]))
    )
    R_30 = np.swapaxes(R_03, -1, -2)
    R_36 = R_30 @ R_06
    x5_3 = np.einsum("nij,nj->ni", R_30, x5)
    # R_36 = Rz(q4) Rx(-π/2) Rz(θ5) Rx(-π/2) Rz(θ6): its third column is
    # (-s5 c4, -s5 s4, -c5) and x5 in frame 3 is (c5 c4, c5 s4, -s5).
    c5 = -R_36[:, 2, 2]
    s5 = -x5_3[:, 2]
    theta5 = np.arctan2(s5, c5)
    c5, s5 = np.cos(theta5), np.sin(theta5)
    q4 = np.arctan2(-s5 * R_36[:, 1, 2] + c5 * x5_3[:, 1], -s5 * R_36[:, 0, 2] + c5 * x5_3[:, 0])
    R_35 = rot_z(q4) @ rot_x(np.full_like(q4, DH_ALPHA[4])) @ rot_z(theta5)
    M = np.swapaxes(R_35 @ rot_x(np.full_like(q4, DH_ALPHA[5])), -1, -2) @ R_36  # = Rz(θ6)
    theta6 = np.arctan2(M[:, 1, 0], M[:, 0, 0])
    return np.stack([q1, q2, q3, q4, _wrap(theta5 - DH_OFFSET[4]), _wrap(theta6 - DH_OFFSET[5])], -1)


def _unwrap_near(angle: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The 2π-equivalent of ``angle`` nearest ``reference``."""
    return angle + 2.0 * np.pi * np.round((reference - angle) / (2.0 * np.pi))


def _distance(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    return np.sum((q - q_ref) ** 2, axis=-1)


def _both_branches(X: np.ndarray):
    """IK for both wrist branches; returns (q_plus, q_minus, reachable, reason)."""
    p = X[:, :3, 3]
    R_06 = X[:, :3, :3] @ _R_T6
    z6 = R_06[:, :, 2]
    w = p - np.einsum("ni,ni->n", p, z6)[:, None] * z6
    w_norm = np.linalg.norm(w, axis=-1)
    tip_dist = np.linalg.norm(p, axis=-1)
    reason = np.full(len(X), "", dtype=object)
    too_close = tip_dist < MIN_TIP_DISTANCE_FROM_RCM
    degenerate = (w_norm < WRIST_DEGENERACY_TOLERANCE) & ~too_close
    reason[degenerate] = "jaw (yaw) axis passes through the RCM: wrist position undetermined"
    reason[too_close] = f"tool tip within {MIN_TIP_DISTANCE_FROM_RCM * 1e3:g} mm of the RCM"
    safe = np.where((w_norm > 0)[:, None], w / np.maximum(w_norm, 1e-300)[:, None], np.array([1.0, 0.0, 0.0]))
    q_plus = _ik_branch(p, R_06, safe)
    q_minus = _ik_branch(p, R_06, -safe)
    reachable = ~(too_close | degenerate)
    return q_plus, q_minus, reachable, reason


def _verify(q: np.ndarray, X: np.ndarray, reachable: np.ndarray, reason: np.ndarray) -> None:
    """Marks samples whose closed-form answer does not reproduce the pose as unreachable."""
    e = pose_error(X, forward_kinematics(q))
    bad = reachable & (np.max(np.abs(e), axis=-1) > 1e-8)
    reachable &= ~bad
    reason[bad] = "no exact solution (closed form did not reproduce the pose)"


def _pose_batch(X) -> tuple[np.ndarray, bool]:
    Xb, single = batch_of(X, "X", (4, 4))
    R = Xb[:, :3, :3]
    ortho = np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)), axis=(-1, -2))
    det = np.linalg.det(R)
    if np.any(ortho > 1e-6) or np.any(det < 0) or np.any(np.abs(Xb[:, 3] - [0, 0, 0, 1]) > 1e-12):
        raise ValueError("X must be rigid transforms (orthonormal rotation, det +1, last row [0 0 0 1])")
    return Xb, single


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
    if q_near is None:
        q_ref = np.zeros((n, NUM_JOINTS))
    else:
        q_ref, _ = _joint_batch(q_near)
        if len(q_ref) not in (1, n):
            raise ValueError(f"q_near must have shape (6,) or ({n}, 6); got {np.shape(q_near)}")
        q_ref = np.broadcast_to(q_ref, (n, NUM_JOINTS))
    q_plus, q_minus, reachable, reason = _both_branches(Xb)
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


def inverse_kinematics_trajectory(X, q_start) -> IkSolution:
    """IK along a pose trajectory, continuous from the configuration ``q_start``.

    The wrist branch nearest ``q_start`` at the first sample is kept for the whole
    trajectory (the branches only meet where the jaw axis passes through the RCM),
    and the revolute joints are unwrapped along the samples, joint 4 anchored at the
    2π-equivalent nearest ``q_start[3]``. Fully vectorized.

    Args:
      X: (N, 4, 4) tool-tip poses in the RCM frame, consecutive along the path.
      q_start: (6,) configuration the first sample is continued from.
    """
    Xb, _ = _pose_batch(X)
    q0 = finite_array(q_start, "q_start")
    if q0.shape != (NUM_JOINTS,):
        raise ValueError(f"q_start must have shape (6,); got {q0.shape}")
    q_plus, q_minus, reachable, reason = _both_branches(Xb)
    first = [q_plus[0].copy(), q_minus[0].copy()]
    for f in first:
        f[3] = _unwrap_near(f[3], q0[3])
    q = q_plus if _distance(first[0], q0) <= _distance(first[1], q0) else q_minus
    revolute = ~PRISMATIC
    q[:, revolute] = np.unwrap(q[:, revolute], axis=0)
    q[:, 3] += _unwrap_near(q[0, 3], q0[3]) - q[0, 3]
    _verify(q, Xb, reachable, reason)
    return IkSolution(q=q, reachable=reachable, reason=reason)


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
              damping: float = 1e-4):
    """One step of closed-loop inverse kinematics (first-order, Euler).

    ``q̇ = J⁺ (V_d + K e)``, with ``e = [p_d − p; log(R_d Rᵀ)]`` and ``J⁺`` the damped
    least-squares inverse ``Jᵀ (J Jᵀ + damping² I)⁻¹`` (the damping keeps the step
    finite at a singularity; 1e-4 changes nothing away from one). With ``saturate``,
    joints that would cross a Table II limit are held at it.

    Returns:
      (q_next, qdot, saturated mask).
    """
    q = finite_array(q, "q")
    if q.shape != (NUM_JOINTS,):
        raise ValueError(f"q must have shape (6,); got {q.shape}")
    J = jacobian(q)
    e = pose_error(np.asarray(X_desired), forward_kinematics(q))
    task = np.asarray(V_desired, dtype=float) + gain * e
    qdot = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), task)
    q_next = q + dt * qdot
    sat = np.zeros(NUM_JOINTS, dtype=bool)
    if saturate:
        clipped = np.clip(q_next, LOWER_LIMITS, UPPER_LIMITS)
        sat = clipped != q_next
        q_next = clipped
        qdot = (q_next - q) / dt
    return q_next, qdot, sat


def clik_track(X_desired, V_desired, dt: float, q0, gain: float = 100.0, saturate: bool = True) -> ClikResult:
    """Follows a tool-tip pose trajectory by CLIK from ``q0``.

    Args:
      X_desired: (N, 4, 4) desired tool-tip poses (RCM frame) at times ``k·dt``.
      V_desired: (N, 6) desired twists ``[v; ω]`` (RCM frame) — the feedforward term.
      dt: sample period [s] (> 0).
      q0: (6,) start configuration.
      gain: CLIK error gain K [1/s]; stable for ``gain·dt < 2``.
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
        q[k + 1], qdot[k], sat[k + 1] = clik_step(q[k], Xd[k], Vd[k], dt, gain, saturate)
    qdot[-1] = qdot[-2] if n > 1 else 0.0
    err = pose_error(Xd, forward_kinematics(q))
    return ClikResult(q=q, qdot=qdot, saturated=sat, error=err)


__all__ = [
    "JOINT_NAMES", "LOWER_LIMITS", "UPPER_LIMITS", "VELOCITY_LIMITS", "R_6T", "JAW_LENGTH",
    "forward_kinematics", "jacobian", "jacobian_of_frame", "link_frames", "within_limits",
    "inverse_kinematics", "inverse_kinematics_with_status", "inverse_kinematics_trajectory",
    "InverseKinematicsError", "IkSolution", "clik_step", "clik_track", "ClikResult", "inverse_pose",
]
