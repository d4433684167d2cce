"""Linear algebra on the arms' small arrays (6 and 7 rows), compiled as plain loops.

numba compiles ``A @ x``, ``np.linalg.solve`` and ``np.linalg.lstsq`` on float64 arrays into calls
to BLAS and LAPACK. On 6×7 arrays those calls cost more than the arithmetic, and in the closed loop,
where every 1 ms step runs the plant and a dozen systems between two calls, their large routines
come back to a cold cache each time: on the observer's 7×6 Jᵀ the least-squares solve takes
1.3 µs hot and 13–21 µs with a cold cache here against 5.4–5.9 µs and 35–59 µs through LAPACK's
SVD, and the 7×7 solve and product come out even or ahead (``python benchmarks/compiled.py``,
three runs, each figure including the call from Python). The results agree with BLAS's and LAPACK's to round-off
(tests/kinematics/test_small_linalg.py); the least-squares solution to round-off times the
matrix's conditioning.

Like numba's LAPACK calls, :func:`solve` and :func:`lstsq` raise ``np.linalg.LinAlgError`` on a
non-finite input, so that a caller's fallback to its Python path still sees it; :func:`solve` also
raises on an exactly zero pivot (a matrix singular only up to round-off gives a finite, large
solution, as LAPACK's may) and, unlike LAPACK, on a non-finite result (an overflow does not pass
on as inf). :func:`lstsq` hands a matrix near rank deficiency to LAPACK's SVD (the least-norm
solution). Inputs of any numeric dtype are computed in float64.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def mv(A, x):
    """``A x`` (A m×n, x n)."""
    m, n = A.shape
    y = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        y[i] = s
    return y


@njit(cache=True)
def mtv(A, x):
    """``Aᵀ x`` (A m×n, x m)."""
    m, n = A.shape
    y = np.zeros(n)
    for i in range(m):
        xi = x[i]
        for j in range(n):
            y[j] += A[i, j] * xi
    return y


@njit(cache=True)
def mm(A, B):
    """``A B`` (A m×k, B k×n)."""
    m, k = A.shape
    n = B.shape[1]
    C = np.zeros((m, n))
    for i in range(m):
        for l in range(k):
            a = A[i, l]
            for j in range(n):
                C[i, j] += a * B[l, j]
    return C


@njit(cache=True)
def _finite(A) -> bool:
    for x in A.ravel():
        if not np.isfinite(x):
            return False
    return True


@njit(cache=True)
def solve(A, B):
    """``A X = B`` by LU with partial pivoting (LAPACK's ``getrf``/``getrs``): A n×n, B n×k.
    Raises ``np.linalg.LinAlgError`` on a non-finite input or result, or a zero pivot."""
    if not (_finite(A) and _finite(B)):
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    n = A.shape[0]
    k = B.shape[1]
    LU = A.astype(np.float64)  # (a copy, in floats whatever the input's dtype)
    X = B.astype(np.float64)
    for c in range(n):
        p = c
        big = abs(LU[c, c])
        for i in range(c + 1, n):
            if abs(LU[i, c]) > big:
                big = abs(LU[i, c])
                p = i
        if big == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if p != c:
            for j in range(n):
                t = LU[c, j]
                LU[c, j] = LU[p, j]
                LU[p, j] = t
            for j in range(k):
                t = X[c, j]
                X[c, j] = X[p, j]
                X[p, j] = t
        for i in range(c + 1, n):
            f = LU[i, c] / LU[c, c]
            LU[i, c] = f
            for j in range(c + 1, n):
                LU[i, j] -= f * LU[c, j]
            for j in range(k):
                X[i, j] -= f * X[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(k):
            s = X[c, j]
            for l in range(c + 1, n):
                s -= LU[c, l] * X[l, j]
            X[c, j] = s / LU[c, c]
    if not _finite(X):
        raise np.linalg.LinAlgError("The solution is not finite.")
    return X


@njit(cache=True)
def solve_vector(A, b):
    """``A x = b`` for a vector ``b`` (:func:`solve`; ``b`` may be a strided view)."""
    n = b.shape[0]
    B = np.empty((n, 1))
    for i in range(n):
        B[i, 0] = b[i]
    X = solve(A, B)
    x = np.empty(n)
    for i in range(n):
        x[i] = X[i, 0]
    return x


@njit(cache=True)
def damped_least_squares(J, damping2, x):
    """``Jᵀ (J Jᵀ + λ² I)⁻¹ x`` (J m×n, ``damping2`` = λ²): the damped least-squares map of a task
    vector to joint space."""
    m, n = J.shape
    A = np.empty((m, m))  # (J read element by element: a strided J or x is fine)
    for i in range(m):
        for j in range(m):
            s = 0.0
            for l in range(n):
                s += J[i, l] * J[j, l]
            A[i, j] = s
        A[i, i] += damping2
    return mtv(J, solve_vector(A, x))


#: Beyond a condition number of 1/RANK_RATIO (of the triangular factor, in the 1-norm),
#: :func:`lstsq` leaves the matrix to LAPACK's SVD (the least-norm solution of a system near rank
#: deficiency), where the QR solution would carry the conditioning's error.
RANK_RATIO = 1e-8


@njit(cache=True)
def lstsq(A, b, rcond):
    """The least-squares solution of ``A x = b`` (A m×n, m ≥ n): Householder QR where A is well
    conditioned; where it nears rank deficiency (a condition number beyond 1/:data:`RANK_RATIO` or
    1/``rcond``), NumPy's SVD solution with ``rcond``. Raises ``np.linalg.LinAlgError`` on a
    non-finite input."""
    if not (_finite(A) and _finite(b)):
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    m, n = A.shape
    A64, b64 = A.astype(np.float64), b.astype(np.float64)  # (contiguous float copies, for LAPACK too)
    R, y = A64.copy(), b64.copy()
    w = np.empty(m)
    for c in range(n):
        norm2 = 0.0
        for i in range(c, m):
            norm2 += R[i, c] * R[i, c]
        norm = np.sqrt(norm2)
        if norm == 0.0:
            return np.linalg.lstsq(A64, b64, rcond=rcond)[0]
        alpha = -norm if R[c, c] >= 0.0 else norm
        w[c] = R[c, c] - alpha
        ww = w[c] * w[c]
        for i in range(c + 1, m):
            w[i] = R[i, c]
            ww += w[i] * w[i]
        for j in range(c, n):
            s = 0.0
            for i in range(c, m):
                s += w[i] * R[i, j]
            s = 2.0 * s / ww
            for i in range(c, m):
                R[i, j] -= s * w[i]
        s = 0.0
        for i in range(c, m):
            s += w[i] * y[i]
        s = 2.0 * s / ww
        for i in range(c, m):
            y[i] -= s * w[i]
    for c in range(n):
        if R[c, c] == 0.0:
            return np.linalg.lstsq(A64, b64, rcond=rcond)[0]
    # the condition number of R (= A's, in the 1-norm): R⁻¹ by back substitution, cheap at n = 6
    Rinv = np.zeros((n, n))
    for j in range(n):
        Rinv[j, j] = 1.0 / R[j, j]
        for i in range(j - 1, -1, -1):
            s = 0.0
            for l in range(i + 1, j + 1):
                s += R[i, l] * Rinv[l, j]
            Rinv[i, j] = -s / R[i, i]
    norm_R, norm_Rinv = 0.0, 0.0
    for j in range(n):
        col, col_inv = 0.0, 0.0
        for i in range(j + 1):
            col += abs(R[i, j])
            col_inv += abs(Rinv[i, j])
        norm_R = max(norm_R, col)
        norm_Rinv = max(norm_Rinv, col_inv)
    if norm_R * norm_Rinv * max(RANK_RATIO, rcond) > 1.0:
        return np.linalg.lstsq(A64, b64, rcond=rcond)[0]
    x = np.empty(n)
    for c in range(n - 1, -1, -1):
        s = y[c]
        for j in range(c + 1, n):
            s -= R[c, j] * x[j]
        x[c] = s / R[c, c]
    return x


__all__ = ["RANK_RATIO", "damped_least_squares", "lstsq", "mm", "mtv", "mv", "solve", "solve_vector"]
