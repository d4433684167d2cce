"""Eq. 22 over many step directions: the MTM + impedance controller under a 3 N force with a
wrist torque, against the analytic response, with and without the hold compensation.

    python benchmarks/step_sweep.py [--force N] [--seeds 1 2] [--random K]

The directions: the 36 axis-aligned pairs (force along ±x, ±y, ±z, torque along ±x, ±y,
±z, world) and ``--random`` (default 16) pairs of random unit directions per seed, each at
torques of 0.02, 0.03 and 0.05 N·m. Prints, per torque, the worst translational and
rotational deviation ratio (the step response's: the largest distance from the analytic
response over its peak, over the first second) among the steps the dVRK's MTM motors can
hold, and how many steps saturate a motor (those are flagged and not rendered; see
``drake-suture step-response``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from drake_suture.haptics import (DEVIATION_WINDOW, _deviation_ratio, analytic_step_response, handle_displacement,
                                  simulate_mtm_loop)
from drake_suture.systems.mtm_impedance import ImpedanceGains

AXES = np.vstack([np.eye(3), -np.eye(3)])
TORQUES = (0.02, 0.03, 0.05)


def directions(seeds, random_per_seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = [(f, t) for f in AXES for t in AXES]
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for _ in range(random_per_seed):
            f, t = rng.normal(size=3), rng.normal(size=3)
            pairs.append((f / np.linalg.norm(f), t / np.linalg.norm(t)))
    return pairs


def step(wrench: np.ndarray, hold_compensation: bool) -> tuple[float, float, bool]:
    gains = ImpedanceGains()
    sim = simulate_mtm_loop(wrench, duration=2.0, gains=gains, hold_compensation=hold_compensation)
    t = sim["t"]
    window = t <= DEVIATION_WINDOW + 1e-9
    delta = handle_displacement(sim["q"], sim["X_desired"])[window]
    analytic = analytic_step_response(t, wrench, gains)[window]
    return (_deviation_ratio(delta, analytic, slice(0, 3)), _deviation_ratio(delta, analytic, slice(3, 6)),
            bool(np.any(sim["saturated"] > 0)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--force", type=float, default=3.0, help="the step force's magnitude [N] (default 3)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="seeds of the random directions")
    parser.add_argument("--random", type=int, default=16, help="random direction pairs per seed (default 16)")
    args = parser.parse_args(argv)
    if not 0 < args.force <= 20 or args.random < 0 or any(s < 0 for s in args.seeds):
        parser.error("--force must lie in (0, 20] N, --random and --seeds must be >= 0")
    pairs = directions(args.seeds, args.random)
    print(f"{len(pairs)} direction pairs x {len(TORQUES)} torques, {args.force:g} N "
          f"(python benchmarks/step_sweep.py --force {args.force:g} --seeds {' '.join(map(str, args.seeds))} "
          f"--random {args.random})")
    for hold in (True, False):
        print(f"hold compensation {'on' if hold else 'off'}:")
        for torque in TORQUES:
            results = [step(np.r_[args.force * f, torque * t], hold) for f, t in pairs]
            held = [(tr, rot) for tr, rot, saturated in results if not saturated]
            worst_t = max(tr for tr, _ in held) if held else float("nan")
            worst_r = max(rot for _, rot in held) if held else float("nan")
            print(f"  {torque:.2f} N*m: worst translation {100 * worst_t:.2f} %, worst rotation {100 * worst_r:.2f} % "
                  f"over the {len(held)} steps the motors hold; {len(results) - len(held)} of {len(results)} saturate")
    return 0


if __name__ == "__main__":
    sys.exit(main())
