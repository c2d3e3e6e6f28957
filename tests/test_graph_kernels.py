"""Compiled location of radius-graph link changes (hyswarm._numba_graph) against numpy."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from hyswarm.solver import hermite, illinois

sim_mod = importlib.import_module("hyswarm.simulate")


def _numpy_link_times(d0, w0, d1, w1, hp, radius, tol):
    """The vectorised numpy computation the kernel replaces (solver.hermite + solver.illinois)."""
    args = (d0, w0, d1, w1)
    g0 = np.hypot(*args[0].T) - radius
    sg = np.where(g0 > 0, 1.0, -1.0)

    def g(s):
        r = hermite(*args, hp, s / np.where(hp > 0, hp, 1.0))
        return sg * (np.hypot(r[:, 0], r[:, 1]) - radius), ()

    fa = np.maximum(np.abs(g0), 1e-300)
    fb = np.minimum(g(hp)[0], -1e-300)
    _, b, _, _ = illinois(g, np.zeros(len(hp)), hp.copy(), fa, fb, tol)
    return b


@pytest.mark.parametrize("seed", range(3))
def test_link_times_are_the_numpy_illinois_bit_for_bit(seed):
    """Pairs near the radius crossing in (or touching, or missing) the step, zero-length
    steps, a pair exactly at the radius at the start, non-finite inputs: the same offsets to
    the bit as solver.illinois on solver.hermite, and each a root of the distance (to tol)."""
    rng = np.random.default_rng(seed)
    m, r, tol = 5000, 1.2, 1e-9
    d0 = rng.normal(size=(m, 2))
    d0 *= (r + rng.uniform(-0.05, 0.05, m))[:, None] / np.linalg.norm(d0, axis=1)[:, None]
    w0 = rng.normal(scale=2.0, size=(m, 2))
    w1 = w0 + rng.normal(scale=0.1, size=(m, 2))
    hp = np.full(m, 0.01)
    hp[::7] = 0.0037
    hp[::13] = 0.0
    d1 = d0 + 0.5 * hp[:, None] * (w0 + w1)
    d0[3] = [r, 0.0]  # exactly at the radius
    d0[5] = np.nan
    w1[9, 0] = np.inf
    with np.errstate(all="ignore"):
        ref = _numpy_link_times(d0, w0, d1, w1, hp, r, tol)
        got = sim_mod._link_times_rel(d0, w0, d1, w1, hp, r, tol)
    np.testing.assert_array_equal(got, ref)
    # a located crossing is a root: the distance changes side across [b - tol, b]
    ok = np.isfinite(got) & (hp > 0) & np.all(np.isfinite(d0), axis=1) & np.all(np.isfinite(w1), axis=1)
    s0, s1 = np.maximum(got - tol, 0.0) / np.where(hp > 0, hp, 1), got / np.where(hp > 0, hp, 1)
    with np.errstate(all="ignore"):
        g_lo = np.hypot(*hermite(d0, w0, d1, w1, hp, s0).T) - r
        g_hi = np.hypot(*hermite(d0, w0, d1, w1, hp, s1).T) - r
    side0 = np.hypot(*d0.T) - r > 0
    cross = ok & ((np.hypot(*d1.T) - r > 0) != side0)
    assert cross.sum() > 100
    assert np.all(((g_lo > 0) == side0)[cross] | (got[cross] <= tol))
    assert np.all(((g_hi > 0) != side0)[cross] | (g_hi[cross] == 0))
