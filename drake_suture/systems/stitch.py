"""Post-grasp stitch execution by CLIK at 1 ms, and the PSM command switch."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture import psm
from drake_suture.needle import grasp_transform
from drake_suture.scene import Scene
from drake_suture.spatial import (compose12, interpolate_pose, inverse_pose, matrix_of_pose12, pose12,
                                  pose_error, rotate12)

# layout of the plan's discrete state: stitch start (after the alignment), alignment start, grasp, grasp configuration
_T0, _TA, _Z, _QA = 0, 1, slice(2, 4), slice(4, 10)


class StitchExecutor(LeafSystem):
    """Drives the PSM's gripper frame F_e along the stitch ``X_WN(s) X_NG(z)`` by CLIK.

    Idle until :meth:`start` (called by the run loop when the gripper closes, or
    before the run for a stitch that starts grasped). It first brings the needle,
    which the closing jaws seated up to the grasp tolerance away from its planned
    start, onto the stitch's start pose along a minimum-jerk blend of
    ``align_time`` (skipped when the start pose is already met); then, every
    ``period``, one CLIK step (:func:`drake_suture.psm.clik_step`, error gain
    ``gain``, joint saturation at the Table II limits) toward the tool-tip pose of
    the stitch at ``s = (t − t_stitch) / duration``, with the stitch's twist as
    feedforward.

    Outputs:
      psm_desired_state (12): ``[q_cmd; q̇_cmd]`` for the PSM's joint PD;
      saturated (6): 1 where a joint is held at a limit this step;
      active (1): 1 from :meth:`start` on (it commands the PSM; after the end it holds);
      stitching (1): 1 from the stitch proper's start (after the alignment) on;
      stitch_progress (1): ``s``;
      needle_tip_desired (3): planned needle-tip position ``p_WT(s)``;
      tov_manipulability (1): ``(x̂ᵀ (J Jᵀ)⁻¹ x̂)^(-1/2)`` at ``q_cmd`` along the
        stitch's twist direction ``x̂`` (the TOV measure; small near a singularity).
    """

    def __init__(self, scene: Scene, period: float = 0.001, gain: float = 200.0, duration: float | None = None,
                 align_time: float = 0.25):
        super().__init__()
        if not (np.isfinite(align_time) and align_time >= 0):
            raise ValueError(f"align_time must be >= 0 s; got {align_time}")
        self._align_time = float(align_time)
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
        self._X_0W = inverse_pose(scene.X_W_RCM.GetAsMatrix4())
        self._X_ET = inverse_pose(scene.X_TE)
        self._p_TE = tuple(scene.X_TE[:3, 3].tolist())
        self._R_0N0 = tuple((self._X_0W[:3, :3] @ self._stitch.R_WN0).ravel().tolist())
        self._p_0C = tuple((self._X_0W[:3, :3] @ self._stitch.c + self._X_0W[:3, 3]).tolist())
        self._damping_matrix = psm.DLS_DAMPING**2 * np.eye(6)  # damping² I, as psm.clik_step
        self._memo_key, self._memo = None, None  # memo of X_NG(z) (derived data, not state)
        self._frames_memo = (None, None)  # (q, psm._chain(q)) of the last command (derived data, not state)
        # Discrete state, one group per output that copies it (state output ports: no Python call to read them).
        self._command = self.DeclareDiscreteState(12)  # [q_cmd; q̇_cmd]
        self._saturated = self.DeclareDiscreteState(6)
        self._active = self.DeclareDiscreteState(1)
        self._tov = self.DeclareDiscreteState(BasicVector([np.nan]))  # NaN until the first step
        self._plan = self.DeclareDiscreteState(10)  # see _T0, _TA, _Z, _QA
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("psm_desired_state", self._command)
        self.DeclareStateOutputPort("saturated", self._saturated)
        self.DeclareStateOutputPort("active", self._active)
        timed = {self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("stitching", 1, self._calc_stitching, prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("stitch_progress", 1, lambda c, o: o.SetAtIndex(0, self._progress(c)),
                                     prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("needle_tip_desired", 3,
                                     lambda c, o: o.SetFromVector(self._stitch.tip_position(self._progress(c))),
                                     prerequisites_of_calc=timed)
        self.DeclareStateOutputPort("tov_manipulability", self._tov)

    # --- control by the run loop --------------------------------------------------------
    def start(self, context, t_start: float, z, q_now) -> float:
        """Begins at ``t_start`` with grasp ``z`` from configuration ``q_now``.

        Returns the time the stitch proper starts (after the alignment); it ends
        ``duration`` later (:attr:`duration`)."""
        z = np.asarray(z, dtype=float)
        q_now = np.asarray(q_now, dtype=float)
        X_plan0 = self._tool_tip_pose(0.0, z)
        offset = np.abs(pose_error(X_plan0, psm.forward_kinematics(q_now))).max()
        align = self._align_time if offset > 1e-9 else 0.0
        plan = np.empty(10)
        plan[_TA] = t_start
        plan[_T0] = t_start + align
        plan[_Z] = z
        plan[_QA] = q_now
        state = context.get_mutable_discrete_state()
        state.set_value(self._plan, plan)
        state.set_value(self._command, np.concatenate([q_now, np.zeros(6)]))
        state.set_value(self._saturated, np.zeros(6))
        state.set_value(self._tov, [np.nan])
        state.set_value(self._active, [1.0])
        return float(plan[_T0])

    @property
    def duration(self) -> float:
        """The stitch proper's duration [s]."""
        return self._duration

    @property
    def align_time(self) -> float:
        """The post-grasp alignment's duration [s] (skipped when the start pose is already met)."""
        return self._align_time

    def start_configuration(self, z) -> np.ndarray:
        """The PSM configuration holding grasp ``z`` at the stitch start (closed-form IK)."""
        return psm.inverse_kinematics(self._tool_tip_pose(0.0, np.asarray(z, float)))

    # --- helpers -----------------------------------------------------------------------
    def _is_active(self, context) -> bool:
        return context.get_discrete_state(self._active).GetAtIndex(0) != 0

    def _calc_stitching(self, context, output):
        t0 = context.get_discrete_state(self._plan).GetAtIndex(_T0)
        output.SetAtIndex(0, float(self._is_active(context) and context.get_time() >= t0 - 1e-12))

    def _progress(self, context) -> float:
        if not self._is_active(context):
            return 0.0
        t0 = context.get_discrete_state(self._plan).GetAtIndex(_T0)
        return min(max((context.get_time() - t0) / self._duration, 0.0), 1.0)

    def _grasp_offsets(self, z) -> tuple[tuple, tuple]:
        """``X_NG(z)`` and ``X_NT = X_NG X_ET`` as 12-tuples (memoized: z is fixed during a stitch)."""
        key = (float(z[0]), float(z[1]))
        if self._memo_key != key:
            X_NG = grasp_transform(np.array(key), self._stitch.radius)
            self._memo = (pose12(X_NG), pose12(X_NG @ self._X_ET))
            self._memo_key = key
        return self._memo

    def _tool_tip_pose(self, s: float, z) -> np.ndarray:
        """Tool-tip pose (4×4, RCM frame) at stitch parameter s."""
        return matrix_of_pose12(self._target(s, z)[0])

    def _target(self, s: float, z) -> tuple[tuple, list, list]:
        """Tool-tip pose X_0T (RCM frame, a 12-tuple), its twist [v; ω] (RCM frame, per
        second) and the unit twist direction x̂ of F_e (RCM frame) at stitch parameter s."""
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
        # the needle turns about x_N through its centre: ω = sweep·x_N, v_E = ω × (p_E − c)
        k = self._stitch.sweep / self._duration
        wx, wy, wz = k * X_0N[0], k * X_0N[3], k * X_0N[6]
        ex, ey, ez = p_E[0] - cx, p_E[1] - cy, p_E[2] - cz
        v_E = (wy * ez - wz * ey, wz * ex - wx * ez, wx * ey - wy * ex)
        rx, ry, rz = X_0T[9] - p_E[0], X_0T[10] - p_E[1], X_0T[11] - p_E[2]
        V_T = [v_E[0] + (wy * rz - wz * ry), v_E[1] + (wz * rx - wx * rz), v_E[2] + (wx * ry - wy * rx), wx, wy, wz]
        V_E = v_E + (wx, wy, wz)
        norm = math.sqrt(sum(v * v for v in V_E))
        return X_0T, V_T, [v / norm for v in V_E]

    def _update(self, context, discrete_state):
        if not self._is_active(context):
            return
        plan = context.get_discrete_state(self._plan).get_value().tolist()
        q = context.get_discrete_state(self._command).get_value()[:6].tolist()
        t_next = context.get_time() + self._period
        t0 = plan[_T0]
        s_next = min(max((t_next - t0) / self._duration, 0.0), 1.0)
        X_0T, V, xhat = self._target(s_next, plan[_Z])
        if t_next < t0 - 1e-12:  # aligning: minimum-jerk blend from the grasp pose
            tau = (t_next - plan[_TA]) / (t0 - plan[_TA])
            sigma = tau**3 * (10 - 15 * tau + 6 * tau**2)
            X_0T = pose12(interpolate_pose(psm.forward_kinematics(plan[_QA]), matrix_of_pose12(X_0T), sigma))
            V = [0.0] * 6
        elif s_next >= 1.0:
            V = [0.0] * 6
        q_frames = self._frames_memo[1] if self._frames_memo[0] == q else None
        q_next, qdot, sat = psm._clik_step_one(q, X_0T, V, self._period, self._gain, True, self._damping_matrix,
                                               q_frames)
        # TOV measure at the new command along the stitch's twist direction there
        frames = psm._chain(q_next)
        self._frames_memo = (q_next, frames)  # the next step's CLIK starts from q_next
        J = psm._jacobian_at(frames, psm._point_on_tool(frames[6], self._p_TE))
        y = np.linalg.solve(J, xhat)
        discrete_state.set_value(self._command, q_next + qdot)
        discrete_state.set_value(self._saturated, [1.0 if b else 0.0 for b in sat])
        discrete_state.set_value(self._tov, [float(y @ y) ** -0.5])


class PsmCommandSwitch(LeafSystem):
    """Routes the PSM joint command: the stitch executor's while it is active, else teleoperation."""

    def __init__(self):
        super().__init__()
        self._teleop = self.DeclareVectorInputPort("teleop_command", 12)
        self._stitch = self.DeclareVectorInputPort("stitch_command", 12)
        self._active = self.DeclareVectorInputPort("stitch_active", 1)
        self.DeclareVectorOutputPort("psm_desired_state", 12, self._calc)

    def _calc(self, context, output):
        if self._active.Eval(context)[0] > 0.5:
            output.SetFromVector(self._stitch.Eval(context))
        else:
            output.SetFromVector(self._teleop.Eval(context))


__all__ = ["StitchExecutor", "PsmCommandSwitch"]
