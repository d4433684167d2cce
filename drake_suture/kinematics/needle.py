"""The curved needle, its grasp manifold (eqs. 5–6) and the stitch it follows.

Needle frame ``N`` sits at the centre of curvature. The needle is the half circle
``n ∈ [0, 1]`` of radius ``r`` in the N frame's y–z plane,
``p_NG(n) = (0, −r cos nπ, −r sin nπ)``; its **tip is the end n = 1** (at
``(0, r, 0)``), so ``n`` runs from the swage end (0) to the tip (1), and the
needle's y–z plane normal ``x_N`` is the axis it turns about while stitching.

Grasp ``z = [n, α]``: ``X_NG(z) = Tp(n) · Tr(α)`` (eq. 5); ``y_G`` is the needle
tangent and ``α`` rolls the gripper about it. Twists are ``[v; ω]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_suture._checks import batch_of, finite_array, positive
from drake_suture.kinematics.spatial import homogeneous, rot_x, rot_y

#: Bounds of the grasp manifold (eq. 12, Table I): n ∈ [0, n*], α ∈ [α⁻, α⁺].
N_STAR = 1.0
ALPHA_MIN, ALPHA_MAX = -np.pi / 2, np.pi / 2
Z_LOWER = np.array([0.0, ALPHA_MIN])
Z_UPPER = np.array([N_STAR, ALPHA_MAX])


def check_grasp(z, name: str = "z") -> tuple[np.ndarray, bool]:
    """Validates grasp parameters (shape (2,) or (N, 2), inside the eq. 12 box)."""
    zb, single = batch_of(z, name, (2,))
    for k, (label, lo, hi) in enumerate((("n", 0.0, N_STAR), ("alpha", ALPHA_MIN, ALPHA_MAX))):
        bad = (zb[:, k] < lo) | (zb[:, k] > hi)
        if np.any(bad):
            raise ValueError(
                f"{name}: {label} = {zb[bad, k][0]:g} is outside its bound [{lo:g}, {hi:g}]"
            )
    return zb, single


def _tp_rotation(n: np.ndarray) -> np.ndarray:
    s, c = np.sin(n * np.pi), np.cos(n * np.pi)
    o, z = np.ones_like(s), np.zeros_like(s)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, s, c], -1), np.stack([z, -c, s], -1)], -2)


def grasp_position(n, radius: float) -> np.ndarray:
    """Point ``p_NG(n)`` of the needle's wire, shape (..., 3)."""
    n = np.asarray(n, dtype=float)
    return np.stack([np.zeros_like(n), -radius * np.cos(n * np.pi), -radius * np.sin(n * np.pi)], -1)


def grasp_transform_unchecked(z, radius: float) -> np.ndarray:
    """``X_NG`` of one valid grasp (no input checks: for inner loops), in plain floats:
    ``Tp(n) Ry(α)`` multiplied out (each entry is a single product, as in the matrix product)."""
    n, alpha = float(z[0]), float(z[1])
    sn, cn = math.sin(n * math.pi), math.cos(n * math.pi)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[ca, 0.0, sa, 0.0], [cn * -sa, sn, cn * ca, -radius * cn], [sn * -sa, -cn, sn * ca, -radius * sn],
                     [0.0, 0.0, 0.0, 1.0]])


def grasp_jacobian_unchecked(z: np.ndarray, radius: float) -> np.ndarray:
    """``J_g`` of one valid grasp (no input checks: for inner loops)."""
    sn, cn = np.sin(z[0] * np.pi), np.cos(z[0] * np.pi)
    J = np.zeros((6, 2))
    J[1, 0], J[2, 0], J[3, 0] = np.pi * radius * sn, -np.pi * radius * cn, np.pi
    J[4, 1], J[5, 1] = sn, -cn
    return J


def grasp_transform(z, radius: float) -> np.ndarray:
    """Pose ``X_NG(z)`` of the grasp frame in the needle frame (eq. 5).

    Args:
      z: grasp ``[n, α]``, shape (2,) or (N, 2), with n ∈ [0, 1], α ∈ [−π/2, π/2].
      radius: needle radius r [m] (> 0).
    Returns:
      (4, 4) or (N, 4, 4).
    """
    if np.shape(z) == (2,) and isinstance(radius, float) and 0.0 < radius < math.inf:
        n, alpha = float(z[0]), float(z[1])
        if 0.0 <= n <= N_STAR and ALPHA_MIN <= alpha <= ALPHA_MAX:  # one valid grasp (NaN fails here)
            return grasp_transform_unchecked((n, alpha), radius)
    r = positive(radius, "radius")
    zb, single = check_grasp(z)
    if single:
        return grasp_transform_unchecked(zb[0], r)
    R = _tp_rotation(zb[:, 0]) @ rot_y(zb[:, 1])
    return homogeneous(R, grasp_position(zb[:, 0], r))


