"""Tests for hyswarm.consensus: estimators (13), (14), (17) against exact solutions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from hyswarm import consensus as cs
from hyswarm import consensus_tf as ct
from hyswarm import graphs
from hyswarm.errors import ConfigError

N, K = 8, 3


def poly_input(A, C, Q):
    """z(t) = A + C t + Q t^2 / 2 and its derivatives, (n, k) each."""
    return (
        lambda t: A + C * t + 0.5 * Q * t * t,
        lambda t: C + Q * t,
        lambda t: Q + 0.0 * t,
    )


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.fixture
def Lpath():
    return graphs.laplacian(graphs.topology_edges("path", N), n=N)


def exact_linear(Mblk, y0, t):
    """y(t) = expm(M t) y0 for a block system acting on stacked (rows, k) arrays."""
    return sla.expm(Mblk * t) @ y0


# -- exact solutions (expm) ---------------------------------------------------------------------


def test_static_matches_expm_and_rk4_order(Lpath, rng):
    x0 = rng.standard_normal((N, K))
    Ld = Lpath.toarray()
    ref = sla.expm(-Ld * 3.0) @ x0
    errs = []
    for dt in (0.1, 0.05):
        run = cs.run_estimator("static", Lpath, lambda t: x0, None, t_end=3.0, dt=dt)
        errs.append(np.max(np.abs(run.x[-1] - ref)))
    # classical RK4: global error O(dt^4) -> halving dt divides it by ~16
    assert 12 < errs[0] / errs[1] < 20, errs
    run = cs.run_estimator("static", Lpath, lambda t: x0, None, t_end=3.0, dt=0.01)
    np.testing.assert_allclose(run.x[-1], ref, atol=1e-9)  # ~ (lambda_max dt)^4 * t_end scale
    # static consensus converges to the average of the initial values (section 4)
    run = cs.run_estimator("static", Lpath, lambda t: x0, None, t_end=300.0, dt=0.1)
    np.testing.assert_allclose(run.x[-1], np.tile(x0.mean(0), (N, 1)), atol=1e-8)


def test_dynamic_13_matches_expm_on_ramp(Lpath, rng):
    A, C = rng.standard_normal((2, N, K))
    z, zd, _ = poly_input(A, C, np.zeros((N, K)))
    Ld, I, O = Lpath.toarray(), np.eye(N), np.zeros((N, N))
    # d/dt [x, z, c] = [[-L, 0, I], [0, 0, I], [0, 0, 0]] [x, z, c]
    M = np.block([[-Ld, O, I], [O, O, I], [O, O, O]])
    T = 4.0
    y = exact_linear(M, np.vstack([A, A, C]), T)
    run = cs.run_estimator("dynamic", Lpath, z, zd, t_end=T, dt=0.01)
    np.testing.assert_allclose(run.x[-1], y[:N], atol=1e-9)


@pytest.mark.parametrize("alpha", [0.5, 2.0])
def test_ramp_14_matches_expm_on_parabola(Lpath, rng, alpha):
    A, C, Q = rng.standard_normal((3, N, K))
    z, zd, zdd = poly_input(A, C, Q)
    Ld, I, O = Lpath.toarray(), np.eye(N), np.zeros((N, N))
    Minv = np.linalg.inv(I + Ld)
    # state [x, xd, z, zd, zdd]; (I+L) xdd = -2 alpha L xd - alpha^2 L x + zdd
    M = np.block(
        [
            [O, I, O, O, O],
            [-(alpha**2) * Minv @ Ld, -2 * alpha * Minv @ Ld, O, O, Minv],
            [O, O, O, I, O],
            [O, O, O, O, I],
            [O, O, O, O, O],
        ]
    )
    T = 4.0
    y = exact_linear(M, np.vstack([A, C, A, C, Q]), T)
    run = cs.run_estimator("ramp", Lpath, z, zd, zdd, t_end=T, dt=0.01, alpha=alpha)
    np.testing.assert_allclose(run.x[-1], y[:N], atol=1e-9)
    np.testing.assert_allclose(run.xdot[-1], y[N : 2 * N], atol=1e-9)
    assert run.n_factorisations == 1  # the LU of I+L is reused across all 1600 solves


@pytest.mark.parametrize("gamma", [0.0, 0.7])
def test_pi_17_matches_expm(Lpath, rng, gamma):
    A, C, w0 = rng.standard_normal((3, N, K))
    z, zd, _ = poly_input(A, C, np.zeros((N, K)))
    Ld, I, O = Lpath.toarray(), np.eye(N), np.zeros((N, N))
    # w' = -(gamma I + L) w - L z ; z' = c ; c' = 0
    M = np.block([[-(gamma * I + Ld), -Ld, O], [O, O, I], [O, O, O]])
    T = 4.0
    y = exact_linear(M, np.vstack([w0, A, C]), T)
    run = cs.run_estimator("pi", Lpath, z, zd, t_end=T, dt=0.01, gamma=gamma, w0=w0)
    np.testing.assert_allclose(run.w[-1], y[:N], atol=1e-9)
    np.testing.assert_allclose(run.x[-1], y[:N] + z(T), atol=1e-9)


def test_pi_rhs_is_the_papers_x_form(Lpath, rng):
    # paper, line after (17): xdot = -gamma w - L x + phidot
    w, z, zd = rng.standard_normal((3, N, K))
    g = 0.3
    lhs = cs.pi_rhs(w, Lpath, z, gamma=g) + zd
    np.testing.assert_allclose(lhs, -g * w - Lpath @ (w + z) + zd, atol=1e-14)
    np.testing.assert_allclose(cs.dynamic_rhs(w + z, Lpath, zd), lhs + g * w, atol=1e-14)


# -- (14): centralised solve, caching, decentralised Jacobi -------------------------------------


def test_ramp_solver_cache_and_per_vehicle_form(Lpath, rng):
    x, xd, zdd = rng.standard_normal((3, N, K))
    s = cs.RampSolver()
    a = s.accel(x, xd, Lpath, zdd, alpha=1.5)
    s.accel(x, xd, Lpath.copy(), zdd, alpha=1.5)
    assert s.n_factorisations == 1
    # printed per-vehicle form of (14) holds row by row
    A = sp.diags_array(Lpath.diagonal()) - Lpath
    deg = Lpath.diagonal()[:, None]
    rhs = A @ a + 2 * 1.5 * (A @ xd - deg * xd) + 1.5**2 * (A @ x - deg * x) + zdd
    np.testing.assert_allclose((1 + deg) * a, rhs, atol=1e-12)
    L2 = graphs.laplacian(graphs.topology_edges("cycle", N), n=N)
    s.accel(x, xd, L2, zdd, alpha=1.5)
    assert s.n_factorisations == 2


def test_jacobi_contracts_at_the_diagonal_dominance_rate(rng):
    n = 30
    L = graphs.laplacian(graphs.topology_edges("star", n), n=n)  # d_max = 29: slow contraction
    x, xd, zdd = rng.standard_normal((3, n, K))
    exact = cs.ramp_accel(x, xd, L, zdd, alpha=1.0)
    q = 29 / 30
    for R in (5, 40, 200):
        y, res = cs.ramp_accel_jacobi(x, xd, L, zdd, alpha=1.0, rounds=R)
        err = np.max(np.abs(y - exact))
        assert err <= q**R * np.max(np.abs(exact)) * (1 + 1e-9)
        b = cs.ramp_rhs_b(x, xd, L, zdd, alpha=1.0)
        np.testing.assert_allclose(res, np.max(np.abs(y + L @ y - b)), rtol=1e-12)
    y1, r1 = cs.ramp_accel_jacobi(x, xd, L, zdd, alpha=1.0, rounds=1)
    assert r1 > 1e-2  # one round is visibly unconverged (the residual reports it)
    with pytest.raises(ConfigError):
        cs.ramp_accel_jacobi(x, xd, L, zdd, alpha=1.0, rounds=0)


def test_decentralised_14_matches_centralised_on_path():
    n = 25
    L = graphs.laplacian(graphs.topology_edges("path", n), n=n)
    rng = np.random.default_rng(3)
    A, C, Q = rng.standard_normal((3, n, K))
    z, zd, zdd = poly_input(A, C, 0.1 * Q)
    kw = dict(t_end=10.0, dt=0.05, alpha=1.0)
    cen = cs.run_estimator("ramp", L, z, zd, zdd, **kw)
    out = {}
    for R in (2, 10, 30):
        dec = cs.run_estimator("ramp_jacobi", L, z, zd, zdd, rounds=R, **kw)
        out[R] = (np.max(np.abs(dec.x - cen.x)), dec.residual_max)
    # warm-started Jacobi: contraction 2/3 per round on the path graph (d_max = 2); the
    # largest residual is the cold start at t = 0 ((2/3)^30 ~ 5e-6 times |b| ~ 3)
    diff30, res30 = out[30]
    print("decentralised (14), rounds -> (max |x_dec - x_cen|, max residual):", out)
    assert diff30 < 2e-8 and res30 < 1e-4, out
    assert out[2][0] > 10 * diff30  # too few rounds visibly differ: the test can fail
    assert out[2][1] > res30


# -- facts about (17) ---------------------------------------------------------------------------


def test_mean_of_pi_estimates_tracks_f(Lpath, rng):
    A, C = rng.standard_normal((2, N, K))
    z, zd, _ = poly_input(A, C, np.zeros((N, K)))
    w0 = rng.standard_normal((N, K))
    w0_zero_sum = w0 - w0.mean(0)
    for gamma in (0.0, 0.5):
        run = cs.run_estimator("pi", Lpath, z, zd, t_end=5.0, dt=0.01, gamma=gamma, w0=w0_zero_sum)
        np.testing.assert_allclose(run.e.mean(axis=1), 0.0, atol=1e-12)
        # sum w != 0: mean error = exp(-gamma t) * mean(w0), forever if gamma = 0
        run = cs.run_estimator("pi", Lpath, z, zd, t_end=5.0, dt=0.01, gamma=gamma, w0=w0)
        pred = np.exp(-gamma * run.t)[:, None] * w0.mean(0)[None, :]
        np.testing.assert_allclose(run.e.mean(axis=1), pred, atol=1e-9)
        assert np.max(np.abs(pred[-1])) > 0.01  # the offset is really there (gamma=0.5, t=5)


def test_gamma_costs_each_agent_mode_scaled_by_gamma_over_gamma_plus_lambda(Lpath, rng):
    zc = rng.standard_normal((N, K))  # a static input (agents at rest)
    gamma = 0.4
    run = cs.run_estimator(
        "pi", Lpath, lambda t: zc, lambda t: 0 * zc, t_end=150.0, dt=0.05, gamma=gamma
    )
    lam, V = np.linalg.eigh(Lpath.toarray())
    modes_z = V.T @ zc
    modes_e = V.T @ run.e[-1]
    pred_scale = ct.tracking_class(lam, "pi", gamma=gamma, method="closed").per_mode["step"]
    np.testing.assert_allclose(pred_scale, gamma / (gamma + lam[1:]), rtol=1e-12)
    # transient ~ exp(-(gamma + lambda_2) 150) ~ 1e-27
    np.testing.assert_allclose(modes_e[1:], pred_scale[:, None] * modes_z[1:], atol=1e-10)
    np.testing.assert_allclose(modes_e[0], 0.0, atol=1e-12)
    # gamma = 0 removes the bias: every agent converges to the mean
    run0 = cs.run_estimator("pi", Lpath, lambda t: zc, lambda t: 0 * zc, t_end=400.0, dt=0.05)
    np.testing.assert_allclose(run0.e[-1], 0.0, atol=1e-8)


# -- (14) zero ramp error vs (13) c_k / lambda_k, path graph of the paper ------------------------


def test_ramp_error_14_vanishes_and_13_matches_tf_mode_by_mode():
    n = 25
    L = graphs.laplacian(graphs.topology_edges("path", n), n=n)
    rng = np.random.default_rng(11)
    A, C = rng.standard_normal((2, n, 2))
    z, zd, zdd = poly_input(A, C, np.zeros((n, 2)))
    T, dt = 2000.0, 0.25  # slowest mode decays like exp(-lambda_2 t / (1 + lambda_2)), ~e^-31
    r13 = cs.run_estimator("dynamic", L, z, zd, t_end=T, dt=dt, record_every=400)
    r14 = cs.run_estimator("ramp", L, z, zd, zdd, t_end=T, dt=dt, alpha=1.0, record_every=400)
    lam, V = np.linalg.eigh(L.toarray())
    c_modes = V.T @ C  # ramp slope per mode
    scale = np.max(np.abs(C))
    # (14): steady ramp error zero (stated tolerance 1e-9 x slope)
    assert np.max(np.abs(r14.e[-1])) < 1e-9 * scale
    # (13): steady error c_k / lambda_k per mode, as predicted from the TF by the FVT
    pred = ct.tracking_class(L, "dynamic").per_mode["ramp"]
    np.testing.assert_allclose(pred, 1.0 / lam[1:], rtol=1e-9)
    got = V.T @ r13.e[-1]
    np.testing.assert_allclose(got[1:], pred[:, None] * c_modes[1:], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(got[0], 0.0, atol=1e-9)
    assert np.max(np.abs(r13.e[-1])) > 1.0  # non-zero and large: 1/lambda_2 ~ 64


# -- time-varying (radius) graphs ---------------------------------------------------------------


def _moving_swarm(n, seed):
    """Agents on a ring that breathes (radius 2 +- 0.8) while translating at constant speed."""
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    v = np.array([0.5, 0.2])
    om = 0.4

    def p(t):
        return (2.0 + 0.8 * np.sin(om * t)) * u + v * t

    def pd(t):
        return 0.8 * om * np.cos(om * t) * u + v

    def pdd(t):
        return -0.8 * om * om * np.sin(om * t) * u + 0 * v

    def z(t):
        q = p(t)
        return np.stack([q[:, 0], q[:, 1], q[:, 0] ** 2, q[:, 0] * q[:, 1], q[:, 1] ** 2], 1)

    def zd(t):
        q, w = p(t), pd(t)
        return np.stack(
            [w[:, 0], w[:, 1], 2 * q[:, 0] * w[:, 0], w[:, 0] * q[:, 1] + q[:, 0] * w[:, 1],
             2 * q[:, 1] * w[:, 1]], 1)  # fmt: skip

    def zdd(t):
        q, w, a = p(t), pd(t), pdd(t)
        return np.stack(
            [a[:, 0], a[:, 1], 2 * (w[:, 0] ** 2 + q[:, 0] * a[:, 0]),
             a[:, 0] * q[:, 1] + 2 * w[:, 0] * w[:, 1] + q[:, 0] * a[:, 1],
             2 * (w[:, 1] ** 2 + q[:, 1] * a[:, 1])], 1)  # fmt: skip

    return p, z, zd, zdd


def test_ramp_14_on_switching_radius_graph_keeps_mean_invariant():
    n = 16
    p, z, zd, zdd = _moving_swarm(n, 5)
    radius = 1.6
    seen: dict[bytes, object] = {}

    def graph(t):  # the radius graph follows the agents; one Laplacian object per edge set
        e = graphs.radius_edges(p(t), radius)
        key = e.tobytes()
        if key not in seen:
            seen[key] = graphs.laplacian(e, n=n)
        return seen[key]

    run = cs.run_estimator("ramp", graph, z, zd, zdd, t_end=30.0, dt=0.03, alpha=1.0)
    assert len(seen) >= 3  # the graph really switched
    assert run.n_factorisations >= len(seen) - 1
    # 1^T (I + L) = 1^T for every L: sum of xdd = sum of zdd, so with x(0) = z(0),
    # xdot(0) = zdot(0) the mean estimate equals f at all times, whatever the switching
    scale = np.max(np.abs(run.f))
    np.testing.assert_allclose(run.e.mean(axis=1), 0.0, atol=1e-10 * scale)
    # ... but the individual errors do not vanish: the breathing ring is not a ramp input and
    # the graph keeps changing; the error stays bounded by the input's own spread
    spread = np.max(np.abs(run.x[0] - run.f[0]))
    assert 1e-3 < np.max(np.abs(run.e[-1])) < 10 * spread


def test_ramp_14_reconverges_after_a_switch():
    n = 12
    L1 = graphs.laplacian(graphs.topology_edges("path", n), n=n)
    L2 = graphs.laplacian(graphs.topology_edges("cycle", n), n=n)
    rng = np.random.default_rng(2)
    A, C = rng.standard_normal((2, n, 2))
    z, zd, zdd = poly_input(A, C, np.zeros((n, 2)))
    ts = 300.0

    def graph(t):
        return L1 if t < ts else L2

    run = cs.run_estimator("ramp", graph, z, zd, zdd, t_end=700.0, dt=0.2, alpha=2.0)
    i_sw = np.searchsorted(run.t, ts)
    before = np.max(np.abs(run.e[i_sw - 1]))
    after = np.max(np.abs(run.e[-1]))
    assert before < 1e-6 and after < 1e-9  # zero ramp error on either connected graph
    # the switch leaves x, xdot continuous (no jump in the error itself) ...
    np.testing.assert_allclose(run.e[i_sw], run.e[i_sw - 1], atol=1e-6)
    # ... but a disconnected graph breaks tracking: two halves never share their inputs
    e = np.concatenate([graphs.topology_edges("path", 6), graphs.topology_edges("path", 6) + 6])
    Ld = graphs.laplacian(e, n=n)
    rd = cs.run_estimator("ramp", Ld, z, zd, zdd, t_end=200.0, dt=0.2, alpha=2.0)
    half_mean = np.stack([z(rd.t[-1])[:6].mean(0), z(rd.t[-1])[6:].mean(0)])
    np.testing.assert_allclose(rd.x[-1][:6], np.tile(half_mean[0], (6, 1)), atol=1e-6)
    assert np.max(np.abs(rd.e[-1])) > 0.1 * np.max(np.abs(C))


def test_bad_inputs():
    L = graphs.laplacian(graphs.topology_edges("path", 3), n=3)
    with pytest.raises(ConfigError):
        cs.run_estimator("nope", L, lambda t: np.zeros((3, 1)), None, t_end=1.0, dt=0.1)
    with pytest.raises(ConfigError):
        cs.run_estimator("ramp", L, lambda t: np.zeros((3, 1)), None, t_end=1.0, dt=0.1)
    with pytest.raises(ConfigError):
        cs.pi_rhs(np.zeros((3, 1)), L, np.zeros((3, 1)), gamma=-1.0)
    with pytest.raises(ConfigError):
        cs.run_estimator("static", L, lambda t: np.zeros((3, 1)), None, t_end=1.0, dt=0.0)


# -- the Figures 1-2 script runs (short horizon) ------------------------------------------------


def test_fig1_2_script_runs_and_predictions_match(tmp_path, capsys):
    import importlib.util
    import re
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "sims" / "fig1_2_consensus.py"
    spec = importlib.util.spec_from_file_location("fig1_2_consensus", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--t-end", "8", "--dt", "0.05", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig1_2_consensus.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    rows = re.findall(r"\[\s*(.+?)\] (mu_[xy]) \((1[34])\): steady max\|e\| = (\S+); "
                      r"TF prediction (\S+)", out)  # fmt: skip
    assert len(rows) == 8, out
    for drive, _, _, got, pred in rows:
        # prescribed: exact modal solution vs RK4 (dt = 0.05) -> 1e-6; closed loop: replay of a
        # cubic spline of positions recorded every 0.05 s -> 2 % (observed 0.4 % at t_end = 60)
        rtol = 1e-6 if drive == "prescribed" else 2e-2
        assert np.isfinite(float(got)) and float(got) > 0
        np.testing.assert_allclose(float(got), float(pred), rtol=rtol, atol=1e-9)


def test_ramp_solver_sees_a_laplacian_changed_in_place():
    L = graphs.laplacian(graphs.topology_edges("path", 4), n=4).toarray()
    s = cs.RampSolver()
    b = np.arange(4.0)
    s.solve(b, L)
    L[:] = graphs.laplacian(graphs.topology_edges("complete", 4), n=4).toarray()
    y = s.solve(b, L)  # same object, new entries: must refactorise
    assert s.n_factorisations == 2
    np.testing.assert_allclose((np.eye(4) + L) @ y, b, atol=1e-12)
