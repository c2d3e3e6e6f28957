"""Section 6 of the audit: the conditions of (23), (24), the switching claim, and eq22.clf."""

import numpy as np
import pytest

from hyswarm import controller, moments
from hyswarm.symbolic import run_audit
from hyswarm.symbolic.conditions import delta_lower_bound, delta_threshold
from hyswarm.symbolic.obl_hybrid import simulate_switching, visited_graph_example


@pytest.fixture(scope="module")
def section6() -> dict:
    return {o.id: o for o in run_audit(["section6"])}


@pytest.mark.parametrize("oid", ["eq23", "eq24", "hybrid.switching", "eq22.clf"])
def test_switched_claims_state_gamma_pd_and_the_smallest_lambda2(section6, oid) -> None:
    o = section6[oid]
    assert o.status == "conditional"
    assert "Gamma > 0" in o.condition
    assert "smallest algebraic connectivity over the graphs visited" in o.condition
    assert "M^T M/(4(1+nu) lambda2)" in o.condition


def test_lambda2_must_be_the_smallest_over_the_graphs_visited() -> None:
    # Delta at the weakest threshold for the graph with lambda2 = 2: holds there ...
    inside = visited_graph_example(a_hi=1.0, a_lo=1.0)
    assert inside["psi_dot_plus_W"] <= 0
    # ... but the graph visited with lambda2 = 0.5 has Psidot > -W; recomputed with
    # hyswarm.controller (independent of the audit's numpy model)
    vg = visited_graph_example(a_hi=1.0, a_lo=0.25)
    assert vg["psi_dot_plus_W"] > 0.1 * vg["W"]
    from hyswarm.symbolic.obl_decrease import COUNTEREXAMPLE as C
    from hyswarm.symbolic.obl_decrease import two_agent_state

    G, nu, fstar = np.diag(C["Gamma"]), C["nu"], np.array(C["fstar"])
    p, v, w = two_agent_state(C["R"], 1 / (8 * (1 + nu) * 0.25), Gamma=G, nu=nu, fstar=fstar)
    D = np.broadcast_to(delta_threshold(G, nu, 2.0), (2, 5, 5))
    x = w + moments.phi(p)
    a = controller.control_law(p, v, x, fstar, np.broadcast_to(np.eye(2), (2, 2, 2)), G, D)
    L = 0.25 * np.array([[1.0, -1.0], [-1.0, 1.0]])
    x_dot = -L @ x + np.einsum("nij,nj->ni", moments.dphi(p), v)
    pd = controller.psi_dot(p, v, a, x, x_dot, fstar, np.zeros(5), G, nu)
    np.testing.assert_allclose(pd, vg["psi_dot"], rtol=1e-10)
    assert pd + 2.0 > 0  # W = v^T (B + B^T) v = 2


def test_eq22_clf_convergence_without_dwell_time() -> None:
    # modes redrawn at every RK4 step (no dwell time), S = +-2J, D = 0.5 I bounded: v, E and
    # grad Xi -> 0 (Barbalat), with a realisable target for n = 2 (rank-1 covariance)
    G = np.eye(5)
    D = delta_lower_bound(G, 1.0, 4.0) + 0.05 * np.eye(5)
    kw = dict(start="random", dt=1e-2, switch_every=1e-2, fstar=[0, 0, 1, 0, 0])
    r0 = simulate_switching(D, t_end=0.01, **kw)
    r = simulate_switching(D, t_end=20.0, **kw)
    assert r["max_increase"] <= 1e-9 * r["psi0"]
    for key in ("v_end", "E_end", "grad_xi_end"):
        assert r[key] < 1e-2 * r0[key], (key, r[key], r0[key])


def test_eq22_clf_is_not_a_strict_clf(section6) -> None:
    o = section6["eq22.clf"]
    assert "not f -> f*" in o.condition and "no dwell time" in o.condition
    ce = o.data["strict_clf_counterexample"]
    p, v, w = (np.asarray(ce[k]) for k in ("p", "v", "w"))
    x = w + moments.phi(p)
    f = moments.swarm_moments(p)
    assert float(controller.psi(v, x, f, ce["fstar"], np.eye(5), 1.0)) > 1.0
    acc = controller.control_law(
        p, v, x, ce["fstar"], np.broadcast_to(np.eye(2), (2, 2, 2)), np.eye(5)
    )
    assert np.abs(acc).max() > 0.5  # not an equilibrium, yet W = 0
