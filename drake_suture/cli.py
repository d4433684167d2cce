"""drake-suture: haptic-guided needle grasping for the dVRK, simulated on Drake."""

from __future__ import annotations

import argparse
import signal
import sys
import traceback

from drake_suture.results.files import dumps

EXIT_STATUS = """exit status:
  0    the run finished and its files are written, whatever its verdict (the last line
       prints it: completed, path_lost, joint_limit, no_grasp); for optimize, the
       optimization ran (a stitch with no feasible grasp prints no_grasp (out_of_reach))
  1    the run could not be carried out (aborted by a fault: the line says what, when,
       and what to change; --debug shows the traceback)
  2    bad input (one line naming the parameter and its range); nothing was simulated
  130  interrupted (SIGINT); 143 terminated (SIGTERM): nothing written, the output
       folder keeps its previous contents"""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (``drake-suture: error: ...``), exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like SIGINT's KeyboardInterrupt so that the run cleans up."""


def _scenario(args, *extra_overrides):
    """The scenario ``args.name`` of ``--scenario-file`` (default: the shipped scenarios), with
    ``--override`` and then ``extra_overrides`` applied (each a YAML string)."""
    from pydrake.common.yaml import yaml_dump_typed

    from drake_suture.scenario import LoadScenario, load_scenario

    scenario = LoadScenario(filename=getattr(args, "scenario_file", None), scenario_name=args.name,
                            scenario_text=getattr(args, "override", None))
    for text in extra_overrides:
        scenario = load_scenario(yaml_dump_typed(scenario), text)
    return scenario


def _add_scenario_arguments(parser, overrides: bool = True, default: str | None = None) -> None:
    if default is None:
        parser.add_argument("name", metavar="NAME", help="a scenario of the scenarios file (shipped: exp1, exp2, exp3)")
    else:
        parser.add_argument("name", metavar="NAME", nargs="?", default=default,
                            help=f"a scenario of the scenarios file, for its scene (default: {default})")
    parser.add_argument("--scenario-file", metavar="FILE", help="a YAML file of named scenarios (default: the shipped one)")
    if overrides:
        parser.add_argument("--override", metavar="YAML",
                            help="YAML overrides of the scenario, e.g. 'operator: {compliance: 0.5}'")


def _cmd_demo(args) -> int:
    from drake_suture.demo import run_arms_demo
    from drake_suture.results.files import OutputFolder

    scenario = _scenario(args)
    out = OutputFolder(args.out, "--out")
    with out:  # (an error before the commit removes the staging folder)
        summary = run_arms_demo(scenario.scene, out, args.duration, name=scenario.name)
    print(dumps(summary))
    print(f"wrote {out.target / 'arms_demo.png'} and arms_demo.json")
    return 0


def _register_demo(sub) -> None:
    demo = sub.add_parser("demo", help="both arms on a 1 ms plant; the PSM tracks a joint path; writes a plot")
    _add_scenario_arguments(demo, overrides=False, default="exp1")
    demo.add_argument("--out", default="out", help="output folder (default: out)")
    demo.add_argument("--duration", type=float, default=1.0, help="simulated time [s] (default 1)")
    demo.set_defaults(func=_cmd_demo)


def _cmd_optimize(args) -> int:
    import numpy as np

    from drake_suture.kinematics.grasp import optimize, reachability

    scenario = _scenario(args)
    scene = scenario.scene
    z0 = np.array(args.z0, dtype=float) if args.z0 is not None else None
    if z0 is not None:
        from drake_suture.kinematics.needle import check_grasp

        check_grasp(z0, "--z0")
    reach = reachability(scene, z0, num_samples=scenario.num_samples, lam=scenario.lam, limits=scenario.joint_limits())
    start = z0
    if z0 is None and reach.feasible and not np.array_equal(reach.z, scene.z0):
        start = np.asarray(reach.z, dtype=float)  # scene.z0 infeasible: from the scan's grasp, as run does
    result = optimize(scene, start, num_samples=scenario.num_samples, lam=scenario.lam, limits=scenario.joint_limits())
    verdict = {} if reach.feasible else {"outcome": "no_grasp", "outcome_reason": "out_of_reach",
                                         "outcome_detail": reach.detail}
    if args.json:
        print(dumps({"scenario": scenario.name, **result.to_dict(), "reachability": reach.to_dict(), **verdict}))
    else:
        print(f"{scenario.name}: z* = [n {result.z_star[0]:.6f}, alpha {result.z_star[1]:.6f}]  "
              f"H(z*) = {result.cost:.6g}  status {result.status}  "
              f"{result.iterations} iterations  {result.seconds * 1e3:.1f} ms")
        if verdict:  # what `drake-suture run NAME` would end with, at t = 0
            print(f"outcome: no_grasp (out_of_reach): {reach.detail}")
        elif start is not z0:
            print(f"start: {reach.detail}")
    return 0


