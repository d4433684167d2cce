"""Real-time factor of each experiment's closed loop, side by side with the plant alone's.

    python benchmarks/simulate.py [--repeat N] [--profile]

Prints, per experiment, the simulated time, the wall time and the real-time factor
over ``--repeat`` runs (default 3), and next to it the real-time factor of the
station alone (``MakeDvrkStation``: the plant with the PSM's PD and C++ gravity
feedforward, constant inputs, the same 1 ms step) measured interleaved with them —
this machine's speed varies ~1.5x by the hour, so the ratio closed loop / plant
alone, measured in one run, is the figure that means something. It is printed as the median of the runs' ratios and as the ratio of the best
runs of each (the least disturbed by other load; as ``timeit`` reports its best). With
``--profile``, the functions that dominate experiment 3.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np

import time

from pydrake.systems.analysis import Simulator

from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario
from drake_suture.station import MakeDvrkStation


def station_at_rest(scenario):
    """The station alone and its Context: the PSM held by its PD at its zero configuration
    (+ gravity feedforward), the MTM at zero torque, no hand."""
    station = MakeDvrkStation(scenario)
    context = station.CreateDefaultContext()
    q = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyContextFromRoot(context), plant.GetModelInstanceByName("psm"), q)
    station.GetInputPort("psm.servo_jp").FixValue(context, np.r_[q, np.zeros(6)])
    station.GetInputPort("mtm.servo_jf").FixValue(context, np.zeros(7))
    station.GetInputPort("mtm.handle_wrench").FixValue(context, np.zeros(6))
    return station, context


def plant_alone_factor(scenario, duration: float = 2.0) -> float:
    """Real-time factor of the station alone (:func:`station_at_rest`) for ``duration`` s."""
    station, context = station_at_rest(scenario)
    simulator = Simulator(station, context)
    simulator.Initialize()
    wall = time.perf_counter()
    simulator.AdvanceTo(duration)
    return duration / (time.perf_counter() - wall)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per experiment (default 3)")
    parser.add_argument("--profile", action="store_true", help="profile experiment 3")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    for k in (1, 2, 3):
        scenario = LoadScenario(scenario_name=f"exp{k}")
        runs, plant = [], []
        for _ in range(args.repeat):  # interleaved: the two see the same machine
            runs.append(run_scenario(scenario, None, plots=False).summary)
            # the plant alone over the same simulated time, so that both meet the machine's swings alike
            plant.append(plant_alone_factor(scenario, max(runs[-1]["sim_time_s"], 1.0)))
        wall = np.array([s["wall_time_s"] for s in runs])
        rtf = np.array([s["real_time_factor"] for s in runs])
        plant = np.array(plant)
        ratio = rtf / plant
        # best of each (the run least disturbed by the machine's other load, as timeit takes its best)
        best = rtf.max() / plant.max()
        print(f"exp{k}: sim {runs[0]['sim_time_s']:.3f} s  wall median {np.median(wall):.3f} s  "
              f"closed loop {np.median(rtf):.2f}x (min {rtf.min():.2f}x, max {rtf.max():.2f}x)  "
              f"plant alone {np.median(plant):.1f}x (max {plant.max():.1f}x)  ratio median {np.median(ratio):.3f} "
              f"(1/{1 / np.median(ratio):.1f}), of the best runs {best:.3f} (1/{1 / best:.1f}); {args.repeat} runs")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        run_scenario(LoadScenario(scenario_name="exp3"), None, plots=False)
        profiler.disable()
        stats = pstats.Stats(profiler).sort_stats("cumulative")
        print("\nexp3, cumulative time by function (top 25):")
        stats.print_stats(25)


if __name__ == "__main__":
    main()
