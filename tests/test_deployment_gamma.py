"""Margins of (16) + (17) with a forgetting factor gamma > 0 (issue 15).

With gamma > 0 the estimates carry a steady bias (MODEL.md: mode k of a static input scaled
by gamma/(gamma + lambda_k)), so the loop is linearised about its *biased* equilibrium
(hyswarm.deployment.linear.biased_equilibrium), in (p, v, x): positions now feed back.  The
done-when pattern on the 12-agent complete graph: 10% below each margin the deployed
simulation settles and the row passes, 10% above it grows and the row fails.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

import hyswarm
from hyswarm import controller, moments
from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment, linear
from hyswarm.deployment.checks import margin_checks
from hyswarm.model import ClosedLoop
from tests.test_deployment_margins import TXT

GAMMA = 4.0


@pytest.fixture(scope="module")
def cfg():
    return config_from_dict(tomllib.loads(TXT.replace('kind = "pi"', f'kind = "pi"\ngamma = {GAMMA}')))


@pytest.fixture(scope="module")
def lin(cfg):
    return linear.linearise(cfg)


@pytest.fixture(scope="module")
def rows(cfg):
    return {c.id: c for c in margin_checks(cfg)}


def _state(cfg, lin):
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    x = fs + lin.x_bias
    return lin.p_eq, x, x - moments.phi(lin.p_eq)


def test_biased_equilibrium_is_at_rest_in_the_engine_and_biased(cfg, lin):
    """The engine's own right-hand side vanishes there (to round-off of its scale), the
    estimates differ from f* (the bias), and their mean is the true moments (sum w = 0)."""
    p, x, w = _state(cfg, lin)
    model = ClosedLoop.from_configs([cfg])
    y = np.concatenate([p, np.zeros_like(p), w], axis=1)
    d = model.rhs(0.0, y, model.initial_hybrid(y))
    scale = float(np.max(np.abs(np.asarray(cfg.gains.Gamma)))) * float(np.max(np.abs(x)))
    assert np.max(np.abs(d)) < 1e-10 * scale
    assert np.max(np.abs(lin.x_bias)) > 0.1  # a real bias: x_i != f*
    np.testing.assert_allclose(x.mean(axis=0), moments.swarm_moments(p), atol=1e-12 * scale)
    # MODEL.md's bias: each Laplacian mode of phi(p) scaled by gamma / (gamma + lambda_k)
    L = np.diag(lin.deg) - lin.adj
    lam, U = np.linalg.eigh(L)
    modes = U.T @ moments.phi(p)
    np.testing.assert_allclose(U.T @ x, modes * (GAMMA / (GAMMA + lam))[:, None], atol=1e-12 * scale)


def test_linearisation_is_the_jacobian_of_the_nonlinear_loop(cfg, lin):
    """Central differences of (16) + (17) with gamma in (p, v, x) about the biased point."""
    n = cfg.n
    g = cfg.gains
    p0, x0, _ = _state(cfg, lin)
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    L5 = lin.laplacian_kron()

    def rhs(z):
        p = p0 + z[: 2 * n].reshape(n, 2)
        v = z[2 * n : 4 * n].reshape(n, 2)
        x = x0 + z[4 * n :].reshape(n, 5)
        a = controller.control_law(p, v, x, fs, g.B, g.Gamma, g.Delta)
        w = x - moments.phi(p)
        wd = -GAMMA * w.ravel() - L5 @ x.ravel()  # (17)
        xd = wd + np.einsum("nkj,nj->nk", moments.dphi(p), v).ravel()
        return np.concatenate([v.ravel(), a.ravel(), xd])

    N = 9 * n
    Jm = np.zeros((N, N))
    h = 1e-6
    for k in range(N):
        e = np.zeros(N)
        e[k] = h
        Jm[:, k] = (rhs(e) - rhs(-e)) / (2 * h)
    A = lin.continuous()
    np.testing.assert_allclose(Jm, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    # the position columns do feed back now (they vanish at gamma = 0)
    assert np.abs(A[2 * n :, : 2 * n]).max() > 0.1


def test_sampled_matrix_tends_to_the_continuous_loop(lin):
    A = lin.continuous()
    for T in (1e-3, 1e-4):
        Phi = linear.sampled_matrix(lin, T)
        np.testing.assert_allclose((Phi - np.eye(A.shape[0])) / T, A, atol=5 * T * np.abs(A).max() ** 2)


def test_sample_period_bound_is_the_consensus_limit_with_forgetting(lin, rows):
    """The digital estimator's mode lambda: e^{-gamma T} - lambda (1 - e^{-gamma T})/gamma
    must exceed -1, i.e. T < ln((lambda + gamma)/(lambda - gamma))/gamma (closed form, not the
    code's scan); the loop here is limited by it at lambda_max = 12 (2/12 at gamma = 0)."""
    lam = float(lin.lam.max())
    t_star = math.log((lam + GAMMA) / (lam - GAMMA)) / GAMMA
    assert rows["deployment.sample_period"].data["bound"] == pytest.approx(t_star, rel=1e-5)


def _run(cfg, lin, dep, *, t_end, h, mode):
    """The deployed simulation from the biased equilibrium plus ``mode`` (9n-vector)."""
    n = cfg.n
    vec = np.real(mode) / np.abs(np.real(mode)).max()
    eps = 1e-3
    p, x, _ = _state(cfg, lin)
    p0 = p + eps * vec[: 2 * n].reshape(n, 2)
    x0 = x + eps * vec[4 * n :].reshape(n, 5)
    c = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, w0=x0 - moments.phi(p0)),
                            sim=dataclasses.replace(cfg.sim, t_end=t_end, max_step=h),
                            deployment=dep)  # fmt: skip
    tr = hyswarm.simulate(c, p0=p0, v0=eps * vec[2 * n : 4 * n].reshape(n, 2), check_halving=False)
    return tr, np.abs(tr.v).reshape(len(tr.t), -1).max(axis=1)


