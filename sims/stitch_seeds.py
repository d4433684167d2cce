"""Experiment 3's stitch under each time law, over tracker seeds: completed, tip error, PSM effort saturation.

    python sims/stitch_seeds.py [--seeds 0-9] [--profiles trapezoid,quintic,constant] [--jobs N]
                                [--scenario exp3] [--override YAML]

Runs ``drake-suture run exp3 --seed K --override 'stitch_profile: P'`` for every seed and
profile asked (as :func:`drake_suture.run.run_scenario` does, no figures) and prints a markdown
table per profile: the outcome, the grasp reached, the stitch's duration, the maximum needle-tip
error and the spans where a PSM joint's demanded effort exceeded the dVRK's maximum
(``psm_effort_saturated``), then the worst seed. docs/experiments.md's time-law table is its output.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor


def _run(job):
    scenario, seed, profile, override = job
    from drake_suture.run import run_scenario
    from drake_suture.scenario import LoadScenario

    text = f"tracker: {{seed: {seed}}}\nstitch_profile: {profile}" + (f"\n{override}" if override else "")
    return seed, profile, run_scenario(LoadScenario(scenario_name=scenario, scenario_text=text), None, plots=False).summary


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",")]


def table(profile: str, rows: list) -> str:
    out = [f"`stitch_profile: {profile}`", "", "| seed | outcome | grasp `z` | stitch | max tip error | PSM effort saturated |",
           "|---|---|---|---|---|---|"]
    for seed, s in rows:
        sat = s["psm_effort_saturated"]
        spans = "; ".join(f"joint {j}: " + ", ".join(f"{a:.3f}–{b:.3f} s" for a, b in v) for j, v in sat.items()) or "none"
        tip = "—" if s["max_tip_error_m"] is None else f"{s['max_tip_error_m'] * 1e3:.2f} mm"
        z = "—" if s["grasp_z"] is None else f"[{s['grasp_z'][0]:.4f}, {s['grasp_z'][1]:.4f}]"
        dur = "—" if s["stitch_duration_s"] is None else f"{s['stitch_duration_s']:.3f} s"
        out.append(f"| {seed} | {s['outcome']} | {z} | {dur} | {tip} | {spans} |")
    tips = [s["max_tip_error_m"] for _, s in rows if s["max_tip_error_m"] is not None]
    if tips:
        worst = max(rows, key=lambda r: r[1]["max_tip_error_m"] or 0.0)
        out += ["", f"worst: seed {worst[0]}, {max(tips) * 1e3:.2f} mm; completed {sum(s['outcome'] == 'completed' for _, s in rows)}"
                    f"/{len(rows)}; seeds with a PSM effort-saturation span: {sum(bool(s['psm_effort_saturated']) for _, s in rows)}"]
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="0-9", help="tracker seeds: A-B or a comma list (default 0-9)")
    parser.add_argument("--profiles", default="trapezoid", help="comma list of time laws (default trapezoid)")
    parser.add_argument("--scenario", default="exp3", help="the scenario (default exp3)")
    parser.add_argument("--override", default="", help="extra YAML overrides for every run")
    parser.add_argument("--jobs", type=int, default=2, help="parallel runs (default 2)")
    args = parser.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
    except ValueError:
        parser.error("--seeds must be A-B or a comma list of integers")
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    jobs = [(args.scenario, seed, p, args.override) for p in profiles for seed in seeds]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(_run, jobs))
    for p in profiles:
        print(table(p, [(seed, s) for seed, q, s in results if q == p]))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
