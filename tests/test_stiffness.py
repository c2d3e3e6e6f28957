"""The one bound on the closed loop's fastest linear rate (hyswarm.stiffness)."""

from __future__ import annotations

import copy
import importlib
from pathlib import Path

import numpy as np
import pytest

from hyswarm.config import config_from_dict, load_config
from hyswarm.model import ClosedLoop, Graph, Hybrid
from hyswarm.solver import RK4_DISK_STABILITY, RK4_REAL_STABILITY
from hyswarm.stiffness import formations, rate_bound, stable_step

ROOT = Path(__file__).resolve().parents[1]
sim_mod = importlib.import_module("hyswarm.simulate")


def _R(z):
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def test_rk4_half_disk_radius() -> None:
    th = np.linspace(np.pi / 2, np.pi, 200001)
    r = np.linspace(0.0, 1.0, 2001)[:, None]
    inside = _R(RK4_DISK_STABILITY * r * np.exp(1j * th[::100]))
    assert np.all(inside <= 1.0 + 1e-12)  # the whole closed half-disk is stable
    assert np.max(_R(RK4_DISK_STABILITY * (1 + 1e-6) * np.exp(1j * th))) > 1.0  # not larger
    assert RK4_DISK_STABILITY < RK4_REAL_STABILITY
    np.testing.assert_array_equal(stable_step([0.0, 2.0]), [np.inf, RK4_DISK_STABILITY / 2.0])


def _cfg(kind: str, rng: np.random.Generator, n: int = 5):
    p = rng.uniform(-3, 3, (n, 2))
    Gam = rng.normal(size=(5, 5))
    Gam = Gam @ Gam.T + 0.5 * np.eye(5)
    D = rng.normal(size=(5, 5))
    raw = {
        "name": "t",
        "swarm": {"n": n, "initial": {"kind": "explicit", "positions": p.tolist(),
                                      "velocities": rng.normal(size=(n, 2)).tolist()}},
        "network": {"topology": "path"},
        "estimator": {"pi": {"kind": kind, "gamma": 0.7}, "dynamic": {"kind": kind},
                      "ramp": {"kind": kind, "alpha": 1.3}}[kind],
        "gains": {"B": [[2.0, 0.5], [-0.3, 1.0]], "Delta": (D @ D.T).tolist(),
                  "Gamma": Gam.tolist(), "nu": 1.0},
        "reference": {"waypoints": [{"t": 0.0, "mu": [0.5, -0.25], "a1": 2.0, "a2": 1.0,
                                     "theta": 0.3}]},
        "sim": {"t_end": 1.0, "max_step": 0.01},
    }  # fmt: skip
    return config_from_dict(raw)


def _jacobian_radius(model: ClosedLoop, y: np.ndarray, t: float) -> float:
    N = model.N
    graph = Graph.build(model.graph_edges(y[:, 0:2]), N, ramp=model.kind.value == "ramp")
    hyb = Hybrid(np.zeros(N, np.int8), np.full(N, -1, np.int64), graph)
    flat = y.ravel()
    d = flat.size
    jac = np.empty((d, d))
    hs = 1e-6 * np.maximum(1.0, np.abs(flat))
    for k in range(d):
        e = np.zeros(d)
        e[k] = hs[k]
        fp = model.rhs(t, (flat + e).reshape(y.shape), hyb).ravel()
        fm = model.rhs(t, (flat - e).reshape(y.shape), hyb).ravel()
        jac[:, k] = (fp - fm) / (2 * hs[k])
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


@pytest.mark.parametrize("kind", ["pi", "dynamic", "ramp"])
def test_bound_is_at_least_the_jacobians_spectral_radius(kind: str) -> None:
    """At the state given (moving, off target, Δ and a full Γ), for (17), (13) and (14)."""
    rng = np.random.default_rng({"pi": 1, "dynamic": 2, "ramp": 3}[kind])
    for _ in range(3):
        cfg = _cfg(kind, rng)
        model = ClosedLoop.from_configs([cfg])
        y = model.initial_state(np.asarray(cfg.swarm.p0), np.asarray(cfg.swarm.v0))
        if kind != "ramp":  # estimates away from phi(p): the Hessian term of law (16)
            y[:, 4:9] += rng.normal(scale=2.0, size=(model.N, 5))
        rho = _jacobian_radius(model, y, 0.0)
        err = model.estimates(y) - model.f_star_runs(0.0)[model.run_of]
        bound = rate_bound(y[:, 0:2], model.B, cfg.gains.Gamma, model.Delta, v=y[:, 2:4],
                           err=err, kind=kind, gamma=0.7 if kind == "pi" else 0.0, alpha=1.3,
                           lam_max=4.0)[0]  # fmt: skip  (path of 5: lambda_max < 4)
        assert rho <= bound * (1 + 1e-6)
        assert bound <= 4.0 * rho  # and not absurd


def test_formations_have_the_targets_moments() -> None:
    from hyswarm import moments

    rng = np.random.default_rng(5)
    p0 = rng.normal(size=(9, 2))
    fs = np.stack([moments.moments_from_shape([1.0, -2.0], 0.4, 3.0, 0.5),
                   moments.moments_from_shape([0.0, 0.0], 0.0, 1.0, 1.0)])  # fmt: skip
    P = formations(p0, fs)
    np.testing.assert_allclose(moments.swarm_moments(P), fs, rtol=1e-12, atol=1e-12)
    # a collinear start: the spanning-rectangle corners (8), where any agent can be
    line = np.stack([np.linspace(0, 1, 9), np.zeros(9)], axis=1)
    C = formations(line, fs[:1])
    np.testing.assert_allclose(np.sort(np.linalg.norm(C[0] - [1.0, -2.0], axis=1)),
                               [np.hypot(np.sqrt(27.0), np.sqrt(4.5))] * 4)  # fmt: skip


