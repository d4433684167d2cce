"""Master–slave mapping (eq. 18), its exact inverse, and the MTM operating point.

Eq. (18) maps a desired PSM grasp pose ``x_g,d`` (the pose of the gripper frame
F_e in the world) to the desired MTM handle pose ``x_m,d``::

    p_m = R_c p_g / scale + x_c,        R_m = R_c R_g            (inverse_map)

and the teleoperation map that drives the PSM from the MTM is its exact inverse::

    p_g = scale · R_cᵀ (p_m − x_c),     R_g = R_cᵀ R_m           (forward_map)

so a hand that reaches ``x_m,d`` puts the PSM gripper at ``x_g,d``. ``R_c`` turns
PSM-side world directions into MTM-side ones for positions and orientations alike
(``R̄_c = blockdiag(R_c, R_c)`` of the paper); ``scale`` is the PSM motion per unit
of MTM motion (the paper uses 1.0; the dVRK's own teleoperation default is 0.2).
Poses are world-frame :class:`RigidTransform` values or (..., 4, 4) arrays.

The MTM operating point. :data:`MTM_HOME` (see :func:`mtm_home_configuration`) is
chosen for conditioning, not taken from the dVRK:

- the handle (DH frame 7) sits at the wrist centre, whose position depends on
  joints 1–3 only; at ``q3 = −0.03`` rad (forearm within 2° of perpendicular to
  the upper arm) the smallest singular value of the 3×3 position Jacobian is the
  largest over the elbow's range (0.198 m; it vanishes only with the wrist centre
  on the shoulder line, at q3 ≈ 1.06 rad, beyond the 0.611 rad limit), and
  ``q2 = 0.4`` rad, ``q1 = −0.2`` rad sit in the middle of their ranges;
- at ``q4 = q5 = q6 = 0`` the wrist axes are mutually orthogonal except the
  platform axis ``z3``, parallel to the yaw axis ``z5`` (that pair *is* the
  redundancy): the 3×4 rotational block of the Jacobian has singular values
  (√2, 1, 1); it loses rank only with the yaw at ±90°, outside its ±45° range
  (0.54 at the yaw limit). The handle's ``x7`` axis lies along the platform
  axis, so a rotation of the grasp about the jaws' approach axis ``x_e`` (what
  the needle abscissa n does) is shared by the 300°-range platform joint and the
  yaw instead of loading the yaw alone;
- every joint is at least 31 % of its range away from either limit.

The default ``R_c``, ``x_c`` put :data:`NOMINAL_GRIPPER_POSE` (≈ the experiment-1
grasp ``z = [0.15, 0]`` at the stitch start, on the needle around the world point
[0.03, −0.08, −0.1]) exactly at the home handle pose: ``R_c = R_m,home R_g,nomᵀ``,
``x_c = p_m,home − R_c p_g,nom / scale``.

Twists map like poses (``[v; ω]`` order): ``v_g = scale R_cᵀ v_m``, ``ω_g = R_cᵀ ω_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from drake_suture.kinematics import mtm
from drake_suture._checks import finite_array
from drake_suture.kinematics.spatial import homogeneous, matmul9, matrix_of_pose12, pose12, rotate12
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.kinematics.needle import grasp_transform

_ZERO_TWIST = (0.0,) * 6
_IDENTITY12 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)

#: MTM operating ("home") configuration [rad]; see the module docstring.
MTM_HOME = np.array([-0.2, 0.4, -0.03, 0.0, 0.0, 0.0, 0.0])

#: Nominal PSM gripper pose F_e in the world, ≈ the experiment-1 grasp z = [0.15, 0]
#: at the stitch start: approach x_e along −y_W (normal to the stitch plane), needle
#: tangent y_e 27.5° from vertical toward −x_W.
_PHI = np.deg2rad(27.5)
NOMINAL_GRIPPER_POSE = homogeneous(
    np.column_stack([[0.0, -1.0, 0.0], [-np.sin(_PHI), 0.0, np.cos(_PHI)], [-np.cos(_PHI), 0.0, -np.sin(_PHI)]]),
    [0.1276, -0.08, -0.0542],
)


def mtm_home_configuration() -> np.ndarray:
    """A copy of :data:`MTM_HOME`: joints 1–7 [rad], within limits, well conditioned."""
    return MTM_HOME.copy()


# --- MTM kinematics in NumPy (world frame) ------------------------------------------------


def _as_matrix(X) -> np.ndarray:
    if isinstance(X, RigidTransform):
        return X.GetAsMatrix4()
    return np.asarray(X, dtype=float)


def _checked_mtm_chain(q, X_W_Base) -> list[tuple]:
    q = finite_array(q, "q")
    if q.shape != (mtm.NUM_JOINTS,):
        raise ValueError(f"q must have shape (7,); got {q.shape}")
    return mtm.chain(q.tolist(), pose12(_as_matrix(X_W_Base)))


def mtm_handle_pose(q, X_W_Base=X_W_MTM) -> np.ndarray:
    """World pose (4×4) of the MTM handle frame (DH frame 7)."""
    return matrix_of_pose12(_checked_mtm_chain(q, X_W_Base)[7])


def mtm_handle_pose_and_jacobian(q, X_W_Base=X_W_MTM) -> tuple[np.ndarray, np.ndarray]:
    """Handle pose (4×4) and geometric Jacobian (6×7, rows ``[v; ω]``, world) of its origin."""
    frames = _checked_mtm_chain(q, X_W_Base)
    return matrix_of_pose12(frames[7]), np.array(list(zip(*mtm.jacobian_columns(frames))))


# --- eq. (18) and its inverse --------------------------------------------------------------


def _rotation_matrix(R, name: str) -> np.ndarray:
    R = finite_array(R, name)
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation matrix; got shape {R.shape}")
    if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-9 or np.linalg.det(R) < 0:
        raise ValueError(f"{name} must be a rotation matrix (orthonormal to 1e-9, det +1)")
    return R


@dataclass(frozen=True, eq=False)
class MappingParameters:
    """``R_c`` (3×3 rotation), ``x_c`` (3, m) and ``scale`` (> 0) of eq. (18).

    Build the defaults with :func:`default_mapping` (or ``MappingParameters()``).
    """

    R_c: np.ndarray = field(default=None)
    x_c: np.ndarray = field(default=None)
    scale: float = 1.0

    def __post_init__(self):
        scale = float(finite_array(self.scale, "scale"))
        if not scale > 0:
            raise ValueError(f"scale must be > 0 (PSM motion per unit MTM motion); got {scale}")
        if self.R_c is None or self.x_c is None:
            R_c, x_c = _default_offsets(scale)
            R_c = R_c if self.R_c is None else self.R_c
            x_c = x_c if self.x_c is None else self.x_c
        else:
            R_c, x_c = self.R_c, self.x_c
        R_c = _rotation_matrix(R_c, "R_c")
        x_c = finite_array(x_c, "x_c")
        if x_c.shape != (3,):
            raise ValueError(f"x_c must be a 3-vector [m]; got shape {x_c.shape}")
        object.__setattr__(self, "R_c", R_c)
        object.__setattr__(self, "x_c", x_c)
        object.__setattr__(self, "scale", scale)
        # the single-pose path's constants in plain floats: R_cᵀ row by row, x_c
        object.__setattr__(self, "_Rc_T9", tuple(R_c.T.ravel().tolist()))
        object.__setattr__(self, "_x_c3", tuple(x_c.tolist()))

    def forward_one(self, X_WM: tuple, V_WM) -> tuple[tuple, tuple]:
        """The forward map of one handle pose ``X_WM`` (a 12-tuple, see
        :func:`drake_suture.kinematics.spatial.pose12`) and twist ``V_WM`` (``[v; ω]``, world) to
        the gripper's (F_e) pose (12-tuple) and twist (6 floats), in plain floats: the one
        implementation of the map, which :func:`forward_map`, :func:`forward_map_twist` and the
        PSM follower's 1 ms path all use."""
        vx, vy, vz, wx, wy, wz = V_WM
        Rt, scale = self._Rc_T9, self.scale
        cx, cy, cz = self._x_c3
        px, py, pz = rotate12(Rt, (X_WM[9] - cx, X_WM[10] - cy, X_WM[11] - cz))
        X_WE = matmul9(Rt, X_WM) + (scale * px, scale * py, scale * pz)
        vx, vy, vz = rotate12(Rt, (vx, vy, vz))
        wx, wy, wz = rotate12(Rt, (wx, wy, wz))
        return X_WE, (scale * vx, scale * vy, scale * vz, wx, wy, wz)


