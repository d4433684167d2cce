"""A study's statistics (``stats.json``): paired comparisons of guided and unguided runs.

Per metric of :data:`METRICS`, the medians with and without guidance, the paired Wilcoxon
signed-rank test and the matched-pairs rank-biserial effect size; success and grasp rates
with 95 % Wilson intervals and an exact McNemar test on the discordant pairs.
"""

from __future__ import annotations

import math

import numpy as np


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


__all__ = ["METRICS", "compute_stats", "paired_comparison", "rank_biserial", "wilson_interval"]
