"""Two exact rewrites of the compiled loop's passes: the estimator's Laplacian rows taken two
at a time (each row's sum in its own order) and the RK4 stage update over flat arrays when
every row has the same step.  Both must give the per-row loops' bits, nan, inf and signed
zeros included."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import _numba_kernels as NK
from hyswarm import _numba_solver as NS
from hyswarm.model import Graph


def _same_bits(a, b) -> bool:
    """Equal bit for bit, except that a nan equals any nan (its sign is the CPU's choice)."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    nan = np.isnan(a)
    if not np.array_equal(nan, np.isnan(b)):
        return False
    return a[~nan].tobytes() == b[~nan].tobytes()


def _rowwise_estimator(y, x, seen, L, gamma, kind):
    """(17)/(13) row by row, each row's Laplacian sum in CSR order (the reference order)."""
    N = y.shape[0]
    out = np.zeros((N, 5))
    for i in range(N):
        s = np.zeros(5)
        for q in range(L.indptr[i], L.indptr[i + 1]):
            j = L.indices[q]
            u = x[j] if (seen is None or j == i) else seen[j, 0:5]
            for c in range(5):
                s[c] = s[c] + L.data[q] * u[c]
        out[i] = -s
        if kind == NK.PI:
            out[i] = out[i] - gamma[i, 0] * y[i, 4:9]
        else:
            p, v = y[i, 0:2], y[i, 2:4]
            out[i] = out[i] + np.array([v[0], v[1], 2 * p[0] * v[0], p[1] * v[0] + p[0] * v[1],
                                        2 * p[1] * v[1]])  # fmt: skip
    return out


@pytest.mark.parametrize("seed", range(8))
def test_estimator_rows_in_pairs_are_the_row_by_row_sums(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(1, 40)) | (seed % 2)  # odd and even row counts
    i, j = np.triu_indices(N, 1)
    pick = rng.choice(i.size, size=min(i.size, int(rng.integers(0, 3 * N + 1))), replace=False)
    L = Graph.build(np.stack([i[pick], j[pick]], 1), N, ramp=False).L
    L.data = L.data * rng.uniform(0.5, 2.0, L.data.size)  # weighted, uneven rows
    y = rng.standard_normal((N, 9))
    x = rng.standard_normal((N, 5))
    x[rng.integers(0, N)] = [np.inf, -np.inf, np.nan, 0.0, -0.0]
    seen = rng.standard_normal((N, 10))
    gamma = rng.uniform(0.0, 1.0, (N, 1))
    alpha = np.ones((N, 1))
    a = np.zeros((N, 2))
    for kind in (NK.PI, NK.DYNAMIC):
        for sv in (None, seen):
            out = np.full((N, 9), 7.0)
            if sv is None:
                NK.estimator_ideal(y, x, a, L.indptr, L.indices, L.data, gamma, alpha, kind, out)
            else:
                NK.estimator(y, x, a, sv, L.indptr, L.indices, L.data, gamma, alpha, kind, out)
            want = _rowwise_estimator(y, x, sv, L, gamma, kind)
            assert _same_bits(out[:, 4:9], want)


@pytest.mark.parametrize("h_kind", ["uniform", "rows", "zero"])
@pytest.mark.parametrize("order", ["C", "F"])
def test_rk4_stage_flat_is_the_per_row_update(h_kind, order):
    rng = np.random.default_rng(1)
    m, w = 13, 9
    y, k, acc0 = (np.asarray(rng.standard_normal((m, w)), order=order) for _ in range(3))
    k[0, 0], k[1, 1], y[2, 2], k[2, 2] = np.inf, np.nan, -0.0, -0.0
    h = {"uniform": np.full(m, 0.0131), "rows": rng.uniform(0.0, 0.02, m),
         "zero": np.zeros(m)}[h_kind]  # fmt: skip
    for q in range(4):
        acc = acc0.copy(order=order)
        out = np.zeros((m, w), order=order)
        NS.rk4_stage(q, y, h, k, acc, out)
        want_acc = acc0.copy()
        hh = (0.5 * h if q < 2 else (h if q == 2 else h / 6.0))[:, None]
        if q == 0:
            want_acc = k.copy()
            want = y + hh * k
        elif q == 3:
            want = y + hh * (acc0 + k)
        else:
            want_acc = acc0 + 2.0 * k
            want = y + hh * k
        assert _same_bits(out, want)
        assert _same_bits(acc, want_acc)
