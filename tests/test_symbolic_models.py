"""hyswarm.symbolic.models: compiled sympy models against the numeric implementations.

The compiled models are checked against hyswarm.controller (law (16), exact Psi-dot),
hyswarm.avoidance (S, D of (20)), hyswarm.consensus / hyswarm.consensus_tf (estimators (14),
(17), per-mode transfer functions and steady errors), against the plain numpy reference
hyswarm.symbolic.numeric (complex-step derivative of Psi), and the per-mode transfer functions
against the matrix transfer functions on random graphs.
"""

import numpy as np
import pytest

from hyswarm import controller
from hyswarm.symbolic import models, numeric

J2 = np.array([[0.0, -1.0], [1.0, 0.0]])


def _case(seed: int, n: int = 5) -> dict:
    rng = np.random.default_rng(seed)
    Wt = np.triu(rng.uniform(0.1, 1.0, size=(n, n)) * (rng.uniform(size=(n, n)) < 0.7), 1)
    Wt = Wt + Wt.T
    L = np.diag(Wt.sum(1)) - Wt
    Dl = rng.normal(size=(n, 5, 5))
    G = rng.normal(size=(5, 5))
    Dm = rng.normal(size=(n, 2, 2))
    return dict(
        p=rng.normal(size=(n, 2)),
        v=rng.normal(size=(n, 2)),
        w=rng.normal(size=(n, 5)),
        L=L,
        B=rng.normal(size=(n, 2, 2)),
        Delta=Dl + Dl.transpose(0, 2, 1),
        Gamma=G + G.T,
        fstar=rng.normal(size=5),
        fstar_dot=rng.normal(size=5),
        s=rng.normal(size=n),
        D=Dm + Dm.transpose(0, 2, 1),
        nu=0.3 + rng.uniform(),
        gamma=rng.uniform(),
    )


