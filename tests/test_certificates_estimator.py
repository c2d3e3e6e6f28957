"""Tests for hyswarm.certificates.estimator_lmi: per-mode LMIs, H-infinity, switching CQLF."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from hyswarm.certificates.estimator_lmi import (
    ESTIMATOR_KINDS,
    mode_figures,
    mode_matrix,
    per_mode_checks,
    switching_topology_check,
    universal_interval,
)
from hyswarm.graphs import laplacian, topology_edges


def _hinf_grid(num: np.ndarray, den: np.ndarray) -> float:
    """Independent H-infinity estimate: |H(jw)| on a dense log grid (plus w -> inf)."""
    w = np.logspace(-4, 4, 200001)
    h = np.abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))
    return float(max(h.max(), abs(num[0] / den[0]) if len(num) == len(den) else 0.0))


@pytest.mark.parametrize("kind", ESTIMATOR_KINDS)
@pytest.mark.parametrize("lam", [0.05, 0.7, 1.0, 3.0, 25.0])
def test_mode_figures_control_vs_closed_form_vs_grid(kind: str, lam: float) -> None:
    alpha, gamma = 0.8, 0.3
    f = mode_figures(kind, lam, alpha=alpha, gamma=gamma)
    assert f.agree, (f.hinf_control, f.hinf_closed, f.steady_control, f.steady_closed)
    if kind == "dynamic":
        num, den = np.array([1.0, 0.0]), np.array([1.0, lam])
    elif kind == "ramp":
        num, den = np.array([1.0, 0, 0]), np.array([1 + lam, 2 * alpha * lam, alpha**2 * lam])
    else:
        num, den = np.array([1.0, gamma]), np.array([1.0, gamma + lam])
    # python-control's norm is accurate to ~1e-6 relative; the grid to ~1e-5
    np.testing.assert_allclose(f.hinf_closed, _hinf_grid(num, den), rtol=2e-5)


@pytest.mark.parametrize("kind", ESTIMATOR_KINDS)
def test_mode_matrix_poles_are_the_printed_denominators(kind: str) -> None:
    lam, alpha, gamma = 1.7, 0.9, 0.25
    poles = np.sort_complex(np.linalg.eigvals(mode_matrix(kind, lam, alpha=alpha, gamma=gamma)))
    den = {
        "dynamic": [1.0, lam],
        "ramp": [1 + lam, 2 * alpha * lam, alpha**2 * lam],  # section 4, H_ez of (14)
        "pi": [1.0, gamma + lam],
    }[kind]
    np.testing.assert_allclose(poles, np.sort_complex(np.roots(den)), rtol=1e-12)


def test_pi_static_bias_is_gamma_over_gamma_plus_lambda() -> None:
    # steady state of (17) with a constant input z solved directly, vs the modal formula
    lap = laplacian(topology_edges("path", 6), n=6).toarray()
    gamma = 0.4
    z = np.random.default_rng(2).normal(size=6)
    w = np.linalg.solve(gamma * np.eye(6) + lap, -lap @ z)  # 0 = -gamma w - L (w + z)
    x = w + z
    lam, u = np.linalg.eigh(lap)
    pred = z.mean() + sum(gamma / (gamma + lam[k]) * u[:, k] * (u[:, k] @ z) for k in range(1, 6))
    np.testing.assert_allclose(x, pred, atol=1e-12)
    f = mode_figures("pi", float(lam[1]), gamma=gamma)
    np.testing.assert_allclose(f.steady_control["step"], gamma / (gamma + lam[1]), rtol=1e-9)


def test_per_mode_checks_pass_fail_inconclusive() -> None:
    lam = np.linalg.eigvalsh(laplacian(topology_edges("path", 8), n=8).toarray())
    lyap, hinf = per_mode_checks("ramp", lam, alpha=1.0)
    assert lyap.status == "pass" and lyap.margin is not None and lyap.margin > 1e-6
    assert hinf.status == "pass"
    assert len(lyap.data["eigenvalues"]) == 7
    # disconnected graph: a second zero eigenvalue
    assert per_mode_checks("dynamic", np.array([0.0, 0.0, 1.0]))[0].status == "fail"
    # a negative alpha makes the ramp modes unstable: fail with the mode
    assert per_mode_checks("ramp", lam, alpha=-0.5)[0].status == "fail"
    # a slow mode is as stable as a fast one (time rescaling): margins are relative, the
    # verdict does not depend on the units; its boundary is the disconnected case above
    slow = per_mode_checks("pi", np.array([0.0, 5e-8]), gamma=0.0)[0]
    fast = per_mode_checks("pi", np.array([0.0, 5e8]), gamma=0.0)[0]
    assert slow.status == fast.status == "pass"


def test_universal_interval_bounds_every_connected_graph() -> None:
    n = 9
    lo, hi = universal_interval(n)
    rng = np.random.default_rng(4)
    lams = []
    for name in ("path", "cycle", "star", "complete"):
        lams.append(np.linalg.eigvalsh(laplacian(topology_edges(name, n), n=n).toarray()))
    for _ in range(20):
        a = np.triu(rng.random((n, n)) < 0.4, 1)
        a = (a | a.T).astype(float)
        lap = np.diag(a.sum(1)) - a
        ev = np.linalg.eigvalsh(lap)
        if ev[1] > 1e-9:
            lams.append(ev)
    for ev in lams:
        assert ev[1] >= lo - 1e-12 and ev[-1] <= hi + 1e-12
    np.testing.assert_allclose(lams[0][1], lo, rtol=1e-12)  # the path attains the lower end
    np.testing.assert_allclose(lams[3][-1], hi, rtol=1e-12)  # the complete graph the upper


def _random_connected(n: int, rng: np.random.Generator, p: float) -> np.ndarray:
    while True:
        a = np.triu(rng.random((n, n)) < p, 1)
        a = (a | a.T).astype(float)
        lap = np.diag(a.sum(1)) - a
        if np.linalg.eigvalsh(lap)[1] > 1e-9:
            return lap


def _ramp_generator(lap: np.ndarray, alpha: float) -> np.ndarray:
    """Full (2n x 2n) homogeneous dynamics of (14): (I+L) xdd = -2 a L xd - a^2 L x."""
    n = lap.shape[0]
    k = np.linalg.solve(np.eye(n) + lap, lap)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-(alpha**2) * k, -2 * alpha * k]])


def test_switching_cqlf_ramp_certified_and_random_switching_decays() -> None:
    n, alpha = 7, 1.0
    rng = np.random.default_rng(7)
    graphs = [_random_connected(n, rng, 0.6) for _ in range(6)]
    spec = [np.linalg.eigvalsh(g) for g in graphs]
    lo, hi = min(s[1] for s in spec), max(s[-1] for s in spec)
    chk = switching_topology_check("ramp", lo, hi, alpha=alpha)
    assert chk.status == "pass", chk.detail
    p = np.asarray(chk.data["P"])
    p = p / np.linalg.norm(p, 2)
    m = chk.margin
    assert m is not None and m > 0
    pk = np.kron(p, np.eye(n))  # state ordered [x; xdot]
    q = np.eye(n) - np.ones((n, n)) / n
    x = np.concatenate([q @ rng.normal(size=n), q @ rng.normal(size=n)])
    v0 = x @ pk @ x
    t = 0.0
    for _ in range(40):  # random switching, random dwell times
        g = graphs[rng.integers(len(graphs))]
        step = sla.expm(_ramp_generator(g, alpha) * 0.05)
        for _ in range(rng.integers(1, 20)):
            v_before = x @ pk @ x
            x = step @ x
            t += 0.05
            assert x @ pk @ x <= v_before * (1 + 1e-12)  # V never increases
    # certified rate: dV/dt <= -m |X|^2 <= -m V  (||P|| = 1)
    assert x @ pk @ x <= v0 * np.exp(-m * t) * (1 + 1e-9)


def test_switching_cqlf_ramp_fails_universal_interval_realised_by_path_and_complete() -> None:
    # alpha only rescales time in A(kappa), so the divergence does not depend on it;
    # the path/complete spread is wide enough for it from about n = 15 on.
    n, alpha = 20, 1.0
    lo, hi = universal_interval(n)
    chk = switching_topology_check("ramp", lo, hi, alpha=alpha, realisable_by="path <-> complete")
    assert chk.status == "fail"
    cex = chk.data["counterexample"]
    names = {
        "lambda_lo": laplacian(topology_edges("path", n), n=n).toarray(),
        "lambda_hi": laplacian(topology_edges("complete", n), n=n).toarray(),
    }
    li, lj = names[cex["modes"][0]], names[cex["modes"][1]]
    # replay on the full n-agent estimator: switch between the two graphs periodically
    mono = sla.expm(_ramp_generator(lj, alpha) * cex["tau_j"]) @ sla.expm(
        _ramp_generator(li, alpha) * cex["tau_i"]
    )
    fiedler = np.linalg.eigh(names["lambda_lo"])[1][:, 1]
    x = np.concatenate([fiedler, 0.3 * fiedler])
    norms = []
    for _ in range(25):
        x = mono @ x
        norms.append(np.linalg.norm(x))
    assert norms[-1] > 100.0 * norms[0]
    assert abs(x.sum()) < 1e-6 * norms[-1]  # the growth is disagreement, not the mean mode


def test_switching_cqlf_scalar_estimators_pass_and_mode_level_only_is_inconclusive() -> None:
    lo, hi = universal_interval(30)
    assert switching_topology_check("pi", lo, hi, gamma=0.0).status == "pass"
    assert switching_topology_check("dynamic", lo, hi).status == "pass"
    # without a graph realisation the mode-level counterexample is not a fail
    chk = switching_topology_check("ramp", lo, hi, alpha=1.0)
    assert chk.status == "inconclusive"


def test_interval_mode_cover_matches_per_mode_on_the_spectrum() -> None:
    lam = np.linalg.eigvalsh(laplacian(topology_edges("cycle", 9), n=9).toarray())
    bounds = np.array([0.0, lam[1], lam[-1]])
    cover = per_mode_checks("ramp", bounds, alpha=0.7, interval=True)[0]
    assert cover.status == "pass"
    assert "interval" in cover.detail
    # the common P certifies every mode of the actual spectrum, re-checked here
    from hyswarm.certificates.cqlf import common_lyapunov

    p = common_lyapunov([mode_matrix("ramp", float(x), alpha=0.7) for x in (lam[1], lam[-1])]).P
    assert p is not None
    for x in lam[1:]:
        a = mode_matrix("ramp", float(x), alpha=0.7)
        assert np.linalg.eigvalsh(a.T @ p + p @ a)[-1] < 0


def test_many_modes_of_a_fixed_graph_are_not_a_switched_system() -> None:
    # 39 distinct modes (> MAX_MODES) of the ramp estimator (14) on a fixed 40-agent path:
    # no common P exists over [lambda2, lambda_max] and switching between the two end modes
    # diverges, but a fixed graph's modes never switch -- each one is Hurwitz, so the error
    # converges.  This used to be reported as "fail".
    lam = np.linalg.eigvalsh(laplacian(topology_edges("path", 40), n=40).toarray())
    lyap = per_mode_checks("ramp", lam, alpha=1.0)[0]
    assert lyap.status == "pass", lyap.detail
    assert len(lyap.data["eigenvalues"]) == 39
    for x in lam[1:]:  # independent check: every mode Hurwitz
        assert np.max(np.linalg.eigvals(mode_matrix("ramp", float(x), alpha=1.0)).real) < 0
    assert per_mode_checks("ramp", lam, alpha=-0.5)[0].status == "fail"
