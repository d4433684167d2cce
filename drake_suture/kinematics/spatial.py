"""Spatial-algebra helpers and the one twist-ordering convention of this package.

Twists and wrenches in ``drake_suture``'s NumPy math are stacked as the paper
stacks them, **linear part first**: ``V = [v; ω]`` (and ``w = [f; τ]``), 6-vectors.
Drake stacks them angular first (``SpatialVelocity``: ``[ω; v]``). Convert only at
the boundary with :func:`paper_from_drake` / :func:`drake_from_paper` (6-vectors
on the last axis) and :func:`paper_jacobian_from_drake` (rows of a 6×n Jacobian).
"""

from __future__ import annotations

import math

import numpy as np

_SWAP = np.r_[3:6, 0:3]
#: LAPACK's ``dgesv`` (scipy), imported by :func:`load_solver` or the first :func:`solve`:
#: ``scipy.linalg`` costs ~0.2 s to import, which a command that never solves (``--help``, bad
#: input) need not pay, and which a simulation must not pay inside its loop (the systems that
#: solve in it call :func:`load_solver` when they are built).
_dgesv = None


def load_solver() -> None:
    """Imports the LAPACK solve :func:`solve` uses (once; later calls cost nothing)."""
    global _dgesv
    if _dgesv is None:
        from scipy.linalg.lapack import dgesv as _dgesv


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` for one small float system (``a`` n×n, ``b`` (n,) or (n, k)):
    the same LAPACK ``gesv`` without NumPy's per-call wrapper (1.5 µs instead of 5 µs, which
    counts in the 1 kHz loop). Raises ``np.linalg.LinAlgError`` on an exactly singular ``a``."""
    if _dgesv is None:
        load_solver()
    _, _, x, info = _dgesv(a, b)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix" if info > 0 else f"gesv: illegal argument {-info}")
    return x


def paper_from_drake(V) -> np.ndarray:
    """Reorders Drake ``[ω; v]`` 6-vectors (last axis) to ``[v; ω]``."""
    return np.asarray(V)[..., _SWAP]


def drake_from_paper(V) -> np.ndarray:
    """Reorders ``[v; ω]`` 6-vectors (last axis) to Drake's ``[ω; v]``."""
    return np.asarray(V)[..., _SWAP]


def paper_jacobian_from_drake(J) -> np.ndarray:
    """Reorders the rows of Drake ``[ω; v]`` Jacobians (shape (..., 6, n)) to ``[v; ω]``."""
    return np.asarray(J)[..., _SWAP, :]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (3), broadcasting; much faster than ``np.cross`` on small batches."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``[w]×`` of shape (..., 3, 3) for w of shape (..., 3)."""
    w = np.asarray(w, dtype=float)
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def rot_x(angle) -> np.ndarray:
    """Rotation matrices about x, shape (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2] = c, -s
    R[..., 2, 1], R[..., 2, 2] = s, c
    return R


def rot_y(angle) -> np.ndarray:
    """Rotation matrices about y, shape (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


def rot_z(angle) -> np.ndarray:
    """Rotation matrices about z, shape (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Stacks rotations (..., 3, 3) and positions (..., 3) into poses (..., 4, 4)."""
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    X = np.zeros(shape + (4, 4))
    X[..., :3, :3] = R
    X[..., :3, 3] = p
    X[..., 3, 3] = 1.0
    return X


def inverse_pose(X: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R = X[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return homogeneous(Rt, -np.einsum("...ij,...j->...i", Rt, X[..., :3, 3]))


def _rotation_log_one(R: np.ndarray) -> np.ndarray:
    return np.array(rotation_log9(tuple(R.ravel().tolist())))


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis·angle, shape (..., 3)) of rotation matrices (..., 3, 3).

    Accurate at all angles in [0, π], including near 0 and near π.
    """
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _rotation_log_one(R)
    tr = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(tr)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(angle)
    out = np.empty(R.shape[:-2] + (3,))
    small = angle < 1e-6
    near_pi = angle > np.pi - 1e-3
    mid = ~(small | near_pi)
    out[small] = 0.5 * vee[small]
    out[mid] = (angle[mid] / (2.0 * s[mid]))[..., None] * vee[mid]
    if np.any(near_pi):
        Rp = R[near_pi]
        # R = I + sin θ K + (1 - cos θ) K²; near π use the symmetric part for the axis.
        B = (Rp + np.swapaxes(Rp, -1, -2)) / 2.0 - tr[near_pi][..., None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        axis = B[np.arange(len(k)), :, k]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.einsum("...i,...i->...", axis, vee[near_pi]))
        sign[sign == 0] = 1.0
        out[near_pi] = (sign * angle[near_pi])[..., None] * axis
    return out


def pose_error(X_desired: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The 6-vector ``[p_d − p; log(R_d Rᵀ)]`` (expressed in the common base frame)."""
    e_p = X_desired[..., :3, 3] - X[..., :3, 3]
    e_o = rotation_log(X_desired[..., :3, :3] @ np.swapaxes(X[..., :3, :3], -1, -2))
    return np.concatenate([e_p, e_o], axis=-1)


# --- SO(3) exponential coordinates -------------------------------------------------------
# For R = exp([r]) (r a rotation vector), the angular velocity ω with Ṙ = [ω] R (the
# "spatial" one, expressed in the frame R is measured in) is ω = J_l(r) ṙ, where J_l is
# the left Jacobian of SO(3). These are what an analytic Jacobian in rotation-vector
# coordinates needs.

#: Below this angle [rad] the coefficients use their Taylor series (no cancellation).
_SMALL_ANGLE = 0.05


# --- one-vector fast paths (same formulas and series as the batched versions) -------------

def _skew3(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _exp_coefficients(theta: float) -> tuple[float, float, float]:
    """a = sin θ/θ, b = (1 − cos θ)/θ², c = (θ − sin θ)/θ³, with series near 0."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return (1.0 - t2 / 6.0 + t2**2 / 120.0 - t2**3 / 5040.0,
                0.5 - t2 / 24.0 + t2**2 / 720.0 - t2**3 / 40320.0,
                1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0 - t2**3 / 362880.0)
    s = math.sin(theta)
    return s / theta, 2.0 * math.sin(theta / 2.0) ** 2 / theta**2, (theta - s) / theta**3


def _inverse_coefficients_one(theta: float) -> tuple[float, float]:
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return (1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0 + t2**3 / 1209600.0,
                1.0 / 360.0 + t2 / 7560.0 + t2**2 / 201600.0)
    half = theta / 2.0
    cot = math.cos(half) / math.sin(half)
    beta = 1.0 / theta**2 - cot / (2.0 * theta)
    dbeta = -2.0 / theta**3 + cot / (2.0 * theta**2) + 1.0 / (4.0 * theta * math.sin(half) ** 2)
    return beta, dbeta / theta


def interpolate_pose(X_a: np.ndarray, X_b: np.ndarray, sigma: float) -> np.ndarray:
    """The pose (4×4) a fraction ``sigma`` of the way from ``X_a`` to ``X_b``: the rotation
    ``R_a exp(σ log(R_aᵀ R_b))`` along the geodesic, the position linearly."""
    R = X_a[:3, :3] @ rotation_exp(sigma * rotation_log(X_a[:3, :3].T @ X_b[:3, :3]))
    return homogeneous(R, X_a[:3, 3] + sigma * (X_b[:3, 3] - X_a[:3, 3]))


def _batched_terms(r: np.ndarray) -> tuple:
    """What the batched ``c0 I + a [r] + b [r]²`` forms share, for rotation vectors r (..., 3):
    ``[r]``, the small-angle mask, θ², θ made safe to divide by (1 where small), and
    ``b = (1 − cos θ)/θ²`` (its series where small), each shaped (..., 1, 1) but ``[r]``."""
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    small = theta < _SMALL_ANGLE
    t2 = theta**2
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - t2 / 24.0 + t2**2 / 720.0 - t2**3 / 40320.0, 2.0 * np.sin(safe / 2.0) ** 2 / safe**2)
    return skew(r), small, t2, safe, b


def _is_one(r) -> bool:
    return isinstance(r, np.ndarray) and r.shape == (3,) and r.dtype == float


def _identity_plus_skew_terms(r, first: int, batched) -> np.ndarray:
    """``I + k_i [r]× + k_(i+1) [r]×²`` with ``i = first`` and ``(k_0, k_1, k_2) = (sin θ/θ,
    (1 − cos θ)/θ², (θ − sin θ)/θ³)`` (θ = |r|): from :func:`_exp_coefficients` for one r, and
    for a batch ``batched(small, t2, safe, b)`` gives the two coefficient arrays (see :func:`_batched_terms`)."""
    r = np.asarray(r, dtype=float)
    if _is_one(r):
        k = _exp_coefficients(math.sqrt(r @ r))
        x, y = k[first], k[first + 1]
        K = _skew3(r)
    else:
        K, small, t2, safe, b = _batched_terms(r)
        x, y = batched(small, t2, safe, b)
    return np.eye(3) + x * K + y * (K @ K)


def rotation_exp(r) -> np.ndarray:
    """Rotation matrices ``exp([r]×)`` (Rodrigues) of rotation vectors r, shape (..., 3)."""
    return _identity_plus_skew_terms(r, 0, lambda small, t2, safe, b: (
        np.where(small, 1.0 - t2 / 6.0 + t2**2 / 120.0 - t2**3 / 5040.0, np.sin(safe) / safe), b))


def so3_left_jacobian(r) -> np.ndarray:
    """Left Jacobian ``J_l(r) = I + (1 − cos θ)/θ² [r] + (θ − sin θ)/θ³ [r]²`` (θ = |r|)."""
    return _identity_plus_skew_terms(r, 1, lambda small, t2, safe, b: (
        b, np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0 - t2**3 / 362880.0, (safe - np.sin(safe)) / safe**3)))


def _inverse_left_jacobian_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """β(θ) of ``J_l⁻¹ = I − ½[r] + β [r]²`` and γ(θ) = β'(θ)/θ, series near 0."""
    small = theta < _SMALL_ANGLE
    t2 = theta**2
    safe = np.where(small, 1.0, theta)
    half = safe / 2.0
    cot = np.cos(half) / np.sin(half)
    beta = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0 + t2**3 / 1209600.0,
                    1.0 / safe**2 - cot / (2.0 * safe))
    dbeta = -2.0 / safe**3 + cot / (2.0 * safe**2) + 1.0 / (4.0 * safe * np.sin(half) ** 2)
    gamma = np.where(small, 1.0 / 360.0 + t2 / 7560.0 + t2**2 / 201600.0, dbeta / safe)
    return beta, gamma


def so3_left_jacobian_inverse(r) -> np.ndarray:
    """``J_l(r)⁻¹ = I − ½[r] + (1/θ² − (1 + cos θ)/(2θ sin θ)) [r]²``, valid for |r| < 2π."""
    r = np.asarray(r, dtype=float)
    if _is_one(r):
        beta, _ = _inverse_coefficients_one(math.sqrt(r @ r))
        K = _skew3(r)
        return np.eye(3) - 0.5 * K + beta * (K @ K)
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    beta, _ = _inverse_left_jacobian_coefficients(theta)
    K = skew(r)
    return np.eye(3) - 0.5 * K + beta * (K @ K)


def so3_left_jacobian_inverse_rate(r, r_dot) -> np.ndarray:
    """Time derivative ``d/dt J_l(r)⁻¹`` along ``ṙ`` (shape (..., 3, 3)), |r| < 2π."""
    r = np.asarray(r, dtype=float)
    r_dot = np.asarray(r_dot, dtype=float)
    if _is_one(r) and _is_one(r_dot):
        beta, gamma = _inverse_coefficients_one(math.sqrt(r @ r))
        K, Kd = _skew3(r), _skew3(r_dot)
        return -0.5 * Kd + (gamma * float(r @ r_dot)) * (K @ K) + beta * (Kd @ K + K @ Kd)
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    beta, gamma = _inverse_left_jacobian_coefficients(theta)
    K, Kd = skew(r), skew(r_dot)
    # d/dt β(θ) = β'(θ) θ̇ = γ(θ) · (rᵀ ṙ), with θ̇ = rᵀṙ / θ.
    rr = np.einsum("...i,...i->...", r, r_dot)[..., None, None]
    return -0.5 * Kd + gamma * rr * (K @ K) + beta * (Kd @ K + K @ Kd)


# --- one pose in plain floats ----------------------------------------------------------
# The single-pose fast paths of the 1 kHz loop keep a rigid transform as a 12-tuple
# ``(r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz)`` — the rotation row by
# row, then the origin — and do their arithmetic on Python floats: for one pose that
# is several times cheaper than NumPy's per-call overhead on 3×3 and 4×4 arrays.


def pose12(X) -> tuple:
    """The 12-tuple of a 4×4 homogeneous transform (array-like)."""
    X = np.asarray(X, dtype=float)
    return tuple(X[:3, :3].ravel().tolist() + X[:3, 3].tolist())


def matrix_of_pose12(X: tuple) -> np.ndarray:
    """The 4×4 homogeneous transform of a 12-tuple."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = X
    return np.array([[r00, r01, r02, px], [r10, r11, r12, py], [r20, r21, r22, pz], [0.0, 0.0, 0.0, 1.0]])


def compose12(A: tuple, B: tuple) -> tuple:
    """``A B`` of two 12-tuples."""
    return matmul9(A, B) + tuple(a + b for a, b in zip(rotate12(A, B[9:]), A[9:]))


def rotate12(A: tuple, v) -> tuple:
    """``R_A v`` for the rotation of the 12-tuple ``A`` and a 3-vector ``v``."""
    x, y, z = v
    return (A[0] * x + A[1] * y + A[2] * z, A[3] * x + A[4] * y + A[5] * z, A[6] * x + A[7] * y + A[8] * z)


def rotation_log9(m: tuple) -> tuple:
    """:func:`rotation_log` of one rotation given row by row as 9 floats (same formulas)."""
    tr = min(max((m[0] + m[4] + m[8] - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(tr)
    vx, vy, vz = m[7] - m[5], m[2] - m[6], m[3] - m[1]
    if angle < 1e-6:
        return 0.5 * vx, 0.5 * vy, 0.5 * vz
    if angle <= math.pi - 1e-3:
        k = angle / (2.0 * math.sin(angle))
        return k * vx, k * vy, k * vz
    return tuple(rotation_log(np.array(m, dtype=float).reshape(1, 3, 3))[0].tolist())


def rotation_error9(A: tuple, B: tuple) -> tuple:
    """``log(R_A R_Bᵀ)`` for the rotations of two 12-tuples (or 9-tuples)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A[:9]
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B[:9]
    return rotation_log9((a00 * b00 + a01 * b01 + a02 * b02, a00 * b10 + a01 * b11 + a02 * b12,
                          a00 * b20 + a01 * b21 + a02 * b22, a10 * b00 + a11 * b01 + a12 * b02,
                          a10 * b10 + a11 * b11 + a12 * b12, a10 * b20 + a11 * b21 + a12 * b22,
                          a20 * b00 + a21 * b01 + a22 * b02, a20 * b10 + a21 * b11 + a22 * b12,
                          a20 * b20 + a21 * b21 + a22 * b22))


def so3_series9(r, c0: float, a: float, b: float) -> tuple:
    """``c0 I + a [r]× + b [r]×²`` row by row (9 floats) for one rotation vector ``r``:
    the form of ``exp``, ``J_l`` and ``J_l⁻¹`` (``[r]×² = r rᵀ − |r|² I``)."""
    x, y, z = r
    xy, xz, yz = x * y, x * z, y * z
    xx, yy, zz = x * x, y * y, z * z
    return (c0 - b * (yy + zz), -a * z + b * xy, a * y + b * xz,
            a * z + b * xy, c0 - b * (xx + zz), -a * x + b * yz,
            -a * y + b * xz, a * x + b * yz, c0 - b * (xx + yy))


def rotation_exp9(r) -> tuple:
    """:func:`rotation_exp` of one rotation vector (3 floats), row by row (9 floats)."""
    a, b, _ = _exp_coefficients(math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]))
    return so3_series9(r, 1.0, a, b)


def matmul9(A: tuple, B: tuple) -> tuple:
    """``A B`` of two 3×3 matrices given row by row (the first 9 entries of each)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A[:9]
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B[:9]
    return (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22)
