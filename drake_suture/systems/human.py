"""The simulated surgeon: a hand impedance on the MTM handle reaching for its own grasp.

The hand reference pose moves on a minimum-jerk reach from the handle's start pose
to the operator's goal pose (``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵``, ``τ = (t − t_0)/T`` clipped to
[0, 1]; the orientation follows ``exp(s φ) R_0``, ``φ = log(R_goal R_0ᵀ)``, world frame). The
wrench the hand applies to the handle (world, ``[f; τ]`` at the handle origin) is::

    w_h = K_h e + K_i z + D_h ẋ_ref − D_h ẋ + w_tremor,    e = x_ref − x,    ż = e

``e = [p_ref − p; log(R_ref Rᵀ)]``, ``ẋ`` the handle twist ``[v; ω]``. ``K_h, D_h`` are
the hand's stiffness and damping; ``z`` (discrete state, exact update every
``period``) is the operator's persistence: it keeps pushing until its hand is where it
wants it, so the handle settles at the goal whatever the MTM renders (the operator then
feels, and balances, the impedance force ``K_p x̃`` there).

The goal on the needle (:class:`GraspGoal`). The operator chooses a grasp ``z_i = [n, α]`` by
eye and reaches for it on the needle as it sees it (the ``needle_pose`` input: the tracker's
filtered estimate, the picture the surgeon and the guidance share), with its hand's
positioning error ``X_err`` (a fixed offset in the gripper frame F_e): the goal handle pose is
the master–slave map's inverse of ``X_WN · X_ng(z_goal) · X_err``. The compliance
``c ∈ [0, 1]`` is how far the operator yields to the force cues, along the manifold:
while the cue is rendered (the gate's ``guiding`` gain ``σ ∈ [0, 1]``, input ``cue_strength``)
the operator's yield ``ζ`` moves toward ``c`` and its goal toward the grasp the cue points at
(``z_cue``, input ``cue_grasp``: the optimizer's current grasp, where the rendered impedance
pulls)::

    ζ̇ = σ (c − ζ) / τ_y,       z_goal = z_i + ζ (z_cue − z_i)

so with the cue on from ``t_0`` (σ = 1), ``ζ(t) = c (1 − e^{−(t − t_0)/τ_y})``: ``c = 0`` never
moves, ``c = 1`` ends at ``z_cue``, and in between the goal settles at the fraction ``c`` of the
way, on the needle (the grasp box is convex). ``τ_y`` is the operator's ``yield_time``. Without
the cue (no guidance, a faded gate) ``ζ`` and ``z_cue`` hold. While ``stitch_active`` (the jaws
hold the needle) the goal holds too: the reach is over. Without a :class:`GraspGoal` the goal
is the fixed ``target_pose``.

Hand impedance and the gimbal. The MTM's wrist is very light (about 2.2–4.2·10⁻⁴ kg·m²
about the handle, reflected rotors included; the identified link masses
leave it unchanged, the rotors dominate) while eq. (22) renders the guidance's
rotational impedance (Table I at the 0.1 m lever arm: ``M_d = 0.015 kg·m²``,
``K_d = 0.2 N·m·s/rad``, ``K_p = 1 N·m/rad``): the hand's wrench reaches the plant every
1 ms step but is cancelled by the 5 ms controller only at its samples, so in between it
acts on the bare gimbal. A rotational hand damping is stable only while ``D · 5 ms``
stays well below that inertia; the defaults (1 N·m/rad, 0.05 N·m·s/rad) are.

The persistence gain is bounded by the rendered impedance it pushes against: per axis the
hand's PI on the rendered inertia closes the loop
``M_d s³ + (K_d + D_h) s² + (K_p + K_h) s + K_i``, stable (Routh) only while
``K_i < (K_d + D_h)(K_p + K_h) / M_d`` — about 33 N·m/(rad·s) for the rotation above. The rotational default is 8 N·m/(rad·s) (a factor 4 inside, as the
translational 2000 N/(m·s) is inside its bound of 8000 with 1.5 kg, 20 N·s/m, 100 N/m and the
hand's 300 N/m, 10 N·s/m). (At 300, beyond the bound, every guided operator
falls into a growing 3–4 Hz oscillation of the wrist, joint 5, aborted as ``unstable`` in
~0.5–0.9 s.) The translational channel (about 0.37–0.95 kg at
home) takes realistic hand values (300 N/m, 10 N·s/m, 2000 N/(m·s)). (An operator that
counter-pushed the felt wrench directly would feed the rendered damping back onto the bare
gimbal with a one-sample lag: unstable.)

Tremor (optional): a force ``(a/3) Σ_{i=1..3} d_i sin(2π f_i t + φ_i)`` with unit
directions ``d_i``, frequencies ``f_i`` in the tremor band and phases ``φ_i`` drawn
once from ``numpy.random.default_rng(seed)`` at construction: deterministic given
the seed, bounded by the amplitude ``a``.

The console and the gripper. The operator also drives what the dVRK console reads of a
person: ``operator_present`` (1: 1 at the console, 0 within ``operator.absent_spans``, the
console's head sensor) and ``gripper`` (1: the MTM gripper's angle [rad], CRTK
``gripper/measured_js``; :data:`~drake_suture.kinematics.mtm.GRIPPER_OPEN` open,
:data:`~drake_suture.kinematics.mtm.GRIPPER_CLOSED` closed). The hand pinches when its hand is
where it intends: once the reach has begun, the handle has moved faster than
``operator.pinch_speed`` and then slows below it (the hand comes to rest where its own target
and the cues it yields to put it) and, with a :class:`GraspGoal`, the reach is over and the
handle is within :data:`PINCH_REACH` of its goal on the needle, and all of this has held for
:data:`PINCH_DWELL` — checked every 5 ms, at the operator's console only (back from an absence,
the handle must move and slow again); the
pinch closes the gripper at a constant rate over :data:`PINCH_TIME` and holds it closed. A hand
that has let go pinches nothing: its gripper springs open.

The wrench reaches the plant through ``get_applied_spatial_force_input_port()``
(an ExternallyAppliedSpatialForce on the handle's body), not as joint torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_suture._checks import finite_array, number_in
from drake_suture.kinematics.needle import Z_LOWER, Z_UPPER
from drake_suture.systems.arguments import positive_period, require_finalized
from drake_suture.scenario.config import OperatorConfig
from drake_suture.kinematics.mtm import GRIPPER_CLOSED, GRIPPER_OPEN
from drake_suture.kinematics.profiles import minimum_jerk
from drake_suture.systems.scratch import DeclarePlantScratch
from drake_suture.kinematics.spatial import (homogeneous, matmul9, matrix_of_pose12, paper_from_drake, pose12,
                                             rotation_error9, rotation_exp, rotation_exp9, rotation_log)


#: How long the simulated hand's pinch takes to close the gripper from open [s] (a deliberate
#: pinch of the fingers).
PINCH_TIME = 0.1
#: How near its goal on the needle the hand must be to pinch [m] (half the jaws' 2 mm tolerance).
PINCH_REACH = 0.001
#: The period of the hand's pinch decision [s] (the console's 5 ms tick).
PINCH_PERIOD = 0.005
#: How long the hand holds still where it intends before it pinches [s] (a person settles the
#: jaws before closing them; a hand passing slowly through a turning point of a wobble does not
#: pinch).
PINCH_DWELL = 0.1


def present_at(t: float, absent_spans) -> bool:
    """Whether the operator is at the console at time ``t``: outside every ``[start, end)`` span."""
    return not any(a <= t < b for a, b in absent_spans)


def handle_spatial_force(plant: MultibodyPlant, frame, wrench) -> ExternallyAppliedSpatialForce:
    """An ExternallyAppliedSpatialForce applying ``wrench`` (world ``[f; τ]``) at ``frame``'s origin."""
    w = finite_array(wrench, "wrench")
    if w.shape != (6,):
        raise ValueError(f"wrench must be a 6-vector [f; tau]; got shape {w.shape}")
    F = ExternallyAppliedSpatialForce()
    F.body_index = frame.body().index()
    F.p_BoBq_B = frame.GetFixedPoseInBodyFrame().translation()
    F.F_Bq_W = SpatialForce(w[3:], w[:3])
    return F


