"""The scenario of a full run: dataclasses, validation and YAML loading.

The diagram a scenario describes is built by
:func:`drake_suture.diagram.MakeSutureDiagram` (on the station of
:func:`drake_suture.station.MakeDvrkStation`).

Bounds checked at validation. Every magnitude a scenario, a scene or the
``step-response`` command takes has a range, chosen so that a run means
something physically, stays numerically sound on the 1 ms plant, and ends: a
run's simulated time — the reach (up to ``reach_timeout``; none when
``start_grasped``), the alignment (0.25 s; up to 5 s when ``scene.needle_pose``
places the needle away from the stitch's start), ``scene.stitch_duration`` and
``settle_time`` — is at most :data:`MAX_SIMULATED_TIME` = 60 s (a run goes on past its bound,
up to that, while the operator's absences hold its stitch). A value outside
its range is a ``ValueError`` naming the field and the range, raised before
anything is built. Each field declares its range and why in its dataclass field
(:mod:`drake_suture.scenario.bounds`); ``python -m drake_suture.scenario bounds`` prints them
all (the table in docs/scenarios.md). The ``step-response`` command's own ranges
(``(`` open, ``[`` closed):

=================================  =========================  ==========================================
option                             range                      why
=================================  =========================  ==========================================
step-response --force              |f| ≤ 20 N                 a firm push on the handle (the MTM's
                                                              motors saturate well below)
step-response --torque             |τ| ≤ 2 N·m                likewise on the wrist
step-response --duration           [1, 20] s                  the 1 s deviation window; the response
                                                              settles in about 1 s
step-response --time-step          [0.0001, 0.002] s          as plant_time_step
step-response --observer-gain      (0, 2/time_step) 1/s       the discrete observer's stability
=================================  =========================  ==========================================

Types. ``validate()`` (here, :meth:`Scene.validate`, :meth:`TrackerConfig.validate`,
:meth:`OperatorConfig.validate`, :meth:`WrenchLimits.validate`) first checks
every field's Python type against the dataclass's hints
(:func:`~drake_suture.scenario.fields.check_instance`): ``None`` for a section, a
string or a bool for a number, a mapping for a list are a ``ValueError`` naming
the field, never an ``AttributeError`` or ``TypeError`` from inside.

This module is YAML-typed: no ``from __future__ import annotations`` here.
"""

import dataclasses
import math
import typing
from importlib import resources

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform

from drake_suture.kinematics import alignment, psm
from drake_suture.kinematics.profiles import STITCH_PROFILES, TimeLaw
from drake_suture._checks import magnitude, number_in, numbers, numbers_in
from drake_suture.scenario.bounds import Bound, check_bounds, contents, entry, leaf_fields
from drake_suture.scenario.fields import check_instance
from drake_suture.kinematics.grasp import DEFAULT_LAMBDA, DEFAULT_NUM_SAMPLES
from drake_suture.kinematics.needle import check_grasp
from drake_suture.scenario.scene import MAX_STITCH_DURATION, Scene

#: A run's simulated time is at most this [s]: the reach (``reach_timeout``; none when
#: ``start_grasped``), the alignment, the stitch and the settling (see the module docstring).
MAX_SIMULATED_TIME = 60.0
#: The post-grasp alignment [s]: the :class:`StitchExecutor`'s default ``align_time``, which
#: :func:`MakeSutureDiagram` uses (its shortest; the longest is :meth:`SutureScenario.align_time_bound`).
ALIGN_TIME = 0.25
#: The longest alignment [s] when the needle lies away from the stitch's start (``scene.needle_pose``):
#: carrying it across the whole joint range at 95 % of the velocity limits takes at most 4 s (joint 2's
#: 180° at 90°/s on a minimum-jerk profile, 15/8 · π / (0.95 · π/2)), see :mod:`drake_suture.kinematics.alignment`.
MAX_ALIGN_TIME = 5.0
#: Forces a simulated hand adds (shove, oscillation) are at most this [N]: a hard human push.
MAX_HAND_FORCE = 50.0
#: The latest time a tracker fault span may name [s]: the longest run.
MAX_SPAN_TIME = MAX_SIMULATED_TIME
#: How the stitch's duration is chosen (``stitch_timing``).
STITCH_TIMINGS = ("fixed", "velocity_limited")


