"""Property tests of hyswarm's own modules, driven by the public strategies of hyswarm.testing.

Profiles: HYPOTHESIS_PROFILE=ci|dev|long (tests/conftest.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from hyswarm import graphs, moments, testing
from hyswarm.config import Obstacle, config_from_dict
from hyswarm.errors import ConfigError

# --------------------------------------------------------------------------- graphs


@given(testing.connected_graphs(min_n=2, max_n=15))
def test_connected_graph_laplacian_properties(g: testing.Graph) -> None:
    L = graphs.laplacian(g.edges, n=g.n).toarray()
    np.testing.assert_array_equal(L, L.T)
    np.testing.assert_array_equal(L.sum(axis=1), np.zeros(g.n))  # integer sums: exact
    ev = np.linalg.eigvalsh(L)
    # eigenvalues of an integer Laplacian: PSD up to eigvalsh round-off ~ n * eps * ||L||
    assert ev[0] >= -1e-12 * g.n * max(1.0, ev[-1])
    assert graphs.is_connected(L)
    assert graphs.lambda2(L) > 1e-9
    assert len(g.edges) >= g.n - 1
    assert np.all(g.edges[:, 0] < g.edges[:, 1])


@given(testing.connected_graphs(min_n=3, max_n=12, kinds=("geometric",)))
def test_geometric_radius_connects_and_is_tight(g: testing.Graph) -> None:
    assert g.positions is not None and g.radius is not None
    r = testing.connecting_radius(g.positions)
    assert graphs.is_connected(graphs.laplacian(graphs.radius_edges(g.positions, g.radius), n=g.n))
    # just below the MST's longest edge the radius graph falls apart
    below = graphs.radius_edges(g.positions, r * (1 - 1e-9))
    L = graphs.laplacian(below, n=g.n) if len(below) else np.zeros((g.n, g.n))
    assert not graphs.is_connected(L)


def test_tree_edges_rejects_bad_parents() -> None:
    with pytest.raises(ConfigError, match="parents"):
        testing.tree_edges([0, 2])  # node 2 cannot hang from itself


# --------------------------------------------------------------------------- matrices


@given(
    st.floats(0.05, 2.0).flatmap(
        lambda lo: st.tuples(st.just(lo), testing.spd_matrices(5, lo=lo, hi=lo * 4))
    )
)
def test_spd_matrices_within_bounds(arg: tuple[float, np.ndarray]) -> None:
    lo, m = arg
    np.testing.assert_array_equal(m, m.T)
    ev = np.linalg.eigvalsh(m)
    # eigvalsh of Q diag Q^T: backward error ~ 10 eps ||m||
    tol = 1e-12 * 4 * lo * 10
    assert ev[0] >= lo - tol and ev[-1] <= 4 * lo + tol
    np.linalg.cholesky(m)


@given(st.integers(1, 6).flatmap(lambda n: testing.damping_gains(n, lo=0.3, hi=2.0, skew=1.5)))
def test_damping_gains_symmetric_part_positive(B: np.ndarray) -> None:
    ev = np.linalg.eigvalsh(B + np.swapaxes(B, 1, 2))
    assert np.all(ev >= 2 * 0.3 - 1e-12) and np.all(ev <= 2 * 2.0 + 1e-12)


def test_spd_bounds_are_validated() -> None:
    with pytest.raises(ConfigError, match="lo"):
        testing.spd_matrices(3, lo=2.0, hi=1.0)


# --------------------------------------------------------------------------- initial conditions

OBST = (
    Obstacle("circle", center=np.array([0.5, -0.5]), radius=1.2),
    Obstacle("polygon", vertices=np.array([[2.0, 2.0], [4.0, 2.0], [3.0, 4.0]])),
)


@given(
    st.integers(2, 30).flatmap(
        lambda n: testing.initial_positions(n, box=(-5.0, 5.0), min_separation=0.6, obstacles=OBST)
    )
)
def test_initial_positions_separated_in_box_outside_obstacles(p: np.ndarray) -> None:
    assert pdist(p).min() >= 0.6
    assert np.all((p >= -5.0) & (p <= 5.0))
    for ob in OBST:
        assert not ob.contains(p).any()


def test_jittered_grid_reports_overcrowding() -> None:
    with pytest.raises(ConfigError, match="min_separation"):
        testing.jittered_grid(
            50, box=(0, 3), min_separation=1.0, order=range(100), jitter=np.zeros((50, 2))
        )


# --------------------------------------------------------------------------- moments, schedules


@given(testing.reference_schedules(max_waypoints=5))
def test_reference_schedules_are_valid_configs(wps: list) -> None:
    t = [w["t"] for w in wps]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    cfg = config_from_dict(
        {
            "swarm": {"n": 2},
            "network": {"topology": "complete"},
            "gains": {"B": 1.0, "Gamma": 1.0},
            "reference": {"waypoints": wps},
            "sim": {"t_end": 1.0},
        }
    )
    f = cfg.reference.f_star(np.array(t))
    assert np.all(moments.realisability_margin(f) >= -1e-9 * (1 + np.abs(f).max()))


@given(testing.configs(obstacles=True))
def test_config_moments_round_trip(cfg) -> None:
    f = moments.swarm_moments(cfg.swarm.p0)
    mu, th, a1, a2 = moments.shape_from_moments(f)
    back = moments.moments_from_shape(mu, th, a1, a2)
    # second moments are O(|p|^2) <= 72 here; round-off of the eigen-decomposition ~ 1e-13 * scale
    np.testing.assert_allclose(back, f, rtol=0, atol=1e-11 * (1 + np.abs(f).max()))
    # a2 is a variance: >= 0 up to the cancellation in M2y - mu_y**2 (collinear agents give
    # a2 = -3.6e-15 at |f| ~ 26; found by the ci profile)
    assert a1 >= a2 >= -1e-13 * (1 + np.abs(f).max())


# --------------------------------------------------------------------------- certificates


@settings(max_examples=8)
@given(st.lists(testing.spd_matrices(3, lo=0.2, hi=5.0), min_size=1, max_size=3))
def test_cqlf_found_for_negated_spd_family(mats: list) -> None:
    """-S_k (S_k SPD) share the Lyapunov function I: the certificate must say pass."""
    from hyswarm.certificates.cqlf import common_lyapunov, lyapunov_margin

    res = common_lyapunov([-m for m in mats], search_counterexample=False, dual=False)
    assert res.status == "pass"
    assert res.P is not None and lyapunov_margin(res.P, [-m for m in mats]) > 0


# --------------------------------------------------------------------------- simulations


@settings(max_examples=6)
@given(
    testing.configs(min_n=3, max_n=5, t_end=0.6, max_step=0.02, Gamma=(2.0, 2.0)),
    st.floats(0.0, 0.5),
)
def test_estimate_mean_tracks_moments_and_psi_decreases(cfg, gamma) -> None:
    """Along a simulation of (16)+(17): mean_i x_i = f(p) for every gamma >= 0 (w(0) = 0),
    and with Gamma = (1 + nu) I (the cross term of MODEL.md vanishes) Psi decreases."""
    from hyswarm.simulate import simulate, trace_checks

    raw = dict(cfg.raw)
    raw["estimator"] = {"kind": "pi", "gamma": gamma}
    raw["gains"] = {**raw["gains"], "nu": 1.0, "Delta": 0.0}
    raw["reference"] = {"waypoints": raw["reference"]["waypoints"][:1]}  # constant f*
    cfg = config_from_dict(raw)
    tr = simulate(cfg, check_halving=True)
    scale = 1 + np.abs(tr.f).max()
    np.testing.assert_allclose(tr.x.mean(axis=1), tr.f, rtol=0, atol=1e-9 * scale)
    psi = {c.id: c for c in trace_checks(tr, cfg)}["sim.psi-decrease"]
    assert psi.status == "pass", psi.detail