def _least_stable(M, n, discrete):
    w, V = np.linalg.eig(M)
    k = int(np.argmax(np.abs(w) if discrete else w.real))
    return V[: 9 * n, k]


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_sample_period_margin_agrees_with_simulation(cfg, lin, rows, factor):
    T = factor * rows["deployment.sample_period"].data["bound"]
    mode = _least_stable(linear.sampled_matrix(lin, T), cfg.n, True)
    tr, dev = _run(cfg, lin, Deployment(control_period=T), t_end=30.0, h=0.01, mode=mode)
    st = {c.id: c for c in margin_checks(dataclasses.replace(cfg, deployment=Deployment(control_period=T)))}
    if factor < 1:
        assert dev[-1] / dev[0] < 1e-1 and st["deployment.sample_period"].status == "pass"
    else:
        assert (tr.run.status.value == "nonfinite" or dev[-1] / dev[0] > 1e2)
        assert st["deployment.sample_period"].status == "fail"


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_actuation_delay_margin_agrees_with_simulation(cfg, lin, rows, factor):
    """Continuous control, the command delayed (held over max_step = 10 ms, which adds about
    5 ms, 3% of the margin).  Started along the least stable mode of the delayed loop (its
    one-period map at 10 ms)."""
    tau = factor * rows["deployment.actuation_delay"].data["bound"]
    mode = _least_stable(linear.sampled_matrix(lin, 0.01, act_delay=tau), cfg.n, True)
    tr, dev = _run(cfg, lin, Deployment(actuation_delay=tau), t_end=20.0, h=0.01, mode=mode)
    grown = dev[-1] / np.max(dev[: len(dev) // 10])
    st = {c.id: c.status for c in margin_checks(dataclasses.replace(cfg, deployment=Deployment(actuation_delay=tau)))}
    if factor < 1:
        assert grown < 0.5 and st["deployment.actuation_delay"] == "pass", grown
    else:
        assert grown > 2 and st["deployment.actuation_delay"] == "fail", grown


def test_comm_delay_margin_is_finite_with_forgetting(rows):
    """The theorem of the infinite communication-delay margin (gamma = 0) does not extend:
    here a crossing at about 0.59 rad/s, about 2 s; the audit row says refuted."""
    r = rows["deployment.comm_delay"]
    assert not r.data["infinite"] and 1.0 < r.data["bound"] < 4.0
    assert r.evidence == "sampled"


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_comm_delay_margin_agrees_with_simulation(cfg, lin, rows, factor):
    """Continuous control, every message ``factor`` times the margin late (exchanged every
    sensing_period = max_step = 50 ms: 6,000 steps).  The crossing mode is slow (0.59 rad/s): 10% above the margin it grows
    by about 0.26 %/s, so the run is 300 s and the test compares its late trend."""
    tau = factor * rows["deployment.comm_delay"].data["bound"]
    A = lin.continuous()
    mode = _least_stable(A, cfg.n, False)
    dep = Deployment(comm_delay=(tau, tau), sensing_period=0.05)
    tr, dev = _run(cfg, lin, dep, t_end=300.0, h=0.05, mode=mode)
    assert tr.deployment["radio_period"] == 0.05
    t = tr.t
    late = dev[t >= 250].max() / dev[(t >= 100) & (t < 150)].max()
    st = {c.id: c.status for c in margin_checks(dataclasses.replace(cfg, deployment=Deployment(comm_delay=(tau, tau))))}
    if factor < 1:
        assert late < 1.0 and st["deployment.comm_delay"] == "pass", late
    else:
        assert late > 1.2 and st["deployment.comm_delay"] == "fail", late


def test_rows_say_the_equilibrium_is_biased_and_the_audit_refutes_the_extension(cfg, rows):
    from hyswarm.deployment.audit import audit_rows

    d = rows["deployment.linearisation"].detail
    assert "biased equilibrium" in d and "steady bias" in d
    audit = {c.id: c for c in audit_rows(cfg, rows)}
    row = audit["deployment.audit.comm_delay_gamma"]
    assert row.data["obligation"] == "refuted" and "counterexample" in row.detail
    # gamma = 0: no such row (the theorem covers it)
    cfg0 = config_from_dict(tomllib.loads(TXT))
    assert "deployment.audit.comm_delay_gamma" not in {c.id for c in audit_rows(cfg0, rows)}
