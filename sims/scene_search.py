"""Random search over PSM placements (RCM pose) for the experiment-2 / experiment-3 speed ratio.

    python sims/scene_search.py [--samples N] [--seed S] [--top K]

The paper shows experiment 2's peak joint speed (normalized per joint by its range) about
10x experiment 3's (Fig. 8c against 6c). The paper does not give its scene, so
the ratio depends on where the PSM stands. This script scores the shipped scene and
then random scenes on the experiments' kinematics (closed-form IK along the stitch,
no simulation), under the constraints that keep each experiment's point:

- experiment 1 (``z = [0.15, 0]``) runs into a joint limit;
- experiment 3: the stitch at ``z0 = [0, 0]`` is feasible, and at the optimizer's
  ``z*`` every joint stays at least ``--exp3-margin`` of its range from its limits;
- experiment 2: a grasp (searched: a 21 x 31 grid on ``[n, α]``, then a pattern search
  from the three best) keeps every joint ``--exp2-margin`` of its range from its limits,
  with the speed peak at the TOV-cost maximum (the singularity) and inside
  ``s ∈ [0.1, 0.9]`` (a peak at the very end of the stitch is not tracked by the
  simulated CLIK: tried, 73 mm tip error).

Scenes are drawn with the RCM in a box on the +y side of the stitch planes and the
PSM's zero-pose shaft pointing at the needle centre within 35°, about a random roll;
about one in twenty passes experiment 3's start. Speeds are ``|dq/ds|`` over 401
samples; the stitch is timed linearly, so the ratio is that of the joint speeds.

Findings (docs/experiments.md, "The exp. 2 / exp. 3 speed ratio"): about 60 000 scenes drawn this way, another 30 000
uniformly over joint configurations, and hill climbs from the best, never exceeded
~3.7x with the constraints above; the shipped scene scores 3.5x here (3.8x in the full
simulation, where the PD-tracked joints overshoot at the peak).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_suture.kinematics import grasp, psm
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import rotation_exp

SPAN = psm.UPPER_LIMITS - psm.LOWER_LIMITS  # the joint ranges


def speed_profile(evaluation: grasp.GraspEvaluation) -> dict:
    """Peak normalized joint speed along a stitch and where it is, from a cost evaluation."""
    v = np.abs(np.gradient(evaluation.q, evaluation.s, axis=0)) / SPAN
    k = int(np.argmax(v.max(axis=1)))
    margin = np.minimum(psm.UPPER_LIMITS - evaluation.q, evaluation.q - psm.LOWER_LIMITS) / SPAN
    return {"peak": float(v.max()), "s_peak": float(evaluation.s[k]), "joint": int(np.argmax(v[k])) + 1,
            "margin": float(margin.min()), "s_tov": float(evaluation.s[np.argmax(evaluation.h_s)])}


def _scenes(position, rpy_deg):
    scenes = [LoadScenario(scenario_name=f"exp{k}").scene for k in (1, 2, 3)]
    for s in scenes:
        s.rcm_position = [float(v) for v in position]
        s.rcm_rpy_deg = [float(v) for v in rpy_deg]
    return scenes


def _singular_pass(problem: grasp.GraspProblem, z, min_margin: float):
    """The speed profile of grasp ``z`` if it is an admissible experiment-2 grasp, else None."""
    evaluation = problem.evaluate(z, gradient=False)
    if not evaluation.feasible:
        return None
    p = speed_profile(evaluation)
    if p["margin"] < min_margin or abs(p["s_peak"] - p["s_tov"]) > 0.02 or not 0.1 <= p["s_peak"] <= 0.9:
        return None
    return p


def best_experiment2_grasp(scene, min_margin: float):
    """The admissible experiment-2 grasp with the largest peak speed (None if none)."""
    coarse = grasp.GraspProblem(scene, num_samples=101)
    fine = grasp.GraspProblem(scene, num_samples=401)
    grid = [(p["peak"], (n, a)) for n in np.linspace(0.0, 1.0, 21) for a in np.linspace(-1.5, 1.5, 31)
            if (p := _singular_pass(coarse, [n, a], min_margin))]
    best = None
    for _, z in sorted(grid, reverse=True)[:3]:
        z = np.array(z)
        current = _singular_pass(fine, z, min_margin)
        step = np.array([0.05, 0.1])
        while current and step[0] > 1e-3:  # compass search, halving the step on failure
            for d in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
                z2 = np.clip(z + step * d, [0.0, -1.5], [1.0, 1.5])
                p = _singular_pass(fine, z2, min_margin)
                if p and p["peak"] > current["peak"]:
                    z, current = z2, p
                    break
            else:
                step /= 2
        if current and (best is None or current["peak"] > best[1]["peak"]):
            best = (z, current)
    return best


def score_scene(position, rpy_deg, exp2_margin: float = 0.015, exp3_margin: float = 0.06) -> dict:
    """Score one RCM pose: ``{"ok": bool, "why": ..., "ratio": ..., ...}``."""
    e1, e2, e3 = _scenes(position, rpy_deg)
    out = {"rcm_position": [round(float(v), 4) for v in position],
           "rcm_rpy_deg": [round(float(v), 2) for v in rpy_deg], "ok": False}
    if not grasp.GraspProblem(e3, num_samples=51).evaluate(e3.z0, gradient=False).feasible:
        return out | {"why": "experiment 3 infeasible at z0"}
    exp1 = grasp.GraspProblem(e1, num_samples=101).evaluate(e1.grasp, gradient=False)
    if exp1.feasible or "limit" not in exp1.reason:
        return out | {"why": "experiment 1 meets no joint limit"}
    result = grasp.optimize(e3)
    p3 = speed_profile(grasp.GraspProblem(e3, num_samples=401).evaluate(result.z_star, gradient=False))
    if not np.isfinite(result.cost) or p3["margin"] < exp3_margin:
        return out | {"why": f"experiment 3 margin {p3['margin']:.3f} at z*"}
    best2 = best_experiment2_grasp(e2, exp2_margin)
    if best2 is None:
        return out | {"why": "no admissible experiment-2 grasp"}
    z2, p2 = best2
    return out | {"ok": True, "why": "", "ratio": round(p2["peak"] / p3["peak"], 3),
                  "exp1": exp1.reason, "exp2_grasp": [round(float(v), 4) for v in z2],
                  "exp2": {k: round(v, 4) for k, v in p2.items()},
                  "exp3_z_star": [round(float(v), 4) for v in result.z_star],
                  "exp3": {k: round(v, 4) for k, v in p3.items()}}


def _axis_angle(u, angle):
    """The rotation by ``angle`` about the direction ``u``."""
    u = np.asarray(u, float)
    return rotation_exp(angle / np.linalg.norm(u) * u)


def random_scene(rng: np.random.Generator):
    """An RCM pose on the +y side of the stitches, the zero-pose shaft aimed near the needle."""
    position = np.array([rng.uniform(-0.12, 0.18), rng.uniform(0.0, 0.2), rng.uniform(-0.3, 0.0)])
    q = np.zeros(6)
    q[2] = 0.15
    shaft = psm.forward_kinematics(q)[:3, 3]
    shaft /= np.linalg.norm(shaft)  # zero-pose shaft direction in the RCM frame
    target = np.array([0.03, -0.08, -0.16]) - position
    target /= np.linalg.norm(target)
    axis = np.cross(shaft, target)
    R = _axis_angle(axis, np.arccos(np.clip(shaft @ target, -1.0, 1.0)))  # shaft onto target
    R = _axis_angle(rng.normal(size=3), np.radians(rng.uniform(0.0, 35.0))) @ R
    R = _axis_angle(R @ shaft, rng.uniform(-np.pi, np.pi)) @ R  # random roll about the shaft
    return position, RollPitchYaw(RotationMatrix(R)).vector() * 180.0 / np.pi


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="random scenes to draw (default 2000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--top", type=int, default=5, help="best scenes to print")
    parser.add_argument("--exp2-margin", type=float, default=0.015)
    parser.add_argument("--exp3-margin", type=float, default=0.06)
    args = parser.parse_args(argv)
    if args.samples < 0 or args.top < 1:
        parser.error("--samples must be >= 0 and --top >= 1")
    shipped = LoadScenario(scenario_name="exp3").scene
    print("shipped scene:", json.dumps(score_scene(shipped.rcm_position, shipped.rcm_rpy_deg,
                                                  args.exp2_margin, args.exp3_margin)))
    rng = np.random.default_rng(args.seed)
    start, found, admissible = time.perf_counter(), [], 0
    for _ in range(args.samples):
        r = score_scene(*random_scene(rng), args.exp2_margin, args.exp3_margin)
        admissible += r["ok"]
        if r["ok"]:
            found.append(r)
    found.sort(key=lambda r: -r["ratio"])
    print(f"{args.samples} scenes in {time.perf_counter() - start:.0f} s: {admissible} meet every constraint")
    for r in found[:args.top]:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
