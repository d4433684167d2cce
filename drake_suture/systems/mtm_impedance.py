"""Cartesian impedance control of the 7-DoF MTM (eqs. 20–22).

Conventions.

- ``w_h`` is the wrench **the hand applies to the MTM handle**, world frame,
  ``[f; τ]`` at the handle frame origin; the plant feels it as ``J_mᵀ w_h``.
- Pose coordinates ("analytic" coordinates of eq. 21). The handle pose is
  ``x = [p; r]`` with ``p`` the handle origin in the world and ``r`` the rotation
  vector of ``R R_dᵀ`` (world frame): exponential coordinates of the handle's
  orientation in a chart centred on the desired orientation ``R_d``. The error is
  ``x̃ = x_d − x = [p_d − p; −log(R R_dᵀ)] = [p_d − p; log(R_d Rᵀ)]`` — the
  rotational part is the axis·angle that turns the handle onto the target, in
  the world frame. ``ẋ_d = ẍ_d = 0`` (Table I), so the chart's centre is constant
  between target changes.
- Analytic Jacobian: ``ṙ = J_l(r)⁻¹ ω`` (``J_l`` the left Jacobian of SO(3),
  :func:`drake_suture.kinematics.spatial.so3_left_jacobian`), so ``ẋ = J_A q̇`` with
  ``J_A = T(r) J``, ``T = blockdiag(I, J_l(r)⁻¹)`` and ``J = J_m`` the geometric
  Jacobian ``[v; ω]`` of the handle. ``J̇_A q̇ = T J̇ q̇ + Ṫ J q̇``, the second term
  from :func:`~drake_suture.kinematics.spatial.so3_left_jacobian_inverse_rate`. The wrench in
  these coordinates is ``w_h,A = T⁻ᵀ w_h = [f; J_l(r)ᵀ τ]`` (same power).

The law (eqs. 20–21, with the joint damping B of eq. 19 compensated)::

    u = (M + h B) v + C q̇ + B q̇ − τ_g(q) − Jᵀ w_h
    v = J_A# (M_d⁻¹ (K_p x̃ + K_d x̃̇ + w_h,A) − J̇_A q̇) + N (K_n (q_posture − q) − D_n q̇)

``τ_g`` is Drake's gravity generalized force (``= −g(q)`` of eq. 19). ``J_A#`` is
the inertia-weighted (dynamically consistent) right inverse
``M⁻¹ J_Aᵀ (J_A M⁻¹ J_Aᵀ)⁻¹`` and ``N = I − J_A# J_A`` its null-space projector:
the task closes as ``M_d ẍ = K_p x̃ + K_d x̃̇ + w_h,A``, i.e. with the handle's
displacement ``δ = x − x_d = −x̃``::

    M_d δ̈ + K_d δ̇ + K_p δ = w_h,A        (eq. 22, with the paper's w_h = −ours)

and a constant push settles at ``δ = K_p⁻¹ w_h``. ``h`` is the time step of the
*simulated* plant (``plant_time_step``; 0 on a continuous plant): Drake's discrete
plant applies the joint damping implicitly, at the step's end velocity
``q̇ + h q̈``, so a torque ``M v + B q̇ + …`` is realized as the acceleration
``(M + h B)⁻¹ M v``, short of ``v`` by ``h B`` relative to ``M``. On the light
wrist (``M`` ≈ 4·10⁻⁴ kg·m² with the rotors, ``B`` up to 4.8·10⁻³ N·m·s/rad) the
wrist joints then fall short of the counter-rotation that keeps the handle's
orientation while the arm translates, which the explicit ``B q̇`` term does not
cancel; with Table I's rotational impedance a 0.02 N·m step moves the handle only
0.2 mrad, so the shortfall reads 28 % of the rotation on a 1.8 N + 0.02 N·m step
with ``M`` alone (2.9 % with ``M + h B``, the identified damping of the model
writer; 1.2 % with the hold compensation of :class:`MtmImpedanceController`). The
controller's model plant is continuous, so ``h`` is passed explicitly by whoever builds it.
The null-space term damps the 7th DoF's self-motion (rate ``D_n``; without it the
compensated arm's self-motion is a free, undamped mass and drifts) and optionally pulls it
toward a posture.

The command is recomputed every ``period`` (5 ms, Table I) and held in discrete
state; torques are clipped joint by joint to the actuators' effort limits read
from the plant (the dVRK's maximum efforts,
:data:`drake_suture.kinematics.psm.DVRK_EFFORT_LIMITS` — the same clamp the plant
applies), with a per-joint flag and the pre-clip demand as outputs.
``rendered_wrench`` is the guidance wrench the operator feels,
``T(r)ᵀ (K_p x̃ + K_d x̃̇)`` — the impedance force of eq. 22 as a physical world
wrench ``[f; τ]`` at the handle (with isotropic rotational stiffness, as in
Table I, its static part is exactly ``K_p x̃``, since ``J_l(r)⁻ᵀ r = r``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import LeafSystem

from drake_suture._checks import finite_array
from drake_suture.systems.arguments import optional_instance, positive_period, require_finalized
from drake_suture.kinematics.spatial import (load_solver, 
    _exp_coefficients, _inverse_coefficients_one, paper_from_drake, paper_jacobian_from_drake, pose12,
    rotation_error9, so3_series9, solve,
)
from drake_suture.kinematics.serial_chain import serial_chain_or_none
from drake_suture.systems import impedance_law
from drake_suture.systems.gravity import instance_actuation_selector, instance_velocity_indices
from drake_suture.systems.scratch import DeclarePlantScratch
from drake_suture.systems.mapping import MTM_HOME
from drake_suture.scenario.config import WrenchLimits

#: Table I of the paper.
TABLE_I_INERTIA = 1.5
TABLE_I_STIFFNESS = 100.0
TABLE_I_DAMPING = 20.0


def _diagonal(value, name: str) -> np.ndarray:
    arr = finite_array(value, name)
    if arr.shape == ():
        arr = np.full(6, float(arr))
    if arr.shape != (6,):
        raise ValueError(
            f"{name} must be a scalar or the 6 diagonal entries of a diagonal matrix; got shape {arr.shape}")
    if np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 (a positive-definite diagonal matrix); got {arr}")
    return arr.astype(float)


@dataclass(frozen=True, eq=False)
class ImpedanceGains:
    """Diagonal impedance of eq. (22) and the null-space damping.

    Attributes:
      M_d: desired apparent inertia, diagonal (6,) or scalar [kg; kg·m²] (Table I: 1.5).
      K_p: stiffness (6,) or scalar [N/m; N·m/rad] (Table I: 100).
      K_d: damping (6,) or scalar [N·s/m; N·m·s/rad] (Table I: 20).
      null_space_damping: D_n, decay rate of the self-motion [1/s], >= 0.
      null_space_stiffness: K_n, pull of the self-motion toward the posture [1/s²], >= 0.
    """

    M_d: np.ndarray = TABLE_I_INERTIA
    K_p: np.ndarray = TABLE_I_STIFFNESS
    K_d: np.ndarray = TABLE_I_DAMPING
    null_space_damping: float = 20.0
    null_space_stiffness: float = 0.0

    def __post_init__(self):
        for name in ("M_d", "K_p", "K_d"):
            object.__setattr__(self, name, _diagonal(getattr(self, name), name))
        for name in ("null_space_damping", "null_space_stiffness"):
            x = float(finite_array(getattr(self, name), name))
            if x < 0:
                raise ValueError(f"{name} must be >= 0; got {x}")
            object.__setattr__(self, name, x)


class MtmImpedanceController(LeafSystem):
    """The MTM's impedance controller (eqs. 20–21), a 5 ms sampled LeafSystem.

    Args:
      plant: a finalized MultibodyPlant holding the MTM (it may hold other arms; only
        the MTM's positions and velocities are set in this system's scratch context).
      mtm_instance: the MTM's model instance.
      gains: :class:`ImpedanceGains` (default Table I).
      period: update period [s] (default 0.005, Table I).
      handle_frame: name of the controlled frame in the MTM instance.
      q_posture: posture for the optional null-space stiffness (default
        :data:`~drake_suture.systems.mapping.MTM_HOME`).
      prediction_horizon: delay compensation [s] (see below); default
        ``(period − plant_time_step) / 2``, 0 disables it.
      limits: optional :class:`WrenchLimits` on the rendered wrench.
      plant_time_step: the time step ``h`` [s] of the simulated plant the torques
        drive (the ``(M + h B)`` term of the law and the default horizon); default
        ``plant.time_step()``, right only when ``plant`` is the simulated plant
        itself: pass it when ``plant`` is a continuous control model. In [0, period].
      hold_compensation: compensate the 5 ms hold (below); default True.

    Delay compensation. With the plant's sampled output ports, the command computed at ``t_k`` is
    computed from the state after the plant's step at ``t_k`` and is held for ``N = period / h`` plant
    steps from that state on. The law is evaluated at the state predicted ``prediction_horizon`` ahead
    with its own commanded acceleration, ``q + v δ + ½ q̈ δ²``, ``v + q̈ δ``; the default
    ``(period − h)/2`` (2 ms at 5 ms / 1 ms) puts the explicit terms at the mean of the steps' start
    states and, with the ``h B`` term, the implicit damping at the mean of their end velocities.
    Measured on the step-response tool (Table I, 1.8 N with 0.02 N·m, before the hold compensation):
    without it the deviation from eq. (22) is 0.9 % in translation and 55 % in rotation; with it
    0.25 % and 2.9 %.

    Hold compensation (``hold_compensation``, default on). A torque held over the hold
    cannot follow the law's torque as it changes within the hold, ``τ*(t_k + s) ≈ τ*_mid + τ̇* (s − T/2)``
    — on the light wrist (``M⁻¹`` ≈ 2400 kg⁻¹m⁻²) mostly its damping ``B q̇`` and the counter-rotation
    that keeps the handle's orientation while the arm translates. Matching the hold's mean acceleration
    leaves the first moment: each hold ends ``(T³/12) M⁻¹ τ̇*`` ahead in position with the right velocity,
    and these add up (the heavy rendered rotation, 1.5 kg·m², does not pull them back). Measured per hold
    against the continuous closed loop: −321 nrad, predicted −316 nrad. Two terms remove it:

    1. The rate ``τ̇*`` is taken from the law at both ends of the hold (the predicted state) and kept in
       discrete state. The command adds ``−(T/12)(τ̇*_k − τ̇*_{k−1})``, so the joints carry the velocity
       offset ``−(T²/12) M⁻¹ τ̇*`` that cancels each hold's first moment, and the impedance's velocity
       feedback (``x̃̇``, the null-space damping) is evaluated at ``q̇`` less that offset, so the law
       does not damp the offset away (``velocity_offset`` of :meth:`compute`).
    2. The hold's mean acceleration from the plant's own discrete response: the velocity after the
       ``N`` steps of the discrete plant (implicit damping, the rest explicit,
       :meth:`_discrete_hold`) under the command is compared with the continuous law's,
       ``q̇ + T q̈*(mid-hold)`` plus the offset change of 1., and the command corrected by
       ``(M + h B)/T`` times the difference (skipped on a continuous plant, ``h = 0``).

    Measured by ``python benchmarks/step_sweep.py`` at 5 ms (3 N with 0.02–0.05 N·m, 36
    axis-aligned and 32 random direction pairs, steps the motors can render): worst rotation 5.76 % without them,
    2.32 % with both, translation 0.26 % -> 0.13 %; see
    :mod:`drake_suture.haptics`. Off, the controller is the single-sample law above.

    Ports:
      inputs ``mtm_state`` (14: q, q̇), ``handle_pose_desired`` (abstract RigidTransform,
      world), ``human_wrench`` (6, world ``[f; τ]`` at the handle, applied by the hand),
      optional ``operator_present`` (1: while it reads 0 the command is the gravity compensation
      alone and ``rendered_wrench`` is zero, from the next 5 ms update on; unconnected: present);
      outputs ``mtm_torque`` (7, actuation, held, within the effort limits),
      ``rendered_wrench`` (6), ``torque_saturated`` (7, 1.0 where the effort limit
      clipped the joint), ``mtm_torque_demand`` (7, the torque the law asked for,
      before the clip), ``input_fault`` (1).
    """

    def __init__(self, plant: MultibodyPlant, mtm_instance: ModelInstanceIndex, gains: ImpedanceGains | None = None,
                 period: float = 0.005, handle_frame: str = "handle", q_posture=None,
                 prediction_horizon: float | None = None, limits: "WrenchLimits | None" = None,
                 plant_time_step: float | None = None, hold_compensation: bool = True):
        super().__init__()
        load_solver()  # (the LAPACK solve of the loop, imported now rather than in it)
        self._limits = optional_instance(limits, WrenchLimits, "limits")
        self.set_name("mtm_impedance")
        require_finalized(plant, "MtmImpedanceController")
        self._gains = gains if gains is not None else ImpedanceGains()
        if not isinstance(self._gains, ImpedanceGains):
            raise ValueError(f"gains must be an ImpedanceGains; got {type(gains).__name__}")
        period = positive_period(period)
        self._plant = plant
        self._instance = mtm_instance
        self._nq, self._nv, self._S, self._v_idx, self._frame, self._B = arm_model(plant, mtm_instance, handle_frame)
        self._world = plant.world_frame()
        self._effort_u = actuator_effort_limits(plant, mtm_instance)  # actuation order
        if q_posture is None:
            q_posture = MTM_HOME
        self._q_posture = finite_array(q_posture, "q_posture")
        if self._q_posture.shape != (self._nq,):
            raise ValueError(f"q_posture must have shape ({self._nq},); got {self._q_posture.shape}")
        self._scratch = DeclarePlantScratch(self, plant)  # per-Context plant Context
        # the plant's velocities are the MTM's alone (its own control plant): no selection needed
        self._mtm_only = whole_plant(plant, self._v_idx)
        # the arm's model compiled (None if the instance is not a serial revolute chain: the plant's calls)
        self._chain = serial_chain_or_none(plant, mtm_instance, handle_frame)
        if self._chain is not None:
            impedance_law.warm_up()  # (loaded from the cache now, at build, not in the loop's first step)
        self._origin = np.zeros(3)
        self._period = period
        self._gain_lists = tuple(getattr(self._gains, name).tolist() for name in ("K_p", "K_d", "M_d"))
        self._gain_array = np.concatenate([self._gains.K_p, self._gains.K_d, self._gains.M_d,
                                           [self._gains.null_space_stiffness, self._gains.null_space_damping]])
        self._limit_array = _limit_array(self._limits)
        self._zeros = np.zeros(self._nv)
        self._S_c = np.ascontiguousarray(self._S, dtype=float)  # (the compiled update's argument)
        self._eye6 = np.eye(6)
        if plant_time_step is None:
            plant_time_step = plant.time_step()
        self._h = float(finite_array(plant_time_step, "plant_time_step"))
        if not 0.0 <= self._h <= period:
            raise ValueError(f"plant_time_step must lie in [0, period = {period:g}] s; got {self._h:g}")
        if prediction_horizon is None:
            prediction_horizon = max(0.0, 0.5 * (period - self._h))
        self._horizon = float(finite_array(prediction_horizon, "prediction_horizon"))
        if not 0.0 <= self._horizon <= period:
            raise ValueError(f"prediction_horizon must lie in [0, period = {period:g}] s; got {self._horizon:g}")

        self._hold_compensation = bool(hold_compensation)

        self._state_in = self.DeclareVectorInputPort("mtm_state", self._nq + self._nv)
        self._pose_in = self.DeclareAbstractInputPort("handle_pose_desired", Value(RigidTransform()))
        self._wrench_in = self.DeclareVectorInputPort("human_wrench", 6)
        # Optional: the console's operator-present sensor (1 present; unconnected: present).
        self._present = self.DeclareVectorInputPort("operator_present", 1)
        nu = self._S.shape[0]
        self._u_state = self.DeclareDiscreteState(nu)
        self._w_state = self.DeclareDiscreteState(6)
        self._sat_state = self.DeclareDiscreteState(nu)
        self.DeclareStateOutputPort("mtm_torque", self._u_state)
        self.DeclareStateOutputPort("rendered_wrench", self._w_state)
        self.DeclareStateOutputPort("torque_saturated", self._sat_state)
        # 1 when the last update met a non-finite input and fell back to holding the arm.
        self._fault_state = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("input_fault", self._fault_state)
        self._demand_state = self.DeclareDiscreteState(nu)  # the law's torque before the clip
        self.DeclareStateOutputPort("mtm_torque_demand", self._demand_state)
        # The law torque's rate of change over the last hold (actuation order), for the hold compensation.
        self._rate_state = self.DeclareDiscreteState(nu)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # The first command is computed at initialization, so the plant's first step
        # (which reads the pre-update value) already holds the arm.
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    @property
    def gains(self) -> ImpedanceGains:
        return self._gains

    @property
    def period(self) -> float:
        return self._period

    def _initialize(self, context, discrete_state):
        self._update(context, discrete_state)
        # Before the first hold the arm is taken as at rest under a constant torque (no torque rate yet).
        discrete_state.set_value(self._rate_state, np.zeros(self._S.shape[0]))

    def _update(self, context, discrete_state):
        ctx = self._scratch(context)
        x = np.asarray(self._state_in.Eval(context), dtype=float)
        X_d = self._pose_in.Eval(context).GetAsMatrix4()
        w_h = np.asarray(self._wrench_in.Eval(context), dtype=float)
        w_prev = context.get_discrete_state(self._w_state).get_value()
        q, v = x[: self._nq], x[self._nq:]
        fault = False
        if not np.all(np.isfinite(x)):
            # No trustworthy state: command nothing (the arm's own damping holds it).
            discrete_state.set_value(self._u_state, np.zeros(self._S.shape[0]))
            discrete_state.set_value(self._demand_state, np.zeros(self._S.shape[0]))
            discrete_state.set_value(self._sat_state, np.zeros(self._S.shape[0]))
            discrete_state.set_value(self._w_state, np.zeros(6))
            discrete_state.set_value(self._fault_state, [1.0])
            discrete_state.set_value(self._rate_state, np.zeros(self._S.shape[0]))
            return
        if self._present.HasValue(context) and self._present.Eval(context)[0] < 0.5:
            # Nobody at the console: the MTM is only gravity compensated, its joints' own damping
            # acting — no rendered wrench, no shaped inertia, no compensation of the hand.
            u, sat = self.saturate(self._S @ -self.kinematics(q, v, plant_context=ctx)[5])
            for group, value in ((self._u_state, u), (self._demand_state, u), (self._sat_state, sat.astype(float)),
                                 (self._w_state, np.zeros(6)), (self._fault_state, [0.0]),
                                 (self._rate_state, np.zeros(self._S.shape[0]))):
                discrete_state.set_value(group, value)
            return
        if not np.all(np.isfinite(X_d)):  # no valid target: no spring force
            X_d = self.kinematics(q, v, plant_context=ctx)[0]
            fault = True
        if not np.all(np.isfinite(w_h)):
            w_h = np.zeros(6)
            fault = True
        T = self._period
        start = None
        rate_prev = np.asarray(context.get_discrete_state(self._rate_state).get_value(), dtype=float)
        status = 1
        if self._chain is not None:  # the same update, compiled
            try:
                status, demand, w_r, rate = impedance_law.update(
                    np.array(q, dtype=float), np.array(v, dtype=float), np.ascontiguousarray(X_d, dtype=float),
                    np.array(w_h, dtype=float), np.array(w_prev, dtype=float), np.array(rate_prev, dtype=float),
                    self._chain.parameters, self._gain_array, self._q_posture, self._B, self._h, self._limit_array,
                    self._period, self._S_c, self._horizon, self._hold_compensation)
            except np.linalg.LinAlgError:  # (a value the compiled solves refuse: the Python path below)
                status = 1
            if status == 0:
                self._store(discrete_state, demand, w_r, rate, fault)
                return
        offset = None
        if self._hold_compensation:
            # The velocity offset the previous holds left on purpose (see "Hold compensation").
            start = self.kinematics(q, v, plant_context=ctx)  # (with forces: the discrete hold's first step too)
            M = start[3]
            offset = -(T * T / 12.0) * solve(M, self._S.T @ rate_prev)
        qdd = None
        if self._horizon > 0 or self._hold_compensation:
            qdd = self.compute(q, v, X_d, w_h, return_acceleration=True, w_prev=w_prev, velocity_offset=offset,
                               plant_context=ctx, kinematics=start)
        q_s, v_s = q, v
        if self._horizon > 0:
            h = self._horizon
            q, v = q + h * v + 0.5 * h * h * qdd, v + h * qdd
        demand, w_r, _ = self.compute(q, v, X_d, w_h, clip=False, w_prev=w_prev, velocity_offset=offset,
                                      plant_context=ctx)
        rate = np.zeros_like(demand)
        if self._hold_compensation:
            # The law's torque along the hold (the state predicted over it, as for the horizon): its rate.
            ends = []
            for s in (self._horizon - 0.5 * T, self._horizon + 0.5 * T):
                ends.append(self.compute(q_s + s * v_s + 0.5 * s * s * qdd, v_s + s * qdd, X_d, w_h, clip=False,
                                         w_prev=w_prev, velocity_offset=offset, plant_context=ctx)[0])
            rate = (ends[1] - ends[0]) / T
            fom = -(T / 12.0) * (rate - rate_prev)
            demand = demand + fom
            n_steps = int(round(T / self._h)) if self._h > 0 else 0
            if n_steps > 0:
                # The hold's mean acceleration from the plant's own discrete response: the velocity after
                # the n_steps implicit-damping steps under this torque, against the continuous law's
                # (its acceleration mid-hold) plus the velocity change the compensation above intends.
                s = 0.5 * T
                a_mid = self.compute(q_s + s * v_s + 0.5 * s * s * qdd, v_s + s * qdd, X_d, w_h,
                                     return_acceleration=True, w_prev=w_prev, velocity_offset=offset, plant_context=ctx)
                Mh = M + self._h * np.diag(self._B)
                target = v_s + T * a_mid + T * solve(Mh, self._S.T @ fom)
                v_end = self._discrete_hold(q_s, v_s, demand, w_h, n_steps, plant_context=ctx, start=start)
                demand = demand + self._S @ (Mh @ (target - v_end)) / T
        self._store(discrete_state, demand, w_r, rate, fault)

    def _store(self, discrete_state, demand, w_r, rate, fault: bool) -> None:
        """The update's result into the discrete state: the clipped torque, the demand, the rendered
        wrench, the torque rate, the flags (a non-finite result: nothing commanded, a fault)."""
        if not (np.all(np.isfinite(demand)) and np.all(np.isfinite(w_r)) and np.all(np.isfinite(rate))):
            demand, w_r, rate, fault = np.zeros_like(demand), np.zeros(6), np.zeros_like(demand), True
        discrete_state.set_value(self._rate_state, rate)
        u, sat = self.saturate(demand)
        discrete_state.set_value(self._u_state, u)
        discrete_state.set_value(self._demand_state, demand)
        discrete_state.set_value(self._w_state, w_r)
        discrete_state.set_value(self._sat_state, sat.astype(float))
        discrete_state.set_value(self._fault_state, [1.0 if fault else 0.0])

    def _discrete_hold(self, q, v, u, w_h, n_steps: int, plant_context=None, start=None) -> np.ndarray:
        """The MTM's velocity after ``n_steps`` steps of the discrete plant under the held actuation ``u``.

        The step of Drake's discrete plant for this arm: joint damping implicit, the rest explicit,
        ``(M + h B) v⁺ = M v + h (Sᵀu − C v + τ_g + Jᵀ w_h)``, ``q⁺ = q + h v⁺``. ``start``: the
        :meth:`kinematics` (with forces) at ``(q, v)`` when already computed (the first step's terms).
        """
        tau = self._S.T @ u
        if self._chain is not None:
            try:
                return impedance_law.discrete_hold(
                    np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float),
                    np.ascontiguousarray(tau, dtype=float), np.ascontiguousarray(w_h, dtype=float), n_steps,
                    self._chain.parameters, self._B, self._h)
            except np.linalg.LinAlgError:  # (a value the compiled solves refuse: the loop below)
                pass
        plant, idx = self._plant, self._v_idx
        ctx = plant.CreateDefaultContext() if plant_context is None else plant_context
        h, Bd = self._h, np.diag(self._B)
        for step in range(n_steps):
            if step == 0 and start is not None:
                _, J, _, M, Cv, tau_g = start
            elif self._chain is not None:
                _, J, _, M, Cv, tau_g = self._chain.terms(q, v)
            else:
                plant.SetPositionsAndVelocities(ctx, self._instance, np.concatenate([q, v]))
                M, Cv = plant.CalcMassMatrix(ctx), plant.CalcBiasTerm(ctx)
                tau_g = plant.CalcGravityGeneralizedForces(ctx)
                J = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(
                    ctx, JacobianWrtVariable.kV, self._frame, self._origin, self._world, self._world))
                if not self._mtm_only:
                    M, Cv, tau_g, J = M[np.ix_(idx, idx)], Cv[idx], tau_g[idx], J[:, idx]
            v = solve(M + h * Bd, M @ v + h * (tau - Cv + tau_g + J.T @ w_h))
            q = q + h * v
        return v

    def kinematics(self, q, v, forces: bool = True, plant_context=None):
        """Handle pose X (4×4), J (6×7 ``[v; ω]``), J̇q̇ (6) and M, Cq̇, τ_g (MTM block) at (q, v).

        With ``forces=False``, Cq̇ and τ_g are not computed (None): the commanded
        acceleration does not need them. Evaluated by the arm's compiled model
        (:class:`~drake_suture.kinematics.serial_chain.SerialChain`) when it is a serial revolute
        chain, else by the plant in ``plant_context`` (the system's per-Context scratch in a
        simulation; None, a fresh one).
        """
        if self._chain is not None:
            return self._chain.terms(q, v, forces)
        plant = self._plant
        ctx = plant.CreateDefaultContext() if plant_context is None else plant_context
        plant.SetPositionsAndVelocities(ctx, self._instance, np.concatenate([q, v]))
        M = plant.CalcMassMatrix(ctx)
        Cv = plant.CalcBiasTerm(ctx) if forces else None
        tau_g = plant.CalcGravityGeneralizedForces(ctx) if forces else None
        J = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, self._frame, self._origin, self._world, self._world))
        Jdv = paper_from_drake(plant.CalcBiasSpatialAcceleration(
            ctx, JacobianWrtVariable.kV, self._frame, self._origin, self._world, self._world).get_coeffs())
        if not self._mtm_only:
            idx = self._v_idx
            M, J = M[np.ix_(idx, idx)], J[:, idx]
            if forces:
                Cv, tau_g = Cv[idx], tau_g[idx]
        X = self._frame.CalcPoseInWorld(ctx).GetAsMatrix4()
        return X, J, Jdv, M, Cv, tau_g

    def compute(self, q, v, X_d, w_h, return_acceleration: bool = False, clip: bool = True, w_prev=None,
                velocity_offset=None, plant_context=None, kinematics=None):
        """The control law at one sample (no delay compensation).

        Args:
          q, v: MTM joint positions / velocities (7,).
          X_d: desired handle pose, (4, 4) world.
          w_h: wrench of the hand on the handle, (6,) world ``[f; τ]``.
          return_acceleration: return only the commanded joint acceleration q̈ (7,).
          clip: clip the torques to the effort limits.
          w_prev: the previously rendered wrench, for the rate limit of ``limits``.
          velocity_offset: a joint-velocity offset (7,) the impedance's velocity feedback does not
            see (the hold compensation's deliberate offset): ``x̃̇`` and the null-space damping use
            ``v − velocity_offset``; the dynamics (``C q̇``, ``B q̇``, ``J̇ q̇``) the true ``v``.
          plant_context: as for :meth:`kinematics`.
          kinematics: :meth:`kinematics` at ``(q, v)`` when already computed (with forces, unless
            ``return_acceleration``).
        Returns:
          (actuation u (7,), rendered wrench (6,), saturated mask (7,)), actuation order.
        """
        g = self._gains
        q, v, w_h = np.asarray(q, float), np.asarray(v, float), np.asarray(w_h, float)
        status = 1
        if self._chain is not None:
            prev = self._zeros[:6] if w_prev is None else np.array(w_prev, dtype=float)
            try:
                status, qdd, u_v, w_r = impedance_law.law(
                    np.ascontiguousarray(q), np.ascontiguousarray(v), np.ascontiguousarray(X_d, dtype=float),
                    np.ascontiguousarray(w_h), prev,
                    self._zeros if velocity_offset is None else np.ascontiguousarray(velocity_offset, dtype=float),
                    self._chain.parameters, self._gain_array, self._q_posture, self._B, self._h, self._limit_array,
                    self._period, bool(return_acceleration))
            except np.linalg.LinAlgError:  # (a value the compiled solves refuse: the Python law below)
                status = 1
            if status == 0:
                if return_acceleration:
                    return qdd
                u = self._S @ u_v
                if not clip:
                    return u, w_r, np.zeros(u.shape, dtype=bool)
                u_clipped, saturated = self.saturate(u)
                return u_clipped, w_r, saturated
        X, J, Jdv, M, Cv, tau_g = kinematics if kinematics is not None else self.kinematics(
            q, v, forces=not return_acceleration, plant_context=plant_context)
        # The SO(3) parts in plain floats (3×3 matrices row by row).
        X12, Xd12 = pose12(X), pose12(X_d)
        r = rotation_error9(X12, Xd12)  # chart coordinate of the handle orientation: log(R R_dᵀ)
        theta = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        beta, gamma = _inverse_coefficients_one(theta)
        _, b, c = _exp_coefficients(theta)
        G = so3_series9(r, 1.0, -0.5, beta)  # J_l(r)⁻¹
        Jl = so3_series9(r, 1.0, b, c)  # J_l(r) = G⁻¹
        V = (J @ v).tolist()
        w = V[3:]
        r_dot = _mat3_vec(G, w)
        v_fb = v if velocity_offset is None else v - velocity_offset  # the velocity the feedback sees
        V_fb = V if velocity_offset is None else (J @ v_fb).tolist()
        r_dot_fb = r_dot if velocity_offset is None else _mat3_vec(G, V_fb[3:])
        x_err = [Xd12[9] - X12[9], Xd12[10] - X12[10], Xd12[11] - X12[11], -r[0], -r[1], -r[2]]
        xdot = V_fb[:3] + r_dot_fb
        J_A = J.copy()
        J_A[3:] = np.array(G).reshape(3, 3) @ J[3:]
        # J̇_A q̇ = T J̇ q̇ + Ṫ J q̇, with Ṫ = d/dt J_l⁻¹ = −½[ṙ] + γ (rᵀṙ) [r]² + β ([ṙ][r] + [r][ṙ])
        Jdv = Jdv.tolist()
        G_dot_w = _inverse_rate_times(r, r_dot, beta, gamma, w)
        Jdv_A = Jdv[:3] + [x + y for x, y in zip(_mat3_vec(G, Jdv[3:]), G_dot_w)]
        w_h_list = w_h.tolist()
        w_A = w_h_list[:3] + _mat3T_vec(Jl, w_h_list[3:])
        K_p, K_d, M_d = self._gain_lists
        impedance = [kp * e - kd * xd for kp, kd, e, xd in zip(K_p, K_d, x_err, xdot)]  # K_p x̃ + K_d x̃̇ (ẋ_d = 0)
        w_r = impedance[:3] + _mat3T_vec(G, impedance[3:])  # the rendered wrench, world [f; τ]
        if self._limits is not None:
            # Bound the rendered wrench and map it back (G⁻ᵀ = J_lᵀ).
            prev = [0.0] * 6 if w_prev is None else np.asarray(w_prev, dtype=float).tolist()
            w_r = self._limits.apply(w_r, prev, self._period)
            impedance = w_r[:3] + _mat3T_vec(Jl, w_r[3:])
        a_task = np.array([(imp + wa) / md - jd for imp, wa, md, jd in zip(impedance, w_A, M_d, Jdv_A)])
        # q̈ = J_A# a_task + N a_null with J_A# = M⁻¹J_Aᵀ Λ⁻¹ (Λ⁻¹ = J_A M⁻¹ J_Aᵀ) and N = I − J_A# J_A,
        # evaluated as a_null + M⁻¹J_Aᵀ Λ (a_task − J_A a_null).
        Minv_JT = solve(M, J_A.T)
        Lambda_inv = J_A @ Minv_JT
        # Tiny Tikhonov term: exact away from singularities, finite at one.
        scale = (Lambda_inv[0, 0] + Lambda_inv[1, 1] + Lambda_inv[2, 2] + Lambda_inv[3, 3] + Lambda_inv[4, 4]
                 + Lambda_inv[5, 5]) / 6.0
        a_null = g.null_space_stiffness * (self._q_posture - q) - g.null_space_damping * v_fb
        qdd = a_null + Minv_JT @ solve(Lambda_inv + 1e-12 * scale * self._eye6, a_task - J_A @ a_null)
        if return_acceleration:
            return qdd
        # (M + h B) q̈: the simulated discrete plant applies the joint damping implicitly (at v + h q̈).
        u_v = M @ qdd + self._h * (self._B * qdd) + Cv + self._B * v - tau_g - J.T @ w_h
        u = self._S @ u_v
        if not clip:
            return u, np.array(w_r), np.zeros(u.shape, dtype=bool)
        u_clipped, saturated = self.saturate(u)
        return u_clipped, np.array(w_r), saturated

    @property
    def effort_limits(self) -> np.ndarray:
        """The actuators' effort limits [N·m] read from the plant, actuation order."""
        return self._effort_u.copy()

    def saturate(self, u) -> tuple[np.ndarray, np.ndarray]:
        """``u`` (actuation order) clipped joint by joint to the effort limits, and the mask of clipped joints.

        The same per-actuator clamp the plant applies to its actuation input (Drake >= 1.51),
        so the torque this controller outputs is the torque the arm receives and the force
        observer's model of it is exact.
        """
        u = np.asarray(u, dtype=float)
        clipped = np.minimum(np.maximum(u, -self._effort_u), self._effort_u)
        return clipped, clipped != u


def _limit_array(limits) -> np.ndarray:
    """The wrench limits as the compiled law reads them: ``[on, force renders, max_force,
    max_force_rate, torque renders, max_torque, max_torque_rate]`` (:meth:`WrenchLimits.parts`)."""
    if limits is None:
        return np.zeros(7)
    return np.array([1.0] + [float(x) for part in limits.parts() for x in part])


def _mat3_vec(A: tuple, x) -> list:
    """``A x`` for a 3×3 matrix given row by row."""
    return [A[0] * x[0] + A[1] * x[1] + A[2] * x[2], A[3] * x[0] + A[4] * x[1] + A[5] * x[2],
            A[6] * x[0] + A[7] * x[1] + A[8] * x[2]]


def _mat3T_vec(A: tuple, x) -> list:
    """``Aᵀ x`` for a 3×3 matrix given row by row."""
    return [A[0] * x[0] + A[3] * x[1] + A[6] * x[2], A[1] * x[0] + A[4] * x[1] + A[7] * x[2],
            A[2] * x[0] + A[5] * x[1] + A[8] * x[2]]


def _inverse_rate_times(r, r_dot, beta: float, gamma: float, w) -> list:
    """``(d/dt J_l(r)⁻¹) w`` (:func:`~drake_suture.kinematics.spatial.so3_left_jacobian_inverse_rate` applied to ``w``),
    ``d/dt J_l⁻¹ = −½[ṙ] + γ (rᵀṙ) [r]² + β ([ṙ][r] + [r][ṙ])``, with ``[a][b] = b aᵀ − (aᵀb) I``."""
    rd = r[0] * r_dot[0] + r[1] * r_dot[1] + r[2] * r_dot[2]
    rw = r[0] * w[0] + r[1] * w[1] + r[2] * w[2]
    dw = r_dot[0] * w[0] + r_dot[1] * w[1] + r_dot[2] * w[2]
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    k = gamma * rd
    out = []
    for i, j, m in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        cross = r_dot[j] * w[m] - r_dot[m] * w[j]  # (ṙ × w)_i
        # [r]² w = r (rᵀw) − |r|² w;  ([ṙ][r] + [r][ṙ]) w = r (ṙᵀw) + ṙ (rᵀw) − 2 (rᵀṙ) w
        out.append(-0.5 * cross + k * (r[i] * rw - rr * w[i]) + beta * (r[i] * dw + r_dot[i] * rw - 2.0 * rd * w[i]))
    return out


def arm_model(plant: MultibodyPlant, instance: ModelInstanceIndex, handle_frame: str) -> tuple:
    """What the MTM's controllers read of the arm ``instance`` once: ``(nq, nv, S, v_idx, frame, B)`` —
    its position and velocity counts, its actuation selector, its velocity indices in the plant,
    the frame ``handle_frame`` and its joint damping (see :func:`joint_damping`)."""
    return (plant.num_positions(instance), plant.num_velocities(instance), instance_actuation_selector(plant, instance),
            instance_velocity_indices(plant, instance), plant.GetFrameByName(handle_frame, instance),
            joint_damping(plant, instance))


def whole_plant(plant: MultibodyPlant, v_idx) -> bool:
    """Whether the velocity indices ``v_idx`` are the plant's whole velocity vector, in order (the
    MTM alone in its plant: its blocks are the plant's arrays, no selection needed)."""
    return bool(np.array_equal(v_idx, np.arange(plant.num_velocities())))


def joint_damping(plant: MultibodyPlant, instance: ModelInstanceIndex) -> np.ndarray:
    """The joints' viscous damping B of eq. (19) (``default_damping``), in the instance's velocity order."""
    B = np.zeros(plant.num_velocities())
    for j in plant.GetJointIndices(instance):
        joint = plant.get_joint(j)
        if joint.num_velocities() > 0:
            B[joint.velocity_start(): joint.velocity_start() + joint.num_velocities()] = joint.default_damping_vector()
    return plant.GetVelocitiesFromArray(instance, B)


def actuator_effort_limits(plant: MultibodyPlant, instance: ModelInstanceIndex) -> np.ndarray:
    """Effort limits [N·m] of the instance's actuators, in its actuation-input order."""
    return np.array([plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices(instance)])


__all__ = ["ImpedanceGains", "MtmImpedanceController", "joint_damping", "actuator_effort_limits"]
