"""Obligations under delay, sampling and saturation (hyswarm.deployment.audit)."""

from __future__ import annotations

import numpy as np

from hyswarm import graphs
from hyswarm.deployment.audit import audit_rows, consensus_delay_proof, mean_drift_identity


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
    pr = consensus_delay_proof()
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
