"""The grasp optimizer as a Drake system: projected gradient descent on the 5 ms clock."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.kinematics import grasp, psm
from drake_suture.kinematics.grasp import DescentSettings, DescentState, GraspProblem
from drake_suture.kinematics.needle import grasp_transform
from drake_suture.systems.scratch import DeclareScratch
from drake_suture.scenario.scene import Scene, StitchPoints

#: Status codes on the ``status`` output port.
STATUS_CODES = {
    grasp.RUNNING: 0,
    grasp.CONVERGED: 1,
    grasp.STEP_TOLERANCE: 2,
    grasp.ITERATION_LIMIT: 3,
    grasp.INFEASIBLE_START: 4,
    grasp.LINE_SEARCH_FAILED: 5,
}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}  # code -> status

# Layout of the discrete state vector.
_Z, _COST, _GRAD, _STEP, _ITER, _STATUS, _STITCH = slice(0, 2), 2, slice(3, 5), 5, 6, 7, slice(8, 17)
_STATE_SIZE = 17


def _stitch_vector(points: StitchPoints) -> np.ndarray:
    return np.concatenate([points.p_i, points.p_e, points.c]).astype(float)


class GraspOptimizer(LeafSystem):
    """Optimizes the grasp ``z`` a few iterations per guidance tick, warm-started.

    Every ``period`` (5 ms) it runs up to ``iterations_per_tick`` projected-gradient
    iterations of :mod:`drake_suture.kinematics.grasp` from the ``z`` in its state, so it
    converges over a few ticks, and restarts (from the current ``z``) when the
    stitch on its ``stitch`` input changes. ``H`` depends on the stitch only; the
    tracked needle pose places the grasp in the world.

    Input ports:
      needle_pose: ``RigidTransform`` ``X_WN`` of the needle (tracked estimate).
      stitch: optional 9-vector ``[p_i, p_e, c]`` (world, m); unconnected, the
        scene's stitch is used.
    Output ports:
      grasp (2): ``z = [n, α]``; cost (1): ``H(z)`` (+inf if infeasible);
      grasp_pose_desired: ``RigidTransform`` ``x_g,d = X_WN · X_NG(z)`` of F_e;
      valid (1): 1 when ``H(z)`` is finite and the needle pose is finite, else 0;
      status (1): code of :data:`STATUS_CODES`; iterations (1).

    ``limits`` are the PSM joint limits of the cost (eq. 8) and of feasibility
    (default Table II; see :class:`~drake_suture.kinematics.psm.JointLimits`).
    """

    def __init__(self, scene: Scene, period: float = 0.005, iterations_per_tick: int = 5,
                 settings: DescentSettings = DescentSettings(), num_samples: int = grasp.DEFAULT_NUM_SAMPLES,
                 lam: float = grasp.DEFAULT_LAMBDA, z0=None, limits: psm.JointLimits = psm.PAPER):
        super().__init__()
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be > 0 s; got {period}")
        if not isinstance(iterations_per_tick, (int, np.integer)) or iterations_per_tick < 1:
            raise ValueError(f"iterations_per_tick must be an integer >= 1; got {iterations_per_tick!r}")
        self._scene = scene
        self._settings = settings
        self._num_samples = num_samples
        self._lam = lam
        self._limits = limits
        self._iterations_per_tick = int(iterations_per_tick)
        # per-Context memo of the problems' immutable precomputations, keyed by the stitch
        self._memo = DeclareScratch(self, lambda: {"last": (None, None), "problems": {}}, "grasp problems")

        start = grasp.descent_start(self._problem(_stitch_vector(scene.stitch)),
                                    scene.z0 if z0 is None else z0, settings)
        x0 = np.zeros(_STATE_SIZE)
        self._write(x0, start)
        x0[_STITCH] = _stitch_vector(scene.stitch)
        self._state_index = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

        self._needle_pose = self.DeclareAbstractInputPort("needle_pose", AbstractValue.Make(RigidTransform()))
        self._stitch_in = self.DeclareVectorInputPort("stitch", 9)
        state_only = {self.xd_ticket()}
        self.DeclareVectorOutputPort("grasp", 2, lambda c, o: o.SetFromVector(self._x(c)[_Z]),
                                     prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("cost", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[_COST]),
                                     prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("grasp_pose_desired", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_grasp_pose)
        self.DeclareVectorOutputPort("valid", 1, self._calc_valid)
        self.DeclareVectorOutputPort("status", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[_STATUS]),
                                     prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("iterations", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[_ITER]),
                                     prerequisites_of_calc=state_only)

    # --- helpers ----------------------------------------------------------------------
    def _problem(self, stitch: np.ndarray, context=None) -> GraspProblem:
        """The :class:`GraspProblem` of ``stitch`` (memoized in ``context``'s scratch)."""
        memo = self._memo(context)
        raw = np.asarray(stitch, dtype=float).tobytes()
        if raw == memo["last"][0]:  # the same stitch as the last call (every call of a run)
            return memo["last"][1]
        problems = memo["problems"]
        key = tuple(np.round(stitch, 12))
        if key not in problems:
            scene = dataclasses.replace(
                self._scene, stitch=StitchPoints(list(stitch[:3]), list(stitch[3:6]), list(stitch[6:9])),
                needle_radius=None)
            if len(problems) > 16:
                problems.clear()
            problems[key] = GraspProblem(scene, self._num_samples, self._lam, self._limits)
        memo["last"] = (raw, problems[key])
        return problems[key]

    def _x(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state_index).get_value()

    @staticmethod
    def _read(x: np.ndarray) -> DescentState:
        return DescentState(z=x[_Z].copy(), cost=float(x[_COST]), gradient=x[_GRAD].copy(), step=float(x[_STEP]),
                            iterations=int(x[_ITER]), status=STATUS_NAMES[int(x[_STATUS])])

    @staticmethod
    def _write(x: np.ndarray, state: DescentState) -> None:
        x[_Z] = state.z
        x[_COST] = state.cost
        x[_GRAD] = state.gradient
        x[_STEP] = state.step
        x[_ITER] = state.iterations
        x[_STATUS] = STATUS_CODES[state.status]

    def status_name(self, context) -> str:
        """The optimizer's status as text."""
        return STATUS_NAMES[int(self._x(context)[_STATUS])]

    # --- events and outputs -------------------------------------------------------------
    def _update(self, context, discrete_state):
        x = self._x(context).copy()
        stitch = x[_STITCH]
        if self._stitch_in.HasValue(context):
            new = np.asarray(self._stitch_in.Eval(context), dtype=float)
            if np.all(np.isfinite(new)) and not np.allclose(new, stitch, rtol=0, atol=1e-12):
                stitch = new
                x[_STITCH] = new
                restart = grasp.descent_start(self._problem(new, context), x[_Z], self._settings)
                self._write(x, restart)
        problem = self._problem(stitch, context)
        state = self._read(x)
        for _ in range(self._iterations_per_tick):
            if state.status != grasp.RUNNING:
                break
            state = grasp.descent_iterate(problem, state, self._settings)
        self._write(x, state)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)

    def _calc_grasp_pose(self, context, output):
        X_WN = self._needle_pose.Eval(context).GetAsMatrix4()
        z = self._x(context)[_Z]
        radius = self._problem(self._x(context)[_STITCH], context).radius
        X = X_WN @ grasp_transform(z, radius) if np.all(np.isfinite(X_WN)) else X_WN
        output.set_value(RigidTransform(X) if np.all(np.isfinite(X)) else RigidTransform())

    def _calc_valid(self, context, output):
        X_WN = self._needle_pose.Eval(context).GetAsMatrix4()
        ok = np.isfinite(self._x(context)[_COST]) and np.all(np.isfinite(X_WN))
        output.SetAtIndex(0, 1.0 if ok else 0.0)
