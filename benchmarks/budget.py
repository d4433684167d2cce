"""Where a closed-loop step's time goes, and what a real-time ratio target leaves for the math.

    python benchmarks/budget.py [--exp K] [--repeat N] [--target R]

For experiment K (default 3), interleaved over ``--repeat`` rounds (default 3):

- **per system**: the wall time each of the task's Python systems spends in the methods Drake
  calls back (its outputs, cache entries and updates) per 1 ms step, while a whole run's
  simulation advances (not the build, not the metrics computed after it) — exclusive
  of the other systems' callbacks its input ports reach, inclusive of the C++ they reach (the
  plant's outputs, Drake's own systems) and of the lambdas an output is declared with;
- **the layout's floor**: the same diagram run live to 1 s (timed from 0.5 s: "live"), then for
  1 s more with every project calc and update method returning at once (an update holds the state, an output repeats its
  last value): what the framework, the plant in the closed loop's own state and the per-call
  cost of the Python systems take when their math is free;
- **the plant alone** (``benchmarks/simulate.py``'s station at rest) over the same 1 s.

It prints the real-time factors, the ratios to the plant alone and, for ``--target`` (default
0.35), the time per step the systems' math may take for the closed loop to reach that ratio:
``(1/target − 1/floor ratio)`` plant-alone steps. The wrapping that times the methods adds its
own cost to each call; the per-system figures include it.
"""

from __future__ import annotations

import argparse
import collections
import functools
import importlib
import inspect
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

#: The modules whose LeafSystems make up the task diagram.
MODULES = tuple("drake_suture.systems." + m for m in (
    "human", "observer", "psm_follower", "mtm_impedance", "stitch", "supervisor", "pose_filter",
    "grasp_optimizer", "guidance_gate", "tracker", "hand_contact", "mapping", "pose_vector")) + ("drake_suture.station",)
#: The methods Drake calls back (outputs, cache entries, events), by name: only these are wrapped,
#: so that the timing's own cost stays near a microsecond per call; what they call is theirs.
CALLBACKS = ("_calc", "_update", "_sync", "_initial", "_capture")


