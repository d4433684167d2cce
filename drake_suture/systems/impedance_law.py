"""The MTM impedance law (eqs. 20–21) compiled, on the arm's compiled model.

:meth:`~drake_suture.systems.mtm_impedance.MtmImpedanceController.compute` in one numba call —
the same formulas, in the same order of terms (see that module's docstring): the handle's pose
error in the chart centred on the target, the analytic Jacobian ``J_A = T(r) J`` and its
``J̇_A q̇``, the rendered wrench bounded by the wrench limits, the commanded acceleration through
the inertia-weighted inverse with the null-space term, and the torque ``(M + h B) q̈ + C q̇ + B q̇ −
τ_g − Jᵀ w_h``. The controller's update evaluates the law five times and the discrete plant's
hold five steps per 5 ms (at 1 ms): through the plant's Python calls and the NumPy glue that was most of
the closed loop's cost. A rotation error within 1e-3 rad of π (where the rotation's logarithm
needs the careful branch) is left to the Python law (``status`` 1), and so is any input on which
the compiled solves refuse to run (:mod:`~drake_suture.kinematics.small_linalg`: a non-finite value
in or out raises where the Python law carries the NaN to the controller's fault handling). The
products and solves are plain loops, not BLAS and LAPACK calls (that module says why). The wrench
limits are read when the controller is built.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_suture import _compiled_cache
from drake_suture.kinematics import serial_chain, small_linalg, spatial
from drake_suture.kinematics.serial_chain import _chain_terms
from drake_suture.kinematics.small_linalg import lstsq, mm, mtv, mv, solve, solve_vector

_compiled_cache.drop_stale(__file__, (serial_chain.__file__, small_linalg.__file__, spatial.__file__))


#: :mod:`~drake_suture.kinematics.spatial`'s coefficient functions, compiled from their own source.
_exp_coefficients = njit(cache=True)(spatial._exp_coefficients)
_inverse_coefficients = njit(cache=True)(spatial._inverse_coefficients_one)


@njit(cache=True)
def _series(r, c0, a, b):
    """``c0 I + a [r]× + b [r]×²`` (3×3)."""
    x, y, z = r[0], r[1], r[2]
    S = np.empty((3, 3))
    S[0, 0], S[0, 1], S[0, 2] = c0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z
    S[1, 0], S[1, 1], S[1, 2] = a * z + b * x * y, c0 - b * (x * x + z * z), -a * x + b * y * z
    S[2, 0], S[2, 1], S[2, 2] = -a * y + b * x * z, a * x + b * y * z, c0 - b * (x * x + y * y)
    return S


@njit(cache=True)
def _bound(w, prev, cap, rate, dt):
    """One 3-vector part of the wrench limits: ``w`` clamped to ``cap`` and its change to ``rate·dt``."""
    norm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    part = w.copy()
    if norm > cap:
        part = part * (cap / norm)
    step = part - prev
    step_norm = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
    if step_norm > rate * dt:
        part = prev + step * (rate * dt / step_norm)
    return part


@njit(cache=True)
def law(q, v, X_d, w_h, w_prev, offset, P, gains, q_posture, B, h, limits, period, want_acceleration):
    """The law at ``(q, v)`` (see the module docstring). ``gains``: K_p (6), K_d (6), M_d (6), the
    null-space stiffness and damping; ``offset``: the velocity offset the feedback does not see (zeros:
    none); ``limits``: ``[on, force_ok, max_force, max_force_rate, torque_ok, max_torque,
    max_torque_rate]``. Returns ``(status, q̈, u_v, w_r)`` (generalized torque ``u_v`` before the
    actuation selector and the clip; with ``want_acceleration`` only q̈ is computed)."""
    n = q.shape[0]
    X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), \
        np.empty(n)
    _chain_terms(q, v, P, not want_acceleration, X, J, Jdv, M, Cv, tau_g)
    qdd, u_v, w_r = np.zeros(n), np.zeros(n), np.zeros(6)
    # r = log(R R_dᵀ)
    m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m[i, j] = X[i, 0] * X_d[j, 0] + X[i, 1] * X_d[j, 1] + X[i, 2] * X_d[j, 2]
    tr = min(max((m[0, 0] + m[1, 1] + m[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(tr)
    r = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if angle < 1e-6:
        r = 0.5 * r
    elif angle <= math.pi - 1e-3:
        r = (angle / (2.0 * math.sin(angle))) * r
    else:
        return 1, qdd, u_v, w_r
    theta = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    beta, gamma = _inverse_coefficients(theta)
    _, b, c = _exp_coefficients(theta)
    G = _series(r, 1.0, -0.5, beta)  # J_l(r)⁻¹
    Jl = _series(r, 1.0, b, c)  # J_l(r)
    V = mv(J, v)
    w = V[3:].copy()
    r_dot = mv(G, w)
    v_fb = v - offset
    V_fb = mv(J, v_fb)
    r_dot_fb = mv(G, V_fb[3:])
    x_err = np.empty(6)
    x_err[:3] = X_d[:3, 3] - X[:3, 3]
    x_err[3:] = -r
    xdot = np.empty(6)
    xdot[:3] = V_fb[:3]
    xdot[3:] = r_dot_fb
    J_A = J.copy()
    J_A[3:] = mm(G, J[3:])
    # Ṫ w = −½ ṙ × w + γ (rᵀṙ) [r]² w + β ([ṙ][r] + [r][ṙ]) w
    rd = r[0] * r_dot[0] + r[1] * r_dot[1] + r[2] * r_dot[2]
    rw = r[0] * w[0] + r[1] * w[1] + r[2] * w[2]
    dw = r_dot[0] * w[0] + r_dot[1] * w[1] + r_dot[2] * w[2]
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    k = gamma * rd
    G_dot_w = np.empty(3)
    for i, j, l in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        cross = r_dot[j] * w[l] - r_dot[l] * w[j]
        G_dot_w[i] = -0.5 * cross + k * (r[i] * rw - rr * w[i]) + beta * (r[i] * dw + r_dot[i] * rw - 2.0 * rd * w[i])
    Jdv_A = Jdv.copy()
    Jdv_A[3:] = mv(G, Jdv[3:]) + G_dot_w
    w_A = w_h.copy()
    w_A[3:] = mtv(Jl, w_h[3:])
    K_p, K_d, M_d = gains[0:6], gains[6:12], gains[12:18]
    impedance = K_p * x_err - K_d * xdot
    w_r[:3] = impedance[:3]
    w_r[3:] = mtv(G, impedance[3:])
    if limits[0] > 0.5:
        for part, ok, cap, rate in ((0, limits[1], limits[2], limits[3]), (3, limits[4], limits[5], limits[6])):
            if ok > 0.5:
                w_r[part:part + 3] = _bound(w_r[part:part + 3], w_prev[part:part + 3], cap, rate,
                                            period)
            else:
                w_r[part:part + 3] = 0.0
        impedance[:3] = w_r[:3]
        impedance[3:] = mtv(Jl, w_r[3:])
    a_task = (impedance + w_A) / M_d - Jdv_A
    Minv_JT = solve(M, J_A.T)  # (solve copies its arguments)
    Lambda_inv = mm(J_A, Minv_JT)
    scale = (Lambda_inv[0, 0] + Lambda_inv[1, 1] + Lambda_inv[2, 2] + Lambda_inv[3, 3] + Lambda_inv[4, 4]
             + Lambda_inv[5, 5]) / 6.0
    a_null = gains[18] * (q_posture - q) - gains[19] * v_fb
    qdd = a_null + mv(Minv_JT, solve_vector(Lambda_inv + 1e-12 * scale * np.eye(6), a_task - mv(J_A, a_null)))
    if want_acceleration:
        return 0, qdd, u_v, w_r
    u_v = mv(M, qdd) + h * (B * qdd) + Cv + B * v - tau_g - mtv(J, w_h)
    return 0, qdd, u_v, w_r


@njit(cache=True)
def discrete_hold(q, v, tau, w_h, n_steps, P, B, h):
    """The arm's velocity after ``n_steps`` steps of the discrete plant under the generalized torque
    ``tau``: ``(M + h B) v⁺ = M v + h (τ − C v + τ_g + Jᵀ w_h)``, ``q⁺ = q + h v⁺``."""
    n = q.shape[0]
    X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), \
        np.empty(n)
    Bd = np.diag(B)
    for _ in range(n_steps):
        _chain_terms(q, v, P, True, X, J, Jdv, M, Cv, tau_g)
        v = solve_vector(M + h * Bd, mv(M, v) + h * (tau - Cv + tau_g + mtv(J, w_h)))
        q = q + h * v
    return v


@njit(cache=True)
def update(q, v, X_d, w_h, w_prev, rate_prev, P, gains, q_posture, B, h, limits, period, S, horizon, hold):
    """One 5 ms update of :class:`~drake_suture.systems.mtm_impedance.MtmImpedanceController` (its
    ``_update`` after the input checks: the delay compensation and, with ``hold``, the hold
    compensation). Returns ``(status, demand, w_r, rate)``: the torque before the clip and the law
    torque's rate (actuation order), the rendered wrench; ``status`` 1 where the law is left to Python."""
    n = q.shape[0]
    T = period
    St = np.ascontiguousarray(S.T)
    offset = np.zeros(n)
    M = np.empty((n, n))
    if hold:
        X, J, Jdv, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty(n), np.empty(n)
        _chain_terms(q, v, P, False, X, J, Jdv, M, Cv, tau_g)
        offset = -(T * T / 12.0) * solve_vector(M, mv(St, rate_prev))
    qdd = np.zeros(n)
    if horizon > 0 or hold:
        status, qdd, _, _ = law(q, v, X_d, w_h, w_prev, offset, P, gains, q_posture, B, h, limits, period, True)
        if status != 0:
            return status, np.zeros(n), np.zeros(6), np.zeros(n)
    q_p, v_p = q, v
    if horizon > 0:
        q_p, v_p = q + horizon * v + 0.5 * horizon * horizon * qdd, v + horizon * qdd
    status, _, u_v, w_r = law(q_p, v_p, X_d, w_h, w_prev, offset, P, gains, q_posture, B, h, limits, period, False)
    if status != 0:
        return status, np.zeros(n), np.zeros(6), np.zeros(n)
    demand = mv(S, u_v)
    rate = np.zeros(n)
    if hold:
        ends = np.empty((2, n))
        for k in range(2):
            s = horizon - 0.5 * T if k == 0 else horizon + 0.5 * T
            status, _, u_k, _ = law(q + s * v + 0.5 * s * s * qdd, v + s * qdd, X_d, w_h, w_prev, offset, P, gains,
                                    q_posture, B, h, limits, period, False)
            if status != 0:
                return status, np.zeros(n), np.zeros(6), np.zeros(n)
            ends[k] = mv(S, u_k)
        rate = (ends[1] - ends[0]) / T
        fom = -(T / 12.0) * (rate - rate_prev)
        demand = demand + fom
        n_steps = int(round(T / h)) if h > 0 else 0
        if n_steps > 0:
            s = 0.5 * T
            status, a_mid, _, _ = law(q + s * v + 0.5 * s * s * qdd, v + s * qdd, X_d, w_h, w_prev, offset, P, gains,
                                      q_posture, B, h, limits, period, True)
            if status != 0:
                return status, np.zeros(n), np.zeros(6), np.zeros(n)
            Mh = M + h * np.diag(B)
            target = v + T * a_mid + T * solve_vector(Mh, mv(St, fom))
            v_end = discrete_hold(q, v, mv(St, demand), w_h, n_steps, P, B, h)
            demand = demand + mv(S, mv(Mh, target - v_end)) / T
    return 0, demand, w_r, rate


