"""Property tests (hypothesis) of the public math: PSM FK/IK round trips and Jacobian,
the grasp transform and its Jacobian, the joint-limit term and the grasp cost H(z) —
over generated inputs including values at and near the joint limits, rolls beyond ±π,
tool tips near the RCM and grasps on the corners of the eq. 12 box."""

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from drake_suture.kinematics import grasp, psm
from drake_suture.kinematics.needle import ALPHA_MAX, ALPHA_MIN, N_STAR, grasp_jacobian, grasp_transform
from drake_suture.scenario import LoadScenario
from drake_suture.kinematics.spatial import pose_error

# Bounded and reproducible: a fixed example sequence (CI), no example database on disk.
BASE = settings(deadline=None, derandomize=True, database=None, max_examples=100,
                suppress_health_check=[HealthCheck.too_slow])

LO, HI = psm.LOWER_LIMITS, psm.UPPER_LIMITS
SPAN = HI - LO
A6 = psm.DH_A[5]  # wrist-pitch point to tool tip (along x5) [m]
Q3_WRIST_AT_RCM = -psm.INSERTION_TO_WRIST  # q3 that puts the wrist-pitch point on the RCM


def edge_values(lo: float, hi: float) -> list:
    """Boundary values of [lo, hi]: the ends, one ulp inside, a hair and 0.1 % inside, the centre."""
    span = hi - lo
    return [lo, hi, np.nextafter(lo, hi), np.nextafter(hi, lo), lo + 1e-9 * span, hi - 1e-9 * span,
            lo + 1e-3 * span, hi - 1e-3 * span, 0.5 * (lo + hi)]


def interval(lo: float, hi: float, open_: bool = False):
    """Floats in [lo, hi] (or (lo, hi)), with the boundary values mixed in."""
    edges = edge_values(lo, hi)
    if open_:
        edges = [e for e in edges if lo < e < hi]
    return st.one_of(st.sampled_from(edges), st.floats(lo, hi, exclude_min=open_, exclude_max=open_))


ROLLS = st.one_of(  # joint 4 beyond ±π: the IK must not wrap it
    st.sampled_from([np.pi, -np.pi, np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), 2 * np.pi, -2 * np.pi,
                     3 * np.pi, -3 * np.pi, np.pi + 1e-9, -np.pi - 1e-9]),
    st.floats(-3 * np.pi, 3 * np.pi))


@st.composite
def configurations(draw, roll=ROLLS):
    """PSM configurations inside Table II (limits included), joint 4 from ``roll``."""
    q = np.array([draw(interval(LO[i], HI[i])) for i in range(6)])
    q[3] = draw(roll)
    return q


