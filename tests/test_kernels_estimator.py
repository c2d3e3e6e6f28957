"""The estimator kernel's two specialisations (``seen`` received values, and ``None`` for the
ideal loop) are one neighbour loop: with ``seen`` equal to the loop's own values they agree
bit for bit, and with other ``seen`` only the neighbours' terms change."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hyswarm import _numba_kernels as K


def _lap(n: int, seed: int) -> sp.csr_array:
    A = sp.random(n, n, density=0.4, random_state=seed)
    A = A + A.T
    A.data[:] = np.random.default_rng(seed).uniform(0.1, 3.0, A.data.size)
    return sp.csr_array(sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A)


@pytest.mark.parametrize("kind", [K.PI, K.DYNAMIC, K.RAMP])
def test_ideal_is_the_received_loop_with_own_values(kind: int) -> None:
    rng = np.random.default_rng(kind)
    for seed in range(5):
        n = int(rng.integers(2, 40))
        L = _lap(n, seed)
        w = 10 if kind == K.RAMP else 5
        y, x, a = rng.normal(size=(n, 4 + w)), rng.normal(size=(n, 5)), rng.normal(size=(n, 2))
        g, al = rng.uniform(size=(n, 1)), rng.uniform(0.5, 2.0, size=(n, 1))
        own = np.ascontiguousarray(y[:, 4:]) if kind == K.RAMP else x.copy()
        ideal, recv, other = (np.zeros_like(y) for _ in range(3))
        K.estimator_ideal(y, x, a, L.indptr, L.indices, L.data, g, al, kind, ideal)
        K.estimator(y, x, a, own, L.indptr, L.indices, L.data, g, al, kind, recv)
        np.testing.assert_array_equal(recv, ideal)
        # received values differ from the own ones: the Laplacian product changes by exactly
        # the off-diagonal part applied to the difference (the agent's own term stays current)
        seen = own + rng.normal(size=own.shape)
        K.estimator(y, x, a, seen, L.indptr, L.indices, L.data, g, al, kind, other)
        off = L.toarray() - np.diag(L.diagonal())
        d = off @ (seen - own)
        cols = slice(9, 14) if kind == K.RAMP else slice(4, 9)
        dd = (2.0 * al * d[:, 5:] + al * al * d[:, :5]) if kind == K.RAMP else d
        np.testing.assert_allclose(ideal[:, cols] - other[:, cols], dd, rtol=1e-9, atol=1e-9)
