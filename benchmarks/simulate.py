"""Real-time factor of each experiment's full closed-loop run (target: >= 1x for exp 3).

    python benchmarks/simulate.py [--repeat N] [--profile]

Prints, per experiment, simulated time, and wall time and real-time factor over
``--repeat`` runs (default 3: this kind of machine's speed varies by ~1.5x from run
to run, so one run says little); with ``--profile``, the systems that dominate the
1 kHz path of experiment 3.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np

from drake_suture.run import run_scenario
from drake_suture.scenario import scenario_preset


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per experiment (default 3)")
    parser.add_argument("--profile", action="store_true", help="profile experiment 3")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    for k in (1, 2, 3):
        runs = [run_scenario(scenario_preset(k), None, plots=False).summary for _ in range(args.repeat)]
        wall = np.array([s["wall_time_s"] for s in runs])
        rtf = np.array([s["real_time_factor"] for s in runs])
        print(f"exp{k}: sim {runs[0]['sim_time_s']:.3f} s  wall median {np.median(wall):.3f} s  "
              f"real-time factor median {np.median(rtf):.2f}x (min {rtf.min():.2f}x, max {rtf.max():.2f}x, "
              f"{args.repeat} runs)")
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
