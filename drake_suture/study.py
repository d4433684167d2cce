"""A simulated user study: paired guided / unguided runs over many sampled operators, on Ray.

``drake-suture study NAME --operators N [--seed S] [--workers K] [--address ADDR] --out DIR``
(Python: :func:`run_study`). From the seed it samples N simulated operators from the
documented :class:`OperatorDistribution` (the grasp each intends, compliance, hand
impedance, tremor, reaction delay, tracker noise and latency). Each operator runs
twice — with and without the guidance — with the same seed (a paired design); each
run is one closed-loop simulation of the scenario (no figures), one Ray task.

Sampling. Operator ``i`` is drawn from ``numpy.random.default_rng([S, i])``: it does
not depend on N, so a study with more operators extends a smaller one. Its run seed
(the tremor's and the tracker noise's) is drawn from the same stream.

Results in DIR:

- ``runs.csv``: one row per run (:data:`COLUMNS`), appended as each run finishes
  (one ``write`` of the whole line, flushed and fsync'd); at the end the table is
  rewritten sorted by operator and guidance (temporary file + rename), so the same
  seed gives the same table whatever the order the runs finished in, timings aside.
- ``stats.json`` (strict JSON): per metric the medians with and without guidance, the
  paired Wilcoxon signed-rank test and the matched-pairs rank-biserial effect size;
  success and grasp rates with 95 % Wilson intervals and an exact McNemar test.
- figures (:mod:`drake_suture.study_plots`): ``study_paired.png``,
  ``study_grasps.png``, ``study_compliance.png``.
- ``study.json``: what the study is (scenario, seed, overrides, distribution), so
  that a resumed study cannot mix runs of another one.

Resumable and lossless: a re-run of the same command skips the runs already in
``runs.csv`` (keyed by operator, guidance and seed) and computes only what is missing;
a killed study loses at most the runs in flight. A run that raises, or whose worker
dies, is a row with ``outcome = error`` and the error in ``error``; the study goes on.
Such rows count as done (the error is the run's result); ``--retry-errors`` runs them
again. stats.json and the figures cover operators ``0 .. N − 1``: a study resumed with a
smaller N keeps the table's other rows but leaves them out.

Test hook (documented, used by ``tests/test_study.py``): the environment variable
``DRAKE_SUTURE_STUDY_INJECT_FAILURE`` of the *driver*, a comma-separated list of
``OPERATOR:guided|unguided[:raise|exit]`` (e.g. ``1:unguided,0:guided:exit``), marks
those runs' task specs so that, inside the worker, the run raises ``RuntimeError`` at
its start (``raise``, the default) or the worker process dies (``exit``: ``os._exit``).
A worker's death is recorded as ``WorkerCrashedError`` (Ray's full message goes to
stderr: it holds process ids, and the table is kept the same from run to run).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_suture.results.files import dumps

INJECT_FAILURE_ENV = "DRAKE_SUTURE_STUDY_INJECT_FAILURE"

def resolve_scenario(name: str, override: str | None = None, scenario_file=None):
    """The base scenario of a study: scenario ``name`` of ``scenario_file`` (default: the shipped
    scenarios, exp1|exp2|exp3), with optional YAML ``override`` applied
    (:func:`drake_suture.scenario.LoadScenario`). The one place a name becomes a scenario.

    Raises:
      ValueError: an unknown name (listing the file's), an unreadable file or bad overrides.
    """
    from drake_suture.scenario import LoadScenario

    return LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=override or None)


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
        """This distribution with the fields of a YAML mapping replaced (e.g. ``'grasp_n: [0, 0.3]'``); validated."""
        if not text:
            return self.validate()
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ValueError(f"--distribution is not YAML: {' '.join(str(err).split())}") from err
        if not isinstance(data, dict):
            raise ValueError(f"--distribution must be a YAML mapping of fields; got {text!r}")
        names = [f.name for f in dataclasses.fields(self)]
        changes = {}
        for key, value in data.items():
            if key not in names:
                raise ValueError(f"--distribution: unknown field {key!r}; known: {', '.join(names)}")
            changes[key] = tuple(value) if isinstance(value, list) else value
        return dataclasses.replace(self, **changes).validate()

    def sample(self, seed: int, index: int) -> dict:
        """Operator ``index`` of the study seeded ``seed``: its parameters (plain numbers)
        and its run ``seed``, from ``numpy.random.default_rng([seed, index])``."""
        rng = np.random.default_rng([int(seed), int(index)])

        def u(bounds) -> float:
            return float(rng.uniform(bounds[0], bounds[1]))

        run_seed = int(rng.integers(0, 2**31 - 1))
        lat_lo, lat_hi = (int(v) for v in self.tracker_latency_frames)
        return {
            "seed": run_seed,
            "intended_n": u(self.grasp_n),
            "intended_alpha": u(self.grasp_alpha),
            "compliance": u(self.compliance),
            "stiffness_trans": u(self.stiffness_translational),
            "stiffness_rot": u(self.stiffness_rotational),
            "damping_trans": u(self.damping_translational),
            "damping_rot": u(self.damping_rotational),
            "tremor_amplitude_n": u(self.tremor_amplitude),
            "tremor_frequency_hz": u(self.tremor_frequency),
            "reaction_delay_s": u(self.reaction_delay),
            "tracker_position_noise_m": u(self.tracker_position_noise),
            "tracker_rotation_noise_rad": u(self.tracker_rotation_noise),
            "tracker_latency_frames": int(rng.integers(lat_lo, lat_hi + 1)),
        }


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


#: runs.csv's columns: the key, the operator's parameters, the run's result.
KEY = ("operator", "guidance", "seed")
PARAMETERS = ("intended_n", "intended_alpha", "compliance", "stiffness_trans", "stiffness_rot", "damping_trans",
              "damping_rot", "tremor_amplitude_n", "tremor_frequency_hz", "reaction_delay_s",
              "tracker_position_noise_m", "tracker_rotation_noise_rad", "tracker_latency_frames")
RESULTS = ("outcome", "outcome_reason", "error", "grasp_n", "grasp_alpha", "grasp_time_s", "min_joint_margin",
           "peak_joint_speed_normalized", "min_tov_manipulability", "max_tip_error_m", "peak_guidance_force_n",
           "wall_time_s")
COLUMNS = KEY + PARAMETERS + RESULTS
#: Columns that vary from run to run of the same seed (left out of "same table" comparisons).
TIMING_COLUMNS = ("wall_time_s",)


def result_fields(summary: dict) -> dict:
    """The runs.csv result fields of one run's summary.

    ``min_joint_margin`` is the smallest of the per-joint margins (fraction of the
    range) during the stitch, ``peak_joint_speed_normalized`` the largest per-joint
    peak speed (fraction of the range per second); None where the run never stitched.
    """
    margin = summary.get("min_joint_margin_fraction")
    speed = summary.get("peak_joint_speed_normalized")
    z = summary.get("grasp_z")
    return {
        "outcome": summary["outcome"],
        "outcome_reason": summary.get("outcome_reason"),
        "error": None,
        "grasp_n": None if z is None else z[0],
        "grasp_alpha": None if z is None else z[1],
        "grasp_time_s": summary.get("grasp_time_s"),
        "min_joint_margin": None if margin is None else min(margin),
        "peak_joint_speed_normalized": None if speed is None else max(speed),
        "min_tov_manipulability": summary.get("min_tov_manipulability"),
        "max_tip_error_m": summary.get("max_tip_error_m"),
        "peak_guidance_force_n": summary.get("peak_guidance_force_n"),
        "wall_time_s": summary.get("wall_time_s"),
    }


def _error_fields(err: BaseException | str, wall: float | None) -> dict:
    text = err if isinstance(err, str) else f"{type(err).__name__}: {err}"
    line = " ".join(str(text).split())[:500]
    fields = {name: None for name in RESULTS}
    fields.update(outcome="error", error=line, wall_time_s=wall)
    return fields


def run_one(spec: dict) -> dict:
    """One run of a study (what a Ray task executes): the result fields of its summary, or
    of its error. Never raises for a failed run: the error is the result."""
    from drake_suture.run import run_scenario

    t = time.perf_counter()
    try:
        if spec.get("inject_failure") == "exit":
            os._exit(3)
        if spec.get("inject_failure"):
            raise RuntimeError(f"injected failure in the worker (test hook {INJECT_FAILURE_ENV})")
        summary = run_scenario(spec["scenario"], None, plots=False).summary
        return result_fields(summary)
    except Exception as err:  # the run's error is its result; the study goes on
        return _error_fields(err, time.perf_counter() - t)


# --- runs.csv -----------------------------------------------------------------------------------------


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _line(row: dict) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(row.get(c)) for c in COLUMNS])
    return buf.getvalue()


def _parse(raw: dict) -> dict:
    row = {}
    for name in COLUMNS:
        text = raw.get(name, "")
        if name in ("operator", "seed", "tracker_latency_frames"):
            row[name] = int(text)
        elif name == "guidance":
            row[name] = text == "true"
        elif name in ("outcome", "outcome_reason", "error"):
            row[name] = text or None
        else:
            row[name] = float(text) if text else None
    return row


class RunTable:
    """``runs.csv``: read (dropping a half-written last line), appended line by line, sorted at the end."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: list[dict] = []
        if self.path.exists():
            text = self.path.read_text()
            if text and not text.endswith("\n"):  # a line cut short by a crash: not a run
                text = text[:text.rfind("\n") + 1]
                self._rewrite_text(text)
            reader = csv.DictReader(io.StringIO(text))
            if text and tuple(reader.fieldnames or ()) != COLUMNS:
                raise ValueError(f"{self.path} is not a runs table of this version (its columns differ); "
                                 "choose another --out")
            try:
                self.rows = [_parse(r) for r in reader]
            except (TypeError, ValueError) as err:
                raise ValueError(f"{self.path} holds a malformed row ({err}); choose another --out") from err
        if not self.rows and not (self.path.exists() and self.path.stat().st_size):
            self._rewrite_text(",".join(COLUMNS) + "\n")

    def keys(self) -> set:
        return {(r["operator"], r["guidance"], r["seed"]) for r in self.rows}

    def append(self, row: dict) -> None:
        """Appends one run: the whole line in one write, flushed to disk."""
        data = _line(row).encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        self.rows.append(row)

    def drop(self, keys: set) -> None:
        self.rows = [r for r in self.rows if (r["operator"], r["guidance"], r["seed"]) not in keys]
        self.sort()

    def sort(self) -> None:
        """Rewrites the table sorted by operator, then unguided before guided (atomically)."""
        self.rows.sort(key=lambda r: (r["operator"], r["guidance"], r["seed"]))
        text = ",".join(COLUMNS) + "\n" + "".join(_line(r) for r in self.rows)
        if not self.path.exists() or self.path.read_text() != text:
            self._rewrite_text(text)

    def _rewrite_text(self, text: str) -> None:
        _atomic_write(self.path, text)


def _atomic_write(path: Path, data: str | bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --- statistics ---------------------------------------------------------------------------------------

#: The metrics stats.json compares, and which direction is better.
METRICS = {
    "min_joint_margin": "higher",
    "peak_joint_speed_normalized": "lower",
    "min_tov_manipulability": "higher",
    "max_tip_error_m": "lower",
    "grasp_time_s": "lower",
    "peak_guidance_force_n": "lower",
}
_Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int) -> list[float] | None:
    """The 95 % Wilson score interval of a proportion (None for n = 0)."""
    if n <= 0:
        return None
    p = successes / n
    d = 1 + _Z95**2 / n
    centre = (p + _Z95**2 / (2 * n)) / d
    half = _Z95 * math.sqrt(p * (1 - p) / n + _Z95**2 / (4 * n * n)) / d
    return [max(0.0, centre - half), min(1.0, centre + half)]


def rank_biserial(differences) -> float | None:
    """Matched-pairs rank-biserial correlation of paired differences (zeros dropped):
    ``(R⁺ − R⁻)/(R⁺ + R⁻)`` over the ranks of ``|d|``; +1 when every difference is positive."""
    from scipy.stats import rankdata

    d = np.asarray(differences, float)
    d = d[d != 0]
    if not len(d):
        return None
    r = rankdata(np.abs(d))
    return float((r[d > 0].sum() - r[d < 0].sum()) / r.sum())


def paired_comparison(guided, unguided) -> dict:
    """Medians, the Wilcoxon signed-rank test (two-sided, zeros dropped) and the effect size of
    paired samples (guided − unguided)."""
    import warnings

    from scipy.stats import wilcoxon

    g, u = np.asarray(guided, float), np.asarray(unguided, float)
    d = g - u
    out = {"pairs": int(len(d)), "median_guided": float(np.median(g)) if len(g) else None,
           "median_unguided": float(np.median(u)) if len(u) else None,
           "median_difference": float(np.median(d)) if len(d) else None,
           "statistic": None, "p_value": None,
           "effect_size": {"name": "matched-pairs rank-biserial correlation (guided - unguided)",
                           "value": rank_biserial(d)},
           "note": None}
    if np.count_nonzero(d) == 0:
        out["note"] = "no pair with a nonzero difference: no test"
        return out
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = wilcoxon(g, u, zero_method="wilcox", alternative="two-sided")
    out["statistic"], out["p_value"] = float(res.statistic), float(res.pvalue)
    if caught:
        out["note"] = "; ".join(sorted({str(w.message).split("\n")[0] for w in caught}))
    return out


def _rate(flags) -> dict:
    k, n = int(sum(flags)), len(flags)
    return {"successes": k, "runs": n, "rate": k / n if n else None, "ci95": wilson_interval(k, n)}


def _mcnemar(pairs) -> dict:
    from scipy.stats import binomtest

    b = sum(1 for g, u in pairs if g and not u)
    c = sum(1 for g, u in pairs if u and not g)
    p = float(binomtest(b, b + c, 0.5).pvalue) if b + c else None
    return {"test": "exact McNemar (binomial test on the discordant pairs)", "guided_only": b,
            "unguided_only": c, "p_value": p}


def compute_stats(rows: list[dict], operators: int) -> dict:
    """stats.json's content from the runs of operators ``0 .. operators − 1``."""
    by = {}
    for r in rows:
        if r["operator"] < operators:
            by[(r["operator"], r["guidance"])] = r
    pairs = [(by[(i, True)], by[(i, False)]) for i in range(operators) if (i, True) in by and (i, False) in by]
    runs = [r for r in by.values()]
    out = {
        "operators": operators,
        "runs": len(runs),
        "pairs": len(pairs),
        "errors": sum(1 for r in runs if r["outcome"] == "error"),
        "outcomes": {arm: {o: sum(1 for r in runs if r["guidance"] == flag and r["outcome"] == o)
                           for o in sorted({r["outcome"] for r in runs if r["guidance"] == flag})}
                     for arm, flag in (("guided", True), ("unguided", False))},
    }
    for name, ok in (("success", lambda r: r["outcome"] == "completed"),
                     ("grasp", lambda r: r["grasp_time_s"] is not None)):
        out[name] = {
            "definition": ("outcome == completed (stitch done, no joint saturated, tip within path_tolerance)"
                           if name == "success" else "the gripper closed on the needle"),
            "guided": _rate([ok(r) for r in runs if r["guidance"]]),
            "unguided": _rate([ok(r) for r in runs if not r["guidance"]]),
            "paired_test": _mcnemar([(ok(g), ok(u)) for g, u in pairs]),
        }
    metrics = {}
    for metric, better in METRICS.items():
        both = [(g[metric], u[metric]) for g, u in pairs if g[metric] is not None and u[metric] is not None]
        cmp = paired_comparison([b[0] for b in both], [b[1] for b in both])
        cmp["better"] = better
        cmp["over"] = "the pairs in which both runs have a value (both grasped; both stitched for the stitch metrics)"
        metrics[metric] = cmp
    out["metrics"] = metrics
    return out


# --- the study ----------------------------------------------------------------------------------------


def check_address(address: str, timeout: float = 2.0) -> None:
    """Raises ValueError unless ``address`` (``host:port``, ``ray://host:port``) accepts a TCP
    connection within ``timeout`` seconds (``auto`` is left to Ray)."""
    if address == "auto":
        return
    text = address.split("://", 1)[-1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT (e.g. 10.0.0.5:6379) or ray://HOST:PORT; got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ValueError(f"--address {address}: cannot reach a Ray cluster there ({err.strerror or err}); "
                         "start one with `ray start --head` or omit --address to run locally") from err


@dataclass
class StudyResult:
    out: Path
    stats: dict
    rows: list = field(repr=False)
    computed: int = 0
    figures: list = field(default_factory=list)


def _check_out(out) -> Path:
    text = os.fspath(out) if out is not None else ""
    if not str(text).strip():
        raise ValueError("--out must name a folder; got an empty path")
    path = Path(text).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {text!r} is a file, not a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"--out {text!r}: {str(probe)!r} is not a writable folder")
    return path