def test_issue_14_delta_gets_a_stable_step_from_the_engine() -> None:
    """Δ = diag(1350, 1350, 0, 0, 0) on the 12-agent cycle at max_step 0.01: the engine's old
    bound (|B| and the consensus, rate 4 /s, 'stable below 0.70 s') kept 0.01 s and the run
    went non-finite at t = 0.057 s; the Δ term puts the rate above B + 1350 = 1352 /s."""
    cfg = load_config(ROOT / "sims/examples/cycle12.toml")
    doc = copy.deepcopy(dict(cfg.raw))
    doc["gains"]["Delta"] = [1350.0, 1350.0, 0.0, 0.0, 0.0]
    cfg = config_from_dict(doc)
    tr = sim_mod.simulate(cfg, t_end=0.3, check_halving=False)
    assert tr.run.stiffness_rate >= 1352.0 and tr.run.max_step < RK4_DISK_STABILITY / 1352.0
    assert tr.run.status.value == "completed" and np.all(np.isfinite(tr.x))


def test_formation_pass_step_within_4x_of_the_largest_finite(monkeypatch) -> None:
    """The chosen step runs finite; four times it does not (measured: bound 0.0590 s, the
    largest finite step over 5 s (and over 25 s) 0.135-0.141 s by bisection: 2.3x)."""
    cfg = load_config(ROOT / "sims/formation_pass.toml")
    model = ClosedLoop.from_configs([cfg])
    y0 = model.initial_state(np.asarray(cfg.swarm.p0), np.asarray(cfg.swarm.v0))
    h = float(stable_step(model.fastest_linear_rate(y0, model.initial_hybrid(y0)))[0])
    monkeypatch.setattr(sim_mod, "stable_step", lambda r: np.full(np.shape(r), np.inf))

    def finite(step: float) -> bool:
        tr = sim_mod.simulate(cfg, t_end=5.0, max_step=step, check_halving=False)
        return tr.run.status.value == "completed" and bool(np.all(np.isfinite(tr.psi)))

    assert finite(h)
    assert not finite(4.0 * h)


def test_gain_tables_with_indices_equal_per_sample_gains_and_groups_are_separate() -> None:
    """The engine passes its gains as tables with each sample's row (no (m, 5, 5) copies):
    the same bound as the gains written out per sample, each group its own, a non-finite
    sample makes only its group unbounded."""
    rng = np.random.default_rng(11)
    m = 40
    P, V, E = rng.normal(size=(m, 2)), rng.normal(size=(m, 2)), rng.normal(size=(m, 5))
    Bt = rng.normal(size=(3, 2, 2)) + 2 * np.eye(2)
    Gt = np.stack([a @ a.T + 0.1 * np.eye(5) for a in rng.normal(size=(2, 5, 5))])
    Dt = np.stack([a @ a.T for a in rng.normal(size=(3, 5, 5))])
    bi, gi, di = rng.integers(0, 3, m), rng.integers(0, 2, m), rng.integers(0, 3, m)
    grp = (np.arange(m) >= 25).astype(np.int64)
    for kind in ("pi", "dynamic", "ramp"):
        kw = {"v": V, "err": E, "kind": kind, "gamma": 0.4, "alpha": 0.8, "lam_max": [3.0, 5.0],
              "groups": grp, "n_groups": 2}  # fmt: skip
        table = rate_bound(P, Bt, Gt, Dt, b_index=bi, gamma_index=gi, delta_index=di, **kw)
        full = rate_bound(P, Bt[bi], Gt[gi], Dt[di], **kw)
        np.testing.assert_array_equal(table, full)
        for g in (0, 1):  # each group alone
            s = grp == g
            alone = rate_bound(P[s], Bt[bi[s]], Gt[gi[s]], Dt[di[s]], v=V[s], err=E[s], kind=kind,
                               gamma=0.4, alpha=0.8, lam_max=[3.0, 5.0][g])[0]  # fmt: skip
            assert alone == table[g]
        Pn = P.copy()
        Pn[30, 0] = np.nan
        out = rate_bound(Pn, Bt, Gt, Dt, b_index=bi, gamma_index=gi, delta_index=di, **kw)
        assert out[0] == table[0] and out[1] == np.inf


def test_batch_bound_equals_each_runs_solo_bound() -> None:
    """ClosedLoop.fastest_linear_rate of a batch of runs with different Γ and Δ is each run's
    solo bound (a batch run equals its solo run)."""
    rng = np.random.default_rng(12)
    cfgs = [_cfg(kind, rng) for kind in ("pi", "pi", "pi")]
    model = ClosedLoop.from_configs(cfgs)
    y0 = model.initial_state(np.concatenate([np.asarray(c.swarm.p0) for c in cfgs]),
                             np.concatenate([np.asarray(c.swarm.v0) for c in cfgs]))  # fmt: skip
    batch = model.fastest_linear_rate(y0, model.initial_hybrid(y0))
    for k, c in enumerate(cfgs):
        solo = ClosedLoop.from_configs([c])
        ys = y0[k * c.n:(k + 1) * c.n]
        assert solo.fastest_linear_rate(ys, solo.initial_hybrid(ys))[0] == batch[k]
    assert len(set(batch.tolist())) == 3
