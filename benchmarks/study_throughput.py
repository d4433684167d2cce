"""A study's throughput: runs per minute with 1 and 2 local Ray workers, end to end.

    python benchmarks/study_throughput.py [--operators 6] [--scenario exp3] [--workers 1 2]

For each worker count, a fresh study of ``--operators`` operators (2 runs each) with the
documented default distribution and seed 100, timed from the call to its return (Ray's start
and stop, the runs, the statistics; no figures), in one process; prints runs/min, the median
run's own wall time, and whether the tables are the same (timings aside: they must be, whatever
the worker count). Measure on a quiet machine: other jobs on the cores slow every run, and two
workers gain nothing when the second core is busy. ``--address`` is not measured here (a
cluster's throughput is its cores' count times a worker's).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from drake_suture.study import TIMING_COLUMNS, run_study


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--operators", type=int, default=6, help="operators per study (default 6: 12 runs)")
    p.add_argument("--scenario", default="exp3", help="the study's scenario (default exp3)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts (default 1 2)")
    args = p.parse_args(argv)
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in args.workers:
            start = time.perf_counter()
            result = run_study(args.scenario, args.operators, Path(tmp) / f"w{k}", seed=100, workers=k,
                               progress=False, figures=False)
            wall = time.perf_counter() - start
            runs = len(result.rows)
            per_run = statistics.median(r["wall_time_s"] for r in result.rows if r["wall_time_s"] is not None)
            tables[k] = [{c: v for c, v in r.items() if c not in TIMING_COLUMNS} for r in result.rows]
            print(f"{k} worker{'s' if k > 1 else ''}: {runs} runs in {wall:.0f} s = {60 * runs / wall:.1f} runs/min "
                  f"(a run's own wall time: median {per_run:.1f} s)")
    same = all(t == next(iter(tables.values())) for t in tables.values())
    print("tables the same for every worker count (timings aside):", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