def _injected_failures() -> set:
    text = os.environ.get(INJECT_FAILURE_ENV, "").strip()
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        index, arm, *kind = item.split(":")
        kind = kind[0] if kind else "raise"
        if not index.isdigit() or arm not in ("guided", "unguided") or kind not in ("raise", "exit"):
            raise ValueError(f"{INJECT_FAILURE_ENV} must be OPERATOR:guided|unguided[:raise|exit] items; got {item!r}")
        out[(int(index), arm == "guided")] = kind
    return out


def run_study(name: str, operators: int, out, seed: int = 0, workers: int | None = None,
              address: str | None = None, override: str | None = None, scenario_file=None, progress: bool = True,
              retry_errors: bool = False, figures: bool = True,
              distribution: OperatorDistribution | str | None = None) -> StudyResult:
    """Runs (or resumes) a study; see the module docstring.

    Args:
      name: the scenario (see :func:`resolve_scenario`).
      operators: how many operators (N >= 1); each runs guided and unguided.
      out: the study folder (created; a folder holding another study is refused).
      seed: the study's seed (integer >= 0).
      workers: local Ray worker processes (default: all cores); ignored with ``address``.
      address: an existing Ray cluster (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``).
      override: YAML overrides of the base scenario (the sampled fields replace theirs).
      scenario_file: the scenarios file ``name`` is in (default: the shipped one).
      progress: show a tqdm progress bar (stderr).
      retry_errors: run again the runs recorded with ``outcome = error``.
      figures: write the figures.
      distribution: the operators' :class:`OperatorDistribution` (default: the documented
        one), or YAML overrides of its fields (``'grasp_n: [0, 0.3]'``).
    Raises:
      ValueError: bad input, before anything is started or written.
    """
    if isinstance(operators, bool) or not isinstance(operators, (int, np.integer)) or operators <= 0:
        raise ValueError(f"--operators must be an integer >= 1; got {operators!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"--seed must be an integer >= 0; got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers <= 0):
        raise ValueError(f"--workers must be an integer >= 1; got {workers!r}")
    if distribution is None or isinstance(distribution, str):
        distribution = OperatorDistribution().with_overrides(distribution)
    else:
        distribution.validate()
    base = resolve_scenario(name, override, scenario_file)
    failures = _injected_failures()
    if address:
        check_address(address)
    folder = _check_out(out)
    identity = {"scenario": name, "scenario_file": None if scenario_file is None else str(Path(scenario_file).absolute()),
                "seed": int(seed), "override": override or None,
                "distribution": dataclasses.asdict(distribution), "columns": list(COLUMNS)}
    meta = folder / "study.json"
    if meta.exists():
        import json

        try:
            previous = json.loads(meta.read_text())
        except ValueError as err:
            raise ValueError(f"{meta} is not readable JSON ({err}); choose another --out") from err
        if previous != json.loads(dumps(identity)):
            raise ValueError(f"--out {str(out)!r} holds another study (scenario {previous.get('scenario')!r}, seed "
                             f"{previous.get('seed')!r}, its overrides or distribution differ); choose another --out")
    elif folder.exists() and (folder / "runs.csv").exists():
        raise ValueError(f"--out {str(out)!r} holds a runs.csv without its study.json; choose another --out")

    folder.mkdir(parents=True, exist_ok=True)
    lock = _lock(folder)
    try:
        if not meta.exists():
            _atomic_write(meta, dumps(identity) + "\n")
        table = RunTable(folder / "runs.csv")
        params = [distribution.sample(seed, i) for i in range(int(operators))]
        if retry_errors:
            table.drop({(r["operator"], r["guidance"], r["seed"]) for r in table.rows if r["outcome"] == "error"})
        done = table.keys()
        specs = []
        for i, p in enumerate(params):
            for guidance in (False, True):
                if (i, guidance, p["seed"]) in done:
                    continue
                specs.append({"operator": i, "guidance": guidance, "params": p,
                              "scenario": operator_scenario(base, p, guidance, distribution.tremor_bandwidth),
                              "inject_failure": failures.get((i, guidance))})
        computed = 0
        try:  # the input was checked above: a ValueError from here on is a failure, not bad input (exit 1)
            if specs:
                computed = _execute(specs, table, workers, address, progress, name)
            table.sort()
            stats = compute_stats(table.rows, int(operators))
            stats = {"scenario": name, "seed": int(seed), "override": override or None,
                     "distribution": dataclasses.asdict(distribution), **stats}
            _atomic_write(folder / "stats.json", dumps(stats) + "\n")
            written = []
            if figures:
                from drake_suture.study_plots import write_study_figures

                written = write_study_figures([r for r in table.rows if r["operator"] < operators],
                                              base.resolved_scene(), folder, num_samples=base.num_samples,
                                              lam=base.lam, limits=base.joint_limits(), name=name)
        except ValueError as err:
            raise RuntimeError(f"the study stopped after its input was checked: {err} (runs.csv keeps the "
                               "finished runs; run the same command again to resume)") from err
        return StudyResult(out=folder, stats=stats, rows=table.rows, computed=computed, figures=written)
    finally:
        lock.close()


