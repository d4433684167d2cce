"""Grasp optimization on the needle manifold (paper §IV-B, eqs. 8–17).

The cost of a grasp ``z = [n, α]`` is the integral over the stitch of

    h(q) = h_j(q) + h_s(q)                                         (eq. 10)
    h_j(q) = Σ_i (1/λ) (q⁺_i − q⁻_i)² / ((q⁺_i − q_i)(q_i − q⁻_i))  (eq. 8)
    h_s(q) = x̂ᵀ (J Jᵀ)⁻¹ x̂                                          (eq. 9)

where ``q = q(s, z)`` is the PSM configuration holding the grasp at stitch
parameter ``s`` (closed-form IK, continuous in ``s`` from the grasp
configuration), ``J`` the PSM's geometric Jacobian (rows ``[v; ω]``, RCM frame)
of the gripper frame F_e, and ``x̂`` the unit twist of F_e along the stitch.

Discretization: ``H(z) = Σ_k w_k h(q(s_k, z))`` with trapezoid weights on ``N``
uniform samples of ``s ∈ [0, 1]`` (default :data:`DEFAULT_NUM_SAMPLES`). The
gradient returned is the exact gradient of this discrete ``H``, including the
dependence of ``x̂`` on ``z`` that the paper's eq. 17 leaves out.

Infeasible grasps: if any sample has no IK solution or a joint at or beyond a
limit (of the problem's :class:`~drake_suture.kinematics.psm.JointLimits`, default Table II), ``H = +inf`` and the gradient is NaN (documented; the
optimizers here treat such a step as rejected and never report it as a
minimum).

λ (not given in the paper) defaults to :data:`DEFAULT_LAMBDA`; see its note.

A ``scene`` here is a :class:`drake_suture.scenario.Scene` (the math reads its geometry:
``stitch_geometry()``, ``radius``, ``tool()``, ``needle_pose``, ``needle_rest_pose()``,
``z0``); this module sits below the scenario and does not import it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from drake_suture.kinematics import psm
from drake_suture._checks import positive
from drake_suture.kinematics.needle import (Z_LOWER, Z_UPPER, grasp_jacobian_unchecked, grasp_transform_unchecked,
                                 check_grasp)
from drake_suture.kinematics.spatial import cross

#: Default number of stitch samples of the quadrature. On experiment 3, N = 51
#: puts z* within 2.1e-5 of the N = 801 optimum and H within 5.8e-5 (relative);
#: the trapezoid error falls as 1/N² (N = 101: 5.2e-6 and 1.4e-5).
DEFAULT_NUM_SAMPLES = 51
#: Default λ of eq. 8. With it the joint-limit term is 4n/λ = 1 at the centre of
#: every range, of the order of the TOV term at a well-conditioned configuration
#: of this scene (h_s ≈ 1–3), so neither term swamps the other.
DEFAULT_LAMBDA = 24.0

def joint_limit_cost(q, lam: float = DEFAULT_LAMBDA, limits: psm.JointLimits = psm.PAPER):
    """``h_j(q)`` of eq. 8 per configuration and its gradient ``∂h_j/∂q``, for the
    limits ``q⁻, q⁺`` of ``limits`` (default Table II).

    Returns ``(+inf, nan)`` rows for configurations at or beyond a limit.
    """
    q = np.asarray(q, dtype=float)
    up = limits.upper - q
    lo = q - limits.lower
    scale = limits.span**2 / lam
    if np.all(up > 0) and np.all(lo > 0):
        den = up * lo
        return (scale / den).sum(axis=-1), -scale * (up - lo) / den**2
    inside = np.all((up > 0) & (lo > 0), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # far outside, up * lo may overflow
        den = up * lo
        terms = scale / den
        grad = -scale * (up - lo) / den**2
    h = np.where(inside, terms.sum(axis=-1), np.inf)
    grad = np.where(inside[..., None], grad, np.nan)
    return h, grad


@dataclass(frozen=True)
class GraspEvaluation:
    """The cost of one grasp, sample by sample.

    Attributes:
      z: the grasp ``[n, α]``.
      cost: ``H(z)`` (``+inf`` if infeasible).
      gradient: ``∇_z H`` (NaN if infeasible or not computed).
      feasible: every sample reachable and strictly inside the joint limits.
      reason: why infeasible ('' if feasible).
      s: (N,) stitch samples; q: (N, 6) joint trajectory; h_j, h_s: (N,) cost terms.
    """

    z: np.ndarray
    cost: float
    gradient: np.ndarray
    feasible: bool
    reason: str
    s: np.ndarray
    q: np.ndarray
    h_j: np.ndarray
    h_s: np.ndarray


class GraspProblem:
    """The discretized cost ``H(z)`` of one scene, precomputed for fast evaluation.

    ``H`` depends on the stitch and the grasp only. Its feasible set also asks, when the scene
    places the needle away from the stitch's start (``scene.needle_pose``), that the PSM can take
    the grasp where the needle lies (IK strictly inside the limits): elsewhere ``H = +inf`` with
    that reason, so the optimizer's z* — and the guidance toward it — is a grasp the reach can
    close on. Without ``needle_pose`` the needle lies at the stitch's start (the first sample).

    Args:
      scene: the scene (stitch, RCM pose, gripper frame).
      num_samples: stitch samples N (>= 3).
      lam: λ of eq. 8 (> 0).
      limits: the PSM joint limits of eq. 8 and of feasibility (default Table II).
    """

    def __init__(self, scene, num_samples: int = DEFAULT_NUM_SAMPLES, lam: float = DEFAULT_LAMBDA,
                 limits: psm.JointLimits = psm.PAPER):
        if not isinstance(num_samples, (int, np.integer)) or num_samples < 3:
            raise ValueError(f"num_samples must be an integer >= 3; got {num_samples!r}")
        if not isinstance(limits, psm.JointLimits):
            raise ValueError(f"limits must be a drake_suture.kinematics.psm.JointLimits; got {type(limits).__name__}")
        self.limits = limits
        self.scene = scene
        self.lam = positive(lam, "lam")
        self.num_samples = int(num_samples)
        stitch = scene.stitch_geometry()
        self.radius = scene.radius
        self.s = np.linspace(0.0, 1.0, self.num_samples)
        w = np.full(self.num_samples, 1.0 / (self.num_samples - 1))
        w[[0, -1]] *= 0.5
        self.weights = w
        self._tool = tool = scene.tool()
        R_0W = tool.X_0W[:3, :3]
        self.R_0N = R_0W @ stitch.needle_rotation(self.s)  # (N, 3, 3)
        self.p_0C = tool.point_in_rcm(stitch.c)
        self.omega_0 = R_0W @ (stitch.sweep * stitch.R_WN0[:, 0])  # needle angular velocity per ds
        self._Rbar_0N = np.zeros((self.num_samples, 6, 6))  # blockdiag(R_0N, R_0N)
        self._Rbar_0N[:, :3, :3] = self.R_0N
        self._Rbar_0N[:, 3:, 3:] = self.R_0N
        self._V_template = np.zeros((self.num_samples, 6))
        self._V_template[:, 3:] = self.omega_0
        # The roll's 2π-equivalents a stitch's joint path can be shifted by and stay inside a roll range
        # wider than a turn (the dVRK's ±260°): the executor starts the stitch from whichever of them
        # keeps the whole stitch inside the limits (kinematics/alignment.py), so H is the cheapest of
        # them. A range of one turn or less (Table II's) has no other: H is the path's own.
        turns = int(np.ceil(limits.span[3] / (2.0 * np.pi))) - 1  # shifts m·2π < the range (open at its ends)
        self._roll_turns = tuple(k for m in range(1, turns + 1) for k in (-m, m))
        # where the needle lies when the scene places it away from the stitch's start (else None)
        self._X_W_needle = None if scene.needle_pose is None else scene.needle_rest_pose().GetAsMatrix4()

    # --- the cost ----------------------------------------------------------------------
    def evaluate(self, z, gradient: bool = True) -> GraspEvaluation:
        """Cost (and gradient) of grasp ``z`` (shape (2,), inside the eq. 12 box)."""
        z = np.asarray(z, dtype=float)
        if z.shape != (2,) or not (np.all(np.isfinite(z)) and np.all(z >= Z_LOWER) and np.all(z <= Z_UPPER)):
            z = check_grasp(z)[0][0]  # raises the detailed error (or returns a valid single grasp)
        n = self.num_samples
        tool = self._tool
        X_NG = grasp_transform_unchecked(z, self.radius)
        # F_e on the needle: R_0E = R_0N R_NG; the tool tip T = E · X_TE⁻¹ and frame 6
        # (R_06 = R_0T R_6Tᵀ) follow by constant rotations/offsets for this z.
        R_G6 = X_NG[:3, :3] @ tool.R_E6
        p_0E = self.p_0C + self.R_0N @ X_NG[:3, 3]
        R_06 = self.R_0N @ R_G6
        p_0T = p_0E - self.R_0N @ (X_NG[:3, :3] @ tool.p_TE_E)
        sol = psm.ik_path(p_0T, R_06, None, joint_axes=True)
        q = sol.q
        nan2 = np.full(2, np.nan)
        empty = np.full(n, np.nan)
        if self._X_W_needle is not None:  # the grasp must also be one the PSM can take where the needle lies
            why = _needle_pose_reason(tool.tool_tip_pose(self._X_W_needle @ X_NG), self.limits)
            if why:
                return GraspEvaluation(z, np.inf, nan2, False, why, self.s, q, empty, empty)
        if not np.all(sol.reachable):
            k = int(np.argmin(sol.reachable))
            return GraspEvaluation(z, np.inf, nan2, False, f"no IK at s={self.s[k]:.3f}: {sol.reason[k]}",
                                   self.s, q, empty, empty)
        h_j, dhj_dq = joint_limit_cost(q, self.lam, self.limits)
        if self._roll_turns:  # a roll range wider than a turn: the stitch may run from another 2π-equivalent
            q, h_j, dhj_dq = self._best_roll_turn(q, h_j, dhj_dq)
        if not np.all(np.isfinite(h_j)):
            k = int(np.argmax(~np.isfinite(h_j)))
            outside = np.flatnonzero((q[k] >= self.limits.upper) | (q[k] <= self.limits.lower))
            return GraspEvaluation(
                z, np.inf, nan2, False,
                f"joint {outside[0] + 1} reaches its limit at s={self.s[k]:.3f} (q={q[k, outside[0]]:.4f})",
                self.s, q, h_j, empty)

        # Geometric Jacobian of F_e (rows [v; ω], RCM frame) at every sample:
        # column i is [z_i × (p_E − o_i); z_i] (revolute) or [z_i; 0] (joint 3, prismatic).
        axes, origins = sol.axes, sol.origins
        Jv = cross(axes, p_0E[:, None, :] - origins)  # (N, 6, 3): one row per column of J
        Jv[:, 2] = axes[:, 2]
        Jw = axes.copy()
        Jw[:, 2] = 0.0
        J = np.empty((n, 6, 6))
        J[:, :3, :] = Jv.transpose(0, 2, 1)
        J[:, 3:, :] = Jw.transpose(0, 2, 1)

        # Unit twist of F_e along the stitch: V = [ω × (p_E − c); ω].
        r = p_0E - self.p_0C
        V = self._V_template.copy()
        V[:, :3] = cross(self.omega_0, r)
        V_norm = np.linalg.norm(V, axis=-1)
        xhat = V / V_norm[:, None]

        try:
            J_inv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            return GraspEvaluation(z, np.inf, nan2, False, "singular Jacobian on the stitch", self.s, q, h_j, empty)
        y = np.einsum("nij,nj->ni", J_inv, xhat)  # joint velocity per unit task twist
        h_s = np.einsum("ni,ni->n", y, y)  # x̂ᵀ (J Jᵀ)⁻¹ x̂ = |J⁻¹ x̂|²
        h = h_j + h_s
        cost = float(self.weights @ h)
        if not np.isfinite(cost):
            return GraspEvaluation(z, np.inf, nan2, False, "non-finite TOV term (singular)", self.s, q, h_j, h_s)
        if not gradient:
            return GraspEvaluation(z, cost, nan2, True, "", self.s, q, h_j, h_s)

        # ∂h_s/∂q_i = −2 uᵀ (∂J/∂q_i) y with u = J⁻ᵀ y, using the columns' derivatives
        #   i < j: ∂J_j/∂q_i = [ω_i × v_j; ω_i × ω_j],   i ≥ j: ∂J_j/∂q_i = [ω_j × v_i; 0].
        u = np.einsum("nji,nj->ni", J_inv, y)
        u_v, u_w = u[:, None, :3], u[:, None, 3:]
        a = cross(Jv, u_v) + cross(Jw, u_w)  # a_j = v_j × u_v + ω_j × u_ω
        b = cross(u_v, Jw)  # b_j = u_v × ω_j
        ya, yb = y[..., None] * a, y[..., None] * b
        A = np.cumsum(ya[:, ::-1], axis=1)[:, ::-1] - ya  # Σ_{j>i} y_j a_j
        B = np.cumsum(yb, axis=1)  # Σ_{j≤i} y_j b_j
        dhs_dq = -2.0 * (np.einsum("nik,nik->ni", Jw, A) + np.einsum("nik,nik->ni", Jv, B))

        # ∂q/∂z = J⁻¹ R̄_0N J_g(z)  (eq. 16, at F_e).
        Jg = grasp_jacobian_unchecked(z, self.radius)  # (6, 2), in N
        RJg = self._Rbar_0N @ Jg  # (N, 6, 2)
        dq_dz = J_inv @ RJg
        dh_dz = np.einsum("ni,nij->nj", dhj_dq + dhs_dq, dq_dz)

        # x̂ depends on n through p_E: dV/dn = [ω × R_0N dp_NG/dn; 0].
        dv = cross(self.omega_0, RJg[:, :3, 0])  # R_0N dp_NG/dn; the angular part of dV/dn is 0
        dxhat = -xhat * (np.einsum("ni,ni->n", xhat[:, :3], dv) / V_norm)[:, None]
        dxhat[:, :3] += dv / V_norm[:, None]
        dh_dz[:, 0] += 2.0 * np.einsum("ni,ni->n", u, dxhat)
        return GraspEvaluation(z, cost, self.weights @ dh_dz, True, "", self.s, q, h_j, h_s)

    def _best_roll_turn(self, q, h_j, dhj_dq):
        """Of the stitch's joint path ``q`` and its roll's 2π-equivalents (:attr:`_roll_turns`), the one
        of the lowest joint-limit cost: ``(q, h_j, ∂h_j/∂q)`` (the path's own when none is cheaper; the
        Jacobian, the TOV term and ``∂q/∂z`` do not change with the turn)."""
        best = float(self.weights @ h_j) if np.all(np.isfinite(h_j)) else np.inf
        for k in self._roll_turns:
            shifted = q.copy()
            shifted[:, 3] += 2.0 * np.pi * k
            h_k, dh_k = joint_limit_cost(shifted, self.lam, self.limits)
            if np.all(np.isfinite(h_k)) and float(self.weights @ h_k) < best:
                best, q, h_j, dhj_dq = float(self.weights @ h_k), shifted, h_k, dh_k
        return q, h_j, dhj_dq

    def cost(self, z) -> float:
        return self.evaluate(z, gradient=False).cost

    def cost_and_gradient(self, z) -> tuple[float, np.ndarray]:
        ev = self.evaluate(z)
        return ev.cost, ev.gradient


def cost_and_gradient(z, scene, num_samples: int = DEFAULT_NUM_SAMPLES,
                      lam: float = DEFAULT_LAMBDA) -> tuple[float, np.ndarray]:
    """``(H(z), ∇_z H)`` for ``scene`` (``+inf`` and NaN if the grasp is infeasible)."""
    return GraspProblem(scene, num_samples, lam).cost_and_gradient(z)


# --- projected gradient descent (eq. 13 in the box of eq. 12) ----------------------------

def project(z) -> np.ndarray:
    """Projection onto the grasp box ``[0, n*] × [α⁻, α⁺]``."""
    return np.clip(z, Z_LOWER, Z_UPPER)


def projected_gradient_norm(z, g) -> float:
    """``‖z − P(z − ∇H)‖``: zero exactly at a first-order stationary point of the box problem."""
    return float(np.linalg.norm(z - project(z - g)))


#: Statuses an optimization ends with.
CONVERGED = "converged"
STEP_TOLERANCE = "step_tolerance"
ITERATION_LIMIT = "iteration_limit"
INFEASIBLE_START = "infeasible_start"
LINE_SEARCH_FAILED = "line_search_failed"
RUNNING = "running"


@dataclass
class DescentState:
    """Progress of projected gradient descent (what the LeafSystem keeps in its state)."""

    z: np.ndarray
    cost: float
    gradient: np.ndarray
    step: float  # current trial step γ
    iterations: int = 0
    status: str = RUNNING


@dataclass(frozen=True)
class DescentSettings:
    """Settings of the projected gradient descent.

    Step rule: Armijo backtracking along the projection arc — trial
    ``z⁺ = P(z − γ∇H)``, accepted when ``H(z⁺) ≤ H(z) − c·∇Hᵀ(z − z⁺)``,
    otherwise γ is halved; after an accepted step the next trial γ is the
    Barzilai–Borwein step ``sᵀs / sᵀy`` (s, y the changes of z and ∇H), or 2γ
    where the curvature along s is not positive.
    Backtracking instead of the paper's fixed γ: the joint-limit barrier makes the
    curvature of H unbounded near a limit, so any fixed γ either overshoots into an
    infeasible region (+inf) or crawls; backtracking keeps H non-increasing.
    """

    initial_step: float = 0.1
    armijo: float = 1e-4
    max_backtracks: int = 40
    gradient_tolerance: float = 1e-6
    step_tolerance: float = 1e-10
    max_iterations: int = 300


def descent_start(problem: GraspProblem, z0, settings: DescentSettings = DescentSettings()) -> DescentState:
    z0 = project(check_grasp(z0, "z0")[0][0])
    H, g = problem.cost_and_gradient(z0)
    status = RUNNING if np.isfinite(H) else INFEASIBLE_START
    return DescentState(z=z0, cost=H, gradient=g, step=settings.initial_step, status=status)


def descent_iterate(problem: GraspProblem, state: DescentState, settings: DescentSettings) -> DescentState:
    """One projected-gradient iteration with backtracking; returns the new state."""
    if state.status != RUNNING:
        return state
    if projected_gradient_norm(state.z, state.gradient) < settings.gradient_tolerance:
        return DescentState(state.z, state.cost, state.gradient, state.step, state.iterations, CONVERGED)
    if state.iterations >= settings.max_iterations:
        return DescentState(state.z, state.cost, state.gradient, state.step, state.iterations, ITERATION_LIMIT)
    gamma = state.step
    for _ in range(settings.max_backtracks):
        z_new = project(state.z - gamma * state.gradient)
        dz = state.z - z_new
        if np.linalg.norm(dz) < settings.step_tolerance:
            return DescentState(state.z, state.cost, state.gradient, gamma, state.iterations, STEP_TOLERANCE)
        ev = problem.evaluate(z_new)
        if ev.feasible and ev.cost <= state.cost - settings.armijo * float(state.gradient @ dz):
            # Next trial step: Barzilai–Borwein (s·s / s·y) where curvature is positive,
            # else twice the accepted step; backtracking keeps it safe either way.
            dg = state.gradient - ev.gradient
            sy = float(dz @ dg)
            next_step = float(dz @ dz) / sy if sy > 0 else 2.0 * gamma
            next_step = min(max(next_step, 1e-8), 1e3)
            return DescentState(z_new, ev.cost, ev.gradient, next_step, state.iterations + 1, RUNNING)
        gamma *= 0.5
    return DescentState(state.z, state.cost, state.gradient, gamma, state.iterations, LINE_SEARCH_FAILED)


@dataclass
class OptimizationResult:
    """Result of :func:`optimize`.

    Attributes:
      z_star: the grasp found; cost: ``H(z_star)``; status: one of the statuses
      above; iterations: accepted steps; history_z: (k+1, 2) iterates from z0;
      history_cost: (k+1,) their costs; gradient: ``∇H(z_star)``; seconds: wall time.
    """

    z_star: np.ndarray
    cost: float
    status: str
    iterations: int
    history_z: np.ndarray
    history_cost: np.ndarray
    gradient: np.ndarray
    seconds: float = 0.0
    z0: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def history(self) -> dict:
        return {"z": self.history_z.tolist(), "cost": self.history_cost.tolist()}

    def to_dict(self) -> dict:
        return {
            "z0": self.z0.tolist(),
            "z_star": self.z_star.tolist(),
            "cost": self.cost,
            "status": self.status,
            "iterations": self.iterations,
            "history": self.history,
            "seconds": self.seconds,
        }


def optimize(scene, z0=None, settings: DescentSettings = DescentSettings(),
             num_samples: int = DEFAULT_NUM_SAMPLES, lam: float = DEFAULT_LAMBDA,
             problem: GraspProblem | None = None, limits: psm.JointLimits = psm.PAPER) -> OptimizationResult:
    """Projected gradient descent of ``H`` from ``z0`` (default ``scene.z0``), with the
    joint limits ``limits`` (default Table II) unless a ``problem`` is given."""
    start = time.perf_counter()
    problem = problem or GraspProblem(scene, num_samples, lam, limits)
    z0 = np.asarray(scene.z0 if z0 is None else z0, dtype=float)
    state = descent_start(problem, z0, settings)
    zs, Hs = [state.z.copy()], [state.cost]
    while state.status == RUNNING:
        new = descent_iterate(problem, state, settings)
        if new.iterations > state.iterations:
            zs.append(new.z.copy())
            Hs.append(new.cost)
        state = new
    return OptimizationResult(
        z_star=state.z, cost=state.cost, status=state.status, iterations=state.iterations,
        history_z=np.array(zs), history_cost=np.array(Hs), gradient=state.gradient,
        seconds=time.perf_counter() - start, z0=check_grasp(z0, "z0")[0][0])


# --- cross-checks --------------------------------------------------------------------------

def optimize_with_drake(scene, z0=None, solver: str = "auto", num_samples: int = DEFAULT_NUM_SAMPLES,
                        lam: float = DEFAULT_LAMBDA):
    """Minimizes the same ``H`` with Drake's ``MathematicalProgram`` (SNOPT, else IPOPT).

    The cost enters as a Python function with the analytic gradient (AutoDiffXd);
    an infeasible trial point reads as a large cost with zero slope, which a line
    search rejects. Returns ``(z, H, solver_name, success)``.
    """
    from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue
    from pydrake.solvers import IpoptSolver, MathematicalProgram, SnoptSolver

    problem = GraspProblem(scene, num_samples, lam)
    z0 = np.asarray(scene.z0 if z0 is None else z0, dtype=float)
    big = 1e6

    def cost(zv):
        if zv.dtype == float:
            H = problem.cost(project(zv))
            return H if np.isfinite(H) else big
        value = project(ExtractValue(zv).ravel())
        dz = ExtractGradient(zv)
        H, g = problem.cost_and_gradient(value)
        if not np.isfinite(H):
            return AutoDiffXd(big, np.zeros(dz.shape[1]))
        return AutoDiffXd(H, g @ dz)

    prog = MathematicalProgram()
    zvar = prog.NewContinuousVariables(2, "z")
    prog.AddBoundingBoxConstraint(Z_LOWER, Z_UPPER, zvar)
    prog.AddCost(cost, vars=zvar)
    prog.SetInitialGuess(zvar, z0)
    candidates = {"snopt": SnoptSolver(), "ipopt": IpoptSolver()}
    if solver == "auto":
        chosen = next((s for s in candidates.values() if s.available() and s.enabled()), None)
    else:
        if solver not in candidates:
            raise ValueError(f"solver must be 'auto', 'snopt' or 'ipopt'; got {solver!r}")
        chosen = candidates[solver]
    if chosen is None or not chosen.available():
        raise RuntimeError("neither SNOPT nor IPOPT is available in this Drake build")
    result = chosen.Solve(prog)
    z = result.GetSolution(zvar)
    return z, problem.cost(project(z)), chosen.solver_id().name(), result.is_success()


def grid_search(scene, n_points: int = 41, alpha_points: int = 41,
                num_samples: int = DEFAULT_NUM_SAMPLES, lam: float = DEFAULT_LAMBDA,
                limits: psm.JointLimits = psm.PAPER):
    """Exhaustive evaluation of ``H`` on a uniform grid of the box (the offline baseline), with
    the joint limits ``limits`` (default Table II).

    Returns ``(best_z, best_H, grid_n, grid_alpha, H_grid)``; infeasible points are +inf.
    """
    for name, v in (("n_points", n_points), ("alpha_points", alpha_points)):
        if not isinstance(v, (int, np.integer)) or v < 2:
            raise ValueError(f"{name} must be an integer >= 2; got {v!r}")
    problem = GraspProblem(scene, num_samples, lam, limits)
    ns = np.linspace(Z_LOWER[0], Z_UPPER[0], n_points)
    alphas = np.linspace(Z_LOWER[1], Z_UPPER[1], alpha_points)
    H = np.array([[problem.cost([n, a]) for a in alphas] for n in ns])
    k = np.unravel_index(np.argmin(H), H.shape)
    return np.array([ns[k[0]], alphas[k[1]]]), float(H[k]), ns, alphas, H


# --- reachability before the reach -------------------------------------------------------

#: The coarse scan of :func:`reachability`: ``n`` × ``α`` points, uniform over eq. 12's box.
REACHABILITY_SCAN = (11, 13)


@dataclass
class Reachability:
    """Whether any grasp of the needle is feasible for the stitch (:func:`reachability`).

    Attributes:
      feasible: a feasible grasp was found (the optimizer's start, or a scan point).
      z: that grasp (None if none).
      evaluated: grasps evaluated; scan: the scan's ``(n points, α points)``.
      detail: one line: what was tried and, when nothing is feasible, why (the start's reason).
      seconds: wall time.
    """

    feasible: bool
    z: np.ndarray | None
    evaluated: int
    scan: tuple
    detail: str
    seconds: float

    def to_dict(self) -> dict:
        return {"feasible": self.feasible, "z": None if self.z is None else self.z.tolist(),
                "evaluated": self.evaluated, "scan": list(self.scan), "detail": self.detail, "seconds": self.seconds}


def _needle_pose_reason(X_0T: np.ndarray, limits: psm.JointLimits) -> str:
    """Why the tool-tip pose ``X_0T`` (RCM frame) of a grasp of the needle where it lies (from
    ``scene.needle_pose``) is out of the PSM's reach ('' when it is reachable inside the limits)."""
    sol = psm.inverse_kinematics_with_status(X_0T)
    if not sol.reachable[0]:
        return f"no IK for the grasp where the needle lies ({sol.reason[0]})"
    q = sol.q[0]
    for k in (0, -1, 1):  # the roll's 2π-equivalents
        c = q.copy()
        c[3] += 2.0 * np.pi * k
        if psm.within_limits(c, limits=limits):
            return ""
    j = int(np.flatnonzero(~((q > limits.lower) & (q < limits.upper)))[0])
    return f"the grasp where the needle lies needs joint {j + 1} outside its range"


def reachability(scene, z0=None, num_samples: int = DEFAULT_NUM_SAMPLES, lam: float = DEFAULT_LAMBDA,
                 limits: psm.JointLimits = psm.PAPER, scan: tuple = REACHABILITY_SCAN,
                 problem: GraspProblem | None = None) -> Reachability:
    """Is any grasp on the needle's manifold feasible for the stitch? Checked before the reach.

    A grasp ``z`` is feasible when ``H(z)`` is finite (the PSM holds it along the whole
    stitch, every sample reachable and strictly inside ``limits``) and, when the scene
    places the needle away from the stitch's start (``scene.needle_pose``), the PSM can
    take it where the needle lies (IK inside the limits). The optimizer's start ``z0``
    (default ``scene.z0``) is tried first; if it is infeasible, a coarse ``scan`` =
    ``(n points, α points)`` of eq. 12's box (default :data:`REACHABILITY_SCAN`, 143
    grasps: a few tens of ms), first feasible point wins. Pure: no simulation.
    """
    start = time.perf_counter()
    problem = problem or GraspProblem(scene, num_samples, lam, limits)
    z0 = check_grasp(np.asarray(scene.z0 if z0 is None else z0, dtype=float), "z0")[0][0]
    away = scene.needle_pose is not None

    def why_not(z) -> str:  # (evaluate includes the grasp where the needle lies, for a scene that places it)
        ev = problem.evaluate(z, gradient=False)
        return "" if np.isfinite(ev.cost) else (ev.reason or "infeasible")

    first = why_not(z0)
    n_points, alpha_points = (int(scan[0]), int(scan[1]))
    if not first:
        return Reachability(True, z0, 1, (n_points, alpha_points), f"the optimizer's start z0 = "
                            f"[{z0[0]:.3f}, {z0[1]:.3f}] is feasible", time.perf_counter() - start)
    count = 1
    for n in np.linspace(Z_LOWER[0], Z_UPPER[0], n_points):
        for a in np.linspace(Z_LOWER[1], Z_UPPER[1], alpha_points):
            count += 1
            z = np.array([n, a])
            if not why_not(z):
                return Reachability(True, z, count, (n_points, alpha_points),
                                    f"the optimizer's start z0 is infeasible ({first}); the scan found "
                                    f"z = [{n:.3f}, {a:.3f}]", time.perf_counter() - start)
    detail = (f"no feasible grasp found on the needle: the optimizer's start z0 = [{z0[0]:.3f}, {z0[1]:.3f}] is "
              f"infeasible ({first}) and so is every grasp of a {n_points} x {alpha_points} scan of the grasp "
              f"manifold (n in [{Z_LOWER[0]:g}, {Z_UPPER[0]:g}], alpha in [{Z_LOWER[1]:.4g}, {Z_UPPER[1]:.4g}] rad)"
              f" within the {limits.name} joint limits" + (" and the needle's pose" if away else ""))
    return Reachability(False, None, count, (n_points, alpha_points), detail, time.perf_counter() - start)


__all__ = [
    "reachability", "Reachability", "REACHABILITY_SCAN",
    "GraspProblem", "GraspEvaluation", "cost_and_gradient", "optimize", "OptimizationResult",
    "DescentSettings", "DescentState", "descent_start", "descent_iterate", "optimize_with_drake",
    "grid_search", "joint_limit_cost", "project", "projected_gradient_norm",
    "DEFAULT_NUM_SAMPLES", "DEFAULT_LAMBDA",
]