def _default_offsets(scale: float) -> tuple[np.ndarray, np.ndarray]:
    X_m = mtm_handle_pose(MTM_HOME)
    R_c = X_m[:3, :3] @ NOMINAL_GRIPPER_POSE[:3, :3].T
    x_c = X_m[:3, 3] - R_c @ NOMINAL_GRIPPER_POSE[:3, 3] / scale
    return R_c, x_c


def default_mapping(scale: float = 1.0) -> MappingParameters:
    """The mapping that puts :data:`NOMINAL_GRIPPER_POSE` at the MTM home handle pose."""
    return MappingParameters(scale=scale)


def _pose_batch(X, name: str) -> np.ndarray:
    X = finite_array(_as_matrix(X), name)
    if X.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must be a RigidTransform or (..., 4, 4) poses; got shape {X.shape}")
    return X


def inverse_map(X_WG, params: MappingParameters | None = None):
    """Eq. (18): desired MTM handle pose(s) from desired PSM gripper pose(s).

    Args:
      X_WG: a RigidTransform or (..., 4, 4) world poses of the gripper frame F_e.
      params: the mapping (default :func:`default_mapping`).
    Returns:
      The handle pose(s), of the same kind as ``X_WG``.
    """
    P = params if params is not None else default_mapping()
    X = _pose_batch(X_WG, "X_WG")
    if X.shape == (4, 4):  # one pose: plain 2-D products
        return _as_kind(homogeneous(P.R_c @ X[:3, :3], P.R_c @ X[:3, 3] / P.scale + P.x_c), X_WG)
    R = np.einsum("ij,...jk->...ik", P.R_c, X[..., :3, :3])
    p = np.einsum("ij,...j->...i", P.R_c, X[..., :3, 3]) / P.scale + P.x_c
    return _as_kind(homogeneous(R, p), X_WG)


