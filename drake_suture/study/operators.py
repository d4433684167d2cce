"""The simulated operators of a study: their distribution, how they are sampled, their scenarios.

Sampling. Operator ``i`` of a study seeded ``S`` is drawn from
``numpy.random.default_rng([S, i])``: it does not depend on the number of operators, so a
study with more operators extends a smaller one. Its run seed (the tremor's and the tracker
noise's) is drawn from the same stream.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np


def resolve_scenario(name: str, override: str | None = None, scenario_file=None):
    """The base scenario of a study: scenario ``name`` of ``scenario_file`` (default: the shipped
    scenarios, exp1|exp2|exp3), with optional YAML ``override`` applied
    (:func:`drake_suture.scenario.LoadScenario`). The one place a name becomes a scenario.

    Raises:
      ValueError: an unknown name (listing the file's), an unreadable file or bad overrides.
    """
    from drake_suture.scenario import LoadScenario

    return LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=override or None)


#: Each range of :class:`OperatorDistribution` and the parameter of an operator it draws
#: (:meth:`OperatorDistribution.sample`), in the order they are drawn.
PARAMETER_OF = {
    "grasp_n": "intended_n", "grasp_alpha": "intended_alpha", "compliance": "compliance",
    "stiffness_translational": "stiffness_trans", "stiffness_rotational": "stiffness_rot",
    "damping_translational": "damping_trans", "damping_rotational": "damping_rot",
    "tremor_amplitude": "tremor_amplitude_n", "tremor_frequency": "tremor_frequency_hz",
    "reaction_delay": "reaction_delay_s", "tracker_position_noise": "tracker_position_noise_m",
    "tracker_rotation_noise": "tracker_rotation_noise_rad", "tracker_latency_frames": "tracker_latency_frames",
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
    """How a study samples its simulated operators: independent draws, uniform on each range.

    Attributes:
      grasp_n: the intended grasp's ``n`` ~ U[0, 1] (the whole manifold; 0 swage, 1 tip).
      grasp_alpha: its ``α`` ~ U[α⁻, α⁺] = U[−π/2, π/2] [rad] (:data:`drake_suture.kinematics.needle.Z_LOWER`).
      compliance: how far the operator yields to the cues ~ U[0, 1] (guided runs only).
      stiffness_translational [N/m] ~ U[200, 500]: relaxed to firm hand grips around
        the 300 N/m default.
      stiffness_rotational [N·m/rad] ~ U[0.5, 1.5] around the 1 N·m/rad default.
      damping_translational [N·s/m] ~ U[5, 15] around 10.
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
    """

    grasp_n: tuple[float, float] = (0.0, 1.0)
    grasp_alpha: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    compliance: tuple[float, float] = (0.0, 1.0)
    stiffness_translational: tuple[float, float] = (200.0, 500.0)
    stiffness_rotational: tuple[float, float] = (0.5, 1.5)
    damping_translational: tuple[float, float] = (5.0, 15.0)
    damping_rotational: tuple[float, float] = (0.03, 0.07)
    tremor_amplitude: tuple[float, float] = (0.0, 0.5)
    tremor_frequency: tuple[float, float] = (6.0, 12.0)
    tremor_bandwidth: float = 1.0
    reaction_delay: tuple[float, float] = (0.1, 0.5)
    tracker_position_noise: tuple[float, float] = (0.0, 0.5e-3)
    tracker_rotation_noise: tuple[float, float] = (0.0, 5e-3)
    tracker_latency_frames: tuple[int, int] = (0, 2)

    def validate(self) -> "OperatorDistribution":
        """Raises ValueError naming the first range that is not ``[low, high]``, low <= high,
        inside what the scenario accepts (the grasp inside the manifold, compliance in [0, 1],
        positive stiffness, nonnegative damping, noise, tremor and delay)."""
        from drake_suture.kinematics.needle import ALPHA_MAX, ALPHA_MIN, N_STAR

        limits = {"grasp_n": (0.0, N_STAR), "grasp_alpha": (ALPHA_MIN, ALPHA_MAX), "compliance": (0.0, 1.0)}
        positive = ("stiffness_translational", "stiffness_rotational")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "tremor_bandwidth":
                if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                    raise ValueError(f"distribution.tremor_bandwidth must be a number >= 0; got {value!r}")
                continue
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"distribution.{f.name} must be [low, high]; got {value!r}") from None
            low_bound, high_bound = limits.get(f.name, (0.0, math.inf))
            if not (math.isfinite(lo) and math.isfinite(hi) and low_bound <= lo <= hi <= high_bound):
                raise ValueError(f"distribution.{f.name} must be [low, high] with {low_bound:g} <= low <= high"
                                 f"{'' if math.isinf(high_bound) else f' <= {high_bound:g}'}; got {list(value)!r}")
            if f.name in positive and lo <= 0:
                raise ValueError(f"distribution.{f.name} must be > 0; got {list(value)!r}")
            if f.name == "tracker_latency_frames" and not all(float(v).is_integer() for v in value):
                raise ValueError(f"distribution.tracker_latency_frames must be whole frames; got {list(value)!r}")
            if f.name == "tremor_frequency" and lo - self.tremor_bandwidth / 2 <= 0:
                raise ValueError("distribution.tremor_frequency's low end must exceed tremor_bandwidth / 2 "
                                 f"(the band's low edge > 0 Hz); got {list(value)!r}")
        return self

    def with_overrides(self, text: str | None) -> "OperatorDistribution":
        """This distribution with the fields of a YAML mapping replaced (e.g. ``'grasp_n: [0, 0.3]'``); validated.

        The YAML is read as a scenario's ``--override`` is (:func:`~drake_suture.scenario.fields.parse_yaml`):
        a duplicate key is refused, and a number YAML reads as text (``1.0e9``) is a number."""
        if not text:
            return self.validate()
        from drake_suture.scenario.fields import parse_yaml

        data = parse_yaml(text, "--distribution")
        if not isinstance(data, dict):
            raise ValueError(f"--distribution must be a YAML mapping of fields; got {text!r}")
        names = [f.name for f in dataclasses.fields(self)]
        changes = {}
        for key, value in data.items():
            if key not in names:
                raise ValueError(f"--distribution: unknown field {key!r}; known: {', '.join(names)}")
            changes[key] = tuple(_number(v) for v in value) if isinstance(value, list) else _number(value)
        return dataclasses.replace(self, **changes).validate()

    def check_scenario(self, base) -> "OperatorDistribution":
        """Raises ValueError naming the first range whose low or high end puts a field of an
        operator's scenario (``base`` with one operator's parameters, guided) out of the range the
        scenario declares; returns self. Each range is checked alone, the other parameters at an
        operator of the documented distribution. A study checks this before it writes anything."""
        params = OperatorDistribution().sample(0, 0)  # the others at a documented operator's values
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
        """Operator ``index`` of the study seeded ``seed``: its parameters (plain numbers)
        and its run ``seed``, from ``numpy.random.default_rng([seed, index])``."""
        rng = np.random.default_rng([int(seed), int(index)])

        def u(bounds) -> float:
            return float(rng.uniform(bounds[0], bounds[1]))

        run_seed = int(rng.integers(0, 2**31 - 1))
        out = {"seed": run_seed}
        for name, key in PARAMETER_OF.items():
            if name == "tracker_latency_frames":
                lat_lo, lat_hi = (int(v) for v in self.tracker_latency_frames)
                out[key] = int(rng.integers(lat_lo, lat_hi + 1))
            else:
                out[key] = u(getattr(self, name))
        return out


def operator_scenario(base, params: dict, guidance: bool, tremor_bandwidth: float = 1.0):
    """``base`` (a SutureScenario) with one sampled operator's parameters and ``guidance``;
    validated. Without guidance the compliance is ignored (the operator reaches for its own grasp)."""
    s = copy.deepcopy(base)
    op = s.operator
    op.intended_grasp = [params["intended_n"], params["intended_alpha"]]
    op.compliance = params["compliance"]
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


__all__ = ["PARAMETER_OF", "OperatorDistribution", "operator_scenario", "resolve_scenario"]
