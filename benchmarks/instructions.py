"""Instructions per simulated step of an experiment's closed loop: a cost figure the machine's load does not move.

    python benchmarks/instructions.py [--scenario exp3] [--until 0.4]

Wall-clock figures on a shared 2-core machine swing ~1.5x by the hour; an instruction count
does not (valgrind's callgrind counts the instructions a process executes, whatever else the
machine does). This runs, under ``valgrind --tool=callgrind``, two fresh interpreters that
build the scenario's run diagram (``drake_suture.run.build``) and advance it to ``0`` and to
``--until`` simulated seconds (default 0.4 s: the reach, every system of the loop running),
and prints the difference per 1 ms step — the closed loop's cost per step, the build and the
imports subtracted — and, beside it, the same for the station alone
(``benchmarks/simulate.py``'s ``station_at_rest``: the PSM's PD, the MTM at zero torque,
no hand). Their ratio, plant / closed loop, is the closed loop's speed as a fraction of the
plant's, in instructions. Needs valgrind (Debian's ``valgrind`` package); a run takes a few
minutes (callgrind runs the interpreter ~50x slower).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import sys
sys.path.insert(0, sys.argv[4])  # benchmarks/, for simulate.station_at_rest
from pydrake.systems.analysis import Simulator
from drake_suture.scenario import LoadScenario
scenario = LoadScenario(scenario_name=sys.argv[1])
if sys.argv[3] == "loop":
    from drake_suture.run import build
    b = build(scenario)
    diagram, context = b.diagram, b.context
else:
    from simulate import station_at_rest
    diagram, context = station_at_rest(scenario)
simulator = Simulator(diagram, context)
simulator.Initialize()
simulator.AdvanceTo(float(sys.argv[2]))
"""


def _instructions(scenario: str, until: float, what: str) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/out",
                            sys.executable, "-c", _CHILD, scenario, str(until), what,
                            str(Path(__file__).resolve().parent)],
                           capture_output=True, text=True)
    found = re.search(r"Collected\s*:\s*(\d+)", r.stderr)
    if r.returncode != 0 or not found:
        raise SystemExit(f"instructions: valgrind failed ({r.returncode}): {r.stderr.strip()[-300:]}")
    return int(found.group(1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="exp3", help="the scenario (default exp3)")
    parser.add_argument("--until", type=float, default=0.4, help="simulated seconds to advance (default 0.4)")
    args = parser.parse_args(argv)
    if not 0.01 <= args.until <= 10.0:
        parser.error(f"--until must be in [0.01, 10] s; got {args.until:g}")
    if shutil.which("valgrind") is None:
        print("instructions: valgrind is not installed (Debian: apt-get install valgrind)", file=sys.stderr)
        return 2
    steps = round(args.until / 0.001)
    per_step = {}
    for what in ("loop", "plant"):
        cost = _instructions(args.scenario, args.until, what) - _instructions(args.scenario, 0.0, what)
        per_step[what] = cost / steps
    print(f"{args.scenario}, {steps} steps of 1 ms (python benchmarks/instructions.py --scenario {args.scenario} "
          f"--until {args.until:g}):")
    print(f"  closed loop  {per_step['loop'] / 1e6:8.3f} M instructions per step")
    print(f"  plant alone  {per_step['plant'] / 1e6:8.3f} M instructions per step")
    print(f"  ratio plant / closed loop {per_step['plant'] / per_step['loop']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
