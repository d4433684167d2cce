"""The PSM follower's 1 ms update compiled: the forward map, the tool-tip pose, the closed-form IK
on the branch nearest the previous solution (:mod:`drake_suture.kinematics.psm_compiled`), the
damped-least-squares velocity feedforward and the command's limits, in one numba call.

The same formulas, in the same order of operations, as the plain-float path it stands for —
:meth:`drake_suture.systems.mapping.MappingParameters.forward_one`,
:meth:`drake_suture.kinematics.psm.ToolGeometry.tool_tip_poses12`,
:func:`drake_suture.kinematics.psm.ik_pose`, :func:`~drake_suture.kinematics.psm.jacobian_at` and
the per-joint bounds of :class:`~drake_suture.systems.psm_follower.PsmFollower` — so that the
follower's outputs equal the plain-float path's (``tests/systems/test_compiled_law.py``). Poses
are 12-vectors: the rotation row by row, then the position.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drake_suture.kinematics.psm_compiled import DH_ROWS, _compose, _matmul9, _rotate, ik, jacobian
from drake_suture import _compiled_cache
from drake_suture.kinematics import psm_compiled, small_linalg
from drake_suture.kinematics.small_linalg import damped_least_squares

_compiled_cache.drop_stale(__file__, (psm_compiled.__file__, psm_compiled.psm.__file__, small_linalg.__file__))


@njit(cache=True)
def follower_step(X_WM, V_WM, q_prev, prev, Rc_T, x_c, scale, X_ET, X_0W, damping2, bounds, period, tau, dh):
    """One update of the follower from the handle pose ``X_WM`` (12) and twist ``V_WM`` (6):
    ``(status, q_ik, desired, saturated)`` — status as :func:`ik` (non-zero: the follower holds),
    the IK solution, the command ``[q_d; v_d]`` (12) and the saturation flags (6). ``bounds`` (6, 5): per
    joint lower, upper, velocity limit, speed cap, velocity change per period."""
    # the forward map (MappingParameters.forward_one)
    px, py, pz = _rotate(Rc_T, X_WM[9] - x_c[0], X_WM[10] - x_c[1], X_WM[11] - x_c[2])
    X_WE = _matmul9(Rc_T, X_WM)
    X_WE[9], X_WE[10], X_WE[11] = scale * px, scale * py, scale * pz
    vx, vy, vz = _rotate(Rc_T, V_WM[0], V_WM[1], V_WM[2])
    wx, wy, wz = _rotate(Rc_T, V_WM[3], V_WM[4], V_WM[5])
    vx, vy, vz = scale * vx, scale * vy, scale * vz
    # the tool tip (ToolGeometry.tool_tip_poses12) and its twist in the RCM frame
    X_WT = _compose(X_WE, X_ET)
    X_0T = _compose(X_0W, X_WT)
    rx, ry, rz = X_WT[9] - X_WE[9], X_WT[10] - X_WE[10], X_WT[11] - X_WE[11]
    vtx, vty, vtz = vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx)
    V = np.empty(6)
    V[0], V[1], V[2] = _rotate(X_0W, vtx, vty, vtz)
    V[3], V[4], V[5] = _rotate(X_0W, wx, wy, wz)
    status, q, frames = ik(X_0T, q_prev, dh)
    desired = np.empty(12)
    sat = np.zeros(6)
    if status != 0:
        return status, q, desired, sat
    # q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ V, J at the tool tip (psm.jacobian_at)
    J = jacobian(frames, dh)
    qdot = damped_least_squares(J, damping2, V)
    h = period
    for i in range(6):
        lo, hi, v_max, v_cap, dv = bounds[i, 0], bounds[i, 1], bounds[i, 2], bounds[i, 3], bounds[i, 4]
        q_i = min(max(q[i], lo), hi)
        saturated = q_i != q[i]
        qd = 0.0 if saturated else min(max(qdot[i], -v_max), v_max)
        q_prev_cmd, v_prev_cmd = prev[i], prev[6 + i]
        v_goal = min(max(qd + (q_i - q_prev_cmd - h * qd) / tau, -v_cap), v_cap)
        v_new = min(max(v_goal, v_prev_cmd - dv), v_prev_cmd + dv)
        q_new = min(max(q_prev_cmd + h * v_new, lo), hi)
        desired[i] = q_new
        desired[6 + i] = (q_new - q_prev_cmd) / h
        sat[i] = 1.0 if saturated else 0.0
    return 0, q, desired, sat


def warm_up() -> None:
    """Compiles the follower's update and the PSM's compiled kinematics (or loads them from numba's
    on-disk cache)."""
    psm_compiled.warm_up()
    eye12 = np.r_[np.eye(3).ravel(), 0.0, 0.0, 0.0]
    tip = np.r_[np.eye(3).ravel(), 0.0, 0.0, -0.1]
    follower_step(tip.copy(), np.zeros(6), np.zeros(6), np.zeros(12), np.eye(3).ravel(), np.zeros(3), 1.0, eye12,
                  eye12.copy(), 1e-8, np.tile([-1.0, 1.0, 1.0, 1.0, 1.0], (6, 1)), 0.001, 0.01, DH_ROWS)


__all__ = ["follower_step", "warm_up", "DH_ROWS"]