class _Instrument:
    """Times the task systems' methods (exclusive) and, when ``frozen``, makes their calc and
    update methods return at once (outputs repeat their last value, updates hold the state)."""

    def __init__(self):
        self.frozen = False
        self.record = False  # keep each output's last value (for ``frozen``)
        self.timing = False  # count the time (while the simulation advances, not the run's build or its metrics)
        self.time = collections.Counter()
        self.calls = collections.Counter()
        self._stack = []
        self._last = {}

    def wrap(self, name, f):
        instrument, clock = self, time.perf_counter
        system = name.split(".")[0]
        callback = name.split(".")[1].startswith(("_calc", "_update", "_sync"))

        @functools.wraps(f)
        def timed(self, *args, **kwargs):
            output = args[1] if callback and len(args) == 2 else None
            if instrument.frozen and callback:
                last = instrument._last.get((id(self), name))
                if last is not None and isinstance(output, BasicVector):
                    output.SetFromVector(last)
                elif last is not None:
                    output.SetFrom(last)
                return None
            if not instrument.timing:
                result = f(self, *args, **kwargs)
                if instrument.record:
                    instrument.keep(self, name, output)
                return result
            start = clock()
            instrument._stack.append(0.0)
            try:
                result = f(self, *args, **kwargs)
            finally:
                elapsed = clock() - start
                inner = instrument._stack.pop()
                instrument.time[system] += elapsed - inner
                instrument.calls[name] += 1
                if instrument._stack:
                    instrument._stack[-1] += elapsed
            if instrument.record:
                instrument.keep(self, name, output)
            return result
        return timed

    def keep(self, system, name, output):
        if isinstance(output, BasicVector):
            self._last[(id(system), name)] = output.get_value().copy()
        elif isinstance(output, AbstractValue):
            self._last[(id(system), name)] = output.Clone()

    def install(self):
        for module_name in MODULES:
            module = importlib.import_module(module_name)
            for class_name, cls in vars(module).items():
                if inspect.isclass(cls) and issubclass(cls, LeafSystem) and cls.__module__ == module.__name__:
                    for name, f in list(vars(cls).items()):
                        if inspect.isfunction(f) and name.startswith(CALLBACKS):
                            setattr(cls, name, self.wrap(f"{class_name}.{name}", f))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exp", type=int, default=3, choices=(1, 2, 3), help="the experiment (default 3)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    parser.add_argument("--target", type=float, default=0.35, help="the ratio to the plant alone aimed at (default 0.35)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    if not 0.0 < args.target < 1.0:
        parser.error("--target must be in (0, 1)")
    instrument = _Instrument()
    instrument.install()  # (before the systems are built: Drake keeps the bound methods it is given)
    import drake_suture.run
    from drake_suture.run import build, run_scenario

    advance = drake_suture.run.advance

    def timed_advance(*args, **kwargs):  # (the systems' time while the simulation advances)
        instrument.timing = True
        try:
            return advance(*args, **kwargs)
        finally:
            instrument.timing = False

    drake_suture.run.advance = timed_advance
    from drake_suture.scenario import LoadScenario
    from simulate import plant_alone_factor

    scenario = LoadScenario(scenario_name=f"exp{args.exp}")
    run_scenario(scenario, None, plots=False)  # (warm: numba's cache, Drake's first allocations)
    live, floor, plant, per_system, step_us = [], [], [], collections.Counter(), []
    for _ in range(args.repeat):
        instrument.time.clear()
        summary = run_scenario(scenario, None, plots=False).summary
        steps = summary["sim_time_s"] / 1e-3
        for system, seconds in instrument.time.items():
            per_system[system] += seconds / steps / args.repeat
        step_us.append(summary["wall_time_s"] / steps * 1e6)
        instrument.record = True
        b = build(scenario)
        simulator = Simulator(b.diagram, b.context)
        simulator.Initialize()
        simulator.AdvanceTo(0.5)
        start = time.perf_counter()
        simulator.AdvanceTo(1.0)
        live.append(0.5 / (time.perf_counter() - start))
        instrument.frozen, instrument.record = True, False
        start = time.perf_counter()
        simulator.AdvanceTo(2.0)
        floor.append(1.0 / (time.perf_counter() - start))
        instrument.frozen = False
        plant.append(plant_alone_factor(scenario, 1.0))
    live, floor, plant = np.array(live), np.array(floor), np.array(plant)
    plant_step_us = 1e3 / np.median(plant)
    print(f"exp{args.exp}, {args.repeat} rounds: a whole run {np.median(step_us):.0f} us per 1 ms step (median), "
          f"the plant alone {plant_step_us:.0f} us")
    print("per system, us per 1 ms step (its callbacks while a whole run advances, mean of the rounds):")
    for system, seconds in per_system.most_common():
        print(f"  {seconds * 1e6:7.1f}  {system}")
    print(f"  {sum(per_system.values()) * 1e6:7.1f}  all")
    ratio_live, ratio_floor = np.median(live / plant), np.median(floor / plant)
    print(f"0.5-1.0 s live {np.median(live):.2f}x, 1-2 s with the math free {np.median(floor):.2f}x, plant alone "
          f"{np.median(plant):.2f}x: ratio live {ratio_live:.3f}, floor {ratio_floor:.3f} "
          f"(rounds {', '.join(f'{r:.2f}' for r in floor / plant)})")
    budget = (1 / args.target - 1 / ratio_floor) * plant_step_us
    print(f"for a ratio of {args.target:g}: the systems' math may take {budget:.0f} us per step "
          f"({1 / args.target - 1 / ratio_floor:.2f} plant-alone steps) on this layout"
          if budget > 0 else f"for a ratio of {args.target:g}: beyond this layout's floor")


if __name__ == "__main__":
    main()
