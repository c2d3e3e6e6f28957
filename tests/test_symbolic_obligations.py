"""Numeric re-checks of the audit's findings, with code independent of the obligations.

Every *refuted* obligation: its reported counterexample is re-evaluated here with
hyswarm.moments / hyswarm.controller / scipy.  Every *conditional* one: a case inside the
condition satisfies the claim and a case outside violates it.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from hyswarm import controller, moments
from hyswarm.symbolic import run_audit
from hyswarm.symbolic.conditions import delta_lower_bound, psi_condition_margin

J2 = np.array([[0.0, -1.0], [1.0, 0.0]])
REFUTED = ["eq11", "eq12", "eq14.input", "eq17.bias", "eq19", "eq19.delta0", "eq19.gamma",
           "eq19.ramp", "eq19.sumw"]  # fmt: skip


@pytest.fixture(scope="module")
def refuted() -> dict:
    obs = run_audit(REFUTED)
    return {o.id: o for o in obs}


def _edge(a: float = 1.0) -> np.ndarray:
    return a * np.array([[1.0, -1.0], [-1.0, 1.0]])


def psi_dot_ctrl(
    p, v, w, L, *, B, Delta, Gamma, nu, fstar, fstar_dot=None, gamma=0.0, S=None, D=None
):
    """Psi-dot via hyswarm.controller (law (16) + avoidance, estimator (17) written out here)."""
    p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
    n = p.shape[0]
    Bm = np.broadcast_to(np.asarray(B, dtype=float), (n, 2, 2))
    Dl = np.broadcast_to(
        np.asarray(Delta, dtype=float) * (np.eye(5) if np.ndim(Delta) == 0 else 1), (n, 5, 5)
    )
    x = w + moments.phi(p)
    a = controller.control_law(p, v, x, fstar, Bm, Gamma, Dl)
    if S is not None:
        a = a + np.einsum("nij,nj->ni", S - D, v)
    x_dot = -gamma * w - L @ x + np.einsum("nij,nj->ni", moments.dphi(p), v)
    fsd = np.zeros(5) if fstar_dot is None else fstar_dot
    return controller.psi_dot(p, v, a, x, x_dot, fstar, fsd, Gamma, nu)


def bound19(v, e, B, nu, eps):
    v = np.asarray(v)
    Bm = np.broadcast_to(np.asarray(B, dtype=float), (v.shape[0], 2, 2))
    return -float(np.einsum("ni,nij,nj->", v, Bm + Bm.transpose(0, 2, 1), v)) - nu * eps * float(
        np.sum(e * e)
    )


def errors(p, w):
    return w + moments.phi(p) - moments.swarm_moments(p)


# --------------------------------------------------------------------------- section 3


def printed_11(f, th):
    mx, my, m2x, mxy, m2y = f
    c, s = math.cos(th), math.sin(th)
    return (m2x - mx**2) * c * c + (m2y - my**2) * s * s + (-mx * my + mxy) * s * s


def fixed_11(f, th):
    mx, my, m2x, mxy, m2y = f
    c, s = math.cos(th), math.sin(th)
    return (m2x - mx**2) * c * c + (m2y - my**2) * s * s + (mxy - mx * my) * math.sin(2 * th)


def printed_12(f, th, sin2=False):
    mx, my, m2x, mxy, m2y = f
    c, s = math.cos(th), math.sin(th)
    k = math.sin(2 * th) if sin2 else s * s
    return (m2y - my**2) * c * c + (m2x - mx**2) * s * s + (-mx * my - mxy) * k


def fixed_12(f, th):
    mx, my, m2x, mxy, m2y = f
    c, s = math.cos(th), math.sin(th)
    return (m2y - my**2) * c * c + (m2x - mx**2) * s * s - (mxy - mx * my) * math.sin(2 * th)


def _shape_cloud(mu, th, a1, a2):
    rng = np.random.default_rng(0)
    r = rng.normal(size=(40, 2))
    r -= r.mean(axis=0)
    evals, evecs = np.linalg.eigh(r.T @ r / len(r))
    r = r @ evecs / np.sqrt(evals)  # whitened, principal axes = coordinate axes
    r = r * np.sqrt([a1, a2])
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    return np.asarray(mu) + r @ R.T


def test_eq11_counterexample(refuted) -> None:
    ce = refuted["eq11"].data["counterexample"]
    f = moments.swarm_moments(_shape_cloud(ce["mu"], ce["theta"], ce["a1"], ce["a2"]))
    assert abs(printed_11(f, ce["theta"]) - ce["a1"]) > 0.1
    np.testing.assert_allclose(printed_11(f, ce["theta"]), ce["a1_printed"], rtol=1e-9)
    np.testing.assert_allclose(fixed_11(f, ce["theta"]), ce["a1"], rtol=1e-12)


def test_eq12_counterexample_also_with_sin2theta(refuted) -> None:
    ce = refuted["eq12"].data["counterexample"]
    f = moments.swarm_moments(_shape_cloud(ce["mu"], ce["theta"], ce["a1"], ce["a2"]))
    assert abs(printed_12(f, ce["theta"]) - ce["a2"]) > 0.1
    assert abs(printed_12(f, ce["theta"], sin2=True) - ce["a2"]) > 0.1
    np.testing.assert_allclose(fixed_12(f, ce["theta"]), ce["a2"], rtol=1e-12)


def theta_10(f):
    mx, my, m2x, mxy, m2y = f
    return 0.5 * math.atan(2 * (mxy - mx * my) / (m2x - mx**2 - m2y + my**2))


@pytest.mark.parametrize("theta", [-0.7, -0.2, 0.1, 0.6])
def test_eq10_inside_condition_recovers_theta(theta) -> None:
    f = moments.swarm_moments(_shape_cloud([1.0, -2.0], theta, 3.0, 1.0))
    np.testing.assert_allclose(theta_10(f), theta, atol=1e-12)


@pytest.mark.parametrize("theta", [0.9, 1.3, -1.0])
def test_eq10_outside_condition_returns_the_other_axis(theta) -> None:
    f = moments.swarm_moments(_shape_cloud([1.0, -2.0], theta, 3.0, 1.0))
    got = theta_10(f)
    assert abs(got - theta) > 0.5
    np.testing.assert_allclose(abs(got - theta), math.pi / 2, atol=1e-12)


def test_eq6_inside_and_outside() -> None:
    rng = np.random.default_rng(3)
    d = rng.normal(size=(15, 2)) @ np.array([[1.0, 0.6], [0.0, 0.4]])
    d -= d.mean(axis=0)
    th = 0.5 * math.atan(2 * np.sum(d[:, 0] * d[:, 1]) / np.sum(d[:, 0] ** 2 - d[:, 1] ** 2))
    rel = moments.relative_coordinates(d, [0.0, 0.0], th)
    np.testing.assert_allclose(np.sum(rel[:, 0] * rel[:, 1]), 0.0, atol=1e-12)
    square = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    with np.errstate(invalid="ignore"):
        ratio = np.float64(2 * np.sum(square[:, 0] * square[:, 1])) / np.float64(
            np.sum(square[:, 0] ** 2 - square[:, 1] ** 2)
        )
    assert math.isnan(0.5 * math.atan(ratio))


# --------------------------------------------------------------------------- section 4


def test_eq14_input_counterexample(refuted) -> None:
    ce = refuted["eq14.input"].data["counterexample"]
    zdd = moments.phi_ddot(np.array([ce["p"]]), np.array([ce["v"]]), np.array([ce["a"]]))[0]
    accel_part = moments.dphi(np.array([ce["p"]]))[0] @ np.array(ce["a"])
    assert np.abs(zdd - accel_part).max() > 1.0
    np.testing.assert_allclose(zdd, ce["zdd"], atol=1e-5)  # the obligation used a 2nd difference


def test_eq17_bias_counterexample(refuted) -> None:
    ce = refuted["eq17.bias"].data["counterexample"]
    L, g, z = np.array(ce["L"]), ce["gamma"], np.array(ce["z"])
    A = g * np.eye(len(z)) + L
    # w(t) = -(I - e^{-At}) A^{-1} L z  (w(0) = 0)
    w40 = -(np.eye(len(z)) - expm(-A * 40.0)) @ np.linalg.solve(A, L @ z)
    x40 = w40 + z
    assert np.abs(x40 - z.mean()).max() > 0.1
    lam, V = np.linalg.eigh(L)
    pred = (V * (g / (g + lam))) @ V.T @ z
    np.testing.assert_allclose(x40, pred, atol=1e-12)


def _ramp_network(n, L, z_of_t, zd_of_t, x0, t_end):
    sol = solve_ivp(lambda t, x: -L @ x + zd_of_t(t), (0, t_end), x0, rtol=1e-10, atol=1e-12)
    return sol.y[:, -1] - z_of_t(t_end).mean()


def _path(n):
    A = np.diag(np.ones(n - 1), 1)
    A = A + A.T
    return np.diag(A.sum(1)) - A


def test_eq13_steady_inside_step_outside_ramp() -> None:
    n = 4
    L = _path(n)
    c = np.array([1.0, 0.0, -2.0, 0.5])
    # inside: a step z = c for t > 0 with x(0+) = z(0+) (the impulse of zd moves x with z)
    x_after = c.copy()
    sol = solve_ivp(lambda t, x: -L @ x, (1, 60), x_after, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.y[:, -1], np.full(n, c.mean()), atol=1e-8)
    # outside: ramp z = c t leaves the steady error L^+ c
    ramp = _ramp_network(n, L, lambda t: c * t, lambda t: c, np.zeros(n), 80.0)
    np.testing.assert_allclose(ramp, np.linalg.pinv(L) @ c, atol=1e-6)
    assert np.abs(ramp).max() > 0.5


def _eq14_network(L, alpha, zdd, t_end):
    n = L.shape[0]
    Minv = np.linalg.inv(np.eye(n) + L)

    def rhs(t, y):
        x, xd = y[:n], y[n:]
        return np.concatenate([xd, Minv @ (-2 * alpha * L @ xd - alpha**2 * L @ x + zdd(t))])

    return solve_ivp(rhs, (0, t_end), np.zeros(2 * n), rtol=1e-10, atol=1e-12).y[:n, -1]


def test_hez_steady_inside_ramp_outside_three_poles() -> None:
    n, alpha = 4, 0.9
    L = _path(n)
    c = np.array([1.0, -1.0, 0.5, 0.0])
    T = 80.0
    # ramp z = c t: zdd = 0 (and x(0) = xd(0) = 0 = z(0), but zd(0) = c: put c in xd(0))
    Minv = np.linalg.inv(np.eye(n) + L)

    def rhs(t, y):
        x, xd = y[:n], y[n:]
        return np.concatenate([xd, Minv @ (-2 * alpha * L @ xd - alpha**2 * L @ x)])

    y = solve_ivp(rhs, (0, T), np.concatenate([np.zeros(n), c]), rtol=1e-10, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(y[:n] - (c * T).mean(), 0.0, atol=1e-6)
    # outside: z = c t^2/2 (three poles at 0) -> e = (alpha^2 L)^+ c per mode
    x = _eq14_network(L, alpha, lambda t: c, T)
    e = x - (c * T**2 / 2).mean()
    np.testing.assert_allclose(e, np.linalg.pinv(alpha**2 * L) @ c, atol=1e-5)
    assert np.abs(e).max() > 0.5


@pytest.mark.parametrize("gamma", [0.0, 0.7])
def test_eq17_mean_inside_and_outside(gamma) -> None:
    n = 4
    L = n * np.eye(n) - np.ones((n, n))

    def z(t):
        return np.cos(0.5 * t + np.arange(n))

    def run(w0):
        sol = solve_ivp(
            lambda t, w: -gamma * w - L @ (w + z(t)), (0, 6), w0, rtol=1e-11, atol=1e-13
        )
        return (sol.y[:, -1] + z(6)).mean() - z(6).mean()

    np.testing.assert_allclose(run(np.array([1.0, -0.5, -0.25, -0.25])), 0.0, atol=1e-9)
    out = run(np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(out, math.exp(-6 * gamma) / n, rtol=1e-7)


# --------------------------------------------------------------------------- section 5


def _state(ce):
    return np.array(ce["p"]), np.array(ce["v"]), np.array(ce["w"])


def test_eq19_counterexample(refuted) -> None:
    ce = refuted["eq19"].data["counterexample"]
    p, v, w = _state(ce)
    G = np.diag(ce["Gamma"])
    pd = psi_dot_ctrl(p, v, w, _edge(ce["edge_weight"]), B=np.array(ce["B"]), Delta=0.0, Gamma=G,
                      nu=ce["nu"], fstar=np.array(ce["fstar"]))  # fmt: skip
    np.testing.assert_allclose(np.sum(w, axis=0), 0.0, atol=1e-12)
    # violates (19) for every eps > 0: already above the eps -> 0 bound
    assert pd > bound19(v, errors(p, w), ce["B"], ce["nu"], 0.0) + 1.0
    np.testing.assert_allclose(pd, ce["psi_dot"], rtol=1e-10)


def test_eq19_delta0_counterexample_and_growth_with_distance(refuted) -> None:
    ce = refuted["eq19.delta0"].data["counterexample"]
    nu, G, B = ce["nu"], np.diag(ce["Gamma"]), 5.0 * np.eye(2)  # heavier damping than the report
    M = (1 + nu) * np.eye(5) - G
    L = _edge()
    for R, expect_positive in ((0.5, False), (10.0, True)):
        p = np.array([[R, 0.0], [-R, 0.0]])
        v = np.array([[1.0, 0.0], [0.0, 0.0]])
        y0 = moments.dphi(p)[0] @ v[0]
        e0 = M @ y0 / (8 * (1 + nu))
        w = np.stack([e0, -e0]) + moments.swarm_moments(p) - moments.phi(p)
        pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=0.0, Gamma=G, nu=nu, fstar=np.array(ce["fstar"]))
        assert (pd > 0) == expect_positive
        np.testing.assert_allclose(pd, -10.0 + (M @ y0) @ (M @ y0) / (8 * (1 + nu)), rtol=1e-10)


def test_eq19_gamma_counterexample(refuted) -> None:
    ce = refuted["eq19.gamma"].data["counterexample"]
    p, v, w = _state(ce)
    pd = psi_dot_ctrl(p, v, w, _edge(), B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=ce["nu"],
                      fstar=np.zeros(5), gamma=ce["gamma"])  # fmt: skip
    assert pd > 0.05
    # the same state with gamma = 0 decreases
    assert psi_dot_ctrl(p, v, w, _edge(), B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=ce["nu"],
                        fstar=np.zeros(5)) < 0  # fmt: skip


def test_eq19_ramp_counterexample(refuted) -> None:
    ce = refuted["eq19.ramp"].data["counterexample"]
    p = np.array(ce["p"])
    n = p.shape[0]
    w = moments.swarm_moments(p) - moments.phi(p)
    L = n * np.eye(n) - np.ones((n, n))
    kw = dict(B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=1.0, fstar=np.array(ce["fstar"]))
    assert psi_dot_ctrl(p, np.zeros((n, 2)), w, L, fstar_dot=np.array(ce["fstar_dot"]), **kw) > 1.0
    np.testing.assert_allclose(psi_dot_ctrl(p, np.zeros((n, 2)), w, L, **kw), 0.0, atol=1e-12)


def test_eq19_sumw_counterexample(refuted) -> None:
    ce = refuted["eq19.sumw"].data["counterexample"]
    p, w = np.array(ce["p"]), np.array(ce["w"])
    v = np.zeros_like(p)
    assert np.abs(w.sum(axis=0)).max() > 0.1
    pd = psi_dot_ctrl(
        p, v, w, _edge(), B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=1.0, fstar=np.zeros(5)
    )
    e = errors(p, w)
    for eps in (1e-3, 1.0, 4.0):
        assert pd > bound19(v, e, np.eye(2), 1.0, eps)


def test_eq22_clf_strict_sense_fails_at_rest_away_from_the_target() -> None:
    # eq22.clf is conditional (Barbalat, tests/test_symbolic_hybrid.py); its strict-CLF example
    (o,) = run_audit(["eq22.clf"])
    ce = o.data["strict_clf_counterexample"]
    p, v, w = _state(ce)
    kw = dict(B=np.eye(2), Delta=0.0, Gamma=np.eye(5), nu=1.0, fstar=np.array(ce["fstar"]))
    assert abs(psi_dot_ctrl(p, v, w, _edge(), **kw)) < 1e-12
    x = w + moments.phi(p)
    f = moments.swarm_moments(p)
    assert float(controller.psi(v, x, f, ce["fstar"], np.eye(5), 1.0)) > 1.0
    acc = controller.control_law(
        p, v, x, ce["fstar"], np.broadcast_to(np.eye(2), (2, 2, 2)), np.eye(5)
    )
    assert np.abs(acc).max() > 0.5  # not an equilibrium, yet W = 0


def _condition_case(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(5, 5))
    G = A @ A.T / 5 + 0.2 * np.eye(5)
    n, nu = 5, 0.3 + rng.uniform()
    L = n * np.eye(n) - np.ones((n, n))
    lam2 = float(n)
    return rng, G, n, nu, L, lam2


@pytest.mark.parametrize("seed", range(3))
def test_eq19_condition_and_eq23_inside_holds_outside_fails(seed) -> None:
    rng, G, n, nu, L, lam2 = _condition_case(seed)
    eps = 2 * lam2
    Din = delta_lower_bound(G, nu, eps) + 1e-8 * np.eye(5)
    assert psi_condition_margin(Din, G, nu, lam2, eps) >= 0
    B = np.array([[1.0, 0.3], [-0.3, 0.5]])
    for _ in range(60):
        p = rng.normal(scale=2.0, size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(scale=rng.choice([0.01, 1.0]), size=(n, 5))
        w -= w.mean(axis=0)
        pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=Din, Gamma=G, nu=nu, fstar=np.zeros(5))
        bound = bound19(v, errors(p, w), B, nu, eps)
        assert pd <= bound + 1e-9 * max(1.0, abs(bound))
    # outside (Delta = 0, margin < 0): the two-agent construction of eq19.delta0 violates it
    assert psi_condition_margin(np.zeros((5, 5)), G, nu, lam2, eps) < 0
    M = (1 + nu) * np.eye(5) - G
    p = np.zeros((n, 2))
    p[0], p[1] = [6.0, 0.0], [-6.0, 0.0]
    v = np.zeros((n, 2))
    v[0] = [1.0, 0.0]
    y0 = moments.dphi(p)[0] @ v[0]
    e = np.zeros((n, 5))
    e[0] = M @ y0 / (4 * n * (1 + nu))
    e[1] = -e[0]
    w = e + moments.swarm_moments(p) - moments.phi(p)
    pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=0.0, Gamma=G, nu=nu, fstar=np.zeros(5))
    assert pd > bound19(v, e, B, nu, 1e-6)


def _avoid(rng, n, active_frac=0.6):
    act = (rng.uniform(size=n) < active_frac).astype(float)[:, None, None]
    d = rng.uniform(0.05, 2.0, size=n)
    S = act * (rng.choice([-1.0, 1.0], size=n) / d)[:, None, None] * J2
    D = act * (1.0 / d)[:, None, None] * np.eye(2)
    return S, D


def test_eq24_inside_holds_outside_fails() -> None:
    rng, G, n, nu, L, lam2 = _condition_case(7)
    eps = 2 * lam2
    Din = delta_lower_bound(G, nu, eps) + 1e-8 * np.eye(5)
    B = np.eye(2)
    for _ in range(60):
        p = rng.normal(scale=2.0, size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(scale=0.3, size=(n, 5))
        w -= w.mean(axis=0)
        S, D = _avoid(rng, n)
        pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=Din, Gamma=G, nu=nu, fstar=np.zeros(5), S=S, D=D)
        bound = bound19(v, errors(p, w), B, nu, eps) - 2 * float(np.einsum("ni,nij,nj->", v, D, v))
        assert pd <= bound + 1e-9 * max(1.0, abs(bound))
    # outside: Delta = 0, two agents, agent 0 turning and braking lightly
    nu, G = 1.0, np.eye(5)
    M = (1 + nu) * np.eye(5) - G
    p = np.array([[3.0, 0.0], [-3.0, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    e0 = M @ (moments.dphi(p)[0] @ v[0]) / 16
    w = np.stack([e0, -e0]) + moments.swarm_moments(p) - moments.phi(p)
    S = np.stack([J2, 0 * J2])
    D = np.stack([0.05 * np.eye(2), np.zeros((2, 2))])
    pd = psi_dot_ctrl(
        p, v, w, _edge(), B=np.eye(2), Delta=0.0, Gamma=G, nu=nu, fstar=np.zeros(5), S=S, D=D
    )
    assert pd > bound19(v, errors(p, w), np.eye(2), nu, 0.0) - 2 * 0.05


def _switching_run(Delta, p, v, w, *, seed, t_end, active_frac=0.7):
    """solve_ivp between random switches (every 0.05 s) of law (16)+(21) with estimator (17)."""
    rng = np.random.default_rng(seed)
    n, G, nu, L = 2, np.eye(5), 1.0, _edge()
    fstar = np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    Bm = np.broadcast_to(np.eye(2), (n, 2, 2))
    Dl = np.broadcast_to(
        np.asarray(Delta, dtype=float) * (np.eye(5) if np.ndim(Delta) == 0 else 1), (n, 5, 5)
    )
    y = np.concatenate([p.ravel(), v.ravel(), w.ravel()])
    psis = []
    for k in range(round(t_end / 0.05)):
        S, D = _avoid(rng, n, active_frac)

        def rhs(t, y, S=S, D=D):
            p_, v_, w_ = y[:4].reshape(2, 2), y[4:8].reshape(2, 2), y[8:].reshape(2, 5)
            x = w_ + moments.phi(p_)
            a = controller.control_law(p_, v_, x, fstar, Bm, G, Dl) + np.einsum(
                "nij,nj->ni", S - D, v_
            )
            return np.concatenate([v_.ravel(), a.ravel(), (-L @ x).ravel()])

        sol = solve_ivp(
            rhs,
            (0.05 * k, 0.05 * (k + 1)),
            y,
            rtol=1e-10,
            atol=1e-12,
            t_eval=np.linspace(0.05 * k, 0.05 * (k + 1), 6),
        )
        for yy in sol.y.T:
            p_, v_, w_ = yy[:4].reshape(2, 2), yy[4:8].reshape(2, 2), yy[8:].reshape(2, 5)
            f = moments.swarm_moments(p_)
            psis.append(float(controller.psi(v_, w_ + moments.phi(p_), f, fstar, G, nu)))
        y = sol.y[:, -1]
    return np.diff(np.array(psis))


def test_hybrid_switching_inside_monotone_outside_increases() -> None:
    nu, G = 1.0, np.eye(5)
    M = (1 + nu) * np.eye(5) - G
    p = np.array([[3.0, 0.0], [-3.0, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    e0 = M @ (moments.dphi(p)[0] @ v[0]) / 16
    w = np.stack([e0, -e0]) + moments.swarm_moments(p) - moments.phi(p)
    Din = delta_lower_bound(G, nu, 4.0) + 0.05 * np.eye(5)
    inside = _switching_run(Din, p, v, w, seed=1, t_end=0.5)
    assert inside.max() <= 1e-7  # solver tolerance 1e-10 on O(10) values
    outside = _switching_run(0.0, p, v, w, seed=1, t_end=0.05, active_frac=0.0)  # all in N
    assert outside.max() > 1e-4


def test_eq15_inside_unique_minimum_outside_singular_or_unrealisable() -> None:
    from scipy.optimize import minimize

    def xi_min(G, fstar, n=4):
        rng = np.random.default_rng(2)

        def xi(flat):
            d = moments.swarm_moments(flat.reshape(n, 2)) - fstar
            return float(d @ G @ d)

        return min(minimize(xi, rng.normal(size=2 * n), method="BFGS").fun for _ in range(3))

    target = moments.moments_from_shape([1.0, -1.0], 0.4, 2.0, 0.5)
    assert xi_min(np.diag([1.0, 2.0, 1.0, 1.0, 0.5]), target) < 1e-9
    assert float(moments.realisability_margin(np.array([0.0, 0.0, 1.0, 2.0, 1.0]))) < 0
    assert xi_min(np.eye(5), np.array([0.0, 0.0, 1.0, 2.0, 1.0])) > 0.1
    G_sing = np.diag([1.0, 1.0, 1.0, 1.0, 0.0])
    d = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    assert float(controller.xi(target + d, target, G_sing)) == 0.0  # f != f*, Xi = 0


def test_eq18_radial_inside_grows_outside_flat() -> None:
    fstar = np.array([0.0, 0.0, 3.0, 0.0, 3.0])
    v = np.zeros((2, 2))
    vals = {}
    for name, G in (
        ("pd", np.diag([1.0, 2.0, 0.5, 1.0, 3.0])),
        ("singular", np.diag([1.0, 1.0, 0.0, 0.0, 0.0])),
    ):
        vals[name] = []
        for R in (1.0, 10.0, 100.0):
            p = np.array([[R, 0.0], [-R, 0.0]])
            x = np.broadcast_to(moments.swarm_moments(p), (2, 5))  # exact estimates: E = 0
            vals[name].append(float(controller.psi(v, x, moments.swarm_moments(p), fstar, G, 1.0)))
    assert vals["pd"][0] < vals["pd"][1] < vals["pd"][2] and vals["pd"][2] > 1e6
    assert max(vals["singular"]) == 0.0


def test_every_refuted_and_conditional_obligation_has_a_recheck_here() -> None:
    """Guards the rule: a finding without an independent numeric re-check is not done."""
    import inspect
    import sys

    from .test_symbolic_audit import EXPECTED

    names = [
        n
        for n, _ in inspect.getmembers(sys.modules[__name__], inspect.isfunction)
        if n.startswith("test_")
    ]
    for oid, status in EXPECTED.items():
        if status in ("refuted", "conditional"):
            key = oid.lower().replace(".", "_")
            assert any(key in n for n in names), f"no re-check test for {oid} ({status})"
    assert set(REFUTED) == {k for k, v in EXPECTED.items() if v == "refuted"}


def test_eq19_delta0_centre_only_mismatch_is_dominated_by_b() -> None:
    # the edge case stated in eq19.delta0: M acting only on the centre columns, Delta = 0
    rng = np.random.default_rng(11)
    n, nu = 4, 1.0
    L = n * np.eye(n) - np.ones((n, n))
    G = (1 + nu) * np.eye(5)
    G[0, 0] -= 0.5  # M = diag(0.5, 0, 0, 0, 0)
    for _ in range(50):
        p = rng.normal(scale=5.0, size=(n, 2))
        v = rng.normal(size=(n, 2))
        w = rng.normal(size=(n, 5))
        w -= w.mean(axis=0)
        assert (
            psi_dot_ctrl(p, v, w, L, B=5 * np.eye(2), Delta=0.0, Gamma=G, nu=nu, fstar=np.zeros(5))
            <= 0
        )


@pytest.mark.parametrize("g", [1.5, 3.0])
def test_eq19_delta_free_inside_holds_outside_fails(g) -> None:
    rng = np.random.default_rng(int(10 * g))
    n, nu = 5, g - 1.0
    L = n * np.eye(n) - np.ones((n, n))
    lam2 = float(n)
    eps = 2 * g * lam2 / (g - 1) * 0.999  # just inside the largest admissible eps
    B = np.array([[0.2, 0.1], [0.0, 0.3]])
    for _ in range(40):
        p, v = rng.normal(scale=4.0, size=(n, 2)), rng.normal(size=(n, 2))
        w = rng.normal(scale=rng.choice([0.01, 1.0]), size=(n, 5))
        w -= w.mean(axis=0)
        pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=0.0, Gamma=g * np.eye(5), nu=nu, fstar=np.zeros(5))
        bound = bound19(v, errors(p, w), B, nu, eps)
        assert pd <= bound + 1e-9 * max(1.0, abs(bound))
    # outside: same Gamma, a different nu (M = (1 + nu - g) I != 0): the construction violates it
    nu_out = g  # M = I
    M = (1 + nu_out - g) * np.eye(5)
    p = np.zeros((n, 2))
    p[0], p[1] = [8.0, 0.0], [-8.0, 0.0]
    v = np.zeros((n, 2))
    v[0] = [1.0, 0.0]
    e = np.zeros((n, 5))
    e[0] = M @ (moments.dphi(p)[0] @ v[0]) / (4 * n * (1 + nu_out))
    e[1] = -e[0]
    w = e + moments.swarm_moments(p) - moments.phi(p)
    pd = psi_dot_ctrl(p, v, w, L, B=B, Delta=0.0, Gamma=g * np.eye(5), nu=nu_out, fstar=np.zeros(5))
    assert pd > bound19(v, e, B, nu_out, 1e-6)


def _scenario(tmp_path, name, p, v, w, delta) -> str:
    def fmt(a):
        return "[" + ", ".join(fmt(x) for x in a) + "]" if np.ndim(a) else repr(float(a))

    path = tmp_path / f"{name}.toml"
    path.write_text(
        f"""name = "{name}"
