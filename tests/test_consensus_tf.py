"""Tests for hyswarm.consensus_tf: transfer functions, poles, final-value steady errors."""

from __future__ import annotations

import control
import numpy as np
import pytest
import sympy

from hyswarm import consensus as cs
from hyswarm import consensus_tf as ct
from hyswarm import graphs
from hyswarm.errors import ConfigError

ALPHAS = [0.3, 1.0, 4.0]


def _path(n):
    return graphs.laplacian(graphs.topology_edges("path", n), n=n)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_poles_agree_with_closed_form_roots_for_every_mode(alpha):
    L = _path(25)
    lam = graphs.spectrum(L)[1:]
    cf = ct.closed_form_poles(lam, alpha=alpha)
    for k, lk in enumerate(lam):
        p_ctrl = ct.mode_poles(lk, "ramp", alpha=alpha)
        np.testing.assert_allclose(
            np.sort_complex(p_ctrl), np.sort_complex(cf[k]), rtol=1e-9, atol=1e-12
        )
        # and they are roots of the printed denominator (1+l)s^2 + 2 a l s + a^2 l
        resid = (1 + lk) * cf[k] ** 2 + 2 * alpha * lk * cf[k] + alpha**2 * lk
        np.testing.assert_allclose(resid, 0.0, atol=1e-12)
    # the network StateSpace has exactly these poles (2 per non-mean mode)
    S = ct.network_ss(L, "ramp", alpha=alpha, which="ez")
    np.testing.assert_allclose(
        np.sort_complex(S.poles()), np.sort_complex(cf.ravel()), rtol=1e-7, atol=1e-9
    )
    assert np.all(cf.real < 0)


def test_paper_Hxz_formula_equals_network_realisation_of_the_ode():
    # H_xz = G (G I + L)^-1, G = s^2/(s+alpha)^2 (section 4), and H_ez = H_xz - 11^T/n
    n, alpha = 6, 1.3
    L = graphs.laplacian(graphs.topology_edges("star", n), n=n).toarray()
    Sxz = ct.network_ss(L, "ramp", alpha=alpha, which="xz")
    Sez = ct.network_ss(L, "ramp", alpha=alpha, which="ez")
    for s in (0.2 + 0.5j, 1.0 + 0.0j, -0.1 + 2.0j):
        G = s**2 / (s + alpha) ** 2
        H = G * np.linalg.inv(G * np.eye(n) + L)
        np.testing.assert_allclose(Sxz(s), H, atol=1e-12)
        np.testing.assert_allclose(Sez(s), H - np.ones((n, n)) / n, atol=1e-12)
    # dynamic consensus (13): H_xz = s (sI + L)^-1
    S13 = ct.network_ss(L, "dynamic", which="xz")
    s = 0.4 + 0.9j
    np.testing.assert_allclose(S13(s), s * np.linalg.inv(s * np.eye(n) + L), atol=1e-12)


@pytest.mark.parametrize("kind,gamma", [("dynamic", 0.0), ("ramp", 0.0), ("pi", 0.0), ("pi", 0.6)])
def test_network_ss_reproduces_the_simulated_ode(kind, gamma):
    """forced_response of the TF realisation == run_estimator's RK4 of the ODE."""
    n = 7
    L = _path(n)
    rng = np.random.default_rng(4)
    A, C, Q = rng.standard_normal((3, n))

    def z(t):
        return (A + C * t + 0.5 * Q * t * t)[:, None] + 0 * t

    def zd(t):
        return (C + Q * t)[:, None]

    def zdd(t):
        return Q[:, None] + 0 * t

    T, dt = 6.0, 0.01
    est = "ramp" if kind == "ramp" else kind
    run = cs.run_estimator(est, L, z, zd, zdd, t_end=T, dt=dt, alpha=1.0, gamma=gamma)
    # compare through linearity: the difference of two runs whose inputs differ by
    # d(t) = (1 - cos t) k has d(0) = d'(0) = 0, so the default initial states x(0) = z(0),
    # xdot(0) = zdot(0) differ by zero: the difference is the zero-state response to d
    k = np.arange(n)[:, None]
    z2 = lambda t: z(t) + (1 - np.cos(t)) * k  # noqa: E731
    zd2 = lambda t: zd(t) + np.sin(t) * k  # noqa: E731
    zdd2 = lambda t: zdd(t) + np.cos(t) * k  # noqa: E731
    run2 = cs.run_estimator(est, L, z2, zd2, zdd2, t_end=T, dt=dt, alpha=1.0, gamma=gamma)
    # forced_response holds the input piecewise-linearly: error ~ h^2/8 |d''|; h = dt/20
    fine = np.linspace(0.0, T, 20 * (len(run.t) - 1) + 1)
    d = (1 - np.cos(fine))[None, :] * np.arange(n)[:, None]
    S = ct.network_ss(L, kind, alpha=1.0, gamma=gamma, which="xz")
    resp = control.forced_response(S, T=fine, U=d)
    np.testing.assert_allclose((run2.x - run.x)[:, :, 0], resp.outputs.T[::20], atol=1e-6)


