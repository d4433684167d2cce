"""A study's statistics (``stats.json``): its endpoints, declared before any run, and how they are tested.

Endpoints (:data:`PRIMARY`, :data:`SECONDARY`; ``stats.json`` repeats them under ``endpoints``):

- primary, binary, per run: ``stitch_within_limits`` — the run grasped the needle and stitched to
  the end with no PSM joint reaching its limit (the paper's criterion: a grasp that drives a
  joint into its limit during the stitch forces a re-grasp); ``completed`` — the verdict
  ``completed`` (that, and the needle's tip within ``path_tolerance`` of the planned path);
- secondary, continuous, per run that stitched: the smallest joint margin, the peak joint speed,
  the smallest task-oriented-velocity manipulability, the largest tip error (each over the
  stitch); the time to grasp (per run that grasped); and ``grasped`` (binary).

Intention to treat: every operator's pair counts. A run that never grasped (or errored) fails
the primary endpoints. A continuous metric exists only for runs that got that far: each
comparison says how many pairs lack it in the guided run, the unguided run or both, and tests
the pairs that have both (its p-value is of those pairs: a reader sees how many that is).

Tests: binary endpoints, the exact McNemar test on the discordant pairs and the paired risk
difference (guided − unguided); continuous, the two-sided Wilcoxon signed-rank test and the
median paired difference and the matched-pairs rank-biserial correlation. Effect sizes carry
95 % percentile bootstrap intervals (pairs resampled, :data:`BOOTSTRAP` resamples, seeded: the
same table gives the same numbers). p-values are Holm-corrected within each family (primary,
secondary). A comparison whose values are all equal, whose differences are all zero, or whose
values of one arm all sit at the metric's bound (a margin of 0: a joint at its limit) has no
test: it is reported as such (``degenerate``), with no p-value. Values within
:data:`AT_BOUND` of a bound count as at it (a margin of 1e-7 is a joint at its limit, and ranks
among such values would be noise).

The guidance force exists only where guidance is rendered: it is described for the guided arm
(median, quartiles), never compared with the unguided arm.
"""

from __future__ import annotations

import math

import numpy as np


#: The primary endpoints: name -> definition.
PRIMARY = {
    "stitch_within_limits": "grasped, and the stitch ran to its end with no PSM joint reaching its limit "
                            "(the paper's criterion); a run that never grasped fails it",
    "completed": "outcome == completed: stitch done, no joint at a limit, the tip within path_tolerance "
                 "of the planned path; a run that never grasped fails it",
}
#: The secondary endpoints: name -> (better direction, definition, the bound a value can sit at or None).
SECONDARY = {
    "min_joint_margin": ("higher", "the smallest joint margin during the stitch (fraction of the range)", 0.0),
    "peak_joint_speed_normalized": ("lower", "the largest joint speed during the stitch (range / s)", None),
    "min_tov_manipulability": ("higher", "the smallest task-oriented-velocity manipulability during the stitch",
                               None),
    "max_tip_error_m": ("lower", "the needle tip's largest distance from the planned path during the stitch [m]",
                        None),
    "grasp_time_s": ("lower", "the time from the start to the gripper closing on the needle [s]", None),
    "grasped": ("higher", "the gripper closed on the needle (binary)", None),
}
#: The metrics runs.csv holds that stats.json compares (continuous), and which direction is better.
METRICS = {name: v[0] for name, v in SECONDARY.items() if name != "grasped"}
#: Described for the guided arm only.
GUIDED_ONLY = {"peak_guidance_force_n": "the largest guidance force rendered before the grasp [N]"}
#: Bootstrap resamples for the effect sizes' intervals, and their seed.
BOOTSTRAP, BOOTSTRAP_SEED = 2000, 0
#: A value this close to its metric's bound counts as at it.
AT_BOUND = 1e-6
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


