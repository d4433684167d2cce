"""The vision needle tracker: true needle pose in, a camera-rate estimate out."""


from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_suture._checks import integer_in, number_in, numbers, numbers_in
from drake_suture.kinematics.spatial import rotation_exp


@dataclass
class TrackerConfig:
    """Camera model of the needle tracker.

    Attributes:
      period: camera frame period [s] (default 33 ms ≈ 30 Hz; a multiple of the plant step).
      latency: delay from capture to output [s], a multiple of ``period`` (>= 0).
      position_noise: standard deviation of the position error per axis [m].
      rotation_noise: standard deviation of the rotation error per axis [rad].
      seed: the noise generator's seed.
      dropouts: spans ``[t_start, t_end]`` [s] with no new measurement.
      nan_spans: spans whose measurements are NaN (a tracker that outputs garbage).
      jumps: ``[t_start, t_end, dx, dy, dz]``: measurements offset by (dx, dy, dz) [m]
        in the world during the span (a sudden mis-detection).
      wrong_frame_spans: spans whose measurements are of the wrong frame — the needle
        tip's (11 cm from the centre, turned 90° about x_N) instead of the centre's.

    Bounds (:meth:`validate`; why: the table in :mod:`drake_suture.scenario`):
    period (0, 0.2] s (a camera of at least 5 Hz); latency [0, 1] s, a multiple of
    the period; position_noise [0, 0.01] m; rotation_noise [0, 0.5] rad; seed an
    integer >= 0; every span's times in [0, 60] s (a run's longest), t_start <= t_end;
    a jump's offsets in [-1, 1] m.
    """

    period: float = 0.033
    latency: float = 0.0
    position_noise: float = 0.0
    rotation_noise: float = 0.0
    seed: int = 0
    dropouts: list[list[float]] = field(default_factory=list)
    nan_spans: list[list[float]] = field(default_factory=list)
    jumps: list[list[float]] = field(default_factory=list)
    wrong_frame_spans: list[list[float]] = field(default_factory=list)

    def validate(self) -> "TrackerConfig":
        """Raises ValueError naming the first bad field (``tracker.<field>``); returns self."""
        from drake_suture.config_check import check_instance

        check_instance(self, "tracker.")
        period = number_in(self.period, "tracker.period", 0.0, 0.2, "s", low_open=True)
        latency = number_in(self.latency, "tracker.latency", 0.0, 1.0, "s")
        k = latency / period
        if abs(k - round(k)) > 1e-9:
            raise ValueError(f"tracker.latency ({latency}) must be a multiple of tracker.period ({period})")
        number_in(self.position_noise, "tracker.position_noise", 0.0, 0.01, "m")
        number_in(self.rotation_noise, "tracker.rotation_noise", 0.0, 0.5, "rad")
        for name in ("dropouts", "nan_spans", "wrong_frame_spans", "jumps"):
            size, what = (5, "[t_start, t_end, dx, dy, dz]") if name == "jumps" else (2, "[t_start, t_end]")
            for i, span in enumerate(getattr(self, name)):
                where = f"tracker.{name}[{i}]"
                try:
                    values = numbers(span, where, size)
                except ValueError as err:
                    raise ValueError(f"tracker.{name} must be {what} lists; {err}") from err
                t0 = number_in(values[0], f"{where} t_start", 0.0, MAX_SPAN_TIME, "s")
                number_in(values[1], f"{where} t_end (t_start <= t_end)", t0, MAX_SPAN_TIME, "s")
                if name == "jumps":
                    numbers_in(values[2:], f"{where} offset", 3, -1.0, 1.0, "m", labels=("dx", "dy", "dz"))
        integer_in(self.seed, "tracker.seed", 0)  # numpy's generator takes no negative seed
        return self


#: The latest time a tracker fault span may name [s]: the longest run (drake_suture.scenario.MAX_SIMULATED_TIME).
MAX_SPAN_TIME = 60.0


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
        self._config = config.validate()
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