@dataclasses.dataclass
class OperatorConfig:
    """The simulated surgeon (see :class:`~drake_suture.systems.human.HumanOperator`).

    Attributes:
      intended_grasp: the grasp ``[n, α]`` the operator would choose by eye; the hand
        reaches for the MTM pose that puts the gripper there.
      stiffness, damping: hand impedance ``[translational, rotational]``.
      integral_gain: the hand's persistence gain ``[N/(m·s), N·m/(rad·s)]`` (see
        :class:`~drake_suture.systems.human.HumanOperator`: the rotational default sits a factor
        4 inside the stability bound against the rendered guidance impedance).
      reach_duration: minimum-jerk reach time [s]; start_time: when it starts [s].
      compliance: how far the operator yields to the force cues, along the needle: its goal
        moves from its intended grasp toward the grasp the cues point at, to the fraction
        ``compliance`` of the way (0 ignores them, 1 goes all the way). It applies to guided
        runs: without guidance (``guidance: false``) there are no cues to yield to,
        and the operator reaches for its own intended grasp (compliance 0).
      yield_time: the time constant of that yield [s] while the cue is felt.
      hand_position_error [m], hand_rotation_error [rad]: where the operator's hand puts the
        gripper relative to where it intends, a fixed offset in the gripper frame F_e
        (translation; rotation vector).
      tremor_amplitude [N], seed: optional seeded tremor.
      tremor_band: ``[low, high]`` the tremor's frequency band [Hz] (0 < low <= high).
      shove: ``[t_start, duration, fx, fy, fz]`` extra force [N] (empty: none);
      let_go_time: the hand lets go of the handle then [s] (None: never);
      absent_spans: ``[start, end]`` spans [s] away from the console (``console.operator_present`` 0);
      pinch_speed: the hand pinches the MTM gripper when the handle, having moved faster, slows below it [m/s];
      oscillation: ``[t_start, t_end, amplitude N, frequency Hz, ax, ay, az]``.

    Ranges: each field declares its own (``python -m drake_suture.scenario bounds``).
    """

    intended_grasp: typing.List[float] = entry(
        default_factory=lambda: [0.15, 0.0], unit="[1, rad]", what="the grasp the operator would choose by eye",
        bound=Bound(text="eq. 12's box: n in [0, 1], α in [-π/2, π/2]", why="the needle's wire from tail to tip"))
    stiffness: typing.List[float] = entry(
        default_factory=lambda: [300.0, 1.0], unit="N/m, N·m/rad", what="the hand's impedance",
        bound=Bound(0.0, [5000.0, 20.0], ["N/m", "N*m/rad"], low_open=True, size=2,
                    labels=("translational", "rotational"),
                    why="a human hand's endpoint stiffness (0.2–4 kN/m; wrist 1–20 N·m/rad); stable on the "
                        "1 ms plant up to these"))
    damping: typing.List[float] = entry(
        default_factory=lambda: [10.0, 0.05], unit="N·s/m, N·m·s/rad", what="the hand's damping",
        bound=Bound(0.0, [100.0, 0.5], ["N*s/m", "N*m*s/rad"], size=2, labels=("translational", "rotational"),
                    why="a hand's damping is 5–50 N·s/m; the rotational one acts on a ~3e-4 kg·m² gimbal"))
    integral_gain: typing.List[float] = entry(
        default_factory=lambda: [2000.0, 8.0], unit="N/(m·s), N·m/(rad·s)", what="the hand's persistence gain",
        bound=Bound(0.0, [20000.0, 1000.0], ["N/(m*s)", "N*m/(rad*s)"], size=2,
                    labels=("translational", "rotational"),
                    why="the hand's persistence; beyond the Routh bound against the rendered impedance "
                        "(systems/human.py: ~33 rotational) a guided reach oscillates (run: unstable)"))
    reach_duration: float = entry(1.5, unit="s", what="the minimum-jerk reach's duration",
                                  bound=Bound(0.1, 10.0, "s", why="a minimum-jerk reach of a few cm"))
    start_time: float = entry(0.1, unit="s", what="when the reach starts",
                              bound=Bound(0.0, 10.0, "s", why="the reach starts within the run"))
    compliance: float = entry(1.0, what="how far the goal yields along the needle to the cues: 0 never, 1 all the way",
                              bound=Bound(0.0, 1.0, why="a fraction"))
    yield_time: float = entry(0.3, unit="s", what="time constant of the yield to the cues",
                              bound=Bound(0.01, 10.0, "s", why="a reaction to a felt cue: 0.1–0.5 s; at most a "
                                                              "long reach"))
    hand_position_error: typing.List[float] = entry(
        default_factory=lambda: [0.0, 0.0, 0.0], unit="m", what="the hand's positioning error (in F_e)",
        bound=Bound(-0.01, 0.01, "m", size=3, why="sub-millimetre to a few mm; beyond 1 cm no grasp is meant"))
    hand_rotation_error: typing.List[float] = entry(
        default_factory=lambda: [0.0, 0.0, 0.0], unit="rad", what="the hand's orientation error (rotation vector, F_e)",
        bound=Bound(-0.5, 0.5, "rad", size=3, why="a few degrees; 0.5 rad (29°) is far past a grasp's tolerance"))
    tremor_amplitude: float = entry(0.0, unit="N", what="seeded tremor's amplitude",
                                    bound=Bound(0.0, 10.0, "N", why="physiological tremor is 0.01–0.5 N"))
    seed: int = entry(0, what="tremor seed",
                      bound=Bound(0, integer=True, why="NumPy's generator takes no negative seed"))
    tremor_band: typing.List[float] = entry(
        default_factory=lambda: [8.0, 12.0], unit="Hz", what="tremor's frequency band `[low, high]`",
        bound=Bound(0.0, 100.0, "Hz", low_open=True, size=2, text="each in (0, 100] Hz, low ≤ high",
                    why="physiological tremor is 8–12 Hz; ≥ 10 samples a period on the 1 ms plant"))
    shove: typing.List[float] = entry(
        default_factory=list, unit="s, N", what="`[t_start, duration, fx, fy, fz]` extra force (empty: none)",
        bound=Bound(text="t_start, duration in [0, 60] s, |f| ≤ 50 N", why="within the run; a hard human push "
                                                                          "on the handle"))
    let_go_time: typing.Optional[float] = entry(None, unit="s", what="the hand lets go then (null: never)",
                                                bound=Bound(text="null or [0, 60] s", why="within the run"))
    absent_spans: list[list[float]] = entry(
        default_factory=list, unit="s", what="`[start, end]` spans away from the console: "
        "`console.operator_present` reads 0 (empty: always present)",
        bound=Bound(text="start ≤ end in [0, 60] s", why="within the run"))
    pinch_speed: float = entry(0.005, unit="m/s", what="the hand pinches the MTM gripper once the handle, "
                               "having moved faster, slows below this (its hand is where it intends)",
                               bound=Bound(0.0, 0.5, "m/s", low_open=True,
                                           why="a hand coming to rest; faster than a reach's peak never pinches"))
    oscillation: typing.List[float] = entry(
        default_factory=list, unit="s, N, Hz", what="`[t_start, t_end, amplitude, frequency, ax, ay, az]`",
        bound=Bound(text="t_start ≤ t_end in [0, 60] s, amplitude [0, 50] N, frequency (0, 100] Hz",
                    why="within the run; amplitude a hard push; ≥ 10 samples a period on the 1 ms plant; a "
                        "nonzero direction"))

    def validate(self) -> "OperatorConfig":
        """Raises ValueError naming the first bad field (``operator.<field>``); returns self."""
        check_instance(self, "operator.")
        check_grasp(numbers(self.intended_grasp, "operator.intended_grasp", 2), "operator.intended_grasp")
        check_bounds(self, "operator.")
        band = self.tremor_band
        if band[0] > band[1]:
            raise ValueError(f"operator.tremor_band must be [low, high] with low <= high; got {list(self.tremor_band)!r}")
        T, F = MAX_SIMULATED_TIME, MAX_HAND_FORCE
        if len(self.shove):
            shove = numbers(self.shove, "operator.shove (t_start, duration, fx, fy, fz)", 5)
            number_in(shove[0], "operator.shove t_start", 0.0, T, "s")
            number_in(shove[1], "operator.shove duration", 0.0, T, "s")
            number_in(magnitude(shove[2:]) if np.all(np.isfinite(shove[2:])) else np.nan,
                      "operator.shove force |(fx, fy, fz)|", 0.0, F, "N")
        if self.let_go_time is not None:
            number_in(self.let_go_time, "operator.let_go_time (or None)", 0.0, T, "s")
        for i, span in enumerate(self.absent_spans):
            where = f"operator.absent_spans[{i}]"
            try:
                values = numbers(span, where, 2)
            except ValueError as err:
                raise ValueError(f"operator.absent_spans must be [start, end] lists; {err}") from err
            t0 = number_in(values[0], f"{where} start", 0.0, T, "s")
            number_in(values[1], f"{where} end (start <= end)", t0, T, "s")
        if len(self.oscillation):
            o = numbers(self.oscillation, "operator.oscillation (t_start, t_end, amplitude, frequency, ax, ay, az)", 7)
            number_in(o[0], "operator.oscillation t_start", 0.0, T, "s")
            number_in(o[1], f"operator.oscillation t_end (>= t_start {o[0]:g})", o[0], T, "s")
            number_in(o[2], "operator.oscillation amplitude", 0.0, F, "N")
            number_in(o[3], "operator.oscillation frequency", 0.0, 100.0, "Hz", low_open=True)
            direction = o[4:]
            if not (np.all(np.abs(direction) <= 1e3) and magnitude(direction) >= 1e-6):
                raise ValueError("operator.oscillation direction (ax, ay, az) must be nonzero with entries in "
                                 f"[-1000, 1000]; got {direction.tolist()}")
        return self