def bootstrap_interval(values, statistic, resamples: int = BOOTSTRAP, seed: int = BOOTSTRAP_SEED):
    """The 95 % percentile bootstrap interval of ``statistic`` over ``values`` (rows resampled with
    replacement; ``values`` an array whose first axis is the pairs); None for fewer than 2 rows or
    a statistic that is undefined on every resample."""
    x = np.asarray(values, float)
    if len(x) < 2:
        return None
    rng = np.random.default_rng(seed)
    stats = []
    for _ in range(int(resamples)):
        v = statistic(x[rng.integers(0, len(x), len(x))])
        if v is not None and math.isfinite(v):
            stats.append(v)
    if not stats:
        return None
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return [float(lo), float(hi)]


def holm(p_values: dict) -> dict:
    """Holm's step-down adjustment of a family ``{name: p or None}`` (None: no test, left out of
    the family): ``p_(k) ← max_{j <= k} min(1, (m − j + 1) p_(j))`` over the m tested."""
    tested = sorted((p, name) for name, p in p_values.items() if p is not None)
    m, running, out = len(tested), 0.0, {name: None for name in p_values}
    for k, (p, name) in enumerate(tested):
        running = max(running, min(1.0, (m - k) * p))
        out[name] = running
    return out


def paired_comparison(guided, unguided, bound: float | None = None) -> dict:
    """Medians, the Wilcoxon signed-rank test (two-sided, zeros dropped) and the effect sizes of
    paired samples (guided − unguided), with 95 % bootstrap intervals; ``bound``: the value the
    metric can sit at (values within :data:`AT_BOUND` of it are set to it first). A degenerate
    comparison (module docstring) has ``degenerate`` set and no p-value."""
    import warnings

    from scipy.stats import wilcoxon

    g, u = np.asarray(guided, float), np.asarray(unguided, float)
    at = {"guided": 0, "unguided": 0}
    if bound is not None:
        g = np.where(np.abs(g - bound) <= AT_BOUND, bound, g)
        u = np.where(np.abs(u - bound) <= AT_BOUND, bound, u)
        at = {"guided": int(np.sum(g == bound)), "unguided": int(np.sum(u == bound))}
    d = g - u
    n = int(len(d))
    out = {"pairs": n, "median_guided": float(np.median(g)) if n else None,
           "median_unguided": float(np.median(u)) if n else None,
           "median_difference": {"value": float(np.median(d)) if n else None,
                                 "ci95": bootstrap_interval(d, lambda x: float(np.median(x))) if n else None},
           "rank_biserial": {"value": rank_biserial(d), "ci95": bootstrap_interval(d, rank_biserial) if n else None},
           "at_bound": at if bound is not None else None,
           "statistic": None, "p_value": None, "degenerate": None, "note": None}
    if not n:
        out["degenerate"] = "no pair has the metric in both runs: no test"
    elif np.all(g == g[0]) and np.all(u == g[0]):
        out["degenerate"] = f"every value is {g[0]:.6g} in both arms: no test"
    elif np.count_nonzero(d) == 0:
        out["degenerate"] = "every paired difference is zero: no test"
    elif bound is not None and (at["guided"] == n or at["unguided"] == n):
        arm = "guided" if at["guided"] == n else "unguided"
        out["degenerate"] = f"every {arm} value sits at the bound {bound:g}: no test"
    if out["degenerate"]:
        return out
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = wilcoxon(g, u, zero_method="wilcox", alternative="two-sided")
    out["statistic"], out["p_value"] = float(res.statistic), float(res.pvalue)
    if caught:
        out["note"] = "; ".join(sorted({str(w.message).split("\n")[0] for w in caught}))
    return out


