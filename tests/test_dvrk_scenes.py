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
    # experiment 1's grasp by eye: towards the tail, normal to the needle's plane (the paper's preferred)
    assert e1.scene.grasp == [0.15, 0.0] and e3.operator.intended_grasp == [0.15, 0.0]
    assert e3.scene.z0 == [0.0, 0.0] and e3.scene.grasp is None


def test_the_dvrk_scene_scores_on_the_kinematics():
    """The search's own score of the shipped placement (closed-form IK along the stitches, the dVRK's
    range): exp. 1 meets a hardware limit, exp. 3's optimum stays clear, exp. 2 peaks at the TOV maximum."""
    scene = LoadScenario(scenario_name="exp3_dvrk").scene
    r = scene_search.score_scene(scene.rcm_position, scene.rcm_rpy_deg, exp3_margin=0.055, limits=psm.DVRK,
                                 profile=TimeLaw())
    assert r["ok"], r["why"]
    assert "limit" in r["exp1"]
    assert r["exp3"]["margin"] >= 0.055
    assert abs(r["exp2"]["s_peak"] - r["exp2"]["s_tov"]) <= 0.02
    # the shipped exp2_dvrk grasp is admissible there: no hardware limit, its speed peak at the singularity
    e2 = LoadScenario(scenario_name="exp2_dvrk").scene
    ev = grasp.GraspProblem(e2, num_samples=401, limits=psm.DVRK).evaluate(e2.grasp, gradient=False)
    p = scene_search.speed_profile(ev, psm.DVRK, TimeLaw())
    assert ev.feasible and p["margin"] >= 0.015 and abs(p["s_peak"] - p["s_tov"]) <= 0.02