@dataclasses.dataclass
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

    Ranges: each field declares its own (``python -m drake_suture.scenario bounds``).
    """

    period: float = entry(0.033, unit="s", what="the camera's frame period",
                          bound=Bound(0.0, 0.2, "s", low_open=True, text="(0, 0.2] s, a multiple of plant_time_step",
                                      why="a camera of at least 5 Hz"))
    latency: float = entry(0.0, unit="s", what="the camera's latency",
                           bound=Bound(0.0, 1.0, "s", text="[0, 1] s, a multiple of the period",
                                       why="a multiple of the period"))
    position_noise: float = entry(0.0, unit="m", what="std. dev. of the position noise",
                                  bound=Bound(0.0, 0.01, "m", why="beyond 1 cm the estimate is useless"))
    rotation_noise: float = entry(0.0, unit="rad", what="std. dev. of the rotation noise",
                                  bound=Bound(0.0, 0.5, "rad", why="beyond ~30° likewise"))
    seed: int = entry(0, what="noise seed", bound=Bound(0, integer=True, why="NumPy's generator takes no negative "
                                                                              "seed"))
    dropouts: list[list[float]] = entry(default_factory=list, unit="s", what="`[t_start, t_end]` spans without "
                                        "measurements", bound=Bound(text="t_start ≤ t_end in [0, 60] s",
                                                                    why="within the run"))
    nan_spans: list[list[float]] = entry(default_factory=list, unit="s", what="`[t_start, t_end]` spans of NaN "
                                         "measurements", bound=Bound(text="t_start ≤ t_end in [0, 60] s",
                                                                     why="within the run"))
    jumps: list[list[float]] = entry(default_factory=list, unit="s, m", what="`[t_start, t_end, dx, dy, dz]` "
                                     "offsets of the measurement",
                                     bound=Bound(text="t_start ≤ t_end in [0, 60] s, offsets each in [-1, 1] m",
                                                 why="within the run; a mis-detection within the scene"))
    wrong_frame_spans: list[list[float]] = entry(default_factory=list, unit="s", what="`[t_start, t_end]` spans "
                                                 "reporting the wrong frame",
                                                 bound=Bound(text="t_start ≤ t_end in [0, 60] s",
                                                             why="within the run"))

    def validate(self) -> "TrackerConfig":
        """Raises ValueError naming the first bad field (``tracker.<field>``); returns self."""
        check_instance(self, "tracker.")
        check_bounds(self, "tracker.")
        k = self.latency / self.period
        if abs(k - round(k)) > 1e-9:
            raise ValueError(f"tracker.latency ({float(self.latency)}) must be a multiple of tracker.period "
                             f"({float(self.period)})")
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
        return self



@dataclasses.dataclass
class WrenchLimits:
    """Bounds on the guidance wrench the controller renders, a fail-safe: the impedance wrench
    ``K_p x̃ + K_d x̃̇`` (a world wrench) is clamped to ``max_force`` and ``max_torque`` in
    magnitude, and its change per update to ``max_force_rate`` and ``max_torque_rate``.

    Ranges: each field declares its own (``python -m drake_suture.scenario bounds``).
    """

    max_force: float = entry(4.0, unit="N", what="rendered force bound",
                             bound=Bound(0.0, 20.0, "N", low_open=True, why="the MTM renders a few newtons (a cue)"))
    max_torque: float = entry(0.3, unit="N·m", what="rendered torque bound",
                              bound=Bound(0.0, 1.0, "N*m", low_open=True, why="the MTM wrist motors' ~1 N·m"))
    max_force_rate: float = entry(40.0, unit="N/s", what="rendered force rate bound",
                                  bound=Bound(0.0, 2000.0, "N/s", low_open=True, why="a step to 20 N in 10 ms"))
    max_torque_rate: float = entry(3.0, unit="N·m/s", what="rendered torque rate bound",
                                   bound=Bound(0.0, 100.0, "N*m/s", low_open=True, why="a step to 1 N·m in 10 ms"))

    def validate(self) -> "WrenchLimits":
        """Raises ValueError naming the first bad field (``wrench_limits.<field>``); returns self."""
        check_instance(self, "wrench_limits.")
        check_bounds(self, "wrench_limits.")
        return self

    def parts(self) -> tuple[tuple[bool, float, float], tuple[bool, float, float]]:
        """``(renders, bound, rate bound)`` of the force and of the torque: ``renders`` is False for
        a part whose bounds are not positive finite numbers (limits never validated), which
        :meth:`apply` then renders as zero."""
        out = []
        for cap, rate in ((self.max_force, self.max_force_rate), (self.max_torque, self.max_torque_rate)):
            ok = (type(cap) in (float, int) and type(rate) in (float, int) and 0 < cap < math.inf
                  and 0 < rate < math.inf)
            out.append((ok, float(cap) if ok else 0.0, float(rate) if ok else 0.0))
        return tuple(out)

    def apply(self, w: list, w_prev: list, dt: float) -> list:
        """``w`` [f; τ] (six floats) clamped in magnitude and in its change from ``w_prev`` over ``dt``.
        A bound that is not a positive finite number (limits never validated) renders nothing: a
        fail-safe, never a push the bound did not allow."""
        out = []
        for k, (renders, cap, rate) in zip((0, 3), self.parts()):
            if not renders:
                out += [0.0, 0.0, 0.0]
                continue
            part, prev = w[k:k + 3], w_prev[k:k + 3]
            norm = math.sqrt(part[0] * part[0] + part[1] * part[1] + part[2] * part[2])
            if norm > cap:
                part = [x * (cap / norm) for x in part]
            step = [x - y for x, y in zip(part, prev)]
            step_norm = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
            if step_norm > rate * dt:
                part = [y + d * (rate * dt / step_norm) for y, d in zip(prev, step)]
            out += part
        return out


@dataclasses.dataclass
class SutureScenario:
    """Everything one run needs. The shipped ones are named in ``scenarios.yaml``
    (:func:`LoadScenario`).

    Attributes:
      name: the scenario's name (figures, the summary); :func:`LoadScenario` sets it to
        the name it loads.
      scene: the scene (RCM pose, stitch, grasp, needle).
      start_grasped: the run starts with the needle held at ``scene.grasp`` and the
        stitch executing (experiments 1 and 2); otherwise it starts with the reach.
      guidance: render the force cues during the reach (False: the comparison run).
      use_force_observer: the impedance controller uses the observer's estimate of
        the human wrench instead of the true (simulated) one.
      hold_compensation: the impedance controller compensates its 5 ms hold
        (eq. 22 met within ~2.3 % in rotation instead of ~5.8 %; see
        :class:`~drake_suture.systems.mtm_impedance.MtmImpedanceController`); off, the
        closed loop runs ~13 % faster (five law evaluations and five model-plant steps
        fewer per update) at that cost in haptic fidelity.
      plant_time_step, teleop_period, guidance_period [s]: the paper's 1 ms / 5 ms.
      tracker: the camera model.
      operator: the simulated surgeon.
      reach_start_offset: where the reach starts, in the gripper frame F_e of the
        operator's intended grasp [m] (default 4 cm back along the approach axis x_E).
        The master–slave map is calibrated so that the MTM's home pose puts the
        gripper there (see :func:`drake_suture.systems.mapping.calibrate`).
      grasp_position_tolerance [m], grasp_angle_tolerance [rad],
      grasp_speed_tolerance [m/s]: the gripper closes when the jaws are this close to
        the needle manifold and this slow.
      reach_timeout [s]: the reach is abandoned (and the run says so) after this.
      path_tolerance [m]: the stitch is ``completed`` only if the needle tip stays
        this close to the planned path (else ``path_lost``; see :mod:`drake_suture.results.verdict`).
      settle_time [s]: simulated after the stitch ends.
      clik_gain [1/s]: CLIK error gain of the stitch execution.
      guidance_length_scale [m]: the rotational impedance is Table I's applied at
        this lever arm — ``K_p,rot = K_p ℓ²`` (N·m/rad), likewise ``K_d``, ``M_d`` —
        since Table I states one number for all six axes and 100 N·m/rad would ask
        the MTM's wrist motors (the dVRK's 0.097 N·m, 0.0229 N·m for the roll) for tens of N·m.
      guidance_max_estimate_age [s]: guidance fades out once the needle estimate is
        older than this (tracker dropout, rejected measurements) and back in after;
      guidance_fade_time [s]: the fade's duration.
      wrench_limits: the rendered guidance wrench's magnitude and rate bounds.
      optimizer_iterations_per_tick, num_samples, lam: grasp optimizer settings.
      psm_joint_limits: the PSM joint-limit set, ``paper`` (Table II, the default) or
        ``dvrk`` (the hardware's range, ``psm.DVRK``): applied to the plant's joints,
        the grasp cost, the follower's and the stitch's saturation and the reach
        start's IK clipping (see :meth:`joint_limits`).
      stitch_timing: ``fixed`` (the scene's ``stitch_duration``, the paper's) or
        ``velocity_limited`` (stretched at the stitch's start so that the planned joint
        speeds stay within the dVRK's velocity limits; see
        :class:`~drake_suture.systems.stitch.StitchExecutor`).
      stitch_profile: the stitch's time law ``σ(τ)`` (:class:`~drake_suture.kinematics.profiles.TimeLaw`):
        ``trapezoid`` (the default: the acceleration-limited trapezoid the dVRK's own joint
        trajectories follow), ``quintic`` (minimum jerk) or ``constant`` (the paper's uniform
        rate, a velocity step at both ends); it shapes both timings.
      stitch_blend: the trapezoid's acceleration (and deceleration) phase, a fraction of the
        stitch's duration.

    Every field declares its range and why (``python -m drake_suture.scenario bounds``);
    :meth:`validate` also bounds the run's simulated time by :data:`MAX_SIMULATED_TIME`.
    """

    name: str = entry("custom", what="the scenario's name: figures' titles, the summary's `scenario`")
    scene: Scene = dataclasses.field(default_factory=Scene)
    start_grasped: bool = entry(False, what="start with the needle in the jaws at `scene.grasp` (no reach)")
    guidance: bool = entry(True, what="render the force cues during the reach")
    use_force_observer: bool = entry(False, what="the controller uses the observer's estimate of the hand's wrench")
    hold_compensation: bool = entry(True, what="the controller compensates its 5 ms hold (eq. 22 to ~2.3 % in "
                                               "rotation; off: ~5.8 %, a ~13 % faster loop)")
    plant_time_step: float = entry(0.001, unit="s", what="the plant's step", bound=Bound(
        1e-4, 0.002, "s", why="the paper's 1 ms; below 0.1 ms a 60 s run takes hours; above 2 ms untested (the "
                              "hand acts on a ~3e-4 kg·m² gimbal each step)"))
    teleop_period: float = entry(0.001, unit="s", what="teleoperation and stitch CLIK period", bound=Bound(
        0.0, 0.01, "s", low_open=True, text="(0, 0.01] s, a multiple of plant_time_step",
        why="the paper's 1 kHz; under 100 Hz is not teleoperation"))
    guidance_period: float = entry(0.005, unit="s", what="optimizer, guidance and supervisor period", bound=Bound(
        0.0, 0.02, "s", low_open=True, text="(0, 0.02] s, a multiple of plant_time_step",
        why="the paper's 200 Hz; under 50 Hz a haptic loop buzzes"))
    tracker: TrackerConfig = dataclasses.field(default_factory=TrackerConfig)
    operator: OperatorConfig = dataclasses.field(default_factory=OperatorConfig)
    reach_start_offset: typing.List[float] = entry(
        default_factory=lambda: [-0.04, 0.0, 0.0], unit="m",
        what="the reach's start, in the intended grasp's gripper frame",
        bound=Bound(-0.1, 0.1, "m", size=3, why="within 10 cm of the intended grasp"))
    grasp_position_tolerance: float = entry(0.002, unit="m", what="the jaws close this near the needle",
                                            bound=Bound(0.0, 0.01, "m", low_open=True, why="within the 10.2 mm jaws"))
    grasp_angle_tolerance: float = entry(0.15, unit="rad", what="... this well aligned",
                                         bound=Bound(0.0, math.pi / 2, "rad", low_open=True,
                                                     text="(0, π/2] rad", why="beyond a right angle is no grasp"))
    grasp_speed_tolerance: float = entry(0.01, unit="m/s", what="... this slow",
                                         bound=Bound(0.0, 1.0, "m/s", low_open=True,
                                                     why="the jaws close on a nearly still gripper"))
    reach_timeout: float = entry(6.0, unit="s", what="the reach ends in `no_grasp` then",
                                 bound=Bound(0.0, 30.0, "s", low_open=True, why="a reach of a few cm takes 1–5 s"))
    path_tolerance: float = entry(0.002, unit="m", what="the tip's allowed distance from the planned path",
                                  bound=Bound(0.0, 0.1, "m", low_open=True, why="the verdict's tip-error bound "
                                              "(default 2 mm); beyond 10 cm nothing is \"on the path\""))
    settle_time: float = entry(0.2, unit="s", what="simulated after the stitch",
                               bound=Bound(0.0, 10.0, "s", why="the arm settles in well under a second"))
    clik_gain: float = entry(200.0, unit="1/s", what="the stitch CLIK's error gain",
                             bound=Bound(text="(0, 2/teleop_period) 1/s", why="the discrete CLIK's stability"))
    guidance_length_scale: float = entry(0.1, unit="m", what="lever arm of the rotational guidance impedance",
                                         bound=Bound(0.01, 1.0, "m", why="a hand's lever arm on the MTM handle; "
                                                     "under 1 cm the rendered wrist inertia 1.5 ℓ² falls below the "
                                                     "gimbal's own and the wrist spins up (58 rad/s at 1 mm)"))
    guidance_max_estimate_age: float = entry(0.25, unit="s", what="guidance fades out beyond this estimate age",
                                             bound=Bound(0.0, MAX_SIMULATED_TIME, "s", low_open=True,
                                                         why="no longer than a run"))
    guidance_fade_time: float = entry(0.3, unit="s", what="the guidance fade's duration",
                                      bound=Bound(0.0, 10.0, "s", why="a fade of seconds at most"))
    wrench_limits: WrenchLimits = dataclasses.field(default_factory=WrenchLimits)
    optimizer_iterations_per_tick: int = entry(1, what="descent iterations per 5 ms tick",
                                               bound=Bound(1, 100, integer=True, why="wall time per 5 ms tick"))
    num_samples: int = entry(DEFAULT_NUM_SAMPLES, what="stitch samples N of the grasp cost",
                             bound=Bound(3, 1001, integer=True, why="N = 51 is within 6e-5 of N = 801 (grasp.py)"))
    lam: float = entry(DEFAULT_LAMBDA, what="eq. 8's λ",
                       bound=Bound(0.0, 1000.0, low_open=True, why="eq. 8's λ (default 24)"))
    psm_joint_limits: str = entry("paper", what="`paper` (Table II) or `dvrk` (the hardware's range)")
    stitch_timing: str = entry("fixed", what="`fixed` or `velocity_limited`")
    stitch_profile: str = entry("trapezoid", what="the stitch's time law: `trapezoid`, `quintic` or `constant`")
    stitch_blend: float = entry(0.1, unit="1", what="the trapezoid's acceleration phase, a fraction of the stitch",
                                bound=Bound(0.0, 0.5, low_open=True, why="one ramp up and one down in the "
                                            "stitch; 0.5 is a triangle"))

    def resolved_scene(self) -> Scene:
        return self.scene

    def joint_limits(self) -> psm.JointLimits:
        """The :class:`~drake_suture.kinematics.psm.JointLimits` that ``psm_joint_limits`` names."""
        return psm.joint_limit_set(self.psm_joint_limits)

    def stitch_time_law(self) -> TimeLaw:
        """The stitch's :class:`~drake_suture.kinematics.profiles.TimeLaw` (``stitch_profile``, ``stitch_blend``)."""
        return TimeLaw(self.stitch_profile, float(self.stitch_blend))

    def validate(self) -> "SutureScenario":
        """Raises ValueError naming the first bad field; returns self.

        Types first (every field, nested sections too), then the ranges the fields declare,
        then the bound on the run's simulated time. A scenario is checked
        once for its contents: validating it again costs a comparison of an exact image of them
        (:func:`~drake_suture.scenario.bounds.contents`; the factories and
        :func:`~drake_suture.run.run_scenario` all validate what they are given), and a scenario
        changed since, in any field, nested or in place, is checked again.
        """
        validated = contents(self)
        if self.__dict__.get("_validated") == validated:
            return self
        check_instance(self)
        if not self.name.strip():
            raise ValueError("name must be a non-empty string")
        try:
            scene = self.resolved_scene().validate()
        except ValueError as err:
            raise ValueError(f"scene: {err}") from err
        check_bounds(self)
        h = self.plant_time_step
        for name in ("teleop_period", "guidance_period"):
            _multiple_of(float(getattr(self, name)), float(h), name)
        self.tracker.validate()
        _multiple_of(float(self.tracker.period), float(h), "tracker.period")
        if self.start_grasped and scene.grasp is None:
            raise ValueError("start_grasped needs scene.grasp (the grasp the stitch runs with)")
        if self.start_grasped and scene.needle_pose is not None:
            raise ValueError("scene.needle_pose must be null when the run starts grasped (scene.grasp set): the "
                             "needle starts in the jaws at the stitch's start; set scene.grasp: null for a reach to it")
        self.operator.validate()
        # the discrete CLIK is stable for clik_gain * teleop_period < 2
        number_in(self.clik_gain, "clik_gain", 0.0, 2.0 / self.teleop_period,
                  "1/s (clik_gain * teleop_period < 2 for a stable CLIK)", low_open=True, high_open=True)
        self.wrench_limits.validate()
        total = self.simulated_time_bound()
        if total > MAX_SIMULATED_TIME + 1e-9:
            reach = "" if self.start_grasped else f"reach_timeout {self.reach_timeout:g} s + "
            stitch = (f"the velocity-limited stitch's longest {MAX_STITCH_DURATION:g} s"
                      if self.stitch_timing == "velocity_limited" else f"scene.stitch_duration {scene.stitch_duration:g} s")
            raise ValueError(f"the run's simulated time ({reach}alignment {self.align_time_bound():g} s + {stitch} + settle_time "
                             f"{self.settle_time:g} s = {total:g} s) must be at most {MAX_SIMULATED_TIME:g} s")
        # --- the PSM joint-limit set and the stitch timing ---
        self.joint_limits()  # ValueError naming psm_joint_limits and the allowed sets
        if self.stitch_timing not in STITCH_TIMINGS:
            raise ValueError(f"stitch_timing must be one of {', '.join(map(repr, STITCH_TIMINGS))}; "
                             f"got {self.stitch_timing!r}")
        if self.stitch_profile not in STITCH_PROFILES:
            raise ValueError(f"stitch_profile must be one of {', '.join(map(repr, STITCH_PROFILES))}; "
                             f"got {self.stitch_profile!r}")
        self.__dict__["_validated"] = validated
        return self

    def simulated_time_bound(self) -> float:
        """The longest simulated time this scenario's run can take [s] (bounded by
        :data:`MAX_SIMULATED_TIME` once validated): the reach (unless ``start_grasped``),
        the alignment, the stitch (up to the scene's ``MAX_STITCH_DURATION`` when
        ``stitch_timing`` is ``velocity_limited``: the timing is chosen at the stitch's
        start) and the settling."""
        reach = 0.0 if self.start_grasped else float(self.reach_timeout)
        stitch = MAX_STITCH_DURATION if self.stitch_timing == "velocity_limited" else self.resolved_scene().stitch_duration
        return reach + self.align_time_bound() + float(stitch) + float(self.settle_time)

    def align_time_bound(self) -> float:
        """The longest post-grasp alignment [s]: :data:`ALIGN_TIME` when the needle lies at the
        stitch's start (``scene.needle_pose`` None: the alignment only corrects the grasp's seating),
        else :data:`MAX_ALIGN_TIME` (the needle is carried to the stitch's start); with a roll range
        wider than a turn (the dVRK's) the first also allows a full turn of the roll
        (:func:`~drake_suture.kinematics.alignment.roll_turn_time`), for a stitch that fits only from
        the roll's other 2π-equivalent."""
        if self.resolved_scene().needle_pose is not None:
            return MAX_ALIGN_TIME
        turns = self.joint_limits().span[3] > 2.0 * math.pi
        return ALIGN_TIME + (alignment.roll_turn_time() if turns else 0.0)


def _multiple_of(value: float, step: float, name: str) -> None:
    k = value / step
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"{name} ({value} s) must be a whole multiple of plant_time_step ({step} s)")