def binary_comparison(pairs) -> dict:
    """Rates per arm with 95 % Wilson intervals, the exact McNemar test on the discordant pairs
    and the paired risk difference (guided − unguided) with its 95 % bootstrap interval;
    ``pairs``: ``(guided ok, unguided ok)`` per operator."""
    from scipy.stats import binomtest

    x = np.asarray(pairs, float).reshape(-1, 2)
    n = len(x)
    b = int(np.sum((x[:, 0] == 1) & (x[:, 1] == 0)))
    c = int(np.sum((x[:, 0] == 0) & (x[:, 1] == 1)))

    def rate(k):
        return {"successes": int(k), "runs": n, "rate": k / n if n else None, "ci95": wilson_interval(int(k), n)}

    out = {"guided": rate(x[:, 0].sum()), "unguided": rate(x[:, 1].sum()),
           "risk_difference": {"value": float(np.mean(x[:, 0] - x[:, 1])) if n else None,
                               "ci95": bootstrap_interval(x[:, 0] - x[:, 1], lambda v: float(np.mean(v)))},
           "test": "exact McNemar (binomial test on the discordant pairs)", "guided_only": b, "unguided_only": c,
           "p_value": float(binomtest(b, b + c, 0.5).pvalue) if b + c else None,
           "degenerate": None if b + c else "no discordant pair (every pair agrees): no test"}
    return out


def _stitched_ok(r) -> bool:
    return (r["outcome"] != "error" and r["grasp_time_s"] is not None and not r.get("saturated_joints")
            and r.get("stitch_progress_final") is not None and r["stitch_progress_final"] >= 1.0 - 1e-9)


#: How each binary endpoint reads a run (intention to treat: an error, or no grasp, fails it).
BINARY = {
    "stitch_within_limits": _stitched_ok,
    "completed": lambda r: r["outcome"] == "completed",
    "grasped": lambda r: r["outcome"] != "error" and r["grasp_time_s"] is not None,
}


def compute_stats(rows: list[dict], operators: int) -> dict:
    """stats.json's content from the runs of operators ``0 .. operators − 1`` (module docstring)."""
    by = {}
    for r in rows:
        if r["operator"] < operators:
            by[(r["operator"], r["guidance"])] = r
    ids = [i for i in range(operators) if (i, True) in by and (i, False) in by]
    pairs = [(by[(i, True)], by[(i, False)]) for i in ids]
    runs = list(by.values())
    feasible = {}
    for (i, _), r in by.items():
        if r.get("feasible_fraction") is not None:
            feasible[i] = r["feasible_fraction"]
    out = {
        "operators": operators,
        "runs": len(runs),
        "pairs": len(pairs),
        "operators_without_pair": operators - len(pairs),
        "errors": sum(1 for r in runs if r["outcome"] == "error"),
        "endpoints": {"primary": PRIMARY, "secondary": {k: v[1] for k, v in SECONDARY.items()},
                      "guided_only": GUIDED_ONLY,
                      "analysis": "intention to treat over every pair; McNemar / Wilcoxon, Holm within each "
                                  "family; effect sizes with 95 % percentile bootstrap intervals "
                                  f"({BOOTSTRAP} resamples, seed {BOOTSTRAP_SEED})"},
        "scenes": {"drawn": len(feasible),
                   "without_feasible_grasp": sum(1 for v in feasible.values() if v == 0.0),
                   "feasible_fraction_median": float(np.median(list(feasible.values()))) if feasible else None,
                   "note": "a scene without a feasible grasp is kept (its runs count, and fail the primary "
                           "endpoints)"},
        "outcomes": {arm: {o: sum(1 for r in runs if r["guidance"] == flag and r["outcome"] == o)
                           for o in sorted({r["outcome"] for r in runs if r["guidance"] == flag})}
                     for arm, flag in (("guided", True), ("unguided", False))},
    }
    primary = {name: binary_comparison([(BINARY[name](g), BINARY[name](u)) for g, u in pairs])
               for name in PRIMARY}
    secondary = {}
    for name, (better, _, bound) in SECONDARY.items():
        if name in BINARY:
            secondary[name] = binary_comparison([(BINARY[name](g), BINARY[name](u)) for g, u in pairs])
            secondary[name]["better"] = better
            continue
        have = [(g[name] is not None, u[name] is not None) for g, u in pairs]
        both = [(g[name], u[name]) for g, u in pairs if g[name] is not None and u[name] is not None]
        cmp = paired_comparison([b[0] for b in both], [b[1] for b in both], bound)
        cmp["better"] = better
        cmp["missing"] = {"guided_only": sum(1 for hg, hu in have if not hg and hu),
                          "unguided_only": sum(1 for hg, hu in have if hg and not hu),
                          "both": sum(1 for hg, hu in have if not hg and not hu)}
        secondary[name] = cmp
    for family in (primary, secondary):
        adjusted = holm({name: c["p_value"] for name, c in family.items()})
        for name, c in family.items():
            c["p_holm"] = adjusted[name]
    out["primary"] = primary
    out["secondary"] = secondary
    guided_only = {}
    for name in GUIDED_ONLY:
        v = np.array([r[name] for r in runs if r["guidance"] and r[name] is not None], float)
        guided_only[name] = {"runs": int(len(v)),
                             "median": float(np.median(v)) if len(v) else None,
                             "quartiles": np.percentile(v, [25, 75]).tolist() if len(v) else None,
                             "max": float(v.max()) if len(v) else None,
                             "note": "rendered only with guidance: not compared with the unguided arm"}
    out["guided_only"] = guided_only
    return out


