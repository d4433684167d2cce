"""drake-suture: haptic-guided needle grasping for the dVRK, simulated on Drake."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _cmd_demo(args) -> int:
    from drake_suture.demo import run_arms_demo
    from drake_suture.scene import experiment

    summary = run_arms_demo(experiment(args.experiment), Path(args.out), args.duration)
    print(json.dumps(summary, indent=2))
    print(f"wrote {Path(args.out) / 'arms_demo.png'} and arms_demo.json")
    return 0


def _register_demo(sub) -> None:
    demo = sub.add_parser("demo", help="both arms on a 1 ms plant; the PSM tracks a joint path; writes a plot")
    demo.add_argument("--out", default="out", help="output folder (default: out)")
    demo.add_argument("--experiment", type=int, choices=(1, 2, 3), default=1, help="scene preset (default 1)")
    demo.add_argument("--duration", type=float, default=1.0, help="simulated time [s] (default 1)")
    demo.set_defaults(func=_cmd_demo)


def _cmd_optimize(args) -> int:
    import numpy as np

    from drake_suture.grasp import optimize
    from drake_suture.scene import experiment

    scene = experiment(int(args.experiment[3:]))
    z0 = np.array(args.z0, dtype=float) if args.z0 is not None else None
    result = optimize(scene, z0)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(f"{scene.name}: z* = [n {result.z_star[0]:.6f}, alpha {result.z_star[1]:.6f}]  "
              f"H(z*) = {result.cost:.6g}  status {result.status}  "
              f"{result.iterations} iterations  {result.seconds * 1e3:.1f} ms")
    return 0


def _register_optimize(sub) -> None:
    opt = sub.add_parser("optimize", help="optimize the grasp on an experiment's stitch (projected gradient descent)")
    opt.add_argument("experiment", choices=("exp1", "exp2", "exp3"))
    opt.add_argument("--z0", nargs=2, type=float, metavar=("N", "ALPHA"), help="start grasp (default: the scene's z0)")
    opt.add_argument("--json", action="store_true", help="print JSON (z_star, cost, status, iterations, history, seconds)")
    opt.set_defaults(func=_cmd_optimize)


def _cmd_run(args) -> int:
    from drake_suture.run import run_scenario
    from drake_suture.scenario import scenario_preset

    k = int(args.experiment[3:])
    overrides = []
    if args.override:
        overrides.append(args.override)
    if args.no_guidance:
        overrides.append("guidance: false")
    if args.seed is not None:
        overrides.append(f"tracker: {{seed: {int(args.seed)}}}")
    scenario = scenario_preset(k)
    from drake_suture.scenario import load_scenario
    from pydrake.common.yaml import yaml_dump_typed

    for text in overrides:
        scenario = load_scenario(yaml_dump_typed(scenario), text)
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"meshcat: {meshcat.web_url()}")
    out = Path(args.out)
    result = run_scenario(scenario, out, meshcat=meshcat)
    s = result.summary
    print(json.dumps({key: s[key] for key in (
        "experiment", "outcome", "grasp_z", "saturated_joints", "max_tip_error_m", "peak_guidance_force_n",
        "min_tov_manipulability", "sim_time_s", "wall_time_s", "real_time_factor")}, indent=2))
    print(f"wrote {out / 'summary.json'} and the figures in {out}/")
    return 0 if s["outcome"] == "completed" else 1


def _register_run(sub) -> None:
    run = sub.add_parser("run", help="simulate one of the paper's experiments end to end; write plots and summary.json")
    run.add_argument("experiment", choices=("exp1", "exp2", "exp3"))
    run.add_argument("--out", default="out", help="output folder (default: out)")
    run.add_argument("--meshcat", action="store_true", help="live Meshcat view; saves meshcat.html (a replay)")
    run.add_argument("--no-guidance", action="store_true", help="the reach without force cues (comparison run)")
    run.add_argument("--seed", type=int, help="tracker noise seed")
    run.add_argument("--override", help="YAML overrides of the scenario, e.g. 'operator: {compliance: 0.5}'")
    run.set_defaults(func=_cmd_run)


def _registrars():
    """Each subcommand's ``register(subparsers)``; a module adds its own here."""
    from drake_suture.haptics import register as register_step_response

    return [_register_demo, _register_optimize, _register_run, register_step_response]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="drake-suture", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for register in _registrars():
        register(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"drake-suture: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
