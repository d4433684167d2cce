"""Benchmark of the grasp optimizer: one step (cost + exact gradient) and a full solve, against the paper's 1.0395 s per step.

    python benchmarks/grasp_optimizer.py [--repeats 300]

Prints the median and spread of: one optimization step (cost + exact gradient)
at the default N; a full projected-gradient solve of experiment 3 from z0 = [0, 0];
the exhaustive grid-search baseline; the reachability check before the reach (a feasible
start, and the dVRK range's no-feasible-grasp scan); and the step time against N. The paper's
non-optimized implementation took 1.0395 s per optimization step.
"""

from __future__ import annotations

import argparse
import statistics
import time

from drake_suture.kinematics import grasp
from drake_suture.scenario import LoadScenario

PAPER_STEP_S = 1.0395


def _times(fn, repeats: int) -> list[float]:
    fn()  # warm up
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def _line(label: str, samples: list[float]) -> str:
    med = statistics.median(samples)
    q = statistics.quantiles(samples, n=10) if len(samples) >= 10 else [min(samples), max(samples)]
    return (f"{label:<44s} median {med * 1e3:9.3f} ms  (p10 {q[0] * 1e3:.3f}, p90 {q[-1] * 1e3:.3f})  "
            f"paper/ours {PAPER_STEP_S / med:10.0f}x")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args(argv)
    scene = LoadScenario(scenario_name="exp3").scene
    problem = grasp.GraspProblem(scene)
    z = [0.05, 0.3]
    print(f"default N = {grasp.DEFAULT_NUM_SAMPLES}, lambda = {grasp.DEFAULT_LAMBDA}")
    print(_line(f"step (cost + gradient), N={grasp.DEFAULT_NUM_SAMPLES}",
                _times(lambda: problem.cost_and_gradient(z), args.repeats)))
    print(_line("cost only", _times(lambda: problem.cost(z), args.repeats)))
    result = grasp.optimize(scene, [0.0, 0.0])
    print(_line(f"full solve exp3 from [0, 0] ({result.iterations} it.)",
                _times(lambda: grasp.optimize(scene, [0.0, 0.0], problem=problem), max(10, args.repeats // 10))))
    print(f"  z* = {result.z_star.round(6).tolist()}, H(z*) = {result.cost:.6f}, status {result.status}")
    t = time.perf_counter()
    z_grid, H_grid, *_ = grasp.grid_search(scene, 41, 41)
    t = time.perf_counter() - t
    print(f"{'grid search baseline 41 x 41':<44s} {t * 1e3:16.1f} ms  best {z_grid.round(4).tolist()} H {H_grid:.6f}")
    try:
        t = time.perf_counter()
        z_d, H_d, name, ok = grasp.optimize_with_drake(scene, [0.0, 0.0])
        t = time.perf_counter() - t
        print(f"{'Drake MathematicalProgram (' + name + ')':<44s} {t * 1e3:16.1f} ms  z {z_d.round(6).tolist()} "
              f"H {H_d:.6f} success {ok}")
    except RuntimeError as err:
        print(f"Drake MathematicalProgram: {err}")
    from drake_suture.kinematics.psm import DVRK, PAPER

    for label, limits in (("feasible start", PAPER), ("none feasible: dvrk, 144 grasps", DVRK)):
        p = grasp.GraspProblem(scene, limits=limits)
        print(_line(f"reachability check ({label})",
                    _times(lambda: grasp.reachability(scene, limits=limits, problem=p), max(10, args.repeats // 10))))
    print("step time against N:")
    for n in (25, 50, 100, 200, 400):
        p = grasp.GraspProblem(scene, num_samples=n)
        print("  " + _line(f"N = {n}", _times(lambda: p.cost_and_gradient(z), max(50, args.repeats // 3))))


if __name__ == "__main__":
    main()