def load_scenario(text: str, overrides: str | None = None) -> SutureScenario:
    """A scenario from YAML text (one scenario's fields), with an optional second YAML
    string of overrides (which edit it: ``scene: {stitch_duration: 2}`` changes one field).

    Both texts are checked field by field (:mod:`drake_suture.scenario.fields`) before
    Drake reads them, and the result is validated: nothing is built or simulated
    from a bad scenario.

    Raises:
      ValueError: naming the first bad field — wrong type, unknown, duplicated,
        missing (a ``stitch`` needs ``p_i``, ``p_e`` and ``c``; a ``scene`` needs its
        ``stitch``) or out of range.
    """
    from drake_suture.scenario.fields import REQUIRED_IN_SCENARIO, check_yaml

    try:
        check_yaml(text, SutureScenario, "scenario", REQUIRED_IN_SCENARIO)
        scenario = yaml_load_typed(schema=SutureScenario, data=text)
    except (RuntimeError, ValueError, TypeError) as err:
        raise ValueError(f"invalid scenario YAML: {err}") from err
    return _with_overrides(scenario, overrides)


def _with_overrides(scenario: SutureScenario, overrides: str | None) -> SutureScenario:
    from drake_suture.scenario.fields import REQUIRED_IN_SCENARIO_OVERRIDES, check_yaml

    if overrides:
        try:
            check_yaml(overrides, SutureScenario, "scenario", REQUIRED_IN_SCENARIO_OVERRIDES)
            scenario = yaml_load_typed(schema=SutureScenario, data=overrides, defaults=scenario)
        except (RuntimeError, ValueError, TypeError) as err:
            raise ValueError(f"invalid scenario overrides YAML: {err}") from err
    return scenario.validate()


