"""The compiled small-array linear algebra against NumPy's BLAS and LAPACK (the independent truth)."""

import numpy as np
import pytest

from drake_suture.kinematics import small_linalg as sl


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.mark.parametrize("m,n", [(3, 3), (6, 7), (7, 6), (6, 1)])
def test_products_equal_numpys(rng, m, n):
    A, x, y, B = rng.normal(size=(m, n)), rng.normal(size=n), rng.normal(size=m), rng.normal(size=(n, 4))
    np.testing.assert_allclose(sl.mv(A, x), A @ x, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(sl.mtv(A, y), A.T @ y, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(sl.mm(A, B), A @ B, rtol=1e-14, atol=1e-14)
    # slices of a larger array (rows, as the laws pass them)
    big = rng.normal(size=(2 * m, n))
    np.testing.assert_allclose(sl.mv(big[m:], x), big[m:] @ x, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("n", [1, 6, 7])
def test_solve_equals_lapack_and_satisfies_the_system(rng, n):
    A = rng.normal(size=(n, n)) + n * np.eye(n)
    B, b = rng.normal(size=(n, 3)), rng.normal(size=n)
    X = sl.solve(A, B)
    np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(A @ X, B, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sl.solve_vector(A, b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-13)


def test_solve_pivots_a_zero_leading_entry():
    A = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]])
    b = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(sl.solve_vector(A, b), np.linalg.solve(A, b), rtol=1e-14)


def test_solve_takes_strided_vectors_and_integer_arrays_as_floats(rng):
    A = rng.normal(size=(6, 6)) + 6 * np.eye(6)
    big = rng.normal(size=12)
    np.testing.assert_allclose(sl.solve_vector(A, big[::2]), np.linalg.solve(A, big[::2]), rtol=1e-12)
    x = sl.solve_vector(A, big[::2])
    np.testing.assert_allclose(sl.solve_vector(A, sl.solve_vector(A, x)), np.linalg.solve(A, np.linalg.solve(A, x)),
                               rtol=1e-11)
    Ai, bi = np.array([[2, 1], [1, 3]]), np.array([1, 2])
    np.testing.assert_allclose(sl.solve_vector(Ai, bi), [0.2, 0.6], rtol=1e-15)
    np.testing.assert_allclose(sl.lstsq(np.array([[1, 0], [0, 2], [0, 0]]), np.array([1, 1, 5]), 1e-15), [1.0, 0.5])
    J = rng.normal(size=(6, 14))
    np.testing.assert_allclose(sl.damped_least_squares(J[:, ::2], 1e-3, big[::2]),
                               J[:, ::2].T @ np.linalg.solve(J[:, ::2] @ J[:, ::2].T + 1e-3 * np.eye(6), big[::2]),
                               rtol=1e-11)


def test_solve_raises_on_non_finite_values_and_a_zero_pivot():
    A, b = np.eye(3), np.ones(3)
    with pytest.raises(np.linalg.LinAlgError):
        sl.solve_vector(np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones(2))  # singular
    bad = A.copy()
    bad[1, 1] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        sl.solve_vector(bad, b)
    with pytest.raises(np.linalg.LinAlgError):
        sl.solve_vector(A, np.array([1.0, np.inf, 0.0]))
    with pytest.raises(np.linalg.LinAlgError):  # a result beyond the floats (LAPACK would pass on the inf)
        sl.solve_vector(1e-300 * np.eye(2), np.array([1e300, 1.0]))


def test_damped_least_squares_equals_its_formula(rng):
    J, x = rng.normal(size=(6, 7)), rng.normal(size=6)
    for damping2 in (0.0, 1e-8, 0.1):
        expected = J.T @ np.linalg.solve(J @ J.T + damping2 * np.eye(6), x)
        np.testing.assert_allclose(sl.damped_least_squares(J, damping2, x), expected, rtol=1e-11, atol=1e-12)


def test_lstsq_equals_lapack_on_full_rank_and_rank_deficient_systems(rng):
    rcond = np.finfo(float).eps * 7
    A, b = rng.normal(size=(7, 6)), rng.normal(size=7)
    np.testing.assert_allclose(sl.lstsq(A, b, rcond), np.linalg.lstsq(A, b, rcond=None)[0], rtol=1e-11, atol=1e-12)
    # rank 5 (a column repeated): the least-norm solution, as the SVD gives it
    D = A.copy()
    D[:, 5] = D[:, 4]
    np.testing.assert_allclose(sl.lstsq(D, b, rcond), np.linalg.lstsq(D, b, rcond=None)[0], rtol=1e-9, atol=1e-10)
    # a zero column
    Z = A.copy()
    Z[:, 2] = 0.0
    np.testing.assert_allclose(sl.lstsq(Z, b, rcond), np.linalg.lstsq(Z, b, rcond=None)[0], rtol=1e-9, atol=1e-10)
    # ill-conditioned with a well-spread diagonal of R (columns of very different scales): the SVD's
    # least-norm solution, not the QR's
    I = np.eye(7, 6)
    I[0, 1] = -1e8
    np.testing.assert_allclose(sl.lstsq(I, b, rcond), np.linalg.lstsq(I, b, rcond=None)[0], rtol=1e-9, atol=1e-10)
    with pytest.raises(np.linalg.LinAlgError):
        sl.lstsq(A, np.r_[b[:6], np.nan], rcond)
