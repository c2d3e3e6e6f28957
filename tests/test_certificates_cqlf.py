"""Tests for hyswarm.certificates.cqlf: CQLF, no-CQLF dual certificates, switching."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from hyswarm.certificates.cqlf import (
    LIBERZON_PAIR,
    UNSTABLE_SWITCHING_PAIR,
    avoidance_mode_systems,
    common_lyapunov,
    cqlf_check,
    lyapunov_margin,
    no_cqlf_certificate,
    planar_worst_case_growth,
)


def test_cqlf_found_and_rechecked() -> None:
    a1 = np.array([[-1.0, 0.3], [0.0, -2.0]])
    a2 = np.array([[-2.0, 0.0], [0.4, -1.0]])
    res = common_lyapunov([a1, a2])
    assert res.status == "pass"
    p = res.P
    assert p is not None
    # independent re-check of the returned matrix
    assert np.linalg.eigvalsh(p)[0] > 0
    for a in (a1, a2):
        assert np.linalg.eigvalsh(a.T @ p + p @ a)[-1] < 0
    np.testing.assert_allclose(res.margin, lyapunov_margin(p, [a1, a2]))


def test_non_hurwitz_member_fails() -> None:
    res = common_lyapunov([np.array([[-1.0, 0.0], [0.0, -1.0]]), np.array([[0.1, 1.0], [0.0, -1]])])
    assert res.status == "fail"
    assert res.unstable_mode == 1


def test_marginal_system_is_inconclusive() -> None:
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])  # eigenvalues +-i: not Hurwitz, not unstable
    res = common_lyapunov([rot])
    assert res.status == "inconclusive"


def test_liberzon_pair_stable_under_switching_but_no_cqlf() -> None:
    a1, a2 = LIBERZON_PAIR
    for a in (a1, a2):
        np.testing.assert_allclose(np.linalg.eigvals(a), [-1 + 1j, -1 - 1j][::1], rtol=1e-12)
    res = common_lyapunov([a1, a2])
    assert res.status == "inconclusive"  # sufficient condition fails; not a fail
    # (1) no CQLF: dual certificate re-checked in numpy...
    r, margin = no_cqlf_certificate([a1, a2])
    assert r is not None and margin is not None and margin > 1e-3
    assert all(np.linalg.eigvalsh(ri)[0] >= -1e-12 for ri in r)
    total = sum(a @ ri + ri @ a.T for a, ri in zip((a1, a2), r, strict=True))
    assert np.linalg.eigvalsh(0.5 * (total + total.T))[0] > 0
    # ...and by an independent criterion (Shorten-Narendra, 2x2): A1 A2 has a negative
    # real eigenvalue, so no CQLF exists.
    ev = np.linalg.eigvals(a1 @ a2)
    assert np.any((np.abs(ev.imag) < 1e-12) & (ev.real < 0))
    # (2) stable under arbitrary switching: worst-case growth per revolution < 0 ...
    g = planar_worst_case_growth([a1, a2])
    assert g is not None and g < -0.1
    # ... and the estimate is converged in the quadrature resolution
    np.testing.assert_allclose(planar_worst_case_growth([a1, a2], samples=4001), g, atol=1e-4)
    # (3) simulation of the worst-case switching law itself (choose the field with the
    # larger d ln r / d theta at each step): |x| shrinks over a few revolutions.
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])
    x = np.array([1.0, 0.0])
    steps = [sla.expm(a * 1e-3) for a in (a1, a2)]
    for _ in range(8000):
        u = x / np.linalg.norm(x)
        gi = [(u @ a @ u) / (u @ rot @ a @ u) for a in (a1, a2)]
        x = steps[int(np.argmax(gi))] @ x
    assert np.linalg.norm(x) < 0.5


def test_unstable_switching_pair_fails_with_replayable_sequence() -> None:
    a1, a2 = UNSTABLE_SWITCHING_PAIR
    assert np.max(np.linalg.eigvals(a1).real) < 0 and np.max(np.linalg.eigvals(a2).real) < 0
    res = common_lyapunov([a1, a2])
    assert res.status == "fail"
    cex = res.counterexample
    assert cex is not None and cex.rho > 1.0
    # replay the periodic sequence by stepping the ODE, independent of the monodromy eigenvalues
    fam = (a1, a2)
    mono = sla.expm(fam[cex.j] * cex.tau_j) @ sla.expm(fam[cex.i] * cex.tau_i)
    x = np.array([1.0, 0.3])
    for _ in range(30):
        x = mono @ x
    assert np.linalg.norm(x) > 1e3
    g = planar_worst_case_growth([a1, a2])
    assert g is not None and g > 0  # the worst-case law diverges too


def test_avoidance_modes_common_p_covers_intermediate_distances() -> None:
    k = np.array([[2.0, 0.3], [0.3, 1.0]])
    systems, labels = avoidance_mode_systems(
        2.0 * np.eye(2), k, k_gyro=1.0, k_brake=0.5, d_min=0.2, r_s=2.0
    )
    assert labels[0] == "N" and len(systems) == 5
    res = common_lyapunov(systems)
    assert res.status == "pass" and res.P is not None
    # convexity in rho = 1/d: the common P also works at distances between the vertices
    jm = np.array([[0.0, -1.0], [1.0, 0.0]])
    for d in np.linspace(0.2, 2.0, 7):
        for sigma in (1.0, -1.0):
            extra = (0.5 / d) * np.eye(2) - sigma * (1.0 / d) * jm
            a = np.block([[np.zeros((2, 2)), np.eye(2)], [-k, -(2.0 * np.eye(2) + extra)]])
            assert np.linalg.eigvalsh(a.T @ res.P + res.P @ a)[-1] < 0


def test_avoidance_modes_with_indefinite_damping_fail() -> None:
    b = np.array([[-0.5, 0.0], [0.0, 1.0]])  # B + B^T indefinite: N mode unstable
    systems, _ = avoidance_mode_systems(b, np.eye(2), k_gyro=1.0, k_brake=0.1, d_min=0.5, r_s=2.0)
    res = common_lyapunov(systems)
    assert res.status == "fail"


def _inaccurate(monkeypatch, module) -> None:  # type: ignore[no-untyped-def]
    """Make ``module.solve`` report 'optimal_inaccurate' (values kept): never a pass."""
    from dataclasses import replace

    real = module.solve

    def fake(problem, **kw):  # type: ignore[no-untyped-def]
        return replace(real(problem, **kw), status="optimal_inaccurate")

    monkeypatch.setattr(module, "solve", fake)


def test_inaccurate_solver_with_a_good_matrix_is_inconclusive(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from hyswarm.certificates import _sdp
    from hyswarm.certificates import cqlf as C

    a1 = np.array([[-1.0, 0.3], [0.0, -2.0]])
    a2 = np.array([[-2.0, 0.0], [0.4, -1.0]])
    assert common_lyapunov([a1, a2]).status == "pass"
    _inaccurate(monkeypatch, C)
    res = common_lyapunov([a1, a2])
    assert res.margin is not None and res.margin > 1e-3  # the returned P is still fine...
    assert res.status == "inconclusive"  # ...but the solver said inaccurate
    info = _sdp.SolveInfo("optimal_inaccurate", 1.0, 0.0)
    assert _sdp.classify(info, 1.0) == "inconclusive"
    assert _sdp.classify(_sdp.SolveInfo("optimal", 1.0, 0.0), 1.0) == "pass"


@given(st.integers(-3, 6))
@settings(max_examples=10, deadline=None)
def test_avoidance_cqlf_verdict_and_proof_do_not_depend_on_the_time_unit(k: int) -> None:
    # time rescaled by c = 10^k: B, the damping and the avoidance gains scale as c, the
    # stiffness as c^2; the loops are c T A T^-1 (T = diag(I, cI)): same verdict, same proof
    from hyswarm.certificates.rigorous_checks import lyapunov_exact
    from hyswarm.rigorous.certificate import FORMAT, verify

    c = float(f"1e{k}")
    b, kk = 2.0 * np.eye(2), np.array([[3.0, 0.5], [0.5, 2.0]])
    systems, labels = avoidance_mode_systems(
        b * c, kk * c * c, k_gyro=0.5 * c, k_brake=1.0 * c, d_min=0.05, r_s=2.5
    )
    res = cqlf_check(systems, id="avoidance.cqlf", title="", labels=labels)
    assert res.status == "pass"
    ok, cert = lyapunov_exact(res.data["P"], systems)
    assert ok and cert is not None
    assert verify({"format": FORMAT, **cert}).startswith("P > 0")