@njit(cache=True)
def observer_step(q, v, u, integral, B, gain, period, P):
    """One update of the momentum observer (:class:`~drake_suture.systems.observer.ForceObserver`):
    returns ``(I_next, r, ŵ)`` — ``r = K_o (M q̇ − I)``, ``I_next = I + h (u + τ_g + ∂T/∂q − B q̇ + r)``
    with ``∂T/∂q = Ṁ q̇ − C q̇`` (``Ṁ q̇`` a central difference of M along q̇), ``ŵ`` the least-squares
    solution of ``Jᵀ ŵ = r``."""
    n = q.shape[0]
    X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), \
        np.empty(n)
    speed = np.max(np.abs(v))
    Mdot_v = np.zeros(n)
    if speed > 0:
        eps = 1e-6 / max(speed, 1.0)
        M_plus, M_minus = np.empty((n, n)), np.empty((n, n))
        _chain_terms(q + eps * v, v, P, False, X, J, Jdv, M_plus, Cv, tau_g)
        _chain_terms(q - eps * v, v, P, False, X, J, Jdv, M_minus, Cv, tau_g)
        Mdot_v = mv(M_plus - M_minus, v) / (2 * eps)
    _chain_terms(q, v, P, True, X, J, Jdv, M, Cv, tau_g)
    r = gain * (mv(M, v) - integral)
    integral_next = integral + period * (u + tau_g + (Mdot_v - Cv) - B * v + r)
    # the least-squares solution of Jᵀ ŵ = r (where J nears a loss of rank, NumPy's SVD-based least-norm one
    # with its rcond=None)
    w_hat = lstsq(J.T, r, 2.220446049250313e-16 * max(n, 6))  # (lstsq copies its arguments)
    return integral_next, r, w_hat


