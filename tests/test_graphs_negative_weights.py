"""``graphs.lambda2`` (and its proved lower bound) on a negative edge weight: bad input on every
path, with the same error naming ``L`` and the edge.

Before, the paths disagreed on the same matrix: the dense path returned Fiedler's lower bound
(about 1.0), the sparse Lanczos path 1.82 (the positive-weight part's eigenvalue), and a
positive off-diagonal that made the grounded matrix singular crashed the sparse path.  A
config never builds such a Laplacian (``laplacian(adjacency=...)`` refuses negative weights).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hyswarm import graphs
from hyswarm.errors import ConfigError


def _path_laplacian(n: int, w: np.ndarray) -> np.ndarray:
    L = np.zeros((n, n))
    for i, wi in enumerate(w):
        L[i, i + 1] = L[i + 1, i] = -wi
    L[np.diag_indices(n)] = -L.sum(axis=1)
    return L


SIZES = [3, graphs.SMALL_MAX + 6, graphs.DENSE_MAX + 10]
"""The small dense fast path, the general dense path and the sparse (Lanczos) path."""


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("form", ["ndarray", "csr"])
@pytest.mark.parametrize("method", ["auto", "dense", "sparse"])
def test_a_negative_edge_weight_is_refused_on_every_path(n, form, method):
    w = np.ones(n - 1)
    w[n // 2] = -0.5  # edge (n//2, n//2 + 1)
    L = _path_laplacian(n, w)
    A = L if form == "ndarray" else sp.csr_array(L)
    with pytest.raises(ConfigError) as ei:
        graphs.lambda2(A, method=method)
    assert ei.value.field == "L"
    assert f"negative edge weight -0.5 between nodes {n // 2} and {n // 2 + 1}" in str(ei.value)
    with pytest.raises(ConfigError, match="negative edge weight"):
        graphs.lambda2_lower_bound(A)


@pytest.mark.parametrize("n", SIZES[:2])
def test_the_paths_agree_just_inside_the_contract(n):
    """A zero weight (the edge absent) and a tiny positive one are valid input: every path gives
    the same answer (0 exactly for the cut path; the same estimate, to the sparse iteration's
    tolerance, for the weak edge)."""
    for wk, want_zero in ((0.0, True), (1e-3, False)):
        w = np.ones(n - 1)
        w[n // 2] = wk
        L = _path_laplacian(n, w)
        got = [graphs.lambda2(L, method=m) for m in ("auto", "dense")]
        got += [graphs.lambda2(sp.csr_array(L), method=m) for m in ("auto", "dense", "sparse")]
        if want_zero:
            assert got == [0.0] * 5
        else:
            assert min(got) > 0
            np.testing.assert_allclose(got, got[1], rtol=1e-8)
