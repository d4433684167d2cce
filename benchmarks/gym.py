"""How fast the learning environments step: steps per second of DrakeSuture-Reach-v0 and
DrakeSuture-GraspChoice-v0, and the Reach's reset.

    python benchmarks/gym.py [--repeat N] [--steps K]

Reach: ``--repeat`` episodes (default 3) of experiment 3 with seeds 0, 1, ..., each ``reset``
then up to ``--steps`` (default 10) zero-action steps of 50 ms before the grasp (``finish_stitch``
off, so that only the reach is timed); prints the reset's wall time and the steps per second
(simulated 50 ms each: the real-time factor is steps/s × 0.05). GraspChoice: ``--repeat`` one-step
episodes (the full run: the operator's reach and the stitch); prints the steps per second.
Needs the ``gym`` extra.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args(argv)
    import gymnasium

    from drake_suture import gym as suture_gym

    env = gymnasium.make(suture_gym.REACH_ID, finish_stitch=False)
    resets, rates = [], []
    for seed in range(args.repeat):
        t = time.perf_counter()
        env.reset(seed=seed)
        resets.append(time.perf_counter() - t)
        t, n = time.perf_counter(), 0
        for _ in range(args.steps):
            n += 1
            if env.step(np.zeros(6, np.float32))[2]:
                break
        rates.append(n / (time.perf_counter() - t))
    print(f"{suture_gym.REACH_ID}: reset {np.median(resets):.2f} s (median of {args.repeat}), "
          f"{np.median(rates):.1f} steps/s of 50 ms (range {min(rates):.1f}-{max(rates):.1f})")
    env = gymnasium.make(suture_gym.CHOICE_ID)
    rates = []
    for seed in range(args.repeat):
        env.reset(seed=seed)
        t = time.perf_counter()
        env.step(np.array([0.5, 0.0]))
        rates.append(1.0 / (time.perf_counter() - t))
    print(f"{suture_gym.CHOICE_ID}: {np.median(rates):.2f} steps/s (one full run a step; range "
          f"{min(rates):.2f}-{max(rates):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
