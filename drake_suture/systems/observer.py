"""Generalized-momentum observer of the operator's wrench on the MTM (cf. the paper's ref. [24]).

With ``p = M(q) q̇`` the MTM's generalized momentum, the dynamics of eq. (19) give,
for any factorization of the Coriolis terms,

    ṗ = u + τ_g(q) + ∂T/∂q − B q̇ + τ_ext,     ∂T/∂q = Ṁ q̇ − C(q, q̇) q̇,

(``T = ½ q̇ᵀ M q̇``, ``τ_g`` Drake's gravity generalized force, ``u`` the commanded
joint torques). The observer integrates the model side and compares it with the
measured momentum::

    r(t) = K_o (p(t) − p(0) − ∫₀ᵗ (u + τ_g + ∂T/∂q − B q̇ + r) ds)

so ``ṙ = K_o (τ_ext − r)``: the residual ``r`` is ``τ_ext`` seen through a first-order
filter of time constant ``1/K_o``, needing joint positions, velocities and the
commanded torques only (no acceleration, no force sensor). The wrench estimate is
the least-squares solution of ``J_mᵀ ŵ = r`` (exact when the hand is the only
external load). ``Ṁ q̇`` is a central difference of ``M`` along ``q̇`` (two mass
matrices), ``C q̇`` the bias term — of the arm's compiled chain model
(:class:`~drake_suture.kinematics.serial_chain.SerialChain`, the update one compiled call:
:func:`~drake_suture.systems.impedance_law.observer_step`), or of the plant itself
(``CalcMassMatrix``, ``CalcBiasTerm``) for an arm that is not a revolute chain.

Discrete form (period ``h``, default the plant's 1 ms): at sample k,
``r_k = K_o (p_k − I_k)``, ``I_{k+1} = I_k + h (u_k + τ_g,k + ∂T/∂q_k − B q̇_k + r_k)``,
``I_0 = p_0``; the residual converges geometrically with ratio ``1 − K_o h``
(stable for ``0 < K_o h < 2``; the default ``K_o = 200 /s`` gives a 5 ms time
constant). On a 1 ms discrete plant, run it at the plant's period so that the
torque read at ``t_k`` is the one the plant applies over ``[t_k, t_k + h]``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import LeafSystem

from drake_suture._checks import finite_array
from drake_suture.systems.arguments import positive_period, require_finalized
from drake_suture.kinematics.spatial import paper_jacobian_from_drake
from drake_suture.systems.scratch import DeclarePlantScratch
from drake_suture.kinematics.serial_chain import serial_chain_or_none
from drake_suture.systems import impedance_law
from drake_suture.systems.mtm_impedance import arm_model, whole_plant


class ForceObserver(LeafSystem):
    """Estimates the hand's wrench on the MTM handle from joint data and commanded torques.

    Args:
      plant: finalized MultibodyPlant holding the MTM (only the MTM's state is set in
        this system's scratch context).
      mtm_instance: the MTM's model instance.
      gain: observer gain K_o [1/s] (``0 < gain·period < 2``).
      period: update period [s] (default 0.001).
      handle_frame: frame the wrench is estimated at.

    Ports:
      inputs ``mtm_state`` (14), ``mtm_torque`` (7, the actuation applied to the MTM);
      outputs ``human_wrench_estimate`` (6, world ``[f; τ]`` at the handle, the wrench
      the hand applies), ``external_torque_estimate`` (7, the residual r).
    """

    def __init__(self, plant: MultibodyPlant, mtm_instance: ModelInstanceIndex, gain: float = 200.0,
                 period: float = 0.001, handle_frame: str = "handle"):
        super().__init__()
        self.set_name("force_observer")
        require_finalized(plant, "ForceObserver")
        period = positive_period(period)
        gain = float(finite_array(gain, "gain"))
        if not 0 < gain * period < 2:
            raise ValueError(
                f"gain must satisfy 0 < gain*period < 2 (a stable discrete observer); got gain={gain:g} 1/s, "
                f"period={period:g} s, so gain must lie in (0, {2 / period:g})")
        self._plant = plant
        self._instance = mtm_instance
        self._nq, self._nv, self._S, self._v_idx, self._frame, self._B = arm_model(plant, mtm_instance, handle_frame)
        self._mtm_only = whole_plant(plant, self._v_idx)  # (the controllers' model: the MTM alone)
        # the arm's model compiled (None if the instance is not a serial revolute chain: the plant's calls)
        self._chain = serial_chain_or_none(plant, mtm_instance, handle_frame)
        if self._chain is not None:
            impedance_law.warm_up()  # (loaded from the cache now, at build, not in the loop's first step)
        self._gain = gain
        self._period = period
        self._scratch = DeclarePlantScratch(self, plant)  # per-Context plant Context

        self._state_in = self.DeclareVectorInputPort("mtm_state", self._nq + self._nv)
        self._torque_in = self.DeclareVectorInputPort("mtm_torque", self._S.shape[0])
        self._integral = self.DeclareDiscreteState(self._nv)
        self._residual = self.DeclareDiscreteState(self._nv)
        self._wrench = self.DeclareDiscreteState(6)
        self.DeclareStateOutputPort("human_wrench_estimate", self._wrench)
        self.DeclareStateOutputPort("external_torque_estimate", self._residual)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    @property
    def gain(self) -> float:
        return self._gain

    def _mass(self, ctx, q):
        if self._chain is not None:
            return self._chain.mass_matrix(q)
        self._plant.SetPositions(ctx, self._instance, q)
        M = self._plant.CalcMassMatrix(ctx)
        return M if self._mtm_only else M[np.ix_(self._v_idx, self._v_idx)]

    def momentum_terms(self, q, v, plant_context=None):
        """(p, τ_g, ∂T/∂q, J) at (q, v): momentum, gravity, kinetic-energy gradient, handle Jacobian.

        Evaluated by the arm's compiled model (:class:`~drake_suture.kinematics.serial_chain.SerialChain`)
        when it is a serial revolute chain, else by the plant in ``plant_context`` (the system's
        per-Context scratch in a simulation; None, a fresh one).
        """
        plant, idx = self._plant, self._v_idx
        ctx = plant.CreateDefaultContext() if plant_context is None else plant_context
        speed = float(np.max(np.abs(v)))
        if speed > 0:
            eps = 1e-6 / max(speed, 1.0)
            Mdot_v = (self._mass(ctx, q + eps * v) - self._mass(ctx, q - eps * v)) @ v / (2 * eps)
        else:
            Mdot_v = np.zeros(self._nv)
        if self._chain is not None:
            _, J, _, M, Cv, tau_g = self._chain.terms(q, v)
            return M @ v, tau_g, Mdot_v - Cv, J
        plant.SetPositions(ctx, self._instance, q)
        plant.SetVelocities(ctx, self._instance, v)
        M = plant.CalcMassMatrix(ctx)
        Cv = plant.CalcBiasTerm(ctx)
        tau_g = plant.CalcGravityGeneralizedForces(ctx)
        J = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, self._frame, np.zeros(3), plant.world_frame(), plant.world_frame()))
        if not self._mtm_only:
            M, Cv, tau_g, J = M[np.ix_(idx, idx)], Cv[idx], tau_g[idx], J[:, idx]
        return M @ v, tau_g, Mdot_v - Cv, J

    def _split(self, context):
        x = self._state_in.Eval(context)
        return x[: self._nq], x[self._nq:]

    def _initialize(self, context, discrete_state):
        q, v = self._split(context)
        p, _, _, _ = self.momentum_terms(q, v, self._scratch(context))
        discrete_state.set_value(self._integral, p)
        discrete_state.set_value(self._residual, np.zeros(self._nv))
        discrete_state.set_value(self._wrench, np.zeros(6))

    def _update(self, context, discrete_state):
        q, v = self._split(context)
        u = self._S.T @ self._torque_in.Eval(context)  # actuation → generalized forces
        I = context.get_discrete_state(self._integral).get_value()
        compiled = None
        if self._chain is not None and math.isfinite(q.sum() + v.sum() + u.sum() + I.sum()):
            # the same update, compiled (a NaN: the Python path carries it)
            try:
                compiled = impedance_law.observer_step(np.array(q, dtype=float), np.array(v, dtype=float), u,
                                                       np.array(I, dtype=float), self._B, self._gain,
                                                       self._period, self._chain.parameters)
            except np.linalg.LinAlgError:  # (a value the compiled solves refuse: the Python path)
                compiled = None
        if compiled is not None:
            I_next, r, w_hat = compiled
            discrete_state.set_value(self._integral, I_next)
            discrete_state.set_value(self._residual, r)
            discrete_state.set_value(self._wrench, w_hat)
            return
        p, tau_g, dT_dq, J = self.momentum_terms(q, v, self._scratch(context))
        r = self._gain * (p - I)
        I_next = I + self._period * (u + tau_g + dT_dq - self._B * v + r)
        w_hat, *_ = np.linalg.lstsq(J.T, r, rcond=None)
        discrete_state.set_value(self._integral, I_next)
        discrete_state.set_value(self._residual, r)
        discrete_state.set_value(self._wrench, w_hat)


__all__ = ["ForceObserver"]
