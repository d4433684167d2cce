"""How much of real time a teleoperation session has to spare: the loop unpaced, with and without teleop.

    python benchmarks/teleop.py [--repeat N] [--duration S]

Runs, interleaved ``--repeat`` times (default 3), ``--duration`` simulated seconds
(default 3) of experiment 3's reach:

- ``run``: ``run_scenario`` (the simulated operator, no Meshcat);
- ``teleop``: ``run_teleop`` headless with no input (the person's hand system, the Meshcat
  visualizer, the page's ghosts, arrow and numbers at ~30 Hz, the key polling), the pacing
  off (``Session.realtime_rate = 0``).

and prints the real-time factor of each (median, range). ``teleop`` paced at 1.0 can keep
real time only where its unpaced factor is above 1; their ratio is teleop's overhead.
"""

from __future__ import annotations

import argparse
import io

import numpy as np

from drake_suture.run import run_scenario
from drake_suture.scenario import LoadScenario
from drake_suture.teleop import Session, run_teleop


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=3.0)
    args = parser.parse_args(argv)
    scenario = LoadScenario(scenario_name="exp3", scenario_text=f"reach_timeout: {args.duration}")
    factors = {"run": [], "teleop": []}
    for _ in range(args.repeat):
        factors["run"].append(run_scenario(scenario, None, plots=False).summary["real_time_factor"])
        session = Session(headless=True, events=[], out_stream=io.StringIO(), realtime_rate=0.0)
        factors["teleop"].append(run_teleop(scenario, None, session, plots=False).summary["real_time_factor"])
    print(f"exp3 reach, {args.duration:g} s simulated, {args.repeat} interleaved runs each (real-time factor)")
    for name, f in factors.items():
        print(f"  {name:7s} median {np.median(f):.3f}  range {min(f):.3f}-{max(f):.3f}")
    print(f"  teleop / run: {np.median(factors['teleop']) / np.median(factors['run']):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
