"""Benchmark: lambda2 certificates — direct SDP vs disagreement-subspace SDP vs structured path.

Run: ``python sims/bench/bench_certificates.py [--quick | --rigorous-only]`` (``--quick`` for CI: n = 60 and
1,000 only; the n = 100 SDPs alone take minutes, which is the point being measured).  Prints wall times and ratios,
all timed in the same run:

* n = 60, 100 (random connected radius graphs): the direct SDP
  ``L - t(I - 11^T/n) >> 0`` (no strictly feasible point), the disagreement-subspace SDP
  ``Q^T L Q - t I >> 0``, and the structured inertia path; for each, the solver status,
  iterations, accuracy ``|t - lambda2|`` against dense ``eigvalsh`` and the numpy re-check
  margin (which for the direct form is 0 up to round-off: it can never certify).
* n = 1,000 and 10,000 (sparse radius graphs): the structured path only, against the
  baselines "dense eigvalsh" (n = 1,000) and "iterative lambda2 estimate" (both sizes).

BLAS is pinned to one thread (the benchmark machine is shared; multi-threaded OpenBLAS
under contention was measured 100x slower on a 400x400 eigvalsh).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hyswarm.certificates.spectral import (  # noqa: E402
    certify_lambda2,
    lambda2_check,
    lambda2_sdp_direct,
    lambda2_sdp_subspace,
)
from hyswarm.graphs import is_connected, lambda2, laplacian, radius_edges  # noqa: E402


def radius_laplacian(n: int, seed: int, degree: float = 12.0):  # noqa: ANN201
    """Uniform points in a square of area n; radius giving mean degree ~``degree``; connected."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, np.sqrt(n), size=(n, 2))
    r = np.sqrt(degree / np.pi)
    while True:
        lap = laplacian(radius_edges(p, r), n=n)
        if is_connected(lap):
            return lap, r
        r *= 1.1


def timed(fn, *args, **kw):  # noqa: ANN001, ANN201
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="skip the n = 100 SDPs (minutes) and n = 10,000"
    )
    ap.add_argument(
        "--rigorous-only", action="store_true", help="only the rigorous lambda2 check timings"
    )
    args = ap.parse_args()

    print("== lambda2 certificate: SDP forms vs structured path (same graphs) ==")
    print(
        f"{'n':>6} {'form':<10} {'status':<20} {'iters':>5} {'time_s':>8} "
        f"{'|t-l2|':>9} {'recheck':>10} {'verdict':<12}"
    )
    for n in (60,) if args.quick else (60, 100):
        lap, _ = radius_laplacian(n, seed=n)
        l2 = float(np.linalg.eigvalsh(lap.toarray())[1])
        direct, td = timed(lambda2_sdp_direct, lap)
        sub, ts = timed(lambda2_sdp_subspace, lap)
        cert, tc = timed(certify_lambda2, lap)
        for name, res, t in (("direct", direct, td), ("subspace", sub, ts)):
            if res.t is None:
                verdict = "inconclusive"
            else:
                # the verdict rule: the re-check at the SDP value less 1e-6 relative must be > 0
                tt = res.t * (1 - 1e-6)
                if name == "subspace":
                    rc = l2 - tt  # = lambda_min(Q^T L Q) - tt (Q orthonormal)
                else:
                    rc = res.margin if res.margin is not None else float("nan")
                verdict = "pass" if res.info.ok and rc > 1e-9 else "inconclusive"
            err = float("nan") if res.error is None else res.error
            mg = float("nan") if res.margin is None else res.margin
            print(
                f"{n:>6} {name:<10} {res.info.status:<20} {res.info.iterations or 0:>5} "
                f"{t:>8.3f} {err:>9.2e} {mg:>10.2e} {verdict:<12}"
            )
        print(
            f"{n:>6} {'structured':<10} {'(no solver)':<20} {'-':>5} {tc:>8.3f} "
            f"{abs(cert.t - l2):>9.2e} {cert.inertia.residual_bound:>10.2e} {cert.status:<12}"
        )
        print(
            f"{'':>6} ratios: direct/structured = {td / tc:.1f}x, "
            f"subspace/structured = {ts / tc:.1f}x, direct/subspace = {td / ts:.2f}x"
        )

    print()
    print("== structured path on sparse radius graphs ==")
    print(
        f"{'n':>6} {'edges':>8} {'estimate_s':>10} {'cert_s':>8} {'factor_s':>8} "
        f"{'fill':>9} {'resid_bnd':>9} {'status':<8} {'baseline':<22} {'ratio':>7}"
    )
    sizes = (1000,) if args.quick else (1000, 10000)
    for n in sizes:
        lap, _ = radius_laplacian(n, seed=7)
        _, te = timed(lambda2, lap)
        cert, tc = timed(certify_lambda2, lap)
        if n <= 2000:
            _, tb = timed(np.linalg.eigvalsh, lap.toarray())
            base = "dense eigvalsh"
        else:
            tb, base = te, "iterative lambda2 est."
        print(
            f"{n:>6} {(lap.nnz - n) // 2:>8} {te:>10.3f} {tc:>8.3f} "
            f"{cert.inertia.seconds:>8.3f} {cert.inertia.fill:>9} "
            f"{cert.inertia.residual_bound:>9.1e} {cert.status:<8} {base:<22} {tc / tb:>6.2f}x"
        )
        print(
            f"{'':>6} certified lambda2 > {cert.t:.6g} (estimate {cert.estimate:.6g}); "
            f"certificate / estimate = {tc / te:.2f}x"
        )


def rigorous_lambda2(sizes: tuple[int, ...]) -> None:
    """The check ``hyswarm check`` runs: lambda2 proved (exact inertia for n <= 60 integer
    graphs, else sparse LDL^T with a rigorous residual bound), best of 3 wall times."""
    print()
    print("== rigorous lambda2 check (spectral.lambda2) on radius graphs, best of 3 ==")
    print(f"{'n':>6} {'edges':>8} {'check_s':>8} {'evidence':<9} {'proved t':>12} {'estimate':>12}")
    for n in sizes:
        lap, _ = radius_laplacian(n, seed=7)
        best, chk = float("inf"), None
        for _ in range(3):
            chk, t = timed(lambda2_check, lap)
            best = min(best, t)
        assert chk is not None
        print(
            f"{n:>6} {(lap.nnz - n) // 2:>8} {best:>8.3f} {chk.evidence:<9} "
            f"{chk.data['t']:>12.6g} {chk.data['estimate']:>12.6g}  ({chk.status})"
        )


if __name__ == "__main__":
    import sys

    if "--rigorous-only" in sys.argv:
        rigorous_lambda2((20, 1000, 10000))
    else:
        main()
        rigorous_lambda2((20, 1000) if "--quick" in sys.argv else (20, 1000, 10000))
