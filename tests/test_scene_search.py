"""sims/scene_search.py: the scene score it reports (the exp. 2 / exp. 3 speed ratio) is what the kinematics give."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from drake_suture.kinematics import grasp, psm
from drake_suture.scenario import LoadScenario

_PATH = Path(__file__).resolve().parents[1] / "sims" / "scene_search.py"
_spec = importlib.util.spec_from_file_location("scene_search", _PATH)
scene_search = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene_search)


def test_speed_profile_matches_finite_differences_of_the_ik():
    scene = LoadScenario(scenario_name="exp2").scene
    ev = grasp.GraspProblem(scene, num_samples=401).evaluate(scene.grasp, gradient=False)
    p = scene_search.speed_profile(ev)
    # independent: closed-form IK of the grasp pose at s_peak +- h, central difference
    h, stitch, z = 1e-4, scene.stitch_geometry(), np.asarray(scene.grasp)
    q_ref = ev.q[int(np.argmin(np.abs(ev.s - p["s_peak"])))]
    q = [psm.inverse_kinematics(scene.tool_tip_pose_in_rcm(stitch.grasp_pose(p["s_peak"] + d, z)), q_ref)
         for d in (-h, h)]
    v = np.abs(q[1] - q[0]) / (2 * h) / scene_search.SPAN
    assert p["joint"] == int(np.argmax(v)) + 1
    assert p["peak"] == pytest.approx(v.max(), rel=0.02)
    assert p["s_peak"] == pytest.approx(p["s_tov"], abs=0.01)  # the peak at the singularity


def test_shipped_scene_score_and_rejections():
    shipped = LoadScenario(scenario_name="exp3").scene
    r = scene_search.score_scene(shipped.rcm_position, shipped.rcm_rpy_deg)
    assert r["ok"] and r["exp3"]["joint"] == 1 and r["exp3"]["margin"] > 0.06
    assert 3.0 < r["ratio"] < 5.0  # the bound docs/experiments.md reports for this scene
    # the preset's experiment-2 grasp is admissible and no faster than the searched one
    e2 = LoadScenario(scenario_name="exp2").scene
    p = scene_search.speed_profile(grasp.GraspProblem(e2, num_samples=401).evaluate(e2.grasp, gradient=False))
    assert p["margin"] >= 0.015 and p["peak"] <= r["exp2"]["peak"] + 1e-9
    # a PSM standing 1 m away reaches nothing
    far = scene_search.score_scene([1.0, 1.0, 1.0], shipped.rcm_rpy_deg)
    assert not far["ok"] and far["why"] == "experiment 3 infeasible at z0"
