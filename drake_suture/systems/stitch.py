"""Post-grasp stitch execution by CLIK at 1 ms."""

from __future__ import annotations

import functools

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_suture.kinematics import alignment, psm, psm_compiled
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.kinematics.profiles import TimeLaw, minimum_jerk
from drake_suture.scenario.config import STITCH_TIMINGS
from drake_suture.scenario.scene import MAX_STITCH_DURATION, Scene
from drake_suture.kinematics.spatial import (load_solver, compose12, interpolate_pose, matrix_of_pose12, pose12,
                                  rotate12)

# layout of the plan's discrete state: stitch start (after the alignment), alignment start, grasp, grasp
# configuration, the stitch's duration; the alignment's mode (alignment.MODES), configuration at the
# stitch's start and blocking joint (1-based, 0: none); the plan clock's rate (1, 0 held: see HOLD_RAMP)
_T0, _TA, _Z, _QA, _DUR = 0, 1, slice(2, 4), slice(4, 10), 10
_MODE, _QE, _JOINT, _RATE = 11, slice(12, 18), 18, 19
_PLAN_SIZE = 20
#: How long the plan's clock takes at least to stop when the operator leaves, and to start again
#: when the operator is back [s]: its rate ramps linearly between 1 and 0 over this or
#: :data:`HOLD_RAMP_FRACTION` of the stitch's duration, whichever is longer, so that the PSM comes
#: to rest (and starts again) with the accelerations of the stitch's own blends (the trapezoid's
#: 10 % of its duration), not at once. An absence shorter than the ramp slows the motion without
#: stopping it; the PSM moves on for up to a ramp after the operator leaves.
HOLD_RAMP = 0.1
#: The hold's ramp as a fraction of the stitch's duration (see :data:`HOLD_RAMP`).
HOLD_RAMP_FRACTION = 0.1

#: Stitch timings: ``fixed`` (the scene's ``stitch_duration``, the paper's) or
#: ``velocity_limited`` (stretched so the planned joint speeds stay within the dVRK's).
#: Fraction of the dVRK velocity limits (``psm.VELOCITY_LIMITS``) the fastest joint of a
#: ``velocity_limited`` stitch's plan reaches: the 5 % left is the CLIK's and the joint
#: PD's room to run ahead of the plan (the teleoperation follower's command cap,
#: ``COMMAND_SPEED_LIMITS``, is the same 95 %).
PLANNED_SPEED_FRACTION = alignment.SPEED_FRACTION
#: Samples of the stitch parameter on which a ``velocity_limited`` stitch's joint path is planned.
PLAN_SAMPLES = 2001
#: Samples of normalized time on which a ``velocity_limited`` stitch's planned speeds and
#: accelerations are checked against the limits (the time law maps them onto the plan's ``s``).
TIME_SAMPLES = 4001




@functools.lru_cache(maxsize=16)
def _grasp_offsets(n: float, alpha: float, radius: float, X_ET12: tuple) -> tuple[tuple, tuple]:
    """``X_NG(z)`` and ``X_NT = X_NG X_ET`` as 12-tuples: a pure function of its arguments, memoized
    by value (z is fixed during a stitch; nothing here is state)."""
    X_NG = grasp_transform(np.array([n, alpha]), radius)
    return pose12(X_NG), pose12(X_NG @ matrix_of_pose12(X_ET12))