def wrapped(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# --- forward / inverse kinematics ---------------------------------------------------------

@settings(BASE, max_examples=200)
@given(configurations())
def test_ik_inverts_fk_at_and_near_the_limits_and_beyond_pi(q):
    X = psm.forward_kinematics(q)
    q_ik = psm.inverse_kinematics(X, q_near=q)
    # The pose always round-trips.
    np.testing.assert_allclose(psm.forward_kinematics(q_ik), X, atol=1e-12)
    c2 = abs(np.cos(q[1]))
    if c2 >= 1e-7 or c2 < psm.POLE_TOLERANCE:
        # Off the outer-pitch singularity, and on it (q2 = ±90° to rounding, its Table II
        # limits: the shaft along the yaw axis, where the pose leaves q1 undetermined and
        # the IK takes q_near's), the IK returns q itself. Regression: before q_near's q1
        # was used there, q = [-60°, 90°, 0.05, 180°, -90°, -90°] came back as
        # [120°, 62.1°, 0.0545, 180°, -117.9°, 90°] (q1 from atan2 of rounding noise).
        np.testing.assert_allclose(q_ik, q, rtol=0, atol=1e-8)
    else:
        event("near the outer-pitch singularity")
        # 1e-12 <= |cos q2| < 1e-7: q1 comes from atan2 of components ~|cos q2| carrying
        # rounding errors ~1e-16, so q1 (and q4 with it) is off by up to ~1e-4 rad while the
        # pose still round-trips (asserted above).
        assert psm.inverse_kinematics_with_status(X, q_near=q).reachable[0]


@settings(BASE, max_examples=50)
@given(st.lists(configurations(), min_size=2, max_size=6))
def test_batched_ik_equals_one_pose_at_a_time(qs):
    q = np.array(qs)
    X = psm.forward_kinematics(q)
    batch = psm.inverse_kinematics(X, q_near=q)
    single = np.array([psm.inverse_kinematics(X[k], q_near=q[k]) for k in range(len(q))])
    c2 = np.abs(np.cos(q[:, 1]))
    regular = (c2 >= 1e-7) | (c2 < psm.POLE_TOLERANCE)
    np.testing.assert_allclose(batch[regular], single[regular], rtol=0, atol=1e-12)
    # Next to the outer-pitch singularity (see above) the two code paths may return
    # different solutions of the same pose.
    if not regular.all():
        np.testing.assert_allclose(psm.forward_kinematics(batch[~regular]), X[~regular], atol=1e-12)


@st.composite
def near_rcm(draw):
    """Small-q3 configurations (beyond Table II's 5 cm) whose tool tip is ρ from the RCM.

    The tip is ``p = d_w u + a6 x5`` (wrist-pitch point at ``d_w = q3 − 0.0156`` along
    the shaft ``u``, then ``a6`` along ``x5``), so ``|p|² = d_w² + a6² + 2 d_w a6 cos q5``:
    ρ and ``d_w = a6 + t ρ`` (|t| ≤ 1) fix q5. The RCM's distance from the jaw (yaw)
    axis is ``|d_w cos q5 + a6|``.
    """
    rho = draw(st.one_of(st.sampled_from([0.0, 1e-4, 0.999e-3, 1.0e-3 * (1 + 1e-9), 1.001e-3, 6e-3]),
                         st.floats(0.0, 6e-3)))
    t = draw(st.one_of(st.sampled_from([-1.0, 1.0, 0.0]), st.floats(-1.0, 1.0)))
    d_w = A6 + t * rho
    cos5 = np.clip((rho**2 - d_w**2 - A6**2) / (2 * d_w * A6), -1.0, 1.0)
    q = draw(configurations(roll=st.floats(-3 * np.pi, 3 * np.pi)))
    q[1] = draw(interval(LO[1] + 1e-3, HI[1] - 1e-3))  # away from the outer-pitch singularity
    q[2] = Q3_WRIST_AT_RCM + d_w
    q[4] = draw(st.sampled_from([1.0, -1.0])) * np.arccos(cos5)
    return q


@settings(BASE, max_examples=200)
@given(near_rcm())
def test_ik_near_the_rcm_round_trips_or_raises_the_documented_error(q):
    X = psm.forward_kinematics(q)
    p = X[:3, 3]
    z6 = (X[:3, :3] @ psm.R_6T.T)[:, 2]
    axis_distance = np.linalg.norm(p - (p @ z6) * z6)
    if np.linalg.norm(p) < psm.MIN_TIP_DISTANCE_FROM_RCM:
        event("tip within 1 mm")
        with pytest.raises(psm.InverseKinematicsError, match="tool tip within 1 mm of the RCM"):
            psm.inverse_kinematics(X, q_near=q)
    elif axis_distance < psm.WRIST_DEGENERACY_TOLERANCE:
        event("jaw axis through the RCM")
        with pytest.raises(psm.InverseKinematicsError, match="jaw \\(yaw\\) axis passes through the RCM"):
            psm.inverse_kinematics(X, q_near=q)
    else:
        event("tip 1-6 mm from the RCM: round trip")
        q_ik = psm.inverse_kinematics(X, q_near=q)
        np.testing.assert_allclose(psm.forward_kinematics(q_ik), X, atol=1e-12)
        np.testing.assert_allclose(q_ik[:4], q[:4], rtol=0, atol=1e-8)
        np.testing.assert_allclose(wrapped(q_ik[4:] - q[4:]), 0.0, atol=1e-8)  # q5, q6 come back in [-π, π)


@settings(BASE, max_examples=100)
@given(q=configurations(), d_w=st.one_of(st.just(0.012), st.floats(0.012, 0.3)), side=st.sampled_from([1.0, -1.0]),
       offset=st.one_of(st.just(0.0), st.floats(1e-5, 1e-3), st.floats(-1e-3, -1e-5)))
def test_ik_with_the_jaw_axis_through_or_near_the_rcm(q, d_w, side, offset):
    """cos q5 = −a6/d_w puts the RCM on the jaw (yaw) axis (|q5| > 90°, beyond Table II):
    the IK refuses it; ``offset`` [m] off that axis, it round-trips. (d_w >= 12 mm keeps
    the tip >= 6 mm from the RCM; closer tips: the near-RCM test above.)"""
    q = q.copy()
    q[1] = np.clip(q[1], LO[1] + 1e-3, HI[1] - 1e-3)
    q[2] = Q3_WRIST_AT_RCM + d_w
    q[4] = side * np.arccos((offset - A6) / d_w)  # RCM-to-jaw-axis distance |d_w cos q5 + a6| = |offset|
    X = psm.forward_kinematics(q)
    if offset == 0.0:
        with pytest.raises(psm.InverseKinematicsError, match="passes through the RCM"):
            psm.inverse_kinematics(X, q_near=q)
        sol = psm.inverse_kinematics_with_status(np.stack([X, psm.forward_kinematics(q + [0, 0, 0, 0, 0.5, 0])]))
        assert list(sol.reachable) == [False, True] and "passes through the RCM" in sol.reason[0]
    else:
        q_ik = psm.inverse_kinematics(X, q_near=q)
        np.testing.assert_allclose(q_ik[:4], q[:4], rtol=0, atol=1e-8)
        np.testing.assert_allclose(wrapped(q_ik[4:] - q[4:]), 0.0, atol=1e-8)


@settings(BASE, max_examples=50)
@given(q=configurations(), direction=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       distance=st.floats(0.0, 0.999e-3))
def test_ik_refuses_any_tool_tip_within_1_mm_of_the_rcm(q, direction, distance):
    u = np.asarray(direction)
    X = psm.forward_kinematics(q)
    X[:3, 3] = distance * u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-6 else 0.0
    with pytest.raises(psm.InverseKinematicsError, match="within 1 mm of the RCM"):
        psm.inverse_kinematics(X)


def fd_jacobian(fk, q, h=1e-6):
    """Central differences ``[Δp; log(ΔR)] / 2h`` of the pose ``fk(q)`` per joint."""
    return np.column_stack([pose_error(fk(q + h * e), fk(q - h * e)) / (2 * h) for e in np.eye(6)])


@settings(BASE, max_examples=100)
@given(st.one_of(configurations(), near_rcm()))
def test_jacobian_matches_central_differences_of_fk(q):
    np.testing.assert_allclose(psm.jacobian(q), fd_jacobian(psm.forward_kinematics, q), rtol=0, atol=1e-8)


@settings(BASE, max_examples=50)
@given(configurations(), st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3))
def test_jacobian_of_a_tool_frame_matches_central_differences(q, p_TF):
    X_TF = np.eye(4)
    X_TF[:3, 3] = p_TF
    J_fd = fd_jacobian(lambda x: psm.forward_kinematics(x) @ X_TF, q)
    np.testing.assert_allclose(psm.jacobian_of_frame(q, p_TF), J_fd, rtol=0, atol=1e-8)