@dataclass(frozen=True)
class _HandDisturbance:
    """Operator extremes added to the hand's wrench (the fields of a validated
    :class:`~drake_suture.scenario.OperatorConfig`: shove, let_go_time, oscillation).

    Attributes:
      shove: ``(t_start, duration, fx, fy, fz)`` — a constant extra force [N] (world).
      let_go_time: from then on the hand applies nothing (None: it never lets go).
      oscillation: ``(t_start, t_end, amplitude, frequency, ax, ay, az)`` — a push
        ``amplitude·sin(2π f t)`` [N] along the unit direction (ax, ay, az).
    """

    shove: tuple = ()
    let_go_time: float | None = None
    oscillation: tuple = ()

    def force(self, t: float) -> np.ndarray:
        f = np.zeros(3)
        if self.shove and self.shove[0] <= t < self.shove[0] + self.shove[1]:
            f += np.asarray(self.shove[2:], dtype=float)
        if self.oscillation and self.oscillation[0] <= t <= self.oscillation[1]:
            d = np.asarray(self.oscillation[4:], dtype=float)
            f += self.oscillation[2] * np.sin(2 * np.pi * self.oscillation[3] * t) * d / np.linalg.norm(d)
        return f


@dataclass(frozen=True)
class GraspGoal:
    """The operator's grasp on the needle and how it becomes a handle pose (module docstring).

    Attributes:
      intended: ``z_i = [n, α]``, the grasp the operator chooses by eye.
      handle_pose_of: ``(z, X_WN, X_err) -> X_W_handle`` (4×4 arrays): the handle pose that puts
        the gripper at grasp ``z`` of a needle at ``X_WN`` with the hand's positioning error
        ``X_err`` (in F_e; the operator's ``hand_position_error``, ``hand_rotation_error``).
      needle_pose: ``X_WN`` (4×4) until the ``needle_pose`` input says otherwise (unconnected:
        always).
      yield_time: ``τ_y`` [s] > 0, how fast the goal yields to the cue (at full cue strength).
      period: the goal's update period [s] > 0 (the guidance's 5 ms).
    """

    intended: tuple
    handle_pose_of: object
    needle_pose: np.ndarray
    yield_time: float = 0.3
    period: float = 0.005

    def grasp(self, zeta: float, z_cue) -> np.ndarray:
        """``z_goal = z_i + ζ (z_cue − z_i)``: on the manifold for ζ in [0, 1] (the box is convex)."""
        z_i = np.asarray(self.intended, dtype=float)
        return np.clip(z_i + zeta * (np.asarray(z_cue, dtype=float) - z_i), Z_LOWER, Z_UPPER)