class StitchExecutor(LeafSystem):
    """Drives the PSM's gripper frame F_e along the stitch ``X_WN(s) X_NG(z)`` by CLIK.

    Idle until its ``grasp_command`` input (the supervisor's ``[grasped, n, α]``) reads
    grasped: it then starts from the measured ``psm_state`` — at initialization for a
    run that starts grasped, else at the tick of the grasp — (:meth:`start` does the
    same on a context of its own, outside a diagram). It first brings the needle,
    which the closing jaws seated up to the grasp tolerance away from its planned
    start, onto the stitch's start pose along a minimum-jerk blend planned by
    :func:`drake_suture.kinematics.alignment.plan_alignment` — the straight task-space
    path, or, where that crosses a joint limit, the straight joint-space one; at least
    ``align_time``, stretched up to ``max_align_time`` to keep the joints within 95 % of
    their velocity limits (skipped when the start pose is already met; when no path
    exists the PSM holds the needle where it was grasped and the stitch does not start);
    then, every
    ``period``, one CLIK step (:func:`drake_suture.kinematics.psm.clik_step`, error gain
    ``gain``, joint saturation at ``limits``, default Table II) toward the tool-tip
    pose of the stitch at ``s = σ(τ)``, ``τ = (t − t_stitch) / duration``, with the
    stitch's twist (times ``dσ/dτ / duration``) as feedforward. ``profile`` is the time law
    ``σ`` (:class:`~drake_suture.kinematics.profiles.TimeLaw`; default the trapezoid with
    10 % blends, the shape of the dVRK's own joint trajectories).

    Timing (``timing``): ``"fixed"`` runs the stitch in ``duration`` (default the
    scene's ``stitch_duration``, the paper's 1 s). ``"velocity_limited"`` chooses
    the duration at :meth:`start`, since the grasp — and with it the joint path —
    is only known then (after the reach in experiment 3): the joint path ``q(s)``
    that holds the grasp along the stitch is planned by closed-form IK on
    :data:`PLAN_SAMPLES` samples of ``s``, continued from the configuration at
    the start; its joint rates per unit ``s`` are ``dq/ds = J(q)⁻¹ V_T(s)`` (``V_T``
    the tool tip's twist per unit ``s``), and a stitch of duration ``D`` moves
    joint ``j`` at ``|dq_j/ds| / D``. The duration is the shortest that keeps
    every joint's planned peak speed within :data:`PLANNED_SPEED_FRACTION` of its
    dVRK velocity limit and its planned peak acceleration within the same fraction of
    its acceleration limit (``psm.ACCELERATION_LIMITS``), under the time law: joint
    ``j`` moves at ``|q'_j(σ) σ'(τ)| / D`` and accelerates at ``|q''_j(σ) σ'² + q'_j(σ) σ''|
    / D²`` (``q' = dq/ds``, ``q''`` its finite difference along the plan), so ``D =
    max(max_τ,j |q'_j σ'| / (0.95 v_j), sqrt(max_τ,j |q''_j σ'² + q'_j σ''| / (0.95 a_j)))``
    over :data:`TIME_SAMPLES` samples of ``τ`` — and never shorter than ``duration`` (the
    timing only stretches the stitch). The ``constant`` law's velocity steps at both ends
    are impulses no duration bounds: for it the acceleration term is the path's own
    (``q'' σ'²``). The plan ignores the joint limits (a joint the CLIK saturates moves slower
    than planned) and the alignment blend before the stitch. See :meth:`planned_joint_path`.

    Inputs: ``grasp_command`` (10: ``[grasped, t_grasp, n, α, q at the grasp]``), ``psm_state`` (12: the
    measured ``[q; v]``, for a run that starts grasped and the hold before the start), and
    ``operator_present`` (1; unconnected: present). When the operator leaves during the alignment
    or the stitch, the plan's clock slows to a stop over a ramp (:data:`HOLD_RAMP`) and the PSM's
    command comes to rest and holds; back, the clock starts again over the same ramp. The plan's start
    times move on by what the clock lags (``stitch_end_time`` with them), so the motion resumes
    where it held and the stitch keeps its timing. An absence after the stitch's end changes
    nothing (the command holds the end pose).

    Outputs:
      psm_desired_state (12): ``[q_cmd; q̇_cmd]`` for the PSM's joint PD (before the start:
        the measured ``q`` with zero velocity);
      stitch_end_time (1): when the stitch proper ends [s] (inf before the start);
      stitch_duration (1): the duration of the stitch started (``duration`` before a start) [s];
      saturated (6): 1 where a joint is held at a limit this step;
      active (1): 1 from :meth:`start` on (it commands the PSM; after the end it holds);
      stitching (1): 1 from the stitch proper's start (after the alignment) on;
      stitch_progress (1): ``s``;
      needle_tip_desired (3): planned needle-tip position ``p_WT(s)``;
      tov_manipulability (1): ``(x̂ᵀ (J Jᵀ)⁻¹ x̂)^(-1/2)`` at ``q_cmd`` along the
        stitch's twist direction ``x̂`` (the TOV measure; small near a singularity);
      alignment (3): the alignment's plan ``[mode (alignment.MODES index), duration s, blocking
        joint (1-based, 0: none)]`` (mode 0 before a start).
    """

    def __init__(self, scene: Scene, period: float = 0.001, gain: float = 200.0, duration: float | None = None,
                 align_time: float = 0.25, limits: psm.JointLimits = psm.PAPER, timing: str = "fixed",
                 max_align_time: float | None = None, profile: TimeLaw = TimeLaw()):
        super().__init__()
        if not isinstance(profile, TimeLaw):
            raise ValueError(f"profile must be a drake_suture.kinematics.profiles.TimeLaw; got {type(profile).__name__}")
        self._profile = profile
        load_solver()  # (the LAPACK solve of the loop, imported now rather than in it)
        if not isinstance(limits, psm.JointLimits):
            raise ValueError(f"limits must be a drake_suture.kinematics.psm.JointLimits; got {type(limits).__name__}")
        if timing not in STITCH_TIMINGS:
            raise ValueError(f"stitch_timing must be one of {', '.join(map(repr, STITCH_TIMINGS))}; got {timing!r}")
        self._bounds = psm.joint_bounds(limits)
        self._bounds_arrays = (np.array(self._bounds[0], dtype=float), np.array(self._bounds[1], dtype=float))
        psm_compiled.warm_up()  # (the CLIK step compiled: loaded from the cache now, at build)
        self._timing = timing
        if not (np.isfinite(align_time) and align_time >= 0):
            raise ValueError(f"align_time must be >= 0 s; got {align_time}")
        self._align_time = float(align_time)
        max_align_time = self._align_time if max_align_time is None else max_align_time
        if not (np.isfinite(max_align_time) and max_align_time >= align_time):
            raise ValueError(f"max_align_time must be >= align_time ({align_time} s); got {max_align_time}")
        self._max_align_time = float(max_align_time)
        self._limits = limits
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be > 0 s; got {period}")
        duration = scene.stitch_duration if duration is None else duration
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be > 0 s; got {duration}")
        if not (np.isfinite(gain) and 0 <= gain * period < 2):
            raise ValueError(f"gain must satisfy 0 <= gain*period < 2; got gain={gain}, period={period}")
        self._scene = scene
        self._stitch = scene.stitch_geometry()
        self._period = period
        self._gain = gain
        self._duration = duration
        self._tool = tool = scene.tool()
        self._R_0N0 = tuple((tool.X_0W[:3, :3] @ self._stitch.R_WN0).ravel().tolist())
        self._p_0C = tuple(tool.point_in_rcm(self._stitch.c).tolist())
        self._damping_matrix = psm.DLS_DAMPING**2 * np.eye(6)  # damping² I, as psm.clik_step
        self._damping2 = psm.DLS_DAMPING**2
        # Discrete state, one group per output that copies it (state output ports: no Python call to read them).
        self._command = self.DeclareDiscreteState(12)  # [q_cmd; q̇_cmd]
        self._saturated = self.DeclareDiscreteState(6)
        self._active = self.DeclareDiscreteState(1)
        plan0 = np.zeros(_PLAN_SIZE)
        plan0[_DUR] = duration
        plan0[_RATE] = 1.0
        self._plan = self.DeclareDiscreteState(plan0)  # see _T0, _TA, _Z, _QA, _DUR
        # started by the supervisor's grasp command ([grasped, n, α]) from the measured PSM state
        self._grasp_in = self.DeclareVectorInputPort("grasp_command", 10)
        self._psm_state = self.DeclareVectorInputPort("psm_state", 12)
        # the operator at the console (1 present; unconnected: present): away, the PSM holds
        self._present_in = self.DeclareVectorInputPort("operator_present", 1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("psm_desired_state", 12, self._calc_command,
                                     prerequisites_of_calc={self.xd_ticket(), self._psm_state.ticket()})
        self.DeclareStateOutputPort("saturated", self._saturated)
        self.DeclareStateOutputPort("active", self._active)
        timed = {self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("stitching", 1, self._calc_stitching, prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("stitch_progress", 1, lambda c, o: o.SetAtIndex(0, self._progress(c)),
                                     prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("needle_tip_desired", 3,
                                     lambda c, o: o.SetFromVector(self._stitch.tip_position(self._progress(c))),
                                     prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("tov_manipulability", 1, self._calc_tov, prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("stitch_duration", 1,
                                     lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._plan).GetAtIndex(_DUR)),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("stitch_end_time", 1, self._calc_end_time, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("alignment", 3, self._calc_alignment, prerequisites_of_calc={self.xd_ticket()})

    # --- the start: from the grasp command, or by hand on a context of its own -------------------
    def start(self, context, t_start: float, z, q_now) -> float:
        """Begins at ``t_start`` with grasp ``z`` from configuration ``q_now`` (on this
        system's own ``context``: for use outside a diagram, where the ``grasp_command``
        input starts it).

        Returns the time the stitch proper starts (after the alignment); it lasts
        :meth:`stitch_duration` (the timing's; see the class docstring)."""
        self._write_start(context.get_mutable_discrete_state(), t_start, z, q_now)
        return float(context.get_discrete_state(self._plan).GetAtIndex(_T0))

    def _start_requested(self, context) -> bool:
        return (not self._is_active(context) and self._grasp_in.HasValue(context)
                and self._grasp_in.Eval(context)[0] > 0.5)

    def _write_start(self, state, t_start: float, z, q_now) -> None:
        """Writes the plan of a stitch that starts at ``t_start`` into the discrete ``state``."""
        z = np.asarray(z, dtype=float)
        q_now = np.asarray(q_now, dtype=float)
        aligned = self.plan_alignment(z, q_now)
        align = aligned.duration
        duration = self._duration
        if self._timing == "velocity_limited":
            # (at most the scene's MAX_STITCH_DURATION: a run's simulated time stays bounded)
            q_from = q_now if aligned.mode == alignment.NONE or not np.all(np.isfinite(aligned.q_end)) \
                else aligned.q_end
            duration = min(max(duration, self.velocity_limited_duration(z, q_from)), MAX_STITCH_DURATION)
        plan = np.empty(_PLAN_SIZE)
        plan[_DUR] = duration
        plan[_TA] = t_start
        plan[_T0] = t_start + align
        plan[_Z] = z
        plan[_QA] = q_now
        plan[_MODE] = aligned.mode
        plan[_QE] = aligned.q_end
        plan[_JOINT] = aligned.joint
        plan[_RATE] = 1.0
        state.set_value(self._plan, plan)
        state.set_value(self._command, np.concatenate([q_now, np.zeros(6)]))
        state.set_value(self._saturated, np.zeros(6))
        state.set_value(self._active, [1.0])

    def _initialize(self, context, discrete_state):
        """A run that starts grasped starts the stitch at initialization (before t = 0's step)."""
        if self._start_requested(context):
            z = self._grasp_in.Eval(context)[2:4]
            self._write_start(discrete_state, context.get_time(), z, self._psm_state.Eval(context)[:6])

    def _calc_command(self, context, output):
        """The plan's command once started; before, hold the measured configuration (so the tick
        the grasp is detected, when the switch already routes this output, commands ``[q; 0]``)."""
        if self._is_active(context) or not self._psm_state.HasValue(context):
            output.SetFromVector(context.get_discrete_state(self._command).get_value())
        else:
            output.SetFromVector(np.concatenate([self._psm_state.Eval(context)[:6], np.zeros(6)]))

    def _calc_end_time(self, context, output):
        plan = context.get_discrete_state(self._plan)
        if self._is_active(context) and self._blocked(context):
            output.SetAtIndex(0, plan.GetAtIndex(_TA))  # no stitch: the run ends after its settling
            return
        output.SetAtIndex(0, plan.GetAtIndex(_T0) + plan.GetAtIndex(_DUR) if self._is_active(context) else np.inf)

    def _calc_alignment(self, context, output):
        plan = context.get_discrete_state(self._plan)
        output.SetFromVector([plan.GetAtIndex(_MODE), plan.GetAtIndex(_T0) - plan.GetAtIndex(_TA),
                              plan.GetAtIndex(_JOINT)])

    def _blocked(self, context) -> bool:
        return context.get_discrete_state(self._plan).GetAtIndex(_MODE) == alignment.BLOCKED

    def plan_alignment(self, z, q_now) -> "alignment.AlignmentPlan":
        """The alignment from the grasp configuration ``q_now`` onto the stitch's start with grasp
        ``z`` (:func:`drake_suture.kinematics.alignment.plan_alignment`, between ``align_time`` and
        ``max_align_time``)."""
        return alignment.plan_alignment(np.asarray(q_now, float), self._tool_tip_pose(0.0, np.asarray(z, float)),
                                        self._limits, self._align_time, self._max_align_time,
                                        stitch_fits=lambda q_s: self.stitch_fits(z, q_s))

    def stitch_fits(self, z, q_start) -> bool:
        """Whether the stitch's planned joint path (:meth:`planned_joint_path`, grasp ``z``, continued
        from ``q_start``) is reachable and strictly inside the limits by ``alignment.LIMIT_MARGIN``
        of each range at every sample."""
        _, q, _ = self.planned_joint_path(z, q_start)
        if not np.all(np.isfinite(q)):
            return False
        margin = alignment.LIMIT_MARGIN * self._limits.span
        return bool(np.all((q > self._limits.lower + margin) & (q < self._limits.upper - margin)))

    @property
    def align_time(self) -> float:
        """The post-grasp alignment's duration [s] (skipped when the start pose is already met)."""
        return self._align_time

    def stitch_duration(self, context) -> float:
        """The duration [s] of the stitch :meth:`start` began (the fixed one before a start)."""
        return float(context.get_discrete_state(self._plan).GetAtIndex(_DUR))

    def planned_joint_path(self, z, q_start, num_samples: int = PLAN_SAMPLES):
        """The joint path that holds grasp ``z`` along the stitch, and its rates per unit ``s``.

        Closed-form IK (:func:`psm.inverse_kinematics_trajectory`) of the stitch's tool-tip
        poses at ``num_samples`` uniform ``s ∈ [0, 1]``, continued from ``q_start``; the
        rates are ``dq/ds = J(q)⁻¹ V_T(s)`` with ``V_T`` the tool tip's twist per unit ``s``
        (``[v; ω]``, RCM frame). Joint limits are not applied.

        Returns:
          ``(s, q, dq_ds)``: (N,), (N, 6), (N, 6); rows where the IK has no solution
          are NaN, rates at an exactly singular ``J`` are +inf.
        """
        z = np.asarray(z, dtype=float)
        s = np.linspace(0.0, 1.0, int(num_samples))
        X, V = self._targets(s, z)
        sol = psm.inverse_kinematics_trajectory(X, q_start=np.asarray(q_start, dtype=float), validate=False)
        q = np.where(sol.reachable[:, None], sol.q, np.nan)
        dq_ds = np.full_like(q, np.nan)
        ok = sol.reachable
        if ok.any():
            J = psm.jacobian(sol.q[ok])
            try:
                dq_ds[ok] = np.linalg.solve(J, V[ok][..., None])[..., 0]
            except np.linalg.LinAlgError:  # a sample exactly at a singularity: no finite rate there
                det = np.linalg.det(J)
                rows = np.flatnonzero(ok)[det != 0.0]
                dq_ds[rows] = np.linalg.solve(J[det != 0.0], V[rows][..., None])[..., 0]
                dq_ds[np.flatnonzero(ok)[det == 0.0]] = np.inf
        return s, q, dq_ds

    def velocity_limited_duration(self, z, q_start) -> float:
        """The shortest stitch duration [s] whose planned joint speeds and accelerations stay
        within :data:`PLANNED_SPEED_FRACTION` of ``psm.VELOCITY_LIMITS`` and
        ``psm.ACCELERATION_LIMITS`` under the time law (see the class docstring; from
        :meth:`planned_joint_path`; the fixed duration if no sample of the plan is reachable,
        or the plan passes exactly through a singularity, where no finite duration would do)."""
        s, _, dq_ds = self.planned_joint_path(z, q_start)
        ok = ~np.any(np.isnan(dq_ds), axis=1)
        if not ok.any() or not np.all(np.isfinite(dq_ds[ok])):  # unplannable, or through a singularity
            return self._duration
        return planned_duration(s[ok], dq_ds[ok], self._profile)

    def start_configuration(self, z) -> np.ndarray:
        """The PSM configuration holding grasp ``z`` at the stitch start (closed-form IK)."""
        return psm.inverse_kinematics(self._tool_tip_pose(0.0, np.asarray(z, float)))

    # --- helpers -----------------------------------------------------------------------
    def _is_active(self, context) -> bool:
        return context.get_discrete_state(self._active).GetAtIndex(0) != 0

    def _calc_stitching(self, context, output):
        t0 = context.get_discrete_state(self._plan).GetAtIndex(_T0)
        output.SetAtIndex(0, float(self._is_active(context) and not self._blocked(context)
                                   and context.get_time() >= t0 - 1e-12))

    def _progress(self, context) -> float:
        if not self._is_active(context) or self._blocked(context):
            return 0.0
        plan = context.get_discrete_state(self._plan)
        t0, duration = plan.GetAtIndex(_T0), plan.GetAtIndex(_DUR)
        return self._profile.sigma((context.get_time() - t0) / duration)[0]

    @property
    def profile(self) -> TimeLaw:
        """The stitch's time law ``σ(τ)``."""
        return self._profile

    def stitch_parameter(self, t: float, t0: float, duration: float) -> float:
        """The stitch parameter ``s = σ((t − t0) / duration)`` at time ``t`` of a stitch that starts at
        ``t0`` and lasts ``duration``."""
        return self._profile.sigma((t - t0) / duration)[0]

    def _grasp_offsets(self, z) -> tuple[tuple, tuple]:
        """``X_NG(z)`` and ``X_NT = X_NG X_ET`` as 12-tuples."""
        return _grasp_offsets(float(z[0]), float(z[1]), self._stitch.radius, self._tool.X_ET12)

    def _tool_tip_pose(self, s: float, z) -> np.ndarray:
        """Tool-tip pose (4×4, RCM frame) at stitch parameter s."""
        return matrix_of_pose12(self._target(s, z, 1.0)[0])

    def _target(self, s: float, z, rate: float) -> tuple[tuple, list, list]:
        """Tool-tip pose X_0T (RCM frame, a 12-tuple), its twist [v; ω] (RCM frame, per
        second when ``s`` advances at ``rate`` = ds/dt) and the unit twist direction x̂ of
        F_e (RCM frame, along increasing ``s``) at stitch parameter s."""
        X_NG, X_NT = self._grasp_offsets(z)
        angle = self._stitch.sweep * s
        c, sn = math.cos(angle), math.sin(angle)
        # R_0N = R_0N0 Rx(angle), as a 12-tuple at the needle centre
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._R_0N0
        cx, cy, cz = self._p_0C
        X_0N = (a00, a01 * c + a02 * sn, a01 * -sn + a02 * c, a10, a11 * c + a12 * sn, a11 * -sn + a12 * c,
                a20, a21 * c + a22 * sn, a21 * -sn + a22 * c, cx, cy, cz)
        ex, ey, ez = rotate12(X_0N, X_NG[9:])
        p_E = (cx + ex, cy + ey, cz + ez)
        X_0T = compose12(X_0N, X_NT)
        # the needle turns about x_N through its centre: ω = sweep·x_N, v_E = ω × (p_E − c), per unit s
        k = self._stitch.sweep
        wx, wy, wz = k * X_0N[0], k * X_0N[3], k * X_0N[6]
        ex, ey, ez = p_E[0] - cx, p_E[1] - cy, p_E[2] - cz
        v_E = (wy * ez - wz * ey, wz * ex - wx * ez, wx * ey - wy * ex)
        rx, ry, rz = X_0T[9] - p_E[0], X_0T[10] - p_E[1], X_0T[11] - p_E[2]
        V_T = [rate * v for v in (v_E[0] + (wy * rz - wz * ry), v_E[1] + (wz * rx - wx * rz),
                                  v_E[2] + (wx * ry - wy * rx), wx, wy, wz)]
        V_E = v_E + (wx, wy, wz)
        norm = math.sqrt(sum(v * v for v in V_E))
        return X_0T, V_T, [v / norm for v in V_E]

    def _targets(self, s: np.ndarray, z) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_target`'s tool-tip poses X_0T (N×4×4) and twists per unit ``s`` (N×6) at the
        stitch parameters ``s`` (N), the same formulas in the same order on arrays (the plan's
        thousands of samples at once)."""
        X_NG, X_NT = self._grasp_offsets(z)
        angle = self._stitch.sweep * np.asarray(s, dtype=float)
        c, sn = np.cos(angle), np.sin(angle)
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._R_0N0
        cx, cy, cz = self._p_0C
        one = np.ones_like(angle)
        R = (a00 * one, a01 * c + a02 * sn, a01 * -sn + a02 * c, a10 * one, a11 * c + a12 * sn, a11 * -sn + a12 * c,
             a20 * one, a21 * c + a22 * sn, a21 * -sn + a22 * c)
        gx, gy, gz = X_NG[9:]
        ex, ey, ez = (R[0] * gx + R[1] * gy + R[2] * gz, R[3] * gx + R[4] * gy + R[5] * gz,
                      R[6] * gx + R[7] * gy + R[8] * gz)
        p_E = (cx + ex, cy + ey, cz + ez)
        b00, b01, b02, b10, b11, b12, b20, b21, b22 = X_NT[:9]
        tx, ty, tz = X_NT[9:]
        X = np.zeros((len(angle), 4, 4))
        X[:, 0, 0], X[:, 0, 1], X[:, 0, 2] = (R[0] * b00 + R[1] * b10 + R[2] * b20, R[0] * b01 + R[1] * b11 + R[2] * b21,
                                              R[0] * b02 + R[1] * b12 + R[2] * b22)
        X[:, 1, 0], X[:, 1, 1], X[:, 1, 2] = (R[3] * b00 + R[4] * b10 + R[5] * b20, R[3] * b01 + R[4] * b11 + R[5] * b21,
                                              R[3] * b02 + R[4] * b12 + R[5] * b22)
        X[:, 2, 0], X[:, 2, 1], X[:, 2, 2] = (R[6] * b00 + R[7] * b10 + R[8] * b20, R[6] * b01 + R[7] * b11 + R[8] * b21,
                                              R[6] * b02 + R[7] * b12 + R[8] * b22)
        X[:, 0, 3] = (R[0] * tx + R[1] * ty + R[2] * tz) + cx
        X[:, 1, 3] = (R[3] * tx + R[4] * ty + R[5] * tz) + cy
        X[:, 2, 3] = (R[6] * tx + R[7] * ty + R[8] * tz) + cz
        X[:, 3, 3] = 1.0
        k = self._stitch.sweep
        wx, wy, wz = k * R[0], k * R[3], k * R[6]
        ex, ey, ez = p_E[0] - cx, p_E[1] - cy, p_E[2] - cz
        v_E = (wy * ez - wz * ey, wz * ex - wx * ez, wx * ey - wy * ex)
        rx, ry, rz = X[:, 0, 3] - p_E[0], X[:, 1, 3] - p_E[1], X[:, 2, 3] - p_E[2]
        V = np.stack([v_E[0] + (wy * rz - wz * ry), v_E[1] + (wz * rx - wx * rz), v_E[2] + (wx * ry - wy * rx),
                      wx, wy, wz], axis=1)
        return X, V

    def _update(self, context, discrete_state):
        if self._start_requested(context):  # the grasp: plan the stitch, then take its first step
            command = self._grasp_in.Eval(context)
            q_grasp = command[4:10]
            if not np.all(np.isfinite(q_grasp)):  # (a run that starts grasped: no grasp tick, the measured q)
                q_grasp = self._psm_state.Eval(context)[:6]
            self._write_start(discrete_state, context.get_time(), command[2:4], q_grasp)
            plan = discrete_state.get_vector(int(self._plan)).get_value().tolist()
            q = discrete_state.get_vector(int(self._command)).get_value()[:6].tolist()
        elif not self._is_active(context):
            return
        else:
            plan = context.get_discrete_state(self._plan).get_value().tolist()
            q = context.get_discrete_state(self._command).get_value()[:6].tolist()
        if plan[_MODE] == alignment.BLOCKED:
            return  # (the command holds the grasp configuration)
        clock = 1.0  # the plan clock's rate over this step
        present = not self._present_in.HasValue(context) or self._present_in.Eval(context)[0] > 0.5
        r = plan[_RATE]
        if (not present or r < 1.0) and context.get_time() < plan[_T0] + plan[_DUR] - 1e-12:
            # the operator away (or back): the plan's clock slows to a stop over HOLD_RAMP (or starts
            # again); its start times move on by what it lags, so that the motion resumes where it held
            step = self._period / max(HOLD_RAMP, HOLD_RAMP_FRACTION * plan[_DUR])
            r_next = min(1.0, r + step) if present else max(0.0, r - step)
            lag = (1.0 - 0.5 * (r + r_next)) * self._period
            plan = list(plan)
            plan[_TA] += lag
            plan[_T0] += lag
            plan[_RATE] = r_next
            discrete_state.set_value(self._plan, plan)
            if r == 0.0 and r_next == 0.0:  # at rest: the command holds exactly
                discrete_state.set_value(self._command, np.r_[q, np.zeros(6)])
                return
            clock = r_next
        t_next = context.get_time() + self._period
        t0 = plan[_T0]
        duration = plan[_DUR]
        s_next, rate = self._profile.sigma((t_next - t0) / duration)
        X_0T, V, xhat = self._target(s_next, plan[_Z], clock * rate / duration)
        if t_next < t0 - 1e-12:  # aligning: minimum-jerk blend from the grasp pose
            tau = (t_next - plan[_TA]) / (t0 - plan[_TA])
            sigma = minimum_jerk(float(tau))[0]
            if plan[_MODE] == alignment.JOINT:  # along the joint-space line (inside the limits' box)
                q_a, q_e = np.asarray(plan[_QA]), np.asarray(plan[_QE])
                X_0T = pose12(psm.forward_kinematics(q_a + sigma * (q_e - q_a)))
            else:
                X_0T = pose12(interpolate_pose(psm.forward_kinematics(plan[_QA]), matrix_of_pose12(X_0T), sigma))
            V = [0.0] * 6
        elif s_next >= 1.0:
            V = [0.0] * 6
        status, q_next, qdot, sat = psm_compiled.clik_step(
            np.array(q), np.array(X_0T), np.array(V, dtype=float), self._period, self._gain, self._damping2,
            self._bounds_arrays[0], self._bounds_arrays[1], psm_compiled.DH_ROWS)
        if status != 0:  # (a rotation error near a half turn: the plain-float step's careful logarithm)
            q_next, qdot, sat = psm.clik_step_one(q, X_0T, V, self._period, self._gain, True, self._damping_matrix,
                                                   None, self._bounds)
            sat = [1.0 if b else 0.0 for b in sat]
        discrete_state.set_value(self._command, np.r_[q_next, qdot])
        discrete_state.set_value(self._saturated, sat)

    def tov_measure(self, q_cmd, s: float, z) -> float:
        """The TOV measure ``(x̂ᵀ (J Jᵀ)⁻¹ x̂)^(-1/2)`` at the command ``q_cmd``, along the
        stitch's twist direction ``x̂`` at ``s`` (grasp ``z``; the direction does not depend on
        the timing)."""
        xhat = self._target(float(s), z, 1.0)[2]
        frames = psm.chain_one([float(x) for x in q_cmd])
        J = self._tool.gripper_jacobian_at(frames)
        y = np.linalg.solve(J, xhat)
        return float(y @ y) ** -0.5

    def _calc_tov(self, context, output):
        """The TOV measure of the current command (computed on demand: it is for logging only)."""
        plan = context.get_discrete_state(self._plan).get_value()
        if not self._is_active(context) or context.get_time() <= plan[_TA] + 1e-12:
            output.SetAtIndex(0, np.nan)  # no CLIK step yet
            return
        q = context.get_discrete_state(self._command).get_value()[:6]
        output.SetAtIndex(0, self.tov_measure(q, self._progress(context), plan[_Z]))


def planned_duration(s, dq_ds, profile: TimeLaw, num_samples: int = TIME_SAMPLES) -> float:
    """The shortest duration [s] of a joint path with rates ``dq_ds`` (N, 6) per unit of its
    parameter at samples ``s`` (N, increasing) that, timed by ``profile``, keeps every joint's
    speed and acceleration within :data:`PLANNED_SPEED_FRACTION` of ``psm.VELOCITY_LIMITS`` and
    ``psm.ACCELERATION_LIMITS`` (see :class:`StitchExecutor`)."""
    s = np.asarray(s, dtype=float)
    dq_ds = np.asarray(dq_ds, dtype=float)
    d2q_ds2 = np.gradient(dq_ds, s, axis=0) if len(s) > 1 else np.zeros_like(dq_ds)
    sigma, rate, accel = profile.samples(np.linspace(0.0, 1.0, int(num_samples)))
    q1 = np.stack([np.interp(sigma, s, dq_ds[:, j]) for j in range(6)], axis=1)
    q2 = np.stack([np.interp(sigma, s, d2q_ds2[:, j]) for j in range(6)], axis=1)
    speed = np.abs(q1 * rate[:, None]).max(axis=0)  # × 1/D
    acceleration = np.abs(q2 * rate[:, None] ** 2 + q1 * accel[:, None]).max(axis=0)  # × 1/D²
    fraction = PLANNED_SPEED_FRACTION
    return float(max(np.max(speed / (fraction * psm.VELOCITY_LIMITS)),
                     math.sqrt(np.max(acceleration / (fraction * psm.ACCELERATION_LIMITS)))))


__all__ = ["StitchExecutor", "PLANNED_SPEED_FRACTION", "planned_duration"]
