"""Random search over PSM placements (RCM pose) for the experiment-2 / experiment-3 speed ratio.

    python sims/scene_search.py [--samples N] [--seed S] [--top K] [--limits paper|dvrk]
                                [--profile trapezoid|quintic|constant] [--blend B]
                                [--exp1-grasp N ALPHA] [--z-star-only]

The paper shows experiment 2's peak joint speed (normalized per joint by its range) about
10x experiment 3's (Fig. 8c against 6c). The paper does not give its scene, so
the ratio depends on where the PSM stands. This script scores the shipped scene and
then random scenes on the experiments' kinematics (closed-form IK along the stitch,
no simulation), under the constraints that keep each experiment's point:

- experiment 1 (``z = [0.15, 0]``, or ``--exp1-grasp``) runs into a joint limit, from either of
  the roll's 2π-equivalents inside the range (the stitch executor's alignment turns the roll to
  the one the stitch fits from, :func:`fits_a_turn_away`);
- experiment 3: the stitch at ``z0 = [0, 0]`` is feasible, and at the optimizer's
  ``z*`` every joint stays at least ``--exp3-margin`` of its range from its limits;
- experiment 2: a grasp (searched: a 21 x 31 grid on ``[n, α]``, then a pattern search
  from the three best) keeps every joint ``--exp2-margin`` of its range from its limits,
  with the speed peak at the TOV-cost maximum (the singularity) and inside
  ``s ∈ [0.1, 0.9]`` (a peak at the very end of the stitch is not tracked by the
  simulated CLIK: tried, 73 mm tip error).

``--limits`` names the PSM joint-limit set every constraint is checked against
(``paper``: Table II, the shipped ``exp1``–``exp3``; ``dvrk``: the hardware's range, the
``exp1_dvrk``–``exp3_dvrk`` scenes), margins and normalized speeds as fractions of that
set's ranges. Each admissible scene also reports, under the stitch's time law
(``--profile``, ``--blend``), the ``velocity_limited`` durations of experiments 2 and 3
(:func:`drake_suture.systems.stitch.planned_duration`: within 95 % of the dVRK's joint
velocity and acceleration limits), the ratio of the two experiments' peak normalized
speeds once each stitch is so timed (``timed_ratio``: what ``--limits dvrk`` runs measure
under ``stitch_timing: velocity_limited``), experiment 2's speed spike (the peak normalized speed
over its median along the stitch: what remains of the spike once the timing stretches
the stitch) and how far ``z*`` lies from a grasp normal to the needle's plane (``|α*|``)
and from the paper's ``[0, −0.138]``.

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
from drake_suture.kinematics.profiles import STITCH_PROFILES, TimeLaw
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import rotation_exp
from drake_suture.systems.stitch import planned_duration

SPAN = psm.UPPER_LIMITS - psm.LOWER_LIMITS  # the joint ranges (Table II's)
#: The grasp the paper's experiment 3 reports as the optimum ``z*`` (Sec. VI).
PAPER_Z_STAR = np.array([0.0, -0.138])


def speed_profile(evaluation: grasp.GraspEvaluation, limits: psm.JointLimits = psm.PAPER,
                  profile: TimeLaw | None = None) -> dict:
    """Peak normalized joint speed along a stitch and where it is, from a cost evaluation (speeds
    per unit ``s`` over the ranges of ``limits``); with a time law ``profile``, also the stitch's
    ``velocity_limited`` duration [s] and the spike (peak over median of the fastest normalized speed)."""
    dq_ds = np.gradient(evaluation.q, evaluation.s, axis=0)
    v = np.abs(dq_ds) / limits.span
    k = int(np.argmax(v.max(axis=1)))
    margin = limits.margin_fraction(evaluation.q)
    out = {"peak": float(v.max()), "s_peak": float(evaluation.s[k]), "joint": int(np.argmax(v[k])) + 1,
           "margin": float(margin.min()), "s_tov": float(evaluation.s[np.argmax(evaluation.h_s)])}
    if profile is not None:
        out["spike"] = float(v.max() / np.median(v.max(axis=1)))
        duration = max(1.0, planned_duration(evaluation.s, dq_ds, profile))
        sigma, rate, _ = profile.samples(np.linspace(0.0, 1.0, 2001))
        along = np.stack([np.interp(sigma, evaluation.s, v[:, j]) for j in range(6)], axis=1)
        out["velocity_limited_s"] = duration
        out["timed_peak"] = float((along * rate[:, None]).max() / duration)  # ranges/s under that timing
    return out


def fits_a_turn_away(evaluation: grasp.GraspEvaluation, limits: psm.JointLimits) -> bool:
    """Whether the grasp's joint path, started from the roll's other 2π-equivalent (the cost starts
    it in (−π, π]), is reachable and strictly inside ``limits``: the stitch executor's alignment turns
    the roll there when the stitch fits only from it (a roll range wider than a turn, as the dVRK's)."""
    q = evaluation.q
    if q is None or not np.all(np.isfinite(q)):
        return False
    for k in (-1, 1):
        shifted = q + np.array([0.0, 0.0, 0.0, 2.0 * np.pi * k, 0.0, 0.0])
        if np.all((shifted > limits.lower) & (shifted < limits.upper)):
            return True
    return False


def _scenes(position, rpy_deg):
    scenes = [LoadScenario(scenario_name=f"exp{k}").scene for k in (1, 2, 3)]
    for s in scenes:
        s.rcm_position = [float(v) for v in position]
        s.rcm_rpy_deg = [float(v) for v in rpy_deg]
    return scenes


def _singular_pass(problem: grasp.GraspProblem, z, min_margin: float, profile: TimeLaw | None = None):
    """The speed profile of grasp ``z`` if it is an admissible experiment-2 grasp, else None."""
    evaluation = problem.evaluate(z, gradient=False)
    if not evaluation.feasible:
        return None
    p = speed_profile(evaluation, problem.limits, profile)
    if p["margin"] < min_margin or abs(p["s_peak"] - p["s_tov"]) > 0.02 or not 0.1 <= p["s_peak"] <= 0.9:
        return None
    return p


def best_experiment2_grasp(scene, min_margin: float, limits: psm.JointLimits = psm.PAPER,
                           profile: TimeLaw | None = None):
    """The admissible experiment-2 grasp with the largest peak speed (None if none)."""
    coarse = grasp.GraspProblem(scene, num_samples=101, limits=limits)
    fine = grasp.GraspProblem(scene, num_samples=401, limits=limits)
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
    if best is not None and profile is not None:
        best = (best[0], _singular_pass(fine, best[0], min_margin, profile))
    return best


def score_scene(position, rpy_deg, exp2_margin: float = 0.015, exp3_margin: float = 0.06,
                limits: psm.JointLimits = psm.PAPER, profile: TimeLaw | None = None, exp1_grasp=None) -> dict:
    """Score one RCM pose: ``{"ok": bool, "why": ..., "ratio": ..., ...}`` (constraints under
    ``limits``; with a time law ``profile``, the timing figures of :func:`speed_profile` too).
    ``exp1_grasp``: experiment 1's grasp by eye (default the ``exp1`` scenario's)."""
    e1, e2, e3 = _scenes(position, rpy_deg)
    out = {"rcm_position": [round(float(v), 4) for v in position],
           "rcm_rpy_deg": [round(float(v), 2) for v in rpy_deg], "ok": False}
    if not grasp.GraspProblem(e3, num_samples=51, limits=limits).evaluate(e3.z0, gradient=False).feasible:
        return out | {"why": "experiment 3 infeasible at z0"}
    if exp1_grasp is not None:
        e1.grasp = [float(v) for v in exp1_grasp]
    exp1 = grasp.GraspProblem(e1, num_samples=101, limits=limits).evaluate(e1.grasp, gradient=False)
    if exp1.feasible or "limit" not in exp1.reason or fits_a_turn_away(exp1, limits):
        return out | {"why": "experiment 1 meets no joint limit"}
    result = grasp.optimize(e3, limits=limits)
    p3 = speed_profile(grasp.GraspProblem(e3, num_samples=401, limits=limits).evaluate(result.z_star, gradient=False),
                       limits, profile)
    if not np.isfinite(result.cost) or p3["margin"] < exp3_margin:
        return out | {"why": f"experiment 3 margin {p3['margin']:.3f} at z*"}
    best2 = best_experiment2_grasp(e2, exp2_margin, limits, profile)
    if best2 is None:
        return out | {"why": "no admissible experiment-2 grasp"}
    z2, p2 = best2
    z_star = np.asarray(result.z_star, dtype=float)
    timed = {}
    if profile is not None:  # the ratio of the peak normalized speeds [ranges/s] of the velocity-limited stitches
        timed = {"timed_ratio": round(p2["timed_peak"] / p3["timed_peak"], 3)}
    return out | {"ok": True, "why": "", "ratio": round(p2["peak"] / p3["peak"], 3), **timed,
                  "z_star_alpha_deg": round(float(np.degrees(abs(z_star[1]))), 2),
                  "z_star_to_paper": round(float(np.linalg.norm(z_star - PAPER_Z_STAR)), 4),
                  "exp1": exp1.reason, "exp2_grasp": [round(float(v), 4) for v in z2],
                  "exp2": {k: round(v, 4) for k, v in p2.items()},
                  "exp3_z_star": [round(float(v), 4) for v in result.z_star],
                  "exp3": {k: round(v, 4) for k, v in p3.items()}}


def score_z_star(position, rpy_deg, exp3_margin: float = 0.06, limits: psm.JointLimits = psm.PAPER) -> dict:
    """Experiment 3 alone at one RCM pose: where its ``z*`` lies (``{"ok", "why", "z_star", "z_star_alpha_deg",
    "z_star_to_paper", "margin"}``; ok when the stitch is feasible at ``z0`` and ``z*`` keeps every joint
    ``exp3_margin`` of its range from ``limits``)."""
    e3 = _scenes(position, rpy_deg)[2]
    out = {"rcm_position": [round(float(v), 4) for v in position],
           "rcm_rpy_deg": [round(float(v), 2) for v in rpy_deg], "ok": False}
    if not grasp.GraspProblem(e3, num_samples=51, limits=limits).evaluate(e3.z0, gradient=False).feasible:
        return out | {"why": "experiment 3 infeasible at z0"}
    result = grasp.optimize(e3, limits=limits)
    evaluation = grasp.GraspProblem(e3, num_samples=401, limits=limits).evaluate(result.z_star, gradient=False)
    margin = float(limits.margin_fraction(evaluation.q).min()) if evaluation.feasible else 0.0
    z_star = np.asarray(result.z_star, dtype=float)
    return out | {"ok": bool(np.isfinite(result.cost) and margin >= exp3_margin), "why": "",
                  "z_star": [round(float(v), 4) for v in z_star], "margin": round(margin, 4),
                  "z_star_alpha_deg": round(float(np.degrees(abs(z_star[1]))), 2),
                  "z_star_to_paper": round(float(np.linalg.norm(z_star - PAPER_Z_STAR)), 4)}


def _axis_angle(u, angle):
    """The rotation by ``angle`` about the direction ``u``."""
    u = np.asarray(u, float)
    return rotation_exp(angle / np.linalg.norm(u) * u)


#: The stitches' needle centre (experiment 1's ``c``) [m], which a drawn scene's ``--max-distance`` is measured from.
NEEDLE_CENTRE = np.array([0.03, -0.08, -0.105])


def random_scene(rng: np.random.Generator, max_distance: float = np.inf):
    """An RCM pose on the +y side of the stitches, the zero-pose shaft aimed near the needle, the RCM
    within ``max_distance`` of the needle centre (drawn again until it is)."""
    while True:
        position = np.array([rng.uniform(-0.12, 0.18), rng.uniform(0.0, 0.2), rng.uniform(-0.3, 0.0)])
        if np.linalg.norm(position - NEEDLE_CENTRE) <= max_distance:
            break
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
    parser.add_argument("--limits", choices=tuple(psm.JOINT_LIMIT_SETS), default="paper",
                        help="the PSM joint-limit set of every constraint (default paper: Table II)")
    parser.add_argument("--profile", choices=STITCH_PROFILES, default="trapezoid",
                        help="the stitch's time law of the timing figures (default trapezoid)")
    parser.add_argument("--blend", type=float, default=0.1, help="the trapezoid's blend fraction (default 0.1)")
    parser.add_argument("--exp1-grasp", nargs=2, type=float, default=None, metavar=("N", "ALPHA"),
                        help="experiment 1's grasp by eye (default the exp1 scenario's, [0.15, 0])")
    parser.add_argument("--scenario", default="exp3", help="the shipped scene scored first (default exp3)")
    parser.add_argument("--max-distance", type=float, default=None,
                        help="draw the RCM within this distance of the needle centre [m] (default: none for paper; "
                             "0.2 for dvrk, whose 0.24 m insertion rejects most farther scenes)")
    parser.add_argument("--z-star-only", action="store_true",
                        help="score experiment 3 alone: where z* lies in each scene whose exp. 3 is admissible, "
                             "nearest a grasp normal to the needle's plane first")
    args = parser.parse_args(argv)
    if args.samples < 0 or args.top < 1:
        parser.error("--samples must be >= 0 and --top >= 1")
    if not 0.0 < args.blend <= 0.5:
        parser.error("--blend must be in (0, 0.5]")
    limits, profile = psm.joint_limit_set(args.limits), TimeLaw(args.profile, args.blend)
    max_distance = args.max_distance if args.max_distance is not None else (0.2 if args.limits == "dvrk" else np.inf)
    shipped = LoadScenario(scenario_name=args.scenario).scene
    print("shipped scene:", json.dumps(score_scene(shipped.rcm_position, shipped.rcm_rpy_deg,
                                                  args.exp2_margin, args.exp3_margin, limits, profile,
                                                  args.exp1_grasp)))
    rng = np.random.default_rng(args.seed)
    if args.z_star_only:
        start, found = time.perf_counter(), []
        for _ in range(args.samples):
            r = score_z_star(*random_scene(rng, max_distance), args.exp3_margin, limits)
            if r["ok"]:
                found.append(r)
                print("exp3 admissible:", json.dumps(r), flush=True)
        print(f"{args.samples} scenes in {time.perf_counter() - start:.0f} s: "
              f"{len(found)} with experiment 3 admissible")
        for r in sorted(found, key=lambda r: r["z_star_alpha_deg"])[:args.top]:
            print(json.dumps(r))
        return
    start, found, admissible = time.perf_counter(), [], 0
    for _ in range(args.samples):
        r = score_scene(*random_scene(rng, max_distance), args.exp2_margin, args.exp3_margin, limits, profile,
                        args.exp1_grasp)
        admissible += r["ok"]
        if r["ok"]:
            found.append(r)
            print("admissible:", json.dumps(r), flush=True)
    print(f"{args.samples} scenes in {time.perf_counter() - start:.0f} s: {admissible} meet every constraint")
    for r in sorted(found, key=lambda r: -r["ratio"])[:args.top]:
        print(json.dumps(r))
    if found:
        print("largest timed ratio (the velocity-limited stitches' peak normalized speeds, exp. 2 over exp. 3):")
        for r in sorted(found, key=lambda r: -r["timed_ratio"])[:args.top]:
            print(json.dumps(r))
    if found:
        print("nearest a grasp normal to the needle's plane (smallest |alpha*|):")
        for r in sorted(found, key=lambda r: r["z_star_alpha_deg"])[:args.top]:
            print(json.dumps(r))


if __name__ == "__main__":
    main()