@pytest.mark.parametrize("kind,gamma", [("dynamic", 0.0), ("ramp", 0.0), ("pi", 0.0), ("pi", 0.5)])
def test_final_value_tf_agrees_with_closed_form_and_sympy(kind, gamma):
    lam = graphs.spectrum(_path(9))[1:]
    s = sympy.symbols("s")
    for order in range(3):
        tf_vals = np.array(
            [ct.final_value(ct.mode_tf(lk, kind, alpha=1.7, gamma=gamma), order) for lk in lam]
        )
        cf = ct.steady_error_closed_form(lam, kind, order, alpha=1.7, gamma=gamma)
        np.testing.assert_allclose(tf_vals, cf, rtol=1e-12)
        # independent: sympy limit of s * h(s) / s^(order+1) on an exact rational lambda
        lk = sympy.Rational(3, 7)
        al, ga = sympy.Rational(17, 10), sympy.nsimplify(gamma)
        h = {
            "dynamic": s / (s + lk),
            "ramp": s**2 / ((1 + lk) * s**2 + 2 * al * lk * s + al**2 * lk),
            "pi": (s + ga) / (s + ga + lk),
        }[kind]
        lim = sympy.limit(s * h / s ** (order + 1), s, 0, "+")
        ref = float("inf") if lim in (sympy.oo, -sympy.oo, sympy.zoo) else float(lim)
        got = ct.final_value(ct.mode_tf(3 / 7, kind, alpha=1.7, gamma=gamma), order)
        np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_tracking_class_table():
    L = _path(25)
    lam2 = 2 - 2 * np.cos(np.pi / 25)
    r13 = ct.tracking_class(L, "dynamic")
    r14 = ct.tracking_class(L, "ramp", alpha=2.0)
    r17 = ct.tracking_class(L, "pi", gamma=0.3)
    assert (r13.tracked, r14.tracked, r17.tracked) == ("step", "ramp", "none")
    np.testing.assert_allclose(r13.worst["ramp"], 1 / lam2, rtol=1e-9)
    assert r13.worst["parabola"] == np.inf
    np.testing.assert_allclose(r14.worst["parabola"], 1 / (4.0 * lam2), rtol=1e-9)
    np.testing.assert_allclose(r17.worst["step"], 0.3 / (0.3 + lam2), rtol=1e-9)
    assert r17.worst["ramp"] == np.inf
    # eigenvalue input and the fast numpy path agree with the TF path
    lam = graphs.spectrum(L)
    for kind in ("dynamic", "ramp", "pi"):
        a = ct.tracking_class(lam, kind, alpha=2.0, gamma=0.3)
        b = ct.tracking_class(L, kind, alpha=2.0, gamma=0.3, method="closed")
        for c in ct.INPUT_CLASSES:
            np.testing.assert_allclose(a.per_mode[c], b.per_mode[c], rtol=1e-9)
    # disconnected graph: two zero eigenvalues, not tracked
    e = np.concatenate([graphs.topology_edges("path", 3), graphs.topology_edges("path", 3) + 3])
    rd = ct.tracking_class(graphs.laplacian(e, n=6), "ramp")
    assert not rd.connected and rd.tracked == "untracked"


def test_final_value_refuses_unstable():
    h = control.tf([1.0, 0.0], [1.0, -0.5])  # pole at +0.5
    assert np.isnan(ct.final_value(h, 1))
    # poles exactly at the origin are counted (as the docstring says), not refused as unstable:
    # 1/(s(s+1)) is unbounded for a step; s^2/(s(s+1)) = s/(s+1) has ramp value 1
    assert ct.final_value(control.tf([1.0], [1.0, 1.0, 0.0]), 0) == np.inf
    assert ct.final_value(control.tf([1.0, 0.0, 0.0], [1.0, 1.0, 0.0]), 1) == 1.0


def test_bad_inputs():
    with pytest.raises(ConfigError) as ei:
        ct.mode_tf(1.0, "ramp", alpha=0.0)
    assert ei.value.field == "estimator.alpha"
    with pytest.raises(ConfigError) as ei:
        ct.mode_tf(1.0, "pi", gamma=-1.0)
    assert ei.value.field == "estimator.gamma"
    with pytest.raises(ConfigError):
        ct.tracking_class(np.array([0.0, 1.0]), "static")
    with pytest.raises(ConfigError):
        ct.steady_error_closed_form([1.0], "ramp", 3)


# -- properties over random spectra / graphs ----------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_lams = st.lists(st.floats(1e-3, 50.0), min_size=1, max_size=6)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(_lams, st.floats(0.05, 10.0), st.floats(0.0, 5.0))
def test_tf_and_closed_form_tracking_agree_on_random_spectra(lams, alpha, gamma):
    lam = np.r_[0.0, np.sort(lams)]
    for kind in ct.TF_KINDS:
        a = ct.tracking_class(lam, kind, alpha=alpha, gamma=gamma)
        b = ct.tracking_class(lam, kind, alpha=alpha, gamma=gamma, method="closed")
        assert a.tracked == b.tracked
        for c in ct.INPUT_CLASSES:
            np.testing.assert_allclose(a.per_mode[c], b.per_mode[c], rtol=1e-10)
    # (14) poles: always complex, in the open left half-plane, for every alpha > 0, lambda > 0
    p = ct.closed_form_poles(lam[1:], alpha=alpha)
    assert np.all(p.real < 0) and np.all(np.abs(p.imag) > 0)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(2, 10), st.integers(0, 2**31 - 1))
def test_ramp_14_preserves_the_sum_on_any_graph(n, seed):
    rng = np.random.default_rng(seed)
    iu, ju = np.triu_indices(n, k=1)
    keep = rng.random(iu.size) < 0.5
    L = graphs.laplacian(np.stack([iu[keep], ju[keep]], 1), n=n)
    x, xd, zdd = rng.standard_normal((3, n, 5))
    acc = cs.ramp_accel(x, xd, L, zdd, alpha=float(rng.uniform(0.1, 3)))
    # 1^T (I+L) = 1^T: the agents' accelerations sum to the inputs', connected or not
    np.testing.assert_allclose(acc.sum(0), zdd.sum(0), atol=1e-10 * (1 + np.abs(zdd).sum()))