#: The shipped scenarios file (beside this module).
SCENARIOS_FILE = "scenarios.yaml"


def scenario_names(filename=None) -> list[str]:
    """The scenarios a scenarios file names (its top-level keys not starting with ``_``)."""
    from drake_suture.scenario.fields import parse_yaml

    text, where = _scenarios_text(filename)
    return _names(parse_yaml(text, f"scenarios file {where}"), where)


def _names(data, where: str) -> list[str]:
    if not isinstance(data, dict):
        raise ValueError(f"scenarios file {where} must be a mapping of scenario names to scenarios")
    bad = [k for k in data if not isinstance(k, str)]
    if bad:
        raise ValueError(f"scenarios file {where}: scenario names are strings; got {bad[0]!r}")
    return [k for k in data if not k.startswith("_")]


def _scenarios_text(filename) -> tuple[str, str]:
    if filename is None:
        return resources.files("drake_suture").joinpath(SCENARIOS_FILE).read_text(), "(shipped)"
    from pathlib import Path

    path = Path(filename)
    try:
        return path.read_text(), str(path)
    except OSError as err:
        raise ValueError(f"scenario file {str(path)!r}: cannot read it ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise ValueError(f"scenario file {str(path)!r}: not a YAML text file ({err.reason})") from err


def LoadScenario(*, filename=None, scenario_name: str | None = None, scenario_text: str | None = None
                 ) -> SutureScenario:
    """A named scenario, as Drake's ``hardware_sim`` loads one.

    Args:
      filename: a YAML file of named scenarios (default: the shipped ``scenarios.yaml``,
        with ``exp1``, ``exp2``, ``exp3``); keys starting with ``_`` hold shared parts
        (YAML anchors) and are not scenarios.
      scenario_name: which scenario of the file (required when the file has more than one).
      scenario_text: YAML overrides applied on top (they edit the named scenario).
    Returns:
      The validated scenario, its ``name`` the one loaded unless the file sets one.
    Raises:
      TypeError: an argument of the wrong type (named, with what it takes).
      ValueError: an unknown name (the message lists the file's), an unreadable file,
        or a bad field (named, with its range).
    """
    import os

    from drake_suture.scenario.fields import REQUIRED_IN_SCENARIO, check_data, parse_yaml

    if filename is not None and not isinstance(filename, (str, os.PathLike)):
        raise TypeError(f"filename must be the path of a scenarios file (str or os.PathLike) or None; "
                        f"got {type(filename).__name__}")
    for arg, value, what in (("scenario_name", scenario_name, "a scenario's name"),
                             ("scenario_text", scenario_text, "YAML overrides")):
        if value is not None and not isinstance(value, str):
            raise TypeError(f"{arg} must be {what} (str) or None; got {type(value).__name__}")
    text, where = _scenarios_text(filename)
    data = parse_yaml(text, f"scenarios file {where}")
    names = _names(data, where)
    if not names:
        raise ValueError(f"scenarios file {where} names no scenario (a mapping of names to scenarios)")
    if scenario_name is None:
        if len(names) > 1:
            raise ValueError(f"scenario_name must name one of the scenarios in {where}: {', '.join(names)}")
        scenario_name = names[0]
    if scenario_name not in names:
        raise ValueError(f"unknown scenario {scenario_name!r} in {where}; known: {', '.join(names)}")
    child = data[scenario_name]
    try:
        check_data(child if child is not None else {}, SutureScenario, f"scenario {scenario_name!r}",
                   REQUIRED_IN_SCENARIO)
        scenario = yaml_load_typed(schema=SutureScenario, data=text, child_name=scenario_name)
    except (RuntimeError, ValueError, TypeError) as err:
        raise ValueError(f"invalid scenario {scenario_name!r} in {where}: {err}") from err
    if not (isinstance(child, dict) and "name" in child):
        scenario.name = scenario_name
    return _with_overrides(scenario, scenario_text)


def needle_rest_pose(scene: Scene) -> RigidTransform:
    """Where the needle lies before the grasp: the scene's ``needle_pose``, by default the
    stitch's start pose (tip at p_i) (:meth:`Scene.needle_rest_pose`)."""
    return scene.needle_rest_pose()


__all__ = ["SutureScenario", "OperatorConfig", "WrenchLimits", "LoadScenario", "load_scenario",
           "scenario_names", "needle_rest_pose", "SCENARIOS_FILE"]


# --- the fields' tables (the docs', generated: `python -m drake_suture.scenario fields|bounds`) ---

def config_fields(cls=None, prefix: str = "") -> list[tuple[str, typing.Any, typing.Any]]:
    """``(dotted name, type hint, default)`` of every leaf field of a scenario (nested sections
    walked), in declaration order."""
    out = []
    for name, f, hint in leaf_fields(SutureScenario if cls is None else cls, prefix):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        out.append((name, hint, default))
    return out


#: Every field of a scenario (dotted, ``scene.`` for the scene's): ``(unit, what)``, as its
#: dataclass field declares them (``""``: no unit).
FIELD_UNITS = {name: (f.metadata.get("unit", ""), f.metadata.get("what")) for name, f, _ in leaf_fields(SutureScenario)}


def _show_default(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show_default(v) for v in value) + "]"
    return str(value)


def fields_table() -> str:
    """The markdown table of a scenario's fields (``scene.`` the scene's): default, unit, what.

    Defaults are the dataclasses' own; a shipped scenario (``scenarios.yaml``) sets some of them.
    Raises:
      KeyError: a field without a :data:`FIELD_UNITS` entry.
    """
    rows = ["| field | default | unit | what |", "|---|---|---|---|"]
    for name, _, default in config_fields():
        unit, what = FIELD_UNITS[name]
        if what is None:
            raise KeyError(f"the field {name} declares no description (drake_suture.scenario.bounds.entry)")
        rows.append(f"| `{name}` | `{_show_default(default)}` | {unit or '—'} | {what} |")
    return "\n".join(rows)


def bounds_table() -> str:
    """The markdown table of every field's range and why, as the fields declare them."""
    rows = ["| field | range | why |", "|---|---|---|"]
    for name, f, _ in leaf_fields(SutureScenario):
        bound = f.metadata.get("bound")
        if bound is not None:
            rows.append(f"| `{name}` | {bound.describe()} | {bound.why} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    """``python -m drake_suture.scenario fields|bounds``: prints :func:`fields_table` or
    :func:`bounds_table`."""
    import sys

    argv = sys.argv[1:] if argv is None else argv
    tables = {"fields": fields_table, "bounds": bounds_table}
    if len(argv) != 1 or argv[0] not in tables:
        print("usage: python -m drake_suture.scenario fields|bounds", file=sys.stderr)
        return 2
    print(tables[argv[0]]())
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
