"""The scene set placed for the dVRK's hardware (exp1_dvrk, exp2_dvrk, exp3_dvrk): one placement, the
paper's stitches, and the search's kinematic score of it under the hardware's joint range."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from drake_suture.kinematics import grasp, psm
from drake_suture.kinematics.profiles import TimeLaw
from drake_suture.scenario import LoadScenario

_PATH = Path(__file__).resolve().parents[1] / "sims" / "scene_search.py"
_spec = importlib.util.spec_from_file_location("scene_search", _PATH)
scene_search = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene_search)

NAMES = ("exp1_dvrk", "exp2_dvrk", "exp3_dvrk")


def test_the_dvrk_scenes_share_one_placement_and_the_papers_stitches():
    e1, e2, e3 = (LoadScenario(scenario_name=n) for n in NAMES)
    p1, p2, p3 = (LoadScenario(scenario_name=f"exp{k}") for k in (1, 2, 3))
    for s, p in ((e1, p1), (e2, p2), (e3, p3)):
        assert s.psm_joint_limits == "dvrk" and s.stitch_timing == "velocity_limited"
        assert s.stitch_profile == "trapezoid"
        assert vars(s.scene.stitch) == vars(p.scene.stitch)  # the paper's stitches, only the PSM moved
        assert s.scene.rcm_position == e1.scene.rcm_position and s.scene.rcm_rpy_deg == e1.scene.rcm_rpy_deg
    # experiment 1's grasp by eye: towards the tail, rolled 17° from normal to the needle's plane
    assert e1.scene.grasp == [0.15, -0.3] and e3.operator.intended_grasp == [0.15, 0.0]
    assert e3.scene.z0 == [0.0, 0.0] and e3.scene.grasp is None


def test_the_dvrk_scene_scores_on_the_kinematics():
    """The search's own score of the shipped placement (closed-form IK along the stitches, the dVRK's
    range): exp. 1 meets a hardware limit, exp. 3's optimum stays clear, exp. 2 peaks at the TOV maximum."""
    scene = LoadScenario(scenario_name="exp3_dvrk").scene
    r = scene_search.score_scene(scene.rcm_position, scene.rcm_rpy_deg, exp3_margin=0.055, limits=psm.DVRK,
                                 profile=TimeLaw(), exp1_grasp=[0.15, -0.3])
    assert r["ok"], r["why"]
    assert "joint 6 reaches its limit" in r["exp1"]
    # normal to the plane, [0.15, 0], the roll meets +260° from the cost's start, but the stitch fits a
    # turn away (where the alignment takes it): no joint limit for experiment 1 there
    assert scene_search.score_scene(scene.rcm_position, scene.rcm_rpy_deg, exp3_margin=0.055, limits=psm.DVRK,
                                    exp1_grasp=[0.15, 0.0])["why"] == "experiment 1 meets no joint limit"
    assert r["exp3"]["margin"] >= 0.055
    assert abs(r["exp2"]["s_peak"] - r["exp2"]["s_tov"]) <= 0.02
    # the shipped exp2_dvrk grasp is admissible there: no hardware limit, its speed peak at the singularity
    e2 = LoadScenario(scenario_name="exp2_dvrk").scene
    ev = grasp.GraspProblem(e2, num_samples=401, limits=psm.DVRK).evaluate(e2.grasp, gradient=False)
    p = scene_search.speed_profile(ev, psm.DVRK, TimeLaw())
    assert ev.feasible and p["margin"] >= 0.015 and abs(p["s_peak"] - p["s_tov"]) <= 0.02


def test_the_alignment_turns_the_roll_when_the_stitch_fits_only_a_turn_away():
    """The dVRK's roll spans more than a turn, so exp3_dvrk's stitch start has two roll angles
    inside it, 2π apart. The follower's continuous roll reaches the grasp at the upper one, from
    which the stitch's +2.2 rad sweep would end beyond +260°; the alignment must end at the lower
    one (the grasp cost's), turning the roll, within the scenario's alignment bound."""
    from drake_suture.kinematics import alignment
    from drake_suture.systems.stitch import StitchExecutor

    sc = LoadScenario(scenario_name="exp3_dvrk")
    limits = sc.joint_limits()
    ex = StitchExecutor(sc.resolved_scene(), limits=limits, timing=sc.stitch_timing,
                        max_align_time=sc.align_time_bound(), profile=sc.stitch_time_law())
    z = np.array([0.527, 1.118])  # the optimizer's z* in this scene
    q_low = ex.start_configuration(z)  # the roll in (−π, π]: the grasp cost's path starts here
    q_high = q_low + np.array([0, 0, 0, 2 * np.pi, 0, 0])
    assert psm.within_limits(q_low, limits=limits) and psm.within_limits(q_high, limits=limits)
    inside = lambda q: bool(np.all((q > limits.lower) & (q < limits.upper)))  # noqa: E731
    assert inside(ex.planned_joint_path(z, q_low)[1]) and not inside(ex.planned_joint_path(z, q_high)[1])
    for q_a in (q_high, q_high + np.array([0.01, -0.01, 0.002, 0.05, -0.05, 0.03])):  # at the start, and seated off it
        plan = ex.plan_alignment(z, q_a)
        assert plan.mode == alignment.JOINT and plan.joint == -4
        assert plan.q_end[3] == pytest.approx(q_low[3], abs=1e-9)
        assert inside(ex.planned_joint_path(z, plan.q_end)[1])
        # a full turn at 0.95 of the roll's velocity and acceleration limits: (10/√3)·2π/T² = 0.95·a₄
        turn = np.sqrt(10 / np.sqrt(3) * abs(q_a[3] - q_low[3]) / (0.95 * psm.ACCELERATION_LIMITS[3]))
        assert plan.duration == pytest.approx(turn, rel=1e-9) and plan.duration <= sc.align_time_bound()
    # where the stitch fits from the grasp's own roll, nothing turns
    assert ex.plan_alignment(z, q_low).mode == alignment.NONE
