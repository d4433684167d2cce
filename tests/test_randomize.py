"""Random scenes (drake_suture.scenario.randomize): reproducible draws, what each key moves, infeasible draws kept."""

import math

import numpy as np
import pytest

from drake_suture.scenario.randomize import SceneDistribution, feasible_fraction, perturb
from drake_suture.study import compute_stats, COLUMNS, resolve_scenario


@pytest.fixture(scope="module")
def base():
    return resolve_scenario("exp3")


def test_draws_are_reproducible_from_seed_and_index_alone():
    d = SceneDistribution()
    assert d.draw(3, 7) == d.draw(3, 7) == SceneDistribution().draw(3, 7)
    assert d.draw(3, 7) != d.draw(3, 8) and d.draw(3, 7) != d.draw(4, 7)
    for i in range(20):
        x = d.draw(0, i)
        assert all(abs(v) <= 0.01 for v in x["stitch_shift_m"] + x["rcm_shift_m"])
        assert abs(x["stitch_yaw_deg"]) <= 10 and 0.9 <= x["stitch_radius_scale"] <= 1.1
        assert all(abs(v) <= 0.005 for v in x["needle_shift_m"]) and all(abs(v) <= 3 for v in x["rcm_rotation_deg"])


def test_each_key_moves_what_it_names(base):
    scene = base.resolved_scene()
    zero = {"stitch_shift_m": [0.0] * 3, "stitch_yaw_deg": 0.0, "stitch_radius_scale": 1.0,
            "needle_shift_m": [0.0] * 3, "needle_rotation_deg": [0.0] * 3, "rcm_shift_m": [0.0] * 3,
            "rcm_rotation_deg": [0.0] * 3}
    same = perturb(scene, zero)
    assert same.stitch == scene.stitch and same.needle_pose is None and same.rcm_position == scene.rcm_position
    s = perturb(scene, {**zero, "stitch_shift_m": [0.01, 0.0, -0.002], "stitch_yaw_deg": 30.0,
                        "stitch_radius_scale": 1.1, "rcm_shift_m": [0.0, 0.005, 0.0], "rcm_rotation_deg": [1.0, 0, 0]})
    c0, c = np.array(scene.stitch.c), np.array(s.stitch.c)
    np.testing.assert_allclose(c - c0, [0.01, 0.0, -0.002], atol=1e-15)
    assert s.radius == pytest.approx(1.1 * scene.radius, rel=1e-12)
    chord0 = np.array(scene.stitch.p_e) - np.array(scene.stitch.p_i)
    chord = np.array(s.stitch.p_e) - np.array(s.stitch.p_i)
    yaw = math.atan2(chord[1], chord[0]) - math.atan2(chord0[1], chord0[0])
    assert math.degrees(yaw) == pytest.approx(30.0, abs=1e-9) and chord[2] == pytest.approx(chord0[2], abs=1e-15)
    np.testing.assert_allclose(np.array(s.rcm_position) - scene.rcm_position, [0, 0.005, 0], atol=1e-15)
    np.testing.assert_allclose(np.array(s.rcm_rpy_deg) - scene.rcm_rpy_deg, [1, 0, 0], atol=1e-12)
    # the needle: moved from the (moved) stitch's start pose by the draw, in the world
    n = perturb(scene, {**zero, "needle_shift_m": [0.0, 0.004, 0.0]})
    start = scene.needle_rest_pose()
    np.testing.assert_allclose(n.needle_rest_pose().translation() - start.translation(), [0, 0.004, 0], atol=1e-15)
    np.testing.assert_allclose(n.needle_rest_pose().rotation().matrix(), start.rotation().matrix(), atol=1e-12)


def test_bad_ranges_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"distribution.stitch_yaw_deg must be \[low, high\] with -45 <= low"):
        SceneDistribution(stitch_yaw_deg=(10.0, -10.0)).validate()
    with pytest.raises(ValueError, match=r"distribution.stitch_radius_scale must be .* 0.5 <= low <= high <= 2;"):
        SceneDistribution(stitch_radius_scale=(0.1, 1.0)).validate()
    with pytest.raises(ValueError, match=r"distribution.rcm_position must be \[low, high\]"):
        SceneDistribution(rcm_position="wide").validate()


def test_a_scene_without_a_feasible_grasp_is_counted_not_dropped(base):
    """Draw 4 of seed 0 leaves no grasp whose stitch stays inside the joint limits; the base scene keeps
    about a tenth of the manifold. A study's statistics count such a scene and keep its runs, which fail
    the primary endpoints."""
    d = SceneDistribution()
    fractions = [feasible_fraction(d.sample(base.resolved_scene(), 0, i), base.num_samples, base.lam,
                                   base.joint_limits()) for i in (0, 4)]
    assert 0.05 < fractions[0] < 0.2 and fractions[1] == 0.0

    def row(i, guided, outcome, fraction):
        r = {c: None for c in COLUMNS}
        r.update(operator=i, guidance=guided, seed=i, compliance=0.5, outcome=outcome, feasible_fraction=fraction)
        if outcome == "completed":
            r.update(grasp_time_s=1.0, stitch_progress_final=1.0, min_joint_margin=0.1)
        return r

    rows = [row(0, True, "completed", 0.1), row(0, False, "completed", 0.1),
            row(1, True, "no_grasp", 0.0), row(1, False, "no_grasp", 0.0)]
    s = compute_stats(rows, 2)
    assert s["scenes"]["drawn"] == 2 and s["scenes"]["without_feasible_grasp"] == 1 and s["pairs"] == 2
    for name in ("stitch_within_limits", "completed"):
        assert s["primary"][name]["guided"] == {"successes": 1, "runs": 2, "rate": 0.5,
                                                "ci95": s["primary"][name]["guided"]["ci95"]}
    assert s["secondary"]["min_joint_margin"]["missing"]["both"] == 1
