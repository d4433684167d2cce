"""The PSM's single-pose kinematics compiled (numba): the DH chain, the closed-form IK on the branch
nearest a reference, and one CLIK step.

The same formulas, in the same order of operations, as the plain-float single-pose path of
:mod:`drake_suture.kinematics.psm` — :func:`~drake_suture.kinematics.psm.chain_one`,
:func:`~drake_suture.kinematics.psm.ik_pose` (with its verifying forward kinematics) and
:func:`~drake_suture.kinematics.psm.clik_step_one` — for the systems that call them every 1 ms
(the PSM follower, the stitch executor); the tests hold them to that path. Poses are 12-vectors:
the rotation row by row, then the position.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_suture import _compiled_cache
from drake_suture.kinematics import psm, small_linalg
from drake_suture.kinematics.small_linalg import damped_least_squares

_compiled_cache.drop_stale(__file__, (psm.__file__, small_linalg.__file__))

_MIN_TIP2 = psm.MIN_TIP_DISTANCE_FROM_RCM ** 2
_WRIST_TOL = psm.WRIST_DEGENERACY_TOLERANCE
_POLE_TOL = psm.POLE_TOLERANCE
_A6 = float(psm.DH_A[5])
_OFFSET5, _OFFSET6 = float(psm.DH_OFFSET[4]), float(psm.DH_OFFSET[5])
_INSERTION_TO_WRIST = float(psm.INSERTION_TO_WRIST)
_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: The DH table per joint: cos α, sin α, a, d, offset, prismatic (1.0).
DH_ROWS = np.array([[*row[:5], 1.0 if row[5] else 0.0] for row in psm._DH_ROWS])


@njit(cache=True, inline="always")
def _matmul9(A, B):
    out = np.empty(12)
    out[0] = A[0] * B[0] + A[1] * B[3] + A[2] * B[6]
    out[1] = A[0] * B[1] + A[1] * B[4] + A[2] * B[7]
    out[2] = A[0] * B[2] + A[1] * B[5] + A[2] * B[8]
    out[3] = A[3] * B[0] + A[4] * B[3] + A[5] * B[6]
    out[4] = A[3] * B[1] + A[4] * B[4] + A[5] * B[7]
    out[5] = A[3] * B[2] + A[4] * B[5] + A[5] * B[8]
    out[6] = A[6] * B[0] + A[7] * B[3] + A[8] * B[6]
    out[7] = A[6] * B[1] + A[7] * B[4] + A[8] * B[7]
    out[8] = A[6] * B[2] + A[7] * B[5] + A[8] * B[8]
    return out


@njit(cache=True, inline="always")
def _rotate(A, x, y, z):
    return (A[0] * x + A[1] * y + A[2] * z, A[3] * x + A[4] * y + A[5] * z, A[6] * x + A[7] * y + A[8] * z)


@njit(cache=True, inline="always")
def _compose(A, B):
    out = _matmul9(A, B)
    px, py, pz = _rotate(A, B[9], B[10], B[11])
    out[9], out[10], out[11] = px + A[9], py + A[10], pz + A[11]
    return out


#: :mod:`~drake_suture.kinematics.psm`'s angle wrap and branch distance, compiled from their own source.
_wrap = njit(cache=True)(psm._wrap)
_distance = njit(cache=True)(psm._distance_one)


@njit(cache=True)
def _closed_form(p, R06, x5x, x5y, x5z, q1_ref):
    """:func:`drake_suture.kinematics.psm._ik_closed_form` of one pose (the float path)."""
    wx, wy, wz = p[0] - _A6 * x5x, p[1] - _A6 * x5y, p[2] - _A6 * x5z
    length = math.sqrt(wx * wx + wy * wy + wz * wz)
    ux, uy, uz = wx / length, wy / length, wz / length
    h = math.hypot(ux, uz)
    q1 = q1_ref if h < _POLE_TOL else math.atan2(ux, -uz)
    q2 = math.atan2(-uy, h)
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    ax, ay, az = -s1 * s2, -c2, c1 * s2
    bx, bz = -c1, -s1
    m00, m02, m10, m12, m20, m22 = R06[0], R06[2], R06[3], R06[5], R06[6], R06[8]
    r36_00 = ax * m00 + ay * m10 + az * m20
    r36_10 = bx * m00 + bz * m20
    r36_20 = ux * m00 + uy * m10 + uz * m20
    r36_02 = ax * m02 + ay * m12 + az * m22
    r36_12 = bx * m02 + bz * m22
    r36_22 = ux * m02 + uy * m12 + uz * m22
    x5_0 = ax * x5x + ay * x5y + az * x5z
    x5_1 = bx * x5x + bz * x5z
    x5_2 = ux * x5x + uy * x5y + uz * x5z
    theta5 = math.atan2(-x5_2, -r36_22)
    c5, s5 = math.cos(theta5), math.sin(theta5)
    q4 = math.atan2(-s5 * r36_12 + c5 * x5_1, -s5 * r36_02 + c5 * x5_0)
    c4, s4 = math.cos(q4), math.sin(q4)
    cos6 = c4 * c5 * r36_00 + s4 * c5 * r36_10 - s5 * r36_20
    sin6 = s4 * r36_00 - c4 * r36_10
    q = np.empty(6)
    q[0], q[1], q[2], q[3] = q1, q2, length - _INSERTION_TO_WRIST, q4
    q[4], q[5] = _wrap(theta5 - _OFFSET5), _wrap(math.atan2(sin6, cos6) - _OFFSET6)
    return q


@njit(cache=True)
def chain(q, dh):
    """:func:`drake_suture.kinematics.psm.chain_one`: the frames X_01 … X_06 and X_0T, (7, 12)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    frames = np.empty((7, 12))
    for i in range(6):
        ca, sa, a, d, offset, prismatic = dh[i, 0], dh[i, 1], dh[i, 2], dh[i, 3], dh[i, 4], dh[i, 5]
        if prismatic > 0.5:
            ct, st, d = 1.0, 0.0, q[i] + offset
        else:
            ct, st = math.cos(q[i] + offset), math.sin(q[i] + offset)
        sc, ss, cc, cs, ty, tz = st * ca, st * sa, ct * ca, ct * sa, -sa * d, ca * d
        px, py, pz = (r00 * a + r01 * ty + r02 * tz + px, r10 * a + r11 * ty + r12 * tz + py,
                      r20 * a + r21 * ty + r22 * tz + pz)
        r00, r01, r02 = r00 * ct + r01 * sc + r02 * ss, r00 * -st + r01 * cc + r02 * cs, r01 * -sa + r02 * ca
        r10, r11, r12 = r10 * ct + r11 * sc + r12 * ss, r10 * -st + r11 * cc + r12 * cs, r11 * -sa + r12 * ca
        r20, r21, r22 = r20 * ct + r21 * sc + r22 * ss, r20 * -st + r21 * cc + r22 * cs, r21 * -sa + r22 * ca
        f = frames[i]
        f[0], f[1], f[2], f[3], f[4], f[5] = r00, r01, r02, r10, r11, r12
        f[6], f[7], f[8], f[9], f[10], f[11] = r20, r21, r22, px, py, pz
    f = frames[6]
    f[0], f[1], f[2], f[3], f[4], f[5] = -r02, -r00, r01, -r12, -r10, r11
    f[6], f[7], f[8], f[9], f[10], f[11] = -r22, -r20, r21, px, py, pz
    return frames