def _lock(folder: Path):
    import fcntl

    f = open(folder / ".study.lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ValueError(f"another study is writing {folder} right now")
    return f


def _execute(specs: list[dict], table: RunTable, workers, address, progress: bool, name: str) -> int:
    """Runs ``specs`` as Ray tasks, appending each finished run to ``table``; returns how many."""
    import signal

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports: nothing leaves localhost
    import ray
    from tqdm import tqdm

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    common = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR", configure_logging=True)
    if address:
        ray.init(address=address, **{k: v for k, v in common.items() if k != "include_dashboard"})
    else:
        # address="local": always a private instance, even when a cluster runs on this machine
        ray.init(address="local", num_cpus=int(workers or os.cpu_count() or 1), _node_ip_address="127.0.0.1",
                 **common)
    # SIGINT/SIGTERM are deferred to between waits and then handed to the handlers that were
    # there before (the CLI's: exit 130/143). Raised inside Ray's blocking calls they would
    # come out as a plain KeyboardInterrupt; Ray also installs handlers of its own.
    received = []
    for s in handlers:
        signal.signal(s, lambda signum, frame: received.append(signum))
    task = ray.remote(num_cpus=1, max_retries=0)(run_one)
    pending = {}
    count = 0
    errors = 0
    bar = tqdm(total=len(specs), desc=f"study {name}", unit="run", disable=not progress, dynamic_ncols=True,
               file=sys.stderr, mininterval=0.5)
    try:
        for spec in specs:
            pending[task.remote({"scenario": spec["scenario"], "inject_failure": spec["inject_failure"]})] = spec
        while pending:
            if received:
                _deliver(received[0], handlers)
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)  # short: signals get handled
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    fields = ray.get(ref)
                except ray.exceptions.RayError as err:  # the worker died, or Ray lost the task
                    fields = _error_fields(f"{type(err).__name__}: the worker process died or Ray lost the task "
                                           "(Ray's message on stderr)", None)
                    bar.write(f"operator {spec['operator']} {'guided' if spec['guidance'] else 'unguided'}: "
                              f"{type(err).__name__}: {' '.join(str(err).split())[:400]}", file=sys.stderr)
                row = {"operator": spec["operator"], "guidance": spec["guidance"], **spec["params"], **fields}
                table.append(row)
                count += 1
                errors += row["outcome"] == "error"
                bar.update(1)
                if errors:
                    bar.set_postfix(errors=errors)
    except KeyboardInterrupt:
        bar.close()
        print(f"drake-suture study: stopped with {len(table.rows)} runs in {table.path} ({len(pending)} in flight "
              "lost); run the same command to resume", file=sys.stderr)
        raise
    finally:
        bar.close()
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished or gone
                pass
        ray.shutdown()
        for s, h in handlers.items():
            signal.signal(s, h)
    return count