def grasp_jacobian(z, radius: float) -> np.ndarray:
    """``J_g(z)`` (eq. 6): twist ``[v; ω]`` of frame G in N, per unit ``ż = [ṅ, α̇]``.

    Expressed in N, at G's origin. Shape (6, 2) or (N, 6, 2).
    """
    r = positive(radius, "radius")
    zb, single = check_grasp(z)
    s, c = np.sin(zb[:, 0] * np.pi), np.cos(zb[:, 0] * np.pi)
    J = np.zeros((len(zb), 6, 2))
    J[:, 1, 0] = np.pi * r * s
    J[:, 2, 0] = -np.pi * r * c
    J[:, 3, 0] = np.pi  # ω = π ṅ x_N
    J[:, 4, 1] = s  # ω = α̇ y_G, y_G = (0, s, −c)
    J[:, 5, 1] = -c
    return J[0] if single else J


@dataclass(frozen=True)
class Stitch:
    """A semicircular stitch: the needle turns about its fixed centre ``c``.

    Built from insertion point ``p_i``, exit point ``p_e`` and centre ``c`` (world,
    metres). The three points fix the plane; the tip enters at ``p_i``, runs
    through the arc on the far side of the chord ``p_i p_e`` from ``c`` (down into
    the tissue) and comes out at ``p_e``. The needle turns by ``sweep`` (the arc's
    angle) about ``x_N``, uniformly in ``s ∈ [0, 1]``.

    Use :meth:`from_points`; the constructor takes the derived quantities.
    """

    p_i: np.ndarray
    p_e: np.ndarray
    c: np.ndarray
    radius: float
    sweep: float
    R_WN0: np.ndarray  # needle orientation at s = 0

    @staticmethod
    def from_points(p_i, p_e, c, radius_tolerance: float = 1e-6) -> "Stitch":
        """Builds the stitch from its three points.

        Raises:
          ValueError: non-finite or wrongly shaped points, coincident points,
            collinear points (no plane), or ``|p_i − c| ≠ |p_e − c|`` beyond
            ``radius_tolerance`` [m] (no circle about ``c`` through both).
        """
        pts = {}
        for name, v in (("p_i", p_i), ("p_e", p_e), ("c", c)):
            a = finite_array(v, name)
            if a.shape != (3,):
                raise ValueError(f"{name} must be a 3-vector; got shape {a.shape}")
            pts[name] = a
        pi, pe, pc = pts["p_i"], pts["p_e"], pts["c"]
        for (na, a), (nb, b) in ((("p_i", pi), ("p_e", pe)), (("p_i", pi), ("c", pc)), (("p_e", pe), ("c", pc))):
            if np.linalg.norm(a - b) < 1e-9:
                raise ValueError(f"stitch points {na} and {nb} coincide ({a}); they must be distinct")
        ri, re = np.linalg.norm(pi - pc), np.linalg.norm(pe - pc)
        if abs(ri - re) > radius_tolerance:
            raise ValueError(
                f"|p_i - c| = {ri:.6g} m and |p_e - c| = {re:.6g} m differ by more than "
                f"radius_tolerance = {radius_tolerance:g} m: no circle about c passes through both"
            )
        u_i, u_e = (pi - pc) / ri, (pe - pc) / re
        normal = np.cross(u_i, u_e)
        if np.linalg.norm(normal) < 1e-9:
            raise ValueError(
                "stitch points p_i, p_e and c are collinear: they do not fix the stitch plane "
                "(c must lie off the chord p_i p_e)"
            )
        x_N = normal / np.linalg.norm(normal)  # the rotation u_i -> u_e about x_N is the arc away from c
        sweep = float(np.arctan2(np.linalg.norm(np.cross(u_i, u_e)), np.dot(u_i, u_e)))
        y_N = u_i  # the tip (0, r, 0) starts at p_i
        R_WN0 = np.column_stack([x_N, y_N, np.cross(x_N, y_N)])
        return Stitch(p_i=pi, p_e=pe, c=pc, radius=float(ri), sweep=sweep, R_WN0=R_WN0)

    def _s(self, s) -> np.ndarray:
        s = finite_array(s, "s")
        if np.any((s < 0) | (s > 1)):
            raise ValueError(f"s must lie in [0, 1]; got values in [{s.min():g}, {s.max():g}]")
        return s

    def needle_rotation(self, s) -> np.ndarray:
        """``R_WN(s)``, shape (..., 3, 3)."""
        return self.R_WN0 @ rot_x(self.sweep * self._s(s))

    def needle_pose(self, s) -> np.ndarray:
        """``X_WN(s)``: the needle frame at its centre ``c``, turning about ``x_N``. Shape (..., 4, 4)."""
        R = self.needle_rotation(s)
        return homogeneous(R, np.broadcast_to(self.c, R.shape[:-2] + (3,)))

    def tip_position(self, s) -> np.ndarray:
        """Needle-tip position ``p_WT(s)``, shape (..., 3)."""
        if isinstance(s, float) and 0.0 <= s <= 1.0:  # one s: the second column of R_WN0 Rx(sweep s)
            angle = self.sweep * s
            return self.c + self.radius * (self.R_WN0[:, 1] * math.cos(angle) + self.R_WN0[:, 2] * math.sin(angle))
        R = self.needle_rotation(s)
        return self.c + self.radius * R[..., :, 1]

    def needle_twist(self) -> np.ndarray:
        """Spatial velocity of the needle per unit ``ds`` at its centre, ``[v; ω]`` in world.

        Constant along the stitch: the needle turns at ``sweep`` rad per unit s about ``x_N``.
        """
        return np.concatenate([np.zeros(3), self.sweep * self.R_WN0[:, 0]])

    def grasp_pose(self, s, z) -> np.ndarray:
        """``X_WG(s) = X_WN(s) · X_NG(z)`` (eq. 3), shape (..., 4, 4) over ``s``."""
        return self.needle_pose(s) @ grasp_transform(z, self.radius)

    def grasp_twist(self, s, z) -> np.ndarray:
        """Twist ``[v; ω]`` of the grasp frame (world, at its origin) per unit ``ds``.

        ``ω = sweep · x_N`` and ``v = ω × (p_WG − c)``.
        """
        omega = self.sweep * self.R_WN0[:, 0]
        p = self.grasp_pose(s, z)[..., :3, 3]
        v = np.cross(omega, p - self.c)
        return np.concatenate([v, np.broadcast_to(omega, v.shape)], axis=-1)

    def grasp_twist_direction(self, s, z) -> np.ndarray:
        """Unit twist direction ``x̂ = ẋ_e / ‖ẋ_e‖`` of the grasp frame along the stitch."""
        V = self.grasp_twist(s, z)
        return V / np.linalg.norm(V, axis=-1, keepdims=True)


