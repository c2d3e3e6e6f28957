"""Tests for hyswarm.certificates.gain_condition: the Psi-decrease condition behind (19)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hyswarm.certificates.gain_condition import (
    _own_block,
    gain_condition,
    gain_condition_check,
    minimal_delta,
    psi_block,
    psi_counterexample,
    psi_dot_fd,
)

GAMMA = np.diag([1.0, 1.5, 0.5, 0.7, 0.5])
NU = 1.0
M = (1 + NU) * np.eye(5) - GAMMA


def _complete(n: int) -> np.ndarray:
    return n * np.eye(n) - np.ones((n, n))


def _state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = rng.normal(size=(n, 2))
    v = rng.normal(size=(n, 2))
    e = rng.normal(size=(n, 5))
    e -= e.mean(axis=0)  # sum_i e_i = 0 (sum_i w_i = 0 for gamma = 0)
    ph = np.stack([p[:, 0], p[:, 1], p[:, 0] ** 2, p[:, 0] * p[:, 1], p[:, 1] ** 2], -1)
    w = ph.mean(axis=0) + e - ph  # x_i = f + e_i
    return p, v, w


def test_block_matches_symbolic_helper_and_own() -> None:
    from hyswarm.symbolic.conditions import psi_condition_matrix

    d = np.random.default_rng(0).normal(size=(3, 5, 5))
    d = d @ np.swapaxes(d, -1, -2)
    a = psi_condition_matrix(d, GAMMA, NU, 0.7, 0.3)
    np.testing.assert_allclose(psi_block(d, GAMMA, NU, 0.7, 0.3), a, atol=0)
    np.testing.assert_allclose(_own_block(d, GAMMA, NU, 0.7, 0.3), a, atol=0)


def test_psi_dot_identity_against_finite_differences() -> None:
    # the reconstructed identity of MODEL.md, checked against an independent vector field
    rng = np.random.default_rng(1)
    n = 6
    adj = np.ones((n, n)) - np.eye(n)
    adj[4, 5] = adj[5, 4] = 0.0  # complete graph minus one edge
    lap = np.diag(adj.sum(axis=1)) - adj
    b = rng.normal(size=(n, 2, 2)) + 2 * np.eye(2)
    dl = rng.normal(size=(n, 5, 5))
    dl = dl @ np.swapaxes(dl, -1, -2) * 0.1
    f_star = rng.normal(size=5)
    for _ in range(3):
        p, v, w = _state(n, rng)
        got = psi_dot_fd(p, v, w, f_star=f_star, Gamma=GAMMA, B=b, Delta=dl, L=lap, nu=NU)
        ph = np.stack([p[:, 0], p[:, 1], p[:, 0] ** 2, p[:, 0] * p[:, 1], p[:, 1] ** 2], -1)
        e = w + ph - ph.mean(axis=0)
        dp = np.zeros((n, 5, 2))
        dp[:, 0, 0] = dp[:, 1, 1] = 1
        dp[:, 2, 0], dp[:, 3, 0], dp[:, 3, 1], dp[:, 4, 1] = (
            2 * p[:, 0],
            p[:, 1],
            p[:, 0],
            2 * p[:, 1],
        )
        y = np.einsum("nij,nj->ni", dp, v)
        pred = (
            -np.einsum("ni,nij,nj->", v, b + np.swapaxes(b, 1, 2), v)
            - 2 * np.einsum("ni,nij,nj->", y, dl, y)
            - 2 * (1 + NU) * np.trace(e.T @ lap @ e)
            + 2 * np.einsum("ni,ij,nj->", e, M, y)
        )
        # central difference, h = 1e-6: relative error ~1e-8 on O(10-100) values
        np.testing.assert_allclose(got, pred, rtol=1e-6, atol=1e-6)


def test_condition_passes_above_threshold_and_bound_19_holds() -> None:
    lam2 = 0.8
    dl = 1.5 * M @ M / (2 * 2 * lam2)  # 1.5 x the eps = 2 lambda2 Schur bound
    res = gain_condition(dl, GAMMA, lam2, nu=NU)
    assert res.status == "pass" and res.margin is not None and res.margin > 1e-3
    # (19) at random states of a graph with lambda2 >= 0.8 (complete graph, n=5: lambda2 = 5)
    rng = np.random.default_rng(3)
    n = 5
    lap = _complete(n)
    b = np.broadcast_to(2 * np.eye(2), (n, 2, 2))
    dls = np.broadcast_to(dl, (n, 5, 5))
    for _ in range(5):
        p, v, w = _state(n, rng)
        pd = psi_dot_fd(p, v, w, f_star=np.zeros(5), Gamma=GAMMA, B=b, Delta=dls, L=lap, nu=NU)
        ph = np.stack([p[:, 0], p[:, 1], p[:, 0] ** 2, p[:, 0] * p[:, 1], p[:, 1] ** 2], -1)
        e = w + ph - ph.mean(axis=0)
        rhs = -np.sum(4 * v * v) - NU * res.eps * np.sum(e * e)
        assert pd <= rhs + 1e-6 * max(1.0, abs(rhs))


def test_condition_without_delta_fails_with_a_violating_state() -> None:
    rng = np.random.default_rng(5)
    n = 6
    p = rng.normal(size=(n, 2))
    lap = _complete(n)
    chk = gain_condition_check(
        np.zeros((n, 5, 5)),
        GAMMA,
        5.0,
        nu=NU,
        p=p,
        L=lap,
        B=np.broadcast_to(2 * np.eye(2), (n, 2, 2)),
    )
    assert chk.status == "fail"
    cex = chk.data["counterexample"]
    # replay: dPsi/dt + sum v^T (B + B^T) v > 0 at the returned state
    pd = psi_dot_fd(
        np.asarray(cex["p"]),
        np.asarray(cex["v"]),
        np.asarray(cex["w"]),
        f_star=np.asarray(cex["f_star"]),
        Gamma=GAMMA,
        B=np.broadcast_to(2 * np.eye(2), (n, 2, 2)),
        Delta=np.zeros((n, 5, 5)),
        L=lap,
        nu=NU,
    )
    assert pd + 4 * np.sum(np.asarray(cex["v"]) ** 2) > 0
    w = np.asarray(cex["w"])
    assert np.allclose(w.sum(axis=0), 0.0, atol=1e-9)  # sum e_i = 0 <=> sum w_i = 0


def test_condition_at_limit_threshold_is_inconclusive() -> None:
    lam2 = 0.8
    dl = M @ M / (2 * 2 * (1 + NU) * lam2)  # the eps -> 0 infimum: Q singular for every eps > 0
    res = gain_condition(dl, GAMMA, lam2, nu=NU)
    assert res.status == "inconclusive"
    n = 5
    chk = gain_condition_check(
        np.broadcast_to(dl, (n, 5, 5)),
        GAMMA,
        lam2,
        nu=NU,
        p=np.random.default_rng(0).normal(size=(n, 2)),
        L=_complete(n),
        B=np.broadcast_to(2 * np.eye(2), (n, 2, 2)),
    )
    assert chk.status == "inconclusive"


def test_gamma_equal_one_plus_nu_needs_no_delta() -> None:
    assert gain_condition(np.zeros((5, 5)), 2.0 * np.eye(5), 0.3, nu=1.0).status == "pass"
    # with nu fixed elsewhere the cross term is back and the LMI fails
    assert gain_condition(np.zeros((5, 5)), 2.0 * np.eye(5), 0.3, nu=1.5).status == "inconclusive"


@pytest.mark.parametrize("eps", [0.1, 1.6])
def test_minimal_delta_closed_form(eps: float) -> None:
    lam2 = 0.8
    c = 2 * (1 + NU) * lam2 - NU * eps
    d, _, info = minimal_delta(GAMMA, lam2, nu=NU, eps=eps)
    assert info.ok and d is not None
    # Loewner-least element M^T M / (2c); solver accuracy ~1e-7
    np.testing.assert_allclose(d, M.T @ M / (2 * c), atol=1e-6)
    ds, _, _ = minimal_delta(GAMMA, lam2, nu=NU, eps=eps, structure="scalar")
    assert ds is not None
    np.testing.assert_allclose(ds[0, 0], np.linalg.eigvalsh(M.T @ M)[-1] / (2 * c), rtol=1e-6)
    # just above passes, just below does not, at that eps
    assert gain_condition(d * 1.01 + 1e-9 * np.eye(5), GAMMA, lam2, nu=NU, eps=eps).status == "pass"
    assert gain_condition(d * 0.99, GAMMA, lam2, nu=NU, eps=eps).status == "inconclusive"


def test_paper_schur_bound_matches_symbolic_delta_lower_bound() -> None:
    from hyswarm.symbolic.conditions import delta_lower_bound

    lam2 = 0.6
    eps = 2 * lam2
    d, _, _ = minimal_delta(GAMMA, lam2, nu=NU, eps=eps)
    assert d is not None
    np.testing.assert_allclose(d, delta_lower_bound(GAMMA, NU, eps), atol=1e-6)


def test_counterexample_none_when_condition_holds() -> None:
    lam2 = 5.0
    n = 5
    dl = 2.0 * M @ M / (2 * 2 * lam2)
    cex = psi_counterexample(
        np.random.default_rng(2).normal(size=(n, 2)),
        _complete(n),
        B=np.broadcast_to(2 * np.eye(2), (n, 2, 2)),
        Delta=np.broadcast_to(dl, (n, 5, 5)),
        Gamma=GAMMA,
        nu=NU,
    )
    assert cex is None


def test_forgetting_factor_makes_the_check_inconclusive() -> None:
    # the derivation of (19) needs gamma = 0; with gamma > 0 nothing is claimed either way
    chk = gain_condition_check(np.zeros((5, 5)), 2.0 * np.eye(5), 0.5, nu=1.0, gamma=0.1)
    assert chk.status == "inconclusive"


def test_non_symmetric_delta_is_judged_by_its_symmetric_part() -> None:
    # Delta = (e1 + e2) e1^T kills e2..e5, but y^T Delta y = y1 (y1 + y2) < 0 at y = (1, -2, 0..):
    # with M = 0 (Gamma = (1+nu) I, e = 0) that is dPsi/dt + sum v^T(B+B^T)v = -2 y^T Delta y > 0.
    d = np.zeros((5, 5))
    d[0, 0] = d[1, 0] = 1.0
    y = np.array([1.0, -2.0, 0.0, 0.0, 0.0])
    assert y @ d @ y < 0
    res = gain_condition(d, 2.0 * np.eye(5), 0.3, nu=1.0)
    assert res.status == "inconclusive"
    assert res.margin is not None and res.margin < 0


def test_inaccurate_solver_is_never_a_pass(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import importlib
    from dataclasses import replace

    G = importlib.import_module("hyswarm.certificates.gain_condition")
    lam2 = 0.8
    dl = 1.5 * M @ M / (2 * 2 * lam2)
    assert gain_condition(dl, GAMMA, lam2, nu=NU).status == "pass"
    real = G.solve
    monkeypatch.setattr(
        G, "solve", lambda prob, **kw: replace(real(prob, **kw), status="optimal_inaccurate")
    )
    res = gain_condition(dl, GAMMA, lam2, nu=NU)
    assert res.margin is not None and res.margin > 1e-3
    assert res.status == "inconclusive"


# --------------------------------------------------------------------------- exact re-check


def _cfg(gamma: float | list[float], delta: float | list[float], nu: float, **kw: object):
    from hyswarm.config import config_from_dict

    data = {
        "swarm": {"n": 6, "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 3,
                                      "min_separation": 0.3}},
        "network": {"topology": kw.get("topology", "complete"), **(
            {"radius": 100.0} if kw.get("topology") == "radius" else {})},
        "estimator": {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 2.0, "Delta": delta, "Gamma": gamma, "nu": nu},
        "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 1.0,
                                     "theta": 0.0}]},
        "sim": {"t_end": 1.0, "max_step": 0.01},
    }  # fmt: skip
    return config_from_dict(data)


def _psi_check(cfg):
    from hyswarm.certificates import run_checks

    (c,) = [c for c in run_checks(cfg) if c.id == "gains.psi_decrease"]
    return c


@pytest.mark.parametrize("topology", ["complete", "radius"])
def test_boundary_design_gamma_is_one_plus_nu_passes_with_exact_evidence(topology: str) -> None:
    # Gamma = (1+nu)I, Delta = 0: M = 0, Q_i = diag(0, cI) is singular PSD -> a proof
    c = _psi_check(_cfg(2.0, 0.0, 1.0, topology=topology))
    assert (c.status, c.evidence) == ("pass", "exact" if topology == "complete" else "interval")
    assert c.is_proof
    # decimals as written: 1.1 = 1 + 0.1 exactly, although not in binary floating point
    c = _psi_check(_cfg(1.1, 0.0, 0.1))
    assert (c.status, c.evidence) == ("pass", "exact")


@pytest.mark.parametrize("g", [2.0000000000001, 1.9999999999999, 2.0000001])
def test_just_beyond_the_boundary_is_not_an_exact_pass(g: float) -> None:
    # issue 12.5: Q_i's smallest eigenvalue is about -1e-28; the float re-check said pass
    c = _psi_check(_cfg(g, 0.0, 1.0))
    assert c.status != "pass"
    assert c.data["exact"]["status"] == "not_psd"


def test_delta_at_the_exact_threshold_and_just_above() -> None:
    # Delta_mu at exactly M^2 / (4 (1+nu) lambda2) leaves only eps = 0: not a pass of (19);
    # a little above it passes with exact evidence.  Complete graph n = 6: lambda2 = 6.
    from hyswarm.certificates.rigorous_checks import psi_exact

    m = 2.0 - 10.0  # Gamma_mu = 10, nu = 1
    gam = np.diag([10.0, 10.0, 2.0, 2.0, 2.0])
    thr = Fraction(int(m * m)) / (4 * 2 * 6)  # 64/48 = 4/3
    d_at = np.diag([float(thr)] * 2 + [0.0] * 3)
    res = psi_exact(d_at, gam, 1.0, 6, eps_candidates=[1e-6])
    # float(4/3) rounds below 4/3 as a decimal: below the threshold, refuted
    assert res.status in ("not_psd", "eps0")
    assert not res.proved
    d_above = np.diag([1.3334] * 2 + [0.0] * 3)
    assert psi_exact(d_above, gam, 1.0, 6, eps_candidates=[1e-6]).proved
    d_below = np.diag([1.3333] * 2 + [0.0] * 3)
    assert psi_exact(d_below, gam, 1.0, 6).status == "not_psd"


def test_exact_threshold_is_exactly_eps0() -> None:
    from hyswarm.certificates.rigorous_checks import psi_exact

    # Gamma_mu = 4, nu = 1: M = -2, threshold 4 / (4*2*lambda2) with lambda2 = 1/2 -> 1 exactly
    gam = np.diag([4.0, 4.0, 2.0, 2.0, 2.0])
    d = np.diag([1.0, 1.0, 0.0, 0.0, 0.0])
    assert psi_exact(d, gam, 1.0, Fraction(1, 2), eps_candidates=[1e-3]).status == "eps0"
    d2 = np.diag([1.0000001, 1.0000001, 0.0, 0.0, 0.0])
    assert psi_exact(d2, gam, 1.0, Fraction(1, 2), eps_candidates=[1e-9]).proved


def test_exact_block_agrees_with_the_float_block() -> None:
    from hyswarm.certificates.rigorous_checks import psi_matrix_exact
    from hyswarm.rigorous.exact import matrix

    rng = np.random.default_rng(5)
    d = rng.normal(size=(5, 5))
    d = d @ d.T
    q = psi_matrix_exact(matrix(d), matrix(GAMMA), Fraction(NU), Fraction(0.7), Fraction(0.3))
    np.testing.assert_allclose(np.array(q, dtype=float), psi_block(d, GAMMA, NU, 0.7, 0.3),
                               rtol=1e-15, atol=1e-15)  # fmt: skip


def test_messages_state_the_exact_threshold_and_a_matrix() -> None:
    # issue 12.4: the eps -> 0 threshold M^TM/(4(1+nu)lambda2), and the smallest Delta as a
    # matrix (list of lists in data), not a trace
    c = _psi_check(_cfg([5.0, 5.0, 2.0, 2.0, 2.0], 0.0, 1.0))
    assert c.status != "pass"
    thr = np.array(c.data["delta_threshold"])
    assert thr.shape == (5, 5)
    lam = c.data["lam2_lower"]  # the certified bound, just below lambda2 = 6
    assert 6 * (1 - 1e-5) < lam <= 6
    np.testing.assert_allclose(thr[0, 0], 9.0 / (4 * 2 * lam), rtol=1e-12)
    dmin = c.data["min_delta_at_eps_2lam2"]
    assert isinstance(dmin, list) and len(dmin) == 5 and all(len(r) == 5 for r in dmin)
    np.testing.assert_allclose(dmin[0][0], 9.0 / (4 * lam), rtol=1e-12)  # M^TM/(2 eps), eps=2lam2
    assert "M^TM/(4(1+nu)lambda2)" in c.detail and "[" in c.detail


# --------------------------------------------------------------------------- scale invariance


def _scaled_design(k: int, factor: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    r"""The same design with time rescaled by c = 10^k: B, Delta scale as c, Gamma and
    (1+nu) as c^2, lambda2 (a consensus rate) as c; then Q_i(c) is congruent to c^{3/2}...
    i.e. diag(c^{1/2} I, c^{3/2} I) Q_i diag(c^{1/2} I, c^{3/2} I) with eps scaled so that
    nu eps scales as c^3, and its sign is the same.  ``factor`` places Delta relative to the
    exact threshold M^TM/(4(1+nu)lambda2) (1.1: above, 0.9: below)."""
    c = float(f"1e{k}")
    c2 = float(f"1e{2 * k}")
    a, lam = 2.0e6, 6.0  # 1 + nu at c = 1 (so nu > 0 down to c = 1e-3)
    g = np.array([1.5, 0.7, 0.5, 1.2, 0.9]) * a  # M = (1+nu) - Gamma != 0 on every row
    thr = (a - g) ** 2 / (4 * a * lam)
    gamma = np.diag(g * c2)
    delta = np.diag(factor * thr * c)
    return delta, gamma, a * c2 - 1.0, lam * c


@given(st.integers(-3, 6), st.sampled_from([1.1, 0.9, 3.0, 0.3]))
@settings(max_examples=12, deadline=None)
def test_same_design_at_every_power_of_ten_gets_the_same_verdict(k: int, factor: float) -> None:
    base = gain_condition_check(*_scaled_design(0, factor)[:2], _scaled_design(0, factor)[3],
                                nu=_scaled_design(0, factor)[2])  # fmt: skip
    d, g, nu, lam = _scaled_design(k, factor)
    got = gain_condition_check(d, g, lam, nu=nu)
    assert (got.status, got.evidence) == (base.status, base.evidence)
    assert got.status == ("pass" if factor > 1 else "inconclusive")
    assert got.data["exact"]["status"] == ("psd" if factor > 1 else "not_psd")


@pytest.mark.parametrize("k", [-3, 0, 3, 6])
def test_boundary_design_is_a_proof_at_every_representable_scale(k: int) -> None:
    # Gamma = (1+nu)I, Delta = 0, written as decimals at scale 10^k
    c2 = float(f"1e{2 * k}")
    one_plus_nu = 2e6 * c2 if k < 0 else 2.0 * c2
    nu = float(repr(one_plus_nu - 1.0))
    if Fraction(repr(nu)) + 1 != Fraction(repr(one_plus_nu)):
        pytest.fail(f"test design not representable at k={k}")
    c = gain_condition_check(np.zeros((5, 5)), one_plus_nu * np.eye(5), 6.0 * float(f"1e{k}"),
                             nu=nu, lam2_evidence="exact")  # fmt: skip
    assert (c.status, c.evidence) == ("pass", "exact")
