"""Benchmark of the haptic teleoperation systems: per-update cost and real-time factors.

    python benchmarks/haptics.py [--repeats 500] [--duration 2]

Prints the median wall time of one MtmImpedanceController sample (two law
evaluations with the delay compensation), one ForceObserver update and one
PsmFollower update (its IK and velocity feedforward), against their periods
(5 ms, 1 ms, 1 ms), and the real-time factor of the MTM plant + controller
closed loop, with and without the observer.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_suture.station.arms import add_mtm
from drake_suture.haptics import simulate_mtm_loop
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.mtm import X_W_MTM
from drake_suture.systems.mapping import MTM_HOME, mtm_handle_pose
from drake_suture.systems.mtm_impedance import MtmImpedanceController
from drake_suture.systems.observer import ForceObserver
from drake_suture.systems.psm_follower import PsmFollower


def _median(fn, repeats: int) -> float:
    fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=500)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time of the closed loops [s]")
    args = parser.parse_args(argv)

    plant = MultibodyPlant(0.001)
    mtm = add_mtm(plant, X_W_MTM)
    plant.Finalize()
    ctrl = MtmImpedanceController(plant, mtm)
    obs = ForceObserver(plant, mtm)
    q, v, X_d, w = MTM_HOME + 0.05, np.full(7, 0.1), mtm_handle_pose(MTM_HOME), np.ones(6)

    def sample():
        qdd = ctrl.compute(q, v, X_d, w, return_acceleration=True)
        ctrl.compute(q + 0.002 * v + 2e-6 * qdd, v + 0.002 * qdd, X_d, w)

    # the follower's own 1 ms update callback (IK, feedforward, limits) on a fixed MTM state
    follower = PsmFollower(LoadScenario(scenario_name="exp1").scene)
    f_context = follower.CreateDefaultContext()
    follower.GetInputPort("mtm_state").FixValue(f_context, np.concatenate([q, v]))
    f_state = follower.AllocateDiscreteVariables()

    def follow():
        follower._update(f_context, f_state)

    for label, fn, period in (("MtmImpedanceController sample", sample, 0.005),
                              ("ForceObserver update", lambda: obs.momentum_terms(q, v), 0.001),
                              ("PsmFollower update", follow, 0.001)):
        med = _median(fn, args.repeats)
        print(f"{label:<32s} median {med * 1e3:7.3f} ms  ({100 * med / period:5.1f} % of its {period * 1e3:g} ms period)")

    for label, kwargs in (("MTM + controller", {}), ("MTM + controller + observer", {"use_observer": True})):
        t = time.perf_counter()
        simulate_mtm_loop([2.0, 0, 0, 0, 0, 0], args.duration, **kwargs)
        wall = time.perf_counter() - t
        print(f"{label:<32s} {args.duration:g} s simulated in {wall:.2f} s: real-time factor {args.duration / wall:.2f}")


if __name__ == "__main__":
    main()