def _deliver(signum: int, handlers: dict) -> None:
    """Calls the handler that was in place for ``signum`` before the study (it raises)."""
    import signal

    handler = handlers.get(signum)
    if callable(handler):
        handler(signum, None)
    if handler == signal.SIG_IGN:
        return
    raise KeyboardInterrupt() if signum == signal.SIGINT else SystemExit(128 + signum)


def _cmd_study(args) -> int:
    result = run_study(args.name, args.operators, args.out, seed=args.seed, workers=args.workers,
                       address=args.address, override=args.override, scenario_file=args.scenario_file,
                       progress=not args.no_progress,
                       retry_errors=args.retry_errors, figures=not args.no_figures, distribution=args.distribution)
    s = result.stats
    lines = [f"{result.computed} runs computed, {s['runs']} in the table ({s['errors']} errors): {result.out / 'runs.csv'}"]
    for arm in ("guided", "unguided"):
        r = s["success"][arm]
        ci = r["ci95"]
        lines.append(f"success {arm}: {r['successes']}/{r['runs']}" +
                     (f" = {r['rate']:.1%} (95 % CI {ci[0]:.1%}-{ci[1]:.1%})" if ci else ""))
    for metric, m in s["metrics"].items():
        if m["pairs"]:
            p = m["p_value"]
            lines.append(f"{metric}: median guided {m['median_guided']:.4g}, unguided {m['median_unguided']:.4g} "
                         f"({m['pairs']} pairs; Wilcoxon p = {p:.3g})" if p is not None else
                         f"{metric}: {m['pairs']} pairs; {m['note']}")
    print("\n".join(lines))
    print(f"wrote stats.json" + (" and the figures" if result.figures else "") + f" in {result.out}/")
    return 0


