"""A study's result as Markdown: its endpoints' table, its outcomes and scenes, for docs/study.md.

:func:`markdown` renders a ``stats.json`` (:mod:`~drake_suture.study.stats`); :func:`replace_block`
puts it between the markers :data:`BEGIN` and :data:`END` of a document (``sims/study_report.py``
writes docs/study.md's result this way, so the text there is the command's output).
"""

from __future__ import annotations

BEGIN = "<!-- study-report: written by sims/study_report.py -->"
END = "<!-- /study-report -->"

_UNITS = {"max_tip_error_m": (1e3, "mm"), "grasp_time_s": (1.0, "s")}
_NAMES = {
    "stitch_within_limits": "stitch within the joint limits",
    "completed": "`completed`",
    "grasped": "grasped",
    "min_joint_margin": "min joint margin (fraction of range)",
    "peak_joint_speed_normalized": "peak joint speed (ranges / s)",
    "min_tov_manipulability": "min TOV manipulability",
    "max_tip_error_m": "max tip error",
    "grasp_time_s": "time to grasp",
}


def _pct(ci) -> str:
    return f"{ci[0]:.0%}–{ci[1]:.0%}" if ci else "n/a"


def _test(c: dict) -> str:
    if c.get("degenerate"):
        return c["degenerate"]
    return f"p = {c['p_value']:.2g} (Holm {c['p_holm']:.2g})"


def _binary_row(name: str, c: dict) -> str:
    g, u, rd = c["guided"], c["unguided"], c["risk_difference"]
    ci = rd["ci95"]
    diff = f"{rd['value']:+.0%} [{ci[0]:+.0%}, {ci[1]:+.0%}]" if ci else (
        "n/a" if rd["value"] is None else f"{rd['value']:+.0%}")
    return (f"| {_NAMES.get(name, name)} | {g['successes']}/{g['runs']} ({_pct(g['ci95'])}) | "
            f"{u['successes']}/{u['runs']} ({_pct(u['ci95'])}) | {diff} | McNemar {c['guided_only']} vs "
            f"{c['unguided_only']}: {_test(c)} |")


def _metric_row(name: str, c: dict) -> str:
    k, unit = _UNITS.get(name, (1.0, ""))
    u = f" {unit}" if unit else ""
    miss = c["missing"]
    if not c["pairs"]:
        return (f"| {_NAMES.get(name, name)} | — | — | — | no pair has it in both runs (missing: guided only "
                f"{miss['guided_only']}, unguided only {miss['unguided_only']}, both {miss['both']}) |")
    m = c["median_difference"]
    ci = m["ci95"]
    diff = f"{m['value'] * k:+.3g}{u}" + (f" [{ci[0] * k:+.3g}, {ci[1] * k:+.3g}]" if ci else "")
    r = c["rank_biserial"]
    rb = "" if r["value"] is None else f", r = {r['value']:+.2f}" + (
        f" [{r['ci95'][0]:+.2f}, {r['ci95'][1]:+.2f}]" if r["ci95"] else "")
    bound = c.get("at_bound")
    at = f"; at the limit: guided {bound['guided']}, unguided {bound['unguided']}" if bound else ""
    return (f"| {_NAMES.get(name, name)} | {c['median_guided'] * k:.3g}{u} | {c['median_unguided'] * k:.3g}{u} | "
            f"{diff}{rb} | Wilcoxon over {c['pairs']} pairs (missing: guided only {miss['guided_only']}, unguided "
            f"only {miss['unguided_only']}, both {miss['both']}{at}): {_test(c)} |")


def markdown(stats: dict, command: str) -> str:
    """The result of a study (its ``stats.json``) as Markdown, under the ``command`` that made it."""
    lines = [f"`{command}`", "",
             f"Scenario `{stats['scenario']}`, seed {stats['seed']}: {stats['operators']} operators, "
             f"{stats['runs']} runs, {stats['pairs']} pairs, {stats['errors']} errors. Scenes: "
             f"{stats['scenes']['drawn']} drawn, **{stats['scenes']['without_feasible_grasp']} without a feasible "
             f"grasp** (kept: their runs fail the primary endpoints); the median scene keeps "
             + (f"{stats['scenes']['feasible_fraction_median']:.1%}" if stats["scenes"]["feasible_fraction_median"]
                is not None else "n/a")
             + " of the grasp manifold inside the joint limits.", "",
             "| endpoint | guided | unguided | guided − unguided (95 % bootstrap CI) | test |",
             "|---|---|---|---|---|"]
    for family in ("primary", "secondary"):
        for name, c in stats[family].items():
            row = _binary_row(name, c) if "risk_difference" in c else _metric_row(name, c)
            lines.append(row.replace(f"| {_NAMES.get(name, name)} |", f"| {family}: {_NAMES.get(name, name)} |", 1))
    lines.append("")
    for arm in ("guided", "unguided"):
        outcomes = ", ".join(f"{n} {o}" for o, n in sorted(stats["outcomes"][arm].items(), key=lambda x: -x[1]))
        lines.append(f"- outcomes, {arm}: {outcomes}")
    f = stats["guided_only"]["peak_guidance_force_n"]
    if f["runs"]:
        lines.append(f"- peak guidance force (guided runs only, no comparison): median {f['median']:.2f} N, "
                     f"quartiles {f['quartiles'][0]:.2f}–{f['quartiles'][1]:.2f} N, max {f['max']:.2f} N "
                     f"over {f['runs']} runs")
    return "\n".join(lines) + "\n"


def replace_block(document: str, block: str) -> str:
    """``document`` with the text between :data:`BEGIN` and :data:`END` replaced by ``block``
    (ValueError when the markers are missing or out of order)."""
    start, end = document.find(BEGIN), document.find(END)
    if start < 0 or end < start:
        raise ValueError(f"the document has no {BEGIN!r} ... {END!r} block")
    return document[:start + len(BEGIN)] + "\n" + block + document[end:]


__all__ = ["BEGIN", "END", "markdown", "replace_block"]
