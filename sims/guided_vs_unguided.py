"""The paper's comparison in one script: a scenario with and without the guidance, side by side.

    python sims/guided_vs_unguided.py [NAME] [--scenario-file F] [--override YAML] [--out DIR]

Runs the named scenario (default ``exp3``) twice through the library — once as it is,
once with ``guidance: false`` (the operator reaches for the grasp it intends, with no
force cues) — and prints one table: the verdict, the grasp, how close each PSM joint
came to its limits during the stitch (fraction of its range), the peak joint speed, the
smallest TOV manipulability and the largest tip error. ``--out DIR`` keeps each run's
``summary.json`` and figures in ``DIR/guided`` and ``DIR/unguided``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(f"{x:.{digits}f}" for x in value) + "]"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def compare(name: str = "exp3", scenario_file=None, override: str | None = None, out=None) -> dict:
    """Both runs' summaries, ``{"guided": ..., "unguided": ...}``."""
    summaries = {}
    for label, extra in (("guided", ""), ("unguided", "guidance: false")):
        text = "\n".join(x for x in (override, extra) if x)
        scenario = LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=text or None)
        folder = None if out is None else Path(out) / label
        summaries[label] = run_scenario(scenario, folder, plots=folder is not None).summary
    return summaries


def table(summaries: dict) -> str:
    rows = [("outcome", lambda s: f"{s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")),
            ("grasp z = [n, α]", lambda s: _fmt(s["grasp_z"])),
            ("grasp time [s]", lambda s: _fmt(s["grasp_time_s"])),
            ("min joint margin (fraction of range)", lambda s: _fmt(s["min_joint_margin_fraction"])),
            ("joints at a limit", lambda s: ", ".join(map(str, s["saturated_joints"])) or "none"),
            ("peak joint speed (ranges/s)", lambda s: _fmt(max(s["peak_joint_speed_normalized"] or [0.0]))),
            ("min TOV manipulability", lambda s: _fmt(s["min_tov_manipulability"])),
            ("max tip error [mm]", lambda s: _fmt(None if s["max_tip_error_m"] is None else 1e3 * s["max_tip_error_m"], 2))]
    lines = ["| | guided | unguided |", "|---|---|---|"]
    lines += [f"| {label} | {get(summaries['guided'])} | {get(summaries['unguided'])} |" for label, get in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", nargs="?", default="exp3", help="scenario name (default exp3)")
    parser.add_argument("--scenario-file", help="a scenarios YAML file (default: the shipped one)")
    parser.add_argument("--override", help="YAML applied to both runs")
    parser.add_argument("--out", help="keep both runs' files here")
    args = parser.parse_args(argv)
    try:
        summaries = compare(args.name, args.scenario_file, args.override, args.out)
    except ValueError as err:
        print(f"guided_vs_unguided: error: {err}", file=sys.stderr)
        return 2
    print(table(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