def register(subparsers) -> None:
    """Adds the ``study`` subcommand."""
    p = subparsers.add_parser(
        "study", help="a simulated user study: N sampled operators, each guided and unguided, on Ray",
        description="Samples N operators (see drake_suture.study.OperatorDistribution), runs each with and "
                    "without guidance (same seed) as Ray tasks, and writes runs.csv, stats.json and figures. "
                    "Resumable: the same command again computes only the missing runs.")
    p.add_argument("name", metavar="NAME", help="a scenario of the scenarios file (shipped: exp1, exp2, exp3)")
    p.add_argument("--scenario-file", metavar="FILE", help="a YAML file of named scenarios (default: the shipped one)")
    p.add_argument("--operators", type=int, required=True, metavar="N", help="how many operators (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="the study's seed (default 0)")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="local Ray worker processes (default: all cores)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="an existing Ray cluster's HOST:PORT (from `ray start --head`), or ray://HOST:PORT")
    p.add_argument("--out", required=True, metavar="DIR", help="the study folder")
    p.add_argument("--override", help="YAML overrides of the base scenario, e.g. 'reach_timeout: 4.0'")
    p.add_argument("--distribution", metavar="YAML",
                   help="YAML overrides of the operator distribution's ranges, e.g. 'grasp_n: [0, 0.3]' "
                        "(see drake_suture.study.OperatorDistribution)")
    p.add_argument("--retry-errors", action="store_true", help="run again the runs recorded as errors")
    p.add_argument("--no-figures", action="store_true", help="write runs.csv and stats.json only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_study)


__all__ = ["COLUMNS", "OperatorDistribution", "RunTable", "StudyResult", "compute_stats", "operator_scenario",
           "paired_comparison", "rank_biserial", "register", "resolve_scenario", "run_one", "run_study",
           "wilson_interval"]
