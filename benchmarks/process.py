"""What a user waits for: the whole process of a command, from its start to its exit.

    python benchmarks/process.py [--repeat N]

Runs, each ``--repeat`` times (default 5) in fresh interpreters, interleaved:

- ``python -c "import drake_suture.run"`` (the import a run pays before anything else),
- ``drake-suture --help`` (what a bad command line pays before its one-line error),
- ``drake-suture run exp3 --no-plots --out DIR`` (the main job without its figures),
- ``drake-suture run exp3 --out DIR`` (the main job: its figures drawn by the processes forked at
  the run's start, :mod:`drake_suture.results.figure_workers`), and the same with
  ``DRAKE_SUTURE_FIGURE_WORKERS=0`` (the figures drawn after the simulation in the run's process),

and prints the median and the best wall time of each, and the share of the run that is
import. This machine's speed varies ~1.5x by the hour and other jobs share its cores:
compare figures measured in one sitting.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from drake_suture.results.figure_workers import ENV

ENTRY = [sys.executable, "-c", "import sys; from drake_suture.cli import main; sys.exit(main())"]


def _time(cmd, env=None) -> float:
    start = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()[-300:]}")
    return wall


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs of each command (default 5)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        commands = {
            "import drake_suture.run": [sys.executable, "-c", "import drake_suture.run"],
            "drake-suture --help": ENTRY + ["--help"],
            "drake-suture run exp3 --no-plots": ENTRY + ["run", "exp3", "--no-plots", "--out",
                                                         str(Path(tmp) / "exp3")],
            "drake-suture run exp3": ENTRY + ["run", "exp3", "--out", str(Path(tmp) / "exp3_figures")],
            "run exp3, figures in-process": ENTRY + ["run", "exp3", "--out", str(Path(tmp) / "exp3_in_process")],
        }
        in_process = dict(os.environ, **{ENV: "0"})
        times = {name: [] for name in commands}
        for _ in range(args.repeat):
            for name, cmd in commands.items():
                times[name].append(_time(cmd, in_process if name == "run exp3, figures in-process" else None))
    print(f"{'command':36s} {'median [s]':>11s} {'best [s]':>9s}   (python benchmarks/process.py, "
          f"{args.repeat} runs each)")
    for name, ts in times.items():
        print(f"{name:36s} {statistics.median(ts):11.2f} {min(ts):9.2f}")
    share = statistics.median(times["import drake_suture.run"]) / statistics.median(
        times["drake-suture run exp3 --no-plots"])
    print(f"import share of the run: {share:.0%}")
    figures = {name: statistics.median(times[name]) - statistics.median(times["drake-suture run exp3 --no-plots"])
               for name in ("drake-suture run exp3", "run exp3, figures in-process")}
    print(f"the figures' cost to the run (median with figures − median without): by the figure processes "
          f"{figures['drake-suture run exp3']:.2f} s, in-process {figures['run exp3, figures in-process']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
