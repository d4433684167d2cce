"""The simulated operators of a study: their distribution, how they are sampled, their scenarios.

Sampling. Operator ``i`` of a study seeded ``S`` is drawn from
``numpy.random.default_rng([S, i])``: it does not depend on the number of operators, so a
study with more operators extends a smaller one. Its run seed (the tremor's and the tracker
noise's) is drawn from the same stream; its scene from ``[S, i, 1]``
(:mod:`drake_suture.scenario.randomize`). Both runs of an operator share all of it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from drake_suture.scenario.randomize import SceneDistribution, perturb


def resolve_scenario(name: str, override: str | None = None, scenario_file=None):
    """The base scenario of a study: scenario ``name`` of ``scenario_file`` (default: the shipped
    scenarios, exp1|exp2|exp3), with optional YAML ``override`` applied
    (:func:`drake_suture.scenario.LoadScenario`). The one place a name becomes a scenario.

    Raises:
      ValueError: an unknown name (listing the file's), an unreadable file or bad overrides.
    """
    from drake_suture.scenario import LoadScenario

    return LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=override or None)


#: Each uniform range of :class:`OperatorDistribution` and the parameter of an operator it draws
#: (:meth:`OperatorDistribution.sample`), in the order they are drawn.
PARAMETER_OF = {
    "compliance": "compliance",
    "stiffness_translational": "stiffness_trans", "stiffness_rotational": "stiffness_rot",
    "damping_translational": "damping_trans", "damping_rotational": "damping_rot",
    "tremor_amplitude": "tremor_amplitude_n", "tremor_frequency": "tremor_frequency_hz",
    "reaction_delay": "reaction_delay_s", "tracker_position_noise": "tracker_position_noise_m",
    "tracker_rotation_noise": "tracker_rotation_noise_rad", "tracker_latency_frames": "tracker_latency_frames",
    "yield_time": "yield_time_s",
}
#: The operator's drawn parameters that are not a uniform range: the intended grasp (around the
#: preference) and the hand's positioning error (normal), then the scene's draw.
DRAWN = ("intended_n", "intended_alpha", "hand_dx_m", "hand_dy_m", "hand_dz_m", "hand_rx_rad", "hand_ry_rad",
         "hand_rz_rad")
#: The scene draw's numbers (:meth:`~drake_suture.scenario.randomize.SceneDistribution.draw`) as columns.
SCENE_COLUMNS = {
    "stitch_shift_m": ("stitch_dx_m", "stitch_dy_m", "stitch_dz_m"), "stitch_yaw_deg": ("stitch_yaw_deg",),
    "stitch_radius_scale": ("stitch_radius_scale",), "needle_shift_m": ("needle_dx_m", "needle_dy_m", "needle_dz_m"),
    "needle_rotation_deg": ("needle_droll_deg", "needle_dpitch_deg", "needle_dyaw_deg"),
    "rcm_shift_m": ("rcm_dx_m", "rcm_dy_m", "rcm_dz_m"),
    "rcm_rotation_deg": ("rcm_droll_deg", "rcm_dpitch_deg", "rcm_dyaw_deg"),
}


def _number(value):
    """A YAML value of ``--distribution``: a number YAML reads as text (``1.0e9``) as its float;
    anything else as it is (:meth:`OperatorDistribution.validate` names what is not a number)."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


@dataclass(frozen=True)
class OperatorDistribution:
    """How a study samples its simulated operators and their scenes: independent draws.

    The grasp chosen by eye. The paper's surgeon grasps "towards its tail, normal to the needle's
    sagittal plane" (its experiment 1: ``z = [0.15, 0]``); each operator's intended grasp is drawn
    from a normal distribution around that preference, truncated to the manifold (redrawn until
    inside): ``n ~ N(0.15, 0.1²)`` puts 87 % of the operators in the tail third ``n in [0, 0.3]``,
    ``α ~ N(0, 0.2²)`` rad is a by-eye "normal" judged to about ±11° (one standard deviation; the
    jaws' 0.15 rad grasp tolerance is of the same order). The operator sees the needle as the
    tracker's estimate shows it (the tracker's noise and latency below) and its hand puts the
    gripper off where it intends by a fixed error drawn per operator, ``N(0, σ²)`` per axis of F_e:
    0.5 mm and 0.03 rad (1.7°), a hand that closes its reach on a visible target under the
    console's motion scaling to about a millimetre (its error stays inside the 2 mm grasp
    tolerance in all but ~3·10⁻⁴ of the draws).

    Attributes:
      grasp_preference: the preferred grasp ``[n, α]`` (default ``[0.15, 0]``).
      grasp_scatter: the standard deviations ``[σ_n, σ_α]`` around it (``[0.1, 0.2]``; ``[0, 0]``:
        every operator intends the preference).
      hand_position_error [m]: the hand's positioning error's standard deviation per axis (0.5·10⁻³).
      hand_rotation_error [rad]: its orientation error's per axis (0.03).
      compliance: how far the operator yields to the cues, along the needle ~ U[0, 1] (guided runs
        only: the fraction of the way from its grasp to the cue's).
      yield_time [s] ~ U[0.2, 0.5]: how fast it yields (a reaction to a felt cue: 0.2–0.5 s).
      stiffness_translational [N/m] ~ U[200, 500]: relaxed to firm hand grips around
        the 300 N/m default.
      stiffness_rotational [N·m/rad] ~ U[0.5, 1.5] around the 1 N·m/rad default.
      damping_translational [N·s/m] ~ U[20, 50]: a hand holding against a felt force co-contracts
        (the arm's endpoint viscosity rises with it, to tens of N·s/m). With 5–15 N·s/m an operator
        that holds its own grasp against the guidance's saturated 4 N (its compliance low, its grasp
        far from z*) keeps the handle in a ~2 Hz, 2–4 mm wobble (the MTM's motors clipped) and never
        closes the jaws; from 20 N·s/m it settles and grasps.
      damping_rotational [N·m·s/rad] ~ U[0.03, 0.07] around 0.05: narrow on purpose —
        the MTM gimbal's bare inertia (2–4·10⁻⁴ kg·m²) makes a rotational hand damping
        much above this unstable at the 5 ms control rate
        (see :mod:`drake_suture.systems.human`).
      tremor_amplitude [N] ~ U[0, 0.5]: physiological tremor forces at the fingertips.
      tremor_frequency [Hz]: the band's centre ~ U[6, 12] (physiological tremor,
        8–12 Hz, and slower essential-tremor-like components); the band is
        ``centre ± tremor_bandwidth / 2``.
      tremor_bandwidth [Hz]: 1 (fixed).
      reaction_delay [s] ~ U[0.1, 0.5]: when the reach starts (``operator.start_time``).
      tracker_position_noise [m] ~ U[0, 0.5·10⁻³] per axis (standard deviation).
      tracker_rotation_noise [rad] ~ U[0, 5·10⁻³] per axis.
      tracker_latency_frames: the tracker's latency, a uniform integer in
        [0, 2] camera frames (× ``tracker.period``, 33 ms: 0, 33 or 66 ms).
      scene: the scene's randomization (:class:`~drake_suture.scenario.randomize.SceneDistribution`;
        its fields are ``--distribution`` keys too, e.g. ``'stitch_yaw_deg: [0, 0]'``).
    """

    grasp_preference: tuple[float, float] = (0.15, 0.0)
    grasp_scatter: tuple[float, float] = (0.1, 0.2)
    hand_position_error: float = 0.5e-3
    hand_rotation_error: float = 0.03
    compliance: tuple[float, float] = (0.0, 1.0)
    yield_time: tuple[float, float] = (0.2, 0.5)
    stiffness_translational: tuple[float, float] = (200.0, 500.0)
    stiffness_rotational: tuple[float, float] = (0.5, 1.5)
    damping_translational: tuple[float, float] = (20.0, 50.0)
    damping_rotational: tuple[float, float] = (0.03, 0.07)
    tremor_amplitude: tuple[float, float] = (0.0, 0.5)
    tremor_frequency: tuple[float, float] = (6.0, 12.0)
    tremor_bandwidth: float = 1.0
    reaction_delay: tuple[float, float] = (0.1, 0.5)
    tracker_position_noise: tuple[float, float] = (0.0, 0.5e-3)
    tracker_rotation_noise: tuple[float, float] = (0.0, 5e-3)
    tracker_latency_frames: tuple[int, int] = (0, 2)
    scene: SceneDistribution = SceneDistribution()

    def validate(self) -> "OperatorDistribution":
        """Raises ValueError naming the first field out of what the scenario accepts: a range not
        ``[low, high]`` with low <= high (compliance in [0, 1], positive stiffness and yield time,
        nonnegative damping, noise, tremor and delay), the preference off the manifold, a negative
        scatter or hand error, a bad scene range."""
        from drake_suture.kinematics.needle import ALPHA_MAX, ALPHA_MIN, N_STAR

        limits = {"compliance": (0.0, 1.0)}
        positive = ("stiffness_translational", "stiffness_rotational", "yield_time")
        pref = self._pair("grasp_preference")
        if not (0.0 <= pref[0] <= N_STAR and ALPHA_MIN <= pref[1] <= ALPHA_MAX):
            raise ValueError(f"distribution.grasp_preference must be [n, alpha] on the manifold (n in [0, {N_STAR:g}], "
                             f"alpha in [{ALPHA_MIN:.4g}, {ALPHA_MAX:.4g}]); got {list(self.grasp_preference)!r}")
        scatter = self._pair("grasp_scatter")
        if not (0.0 <= scatter[0] <= 1.0 and 0.0 <= scatter[1] <= math.pi):
            raise ValueError(f"distribution.grasp_scatter must be [sigma_n, sigma_alpha] with 0 <= sigma_n <= 1, "
                             f"0 <= sigma_alpha <= pi; got {list(self.grasp_scatter)!r}")
        for name, high, unit in (("hand_position_error", 5e-3, "m"), ("hand_rotation_error", 0.2, "rad"),
                                 ("tremor_bandwidth", math.inf, "Hz")):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and 0 <= value <= high):
                raise ValueError(f"distribution.{name} must be a number in [0, {high:g}] {unit}; got {value!r}")
        for name in PARAMETER_OF:
            value = getattr(self, name)
            lo, hi = self._pair(name)
            low_bound, high_bound = limits.get(name, (0.0, math.inf))
            if not (math.isfinite(lo) and math.isfinite(hi) and low_bound <= lo <= hi <= high_bound):
                raise ValueError(f"distribution.{name} must be [low, high] with {low_bound:g} <= low <= high"
                                 f"{'' if math.isinf(high_bound) else f' <= {high_bound:g}'}; got {list(value)!r}")
            if name in positive and lo <= 0:
                raise ValueError(f"distribution.{name} must be > 0; got {list(value)!r}")
            if name == "tracker_latency_frames" and not all(float(v).is_integer() for v in value):
                raise ValueError(f"distribution.tracker_latency_frames must be whole frames; got {list(value)!r}")
            if name == "tremor_frequency" and lo - self.tremor_bandwidth / 2 <= 0:
                raise ValueError("distribution.tremor_frequency's low end must exceed tremor_bandwidth / 2 "
                                 f"(the band's low edge > 0 Hz); got {list(value)!r}")
        if not isinstance(self.scene, SceneDistribution):
            raise ValueError(f"distribution.scene must be a SceneDistribution; got {type(self.scene).__name__}")
        self.scene.validate()
        return self

    def _pair(self, name: str) -> tuple[float, float]:
        value = getattr(self, name)
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"distribution.{name} must be [low, high]; got {value!r}") from None
        return lo, hi

    def with_overrides(self, text: str | None) -> "OperatorDistribution":
        """This distribution with the fields of a YAML mapping replaced (e.g. ``'compliance: [1, 1]'``,
        or a scene field: ``'rcm_position: [0, 0]'``); validated.

        The YAML is read as a scenario's ``--override`` is (:func:`~drake_suture.scenario.fields.parse_yaml`):
        a duplicate key is refused, and a number YAML reads as text (``1.0e9``) is a number."""
        if not text:
            return self.validate()
        from drake_suture.scenario.fields import parse_yaml

        data = parse_yaml(text, "--distribution")
        if not isinstance(data, dict):
            raise ValueError(f"--distribution must be a YAML mapping of fields; got {text!r}")
        names = [f.name for f in dataclasses.fields(self) if f.name != "scene"]
        scene_names = [f.name for f in dataclasses.fields(SceneDistribution)]
        changes, scene_changes = {}, {}
        for key, value in data.items():
            if key not in names and key not in scene_names:
                raise ValueError(f"--distribution: unknown field {key!r}; known: {', '.join(names + scene_names)}")
            value = tuple(_number(v) for v in value) if isinstance(value, list) else _number(value)
            (scene_changes if key in scene_names else changes)[key] = value
        return dataclasses.replace(self, **changes, scene=dataclasses.replace(self.scene, **scene_changes)).validate()

    def check_scenario(self, base) -> "OperatorDistribution":
        """Raises ValueError naming the first range whose low or high end puts a field of an
        operator's scenario (``base`` with one operator's parameters, guided) out of the range the
        scenario declares; returns self. Each range is checked alone, the other parameters at an
        operator of the documented distribution. A study checks this before it writes anything."""
        params = OperatorDistribution().sample(0, 0)  # the others at a documented operator's values
        params.update({key: 0.0 for key in DRAWN[2:]})
        for name, key in PARAMETER_OF.items():
            value = getattr(self, name)
            for end, v in (("low", value[0]), ("high", value[1])):
                try:
                    operator_scenario(base, {**params, key: v}, True, self.tremor_bandwidth)
                except ValueError as err:
                    raise ValueError(f"--distribution {name} [{value[0]:g}, {value[1]:g}]: its {end} end gives "
                                     f"an invalid scenario: {err}") from None
        return self

    def sample(self, seed: int, index: int) -> dict:
        """Operator ``index`` of the study seeded ``seed``: its parameters (plain numbers), its run
        ``seed``, from ``numpy.random.default_rng([seed, index])``, and its scene's draw (from
        ``[seed, index, 1]``, :mod:`~drake_suture.scenario.randomize`)."""
        from drake_suture.kinematics.needle import Z_LOWER, Z_UPPER

        rng = np.random.default_rng([int(seed), int(index)])
        run_seed = int(rng.integers(0, 2**31 - 1))
        out = {"seed": run_seed}
        for name, key in PARAMETER_OF.items():
            if name == "tracker_latency_frames":
                lat_lo, lat_hi = (int(v) for v in self.tracker_latency_frames)
                out[key] = int(rng.integers(lat_lo, lat_hi + 1))
            else:
                lo, hi = getattr(self, name)
                out[key] = float(rng.uniform(lo, hi))
        pref, scatter = np.asarray(self.grasp_preference, float), np.asarray(self.grasp_scatter, float)
        for _ in range(1000):  # the normal truncated to the manifold, by rejection
            z = pref + scatter * rng.standard_normal(2)
            if np.all(z >= Z_LOWER) and np.all(z <= Z_UPPER):
                break
        else:  # (a scatter so wide that 1000 draws all fell off: the last one, on the manifold's edge)
            z = np.clip(z, Z_LOWER, Z_UPPER)
        out["intended_n"], out["intended_alpha"] = float(z[0]), float(z[1])
        e = rng.standard_normal(6) * np.repeat([self.hand_position_error, self.hand_rotation_error], 3)
        e = np.clip(e, -np.repeat([0.01, 0.5], 3), np.repeat([0.01, 0.5], 3))  # (the scenario's bounds)
        out.update(dict(zip(DRAWN[2:], (float(v) for v in e))))
        for key, values in self.scene.draw(seed, index).items():
            values = values if isinstance(values, list) else [values]
            out.update(dict(zip(SCENE_COLUMNS[key], values)))
        return out


