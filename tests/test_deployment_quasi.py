"""Per-mode characteristic quasi-polynomials (hyswarm.deployment.quasi, sympy) against the
printed formulas of MODEL.md and against the loop transfer functions the margins use; and
the actuation-delay margin of (14) against simulation (issue 15)."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
import sympy as sp

import hyswarm
from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment, linear
from hyswarm.deployment import margins as mg
from hyswarm.deployment.checks import margin_checks
from hyswarm.deployment.quasi import closed_loop_mode_polynomial, estimator_mode_quasi_polynomial
from hyswarm.errors import ConfigError
from tests.test_deployment_margins import TXT


def test_forgetting_estimator_mode_gives_the_printed_steady_bias():
    r = estimator_mode_quasi_polynomial("pi")
    S = r["symbols"]
    s, d, lam, E, g = S["s"], S["d"], S["lambda"], S["E"], S["gamma"]
    assert sp.simplify(r["P"] - (s + g + d)) == 0 and sp.simplify(r["Q"] + (d - lam)) == 0
    tf = sp.simplify(r["x_over_z"].subs(E, 1))
    assert sp.simplify(tf - (s + g) / (s + g + lam)) == 0
    # MODEL.md: with gamma > 0 mode k of a static input is scaled by gamma / (gamma + lambda_k)
    assert sp.simplify(tf.subs(s, 0) - g / (g + lam)) == 0
    # a wrong print would be caught: e.g. lambda / (gamma + lambda)
    assert sp.simplify(tf.subs(s, 0) - lam / (g + lam)) != 0


def test_ramp_estimator_mode_is_the_printed_transfer_function_and_is_neutral():
    r = estimator_mode_quasi_polynomial("ramp")
    S = r["symbols"]
    s, d, lam, E, a = S["s"], S["d"], S["lambda"], S["E"], S["alpha"]
    printed = s**2 / ((1 + lam) * s**2 + 2 * a * lam * s + a**2 * lam)  # MODEL.md, (14)
    tf = sp.simplify(r["x_over_z"].subs(E, 1))
    assert sp.simplify(tf - printed) == 0
    G = s**2 / (s + a) ** 2  # H_xz = G (G I + L)^-1, per mode G / (G + lambda)
    assert sp.simplify(tf - G / (G + lam)) == 0
    wrong = s**2 / ((1 + lam) * s**2 + 2 * a * s + a**2 * lam)  # a misprint this test catches
    assert sp.simplify(tf - wrong) != 0
    # neutral: Q has the degree of P in s (the neighbours' accelerations are delayed too)
    assert sp.degree(r["Q"], s) == sp.degree(r["P"], s) == 2
    assert sp.simplify(r["Q"] + (d - lam) * (s + a) ** 2) == 0


# ----------------------------------------------------------------------------- closed loop

RNG = np.random.default_rng(3)


def _homogeneous(kind, gamma=0.0):
    """A 4-agent complete graph whose agents share J, Kv, Kx (and H): the loop decouples per
    Laplacian mode, so each eigenvalue of the code's G(i w) is a root of one mode's
    characteristic quasi-polynomial at E = 1/mu (independent derivations agree)."""
    n = 4
    p = np.array([0.7, -0.4])
    from hyswarm import moments

    J = moments.dphi(p[None])[0]
    Kv = np.array([[2.0, 0.3], [-0.1, 1.5]])
    G = np.diag([4.0, 3.0, 1.0, 1.0, 2.0])
    Kx = J.T @ G
    H = np.array([[0.6, 0.2], [0.2, -0.3]]) if gamma > 0 else None
    adj = np.ones((n, n)) - np.eye(n)
    L = np.diag(adj.sum(1)) - adj
    lam, U = np.linalg.eigh(L)
    rep = lambda M: np.broadcast_to(M, (n,) + M.shape).copy()  # noqa: E731
    lin = linear.Linearisation(rep(Kv), rep(Kx), rep(J), adj, adj.sum(1), lam, U,
                               np.zeros((n, 2)), G, gamma, None if H is None else rep(H),
                               1.0 if kind == "ramp" else None)  # fmt: skip
    return lin, Kv, Kx, J, H


def _rational(M):
    return [[sp.Rational(str(round(float(v), 12))) for v in row] for row in np.atleast_2d(M)]


@pytest.mark.parametrize("kind,gamma,delay", [("pi", 0.0, "actuation"), ("pi", 2.0, "actuation"),
                                              ("pi", 2.0, "comm"), ("ramp", 0.0, "actuation")])  # fmt: skip
def test_code_loop_functions_are_roots_of_the_symbolic_mode_polynomials(kind, gamma, delay):
    lin, Kv, Kx, J, H = _homogeneous(kind, gamma)
    s, E = sp.symbols("s E")
    modes = sorted(set(np.round(lin.lam, 9).tolist()))  # 0 and 4 (d = 3)
    fs = []
    for lk in modes:
        M = closed_loop_mode_polynomial(kind, _rational(Kv), _rational(Kx), _rational(J),
                                        H=None if H is None else _rational(H), gamma=gamma,
                                        alpha=1, delay=delay, d=3, lam=round(lk))  # fmt: skip
        fs.append(sp.lambdify((s, E), M, "numpy"))

    def residual(k, w, Ev, bad=False):
        """|det(sI - A(E))| relative to Hadamard's bound (the product of the row norms)."""
        M = np.asarray(fs[k](1j * w, -Ev if bad else Ev), dtype=complex)
        return abs(np.linalg.det(M)) / np.prod(np.linalg.norm(M, axis=1))

    loop = lin.actuation_loop if delay == "actuation" else lin.comm_loop
    for w in (0.3, 1.7, 6.0):
        for mu in np.linalg.eigvals(loop(np.array([w]))[0]):
            if abs(mu) < 1e-9:
                continue  # a zero of G: no finite delay factor
            res = [residual(k, w, 1.0 / mu) for k in range(len(modes))]
            assert min(res) < 1e-9, (w, mu, res)
    # and the test can fail: the delayed term with the wrong sign (E -> -E) is not satisfied
    worst = 0.0
    for mu in np.linalg.eigvals(loop(np.array([1.7]))[0]):
        if abs(mu) > 1e-9:
            worst = max(worst, min(residual(k, 1.7, 1.0 / mu, bad=True) for k in range(len(modes))))
    assert worst > 1e-6


