"""The task's supervisor: the phase of the suture in the Context, the grasp, and who commands the PSM.

Phases (:data:`PHASES`): ``reach`` → ``align`` → ``stitch`` → ``settle`` → ``done``, or
``no_grasp`` when the reach times out. The only state the supervisor keeps is the
grasp, latched in discrete state at the 5 ms tick it happens (``[grasped, t_grasp,
n, α, q]``, ``q`` the PSM's configuration then); the rest of the phase follows from
it, the stitch executor's outputs and the time:

- ``reach``: not grasped and ``t < reach_timeout``;
- ``align``: grasped, the stitch executor not yet stitching (it brings the needle
  onto the stitch's start pose);
- ``stitch``: stitching, progress below 1;
- ``settle``: the stitch done, until ``stitch_end_time + settle_time``;
- ``done`` then; ``no_grasp`` once ``t >= reach_timeout`` without a grasp.

The grasp (paper Sec. II): at each ``period`` tick during the reach, the gripper
frame F_e is projected onto the needle's grasp manifold (``project_grasp``); the
gripper closes when the jaws are within ``position_tolerance`` and
``angle_tolerance`` of the manifold and slower than ``speed_tolerance``. From that
tick on ``grasp_command`` (the latch) says so with the grasp ``z`` and the PSM
configuration ``q`` at the grasp: the stitch executor starts from it,
``stitch_active`` holds the teleoperation and the guidance, and ``control_mode``
switches Drake's ``PortSwitch`` from the follower's command to the executor's — at the
grasp tick itself already (feedthrough), since the plant's step from that tick reads
it before the latch is written. What only the outside
can do — lock the needle's joint into the jaws, a change to the plant's Context —
a simulator monitor does when ``grasp_command`` first reads 1 (see
:mod:`drake_suture.run`).

The latch is a periodic *unrestricted* update (the book's ``Planner`` pattern): the
discrete plant advances its state in an unrestricted update too, and Drake runs all
unrestricted updates of a time together, before the discrete ones — so the latch
reads the measured state at the grasp tick itself, as the plant does, and the
stitch executor (a discrete update) starts from exactly that configuration.

Inputs: ``gripper_pose`` (RigidTransform, world), ``gripper_velocity`` (6, ``[v; ω]``
world), ``needle_pose`` (RigidTransform, world), ``psm_state`` (12), ``stitching`` (1),
``stitch_progress`` (1), ``stitch_end_time`` (1) — the station's
``psm.measured_cp``, ``psm.measured_cv``, ``needle.measured_cp``, ``psm.measured_js``
and the stitch executor's outputs.
Optional input ``mtm_gripper`` (1, rad: the MTM gripper's angle, CRTK ``gripper/measured_js``,
:data:`~drake_suture.kinematics.mtm.GRIPPER_OPEN` open, ``GRIPPER_CLOSED`` closed): when
connected, the jaws close only on the operator's close command — the gripper pinched to
``GRIPPER_CLOSED`` (the dVRK's zero: gripper and jaws closed) while the jaws are open. At that
tick a grasp within the tolerances is latched; outside them the jaws close on nothing, as a real
gripper would: counted in ``jaws``, and closed until the gripper opens past
:data:`REOPEN_ANGLE`, when another pinch may close them. Unconnected, the jaws close as soon as the
tolerances hold (an agent of :mod:`drake_suture.gym`).

Optional input ``operator_present`` (1: the console's operator-present sensor; unconnected:
present). While it reads 0 no pinch closes the jaws, the teleoperation holds
(``teleop_hold``) and no stitch starts (``stitch_command`` reads no grasp, so the executor
waits); a carry or a stitch already under way comes to rest and holds (the executor reads the
``operator_present`` output: :class:`~drake_suture.systems.stitch.StitchExecutor`).

Outputs: ``phase`` (1, the index in :data:`PHASES`), ``grasp_command`` (10: the latch
``[grasped, t_grasp, n, α, q]``; ``q`` NaN for a run that starts grasped: the executor
takes the initial state), ``stitch_active`` (1), ``control_mode`` (InputPortIndex: the PortSwitch's teleoperation or
stitch input), ``grasp_check`` (6: ``[position error m, angle error rad, speed m/s, ready, n, α]``
at the ticks of the reach — the projection of the jaws onto the needle — NaN elsewhere; ``ready``
counts the close command too), ``done`` (1), ``stitch_command`` (10: ``grasp_command`` while the
operator is present, zeros while away: the executor's start), ``teleop_hold`` (1: grasped, or the
operator away), ``operator_present`` (1), ``jaws`` (3: ``[closed on nothing, closes on nothing so
far, gripper angle rad]``, the angle NaN without a gripper).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, InputPortIndex, LeafSystem, ValueProducer

from drake_suture.kinematics.mtm import GRIPPER_CLOSED, GRIPPER_OPEN
from drake_suture.kinematics.needle import project_grasp

#: The task's phases, by index (the ``phase`` output).
PHASES = ("reach", "align", "stitch", "settle", "done", "no_grasp")
REACH, ALIGN, STITCH, SETTLE, DONE, NO_GRASP = range(len(PHASES))
#: ``control_mode`` values: the PortSwitch's input indices (its port 0 is the selector; the
#: teleoperation and the stitch inputs are declared in this order after it).
TELEOP_PORT, STITCH_PORT = 1, 2

#: The jaws that closed on nothing open again once the gripper opens past this angle [rad].
REOPEN_ANGLE = GRIPPER_OPEN / 4.0

_GRASPED, _T, _N, _ALPHA, _Q = 0, 1, 2, 3, slice(4, 10)
_EMPTY, _MISSES = 0, 1
_NAN4 = (math.nan,) * 4


class Supervisor(LeafSystem):
    """The suture task's phase, grasp detection and command routing (see the module docstring).

    Args:
      radius: needle radius [m].
      period: the tick of the grasp check [s] (the guidance rate, 5 ms).
      position_tolerance [m], angle_tolerance [rad], speed_tolerance [m/s]: the grasp's.
      reach_timeout [s]: the reach ends in ``no_grasp`` then.
      settle_time [s]: simulated after the stitch ends.
      start_grasp: ``[n, α]`` when the run starts grasped (experiments 1 and 2), else None.
    """

    def __init__(self, radius: float, period: float = 0.005, position_tolerance: float = 0.002,
                 angle_tolerance: float = 0.15, speed_tolerance: float = 0.01, reach_timeout: float = 6.0,
                 settle_time: float = 0.2, start_grasp=None):
        super().__init__()
        for name, value in (("radius", radius), ("period", period), ("position_tolerance", position_tolerance),
                            ("angle_tolerance", angle_tolerance), ("speed_tolerance", speed_tolerance),
                            ("reach_timeout", reach_timeout)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0; got {value}")
        if not (np.isfinite(settle_time) and settle_time >= 0):
            raise ValueError(f"settle_time must be >= 0 s; got {settle_time}")
        self._radius = float(radius)
        self._period = float(period)
        self._tol = (float(position_tolerance), float(angle_tolerance), float(speed_tolerance))
        self._timeout = float(reach_timeout)
        self._settle = float(settle_time)
        latch0 = [0.0] * 10
        if start_grasp is not None:
            z = np.asarray(start_grasp, dtype=float)
            latch0 = [1.0, 0.0, float(z[0]), float(z[1])] + [math.nan] * 6
        self._gripper = self.DeclareAbstractInputPort("gripper_pose", AbstractValue.Make(RigidTransform()))
        self._velocity = self.DeclareVectorInputPort("gripper_velocity", 6)
        self._needle = self.DeclareAbstractInputPort("needle_pose", AbstractValue.Make(RigidTransform()))
        self._psm_state = self.DeclareVectorInputPort("psm_state", 12)
        self._stitching, self._progress, self._end, self._close = (
            self.DeclareVectorInputPort(name, 1)
            for name in ("stitching", "stitch_progress", "stitch_end_time", "mtm_gripper"))
        self._present = self.DeclareVectorInputPort("operator_present", 1)
        self._latch = self.DeclareDiscreteState(BasicVector(latch0))
        self._jaws = self.DeclareDiscreteState(2)  # [closed on nothing, closes on nothing so far]
        self._check = self.DeclareCacheEntry(
            "grasp check", ValueProducer(allocate=lambda: AbstractValue.Make(()), calc=self._calc_check),
            prerequisites_of_calc={self.time_ticket(), self._gripper.ticket(), self._velocity.ticket(),
                                   self._needle.ticket()})
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        person = {self._close.ticket(), self._present.ticket()}
        latched = {self.xd_ticket(), self.time_ticket(), self._check.ticket()} | person
        self.DeclareStateOutputPort("grasp_command", self._latch)
        self.DeclareVectorOutputPort("stitch_active", 1, lambda c, o: o.SetAtIndex(0, self._grasped(c)),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort("control_mode", lambda: AbstractValue.Make(InputPortIndex(TELEOP_PORT)),
                                       self._calc_control_mode, prerequisites_of_calc=latched)
        self.DeclareVectorOutputPort("grasp_check", 6, lambda c, o: o.SetFromVector(self._check_at_tick(c)),
                                     prerequisites_of_calc=latched)
        self.DeclareVectorOutputPort("stitch_command", 10, self._calc_stitch_command,
                                     prerequisites_of_calc={self.xd_ticket(), self._present.ticket()})
        self.DeclareVectorOutputPort("teleop_hold", 1, lambda c, o: o.SetAtIndex(0, float(
            self._grasped(c) > 0.5 or not self.present(c))), prerequisites_of_calc={self.xd_ticket(), self._present.ticket()})
        self.DeclareVectorOutputPort("operator_present", 1, lambda c, o: o.SetAtIndex(0, float(self.present(c))),
                                     prerequisites_of_calc={self._present.ticket()})
        self.DeclareVectorOutputPort("jaws", 3, self._calc_jaws, prerequisites_of_calc={self.xd_ticket(),
                                                                                        self._close.ticket()})
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetAtIndex(0, float(self.phase(c))),
                                     prerequisites_of_calc={self.all_sources_ticket()})
        self.DeclareVectorOutputPort("done", 1, lambda c, o: o.SetAtIndex(0, float(c.get_time() >= self.end_time(c) - 1e-12)),
                                     prerequisites_of_calc={self.all_sources_ticket()})

    # --- the grasp check -------------------------------------------------------------------
    def _at_tick(self, t: float) -> bool:
        k = t / self._period
        return abs(k - round(k)) < 1e-6

    def _calc_check(self, context, value):
        X_WE = self._gripper.Eval(context)
        X_WN = self._needle.Eval(context)
        z, e_p, e_a = project_grasp((X_WN.inverse() @ X_WE).GetAsMatrix4(), self._radius)
        v = self._velocity.Eval(context)
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        tol_p, tol_a, tol_v = self._tol
        ready = e_p < tol_p and e_a < tol_a and speed < tol_v
        value.set_value((float(e_p), float(e_a), float(speed), 1.0 if ready else 0.0, float(z[0]), float(z[1])))

    def _check_at_tick(self, context) -> tuple:
        """The grasp check ``(e_p, e_a, speed, ready, n, α)`` at a tick of the reach; NaN (not ready) elsewhere."""
        latch = context.get_discrete_state(self._latch).get_value()
        t = context.get_time()
        if latch[_GRASPED] > 0.5 or not self._at_tick(t) or t > self._timeout + 1e-9:
            return _NAN4 + (math.nan, math.nan)
        check = self._check.Eval(context)
        if check[3] > 0.5 and not self._closing(context):
            return check[:3] + (0.0,) + check[4:]  # within tolerance, but nobody closes the jaws
        return check

    def present(self, context) -> bool:
        """Whether the operator is at the console (``operator_present``; unconnected: yes)."""
        return not self._present.HasValue(context) or self._present.Eval(context)[0] > 0.5

    def _closing(self, context) -> bool:
        """Whether the operator closes the jaws now: at the console, the gripper pinched while the
        jaws are open (without a gripper: always)."""
        if not self.present(context):
            return False
        if not self._close.HasValue(context):
            return True
        empty = context.get_discrete_state(self._jaws).GetAtIndex(_EMPTY) > 0.5
        return not empty and self._close.Eval(context)[0] <= GRIPPER_CLOSED + 1e-9

    def _update(self, context, state):
        latch = context.get_discrete_state(self._latch).get_value()
        if latch[_GRASPED] > 0.5:
            return
        jaws = context.get_discrete_state(self._jaws).get_value()
        if jaws[_EMPTY] > 0.5 and self._close.HasValue(context) and self._close.Eval(context)[0] > REOPEN_ANGLE:
            state.get_mutable_discrete_state(int(self._jaws)).SetAtIndex(_EMPTY, 0.0)  # the gripper opened
            return
        check = self._check_at_tick(context)
        if check[3] > 0.5:
            q = self._psm_state.Eval(context)[:6]
            state.get_mutable_discrete_state(int(self._latch)).SetFromVector(
                np.r_[1.0, context.get_time(), check[4], check[5], q])
        elif self._close.HasValue(context) and np.isfinite(check[0]) and self._closing(context):
            # the pinch outside the tolerances: the jaws close on nothing
            state.get_mutable_discrete_state(int(self._jaws)).SetFromVector([1.0, jaws[_MISSES] + 1.0])

    # --- outputs ---------------------------------------------------------------------------------
    def _grasped(self, context) -> float:
        return float(context.get_discrete_state(self._latch).GetAtIndex(_GRASPED) > 0.5)

    def _calc_stitch_command(self, context, output):
        latch = context.get_discrete_state(self._latch).get_value()
        output.SetFromVector(latch if self.present(context) else np.zeros(10))

    def _calc_jaws(self, context, output):
        jaws = context.get_discrete_state(self._jaws).get_value()
        angle = float(self._close.Eval(context)[0]) if self._close.HasValue(context) else math.nan
        output.SetFromVector([jaws[_EMPTY], jaws[_MISSES], angle])

    def _calc_control_mode(self, context, output):
        """The stitch once grasped — from the grasp tick on (feedthrough: the check at the tick)."""
        stitch = self._grasped(context) > 0.5 or self._check_at_tick(context)[3] > 0.5
        output.set_value(InputPortIndex(STITCH_PORT if stitch else TELEOP_PORT))

    def end_time(self, context) -> float:
        """When the run ends [s]: the reach timeout before a grasp, then the stitch's end plus
        ``settle_time`` (inf while the executor has not started)."""
        if context.get_discrete_state(self._latch).GetAtIndex(_GRASPED) < 0.5:
            return self._timeout
        return self._end.Eval(context)[0] + self._settle

    def phase(self, context) -> int:
        """The task's phase (an index into :data:`PHASES`) in ``context``."""
        t = context.get_time()
        done = t >= self.end_time(context) - 1e-12
        if context.get_discrete_state(self._latch).GetAtIndex(_GRASPED) < 0.5:
            return NO_GRASP if done else REACH
        if self._stitching.Eval(context)[0] < 0.5:
            return ALIGN
        if self._progress.Eval(context)[0] < 1.0:
            return STITCH
        return DONE if done else SETTLE

    def grasp(self, context):
        """``(t_grasp, z)`` of the latched grasp, or None."""
        latch = context.get_discrete_state(self._latch).get_value()
        return (float(latch[_T]), latch[_N:].copy()) if latch[_GRASPED] > 0.5 else None


__all__ = ["Supervisor", "PHASES", "REOPEN_ANGLE", "REACH", "ALIGN", "STITCH", "SETTLE", "DONE", "NO_GRASP", "TELEOP_PORT",
           "STITCH_PORT"]