def scene_draw(params: dict) -> dict:
    """An operator's scene draw (:meth:`SceneDistribution.draw`'s form) from its parameters' columns."""
    return {key: ([params[c] for c in cols] if len(cols) > 1 else params[cols[0]])
            for key, cols in SCENE_COLUMNS.items()}


def operator_scenario(base, params: dict, guidance: bool, tremor_bandwidth: float = 1.0):
    """``base`` (a SutureScenario) with one sampled operator's parameters and ``guidance``;
    validated; its scene perturbed by the operator's scene draw (:func:`~drake_suture.scenario.randomize.perturb`).
    Without guidance the compliance is ignored (the operator reaches for its own grasp)."""
    s = copy.deepcopy(base)
    if all(c in params for cols in SCENE_COLUMNS.values() for c in cols):
        s.scene = perturb(s.resolved_scene(), scene_draw(params))
    op = s.operator
    op.intended_grasp = [params["intended_n"], params["intended_alpha"]]
    op.compliance = params["compliance"]
    op.yield_time = params["yield_time_s"]
    op.hand_position_error = [params["hand_dx_m"], params["hand_dy_m"], params["hand_dz_m"]]
    op.hand_rotation_error = [params["hand_rx_rad"], params["hand_ry_rad"], params["hand_rz_rad"]]
    op.stiffness = [params["stiffness_trans"], params["stiffness_rot"]]
    op.damping = [params["damping_trans"], params["damping_rot"]]
    op.tremor_amplitude = params["tremor_amplitude_n"]
    half = tremor_bandwidth / 2
    op.tremor_band = [params["tremor_frequency_hz"] - half, params["tremor_frequency_hz"] + half]
    op.start_time = params["reaction_delay_s"]
    op.seed = params["seed"]
    s.tracker.position_noise = params["tracker_position_noise_m"]
    s.tracker.rotation_noise = params["tracker_rotation_noise_rad"]
    s.tracker.latency = params["tracker_latency_frames"] * s.tracker.period
    s.tracker.seed = params["seed"]
    s.guidance = bool(guidance)
    return s.validate()


__all__ = ["DRAWN", "PARAMETER_OF", "SCENE_COLUMNS", "OperatorDistribution", "operator_scenario", "resolve_scenario",
           "scene_draw"]