# ----------------------------------------------------------------------------- (14)


@pytest.fixture(scope="module")
def ramp_cfg():
    return config_from_dict(tomllib.loads(TXT.replace('kind = "pi"', 'kind = "ramp"\nalpha = 1.0')))


@pytest.fixture(scope="module")
def ramp_rows(ramp_cfg):
    ideal = hyswarm.simulate(ramp_cfg, t_end=30.0, max_step=0.01, check_halving=False)
    return {c.id: c for c in margin_checks(ramp_cfg, ideal)}


def test_ramp_linearisation_keeps_its_mean_tracking_invariant(ramp_cfg):
    lin = linear.linearise(ramp_cfg)
    A = lin.continuous()
    ell = lin.invariants()
    assert ell.shape == (5, 12 * ramp_cfg.n)
    np.testing.assert_allclose(ell @ A, 0.0, atol=1e-12 * np.abs(A).max())
    assert np.sum(np.abs(np.linalg.eigvals(A)) < 1e-7) >= 5  # the conserved quantities
    assert lin.spectrum().real.max() < 0  # Hurwitz on the invariant subspace


def _ramp_equilibrium(ramp_rows):
    row = ramp_rows["deployment.actuation_delay"]
    at = next(e for e in ramp_rows["deployment.linearisation"].data["equilibria"]
              if e["at"] == row.data["at"])  # fmt: skip
    return row.data["bound"], np.array(at["p_eq"])


