"""Obligations under delay, sampling and saturation (hyswarm.deployment.audit)."""

from __future__ import annotations

import numpy as np

from hyswarm import graphs
from hyswarm.deployment.audit import (
    audit_rows,
    consensus_delay_proof,
    derive_consensus_delay_proof,
    derive_mean_drift_identity,
    mean_drift_identity,
)


def _delayed_consensus_radius(adj, gain, m, T=0.01):
    """Spectral radius, off the consensus mode, of Euler steps of x' = -D x + gain A x(t - mT)."""
    n = adj.shape[0]
    D = np.diag(adj.sum(axis=1))
    dim = n * (m + 1)
    M = np.zeros((dim, dim))
    M[:n, :n] = np.eye(n) - T * D
    M[:n, m * n : (m + 1) * n] += T * gain * adj
    for j in range(1, m + 1):
        M[j * n : (j + 1) * n, (j - 1) * n : j * n] = np.eye(n)
    w = np.abs(np.linalg.eigvals(M))
    w = np.sort(w)[::-1]
    return w[1] if gain == 1.0 else w[0]  # gain 1: one eigenvalue 1 is the consensus mode


def test_consensus_delay_proof_is_decided_exactly():
    pr = derive_consensus_delay_proof()  # the derivation itself, not the disk cache
    assert consensus_delay_proof()["proved"] == pr["proved"]
    assert pr["proved"]
    assert pr["omega_squared"] == ["lambda*(-2*d + lambda)"]


def test_consensus_with_current_own_value_survives_long_delays():
    adj = graphs.laplacian(graphs.topology_edges("cycle", 6), n=6).toarray()
    adj = np.diag(np.diag(adj)) - adj
    for m in (1, 20, 200):
        assert _delayed_consensus_radius(adj, 1.0, m) < 1.0


def test_beyond_diagonal_dominance_a_delay_destabilises():
    """The boundary of the proof: neighbours weighted 1.5x their degree lose stability."""
    adj = graphs.laplacian(graphs.topology_edges("cycle", 6), n=6).toarray()
    adj = np.diag(np.diag(adj)) - adj
    assert _delayed_consensus_radius(adj, 1.5, 100) > 1.0


def test_mean_drift_identity():
    assert derive_mean_drift_identity()["identity_holds"]
    assert mean_drift_identity()["identity_holds"]


def test_rows_report_status_and_condition():
    import tomllib
    from pathlib import Path

    from hyswarm.config import config_from_dict
    from hyswarm.deployment.checks import margin_checks

    txt = (Path(__file__).resolve().parents[1] / "sims/examples/deployment.toml").read_text()
    cfg = config_from_dict(tomllib.loads(txt))
    rows = {c.id: c for c in margin_checks(cfg)}
    out = {c.id: c for c in audit_rows(cfg, rows)}
    assert out["deployment.audit.consensus_delay"].data["obligation"] == "proved"
    assert out["deployment.audit.mean_tracking"].data["obligation"] == "refuted"
    assert out["deployment.audit.mean_tracking"].data["relied_on"]
    cond = out["deployment.audit.psi_sampled"].data["condition"]
    assert f"{rows['deployment.sample_period'].data['bound']:.6g}" in cond
    assert all(c.status == "info" for c in out.values())


def _random_lin(seed, topology, n=7, bad=False):
    import dataclasses
    import tomllib

    from hyswarm import testing
    from hyswarm.config import config_from_dict
    from hyswarm.deployment import linear

    rng = np.random.default_rng(seed)
    q = testing.orthogonal_from(rng.standard_normal((5, 5)))
    G = q @ np.diag(rng.uniform(0.3, 5.0, 5)) @ q.T
    B = np.diag(rng.uniform(0.3, 3.0, 2)) + rng.uniform(-2, 2) * np.array([[0.0, -1.0], [1.0, 0.0]])
    txt = f"""
[swarm]
n = {n}
initial = {{ kind = "random", box = [-3.0, 3.0], seed = {seed}, min_separation = 0.3 }}
[network]
topology = "{topology}"
[gains]
B = {B.tolist()}
Delta = {rng.uniform(0, 1):.3f}
Gamma = {G.tolist()}
[reference]
waypoints = [{{ t = 0.0, mu = [{rng.uniform(-2, 2):.3f}, 0.5], a1 = 2.0, a2 = 0.7, theta = 0.4 }}]
[sim]
t_end = 1.0
"""
    lin = linear.linearise(config_from_dict(tomllib.loads(txt)))
    if bad:  # a damping whose symmetric part is indefinite: outside the theorem's hypotheses
        lin = dataclasses.replace(lin, Kv=lin.Kv - 3.0 * np.eye(2))
    return lin


def test_comm_loop_spectral_radius_below_one_for_random_gain_sets_and_graphs():
    w = np.geomspace(1e-3, 1e3, 400)
    for seed in range(6):
        for topology in ("path", "star", "complete"):
            lin = _random_lin(seed, topology)
            rho = np.abs(np.linalg.eigvals(lin.comm_loop(w))).max(axis=1)
            assert rho.max() < 1.0, (seed, topology, rho.max())


def test_comm_loop_bound_fails_without_positive_real_damping():
    w = np.geomspace(1e-3, 1e3, 400)
    worst = max(np.abs(np.linalg.eigvals(_random_lin(s, "path", bad=True).comm_loop(w))).max()
                for s in range(3))  # fmt: skip
    assert worst > 1.0