def _p(c: dict) -> str:
    if c.get("degenerate"):
        return c["degenerate"]
    return f"p = {c['p_value']:.3g}, Holm {c['p_holm']:.3g}"


def _ci(ci, fmt: str = ".3g", scale: float = 1.0) -> str:
    return f"[{ci[0] * scale:{fmt}}, {ci[1] * scale:{fmt}}]" if ci else "[n/a]"


def summary_lines(stats: dict) -> list[str]:
    """stats.json's endpoints as text lines (the CLI's report)."""
    lines = []
    for family in ("primary", "secondary"):
        for name, c in stats[family].items():
            if "risk_difference" in c:
                g, u, rd = c["guided"], c["unguided"], c["risk_difference"]
                lines.append(f"{family} {name}: guided {g['successes']}/{g['runs']}, unguided {u['successes']}/"
                             f"{u['runs']}; difference {rd['value']:+.1%} 95 % CI "
                             f"{_ci(rd['ci95'], '+.1%')}; {_p(c)}" if g["runs"] else f"{family} {name}: no pair")
            else:
                m, miss = c["median_difference"], c["missing"]
                lines.append(f"{family} {name}: {c['pairs']} pairs with both (missing: guided only "
                             f"{miss['guided_only']}, unguided only {miss['unguided_only']}, both {miss['both']})"
                             + (f"; median guided {c['median_guided']:.4g}, unguided {c['median_unguided']:.4g}, "
                                f"difference {m['value']:+.4g} 95 % CI {_ci(m['ci95'], '+.4g')}" if c["pairs"] else "")
                             + f"; {_p(c)}")
    for name, d in stats["guided_only"].items():
        if d["runs"]:
            lines.append(f"{name} (guided runs only): median {d['median']:.3g}, quartiles "
                         f"{_ci(d['quartiles'])}, max {d['max']:.3g} over {d['runs']} runs")
    sc = stats["scenes"]
    lines.append(f"scenes: {sc['drawn']} drawn, {sc['without_feasible_grasp']} without a feasible grasp (kept)")
    return lines


__all__ = ["AT_BOUND", "BINARY", "BOOTSTRAP", "GUIDED_ONLY", "METRICS", "PRIMARY", "SECONDARY", "binary_comparison",
           "bootstrap_interval", "compute_stats", "holm", "paired_comparison", "rank_biserial", "summary_lines",
           "wilson_interval"]