def warm_up() -> None:
    """Compiles the law, the hold, the observer, the chain model's own calls and the PSM follower's
    update (:mod:`drake_suture.systems.follower_law`, with the PSM's compiled kinematics and CLIK step)
    (or loads them from
    numba's on-disk cache, beside the package: ``drake-suture compile`` writes it once per
    installation), with the argument types the controllers pass."""
    global _warm
    if _warm:
        return
    from drake_suture.kinematics import serial_chain
    from drake_suture.systems import follower_law

    follower_law.warm_up()
    from drake_suture.kinematics.serial_chain import _HEAD, _JOINT

    serial_chain.warm_up()
    n = 1
    P = np.zeros(_HEAD + _JOINT * n)
    for k in (0, 12, _HEAD, _HEAD + 15):
        P[k:k + 9] = np.eye(3).ravel()
    P[_HEAD + 12 + 2] = 1.0
    P[_HEAD + 27] = 1.0  # a unit mass a unit from the axis: M = 1
    P[_HEAD + 28] = 1.0
    z = np.zeros(n)
    for want in (True, False):
        law(z, z, np.eye(4), np.zeros(6), np.zeros(6), z, P, np.ones(20), z, z, 0.001, np.zeros(7), 0.005, want)
    discrete_hold(z, z, z, np.zeros(6), 1, P, z, 0.001)
    for hold in (True, False):
        update(z, z, np.eye(4), np.zeros(6), np.zeros(6), z, P, np.ones(20), z, z, 0.001, np.zeros(7), 0.005,
               np.eye(n), 0.002, hold)
    observer_step(z, np.ones(n), z, z, z, 200.0, 0.001, P)
    _warm = True


_warm = False


__all__ = ["law", "discrete_hold", "observer_step", "update", "warm_up"]