def _register_optimize(sub) -> None:
    opt = sub.add_parser("optimize", help="optimize the grasp on a scenario's stitch (projected gradient descent)")
    _add_scenario_arguments(opt)
    opt.add_argument("--z0", nargs=2, type=float, metavar=("N", "ALPHA"), help="start grasp (default: the scene's z0)")
    opt.add_argument("--json", action="store_true", help="print JSON (z_star, cost, status, iterations, history, seconds)")
    opt.set_defaults(func=_cmd_optimize)


def _cmd_run(args) -> int:
    from drake_suture.results.files import OutputFolder
    from drake_suture.run import run_scenario

    extra = []
    if args.no_guidance:
        extra.append("guidance: false")
    if args.seed is not None:
        extra.append(f"tracker: {{seed: {int(args.seed)}}}")
    scenario = _scenario(args, *extra)
    out = OutputFolder(args.out, "--out")  # checked before anything is simulated
    with out:  # (any failure: the folder keeps its previous contents)
        meshcat = None
        if args.meshcat:
            from pydrake.geometry import StartMeshcat

            meshcat = StartMeshcat()
            print(f"meshcat: {meshcat.web_url()}")
        result = run_scenario(scenario, out, meshcat=meshcat, plots=not args.no_plots)
    s = result.summary
    if result.error is not None and getattr(args, "debug", False):
        traceback.print_exception(result.error)
    print(dumps({key: s[key] for key in (
        "scenario", "outcome", "outcome_reason", "grasp_z", "saturated_joints", "stitch_progress_final",
        "max_tip_error_m", "peak_guidance_force_n", "min_tov_manipulability", "sim_time_s", "wall_time_s",
        "real_time_factor")}))
    print(f"wrote {out.target / 'summary.json'}" + ("" if args.no_plots else " and the figures") + f" in {out.target}/")
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" else 0


def _register_run(sub) -> None:
    run = sub.add_parser("run", help="simulate a scenario end to end; write plots and summary.json",
                         epilog=EXIT_STATUS, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_arguments(run)
    run.add_argument("--out", default="out", help="output folder (default: out)")
    run.add_argument("--meshcat", action="store_true", help="live Meshcat view; saves meshcat.html (a replay)")
    run.add_argument("--no-guidance", action="store_true", help="the reach without force cues (comparison run)")
    run.add_argument("--seed", type=int, help="tracker noise seed")
    run.add_argument("--no-plots", action="store_true", help="write summary.json only (no figures)")
    run.set_defaults(func=_cmd_run)


def _registrars():
    """Each subcommand's ``register(subparsers)``; a module adds its own here."""
    from drake_suture.haptics import register as register_step_response
    from drake_suture.study import register as register_study
    from drake_suture.teleop import register as register_teleop

    return [_register_demo, _register_optimize, _register_run, register_step_response, register_study,
            register_teleop]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="drake-suture", description=__doc__, epilog=EXIT_STATUS,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for register in _registrars():
        register(sub)
    for command in sub.choices.values():
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show the traceback of a failure")
    return parser


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    debug = getattr(args, "debug", False)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return args.func(args)
    except ValueError as err:  # bad input: raised before anything is simulated
        if debug:
            traceback.print_exc()
        print(f"drake-suture: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`)
        sys.stdout = None
        return 1
    except KeyboardInterrupt as err:
        name, code = ("SIGTERM", 143) if isinstance(err, Terminated) else ("SIGINT", 130)
        when = getattr(err, "sim_time", None)
        where = getattr(err, "out_dir", None)
        print(f"drake-suture: interrupted ({name})" + (f" at t = {when:.3f} s simulated" if when is not None else "")
              + ("; nothing written: " + f"{where} keeps its previous contents" if where is not None else ""),
              file=sys.stderr)
        return code
    except Exception as err:  # the run could not be carried out
        if debug:
            traceback.print_exc()
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        print(f"drake-suture: failed: {type(err).__name__}: {first} (run with --debug for the traceback)",
              file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