def _dde_generator(lin, tau, N=12):
    r"""Chebyshev collocation of the generator of the delay equation (Breda, Maset, Vermiglio):
    :math:`\dot z = A_0 z + B_u w(t, -\tau)`, :math:`w(t, \theta) = u(t + \theta)`,
    :math:`\partial_t w = \partial_\theta w`, :math:`w(t, 0) = Kz(t)`, on ``N + 1`` Chebyshev
    nodes of :math:`[-\tau, 0]`.  Built from :meth:`~hyswarm.deployment.linear.Linearisation.continuous`
    split into ``A_0 + B_u K`` (the delayed command's channel): no frequency analysis, no
    loop transfer function, so it checks the crossing-frequency margin independently."""
    n = lin.n
    A = lin.continuous()
    Kv, Kx, J = lin.blocks()
    L5 = lin.laplacian_kron()
    K = np.hstack([-Kv, -Kx, np.zeros((2 * n, 5 * n))])  # u = K z
    Bu = np.vstack([np.eye(2 * n), np.zeros((5 * n, 2 * n)),
                    np.linalg.solve(np.eye(5 * n) + L5, J)])  # v' = u^d, (I + L) x'' = .. + J v'
    A0 = A - Bu @ K
    x = np.cos(np.pi * np.arange(N + 1) / N)  # x_0 = 1: theta = 0
    c = np.r_[2.0, np.ones(N - 1), 2.0] * (-1.0) ** np.arange(N + 1)
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    D = (D - np.diag(D.sum(axis=1))) * (2.0 / tau)
    nz, nu = A0.shape[0], 2 * n
    M = np.zeros((nz + nu * N, nz + nu * N))
    M[:nz, :nz] = A0
    M[:nz, nz + nu * (N - 1):] = Bu  # node N is theta = -tau
    M[nz:, :nz] = np.kron(D[1:, :1], np.eye(nu)) @ K
    M[nz:, nz:] = np.kron(D[1:, 1:], np.eye(nu))
    return M


def test_ramp_actuation_margin_is_where_a_root_of_the_delay_equation_crosses(ramp_cfg, ramp_rows):
    """(14)'s crossing-frequency margin recomputed by another method: the rightmost root of the
    discretised delay equation is on the imaginary axis at the bound (at the margin's crossing
    frequency), in the left half-plane at 0.9x and in the right at 1.1x.  The discretisation
    has converged (N = 12 and 20 agree)."""
    b, p_eq = _ramp_equilibrium(ramp_rows)
    lin = linear.linearise(ramp_cfg, p_eq)
    m = mg.actuation_delay_margin(lin)
    assert m.bound == b
    w_c = m.omega
    right = {}
    for f in (0.9, 1.0, 1.1):
        for N in (12, 20):
            ev = np.linalg.eigvals(_dde_generator(lin, f * b, N))
            scale = float(np.max(np.abs(ev[np.abs(ev) < 1e3])))
            zero = np.abs(ev) < 1e-9 * scale
            assert zero.sum() == 5  # the conserved mean-tracking error (linear.invariants)
            right[f, N] = ev[~zero][np.argmax(ev[~zero].real)]
        assert right[f, 12] == pytest.approx(right[f, 20], rel=1e-9)
    at = right[1.0, 20]
    assert abs(at.real) <= 1e-8 * w_c and abs(abs(at.imag) - w_c) <= 1e-8 * w_c
    assert right[0.9, 20].real < -0.05 and right[1.1, 20].real > 0.05  # 1/s: -0.132, +0.129


