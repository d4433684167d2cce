"""Spatial-algebra helpers and the one twist-ordering convention of this package.

Twists and wrenches in ``drake_suture``'s NumPy math are stacked as the paper
stacks them, **linear part first**: ``V = [v; ω]`` (and ``w = [f; τ]``), 6-vectors.
Drake stacks them angular first (``SpatialVelocity``: ``[ω; v]``). Convert only at
the boundary with :func:`paper_from_drake` / :func:`drake_from_paper` (6-vectors
on the last axis) and :func:`paper_jacobian_from_drake` (rows of a 6×n Jacobian).
"""

from __future__ import annotations

import numpy as np

_SWAP = np.r_[3:6, 0:3]


def paper_from_drake(V) -> np.ndarray:
    """Reorders Drake ``[ω; v]`` 6-vectors (last axis) to ``[v; ω]``."""
    return np.asarray(V)[..., _SWAP]


def drake_from_paper(V) -> np.ndarray:
    """Reorders ``[v; ω]`` 6-vectors (last axis) to Drake's ``[ω; v]``."""
    return np.asarray(V)[..., _SWAP]


def paper_jacobian_from_drake(J) -> np.ndarray:
    """Reorders the rows of Drake ``[ω; v]`` Jacobians (shape (..., 6, n)) to ``[v; ω]``."""
    return np.asarray(J)[..., _SWAP, :]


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
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle) -> np.ndarray:
    """Rotation matrices about y, shape (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle) -> np.ndarray:
    """Rotation matrices about z, shape (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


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


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis·angle, shape (..., 3)) of rotation matrices (..., 3, 3).

    Accurate at all angles in [0, π], including near 0 and near π.
    """
    R = np.asarray(R, dtype=float)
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
