"""The grasp cost H(z), its exact gradient and the optimizers (SPEC §3)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_suture.kinematics import grasp, psm
from drake_suture.station.arms import add_psm
from drake_suture.kinematics.needle import Z_LOWER, Z_UPPER
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import paper_jacobian_from_drake


@pytest.fixture(scope="module")
def exp1_problem():
    return grasp.GraspProblem(LoadScenario(scenario_name="exp1").scene)


@pytest.fixture(scope="module")
def exp3_result():
    return grasp.optimize(LoadScenario(scenario_name="exp3").scene, np.zeros(2))


def test_gradient_matches_central_differences(exp1_problem):
    rng = np.random.default_rng(0)
    checked = 0
    eps = 1e-6
    while checked < 25:
        z = rng.uniform(Z_LOWER + 0.01, Z_UPPER - 0.01)
        H, g = exp1_problem.cost_and_gradient(z)
        if not np.isfinite(H):
            continue
        g_fd = np.array([(exp1_problem.cost(z + eps * e) - exp1_problem.cost(z - eps * e)) / (2 * eps)
                         for e in np.eye(2)])
        ok = np.abs(g - g_fd) <= np.maximum(1e-5 * np.abs(g_fd), 1e-7)
        assert ok.all(), (z, g, g_fd)
        checked += 1


def test_cost_and_gradient_public_api():
    H, g = grasp.cost_and_gradient([0.0, 0.0], LoadScenario(scenario_name="exp1").scene)
    assert np.isfinite(H) and g.shape == (2,) and np.all(np.isfinite(g))


def test_joint_limit_term_minimum_and_barrier():
    centre = (psm.UPPER_LIMITS + psm.LOWER_LIMITS) / 2
    h, g = grasp.joint_limit_cost(centre, lam=3.0)
    assert h == pytest.approx(4 * 6 / 3.0)
    np.testing.assert_allclose(g, 0.0, atol=1e-12)
    # grows without bound toward a limit, +inf at and beyond it
    for frac in (1e-2, 1e-4, 1e-6):
        q = centre.copy()
        q[3] = psm.UPPER_LIMITS[3] - frac
        assert grasp.joint_limit_cost(q)[0] > 1.0 / (24.0 * frac) * 0.5
    q = centre.copy()
    q[1] = psm.LOWER_LIMITS[1]
    h, g = grasp.joint_limit_cost(q)
    assert h == np.inf and np.all(np.isnan(g))


def test_tov_term_matches_the_plant_jacobian(exp1_problem):
    """h_s per sample equals x̂ᵀ(J Jᵀ)⁻¹x̂ with J from the PSM MultibodyPlant at F_e."""
    scene = LoadScenario(scenario_name="exp1").scene
    plant = MultibodyPlant(0.0)
    inst = add_psm(plant, RigidTransform())
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    rcm, gripper = plant.GetFrameByName("rcm", inst), plant.GetFrameByName("gripper", inst)
    z = np.array([0.05, 0.3])
    ev = exp1_problem.evaluate(z)
    stitch = scene.stitch_geometry()
    R_0W = scene.X_W_RCM.inverse().rotation().matrix()
    for k in (0, 17, 33, 50):
        plant.SetPositions(ctx, inst, ev.q[k])
        J = paper_jacobian_from_drake(plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, gripper, np.zeros(3), rcm, rcm))
        V = stitch.grasp_twist(ev.s[k], z)
        xhat = np.concatenate([R_0W @ V[:3], R_0W @ V[3:]])
        xhat /= np.linalg.norm(xhat)
        assert ev.h_s[k] == pytest.approx(xhat @ np.linalg.solve(J @ J.T, xhat), rel=1e-9)
        # closed form along a single joint's twist: x̂ = J e_i / |J e_i| gives 1 / |J e_i|²
        for i in range(6):
            xi = J[:, i] / np.linalg.norm(J[:, i])
            assert xi @ np.linalg.solve(J @ J.T, xi) == pytest.approx(1.0 / (J[:, i] @ J[:, i]), rel=1e-9)


def test_infeasible_grasps_are_reported_not_cheap(exp1_problem, exp3_result):
    ev = exp1_problem.evaluate([0.15, 0.0])  # the paper's experiment-1 grasp
    assert not ev.feasible and ev.cost == np.inf
    assert "joint 4" in ev.reason
    assert np.all(np.isnan(ev.gradient))
    assert exp3_result.cost < 10.0


def test_descent_from_zero_on_experiment_3(exp3_result):
    r = exp3_result
    assert r.status == grasp.CONVERGED
    assert np.all(np.diff(r.history_cost) <= 1e-12)  # H non-increasing
    assert np.all(r.history_z >= Z_LOWER) and np.all(r.history_z <= Z_UPPER)
    np.testing.assert_allclose(r.history_z[0], [0.0, 0.0])
    # first-order optimality in the box: projected gradient ~0; on an active bound the
    # gradient points out of the box
    assert grasp.projected_gradient_norm(r.z_star, r.gradient) < 1e-6
    for i in range(2):
        if r.z_star[i] <= Z_LOWER[i] + 1e-9:
            assert r.gradient[i] >= 0
        elif r.z_star[i] >= Z_UPPER[i] - 1e-9:
            assert r.gradient[i] <= 0
        else:
            assert abs(r.gradient[i]) < 1e-6


def test_drake_solver_and_grid_agree_with_descent(exp3_result):
    scene = LoadScenario(scenario_name="exp3").scene
    z_drake, H_drake, solver, success = grasp.optimize_with_drake(scene, [0.0, 0.0])
    assert success, solver
    np.testing.assert_allclose(z_drake, exp3_result.z_star, atol=2e-3)
    assert H_drake == pytest.approx(exp3_result.cost, rel=1e-6)
    z_grid, H_grid, *_ = grasp.grid_search(scene, n_points=21, alpha_points=31)
    # the best grid point lies in the same basin: within one grid cell of z*
    assert abs(z_grid[0] - exp3_result.z_star[0]) <= 1.0 / 20 + 1e-9
    assert abs(z_grid[1] - exp3_result.z_star[1]) <= np.pi / 30 + 1e-9
    assert H_grid >= exp3_result.cost - 1e-9


@pytest.mark.parametrize("kwargs, match", [
    (dict(num_samples=2), "num_samples"),
    (dict(lam=0.0), "lam"),
])
def test_bad_problem_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        grasp.GraspProblem(LoadScenario(scenario_name="exp1").scene, **kwargs)


def test_bad_grasp_raises(exp1_problem):
    with pytest.raises(ValueError, match="outside its bound"):
        exp1_problem.evaluate([1.5, 0.0])
    with pytest.raises(ValueError, match="finite"):
        exp1_problem.evaluate([np.nan, 0.0])


def test_a_roll_range_wider_than_a_turn_takes_the_cheapest_equivalent():
    """On the dVRK's ±260° roll, a stitch whose joint path leaves the roll's range can run from the
    roll's other 2π-equivalent (the executor starts it there): H is the cost along the cheapest
    equivalent, brute-forced here from the raw path (limits wide enough that nothing is cut) and
    eq. 8 on each shift; its gradient matches central differences on a shifted branch."""
    scene = LoadScenario(scenario_name="exp3_dvrk").resolved_scene()
    dvrk = grasp.GraspProblem(scene, limits=psm.DVRK)
    assert dvrk._roll_turns == (-1, 1)
    assert grasp.GraspProblem(scene, limits=psm.PAPER)._roll_turns == ()  # one turn: the path's own
    wide = grasp.GraspProblem(scene, limits=psm.JointLimits("wide", [-9.0] * 6, [9.0] * 6))
    shifted = 0
    for n in np.linspace(Z_LOWER[0], Z_UPPER[0], 9):
        for a in np.linspace(Z_LOWER[1], Z_UPPER[1], 9):
            raw = wide.evaluate([n, a], gradient=False)
            if not np.all(np.isfinite(raw.q)) or not np.all(np.isfinite(raw.h_s)):
                continue
            costs = {}
            for k in (0, -1, 1):
                q = raw.q.copy()
                q[:, 3] += 2.0 * np.pi * k
                h_j, _ = grasp.joint_limit_cost(q, dvrk.lam, psm.DVRK)
                costs[k] = float(dvrk.weights @ (h_j + raw.h_s)) if np.all(np.isfinite(h_j)) else np.inf
            ev = dvrk.evaluate([n, a], gradient=False)
            assert ev.cost == pytest.approx(min(costs.values()), rel=1e-12), (n, a, costs)
            if np.isfinite(ev.cost):
                assert np.all((ev.q > psm.DVRK.lower) & (ev.q < psm.DVRK.upper))
            if not np.isfinite(costs[0]) and np.isfinite(ev.cost):
                shifted += 1
                z = np.array([n, a])
                z = np.clip(z, Z_LOWER + 1e-4, Z_UPPER - 1e-4)
                _, g = dvrk.cost_and_gradient(z)
                if np.all(np.isfinite(g)):
                    eps = 1e-6
                    fd = [(dvrk.cost(z + eps * e) - dvrk.cost(z - eps * e)) / (2 * eps) for e in np.eye(2)]
                    assert g == pytest.approx(fd, rel=1e-4, abs=1e-6)
    assert shifted >= 3  # grasps infeasible on the path's own roll, feasible a turn away
