"""A serial chain of revolute joints read off a MultibodyPlant, its kinematics and dynamics compiled.

The MTM's controllers evaluate the arm's model many times per update: the impedance law at
the predicted state and along its hold, the discrete hold's steps, the momentum observer's
mass matrices. Through pydrake each evaluation is a handful of calls (positions and
velocities set, mass matrix, bias term, gravity, Jacobian, bias acceleration, pose) at a few
microseconds each plus the NumPy glue; :class:`SerialChain` reads the chain's constant
parameters from the plant once — each joint's frame on its parent and on its child, its
axis, each body's mass, centre of mass and rotational inertia, the actuators' reflected
inertias, the gravity vector, the controlled frame — and evaluates the same quantities in
one compiled call (numba, ``cache=True``: compiled once per installation, see
:func:`warm_up`):

- ``X`` the frame's pose in the world (4×4), ``J`` its geometric Jacobian ``[v; ω]``
  (world, at the frame's origin, 6×n), ``J̇q̇`` its bias acceleration ``[a; α]`` (q̈ = 0);
- ``M(q)`` the mass matrix (rigid bodies by their Jacobians, ``Σ mⱼ Jᵥⱼᵀ Jᵥⱼ + Jωⱼᵀ Iⱼ Jωⱼ``,
  plus the reflected rotor inertias on the diagonal, as Drake adds them);
- ``C(q, q̇) q̇`` (recursive Newton–Euler with q̈ = 0 and no gravity) and ``τ_g(q)`` (Drake's
  gravity generalized force, ``+Σ (cⱼ − oᵢ) × mⱼ g`` along each axis).

Everything is in the world frame; the chain's root body is welded to the world. Joint damping
is not part of these terms (the controllers add ``B q̇`` themselves, as with the plant). The
tests hold every quantity against the plant's own ``CalcMassMatrix``, ``CalcBiasTerm``,
``CalcGravityGeneralizedForces``, ``CalcJacobianSpatialVelocity``,
``CalcBiasSpatialAcceleration`` and ``CalcPoseInWorld`` at random states.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex


# 3-vectors as 3-tuples and 3×3 matrices as 9-tuples (row by row): values on the stack, no allocation.

@njit(cache=True, inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def _scale(k, a):
    return (k * a[0], k * a[1], k * a[2])


@njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _mv(A, x):
    return (A[0] * x[0] + A[1] * x[1] + A[2] * x[2], A[3] * x[0] + A[4] * x[1] + A[5] * x[2],
            A[6] * x[0] + A[7] * x[1] + A[8] * x[2])


@njit(cache=True, inline="always")
def _mm(A, B):
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(cache=True, inline="always")
def _rodrigues(x, y, z, angle):
    """The rotation by ``angle`` about the unit axis ``(x, y, z)``, a 9-tuple."""
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    return (t * x * x + c, t * x * y - s * z, t * x * z + s * y,
            t * x * y + s * z, t * y * y + c, t * y * z - s * x,
            t * x * z - s * y, t * y * z + s * x, t * z * z + c)


@njit(cache=True, inline="always")
def _m9(P, k):
    return (P[k], P[k + 1], P[k + 2], P[k + 3], P[k + 4], P[k + 5], P[k + 6], P[k + 7], P[k + 8])


@njit(cache=True, inline="always")
def _v3(P, k):
    return (P[k], P[k + 1], P[k + 2])


#: Layout of the packed parameters: a header (root pose 12, frame on the last body 12, gravity 3),
#: then per joint ``_JOINT`` floats (frame on parent 12, axis 3, child body from its joint frame 12,
#: mass 1, centre of mass 3, inertia about it 9, reflected inertia 1).
_HEAD = 27
_JOINT = 41


@njit(cache=True)
def _chain_terms(q, v, P, forces, X, J, Jdv, M, Cv, tau_g):
    """The chain's terms at ``(q, v)`` (see the module docstring) written into ``X`` (4×4), ``J``
    (6×n), ``Jdv`` (6), ``M`` (n×n), ``Cv`` and ``tau_g`` (n; with ``forces`` False left as they are)."""
    n = q.shape[0]
    o = np.empty((n, 3))      # joint origins (world)
    a = np.empty((n, 3))      # joint axes (world)
    c = np.empty((n, 3))      # body centres of mass (world)
    Iw = np.empty((n, 9))     # body inertias about their centres of mass (world)
    w = np.empty((n, 3))      # body angular velocities
    al = np.empty((n, 3))     # body angular accelerations at q̈ = 0
    ao = np.empty((n, 3))     # joint-origin accelerations at q̈ = 0
    R, p = _m9(P, 0), _v3(P, 9)
    w_prev, al_prev, ao_prev, o_prev = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), p
    for i in range(n):
        k = _HEAD + _JOINT * i
        R_WF = _mm(R, _m9(P, k))
        p_WF = _add(p, _mv(R, _v3(P, k + 9)))
        ax = _v3(P, k + 12)
        a_i = _mv(R_WF, ax)
        R_WM = _mm(R_WF, _rodrigues(ax[0], ax[1], ax[2], q[i]))
        R = _mm(R_WM, _m9(P, k + 15))
        p = _add(p_WF, _mv(R_WM, _v3(P, k + 24)))
        c_i = _add(p, _mv(R, _v3(P, k + 28)))
        Ib = _m9(P, k + 31)
        I_w = _mm(_mm(R, Ib), (R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]))
        # the joint origin is a point of the parent body
        r = _sub(p_WF, o_prev)
        ao_i = _add(ao_prev, _add(_cross(al_prev, r), _cross(w_prev, _cross(w_prev, r))))
        s = _scale(v[i], a_i)
        w_i = _add(w_prev, s)
        al_i = _add(al_prev, _cross(w_prev, s))
        for d in range(3):
            o[i, d], a[i, d], c[i, d], w[i, d], al[i, d], ao[i, d] = p_WF[d], a_i[d], c_i[d], w_i[d], al_i[d], ao_i[d]
        for d in range(9):
            Iw[i, d] = I_w[d]
        w_prev, al_prev, ao_prev, o_prev = w_i, al_i, ao_i, p_WF
    # the controlled frame on the last body
    R_WH = _mm(R, _m9(P, 12))
    p_WH = _add(p, _mv(R, _v3(P, 21)))
    for i in range(3):
        for j in range(3):
            X[i, j] = R_WH[3 * i + j]
        X[i, 3] = p_WH[i]
        X[3, i] = 0.0
    X[3, 3] = 1.0
    for i in range(n):
        a_i = (a[i, 0], a[i, 1], a[i, 2])
        col = _cross(a_i, _sub(p_WH, (o[i, 0], o[i, 1], o[i, 2])))
        for d in range(3):
            J[d, i] = col[d]
            J[3 + d, i] = a_i[d]
    last = n - 1
    r = _sub(p_WH, (o[last, 0], o[last, 1], o[last, 2]))
    w_n, al_n = (w[last, 0], w[last, 1], w[last, 2]), (al[last, 0], al[last, 1], al[last, 2])
    acc = _add((ao[last, 0], ao[last, 1], ao[last, 2]), _add(_cross(al_n, r), _cross(w_n, _cross(w_n, r))))
    for d in range(3):
        Jdv[d] = acc[d]
        Jdv[3 + d] = al_n[d]
    # M = Σ_j m_j Jv_jᵀ Jv_j + Jω_jᵀ I_j Jω_j (columns i <= j), with the reflected inertias
    for i in range(n):
        for k in range(n):
            M[i, k] = 0.0
    Jv = np.empty((n, 3))
    Ia = np.empty((n, 3))
    for j in range(n):
        m_j = P[_HEAD + _JOINT * j + 27]
        c_j = (c[j, 0], c[j, 1], c[j, 2])
        I_j = (Iw[j, 0], Iw[j, 1], Iw[j, 2], Iw[j, 3], Iw[j, 4], Iw[j, 5], Iw[j, 6], Iw[j, 7], Iw[j, 8])
        for i in range(j + 1):
            a_i = (a[i, 0], a[i, 1], a[i, 2])
            jv = _cross(a_i, _sub(c_j, (o[i, 0], o[i, 1], o[i, 2])))
            ia = _mv(I_j, a_i)
            for d in range(3):
                Jv[i, d], Ia[i, d] = jv[d], ia[d]
        for i in range(j + 1):
            for k in range(i + 1):
                m_ik = m_j * (Jv[i, 0] * Jv[k, 0] + Jv[i, 1] * Jv[k, 1] + Jv[i, 2] * Jv[k, 2]) + (
                    a[i, 0] * Ia[k, 0] + a[i, 1] * Ia[k, 1] + a[i, 2] * Ia[k, 2])
                M[i, k] += m_ik
                if k != i:
                    M[k, i] += m_ik
    for i in range(n):
        M[i, i] += P[_HEAD + _JOINT * i + 40]
    if forces:
        # recursive Newton–Euler, q̈ = 0, no gravity: the moment about o_i that joint i carries;
        # and gravity's moment about o_i of the bodies i..n
        g = _v3(P, 24)
        F, N, G, Fg = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        for i in range(n - 1, -1, -1):
            m_i = P[_HEAD + _JOINT * i + 27]
            o_i, w_i, al_i = (o[i, 0], o[i, 1], o[i, 2]), (w[i, 0], w[i, 1], w[i, 2]), (al[i, 0], al[i, 1], al[i, 2])
            rc = _sub((c[i, 0], c[i, 1], c[i, 2]), o_i)
            ac = _add((ao[i, 0], ao[i, 1], ao[i, 2]), _add(_cross(al_i, rc), _cross(w_i, _cross(w_i, rc))))
            f = _scale(m_i, ac)
            I_i = (Iw[i, 0], Iw[i, 1], Iw[i, 2], Iw[i, 3], Iw[i, 4], Iw[i, 5], Iw[i, 6], Iw[i, 7], Iw[i, 8])
            nm = _add(_mv(I_i, al_i), _cross(w_i, _mv(I_i, w_i)))
            if i < n - 1:
                d = _sub((o[i + 1, 0], o[i + 1, 1], o[i + 1, 2]), o_i)
                N = _add(N, _cross(d, F))
                G = _add(G, _cross(d, Fg))
            N = _add(N, _add(nm, _cross(rc, f)))
            F = _add(F, f)
            weight = _scale(m_i, g)
            G = _add(G, _cross(rc, weight))
            Fg = _add(Fg, weight)
            a_i = (a[i, 0], a[i, 1], a[i, 2])
            Cv[i] = _dot(a_i, N)
            tau_g[i] = _dot(a_i, G)


@njit(cache=True)
def _mass_matrix(q, P, M):
    n = q.shape[0]
    _chain_terms(q, np.zeros(n), P, False, np.empty((4, 4)), np.empty((6, n)), np.empty(6), M, np.empty(n),
                 np.empty(n))


class SerialChain:
    """The serial revolute chain of ``instance`` in ``plant`` that ends at ``frame_name`` (see the
    module docstring). Raises ``ValueError`` when the instance is not such a chain: a root body
    welded to the world, each other body the child of a one-degree-of-freedom revolute joint,
    the joints' velocities the instance's in chain order."""

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex, frame_name: str):
        frame = plant.GetFrameByName(frame_name, instance)
        bodies = [plant.get_body(b) for b in plant.GetBodyIndices(instance)]
        chain, body = [], frame.body()
        while True:
            joint = _joint_to_parent(plant, body)
            if joint is None or joint.type_name() == "weld":
                if joint is None or joint.parent_body().index() != plant.world_body().index():
                    raise ValueError(f"model instance {plant.GetModelInstanceName(instance)!r}: the chain's root "
                                     f"{body.name()!r} is not welded to the world")
                root = body
                break
            if joint.type_name() != "revolute":
                raise ValueError(f"joint {joint.name()!r} is {joint.type_name()}: a serial revolute chain only")
            chain.append(joint)
            body = joint.parent_body()
        chain.reverse()
        if len(chain) + 1 != len(bodies):
            raise ValueError(f"model instance {plant.GetModelInstanceName(instance)!r} has bodies off the chain "
                             f"to {frame_name!r}")
        starts = [j.velocity_start() for j in chain]
        instance_starts = sorted(starts)
        if starts != instance_starts:
            raise ValueError("the chain's joints are not in the instance's velocity order")
        context = plant.CreateDefaultContext()
        X_W0 = root.EvalPoseInWorld(context)  # (welded: the same at every state)
        X_BH = frame.GetFixedPoseInBodyFrame()
        n = len(chain)
        actuators = {plant.get_joint_actuator(a).joint().index(): plant.get_joint_actuator(a)
                     for a in plant.GetJointActuatorIndices(instance)}
        head = [*_pose(X_W0), *_pose(X_BH), *np.asarray(plant.gravity_field().gravity_vector(), dtype=float)]
        packed = [head]
        for joint in chain:
            G = joint.child_body().default_spatial_inertia()
            m, com = G.get_mass(), G.get_com()
            I_Bo = G.CalcRotationalInertia().CopyToFullMatrix3()
            I_com = I_Bo - m * (float(com @ com) * np.eye(3) - np.outer(com, com))
            actuator = actuators.get(joint.index())
            packed.append([*_pose(joint.frame_on_parent().GetFixedPoseInBodyFrame()), *joint.revolute_axis(),
                           *_pose(joint.frame_on_child().GetFixedPoseInBodyFrame().inverse()), m, *com,
                           *I_com.ravel(), actuator.default_reflected_inertia() if actuator is not None else 0.0])
        self._P = np.concatenate([np.asarray(row, dtype=float) for row in packed])
        assert self._P.size == _HEAD + _JOINT * n
        self.num_joints = n

    def terms(self, q, v, forces: bool = True) -> tuple:
        """``(X, J, J̇q̇, M, Cq̇, τ_g)`` at ``(q, v)`` (float arrays of shape (n,)); with ``forces``
        False, ``Cq̇`` and ``τ_g`` are None."""
        n = self.num_joints
        X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), \
            np.empty(n)
        _chain_terms(np.asarray(q, dtype=float), np.asarray(v, dtype=float), self._P, forces, X, J, Jdv, M, Cv, tau_g)
        return (X, J, Jdv, M, Cv, tau_g) if forces else (X, J, Jdv, M, None, None)

    @property
    def parameters(self) -> np.ndarray:
        """The chain's packed parameters (the compiled functions' argument)."""
        return self._P

    def mass_matrix(self, q) -> np.ndarray:
        """``M(q)`` (n×n), the reflected inertias included."""
        M = np.empty((self.num_joints, self.num_joints))
        _mass_matrix(np.asarray(q, dtype=float), self._P, M)
        return M


def _pose(X) -> list:
    """A RigidTransform as 12 floats: its rotation row by row, then its translation."""
    return [*X.rotation().matrix().ravel(), *X.translation()]

def _joint_to_parent(plant: MultibodyPlant, body):
    for j in plant.GetJointIndices(body.model_instance()):
        joint = plant.get_joint(j)
        if joint.child_body().index() == body.index():
            return joint
    for j in plant.GetJointIndices():  # a weld to the world may sit in the world's instance
        joint = plant.get_joint(j)
        if joint.child_body().index() == body.index():
            return joint
    return None


def serial_chain_or_none(plant: MultibodyPlant, instance: ModelInstanceIndex, frame_name: str):
    """:class:`SerialChain` of the arm, or None when the instance is not a serial revolute chain
    (its controllers then evaluate the plant itself)."""
    try:
        return SerialChain(plant, instance, frame_name)
    except ValueError:
        return None


def warm_up() -> None:
    """Compiles the chain's functions (or loads them from numba's on-disk cache, written beside this
    module by the first compilation)."""
    n = 1
    P = np.zeros(_HEAD + _JOINT * n)
    for k in (0, 12, _HEAD):
        P[k:k + 9] = np.eye(3).ravel()
    X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), np.empty(n)
    _chain_terms(np.zeros(n), np.zeros(n), P, True, X, J, Jdv, M, Cv, tau_g)
    _mass_matrix(np.zeros(n), P, M)


__all__ = ["SerialChain", "serial_chain_or_none", "warm_up"]
