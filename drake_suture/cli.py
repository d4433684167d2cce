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
        parser.add_argument("name", metavar="NAME", help="a scenario of the scenarios file (shipped: exp1, exp2, exp3 and exp1_dvrk, exp2_dvrk, exp3_dvrk)")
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
        result = run_scenario(scenario, out, meshcat=meshcat, plots=not args.no_plots, dataset=args.dataset)
    s = result.summary
    if result.error is not None and getattr(args, "debug", False):
        traceback.print_exception(result.error)
    print(dumps({key: s[key] for key in (
        "scenario", "outcome", "outcome_reason", "grasp_z", "saturated_joints", "stitch_progress_final",
        "max_tip_error_m", "peak_guidance_force_n", "min_tov_manipulability", "sim_time_s", "wall_time_s",
        "real_time_factor")}))
    print(f"wrote {out.target / 'summary.json'}" + ("" if args.no_plots else " and the figures") + f" in {out.target}/"
          + (f"; the logs in {args.dataset}" if args.dataset else ""))
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" else 0


def _register_run(sub) -> None:
    run = sub.add_parser("run", help="simulate a scenario end to end; write plots and summary.json",
                         epilog=EXIT_STATUS, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_arguments(run)
    run.add_argument("--out", default="out", help="output folder (default: out)")
    for flag, what in (("--meshcat", "live Meshcat view; saves meshcat.html (a replay)"),
                       ("--no-guidance", "the reach without force cues (comparison run)")):
        run.add_argument(flag, action="store_true", help=what)
    run.add_argument("--seed", type=int, help="tracker noise seed")
    run.add_argument("--no-plots", action="store_true", help="write summary.json only (no figures)")
    run.add_argument("--dataset", metavar="FILE.mcap",
                     help="also write every logged signal as ROS 2 messages under CRTK topic names to FILE.mcap "
                          "(needs the dataset extra; see docs/learning.md)")
    run.set_defaults(func=_cmd_run)


def _cmd_step_response(args) -> int:
    from drake_suture.haptics import run_step_response
    from drake_suture.results.files import OutputFolder

    out = OutputFolder(args.out, "--out")
    with out:  # (an error before the commit removes the staging folder)
        summary = run_step_response(args.force, args.torque, out, duration=args.duration,
                                    use_observer=args.observer, observer_gain=args.observer_gain,
                                    time_step=args.time_step)
    print(dumps(summary))
    print(f"wrote {out.target / 'step_response.json'} and step_response.png")
    return 0


def _register_step_response(sub) -> None:
    p = sub.add_parser(
        "step-response",
        help="MTM + impedance controller under a step human wrench; compares with eq. (22); writes JSON + PNG")
    p.add_argument("--force", nargs=3, type=float, required=True, metavar=("FX", "FY", "FZ"),
                   help="step force the hand applies to the handle, world frame [N]; |f| <= 20")
    p.add_argument("--torque", nargs=3, type=float, default=None, metavar=("TX", "TY", "TZ"),
                   help="step torque [N*m], |tau| <= 2 (default 0 0 0)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s], in [1, 20] (default 2)")
    p.add_argument("--observer", action="store_true", help="run the controller on the force observer's estimate")
    p.add_argument("--observer-gain", type=float, default=200.0,
                   help="observer gain K_o [1/s], in (0, 2/time-step) (default 200)")
    p.add_argument("--time-step", type=float, default=0.001,
                   help="MTM plant step [s], in [0.0001, 0.002] (default 0.001)")
    p.set_defaults(func=_cmd_step_response)


def _cmd_study(args) -> int:
    from drake_suture.study import run_study
    from drake_suture.study.stats import summary_lines

    result = run_study(args.name, args.operators, args.out, seed=args.seed, workers=args.workers,
                       address=args.address, override=args.override, scenario_file=args.scenario_file,
                       progress=not args.no_progress,
                       retry_errors=args.retry_errors, figures=not args.no_figures, distribution=args.distribution,
                       dataset=args.dataset)
    s = result.stats
    lines = [f"{result.computed} runs computed, {s['runs']} in the table ({s['errors']} errors): {result.out / 'runs.csv'}"]
    lines += summary_lines(s)
    print("\n".join(lines))
    print("wrote stats.json" + (" and the figures" if result.figures else "") + f" in {result.out}/")
    return 0


def _register_study(sub) -> None:
    p = sub.add_parser(
        "study", help="a simulated user study: N sampled operators, each guided and unguided, on Ray",
        description="Samples N operators (see drake_suture.study.OperatorDistribution), runs each with and "
                    "without guidance (same seed) as Ray tasks, and writes runs.csv, stats.json and figures. "
                    "Resumable: the same command again computes only the missing runs.")
    _add_scenario_arguments(p, overrides=False)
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
    for flag, what in (("--retry-errors", "run again the runs recorded as errors"),
                       ("--no-figures", "write runs.csv and stats.json only"), ("--no-progress", "no progress bar")):
        p.add_argument(flag, action="store_true", help=what)
    p.add_argument("--dataset", metavar="DIR",
                   help="write each computed run's logs as DIR/operator<i>_<guided|unguided>.mcap (ROS 2 messages "
                        "under CRTK topic names; needs the dataset extra)")
    p.set_defaults(func=_cmd_study)


def _cmd_teleop(args) -> int:
    import math
    from pathlib import Path

    from drake_suture.results.files import OutputFolder
    from drake_suture.teleop import Session, check_record_path, load_events, run_teleop
    from drake_suture.teleop.page import check_host

    extra = []
    if args.reach_timeout is not None:
        if not (math.isfinite(args.reach_timeout) and 0 < args.reach_timeout <= 30):
            raise ValueError(f"--reach-timeout must lie in (0, 30] s; got {args.reach_timeout:g}")
        if _overrides_field(args.override, "reach_timeout"):
            raise ValueError(f"--reach-timeout {args.reach_timeout:g} and --override's reach_timeout both set the "
                             "reach's time limit: give one of them")
        extra.append(f"reach_timeout: {float(args.reach_timeout)!r}")
    elif not _overrides_field(args.override, "reach_timeout"):
        extra.append(f"reach_timeout: {TELEOP_REACH_TIMEOUT!r}")
    if args.no_guidance:
        extra.append("guidance: false")
    if args.record and Path(args.out).resolve() in (Path(args.record).resolve(), *Path(args.record).resolve().parents):
        where = "is" if Path(args.out).resolve() == Path(args.record).resolve() else "is inside"
        raise ValueError(f"--record {args.record} {where} --out {args.out}, which the session's files replace "
                         "as a whole: put the recording elsewhere (inputs.yaml in --out holds the events anyway)")
    scenario = _scenario(args, *extra)
    events = load_events(args.input_script) if args.input_script else None
    record = check_record_path(args.record) if args.record else None
    if args.wait_timeout is not None and not (math.isfinite(args.wait_timeout) and args.wait_timeout > 0):
        raise ValueError(f"--wait-timeout must be > 0 s; got {args.wait_timeout:g}")
    check_host(args.host)
    if args.port is not None and not 7000 <= args.port <= 7099:
        raise ValueError(f"--port must lie in [7000, 7099] (Meshcat's range); got {args.port}")
    dataset = None
    if args.dataset:
        from drake_suture.results.dataset import check_path

        dataset = check_path(args.dataset, out=args.out)
    out = OutputFolder(args.out, "--out")  # checked before anything is simulated
    with out:  # (any failure: the folder keeps its previous contents)
        from pydrake.geometry import Meshcat, MeshcatParams

        params = MeshcatParams()
        params.host = args.host
        if args.port is not None:
            params.port = args.port
        meshcat = Meshcat(params)
        session = Session(headless=args.headless, events=events, record=record, wait_timeout=args.wait_timeout,
                          host=args.host)
        result = run_teleop(scenario, out, session, meshcat=meshcat, plots=not args.no_plots, dataset=dataset)
    s = result.summary
    print(dumps({key: s[key] for key in ("scenario", "outcome", "outcome_reason", "grasp_z", "stitch_progress_final",
                                         "sim_time_s", "wall_time_s", "real_time_factor")} | {
        "ended_by": s["teleop"]["ended_by"], "input_events": s["teleop"]["input_events"]}))
    if "warning" in s["teleop"]:
        print(f"teleop: warning: {s['teleop']['warning']}", file=sys.stderr)
    print(f"wrote {out.target / 'summary.json'}, inputs.yaml" + ("" if args.no_plots else " and the figures")
          + f" in {out.target}/" + (f"; the session's events in {record}" if record else ""))
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" and s["outcome_reason"] != "stitch_incomplete" else 0


#: The reach's time limit in teleop [s] unless --reach-timeout or --override sets it: a person
#: takes longer than a script.
TELEOP_REACH_TIMEOUT = 30.0


def _overrides_field(text: str | None, name: str) -> bool:
    """Whether the YAML overrides ``text`` set the top-level scenario field ``name`` (bad YAML:
    False here; the scenario's loading names what is wrong with it)."""
    if not text:
        return False
    from drake_suture.scenario.fields import parse_yaml

    try:
        data = parse_yaml(text, "--override")
    except ValueError:
        return False
    return isinstance(data, dict) and name in data


def _register_teleop(sub) -> None:
    from drake_suture.systems.teleop_keys import KEYS, key_label

    keys = "\n".join([f"  {'Enter':8s} start the session (the page says when it is ready)"]
                     + [f"  {c:8s} {key_label(c)}" for c in KEYS])
    p = sub.add_parser(
        "teleop", help="guided teleoperation by a person in the browser (Meshcat), at real time",
        description="Starts Meshcat and serves the session's page, prints its URL, waits for a browser and for "
                    "Enter in the page, and runs the scenario at real time with the person's keys (or gamepad) "
                    "driving a hand target coupled to the MTM handle; the page's status line says what to do next.",
        epilog="keys (KeyboardEvent.code; moves along the world axes of the scene, turns about the jaws' own axes):\n" + keys,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_arguments(p, overrides=False)
    p.add_argument("--override", metavar="YAML", help="YAML overrides of the scenario")
    p.add_argument("--out", default="out_teleop", help="output folder (default: out_teleop)")
    p.add_argument("--record", metavar="FILE", help="save the session's input events (YAML) to FILE")
    p.add_argument("--input-script", metavar="FILE",
                   help="replay input events from FILE (YAML list: - {t: 0.5, press: KeyW}); the page's keys are ignored")
    p.add_argument("--headless", action="store_true", help="do not wait for a browser (tests, replays)")
    p.add_argument("--reach-timeout", type=float, default=None,
                   help="the reach's time limit [s], in (0, 30] (default: --override's reach_timeout, else 30: a "
                        "person takes longer than the script); not with --override's reach_timeout")
    p.add_argument("--no-guidance", action="store_true", help="start with the guidance off (G toggles it)")
    p.add_argument("--port", type=int, help="Meshcat's port, in [7000, 7099] (default: the first free one)")
    p.add_argument("--host", default="localhost",
                   help="the address the page and Meshcat listen on (default: localhost; 0.0.0.0 or * for every "
                        "interface, so the page opens from another machine; or an SSH tunnel: docs/teleop.md)")
    p.add_argument("--wait-timeout", type=float, default=None, help="give up waiting for a browser after this [s]")
    p.add_argument("--no-plots", action="store_true", help="write summary.json only (no figures)")
    p.add_argument("--dataset", metavar="FILE.mcap",
                   help="also write the session's logged signals as ROS 2 messages to FILE.mcap (needs the dataset extra)")
    p.set_defaults(func=_cmd_teleop)


def _cmd_replay(args) -> int:
    from drake_suture.results.dataset import replay
    from drake_suture.results.files import OutputFolder

    out = OutputFolder(args.out, "--out")
    with out:  # (an error before the commit removes the staging folder)
        written = replay(args.file, out)
    print(f"wrote summary.json and {len(written)} figures from {args.file} in {out.target}/")
    return 0


def _register_replay(sub) -> None:
    p = sub.add_parser("replay", help="redraw a run's figures from its --dataset file (MCAP)",
                       description="Reads a file written by --dataset (the mcap reader, its ROS 2 decoder) and "
                                   "writes the figures drake-suture run draws, and the run's summary.json, into --out.")
    p.add_argument("file", metavar="FILE.mcap", help="a dataset written by run, teleop or study --dataset")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_replay)


def _cmd_bridge(args) -> int:
    from pathlib import Path

    from drake_suture.bridge.transport import require
    from drake_suture.results.files import OutputFolder

    require()  # (the ros2 extra: one line and exit 2 without it)
    from drake_suture.bridge.session import Bridge, run_bridge

    bridge = Bridge(mtm=args.mtm, psm_server=args.psm_server, arm_names=tuple(args.arm_names),
                    domain_id=args.domain_id, record=Path(args.record) if args.record else None).check()
    extra = []
    if not _overrides_field(args.override, "reach_timeout"):
        extra.append(f"reach_timeout: {TELEOP_REACH_TIMEOUT!r}")  # a person on a real MTM, as in teleop
    if args.record:
        from drake_suture.teleop import check_record_path

        if Path(args.out).resolve() in (Path(args.record).resolve(), *Path(args.record).resolve().parents):
            raise ValueError(f"--record {args.record} is inside --out {args.out}, which the session's files replace "
                             "as a whole: put the recording elsewhere")
        check_record_path(args.record)
    scenario = _scenario(args, *extra)
    out = OutputFolder(args.out, "--out")  # checked before anything is simulated
    with out:
        result = run_bridge(scenario, out, bridge, plots=not args.no_plots)
    s = result.summary
    print(dumps({key: s[key] for key in ("scenario", "outcome", "outcome_reason", "grasp_z", "stitch_progress_final",
                                         "sim_time_s", "wall_time_s", "real_time_factor")}
                | {"ended_by": s["bridge"]["ended_by"]}))
    if "warning" in s["bridge"]:
        print(f"bridge: warning: {s['bridge']['warning']}", file=sys.stderr)
    print(f"wrote {out.target / 'summary.json'}" + ("" if args.no_plots else " and the figures") + f" in {out.target}/"
          + (f"; the received messages in {args.record}" if args.record else ""))
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" and s["outcome_reason"] != "stitch_incomplete" else 0


def _domain_id(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 232] (ROS_DOMAIN_ID); got {text!r}") from None


def _register_bridge(sub) -> None:
    p = sub.add_parser(
        "bridge", help="the scenario at real time with its arms on CRTK over ROS 2 (a real MTM, dVRK clients)",
        description="Runs the scenario at real time with a real MTM (--mtm crtk: its measured_cp/cv drive the "
                    "simulated MTM, the guidance is published on body/servo_cf at 200 Hz) and/or the simulated PSM "
                    "served to CRTK clients (--psm-server), over Eclipse Cyclone DDS with ROS 2's topic names, "
                    "types and QoS; no ROS install needed (the ros2 extra). Ctrl-C ends it with the summary, "
                    "figures and verdict. Without CYCLONEDDS_URI it talks on this machine only (docs/bridge.md).",
        epilog=EXIT_STATUS, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_scenario_arguments(p)
    p.add_argument("--mtm", choices=("crtk", "sim"), default="crtk",
                   help="crtk: a real MTM (or a Touch) over CRTK (default); sim: the simulated MTM, idle (with --psm-server)")
    p.add_argument("--psm-server", action="store_true",
                   help="serve the simulated PSM over CRTK: its command comes from its clients alone")
    p.add_argument("--arm-names", nargs=2, default=["MTMR", "PSM1"], metavar=("MTM", "PSM"),
                   help="the arms' names on the topics (default: MTMR PSM1)")
    p.add_argument("--domain-id", type=_domain_id, default=0, metavar="N", help="the DDS domain (ROS_DOMAIN_ID; default 0)")
    p.add_argument("--out", default="out_bridge", help="output folder (default: out_bridge)")
    p.add_argument("--record", metavar="FILE", help="save the received messages (JSON Lines, simulated arrival times) to FILE")
    p.add_argument("--no-plots", action="store_true", help="write summary.json only (no figures)")
    p.set_defaults(func=_cmd_bridge)


#: Every subcommand's parser, in the order --help lists them.
def _cmd_compile(args) -> int:
    import time

    from drake_suture.systems import impedance_law

    start = time.perf_counter()
    impedance_law.warm_up()
    print(f"compiled the MTM's chain model, impedance law and force observer and the PSM follower's update in "
          f"{time.perf_counter() - start:.1f} s (numba; cached beside the package, loaded by every later run)")
    return 0


def _register_compile(sub) -> None:
    p = sub.add_parser("compile", help="compile the MTM's model and control law and the PSM follower once for this installation "
                                       "(else the first run compiles them, about a minute)")
    p.set_defaults(func=_cmd_compile)


_REGISTRARS = (_register_bridge, _register_compile, _register_demo, _register_optimize, _register_replay, _register_run, _register_step_response,
               _register_study, _register_teleop)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="drake-suture", description=__doc__, epilog=EXIT_STATUS,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for register in _REGISTRARS:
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
