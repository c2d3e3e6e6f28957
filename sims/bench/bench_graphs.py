"""Benchmark: communication-radius graph build, k-d tree vs dense distance matrix.

Agents are uniform in a square of side ``sqrt(n)`` (unit density) and the radius
is ``sqrt(10/pi)``, so the mean degree stays ~10 as ``n`` grows.  The baseline
computes every pairwise distance (row blocks of 2,000 so memory stays bounded;
a single dense float64 matrix at n = 1e5 would need 80 GB).  At n = 1e5 the
baseline's O(n^2) cost is measured on the first ``rows`` rows and extrapolated,
which the printout says.

Run: ``python sims/bench/bench_graphs.py [--sizes 10000 100000]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hyswarm.graphs import radius_edges

BLOCK = 2000


def dense_edges(p: np.ndarray, r: float, *, rows: int | None = None) -> tuple[np.ndarray, int]:
    """Brute-force pairs (i < j, |p_i - p_j| <= r) over the first ``rows`` rows."""
    n = p.shape[0]
    rows = n if rows is None else min(rows, n)
    out = []
    for s in range(0, rows, BLOCK):
        blk = p[s : min(s + BLOCK, rows)]
        d2 = ((blk[:, None, :] - p[None, :, :]) ** 2).sum(-1)
        i, j = np.nonzero(d2 <= r * r)
        i = i + s
        keep = i < j
        out.append(np.stack([i[keep], j[keep]], axis=1))
    e = np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)
    return e, rows


def best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument(
        "--dense-max", type=int, default=20_000, help="largest n for a full dense build"
    )
    ap.add_argument("--rows", type=int, default=4_000, help="rows timed when extrapolating dense")
    args = ap.parse_args(argv)
    r = float(np.sqrt(10.0 / np.pi))
    print(f"radius graph build, unit density, r = {r:.4f} (mean degree ~10)")
    print(f"{'n':>8} {'edges':>9} {'kdtree_s':>9} {'dense_s':>10} {'dense/kd':>9}  note")
    prev = None
    for n in args.sizes:
        p = np.random.default_rng(n).uniform(0.0, np.sqrt(n), (n, 2))
        t_kd = best_of(lambda p=p: radius_edges(p, r), 3)
        e_kd = radius_edges(p, r)
        if n <= args.dense_max:
            t_dense = best_of(lambda p=p: dense_edges(p, r), 1)
            e_dense, _ = dense_edges(p, r)
            e_dense = e_dense[np.lexsort((e_dense[:, 1], e_dense[:, 0]))]
            assert np.array_equal(e_dense, e_kd), "kd-tree and brute force disagree"
            note = "dense measured in full; edge sets identical"
        else:
            rows = min(args.rows, n)
            t_part = best_of(lambda p=p, rows=rows: dense_edges(p, r, rows=rows), 1)
            t_dense = t_part * n / rows
            note = (
                f"dense extrapolated from {rows} of {n} rows (full matrix = "
                f"{n * n * 8 / 1e9:.0f} GB float64, not allocated)"
            )
        deg = 2 * e_kd.shape[0] / n
        print(
            f"{n:>8} {e_kd.shape[0]:>9} {t_kd:>9.4f} {t_dense:>10.3f} {t_dense / t_kd:>9.1f}  "
            f"{note}; mean degree {deg:.2f}"
        )
        if prev is not None:
            n0, tk0, td0 = prev
            g = n / n0
            print(
                f"{'':>8} growth x{g:.0f} in n: kdtree x{t_kd / tk0:.1f} "
                f"(linear would be x{g:.0f}), dense x{t_dense / td0:.1f} (quadratic x{g * g:.0f})"
            )
        prev = (n, t_kd, t_dense)


if __name__ == "__main__":
    main()
