"""Benchmark: consensus-estimator RK4 steps per second, sparse radius graph vs dense Laplacian.

Agents uniform in a square of side sqrt(n/2) with radius 1.5 (mean degree ~14), all
5 moments at once (x is (n, 5)).  One "step" is one classical RK4 step (4 right-hand
side evaluations).  Estimators: dynamic consensus (13), PI (17), ramp-tracking (14)
solved centrally (sparse LU of I+L, factorised once and cached) and decentrally
(10 warm-started Jacobi rounds per evaluation).  Baseline, timed in the same run: the
same code with a dense ndarray Laplacian (and a cached dense LU for (14)).  The dense
LU at n = 10,000 (~3e11 flops) is timed once and reported separately.

Run: ``python sims/bench/bench_consensus.py [--sizes 1000 10000]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.linalg as sla

from hyswarm import consensus as cs
from hyswarm import graphs


class DenseRampSolver:
    """Baseline for (14): dense LU of I + L (cached), dense Laplacian products."""

    def __init__(self, Ld: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.lu = sla.lu_factor(np.eye(Ld.shape[0]) + Ld)
        self.factor_s = time.perf_counter() - t0

    def accel(self, x, xd, L, zdd, *, alpha):
        return sla.lu_solve(self.lu, cs.ramp_rhs_b(x, xd, L, zdd, alpha=alpha))


def rk4(rhs, y, dt):
    k1 = rhs(y)
    k2 = rhs(y + dt / 2 * k1)
    k3 = rhs(y + dt / 2 * k2)
    k4 = rhs(y + dt * k3)
    return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def steps_per_s(rhs, y0, min_time: float, max_steps: int) -> float:
    y = y0.copy()
    rk4(rhs, y, 1e-3)  # warm-up
    k, t0 = 0, time.perf_counter()
    while k < max_steps:
        y = rk4(rhs, y, 1e-3)
        k += 1
        if time.perf_counter() - t0 > min_time:
            break
    return k / (time.perf_counter() - t0)


def make_rhs(kind: str, L, solver, zd, zdd, z):
    if kind == "dynamic (13)":
        return lambda y: cs.dynamic_rhs(y, L, zd)
    if kind == "pi (17)":
        return lambda y: cs.pi_rhs(y, L, z, gamma=0.1)
    if kind == "ramp (14) central":
        return lambda y: np.stack([y[1], solver.accel(y[0], y[1], L, zdd, alpha=1.0)])
    warm = [None]

    def rhs(y):
        acc, _ = cs.ramp_accel_jacobi(y[0], y[1], L, zdd, alpha=1.0, rounds=10, xddot0=warm[0])
        warm[0] = acc
        return np.stack([y[1], acc])

    return rhs


KINDS = ("dynamic (13)", "pi (17)", "ramp (14) central", "ramp (14) jacobi x10")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000])
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds timed per case")
    args = ap.parse_args(argv)
    print("RK4 steps/s, x of shape (n, 5); sparse csr Laplacian vs dense ndarray baseline")
    print(f"{'n':>7} {'edges':>7} {'estimator':<22} {'sparse/s':>10} {'dense/s':>10} {'ratio':>8}")
    for n in args.sizes:
        rng = np.random.default_rng(n)
        p = rng.uniform(0, np.sqrt(n / 2.0), (n, 2))
        e = graphs.radius_edges(p, 1.5)
        Ls = graphs.laplacian(e, n=n)
        Ld = Ls.toarray()
        z, zd, zdd = rng.standard_normal((3, n, 5))
        s_sparse = cs.RampSolver(Ls)
        t0 = time.perf_counter()
        cs.RampSolver(Ls)
        sparse_factor = time.perf_counter() - t0
        s_dense = DenseRampSolver(Ld)
        for kind in KINDS:
            y0 = z.copy() if "ramp" not in kind else np.stack([z, zd])
            r_s = steps_per_s(make_rhs(kind, Ls, s_sparse, zd, zdd, z), y0, args.min_time, 10**6)
            r_d = steps_per_s(make_rhs(kind, Ld, s_dense, zd, zdd, z), y0, args.min_time, 10**6)
            print(f"{n:>7} {e.shape[0]:>7} {kind:<22} {r_s:>10.1f} {r_d:>10.2f} {r_s / r_d:>8.1f}")
        print(
            f"{n:>7} {'':>7} {'LU of I+L (once)':<22} {sparse_factor:>9.4f}s {s_dense.factor_s:>9.3f}s "
            f"{s_dense.factor_s / sparse_factor:>8.1f}"
        )


if __name__ == "__main__":
    main()
