"""The vision needle tracker: true needle pose in, a camera-rate estimate out."""



import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture.scenario.config import TrackerConfig
from drake_suture.kinematics.spatial import rotation_exp


class NeedleTracker(LeafSystem):
    """Samples the needle's true pose at the camera rate, with latency, noise and dropouts.

    Input ``body_poses``: the plant's ``get_body_poses_output_port()``.
    Outputs ``needle_pose_estimate`` (``RigidTransform``: the latest delivered
    measurement) and ``estimate_age`` (1: seconds since that measurement was
    captured; it grows through a dropout). Noise is drawn from a generator seeded
    per frame index (``seed``, frame k), so a run is reproducible and independent
    of how the simulation is stepped.
    """

    def __init__(self, needle_body: RigidBody, config: TrackerConfig = TrackerConfig(),
                 X_WN_initial: RigidTransform = RigidTransform(), radius: float = 0.11):
        super().__init__()
        self._X_N_wrong = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [0.0, radius, 0.0])
        self._config = config  # (validated: its bounds are declared there, the scenario checks them)
        self._body_index = int(needle_body.index())
        self._delay = int(round(config.latency / config.period))
        self._body_poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        # Pending measurements (capture time, pose) not yet delivered, then the delivered one.
        self._queue = self.DeclareAbstractState(AbstractValue.Make([]))
        self._delivered = self.DeclareAbstractState(AbstractValue.Make(X_WN_initial))
        self._capture_time = self.DeclareDiscreteState(BasicVector([0.0]))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._on_frame)
        self.DeclareAbstractOutputPort(
            "needle_pose_estimate", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(c.get_abstract_state(self._delivered).get_value()),
            prerequisites_of_calc={self.abstract_state_ticket(self._delivered)})
        self.DeclareVectorOutputPort("estimate_age", 1, self._calc_age,
                                     prerequisites_of_calc={self.time_ticket(), self.xd_ticket()})

    def in_dropout(self, t: float) -> bool:
        return any(a <= t <= b for a, b in self._config.dropouts)

    def _faulty(self, t: float, X_WN: RigidTransform) -> RigidTransform:
        cfg = self._config
        if any(a <= t <= b for a, b in cfg.nan_spans):
            return _NAN_POSE
        for a, b, dx, dy, dz in cfg.jumps:
            if a <= t <= b:
                X_WN = RigidTransform(X_WN.rotation(), X_WN.translation() + np.array([dx, dy, dz]))
        if any(a <= t <= b for a, b in cfg.wrong_frame_spans):
            X_WN = X_WN @ self._X_N_wrong
        return X_WN

    def _measure(self, t: float, X_WN: RigidTransform) -> RigidTransform:
        cfg = self._config
        X_WN = self._faulty(t, X_WN)
        if cfg.position_noise == 0 and cfg.rotation_noise == 0:
            return X_WN
        if not np.all(np.isfinite(X_WN.GetAsMatrix4())):
            return X_WN
        k = int(round(t / cfg.period))
        rng = np.random.default_rng([cfg.seed, k])
        dp = rng.normal(0.0, cfg.position_noise, 3)
        dr = rng.normal(0.0, cfg.rotation_noise, 3)
        R = RotationMatrix(rotation_exp(dr))
        return RigidTransform(R @ X_WN.rotation(), X_WN.translation() + dp)

    def _on_frame(self, context, state):
        t = context.get_time()
        queue = list(context.get_abstract_state(self._queue).get_value())
        if not self.in_dropout(t):
            X = self._body_poses.Eval(context)[self._body_index]
            queue.append((t, self._measure(t, X)))
        # deliver the newest measurement that has waited out the latency
        ready = [m for m in queue if m[0] <= t - self._delay * self._config.period + 1e-9]
        if ready:
            t_cap, X_meas = ready[-1]
            state.get_mutable_abstract_state(self._delivered).set_value(X_meas)
            state.get_mutable_discrete_state(self._capture_time).SetAtIndex(0, t_cap)
            queue = [m for m in queue if m[0] > t_cap]
        state.get_mutable_abstract_state(self._queue).set_value(queue)

    def _calc_age(self, context, output):
        output.SetAtIndex(0, context.get_time() - context.get_discrete_state(self._capture_time).GetAtIndex(0))


# A measurement of garbage (RigidTransform does not validate in release builds).
_NAN_POSE = RigidTransform(np.full((4, 4), np.nan))
