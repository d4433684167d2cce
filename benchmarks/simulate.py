"""Real-time factor of each experiment's full closed-loop run (target: >= 1x for exp 3).

    python benchmarks/simulate.py [--profile]

Prints, per experiment, simulated time, wall time and real-time factor; with
``--profile``, the systems that dominate the 1 kHz path of experiment 3.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

from drake_suture.run import run_scenario
from drake_suture.scenario import scenario_preset


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", action="store_true", help="profile experiment 3")
    args = parser.parse_args(argv)
    for k in (1, 2, 3):
        s = run_scenario(scenario_preset(k), None, plots=False).summary
        print(f"exp{k}: sim {s['sim_time_s']:.3f} s  wall {s['wall_time_s']:.3f} s  "
              f"real-time factor {s['real_time_factor']:.2f}x")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        run_scenario(scenario_preset(3), None, plots=False)
        profiler.disable()
        stats = pstats.Stats(profiler).sort_stats("cumulative")
        print("\nexp3, cumulative time by function (top 25):")
        stats.print_stats(25)


if __name__ == "__main__":
    main()
