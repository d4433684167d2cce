"""A scene of your own, built in Python: the needle placed by hand, the guided grasp, the carry, the stitch.

    python sims/suture_sim.py --out out/own [--scenario exp3] [--needle X Y Z] [--needle-rpy-deg R P Y]
                              [--name NAME] [--no-plots]

Loads a shipped scenario (default ``exp3``, the guided reach), puts the needle where
``--needle`` (world, m) and ``--needle-rpy-deg`` say (default: 10 cm from experiment 3's
stitch start, turned 60° about z), runs it (:func:`drake_suture.run.run_scenario`) and
prints the summary's verdict; ``summary.json`` and the figures go into ``--out``. Bad
input is one line and exit 2; the exit status is ``drake-suture run``'s (``drake-suture run
NAME`` runs a shipped scenario as it is).
"""

import argparse
import dataclasses
import sys

#: The default needle pose: 8 cm along -x and 6 cm along +y of experiment 3's stitch start, turned 60° about z.
NEEDLE_XYZ = (-0.05, -0.02, -0.105)
NEEDLE_RPY_DEG = (-179.479, 0.0, -150.0)


def own_scene(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="suture_sim.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--scenario", default="exp3", help="the shipped scenario to start from (default exp3)")
    parser.add_argument("--needle", nargs=3, type=float, default=NEEDLE_XYZ, metavar=("X", "Y", "Z"),
                        help="where the needle lies, world [m]")
    parser.add_argument("--needle-rpy-deg", nargs=3, type=float, default=NEEDLE_RPY_DEG, metavar=("R", "P", "Y"),
                        help="its roll-pitch-yaw [deg]")
    parser.add_argument("--name", default="own_scene", help="the scenario's name (figures, summary)")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)

    from pydrake.common.schema import Transform

    from drake_suture.results.files import OutputFolder, dumps
    from drake_suture.run import run_scenario
    from drake_suture.scenario import LoadScenario

    try:
        base = LoadScenario(scenario_name=args.scenario)
        needle = Transform()
        needle.translation = list(args.needle)
        needle.set_rotation_rpy_deg(list(args.needle_rpy_deg))
        scene = dataclasses.replace(base.scene, needle_pose=needle)  # (validated: a bad pose names itself)
        scenario = dataclasses.replace(base, name=args.name, scene=scene).validate()
        out = OutputFolder(args.out, "--out")
    except ValueError as err:
        print(f"suture_sim.py: error: {err}", file=sys.stderr)
        return 2
    result = run_scenario(scenario, out, plots=not args.no_plots)
    s = result.summary
    print(dumps({key: s[key] for key in ("scenario", "outcome", "outcome_reason", "grasp_z", "grasp_time_s",
                                         "max_tip_error_m", "sim_time_s")} | {"needle_pose": s["scene"]["needle_pose"]}))
    print(f"outcome: {s['outcome']}" + (f" ({s['outcome_reason']})" if s["outcome_reason"] else "")
          + f": {s['outcome_detail']}")
    return 1 if s["outcome"] == "aborted" else 0


if __name__ == "__main__":
    sys.exit(own_scene())
