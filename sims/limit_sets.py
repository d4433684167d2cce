"""What each experiment shows under each PSM joint-limit set, stitch timing and stitch time law.

    python sims/limit_sets.py [--out DIR] [--jobs N] [--profiles trapezoid,quintic,constant]

Two scene sets: the shipped ``exp1``–``exp3`` (the paper's, Table II) and ``exp1_dvrk``–``exp3_dvrk``
(placed for the dVRK's hardware range; their YAML sets ``psm_joint_limits: dvrk``). Runs, as
``drake-suture run NAME --override ...`` does:

- the limit-set table: ``exp1``–``exp3`` under ``psm_joint_limits: paper`` and ``dvrk``, and
  ``exp1_dvrk``–``exp3_dvrk`` under ``dvrk`` (fixed timing, the default time law): outcome,
  grasp, the optimizer's z*, the minimum joint margins (fractions of the set's ranges),
  saturated joints, the tip error, the excursion beyond the dVRK's range;
- the timing table: each scene set under its own limits, ``stitch_timing: fixed`` and
  ``velocity_limited``, for each ``stitch_profile`` asked: the duration, the stitch's peak joint
  speeds and accelerations against the dVRK's limits, the tip error, PSM effort saturation;
- the experiment-2 / experiment-3 peak-speed ratio of each set (fixed timing, default law),
  normalized by range and raw.

``--out`` keeps each run's ``summary.json`` and figures in ``DIR/<label>/<name>``.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

#: The scene sets: label → (scenario names, the limit set they run under for the timing table).
SETS = {"paper": (("exp1", "exp2", "exp3"), "paper"), "dvrk": (("exp1_dvrk", "exp2_dvrk", "exp3_dvrk"), "dvrk")}
PROFILES = ("trapezoid", "quintic", "constant")
DEFAULT_PROFILE = "trapezoid"


def _run(job):
    name, label, override, out = job
    from drake_suture.run import run_scenario
    from drake_suture.scenario import LoadScenario

    out_dir = None if out is None else Path(out) / label / name
    return name, label, run_scenario(LoadScenario(scenario_name=name, scenario_text=override), out_dir,
                                     plots=out_dir is not None).summary


def _vec(v, digits=3):
    return "—" if v is None else "[" + ", ".join(f"{x:.{digits}f}" for x in v) + "]"


def _tip(s) -> str:
    return "—" if s["max_tip_error_m"] is None else f"{s['max_tip_error_m'] * 1e3:.2f} mm"


def _key(limits: str, timing: str = "fixed", profile: str = DEFAULT_PROFILE) -> str:
    return f"{limits}-{timing}-{profile}"


def scene_sets() -> dict:
    """The entries of :data:`SETS` whose scenarios the scenarios file holds."""
    from drake_suture.scenario import scenario_names

    names = set(scenario_names())
    return {label: entry for label, entry in SETS.items() if set(entry[0]) <= names}


def jobs(profiles, out=None) -> list:
    """Every run the tables need: ``(scenario name, label, override YAML, out)``."""
    runs = {}
    for k in (1, 2, 3):
        for limits in ("paper", "dvrk"):
            runs[(f"exp{k}", _key(limits))] = f"psm_joint_limits: {limits}"
    for label, (names, limits) in scene_sets().items():
        for name in names:
            for timing in ("fixed", "velocity_limited"):
                for profile in profiles:
                    runs[(name, _key(limits, timing, profile))] = (f"psm_joint_limits: {limits}\nstitch_timing: {timing}\n"
                                                                  f"stitch_profile: {profile}")
    return [(name, key, override, out) for (name, key), override in runs.items()]


def limit_set_table(summaries: dict) -> str:
    rows = ["| scene | limits | outcome | grasp `z` | optimizer `z*` (status) | min joint margin (joint) | "
            "saturated | max tip error | beyond the dVRK's range (joint 2) |",
            "|---|---|---|---|---|---|---|---|---|"]
    cases = [(f"exp{k}", limits) for k in (1, 2, 3) for limits in ("paper", "dvrk")]
    cases += [(name, "dvrk") for name in scene_sets().get("dvrk", ((),))[0]]
    for name, limits in cases:
        s = summaries[(name, _key(limits))]
        opt = s["optimizer"]
        margin = np.asarray(s["min_joint_margin_fraction"], dtype=float)
        m = "—" if not np.all(np.isfinite(margin)) else f"{margin.min():.3f} (q{int(np.argmin(margin)) + 1})"
        rows.append(f"| {name} | {limits} | {s['outcome']} | {_vec(s['grasp_z'])} | {_vec(opt['z_star'])} "
                    f"({opt['status']}) | {m} | {s['saturated_joints'] or 'none'} | {_tip(s)} | "
                    f"{np.rad2deg(s['hardware_limit_excursion'][1]):.1f}° |")
    return "\n".join(rows)


def timing_table(summaries: dict, profiles) -> str:
    rows = ["| scene | limits | timing | profile | outcome | stitch duration | peak speed / dVRK limit, joints 1–6 | "
            "peak acceleration / dVRK limit (max, joint) | max tip error | PSM effort saturated |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for label, (names, limits) in scene_sets().items():
        for name in names:
            for timing in ("fixed", "velocity_limited"):
                for profile in profiles:
                    s = summaries[(name, _key(limits, timing, profile))]
                    dur = "—" if s["stitch_duration_s"] is None else f"{s['stitch_duration_s']:.3f} s"
                    acc = s["stitch_acceleration_fraction_of_limit"]
                    a = "—" if acc is None else f"{max(acc):.2f} (q{int(np.argmax(acc)) + 1})"
                    sat = ", ".join(f"q{j}" for j in s["psm_effort_saturated"]) or "none"
                    rows.append(f"| {name} | {limits} | {timing} | {profile} | {s['outcome']} | {dur} | "
                                f"{_vec(s['stitch_speed_fraction_of_limit'], 2)} | {a} | {_tip(s)} | {sat} |")
    return "\n".join(rows)


def speed_ratio(summaries: dict) -> str:
    from drake_suture.kinematics import psm

    lines = []
    for label, (names, limits) in scene_sets().items():
        s2, s3 = summaries[(names[1], _key(limits))], summaries[(names[2], _key(limits))]
        n2, n3 = np.asarray(s2["peak_joint_speed_normalized"]), np.asarray(s3["peak_joint_speed_normalized"])
        revolute = ~psm.PRISMATIC
        r2, r3 = np.asarray(s2["peak_joint_speed"])[revolute], np.asarray(s3["peak_joint_speed"])[revolute]
        j2, j3 = int(np.flatnonzero(revolute)[np.argmax(r2)]) + 1, int(np.flatnonzero(revolute)[np.argmax(r3)]) + 1
        lines.append(
            f"{names[1]} / {names[2]} peak stitch speed ({limits} limits, fixed 1 s, {DEFAULT_PROFILE}): normalized by "
            f"range {n2.max():.2f} / {n3.max():.2f} ranges/s = {n2.max() / n3.max():.2f}x (joint {int(np.argmax(n2)) + 1} / "
            f"joint {int(np.argmax(n3)) + 1}); raw, revolute joints {r2.max():.2f} / {r3.max():.2f} rad/s = "
            f"{r2.max() / r3.max():.2f}x (joint {j2} / joint {j3}); peak {s2['peak_speed_time_s']:.3f} s, TOV minimum "
            f"{s2['min_tov_time_s']:.3f} s")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", help="keep each run's summary.json and figures in OUT/<label>/<name>")
    parser.add_argument("--jobs", type=int, default=2, help="parallel runs (default 2)")
    parser.add_argument("--profiles", default=",".join(PROFILES), help="comma list of time laws (default all three)")
    args = parser.parse_args(argv)
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    if not profiles or any(p not in PROFILES for p in profiles):
        parser.error(f"--profiles must name some of {', '.join(PROFILES)}")
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        summaries = {(name, key): s for name, key, s in pool.map(_run, jobs(profiles, args.out))}
    print(limit_set_table(summaries))
    print()
    print(timing_table(summaries, profiles))
    print()
    print(speed_ratio(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
