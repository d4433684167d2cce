"""The compiled laws' calls hot and with a cold cache, and their linear algebra beside numba's BLAS and LAPACK.

    python benchmarks/compiled.py [--calls N]

In the closed loop every 1 ms step runs the plant and a dozen systems between two calls of a
compiled law, so the law meets a cold cache. This prints, per call, the mean time over
``--calls`` calls (default 500) back to back ("hot") and with 64 MB of memory written between
calls ("cold"), for the MTM's observer update (exp. 3's MTM at a random configuration) and the
PSM's CLIK step — and, on that observer's own arrays (its Jacobian Jᵀ 7×6, its mass matrix M
7×7), for the operations the laws use in :mod:`drake_suture.kinematics.small_linalg`'s loops
beside the same operation through numba's BLAS and LAPACK calls (``@``, ``np.linalg.solve``,
``np.linalg.lstsq``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from drake_suture.diagram import MakeSutureDiagram
from drake_suture.kinematics import psm_compiled, small_linalg
from drake_suture.kinematics.serial_chain import _chain_terms
from drake_suture.scenario import LoadScenario
from drake_suture.systems import impedance_law

RCOND = 2.220446049250313e-16 * 7  # (the observer's: NumPy's rcond=None on a 7×6 matrix)


@njit
def _matvec_blas(A, x):
    return A @ x


@njit
def _solve_lapack(A, b):
    return np.linalg.solve(A, b)


@njit
def _lstsq_lapack(A, b):
    return np.linalg.lstsq(A, b, rcond=RCOND)[0]


@njit
def _lstsq_loops(A, b):
    return small_linalg.lstsq(A, b, RCOND)


def _time(f, args, calls, cold):
    scratch = np.zeros(8_000_000)  # 64 MB: past this machine's L2 (2 MB per core) and L3 (32 MB)
    f(*args)
    total = 0.0
    for _ in range(calls):
        if cold:
            scratch += 1.0
        start = time.perf_counter()
        f(*args)
        total += time.perf_counter() - start
    return total / calls * 1e6


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=500, help="calls per figure (default 500)")
    args = parser.parse_args(argv)
    if args.calls < 1:
        parser.error("--calls must be >= 1")
    rng = np.random.default_rng(0)
    diagram = MakeSutureDiagram(LoadScenario(scenario_name="exp3"))
    observer = diagram.GetSubsystemByName("force_observer")
    chain = observer._chain
    n = observer._nq
    q = rng.uniform(-0.3, 0.3, n)
    v = 0.1 * rng.normal(size=n)
    I = rng.normal(size=n)
    obs_args = (q, v, np.zeros(n), I, observer._B, observer._gain, observer._period, chain.parameters)
    X, J, Jdv, M, Cv, tau_g = np.empty((4, 4)), np.empty((6, n)), np.empty(6), np.empty((n, n)), np.empty(n), \
        np.empty(n)
    _chain_terms(q, v, chain.parameters, True, X, J, Jdv, M, Cv, tau_g)
    JT, r = np.ascontiguousarray(J.T), rng.normal(size=n)
    rows = [("observer update", impedance_law.observer_step, obs_args),
            ("  M v: loops", small_linalg.mv, (M, v)), ("  M v: BLAS", _matvec_blas, (M, v)),
            ("  M x = r: LU loops", small_linalg.solve_vector, (M, r)), ("  M x = r: LAPACK", _solve_lapack, (M, r)),
            ("  least squares Jᵀ w = r: QR loops", _lstsq_loops, (JT, r)),
            ("  least squares Jᵀ w = r: LAPACK SVD", _lstsq_lapack, (JT, r))]
    print(f"{'':44s}{'hot':>9s}{'cold':>9s}  (us per call, mean of {args.calls})")
    for name, f, f_args in rows:
        print(f"{name:44s}{_time(f, f_args, args.calls, False):9.2f}{_time(f, f_args, args.calls, True):9.2f}")
    q6 = np.array([0.1, -0.2, 0.12, 0.3, -0.1, 0.2])
    frames = psm_compiled.chain(q6, psm_compiled.DH_ROWS)
    tip = np.asarray(frames[6], dtype=float).copy()
    clik = (q6 + 0.01, tip, np.zeros(6), 0.001, 100.0, 1e-8, np.full(6, -2.0), np.full(6, 2.0), psm_compiled.DH_ROWS)
    print(f"{'stitch CLIK step':44s}{_time(psm_compiled.clik_step, clik, args.calls, False):9.2f}"
          f"{_time(psm_compiled.clik_step, clik, args.calls, True):9.2f}")


if __name__ == "__main__":
    main()