# --- the grasp manifold (eqs. 5–6) --------------------------------------------------------

N_VALUES = interval(0.0, N_STAR)
ALPHA_VALUES = interval(ALPHA_MIN, ALPHA_MAX)
GRASPS = st.tuples(N_VALUES, ALPHA_VALUES).map(np.array)  # corners and edges included
RADII = st.one_of(st.sampled_from([1e-4, 1.0, 0.110004545]), st.floats(1e-4, 1.0))


@settings(BASE, max_examples=200)
@given(GRASPS, RADII)
def test_grasp_transform_is_a_rigid_transform_on_the_needle(z, r):
    X = grasp_transform(z, r)
    R, p = X[:3, :3], X[:3, 3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(X[3], [0.0, 0.0, 0.0, 1.0])
    # F_g sits on the wire (the half circle of radius r in the y–z plane)...
    assert p[0] == 0.0 and np.linalg.norm(p) == pytest.approx(r, rel=1e-12)
    # ...with y_g along the needle tangent dp/dn (eq. 5).
    tangent = np.pi * r * np.array([0.0, np.sin(np.pi * z[0]), -np.cos(np.pi * z[0])])
    np.testing.assert_allclose(R[:, 1], tangent / (np.pi * r), atol=1e-12)


@settings(BASE, max_examples=50)
@given(st.one_of(st.tuples(st.floats(-2.0, -1e-9), ALPHA_VALUES), st.tuples(st.floats(1.0 + 1e-9, 3.0), ALPHA_VALUES),
                 st.tuples(N_VALUES, st.floats(ALPHA_MAX + 1e-9, 4.0)), st.tuples(N_VALUES, st.floats(-4.0, ALPHA_MIN - 1e-9))))
def test_grasp_outside_the_box_is_refused_naming_the_coordinate(z):
    label = "n" if not 0.0 <= z[0] <= N_STAR else "alpha"
    with pytest.raises(ValueError, match=f"z: {label} = .* is outside its bound"):
        grasp_transform(np.array(z), 0.1)


def derivative_in_box(g, x, lo, hi, h):
    """dg/dt at t = 0 of ``g(t)`` (g(0) = 0) defined for ``x + t`` in [lo, hi]: central
    difference inside, second-order one-sided difference at a bound."""
    if lo <= x - h and x + h <= hi:
        return (g(h) - g(-h)) / (2 * h)
    s = 1.0 if x + 2 * h <= hi else -1.0
    return (4 * g(s * h) - g(2 * s * h)) / (2 * s * h)


@settings(BASE, max_examples=200)
@given(GRASPS, RADII)
def test_grasp_jacobian_matches_finite_differences(z, r):
    X0 = grasp_transform(z, r)
    bounds = [(0.0, N_STAR), (ALPHA_MIN, ALPHA_MAX)]
    J_fd = np.column_stack([
        derivative_in_box(lambda t, k=k: pose_error(grasp_transform(z + t * np.eye(2)[k], r), X0),
                          z[k], *bounds[k], 1e-6)
        for k in range(2)])
    # J_g's angular rows are the rotation rate expressed in N; pose_error's log(R R0ᵀ) too.
    np.testing.assert_allclose(grasp_jacobian(z, r), J_fd, rtol=0, atol=1e-8)


# --- the joint-limit term (eq. 8) -----------------------------------------------------------

LAMBDAS = st.one_of(st.sampled_from([grasp.DEFAULT_LAMBDA, 1.0]), st.floats(1e-3, 1e3))


@st.composite
def strictly_inside(draw):
    return np.array([draw(interval(LO[i], HI[i], open_=True)) for i in range(6)])


@settings(BASE, max_examples=200)
@given(strictly_inside(), LAMBDAS)
def test_joint_limit_term_is_at_least_its_minimum_inside_the_limits(q, lam):
    h, g = grasp.joint_limit_cost(q, lam)
    assert np.isfinite(h) and np.all(np.isfinite(g))
    assert h >= 4 * 6 / lam * (1 - 1e-12)  # (a + b)² >= 4ab per joint; equality only at the centre


@settings(BASE, max_examples=50)
@given(LAMBDAS)
def test_joint_limit_term_equals_its_minimum_at_the_centre(lam):
    h, g = grasp.joint_limit_cost(0.5 * (LO + HI), lam)
    assert h == pytest.approx(4 * 6 / lam, rel=1e-12)
    np.testing.assert_allclose(g, 0.0, atol=1e-9 / lam)


@settings(BASE, max_examples=100)
@given(q=strictly_inside(), joint=st.integers(0, 5), upper=st.booleans(),
       beyond=st.one_of(st.sampled_from([0.0, 1e-300, 5e-324, 1e300]), st.floats(0.0, 10.0)), lam=LAMBDAS)
def test_joint_limit_term_is_infinite_at_and_beyond_a_limit(q, joint, upper, beyond, lam):
    q_bad = q.copy()
    q_bad[joint] = HI[joint] + beyond if upper else LO[joint] - beyond
    h, g = grasp.joint_limit_cost(q_bad, lam)
    assert h == np.inf and np.all(np.isnan(g))  # documented: (+inf, nan), never a low cost
    # In a batch, only that row is infeasible.
    hb, gb = grasp.joint_limit_cost(np.stack([q, q_bad]), lam)
    assert np.isfinite(hb[0]) and hb[0] == pytest.approx(grasp.joint_limit_cost(q, lam)[0], rel=1e-15)
    assert hb[1] == np.inf and np.all(np.isfinite(gb[0])) and np.all(np.isnan(gb[1]))


@settings(BASE, max_examples=100)
@given(st.lists(interval(0.0, 1.0, open_=True), min_size=6, max_size=6), LAMBDAS)
def test_joint_limit_gradient_matches_central_differences(frac, lam):
    q = LO + SPAN * (1e-3 + (1 - 2e-3) * np.asarray(frac))  # at least 0.1 % of the range from a limit
    _, g = grasp.joint_limit_cost(q, lam)
    h = 1e-7 * SPAN
    g_fd = np.array([(grasp.joint_limit_cost(q + h[i] * e, lam)[0] - grasp.joint_limit_cost(q - h[i] * e, lam)[0])
                     / (2 * h[i]) for i, e in enumerate(np.eye(6))])
    np.testing.assert_allclose(g, g_fd, rtol=1e-4, atol=1e-6)


# --- the grasp cost H(z) (eqs. 8–17) --------------------------------------------------------

@functools.lru_cache(maxsize=None)
def problem(k: int) -> grasp.GraspProblem:
    return grasp.GraspProblem(LoadScenario(scenario_name=f"exp{k}").scene)


def finite_difference_gradient(P: grasp.GraspProblem, z: np.ndarray, eps: float):
    """Central differences of H (one-sided at the box's bounds); None where a point used
    is infeasible (z is within eps of an infeasible region: no derivative to compare)."""
    bounds = [(0.0, N_STAR), (ALPHA_MIN, ALPHA_MAX)]
    H0 = P.cost(z)
    out = []
    for k in range(2):
        e = np.eye(2)[k]
        values = {}

        def g(t):
            if t not in values:
                values[t] = P.cost(z + t * e) - H0
            return values[t]

        d = derivative_in_box(g, z[k], *bounds[k], eps)
        if not np.isfinite(d):
            return None
        out.append(d)
    return np.array(out)


# The feasible grasps of the three scenes lie in n <= 0.125, alpha >= -0.71 (10 % of the box
# for experiments 1 and 3, 4.5 % for experiment 2): half the examples are drawn there.
FEASIBLE_BAND = st.tuples(interval(0.0, 0.15), interval(-0.8, ALPHA_MAX)).map(np.array)


@settings(BASE, max_examples=200)
@given(k=st.sampled_from([1, 2, 3]), z=st.one_of(GRASPS, FEASIBLE_BAND))
def test_grasp_cost_is_infinite_or_finite_with_the_true_gradient(k, z):
    P = problem(k)
    ev = P.evaluate(z)
    assert not np.isnan(ev.cost)
    assert P.cost(z) == ev.cost
    if not ev.feasible:
        event("infeasible grasp")
        assert ev.cost == np.inf and ev.reason and np.all(np.isnan(ev.gradient))
        return
    assert np.isfinite(ev.cost) and ev.reason == "" and np.all(np.isfinite(ev.gradient))
    # never below its minimum: h_s >= 0 and h_j >= 4·6/λ at every sample (weights sum to 1)
    assert ev.cost >= P.weights @ ev.h_j * (1 - 1e-12) >= 4 * 6 / P.lam * (1 - 1e-12)
    assert np.all(ev.h_s > 0)
    g_fd = finite_difference_gradient(P, z, 1e-6)
    if g_fd is None:
        event("feasible, within eps of an infeasible point: no difference quotient")
        return
    event("feasible: gradient compared")
    ok = np.abs(ev.gradient - g_fd) <= 1e-4 * np.abs(g_fd) + 1e-6
    assert ok.all(), (k, z.tolist(), ev.gradient.tolist(), g_fd.tolist())
