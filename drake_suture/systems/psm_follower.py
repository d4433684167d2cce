"""PSM following at the 1 ms teleoperation rate: MTM → forward map → closed-form PSM IK.

Every ``period`` (1 ms, Table I) the follower reads the MTM state, computes the
handle pose and twist (NumPy kinematics of :mod:`drake_suture.systems.mapping`),
maps them to the gripper frame F_e with the forward map (:meth:`~drake_suture.systems.mapping.MappingParameters.forward_one`),
converts to the dVRK tool-tip pose in the RCM frame (``X_0T = X_W0⁻¹ X_WE X_TE⁻¹``,
as :meth:`drake_suture.scenario.scene.Scene.tool_tip_pose_in_rcm`), and solves the PSM's
closed-form IK on the branch nearest its previous (unsaturated) solution, kept in
discrete state, with the roll joint unwrapped next to it (never wrapped into
[−π, π], so the ±180° roll limit is met where it really is). The velocity
feedforward is ``q̇_d = J_s(q_d)⁻¹ V_T`` (damped least squares) from the mapped
handle twist, clipped to the dVRK velocity limits.

Joint limits (the follower's :class:`~drake_suture.kinematics.psm.JointLimits`, default
Table II) are enforced by saturation: a joint whose solution leaves
its range is commanded at the limit with zero velocity, and its ``saturated``
flag is 1. A pose with no IK solution (tool tip at the RCM, jaw axis through the
RCM) holds the previous command and sets ``ik_unreachable``.

The update is one compiled call (:func:`drake_suture.systems.follower_law.follower_step`, the
plain-float operations of the forward map, the tool tip, :func:`~drake_suture.kinematics.psm.ik_pose`
and :func:`~drake_suture.kinematics.psm.jacobian_at` in order).

The output ``psm_desired_state`` (12: q_d, v_d) feeds
``plant.get_desired_state_input_port(psm)`` (Drake's implicit joint PD on the
SAP-family discrete plant).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from drake_suture.kinematics import mtm, psm
from drake_suture._checks import finite_array, finite_floats
from drake_suture.systems.arguments import positive_period
from drake_suture.kinematics.spatial import matrix_of_pose12, pose12, rotate12
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.systems import follower_law
from drake_suture.systems.mapping import MappingParameters, default_mapping


#: Speed bound of the command: 95 % of the dVRK joint velocity limits, leaving the
#: joint PD room to overshoot a violent command without exceeding the limits.
COMMAND_SPEED_LIMITS = 0.95 * psm.VELOCITY_LIMITS
#: Time constant [s] with which the command closes on the IK solution.
COMMAND_TIME_CONSTANT = 0.01
#: Command acceleration bounds: ten times the dVRK's joint-trajectory accelerations
#: (90°/s² joints 1–2, 0.2 m/s² insertion, 720°/s² wrist), within the joint PD's reach.
ACCELERATION_LIMITS = 10.0 * np.array([np.deg2rad(90), np.deg2rad(90), 0.2, np.deg2rad(720), np.deg2rad(720),
                                       np.deg2rad(720)])


class PsmFollower(LeafSystem):
    """Teleoperation of the PSM by the MTM (see the module docstring).

    Args:
      scene: the :class:`~drake_suture.scenario.scene.Scene` (its ``X_W_RCM`` and ``X_TE`` are read once).
      mapping: :class:`MappingParameters` (default :func:`default_mapping`).
      q_initial: PSM configuration the first IK continues from (default zeros).
      period: update period [s] (default 0.001).
      X_W_Mtm: pose of the MTM base (DH frame 0) in the world.
      damping: damped-least-squares damping of the velocity feedforward.
      limits: the joint limits the command saturates at (default Table II, ``psm.PAPER``).

    Ports:
      inputs ``mtm_state`` (14), ``hold`` (1, optional: > 0.5 keeps the last commanded pose, at rest);
      outputs ``psm_desired_state`` (12: q_d, v_d), ``saturated`` (6, 1.0 where the
      joint is held at a limit), ``ik_unreachable`` (1).
    """

    def __init__(self, scene, mapping: MappingParameters | None = None, q_initial=None, period: float = 0.001,
                 X_W_Mtm: RigidTransform = X_W_MTM, damping: float = psm.DLS_DAMPING,
                 limits: psm.JointLimits = psm.PAPER):
        super().__init__()
        self.set_name("psm_follower")
        if not (hasattr(scene, "X_W_RCM") and hasattr(scene, "X_TE")):
            raise ValueError(f"scene must be a drake_suture.scenario.scene.Scene; got {type(scene).__name__}")
        self._mapping = mapping if mapping is not None else default_mapping()
        if not isinstance(self._mapping, MappingParameters):
            raise ValueError(f"mapping must be a MappingParameters; got {type(mapping).__name__}")
        period = positive_period(period)
        if not isinstance(X_W_Mtm, RigidTransform):
            raise ValueError(f"X_W_Mtm must be a pydrake RigidTransform; got {type(X_W_Mtm).__name__}")
        q0 = np.zeros(psm.NUM_JOINTS) if q_initial is None else finite_array(q_initial, "q_initial")
        if q0.shape != (psm.NUM_JOINTS,):
            raise ValueError(f"q_initial must have shape (6,); got {q0.shape}")
        self._damping = float(finite_array(damping, "damping"))
        if self._damping < 0:
            raise ValueError(f"damping must be >= 0; got {self._damping}")
        if not isinstance(limits, psm.JointLimits):
            raise ValueError(f"limits must be a drake_suture.kinematics.psm.JointLimits; got {type(limits).__name__}")
        self._period = period
        # the constants of the 1 ms path as plain floats (see drake_suture.kinematics.spatial.pose12)
        self._tool = scene.tool()
        self._X_W_Mtm12 = pose12(X_W_Mtm.GetAsMatrix4())
        # per joint: lower and upper limit, velocity limit, command speed cap, command velocity change per period
        self._joint_bounds = tuple(zip(limits.lower.tolist(), limits.upper.tolist(),
                                       psm.VELOCITY_LIMITS.tolist(), COMMAND_SPEED_LIMITS.tolist(),
                                       (period * ACCELERATION_LIMITS).tolist()))
        # the same update compiled (follower_law), from the measured handle pose and twist
        m = self._mapping
        self._compiled = (np.array(m._Rc_T9), np.array(m._x_c3), float(m.scale), np.array(self._tool.X_ET12),
                          np.array(self._tool.X_0W12), self._damping ** 2, np.array(self._joint_bounds),
                          float(period), float(COMMAND_TIME_CONSTANT), follower_law.DH_ROWS)
        follower_law.warm_up()  # (loaded from the cache now, at build, not in the loop's first step)

        self._mtm_in = self.DeclareVectorInputPort("mtm_state", 14)
        # Optional: while ``hold`` reads > 0.5 (the stitch executor drives the PSM, or the operator
        # is away) the follower keeps its last commanded pose, at zero velocity, and skips the IK.
        self._hold_in = self.DeclareVectorInputPort("hold", 1)
        # Optional: the handle's pose and twist as the station measures them (``mtm.measured_cp``,
        # ``mtm.measured_cv``); unconnected, the MTM's kinematics gives them from ``mtm_state``.
        self._pose_in = self.DeclareAbstractInputPort("handle_pose", AbstractValue.Make(RigidTransform()))
        self._twist_in = self.DeclareVectorInputPort("handle_velocity", 6)
        self._q_ik = self.DeclareDiscreteState(q0)  # last unsaturated IK solution (branch memory)
        self._desired = self.DeclareDiscreteState(np.concatenate([limits.clip(q0),
                                                                  np.zeros(6)]))
        self._sat = self.DeclareDiscreteState(6)
        self._unreachable = self.DeclareDiscreteState(1)
        for name, state in (("psm_desired_state", self._desired), ("saturated", self._sat),
                            ("ik_unreachable", self._unreachable)):
            self.DeclareStateOutputPort(name, state)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

    @property
    def mapping(self) -> MappingParameters:
        return self._mapping

    def tool_tip_target(self, q_m, v_m) -> tuple[np.ndarray, np.ndarray]:
        """Tool-tip pose X_0T (4×4) and twist ``[v; ω]`` (RCM frame) commanded by the MTM state."""
        q_m, v_m = finite_array(q_m, "q_m"), finite_array(v_m, "v_m")
        if q_m.shape != (7,) or v_m.shape != (7,):
            raise ValueError(f"q_m and v_m must have shape (7,); got {q_m.shape} and {v_m.shape}")
        X_0T, V_0T = self._target(q_m.tolist(), v_m.tolist())
        return matrix_of_pose12(X_0T), np.array(V_0T)

    def _target(self, q_m: list, v_m: list) -> tuple[tuple, list]:
        """:meth:`tool_tip_target` in plain floats: X_0T as a 12-tuple, the twist as 6 floats.

        Handle pose and twist ``V_WM = J_WM q̇_m`` (MTM kinematics), the forward map
        (eq. 18 inverted: ``R_WE = R_cᵀ R_WM``, ``p_WE = scale R_cᵀ (p_WM − x_c)``,
        ``v = scale R_cᵀ v_m``, ``ω = R_cᵀ ω_m``), then ``X_0T = X_0W X_WE X_ET`` with the
        tool-tip velocity ``v_T = v_E + ω × (p_T − p_E)``.
        """
        return self._forward_map(*self._handle(q_m, v_m))

    def _handle(self, q_m: list, v_m: list) -> tuple[tuple, tuple]:
        """The handle's pose (12-tuple) and twist ``V_WM = J_WM q̇_m`` ([v; ω], world) at the MTM state."""
        frames = mtm.chain(q_m, self._X_W_Mtm12)
        vx = vy = vz = wx = wy = wz = 0.0
        for (jx, jy, jz, kx, ky, kz), qd in zip(mtm.jacobian_columns(frames), v_m):
            vx += jx * qd
            vy += jy * qd
            vz += jz * qd
            wx += kx * qd
            wy += ky * qd
            wz += kz * qd
        return frames[7], (vx, vy, vz, wx, wy, wz)

    def _forward_map(self, X_WM: tuple, V_WM) -> tuple[tuple, list]:
        """The forward map of the handle pose ``X_WM`` (12-tuple) and twist ``V_WM`` ([v; ω],
        world) to the tool-tip pose X_0T (12-tuple) and twist (RCM frame)."""
        X_WE, (vx, vy, vz, wx, wy, wz) = self._mapping.forward_one(X_WM, V_WM)
        X_WT, X_0T = self._tool.tool_tip_poses12(X_WE)
        rx, ry, rz = X_WT[9] - X_WE[9], X_WT[10] - X_WE[10], X_WT[11] - X_WE[11]
        v_T = (vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx))
        X_0W = self._tool.X_0W12
        return X_0T, list(rotate12(X_0W, v_T) + rotate12(X_0W, (wx, wy, wz)))

    def _update(self, context, discrete_state):
        if self._hold_in.HasValue(context) and self._hold_in.Eval(context)[0] > 0.5:
            desired = context.get_discrete_state(self._desired).get_value()
            if np.any(desired[6:] != 0.0):  # hold the last commanded pose, at rest
                discrete_state.set_value(self._desired, np.r_[desired[:6], np.zeros(6)])
            return
        if self._pose_in.HasValue(context):
            X_WM = pose12(self._pose_in.Eval(context).GetAsMatrix4())
            V_WM = finite_floats(self._twist_in.Eval(context).tolist(), "handle_velocity")
            finite_floats(X_WM, "handle_pose")
        else:
            x = finite_array(self._mtm_in.Eval(context), "mtm_state").tolist()
            X_WM, V_WM = self._handle(x[:7], x[7:])
        # The forward map, the tool tip, the IK on the branch nearest the last solution, the velocity
        # feedforward q̇ = J⁺ V (damped least squares, J at the IK's verifying frames) and the dVRK's
        # joint velocity limits with bounded acceleration: the command velocity is the feedforward
        # plus a correction of the remaining error (time constant COMMAND_TIME_CONSTANT), clipped to
        # v_max and changed by at most a_max·period per update, so that a violent hand motion cannot
        # make the joint PD saturate and overshoot the velocity limit; a joint whose IK solution
        # leaves its range is commanded at the limit, with zero feedforward (follower_law, compiled).
        status, q, desired, sat = follower_law.follower_step(
            np.array(X_WM), np.array(V_WM), np.array(context.get_discrete_state(self._q_ik).get_value(), dtype=float),
            np.array(context.get_discrete_state(self._desired).get_value(), dtype=float), *self._compiled)
        if status != 0:  # no IK solution: hold the last command, at rest
            discrete_state.set_value(self._unreachable, [1.0])
            desired = context.get_discrete_state(self._desired).get_value().copy()
            desired[6:] = 0.0
            discrete_state.set_value(self._desired, desired)
            return
        discrete_state.set_value(self._q_ik, q)
        discrete_state.set_value(self._desired, desired)
        discrete_state.set_value(self._sat, sat)
        discrete_state.set_value(self._unreachable, [0.0])


__all__ = ["PsmFollower"]