def project_grasp(X_NE, radius: float) -> tuple[np.ndarray, float, float]:
    """Projects a gripper pose ``X_NE`` (in the needle frame) onto the grasp manifold.

    Returns ``(z, position_error, angle_error)``: the grasp ``z`` (clipped to the
    eq. 12 box) whose frame is nearest — position to the nearest point of the wire,
    ``α`` from the rotation about that point's tangent — and the distance [m] and
    rotation angle [rad] from ``X_NE`` to ``X_NG(z)``.
    """
    r = positive(radius, "radius")
    X = finite_array(X_NE, "X_NE")
    if X.shape != (4, 4):
        raise ValueError(f"X_NE must be a 4x4 pose; got shape {X.shape}")
    p = X[:3, 3]
    phi = np.arctan2(-p[2], -p[1])  # the wire is phi = nπ ∈ [0, π] (points with p_z <= 0)
    if phi < 0:  # above the needle's diameter: the nearest point is an end
        phi = 0.0 if p[1] < 0 else np.pi
    n = float(np.clip(phi / np.pi, 0.0, N_STAR))
    if np.hypot(p[1], p[2]) < 1e-12:
        n = 0.5  # at the centre every point of the wire is as near
    Rp = _tp_rotation(np.array(n))
    M = Rp.T @ X[:3, :3]  # ≈ Ry(α)
    alpha = float(np.clip(np.arctan2(M[0, 2], M[0, 0]), ALPHA_MIN, ALPHA_MAX))
    z = np.array([n, alpha])
    X_G = grasp_transform(z, r)
    position_error = float(np.linalg.norm(X_G[:3, 3] - p))
    R_err = X_G[:3, :3].T @ X[:3, :3]
    angle_error = float(np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1.0, 1.0)))
    return z, position_error, angle_error