@pytest.mark.parametrize("seed", range(3))
def test_mode_n_acceleration_matches_controller(seed: int) -> None:
    c = _case(seed)
    x = c["w"] + numeric.phi(c["p"])
    got = models.agent_accel_fn("N")(
        c["p"], c["v"], x, c["fstar"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"]
    )
    want = controller.control_law(c["p"], c["v"], x, c["fstar"], c["B"], c["Gamma"], c["Delta"])
    # same formula evaluated in a different order: rounding of O(1e1) terms
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("mode", ["TLB", "TRB"])
def test_avoidance_modes_add_skew_and_brake(mode: str) -> None:
    c = _case(7)
    x = c["w"] + numeric.phi(c["p"])
    got = models.agent_accel_fn(mode)(
        c["p"],
        c["v"],
        x,
        c["fstar"],
        B=c["B"],
        Delta=c["Delta"],
        Gamma=c["Gamma"],
        S=c["s"],
        D=c["D"],
    )
    S = c["s"][:, None, None] * J2
    want = controller.control_law(c["p"], c["v"], x, c["fstar"], c["B"], c["Gamma"], c["Delta"])
    want = want + np.einsum("nij,nj->ni", S - c["D"], c["v"])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_psi_dot_model_matches_controller_and_complex_step(seed: int) -> None:
    c = _case(seed + 10)
    modes = ["N", "TLB", "TRB", "TLB", "N"]
    active = np.array([m != "N" for m in modes], dtype=float)[:, None, None]
    S = active * c["s"][:, None, None] * J2
    D = active * c["D"]
    got = models.psi_dot(
        c["p"], c["v"], c["w"], c["L"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"], nu=c["nu"],
        fstar=c["fstar"], fstar_dot=c["fstar_dot"], gamma=c["gamma"], modes=modes, S=c["s"], D=c["D"],
    )  # fmt: skip
    cs = numeric.psi_dot_complex_step(
        c["p"], c["v"], c["w"], c["L"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"], nu=c["nu"],
        fstar=c["fstar"], fstar_dot=c["fstar_dot"], gamma=c["gamma"], S=S, D=D,
    )  # fmt: skip
    pd, a, wd = numeric.closed_loop(
        c["p"], c["v"], c["w"], c["L"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"],
        fstar=c["fstar"], gamma=c["gamma"], S=S, D=D,
    )  # fmt: skip
    x = c["w"] + numeric.phi(c["p"])
    x_dot = wd + np.einsum("nij,nj->ni", numeric.dphi(c["p"]), c["v"])
    ctrl = controller.psi_dot(
        c["p"], c["v"], a, x, x_dot, c["fstar"], c["fstar_dot"], c["Gamma"], c["nu"]
    )
    scale = max(1.0, abs(cs))
    np.testing.assert_allclose(got, cs, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(got, ctrl, rtol=0, atol=1e-11 * scale)


def test_braking_removes_exactly_two_v_d_v() -> None:
    c = _case(3)
    kw = dict(
        B=c["B"],
        Delta=c["Delta"],
        Gamma=c["Gamma"],
        nu=c["nu"],
        fstar=c["fstar"],
        S=c["s"],
        D=c["D"],
    )
    base = models.psi_dot(c["p"], c["v"], c["w"], c["L"], **kw)
    for k in range(5):
        modes = ["N"] * 5
        modes[k] = "TRB"
        got = models.psi_dot(c["p"], c["v"], c["w"], c["L"], modes=modes, **kw)
        want = base - 2 * c["v"][k] @ c["D"][k] @ c["v"][k]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, abs(base)))


def test_estimator_error_model_matches_reference() -> None:
    c = _case(4)
    got = models.estimator_error_fn()(c["p"], c["v"], c["w"], c["L"], gamma=c["gamma"])
    _, _, wd = numeric.closed_loop(
        c["p"], c["v"], c["w"], c["L"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"],
        fstar=c["fstar"], gamma=c["gamma"],
    )  # fmt: skip
    y = np.einsum("nij,nj->ni", numeric.dphi(c["p"]), c["v"])
    np.testing.assert_allclose(got, wd + y - y.mean(axis=0), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["dynamic", "ramp", "pi"])
def test_mode_transfer_functions_match_matrix_forms(kind: str) -> None:
    import sympy as sp

    rng = np.random.default_rng(5)
    n, alpha, gamma, s0 = 6, 0.7, 0.4, 0.3 + 0.9j
    Wt = np.triu(rng.uniform(0.2, 1.5, size=(n, n)), 1)
    L = np.diag((Wt + Wt.T).sum(1)) - (Wt + Wt.T)
    H = models.mode_transfer_function(kind)
    syms = {str(x): x for x in H.free_symbols}
    f = sp.lambdify([syms[k] for k in sorted(syms)], H)
    lam, V = np.linalg.eigh(L)
    vals = {"s": s0, "alpha": alpha, "gamma": gamma}
    per_mode = [f(*[lk if k == "lambda" else vals[k] for k in sorted(syms)]) for lk in lam]
    spectral = (V * np.array(per_mode)) @ V.T
    eye = np.eye(n)
    if kind == "dynamic":
        matrix = s0 * np.linalg.inv(s0 * eye + L)
    elif kind == "ramp":
        G = s0**2 / (s0 + alpha) ** 2
        matrix = G * np.linalg.inv(G * eye + L)
    else:
        matrix = (s0 + gamma) * np.linalg.inv((s0 + gamma) * eye + L)
    np.testing.assert_allclose(spectral, matrix, rtol=0, atol=1e-12)


def test_unknown_mode_is_rejected() -> None:
    with pytest.raises(ValueError, match="mode"):
        models.agent_acceleration("X")
    with pytest.raises(ValueError, match="modes"):
        c = _case(0)
        models.psi_dot(c["p"], c["v"], c["w"], c["L"], B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"],
                       nu=1.0, fstar=c["fstar"], modes=["N"])  # fmt: skip


def test_ramp_error_model_holds_along_estimator_14() -> None:
    # network form of (14): (I+L) xdd = -2 alpha L xd - alpha^2 L x + zdd, z = phi(p)
    c = _case(8)
    rng = np.random.default_rng(8)
    n, alpha, L = 5, 0.8, c["L"]
    p, v, a = c["p"], c["v"], rng.normal(size=(n, 2))
    x, xd = rng.normal(size=(n, 5)), rng.normal(size=(n, 5))
    J = numeric.dphi(p)
    zd = np.einsum("nij,nj->ni", J, v)
    zdd = np.einsum("nij,nj->ni", J, a) + np.stack(
        [0 * v[:, 0], 0 * v[:, 0], 2 * v[:, 0] ** 2, 2 * v[:, 0] * v[:, 1], 2 * v[:, 1] ** 2], -1
    )
    xdd = np.linalg.solve(np.eye(n) + L, -2 * alpha * L @ xd - alpha**2 * L @ x + zdd)
    f = numeric.phi(p).mean(axis=0)
    e, ed, edd = x - f, xd - zd.mean(axis=0), xdd - zdd.mean(axis=0)
    res = models.ramp_error_fn()(p, v, a, e, ed, edd, L, alpha=alpha)
    np.testing.assert_allclose(res, 0.0, atol=1e-12)
    # and the residual sees a wrong acceleration (the Hessian terms matter)
    bad = models.ramp_error_fn()(p, np.zeros_like(v), a, e, ed, edd, L, alpha=alpha)
    assert np.abs(bad).max() > 1e-3


def test_avoidance_matrices_meet_22_and_the_mode_models() -> None:
    from hyswarm import avoidance

    c = _case(9)
    rng = np.random.default_rng(9)
    d = rng.uniform(0.05, 3.0, size=5)
    sigma = rng.choice([-1.0, 1.0], size=5)
    S = avoidance.gyro_matrix(d, sigma, 1.3)
    D = avoidance.brake_matrix(d, 0.7)
    np.testing.assert_allclose(S + S.transpose(0, 2, 1), 0.0, atol=0)
    assert np.linalg.eigvalsh(D).min() > 0
    modes = ["TLB" if s > 0 else "TRB" for s in sigma]
    kw = dict(B=c["B"], Delta=c["Delta"], Gamma=c["Gamma"], nu=c["nu"], fstar=c["fstar"])
    got = models.psi_dot(c["p"], c["v"], c["w"], c["L"], modes=modes, S=S[:, 1, 0], D=D, **kw)
    base = models.psi_dot(c["p"], c["v"], c["w"], c["L"], **kw)
    want = base - 2 * np.einsum("ni,nij,nj->", c["v"], D, c["v"])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, abs(base)))
    cs = numeric.psi_dot_complex_step(c["p"], c["v"], c["w"], c["L"], S=S, D=D, **kw)
    np.testing.assert_allclose(got, cs, rtol=0, atol=1e-11 * max(1.0, abs(cs)))


# --------------------------------------------------------------------------- hyswarm.consensus


def test_estimator_error_model_matches_consensus_pi_rhs() -> None:
    from hyswarm import consensus

    c = _case(12)
    z = numeric.phi(c["p"])
    zdot = np.einsum("nij,nj->ni", numeric.dphi(c["p"]), c["v"])
    wdot = consensus.pi_rhs(c["w"], c["L"], z, gamma=c["gamma"])
    got = models.estimator_error_fn()(c["p"], c["v"], c["w"], c["L"], gamma=c["gamma"])
    np.testing.assert_allclose(got, wdot + zdot - zdot.mean(axis=0), rtol=1e-12, atol=1e-12)


def test_ramp_error_model_matches_consensus_ramp_accel() -> None:
    from hyswarm import consensus

    c = _case(13)
    rng = np.random.default_rng(13)
    alpha, L = 1.3, c["L"]
    p, v, a = c["p"], c["v"], rng.normal(size=(5, 2))
    x, xd = rng.normal(size=(5, 5)), rng.normal(size=(5, 5))
    J = numeric.dphi(p)
    zd = np.einsum("nij,nj->ni", J, v)
    zdd = np.einsum("nij,nj->ni", J, a)
    zdd[:, 2:] += np.stack([2 * v[:, 0] ** 2, 2 * v[:, 0] * v[:, 1], 2 * v[:, 1] ** 2], -1)
    xdd = consensus.ramp_accel(x, xd, L, zdd, alpha=alpha)
    f = numeric.phi(p).mean(axis=0)
    res = models.ramp_error_fn()(
        p, v, a, x - f, xd - zd.mean(axis=0), xdd - zdd.mean(axis=0), L, alpha=alpha
    )
    np.testing.assert_allclose(res, 0.0, atol=1e-11)


@pytest.mark.parametrize("kind", ["dynamic", "ramp", "pi"])
def test_mode_transfer_functions_match_consensus_tf(kind: str) -> None:
    import sympy as sp

    from hyswarm import consensus_tf

    H = models.mode_transfer_function(kind)
    syms = {str(x): x for x in H.free_symbols}
    alpha, gamma = 0.9, 0.35
    for lam in (0.3, 1.0, 4.5):
        for s0 in (0.2 + 0.7j, -0.1 + 2.0j, 3.0 + 0j):
            vals = {"s": s0, "lambda": lam, "alpha": alpha, "gamma": gamma}
            sym_xz = complex(H.subs({syms[k]: vals[k] for k in syms}))
            h_xz = consensus_tf.mode_tf(lam, kind, alpha=alpha, gamma=gamma, which="xz")
            h_ez = consensus_tf.mode_tf(lam, kind, alpha=alpha, gamma=gamma, which="ez")
            # non-mean mode: the error is the estimate itself (P_k 1 = 0)
            np.testing.assert_allclose(complex(h_xz(s0)), sym_xz, rtol=1e-12)
            np.testing.assert_allclose(complex(h_ez(s0)), sym_xz, rtol=1e-12)
    assert sp.simplify(H.subs(syms["lambda"], 0)) == 1  # the mean passes unchanged


@pytest.mark.parametrize("kind", ["dynamic", "ramp", "pi"])
def test_symbolic_final_values_match_consensus_tf_steady_errors(kind: str) -> None:
    import sympy as sp

    from hyswarm import consensus_tf

    H = models.mode_transfer_function(kind)
    syms = {str(x): x for x in H.free_symbols}
    s = syms["s"]
    alpha, gamma = 0.8, 0.5
    for lam in (0.5, 2.0):
        sub = {
            syms[k]: v
            for k, v in (("lambda", lam), ("alpha", alpha), ("gamma", gamma))
            if k in syms
        }
        Hk = H.subs(sub)
        got = consensus_tf.steady_errors(lam, kind, alpha=alpha, gamma=gamma)
        for m, cls in enumerate(consensus_tf.INPUT_CLASSES):
            fv = sp.limit(s * Hk / s ** (m + 1), s, 0)  # unit input of order m: 1/s^(m+1)
            want = float("inf") if fv in (sp.oo, -sp.oo) else float(fv)
            np.testing.assert_allclose(got[cls], want, rtol=1e-12)