[swarm]
n = {len(p)}
initial = {{ kind = "explicit", positions = {fmt(p)}, velocities = {fmt(v)} }}
[network]
topology = "explicit"
edges = [[0, 1]]
[estimator]
kind = "pi"
gamma = 0.0
w0 = {fmt(w)}
[gains]
B = 1.0
Delta = {fmt(delta)}
Gamma = [1.0, 1.0, 1.0, 1.0, 1.0]
nu = 1.0
[reference]
waypoints = [{{ t = 0.0, mu = [0.0, 0.0], a1 = 3.0, a2 = 3.0, theta = 0.0 }}]
[sim]
t_end = 0.3
max_step = 0.001
"""
    )
    return str(path)


def test_eq19_delta0_and_eq19_condition_in_the_simulator(refuted, tmp_path) -> None:
    """The hybrid simulator, started at the eq19 counterexample state: Psi rises with Delta = 0
    (the rise survives step halving) and does not rise with a Delta inside the condition."""
    import hyswarm
    from hyswarm.simulate import simulate

    ce = refuted["eq19"].data["counterexample"]  # the state eq19.delta0 refers to
    p, v, w = (np.array(ce[k]) for k in ("p", "v", "w"))
    assert ce["fstar"] == [0.0, 0.0, 3.0, 0.0, 3.0] and ce["B"] == [[1.0, 0.0], [0.0, 1.0]]
    G, nu, lam2 = np.diag(ce["Gamma"]), ce["nu"], ce["lambda2"]
    out = simulate(hyswarm.load_config(_scenario(tmp_path, "delta0", p, v, w, 0.0)))
    assert out.meta["psi_increase_max"] > 1e-3 and out.meta["psi_increase_survives_halving"]
    Din = delta_lower_bound(G, nu, 2 * lam2) + 0.05 * np.eye(5)
    assert psi_condition_margin(Din, G, nu, lam2, 2 * lam2) > 0
    inside = simulate(hyswarm.load_config(_scenario(tmp_path, "lmi", p, v, w, Din)))
    assert inside.meta["psi_increase_max"] <= inside.meta["psi_tolerance"]
    assert np.diff(inside.psi).max() <= 1e-9 * inside.psi[0]


@pytest.mark.parametrize("seed", range(3))
def test_eq8_points_inside_the_spanning_rectangle_of_hyswarm_moments(seed) -> None:
    rng = np.random.default_rng(seed)
    n = 3 + 4 * seed
    p = rng.normal(size=(n, 2)) @ rng.normal(size=(2, 2)) + rng.normal(size=2)
    mu, th, a1, a2 = moments.shape_from_moments(moments.swarm_moments(p))
    rel = moments.relative_coordinates(p, mu, float(th))
    # (8) and the sharper bound sqrt((n-1) a) of obligation eq8
    assert np.all(np.abs(rel[:, 0]) <= math.sqrt((n - 1) * float(a1)) * (1 + 1e-12))
    assert np.all(np.abs(rel[:, 1]) <= math.sqrt((n - 1) * float(a2)) * (1 + 1e-12))
    corners = moments.spanning_rectangle(mu, float(th), float(a1), float(a2), n)
    local = moments.relative_coordinates(corners, mu, float(th))
    np.testing.assert_allclose(
        np.abs(local), np.sqrt([n * float(a1), n * float(a2)]) * np.ones((4, 2)), rtol=1e-12
    )
