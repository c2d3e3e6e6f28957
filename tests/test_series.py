"""The compiled series of a recorded run (hyswarm._numba_series) against their numpy formulas.

The numpy expressions the trace was built with before (and ``controller``'s Ξ, V, U, U_P and
``trace.psi_roundoff_scale`` were written as) are the oracles here.  The compiled passes sum in
another order, so they agree to a few units in the last place of each quantity's *scale* (the
sum of the magnitudes of its terms: :data:`ULPS` times ``eps`` times that scale); the
extraction of p, v, x and the moments f are the same bits.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hyswarm import _numba_series as ns
from hyswarm import controller, moments
from hyswarm.trace import psi_roundoff_scale

EPS = np.finfo(float).eps
ULPS = 64.0
"""Allowed disagreement in units of ``eps`` times the quantity's scale (sums of up to ~200
terms, each rounded once or twice: a reordered sum errs by at most ~terms * eps * scale)."""


def _xi_np(f, fs, G):
    e = f - fs
    return np.einsum("...k,kl,...l->...", e, G, e)


def _v_np(v, f, fs, G):
    return np.sum(v * v, axis=(-2, -1)) + v.shape[-2] * _xi_np(f, fs, G)


def _u_np(x, f, P=None):
    e = x - f[..., None, :]
    if P is None:
        return np.sum(e * e, axis=(-2, -1))
    return np.einsum("...ni,ij,...nj->...", e, P, e)


def _scale_np(v, x, f, fs, G, nu, P=None):
    n = v.shape[-2]
    kin = np.sum(v * v, axis=(-2, -1))
    pot = n * np.einsum("tk,kl,tl->t", np.abs(f) + np.abs(fs), np.abs(G), np.abs(f - fs))
    if P is None:
        est = (1.0 + nu) * np.sum((np.abs(x) + np.abs(f)[:, None, :]) * np.abs(x - f[:, None, :]),
                                  axis=(-2, -1))  # fmt: skip
    else:
        est = np.einsum("tni,ij,tnj->t", np.abs(x) + np.abs(f)[:, None, :], np.abs(P),
                        np.abs(x - f[:, None, :]))  # fmt: skip
    return kin + pot + est


def _data(seed, T=40, n=20):
    rng = np.random.default_rng(seed)
    s = rng.choice([1e-6, 1.0, 1e3], size=(T, 1, 1))  # scales far apart, sample by sample
    p = rng.normal(size=(T, n, 2)) * s + rng.normal(size=(T, 1, 2)) * 10 * s
    v = rng.normal(size=(T, n, 2)) * s
    f = moments.swarm_moments(p)
    x = f[:, None, :] + rng.normal(size=(T, n, 5)) * s * s * rng.choice([1e-9, 1.0], size=(T, 1, 1))
    fs = f + rng.normal(size=(T, 5)) * s[:, 0] ** 2
    A = rng.normal(size=(5, 5))
    G = A @ A.T + np.diag(rng.uniform(0.1, 40, 5))
    B = rng.normal(size=(5, 5))
    P = B @ B.T + np.eye(5)
    return p, v, x, f, fs, G, P


def _near(a, b, scale):
    assert np.all(np.isfinite(scale))
    np.testing.assert_array_less(np.abs(a - b), ULPS * EPS * scale + 1e-300)


@given(seed=st.integers(0, 2**31 - 1), pi=st.booleans(), K=st.sampled_from([1, 3]))
def test_run_samples_are_the_numpy_slices_and_moments(seed, pi, K):
    rng = np.random.default_rng(seed)
    n, S = 7, 30
    Y = rng.normal(size=(S, K * n, 9)) * rng.choice([1e-3, 1.0, 1e4], size=(S, 1, 1))
    idx = np.sort(rng.choice(S, size=17, replace=False)).astype(np.int64)
    for k in range(K):
        p, v, x, f = np.empty((17, n, 2)), np.empty((17, n, 2)), np.empty((17, n, 5)), np.empty((17, 5))
        ns.run_samples(Y, idx, k * n, n, pi, p, v, x, f)
        Yk = Y[:, k * n : (k + 1) * n][idx]
        assert np.array_equal(p, Yk[..., 0:2]) and np.array_equal(v, Yk[..., 2:4])
        ph = moments.phi(Yk[..., 0:2])
        assert np.array_equal(x, Yk[..., 4:9] + ph if pi else Yk[..., 4:9])
        assert np.array_equal(f, moments.swarm_moments(Yk[..., 0:2]))  # the same bits


@given(seed=st.integers(0, 2**31 - 1))
def test_xi_v_u_are_the_numpy_formulas_to_their_scale(seed):
    p, v, x, f, fs, G, P = _data(seed)
    n = v.shape[1]
    e = np.abs(f - fs)
    xs = np.einsum("tk,kl,tl->t", e, np.abs(G), e)  # scale of Xi: the magnitudes of its terms
    _near(controller.xi(f, fs, G), _xi_np(f, fs, G), xs)
    _near(controller.V_function(v, f, fs, G), _v_np(v, f, fs, G),
          np.sum(v * v, axis=(-2, -1)) + n * xs)  # fmt: skip
    ee = np.abs(x - f[:, None, :])
    _near(controller.U_function(x, f), _u_np(x, f), np.sum(ee * ee, axis=(-2, -1)))
    _near(controller.estimator_term(x, f, 0.5, P), _u_np(x, f, P),
          np.einsum("tni,ij,tnj->t", ee, np.abs(P), ee))  # fmt: skip
    assert np.array_equal(controller.estimator_term(x, f, 0.5), 1.5 * controller.U_function(x, f))


@given(seed=st.integers(0, 2**31 - 1), weighted=st.booleans())
def test_roundoff_scale_is_the_numpy_formula(seed, weighted):
    from types import SimpleNamespace

    p, v, x, f, fs, G, P = _data(seed)
    W = P if weighted else None
    tr = SimpleNamespace(v=v, x=x, f=f, f_star=fs)
    want = _scale_np(v, x, f, fs, G, 0.7, W)  # all terms >= 0: the scale is itself
    np.testing.assert_allclose(psi_roundoff_scale(tr, G, 0.7, W), want, rtol=ULPS * EPS, atol=0)


def test_the_tolerance_catches_a_wrong_term():
    # the case just beyond the boundary: an oracle one term off (n - 1 agents' Xi, U without an
    # agent, |Gamma| dropped from the scale) is outside the tolerance, so the tests can fail
    p, v, x, f, fs, G, P = _data(1)
    n = v.shape[1]
    e = np.abs(f - fs)
    xs = np.einsum("tk,kl,tl->t", e, np.abs(G), e)
    wrong_v = np.sum(v * v, axis=(-2, -1)) + (n - 1) * _xi_np(f, fs, G)
    with pytest.raises(AssertionError):
        _near(controller.V_function(v, f, fs, G), wrong_v, np.sum(v * v, axis=(-2, -1)) + n * xs)
    ee = np.abs(x - f[:, None, :])
    with pytest.raises(AssertionError):
        _near(controller.U_function(x, f), _u_np(x[:, 1:], f), np.sum(ee * ee, axis=(-2, -1)))
    from types import SimpleNamespace

    tr = SimpleNamespace(v=v, x=x, f=f, f_star=fs)
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(psi_roundoff_scale(tr, G, 0.7), _scale_np(v, x, f, fs, np.eye(5), 0.7),
                                   rtol=ULPS * EPS, atol=0)  # fmt: skip


def test_controller_functions_broadcast_and_check_shapes():
    p, v, x, f, fs, G, P = _data(2, T=6)
    # one sample, a shared f*, a (T, K) leading shape: each equals its rows of the stacked call
    assert np.array_equal(controller.xi(f[3], fs[3], G), controller.xi(f, fs, G)[3])
    assert controller.xi(f[3], fs[3], G).shape == ()
    assert np.array_equal(controller.V_function(v, f, fs[0], G),
                          controller.V_function(v, f, np.broadcast_to(fs[0], f.shape), G))  # fmt: skip
    U2 = controller.U_function(x.reshape(2, 3, *x.shape[1:]), f.reshape(2, 3, 5))
    assert U2.shape == (2, 3) and np.array_equal(U2.ravel(), controller.U_function(x, f))
    with pytest.raises(ValueError, match="Gamma"):
        controller.xi(f, fs, np.eye(4))
    with pytest.raises(ValueError, match="x: expected"):
        controller.U_function(x[..., :4], f)


@pytest.mark.parametrize("n", [2, 3, 20, 21, 64])
def test_min_pair_distance_is_the_all_pairs_minimum(n):
    """Up to 64 agents the trace's min_distance is the compiled all-pairs minimum, its partners
    taken two at a time: sqrt of the smallest squared distance over all pairs, for even and odd
    n, one pair at exactly the minimum in either chain (a min is exact: the same bits)."""
    from hyswarm._kernels import min_distance_runs

    rng = np.random.default_rng(n)
    P = rng.uniform(-5, 5, size=(40, n, 2))
    P[1::2, n - 1] = P[1::2, n - 2] + [3e-3, 0.0]  # the closest pair last (the odd leftover)
    P[2::4, 1] = P[2::4, 0] + [0.0, 1e-3]  # and first
    i, j = np.triu_indices(n, 1)
    d = P[:, j] - P[:, i]
    want = np.sqrt(np.min(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], axis=1))
    assert np.array_equal(min_distance_runs(P.reshape(-1, 2), n, 40), want)
    K = 4  # runs of a batch: each its own minimum
    got = min_distance_runs(P[:K].reshape(-1, 2), n, K)
    assert np.array_equal(got, want[:K])