@njit(cache=True)
def ik(X, q_ref, dh):
    """:func:`drake_suture.kinematics.psm.ik_pose`: ``(status, q, frames)``, status 0 solved, 1 the tool tip
    at the RCM, 2 the wrist undetermined, 3 no exact solution."""
    px, py, pz = X[9], X[10], X[11]
    p = np.array([px, py, pz])
    R06 = np.array([-X[1], X[2], -X[0], -X[4], X[5], -X[3], -X[7], X[8], -X[6]])
    zx, zy, zz = -X[0], -X[3], -X[6]
    pz6 = px * zx + py * zy + pz * zz
    wx, wy, wz = px - pz6 * zx, py - pz6 * zy, pz - pz6 * zz
    w_norm = math.sqrt(wx * wx + wy * wy + wz * wz)
    frames = np.zeros((7, 12))
    if px * px + py * py + pz * pz < _MIN_TIP2:
        return 1, np.zeros(6), frames
    if w_norm < _WRIST_TOL:
        return 2, np.zeros(6), frames
    ux, uy, uz = wx / w_norm, wy / w_norm, wz / w_norm
    best = np.zeros(6)
    best_d = math.inf
    for sign in (1.0, -1.0):
        q = _closed_form(p, R06, sign * ux, sign * uy, sign * uz, q_ref[0])
        q[3] += _TWO_PI * round((q_ref[3] - q[3]) / _TWO_PI)
        d = _distance(q, q_ref)
        if d < best_d:
            best, best_d = q, d
    frames = chain(best, dh)
    worst = 0.0
    for k in range(12):
        worst = max(worst, abs(frames[6, k] - X[k]))
    if worst > 1e-8:
        return 3, best, frames
    return 0, best, frames