def _as_kind(X: np.ndarray, like):
    """``X`` as a RigidTransform if ``like`` is one, else the array."""
    return RigidTransform(X) if isinstance(like, RigidTransform) else X


def forward_map(X_WM, params: MappingParameters | None = None):
    """The teleoperation map MTM → PSM, the exact inverse of :func:`inverse_map`.

    Args:
      X_WM: a RigidTransform or (..., 4, 4) world poses of the MTM handle.
    Returns:
      The gripper (F_e) pose(s), of the same kind as ``X_WM``.
    """
    P = params if params is not None else default_mapping()
    X = _pose_batch(X_WM, "X_WM")
    flat = X.reshape(-1, 4, 4)
    out = np.array([matrix_of_pose12(P.forward_one(pose12(x), _ZERO_TWIST)[0]) for x in flat])
    return _as_kind(out.reshape(X.shape), X_WM)


def forward_map_twist(V_m, params: MappingParameters | None = None) -> np.ndarray:
    """Gripper twist(s) ``[v; ω]`` (world) from handle twist(s) under :func:`forward_map`."""
    P = params if params is not None else default_mapping()
    V = finite_array(V_m, "V_m")
    if V.shape[-1] != 6:
        raise ValueError(f"V_m must be (..., 6) twists [v; w]; got shape {V.shape}")
    flat = V.reshape(-1, 6)
    return np.array([P.forward_one(_IDENTITY12, tuple(v.tolist()))[1] for v in flat]).reshape(V.shape)