def hand_coupling(e, V, V_ref, gains6, z, active: float = 1.0) -> list:
    """The hand's spring–damper wrench on the handle (the module docstring's ``w_h`` without
    tremor): ``active·[K_h e + K_i z + D_h ẋ_ref] − D_h ẋ``, six floats each, ``gains6`` the
    per-axis ``(K_h, K_i, D_h)`` and ``active`` the share of the active effort (1 for the simulated
    surgeon). Also the coupling of the person's
    virtual hand target in :mod:`drake_suture.teleop`."""
    K, Ki, D = gains6
    return [active * (K[i] * e[i] + Ki[i] * z[i] + D[i] * V_ref[i]) - D[i] * V[i] for i in range(6)]


class HumanOperator(LeafSystem):
    """The simulated surgeon's hand on the MTM handle (see the module docstring).

    Args:
      plant: finalized MultibodyPlant holding the MTM.
      mtm_instance: the MTM's model instance.
      target_pose: the operator's own intended handle pose (world RigidTransform), the fixed goal
        without a ``goal`` (with one, None: the goal's grasp on the needle, from initialization).
      operator: the hand, a validated :class:`~drake_suture.scenario.OperatorConfig` (its bounds
        are declared there; :func:`~drake_suture.diagram.MakeSutureDiagram` validates the scenario
        it is part of): impedance K_h, D_h, persistence K_i, the
        minimum-jerk reach's duration and start, compliance c in [0, 1] (0 ignores the force
        cues, 1 follows them to the grasp they point at), its yield time, the seeded tremor, and
        the disturbances (shove, let go, oscillation).
      compliance: overrides ``operator.compliance`` (a run without guidance: 0, no cues to yield to).
      start_pose: the reach's start pose (world RigidTransform); default: the handle's
        pose at initialization (kept in the Context's abstract state).
      goal: the :class:`GraspGoal` on the needle (None: the fixed ``target_pose``).
      period: update period of the persistence state [s], > 0 (the plant's 1 ms).
      handle_frame: the MTM frame the hand holds.

    Ports:
      inputs ``mtm_state`` (14); optional ``handle_pose`` (RigidTransform) and
      ``handle_velocity`` (6, ``[v; ω]`` world), the handle as the station measures it; with a
      ``goal``: ``needle_pose`` (RigidTransform, the needle as the operator sees it),
      ``cue_grasp`` (2, the grasp the cue points at), ``cue_strength`` (1, σ), ``stitch_active`` (1),
      each optional;
      outputs ``applied_spatial_force`` (abstract list of ExternallyAppliedSpatialForce,
      for ``plant.get_applied_spatial_force_input_port()``), ``applied_wrench`` (6, world
      ``[f; τ]`` at the handle: the true wrench, for logging and for the controller),
      ``hand_reference_pose`` (abstract RigidTransform, the reach's current reference),
      ``goal_grasp`` (3: ``[n, α, ζ]``, the goal on the needle and the yield; the intended grasp
      and 0 without a ``goal``),
      ``operator_present`` (1) and ``gripper`` (1, rad) — the console's presence and the MTM
      gripper's angle (the module docstring).
    """

    def __init__(self, plant: MultibodyPlant, mtm_instance: ModelInstanceIndex, target_pose: RigidTransform | None,
                 operator: OperatorConfig, *, compliance: float | None = None,
                 start_pose: RigidTransform | None = None, goal: GraspGoal | None = None, period: float = 0.001,
                 handle_frame: str = "handle"):
        super().__init__()
        self.set_name("human_operator")
        require_finalized(plant, "HumanOperator")
        if goal is not None and not isinstance(goal, GraspGoal):
            raise ValueError(f"goal must be a GraspGoal or None; got {type(goal).__name__}")
        if not (isinstance(target_pose, RigidTransform) or (target_pose is None and goal is not None)):
            raise ValueError(f"target_pose must be a pydrake RigidTransform; got {type(target_pose).__name__}")
        if start_pose is not None and not isinstance(start_pose, RigidTransform):
            raise ValueError(f"start_pose must be a pydrake RigidTransform or None; got {type(start_pose).__name__}")
        if not isinstance(operator, OperatorConfig):
            raise ValueError(f"operator must be an OperatorConfig; got {type(operator).__name__}")
        op = operator
        if compliance is not None:
            number_in(compliance, "compliance", 0.0, 1.0)
        disturbance = _HandDisturbance(shove=tuple(op.shove), let_go_time=op.let_go_time,
                                       oscillation=tuple(op.oscillation))
        self._disturbance = disturbance
        self._K, self._D, self._Ki = (np.asarray(g, dtype=float) for g in (op.stiffness, op.damping, op.integral_gain))
        self._T = float(op.reach_duration)
        self._c = float(op.compliance if compliance is None else compliance)
        self._goal = goal
        self._h = positive_period(period)
        self._t0 = float(op.start_time)
        amplitude = float(op.tremor_amplitude)
        band = np.asarray(op.tremor_band, dtype=float)
        seed = op.seed
        rng = np.random.default_rng(int(seed))
        self._tremor_amp = amplitude
        self._tremor_freq = rng.uniform(band[0], band[1], size=3)
        self._tremor_phase = rng.uniform(0.0, 2 * np.pi, size=3)
        d = rng.normal(size=(3, 3))
        self._tremor_dir = d / np.linalg.norm(d, axis=1, keepdims=True)

        self._plant = plant
        self._instance = mtm_instance
        self._frame = plant.GetFrameByName(handle_frame, mtm_instance)
        self._nq = plant.num_positions(mtm_instance)
        self._nv = plant.num_velocities(mtm_instance)
        self._scratch = DeclarePlantScratch(self, plant)  # per-Context (the fallback without the pose ports)

        # the 1 ms path in plain floats: gains per axis, the handle's body and offset
        self._gains6 = tuple(tuple(np.repeat(g, 3).tolist()) for g in (self._K, self._Ki, self._D))
        # the applied force's body and point, set once (its wrench is replaced at each evaluation)
        self._force = handle_spatial_force(plant, self._frame, np.zeros(6))
        self._pushes = disturbance is not None and bool(disturbance.shove or disturbance.oscillation)

        self._state_in = self.DeclareVectorInputPort("mtm_state", self._nq + self._nv)
        # Optional: the handle's pose and twist as the station measures them (``mtm.measured_cp``,
        # ``mtm.measured_cv``); unconnected, they are computed from ``mtm_state`` here.
        self._pose_in = self.DeclareAbstractInputPort("handle_pose", AbstractValue.Make(RigidTransform()))
        self._twist_in = self.DeclareVectorInputPort("handle_velocity", 6)
        self._start = self.DeclareAbstractState(Value(start_pose if start_pose is not None else RigidTransform()))
        self._z = self.DeclareDiscreteState(6)
        # the goal: [ζ, z_cue (2), X_goal (12-tuple)] (fixed without a GraspGoal; with one, set at
        # initialization from the needle at rest and then every goal period)
        self._hand_error = (tuple(op.hand_rotation_error), tuple(op.hand_position_error))
        X_goal = self._X_target = np.eye(4) if target_pose is None else target_pose.GetAsMatrix4()
        z_i = (0.0, 0.0) if goal is None else tuple(float(v) for v in goal.intended)
        self._goal_state = self.DeclareDiscreteState(np.r_[0.0, z_i, X_goal[:3, :3].ravel(), X_goal[:3, 3]])
        if goal is not None:
            positive_period(goal.yield_time, "goal.yield_time")
            self._goal_period = positive_period(goal.period, "goal.period")
            self._needle_in = self.DeclareAbstractInputPort("needle_pose", AbstractValue.Make(RigidTransform()))
            self._cue_in = self.DeclareVectorInputPort("cue_grasp", 2)
            self._strength_in = self.DeclareVectorInputPort("cue_strength", 1)
            self._stitch_in = self.DeclareVectorInputPort("stitch_active", 1)
            self.DeclarePeriodicDiscreteUpdateEvent(self._goal_period, 0.0, self._update_goal)
            if target_pose is None:
                self.DeclareInitializationDiscreteUpdateEvent(self._initial_goal)
        # the reach's dp, φ and start pose (12-tuple): derived from the start pose and the goal
        self._last_reach = None  # (the goal and start poses, their reach): see _calc_reach
        self._reach_cache = self.DeclareCacheEntry(
            "reach", ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_reach),
            prerequisites_of_calc={self.abstract_state_ticket(self._start),
                                   self.discrete_state_ticket(self._goal_state)})
        # the pose error and twists, computed once per (time, MTM state, start) for both the
        # persistence update and the wrench output
        self._errors_cache = self.DeclareCacheEntry(
            "pose error and twists", ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_errors),
            prerequisites_of_calc={self.time_ticket(), self._state_in.ticket(), self._pose_in.ticket(),
                                   self._twist_in.ticket(), self.abstract_state_ticket(self._start),
                                   self.discrete_state_ticket(self._goal_state)})
        if start_pose is None:
            self.DeclareInitializationUnrestrictedUpdateEvent(self._capture_start)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update_persistence)
        # the pinch: [the handle moved faster than pinch_speed, when the pinch began (inf: not yet),
        # since when the hand has held still where it intends (inf: it has not)]
        self._absent = tuple((float(a), float(b)) for a, b in op.absent_spans)
        self._pinch_speed = float(op.pinch_speed)
        self._pinch = self.DeclareDiscreteState(np.array([0.0, np.inf, np.inf]))
        self.DeclarePeriodicDiscreteUpdateEvent(PINCH_PERIOD, 0.0, self._update_pinch)
        self.DeclareVectorOutputPort("operator_present", 1,
                                     lambda c, o: o.SetAtIndex(0, float(present_at(c.get_time(), self._absent))),
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("gripper", 1, self._calc_gripper,
                                     prerequisites_of_calc={self.time_ticket(), self.xd_ticket()})
        self._wrench_port = self.DeclareVectorOutputPort("applied_wrench", 6, self._calc_wrench)
        self.DeclareAbstractOutputPort(
            "applied_spatial_force", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_force)
        self.DeclareAbstractOutputPort(
            "hand_reference_pose", lambda: Value(RigidTransform()), self._calc_reference_pose)
        self.DeclareVectorOutputPort("goal_grasp", 3, self._calc_goal_grasp,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._goal_state)})

    @property
    def compliance(self) -> float:
        return self._c

    def _handle_pose_and_twist(self, context):
        if self._pose_in.HasValue(context):
            return self._pose_in.Eval(context).GetAsMatrix4(), np.asarray(self._twist_in.Eval(context))
        scratch = self._scratch(context)
        self._plant.SetPositionsAndVelocities(scratch, self._instance, self._state_in.Eval(context))
        X = self._frame.CalcPoseInWorld(scratch).GetAsMatrix4()
        V = paper_from_drake(self._frame.CalcSpatialVelocityInWorld(scratch).get_coeffs())
        return X, V

    def _capture_start(self, context, state):
        X, _ = self._handle_pose_and_twist(context)
        state.get_mutable_abstract_state(int(self._start)).set_value(RigidTransform(X))

    def _start_pose(self, context) -> np.ndarray:
        return context.get_abstract_state(int(self._start)).get_value().GetAsMatrix4()

    def reference(self, t: float, X_start: np.ndarray, X_goal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Hand reference pose (4×4) and twist ``[v; ω]`` at time t for a reach from X_start to
        X_goal (default: the goal's initial pose, ``target_pose``)."""
        if X_goal is None:
            X_goal = self._X_target
        X_ref, V_ref = self._reference(t, self._reach(X_start, X_goal))
        return matrix_of_pose12(X_ref), np.array(V_ref)

    def _reach(self, X_start: np.ndarray, X_goal: np.ndarray) -> tuple:
        """``dp = p_goal − p_start``, ``φ = log(R_goal R_startᵀ)`` and X_start (12-tuple) of the reach,
        and the reference once the reach is over (it holds there: computed once per goal, not at every step)."""
        dp = X_goal[:3, 3] - X_start[:3, 3]
        phi = rotation_log(X_goal[:3, :3] @ X_start[:3, :3].T)
        reach = (tuple(dp.tolist()), tuple(phi.tolist()), pose12(X_start))
        return reach + (self._reference_at(1.0, 0.0, reach),)

    def _calc_reach(self, context, value):
        # The reach is a function of the goal and start poses alone, which change at most every goal
        # period, while the cache is invalidated at every 1 ms step (a discrete update marks all of
        # this system's discrete state changed): the last reach is kept with the poses it was
        # computed from and returned while they are the same values (whichever Context asks).
        goal = tuple(context.get_discrete_state(self._goal_state).get_value()[3:].tolist())
        start = context.get_abstract_state(int(self._start)).get_value().GetAsMatrix34()
        key = goal + tuple(start.ravel().tolist())
        last = self._last_reach
        if last is not None and last[0] == key:
            value.set_value(last[1])
            return
        X_start = np.vstack([start, [0.0, 0.0, 0.0, 1.0]])
        reach = self._reach(X_start, matrix_of_pose12(goal))
        self._last_reach = (key, reach)
        value.set_value(reach)

    def _initial_goal(self, context, discrete_state):
        """The goal at initialization: the intended grasp on the needle as seen (no yield yet)."""
        self._update_goal(context, discrete_state, felt=False)

    def _update_goal(self, context, discrete_state, felt: bool = True):
        """The goal on the needle (module docstring): ζ toward c while the cue is felt, the goal
        grasp on the needle as seen; all held while the jaws hold the needle."""
        g = self._goal
        x = context.get_discrete_state(self._goal_state).get_value()
        if felt and self._stitch_in.HasValue(context) and self._stitch_in.Eval(context)[0] > 0.5:
            return  # (at initialization the goal is set whatever the phase: a grasped start holds it)
        zeta, z_cue = float(x[0]), x[1:3]
        sigma = float(self._strength_in.Eval(context)[0]) if felt and self._strength_in.HasValue(context) else 0.0
        if sigma > 0.0 and np.isfinite(sigma):
            cue = np.asarray(self._cue_in.Eval(context)) if self._cue_in.HasValue(context) else z_cue
            if np.all(np.isfinite(cue)):
                z_cue = cue
            zeta = self._c + (zeta - self._c) * float(np.exp(-min(sigma, 1.0) * self._goal_period / g.yield_time))
        X_WN = g.needle_pose
        if self._needle_in.HasValue(context):
            seen = self._needle_in.Eval(context).GetAsMatrix4()
            X_WN = seen if np.all(np.isfinite(seen)) else X_WN
        X_err = homogeneous(rotation_exp(self._hand_error[0]), self._hand_error[1])
        X_goal = g.handle_pose_of(g.grasp(zeta, z_cue), X_WN, X_err)
        discrete_state.set_value(self._goal_state, np.r_[zeta, z_cue, pose12(X_goal)])

    def _calc_goal_grasp(self, context, output):
        x = context.get_discrete_state(self._goal_state).get_value()
        if self._goal is None:
            output.SetFromVector([np.nan, np.nan, 0.0])
            return
        output.SetFromVector(np.r_[self._goal.grasp(x[0], x[1:3]), x[0]])

    def _reference(self, t: float, reach: tuple) -> tuple[tuple, tuple]:
        """:meth:`reference` in plain floats (the pose as a 12-tuple), for a reach of :meth:`_reach`."""
        s, ds = minimum_jerk((t - self._t0) / self._T)
        s_dot = ds / self._T if self._t0 <= t <= self._t0 + self._T else 0.0
        if s == 1.0 and s_dot == 0.0:
            return reach[3]  # (= _reference_at(1.0, 0.0, reach))
        return self._reference_at(s, s_dot, reach)

    @staticmethod
    def _reference_at(s: float, s_dot: float, reach: tuple) -> tuple[tuple, tuple]:
        """The reference at the reach's progress ``s`` and rate ``ṡ``."""
        dp, phi, X0 = reach[:3]
        R_ref = matmul9(rotation_exp9((s * phi[0], s * phi[1], s * phi[2])), X0)
        X_ref = R_ref + (X0[9] + s * dp[0], X0[10] + s * dp[1], X0[11] + s * dp[2])
        return X_ref, tuple(s_dot * x for x in dp + phi)

    def tremor(self, t: float) -> np.ndarray:
        """The tremor force [N] at time t (world)."""
        if self._tremor_amp == 0:
            return np.zeros(3)
        a = np.sin(2 * np.pi * self._tremor_freq * t + self._tremor_phase)
        return self._tremor_amp / 3.0 * (a @ self._tremor_dir)

    def _errors(self, context) -> tuple[list, list, tuple]:
        """Pose error ``e = [p_ref − p; log(R_ref Rᵀ)]``, handle twist and reference twist (6 floats each)."""
        return self._errors_cache.Eval(context)

    def _calc_errors(self, context, value):
        X, V = self._handle_pose_and_twist(context)
        X_ref, V_ref = self._reference(context.get_time(), self._reach_cache.Eval(context))
        X = pose12(X)
        e = [X_ref[9] - X[9], X_ref[10] - X[10], X_ref[11] - X[11]] + list(rotation_error9(X_ref, X))
        value.set_value((e, V.tolist(), V_ref))

    def _update_persistence(self, context, discrete_state):
        e, _, _ = self._errors(context)
        z = context.get_discrete_state(self._z).get_value()
        discrete_state.set_value(self._z, z + self._h * np.array(e))  # exact: ż = e with e held

    def _let_go(self, t: float) -> bool:
        return self._disturbance.let_go_time is not None and t >= self._disturbance.let_go_time

    def _update_pinch(self, context, discrete_state):
        t = context.get_time()
        moved, t_pinch, still_since = context.get_discrete_state(self._pinch).get_value()
        if t < self._t0 or t_pinch < np.inf or self._let_go(t):
            return
        if not present_at(t, self._absent):
            discrete_state.set_value(self._pinch, [0.0, np.inf, np.inf])  # back at the console, it starts over
            return
        e, V, _ = self._errors(context)
        speed = math.sqrt(V[0] * V[0] + V[1] * V[1] + V[2] * V[2])
        off = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if speed > self._pinch_speed:
            discrete_state.set_value(self._pinch, [1.0, np.inf, np.inf])
        elif moved > 0.5 and (self._goal is None or (t >= self._t0 + self._T and off <= PINCH_REACH)):
            # (with a goal on the needle: once the reach is over and the hand is where it intends)
            if still_since == np.inf:
                discrete_state.set_value(self._pinch, [1.0, np.inf, t])
            elif t - still_since >= PINCH_DWELL - 1e-9:
                discrete_state.set_value(self._pinch, [1.0, t, still_since])
        elif still_since < np.inf:
            discrete_state.set_value(self._pinch, [moved, np.inf, np.inf])

    def pinch_time(self, context) -> float:
        """When the hand began to pinch the gripper [s] (inf: not yet)."""
        return float(context.get_discrete_state(self._pinch).GetAtIndex(1))

    def _calc_gripper(self, context, output):
        t = context.get_time()
        t_pinch = self.pinch_time(context)
        if self._let_go(t) or t < t_pinch:
            output.SetAtIndex(0, GRIPPER_OPEN)
            return
        closing = min(1.0, (t - t_pinch) / PINCH_TIME)
        output.SetAtIndex(0, GRIPPER_OPEN + closing * (GRIPPER_CLOSED - GRIPPER_OPEN))

    def _calc_wrench(self, context, output):
        e, V, V_ref = self._errors(context)
        z = context.get_discrete_state(self._z).get_value().tolist()
        w = np.array(hand_coupling(e, V, V_ref, self._gains6, z))
        t = context.get_time()
        if self._tremor_amp != 0:
            w[:3] += self.tremor(t)
        if self._disturbance is not None:
            if self._let_go(t):
                w[:] = 0.0  # the hand has let go of the handle
            if self._pushes:
                w[:3] += self._disturbance.force(t)
        output.SetFromVector(w)

    def _calc_spatial_force(self, context, output):
        w = finite_array(self._wrench_port.Eval(context), "wrench")
        self._force.F_Bq_W = SpatialForce(w[3:], w[:3])
        output.set_value([self._force])  # (copied into the output value)

    def _calc_reference_pose(self, context, output):
        X_ref, _ = self._reference(context.get_time(), self._reach_cache.Eval(context))
        output.set_value(RigidTransform(matrix_of_pose12(X_ref)))


__all__ = ["GraspGoal", "HumanOperator", "PINCH_DWELL", "PINCH_TIME", "hand_coupling", "handle_spatial_force", "present_at"]
