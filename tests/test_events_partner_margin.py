"""The candidate-partner margin of event location (:func:`hyswarm.events.displacement_bound`,
used by ``_pairs_for`` and, compiled, by ``_numba_loop.locate_run``) is a strict bound on how
far an agent's dense-output position strays from its step-end position.

The former bound ``|p1 - p0| + h |v1 - v0|`` was not: an agent whose step starts and ends at
the same place with the same velocity (it loops within the step) strays by up to
``0.096 h |v|`` while the bound said 0, so a partner passing through the shell mid-step was
not a candidate."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hyswarm import _numba_loop as nl
from hyswarm.events import _pairs_for, displacement_bound
from hyswarm.solver import hermite

from .test_loop import _model

THETA = np.linspace(0.0, 1.0, 2001)


def _stray(y0, y1, h):
    """max over a fine grid of theta of |p(theta) - p1| on the Hermite dense output, per row."""
    m, T = y0.shape[0], THETA.size
    rep = [np.repeat(a, T, axis=0) for a in (y0[:, 0:2], y0[:, 2:4], y1[:, 0:2], y1[:, 2:4])]
    p = hermite(*rep, np.repeat(np.broadcast_to(h, (m,)), T), np.tile(THETA, m))
    return np.hypot(*(p - rep[2]).T).reshape(m, T).max(axis=1)


def _old(y0, y1, h):
    return np.hypot(*(y1[:, 0:2] - y0[:, 0:2]).T) + h * np.hypot(*(y1[:, 2:4] - y0[:, 2:4]).T)


def _looping(v=(3.0, -1.0), h=0.01):
    """Two rows: an agent back at its start with its start velocity, and one at rest."""
    y0 = np.array([[1.0, 2.0, *v], [1.3, 2.0, 0.0, 0.0]])
    return y0, y0.copy(), h


def test_the_former_bound_misses_a_looping_agent_and_the_new_one_holds():
    y0, y1, h = _looping()
    stray = _stray(y0, y1, np.full(2, h))
    assert stray[0] > 0.09 * h * np.hypot(3.0, -1.0)  # it loops
    assert _old(y0, y1, h)[0] == 0.0  # ... and the former bound said it stays put
    assert np.all(stray <= displacement_bound(y0, y1, np.full(2, h)))


@given(seed=st.integers(0, 2**31 - 1), loop=st.floats(0.0, 1.0))
def test_displacement_bound_is_strict_on_the_dense_output(seed, loop):
    rng = np.random.default_rng(seed)
    m = 16
    h = rng.uniform(1e-4, 0.1, m)
    y0 = rng.normal(size=(m, 4)) * [5, 5, 3, 3]
    v1 = y0[:, 2:4] + rng.normal(size=(m, 2)) * rng.uniform(0, 3, (m, 1))
    consistent = y0[:, 0:2] + 0.5 * h[:, None] * (y0[:, 2:4] + v1)  # r = 0
    p1 = (1 - loop) * consistent + loop * y0[:, 0:2] + rng.normal(size=(m, 2)) * h[:, None] ** 2
    y1 = np.concatenate([p1, v1], axis=1)
    assert np.all(_stray(y0, y1, h) <= displacement_bound(y0, y1, h))


@given(seed=st.integers(0, 2**31 - 1))
def test_kernel_bound_is_the_numpy_bound_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    y0, y1 = rng.normal(size=(2, 9, 9)) * 4
    h = float(rng.uniform(1e-4, 0.1))
    ref = displacement_bound(y0, y1, np.full(9, h))
    got = np.array([nl.displacement_bound(y0, y1, q, h) for q in range(9)])
    assert np.array_equal(got, ref)


def test_a_partner_met_only_mid_step_is_a_candidate():
    """Agent 1 loops within the step (back at its start, same velocity) and comes within the
    shell radius of agent 0 only mid-step: it is a candidate partner of agent 0 now, and was
    not with the former margin."""
    model = _model(2, obstacles=(), agents=True, hyst_r=0.0, hyst_deg=0.0)
    r_out = model.shell.r_out
    h = 0.01
    v = np.array([0.0, 40.0])  # 0.4 m per step: the loop strays up to 0.038 m
    p_1 = np.array([0.0, 0.0])
    row = np.array([[*p_1, *v]])
    stray = _stray(row, row, np.array([h]))[0]
    # the interpolant of agent 1 at its farthest point, towards agent 0 there
    th = THETA[np.argmax([np.hypot(*(hermite(p_1[None], v[None], p_1[None], v[None], h,
                                                 np.array([t])) - p_1).T)[0] for t in THETA])]
    far = hermite(p_1[None], v[None], p_1[None], v[None], h, np.array([th]))[0]
    u = (far - p_1) / np.linalg.norm(far - p_1)
    p0 = p_1 + u * (r_out + 0.5 * stray)  # within r_out of agent 1's mid-step position only
    y0 = model.initial_state(np.array([p0, p_1]), np.array([[0.0, 0.0], v]))
    y1 = y0.copy()  # agent 0 at rest, agent 1 back where it started
    assert np.hypot(*(p0 - far)) < r_out < np.hypot(*(p0 - p_1)) - 2 * 1e-9
    hs = np.array([h])
    pairs = _pairs_for(model, y0, y1, np.array([0]), hs)
    assert [0, 1] in pairs.tolist()
    # the former margin: 2 * (|p1 - p0| + h |v1 - v0|) + 1e-9 = 1e-9
    assert np.hypot(*(p0 - p_1)) > r_out + 2 * _old(y0[:, :4], y1[:, :4], h).max() + 1e-9