@njit(cache=True)
def jacobian(frames, dh):
    """:func:`drake_suture.kinematics.psm.jacobian_at` the tool tip: columns ``[z_i × (p − o_i); z_i]``
    (``[z_3; 0]`` for the prismatic joint), RCM frame."""
    J = np.empty((6, 6))
    x, y, z = frames[6, 9], frames[6, 10], frames[6, 11]
    for i in range(6):
        f = frames[i]
        zx, zy, zz = f[2], f[5], f[8]
        if dh[i, 5] > 0.5:
            J[0, i], J[1, i], J[2, i], J[3, i], J[4, i], J[5, i] = zx, zy, zz, 0.0, 0.0, 0.0
        else:
            rx, ry, rz = x - f[9], y - f[10], z - f[11]
            J[0, i], J[1, i], J[2, i] = zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx
            J[3, i], J[4, i], J[5, i] = zx, zy, zz
    return J


@njit(cache=True)
def clik_step(q, X_desired, V_desired, dt, gain, damping2, lower, upper, dh):
    """:func:`drake_suture.kinematics.psm.clik_step_one` with saturation: ``(status, q_next, qdot,
    saturated)``; status 1 where the rotation error is within 1e-3 rad of π (its logarithm's careful
    branch: left to the Python step)."""
    frames = chain(q, dh)
    J = jacobian(frames, dh)
    A, B = X_desired, frames[6]
    m0 = A[0] * B[0] + A[1] * B[1] + A[2] * B[2]
    m1 = A[0] * B[3] + A[1] * B[4] + A[2] * B[5]
    m2 = A[0] * B[6] + A[1] * B[7] + A[2] * B[8]
    m3 = A[3] * B[0] + A[4] * B[1] + A[5] * B[2]
    m4 = A[3] * B[3] + A[4] * B[4] + A[5] * B[5]
    m5 = A[3] * B[6] + A[4] * B[7] + A[5] * B[8]
    m6 = A[6] * B[0] + A[7] * B[1] + A[8] * B[2]
    m7 = A[6] * B[3] + A[7] * B[4] + A[8] * B[5]
    m8 = A[6] * B[6] + A[7] * B[7] + A[8] * B[8]
    tr = min(max((m0 + m4 + m8 - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(tr)
    vx, vy, vz = m7 - m5, m2 - m6, m3 - m1
    n = q.shape[0]
    if angle < 1e-6:
        ex, ey, ez = 0.5 * vx, 0.5 * vy, 0.5 * vz
    elif angle <= _PI - 1e-3:
        k = angle / (2.0 * math.sin(angle))
        ex, ey, ez = k * vx, k * vy, k * vz
    else:
        return 1, q, np.zeros(n), np.zeros(n)
    task = np.empty(6)
    e = (X_desired[9] - B[9], X_desired[10] - B[10], X_desired[11] - B[11], ex, ey, ez)
    for i in range(6):
        task[i] = V_desired[i] + gain * e[i]
    qdot = damped_least_squares(J, damping2, task)
    q_next = np.empty(n)
    sat = np.zeros(n)
    for i in range(n):
        x = q[i] + dt * qdot[i]
        c = min(max(x, lower[i]), upper[i])
        sat[i] = 1.0 if c != x else 0.0
        q_next[i] = c
        qdot[i] = (c - q[i]) / dt
    return 0, q_next, qdot, sat


def warm_up() -> None:
    """Compiles the chain, the IK and the CLIK step (or loads them from numba's on-disk cache)."""
    tip = np.r_[np.eye(3).ravel(), 0.0, 0.0, -0.1]
    ik(tip, np.zeros(6), DH_ROWS)
    q = np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    clik_step(q, tip, np.zeros(6), 0.001, 100.0, 1e-8, np.full(6, -1.0), np.full(6, 1.0), DH_ROWS)


__all__ = ["chain", "clik_step", "ik", "jacobian", "warm_up", "DH_ROWS"]
