"""What each experiment shows under each PSM joint-limit set and stitch timing.

    python sims/limit_sets.py [--out DIR] [--jobs N]

Runs experiments 1–3 under ``psm_joint_limits: paper`` (Table II) and ``dvrk`` (the
hardware's range), and under ``stitch_timing: velocity_limited`` (Table II), as
``drake-suture run expK --override ...`` does, and prints docs/experiments.md's markdown
tables from the runs' summaries: outcome, grasp, the optimizer's z*, the minimum
joint margins (fractions of the set's ranges), saturated joints, the tip error, the
excursion beyond the dVRK's range, the stitch's peak speeds against the dVRK's
velocity limits and the duration chosen; then the experiment-2 / experiment-3
peak-speed ratio, normalized by range and raw. ``--out`` keeps each run's
``summary.json`` and figures in ``DIR/<set>/expK``.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

RUNS = [("paper", "psm_joint_limits: paper"), ("dvrk", "psm_joint_limits: dvrk"),
        ("velocity_limited", "stitch_timing: velocity_limited")]


def _run(job):
    k, label, override, out = job
    from drake_suture.run import run_scenario
    from drake_suture.scenario import LoadScenario

    out_dir = None if out is None else Path(out) / label / f"exp{k}"
    return k, label, run_scenario(LoadScenario(scenario_name=f"exp{k}", scenario_text=override), out_dir, plots=out_dir is not None).summary


def _vec(v, digits=3):
    return "—" if v is None else "[" + ", ".join(f"{x:.{digits}f}" for x in v) + "]"


def _progress(s) -> str:
    return "—" if s["stitch_duration_s"] is None else f"{s['stitch_duration_s']:.3f}"


def limit_set_table(summaries: dict) -> str:
    rows = ["| exp. | limits | outcome | grasp `z` | optimizer `z*` (status) | min joint margin (joint) | "
            "saturated | max tip error | beyond the dVRK's range (joint 2) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for k in (1, 2, 3):
        for label in ("paper", "dvrk"):
            s = summaries[(k, label)]
            opt = s["optimizer"]
            margin = np.asarray(s["min_joint_margin_fraction"], dtype=float)
            m = "—" if not np.all(np.isfinite(margin)) else f"{margin.min():.3f} (q{int(np.argmin(margin)) + 1})"
            tip = "—" if s["max_tip_error_m"] is None else f"{s['max_tip_error_m'] * 1e3:.2f} mm"
            rows.append(f"| {k} | {label} | {s['outcome']} | {_vec(s['grasp_z'])} | {_vec(opt['z_star'])} "
                        f"({opt['status']}) | {m} | {s['saturated_joints'] or 'none'} | {tip} | "
                        f"{np.rad2deg(s['hardware_limit_excursion'][1]):.1f}° |")
    return "\n".join(rows)


def timing_table(summaries: dict) -> str:
    rows = ["| exp. | timing | stitch duration | peak speed / dVRK limit, joints 1–6 | max tip error |",
            "|---|---|---|---|---|"]
    for k in (1, 2, 3):
        for label, timing in (("paper", "fixed"), ("velocity_limited", "velocity_limited")):
            s = summaries[(k, label)]
            tip = "—" if s["max_tip_error_m"] is None else f"{s['max_tip_error_m'] * 1e3:.2f} mm"
            rows.append(f"| {k} | {timing} | {_progress(s)} s | {_vec(s['stitch_speed_fraction_of_limit'], 2)} | {tip} |")
    return "\n".join(rows)


def speed_ratio(summaries: dict) -> str:
    from drake_suture.kinematics import psm

    s2, s3 = summaries[(2, "paper")], summaries[(3, "paper")]
    n2, n3 = np.asarray(s2["peak_joint_speed_normalized"]), np.asarray(s3["peak_joint_speed_normalized"])
    revolute = ~psm.PRISMATIC
    r2, r3 = np.asarray(s2["peak_joint_speed"])[revolute], np.asarray(s3["peak_joint_speed"])[revolute]
    j2, j3 = int(np.flatnonzero(revolute)[np.argmax(r2)]) + 1, int(np.flatnonzero(revolute)[np.argmax(r3)]) + 1
    return (f"exp. 2 / exp. 3 peak stitch speed (Table II, 1 s): normalized by range {n2.max():.2f} / {n3.max():.2f} "
            f"ranges/s = {n2.max() / n3.max():.2f}x (joint {int(np.argmax(n2)) + 1} / joint {int(np.argmax(n3)) + 1}); "
            f"raw, revolute joints {r2.max():.2f} / {r3.max():.2f} rad/s = {r2.max() / r3.max():.2f}x "
            f"(joint {j2} / joint {j3}); joint 1 alone {s2['peak_joint_speed'][0]:.2f} / "
            f"{s3['peak_joint_speed'][0]:.2f} rad/s = {s2['peak_joint_speed'][0] / s3['peak_joint_speed'][0]:.2f}x")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", help="keep each run's summary.json and figures in OUT/<set>/expK")
    parser.add_argument("--jobs", type=int, default=2, help="parallel runs (default 2)")
    args = parser.parse_args(argv)
    jobs = [(k, label, override, args.out) for label, override in RUNS for k in (1, 2, 3)]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        summaries = {(k, label): s for k, label, s in pool.map(_run, jobs)}
    print(limit_set_table(summaries))
    print()
    print(timing_table(summaries))
    print()
    print(speed_ratio(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