class MasterSlaveMapping(LeafSystem):
    """Eq. (18) as a system, both ways (stateless; each output is a feedthrough).

    Ports (abstract ``RigidTransform``, world frame):
      input ``grasp_pose_desired`` (x_g,d, gripper F_e) → output ``handle_pose_desired`` (x_m,d);
      input ``handle_pose`` (MTM handle) → output ``gripper_pose`` (forward map).
    """

    def __init__(self, params: MappingParameters | None = None):
        super().__init__()
        self.set_name("master_slave_mapping")
        self._params = params if params is not None else default_mapping()
        if not isinstance(self._params, MappingParameters):
            raise ValueError(f"params must be a MappingParameters; got {type(params).__name__}")
        self._grasp = self.DeclareAbstractInputPort("grasp_pose_desired", Value(RigidTransform()))
        self._handle = self.DeclareAbstractInputPort("handle_pose", Value(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "handle_pose_desired", lambda: Value(RigidTransform()), self._calc_handle_desired,
            prerequisites_of_calc={self._grasp.ticket()})
        self.DeclareAbstractOutputPort(
            "gripper_pose", lambda: Value(RigidTransform()), self._calc_gripper,
            prerequisites_of_calc={self._handle.ticket()})

    @property
    def params(self) -> MappingParameters:
        return self._params

    def _calc_handle_desired(self, context, output):
        output.set_value(inverse_map(self._grasp.Eval(context), self._params))

    def _calc_gripper(self, context, output):
        output.set_value(forward_map(self._handle.Eval(context), self._params))



def calibrate(scene, intended_grasp, reach_start_offset) -> tuple[MappingParameters, RigidTransform]:
    """Eq. 18's ``R_c``, ``x_c`` calibrated so that the MTM home handle pose maps to the reach's
    start (the intended grasp's F_e moved by ``reach_start_offset``, in F_e), and the handle pose
    that puts the gripper at the intended grasp under that map (the operator's target)."""
    X_WE = scene.needle_rest_pose().GetAsMatrix4() @ grasp_transform(intended_grasp, scene.radius)
    p_start = X_WE[:3, 3] + X_WE[:3, :3] @ np.asarray(reach_start_offset, dtype=float)
    X_m = mtm_handle_pose(MTM_HOME, X_W_MTM)
    R_c = X_m[:3, :3] @ X_WE[:3, :3].T
    mapping = MappingParameters(R_c=R_c, x_c=X_m[:3, 3] - R_c @ p_start)
    return mapping, RigidTransform(inverse_map(X_WE, mapping))



def grasp_handle_pose(z, X_WN, X_err, radius: float, params: MappingParameters) -> np.ndarray:
    """The handle pose (4×4) that puts the gripper frame F_e at ``X_WN · X_ng(z) · X_err``: grasp
    ``z`` of a needle at ``X_WN`` (4×4) with the hand's positioning error ``X_err`` (4×4, in F_e),
    under the map ``params`` (the simulated operator's goal, :class:`~drake_suture.systems.human.GraspGoal`)."""
    return inverse_map(np.asarray(X_WN) @ grasp_transform(z, radius) @ np.asarray(X_err), params)


__all__ = [
    "MTM_HOME", "grasp_handle_pose", "NOMINAL_GRIPPER_POSE", "MappingParameters", "MasterSlaveMapping", "default_mapping",
    "forward_map", "forward_map_twist", "inverse_map", "calibrate",
    "mtm_handle_pose", "mtm_handle_pose_and_jacobian", "mtm_home_configuration",
]