def _ramp_perturbed(ramp_cfg, p_eq, tau, *, t_end=40.0, h=0.01, eps=1e-4, seed=0):
    """The deployed (14) loop from its equilibrium plus a small perturbation of every state.

    The engine starts (14) at ``x(0) = phi(p0)``, an O(1) estimate error (outside the
    linearisation's reach: from there the loop diverges even at 0.9x the bound, as the
    previous check's run from the scenario's start was not in the linear regime either), so
    the estimator state is given: ``x = f* + eps r``, ``x' = J v + eps r'`` with ``r``, ``r'``
    of zero mean (the conserved mean-tracking error zero, as at any real start)."""
    from hyswarm.deployment.sim import simulate_deployment

    rng = np.random.default_rng(seed)
    n = ramp_cfg.n
    J = linear.linearise(ramp_cfg, p_eq).J
    v0 = eps * rng.normal(size=(n, 2))
    r, rd = rng.normal(size=(2, n, 5))
    fs = np.asarray(ramp_cfg.reference.waypoints[-1].f)
    s0 = np.hstack([fs + eps * (r - r.mean(0)),
                    np.einsum("nkj,nj->nk", J, v0) + eps * (rd - rd.mean(0))])  # fmt: skip
    c = dataclasses.replace(ramp_cfg, deployment=Deployment(actuation_delay=tau))
    tr = simulate_deployment(c, t_end=t_end, max_step=h, p0=p_eq, v0=v0, record_every=0.02,
                             estimator0=s0)  # fmt: skip
    assert tr.run.status == "completed"
    dev = np.abs(tr.v).reshape(len(tr.t), -1).max(axis=1)
    return tr.t, dev


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_ramp_actuation_delay_margin_agrees_with_simulation(ramp_cfg, ramp_rows, factor):
    """Done-when for (14): 10% below the bound the perturbed loop settles and the row passes,
    10% above it grows and the row fails (largest |v| over the last 5 s against the first 5 s;
    the linear growth rates are -0.132 and +0.129 1/s: measured x0.005 and x78 over 35 s).
    max_step 0.01: the delayed command is read from the dense output (fourth order)."""
    b, p_eq = _ramp_equilibrium(ramp_rows)
    t, dev = _ramp_perturbed(ramp_cfg, p_eq, factor * b)
    grown = dev[t >= t[-1] - 5.0].max() / dev[t <= 5.0].max()
    c = dataclasses.replace(ramp_cfg, deployment=Deployment(actuation_delay=factor * b))
    status = {k.id: k.status for k in margin_checks(c)}["deployment.actuation_delay"]
    if factor < 1:
        assert grown < 0.1 and status == "pass"
        return
    assert grown > 10 and status == "fail"
    # the simulation applies the delay it claims: its growth rate is the delay equation's
    # (measured 0.1338 against 0.1297 1/s; the command held over max_step, the old loop,
    # grew at 0.159 at max_step 0.005: its hold is another h/2 of delay)
    ev = np.linalg.eigvals(_dde_generator(linear.linearise(ramp_cfg, p_eq), factor * b))
    sigma = float(ev.real.max())

    def env(a):
        return dev[(t >= a) & (t <= a + 5.0)].max()

    rate = math.log(env(t[-1] - 5.0) / env(t[-1] - 15.0)) / 10.0
    assert rate == pytest.approx(sigma, rel=0.1), (rate, sigma)


def test_ramp_sampled_and_delayed_messages_are_refused_and_said_undefined(ramp_cfg, ramp_rows):
    for key in ("sample_period", "comm_delay"):
        r = ramp_rows[f"deployment.{key}"]
        assert r.status == "info" and "not defined" in r.detail and "neutral" in r.detail
    for sec in ({"control_period": 0.01}, {"comm_delay": 0.01}, {"packet_loss": 0.1},
                {"position_noise": 0.01}):  # fmt: skip
        raw = dict(ramp_cfg.raw)
        raw["deployment"] = sec
        with pytest.raises(ConfigError, match="deployment"):
            config_from_dict(raw)
    raw = dict(ramp_cfg.raw)
    raw["deployment"] = {"actuation_delay": 0.05, "accel_max": 5.0}
    assert config_from_dict(raw).deployment.actuation_delay == 0.05
