"""Tests of hyswarm.validate: checks, tracking predictions, audit relevance, CLI, examples."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hyswarm import graphs
from hyswarm.cli import main
from hyswarm.config import config_from_dict, load_config
from hyswarm.validate import Settings, perturbed_initial_conditions, run
from hyswarm.validate.audit import audit_checks, relied_on
from hyswarm.validate.checks import graph_check, initial_laplacian, structural_checks
from hyswarm.validate.tracking import estimator_poles, steady_error, tracking_check
from hyswarm.verdict import Obligation

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "sims" / "examples"

SMALL = {
    "name": "small",
    "swarm": {
        "n": 5,
        "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 7, "min_separation": 0.5},
    },  # fmt: skip
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi", "gamma": 0.0},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0}]},
    "sim": {"t_end": 2.0, "max_step": 0.01},
}


def small(**changes: dict) -> object:
    raw = copy.deepcopy(SMALL)
    for sec, upd in changes.items():
        raw[sec] = {**raw.get(sec, {}), **upd}
    return config_from_dict(raw)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    # one audit cache per test session, not the user's home
    monkeypatch.setenv("HYSWARM_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


FAST = Settings.for_mode(True, perturbations=0, audit_budget_s=30.0)


# ----------------------------------------------------------------------------- structural


def test_structural_margins_are_the_eigenvalues() -> None:
    B = [[1.0, 0.5], [0.3, 2.0]]  # B + B^T = [[2, .8], [.8, 4]]: eigenvalues 3 -+ sqrt(1.64)
    cfg = small(gains={"B": B, "Delta": [0.0, 0.1, 0.2, 0.3, 0.4], "Gamma": [1, 2, 3, 4, 5]})
    by = {c.id: c for c in structural_checks(cfg)}
    np.testing.assert_allclose(by["gains.B"].margin, 3.0 - np.sqrt(1.64), rtol=1e-12)
    np.testing.assert_allclose(by["gains.Gamma"].margin, 1.0, rtol=1e-12)
    np.testing.assert_allclose(by["gains.Delta"].margin, 0.0, atol=1e-15)
    assert by["gains.nu"].margin == 1.0
    assert all(c.status == "pass" for c in by.values())


def test_disconnected_radius_graph_fails_graph_check() -> None:
    cfg = small(network={"topology": "radius", "radius": 0.1})
    L = initial_laplacian(cfg)
    assert not graphs.is_connected(L)
    c = graph_check(cfg, L)
    assert c.status == "fail" and c.margin == pytest.approx(0.0, abs=1e-12)
    ok = graph_check(small(), initial_laplacian(small()))
    np.testing.assert_allclose(ok.margin, 5.0, rtol=1e-10)  # complete graph on 5 nodes: lambda2 = n


# ----------------------------------------------------------------------------- tracking


def _path_laplacian(n: int) -> np.ndarray:
    return graphs.laplacian(graphs.topology_edges("path", n), n=n).toarray()


@pytest.mark.parametrize("kind,gamma", [("dynamic", 0.0), ("pi", 0.0), ("pi", 0.4)])
def test_steady_error_matches_integrated_estimator_on_a_ramp(kind: str, gamma: float) -> None:
    """(13)/(17) driven by z(t) = z0 + c t: the error after the transient equals the prediction."""
    n = 6
    L = _path_laplacian(n)
    rng = np.random.default_rng(0)
    z0 = rng.normal(size=(n, 5))
    c = rng.normal(size=(n, 5))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        x = y.reshape(n, 5)
        if kind == "dynamic":
            return (-L @ x + c).ravel()
        w = x - (z0 + c * t)  # x = w + z, wdot = -gamma w - L x, xdot = wdot + zdot
        return (-gamma * w - L @ x + c).ravel()

    T = 120.0  # 1/lambda2 of a 6-path is 3.7 s: the transient is gone to ~1e-14
    sol = solve_ivp(rhs, (0.0, T), z0.ravel(), rtol=1e-10, atol=1e-12)
    x = sol.y[:, -1].reshape(n, 5)
    z = z0 + c * T
    e_sim = x - z.mean(axis=0)
    e_pred = steady_error(kind, L, z, c, gamma=gamma)
    # the mean of the error is 0 for the PI estimator only up to exp(-gamma T) (w(0) = 0 here)
    np.testing.assert_allclose(e_pred, e_sim, atol=1e-6 * max(1.0, np.abs(e_sim).max()))


def test_ramp_estimator_has_no_ramp_error_and_parabola_error_over_alpha2() -> None:
    n, alpha = 5, 1.5
    L = _path_laplacian(n)
    rng = np.random.default_rng(1)
    c = rng.normal(size=(n, 5))
    z = rng.normal(size=(n, 5))
    np.testing.assert_array_equal(steady_error("ramp", L, z, c, np.zeros_like(c), alpha=alpha), 0)
    a = rng.normal(size=(n, 5))  # z = a t^2/2: (I+L)xdd = -2 alpha L xd - alpha^2 L x + a

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        x, xd = y[: n * 5].reshape(n, 5), y[n * 5 :].reshape(n, 5)
        xdd = np.linalg.solve(np.eye(n) + L, -2 * alpha * L @ xd - alpha**2 * L @ x + a)
        return np.concatenate([xd.ravel(), xdd.ravel()])

    T = 150.0
    sol = solve_ivp(rhs, (0.0, T), np.zeros(2 * n * 5), rtol=1e-10, atol=1e-12)
    x = sol.y[: n * 5, -1].reshape(n, 5)
    e_sim = x - (a * T**2 / 2).mean(axis=0)
    e_pred = steady_error("ramp", L, z, c, a, alpha=alpha)
    np.testing.assert_allclose(e_pred, e_sim, atol=1e-5 * np.abs(e_sim).max())


def test_estimator_poles_are_roots_of_the_mode_polynomials() -> None:
    lam = np.array([0.0, 0.3, 2.0, 7.0])
    np.testing.assert_allclose(estimator_poles("dynamic", lam)[:, 0], -lam[1:])
    np.testing.assert_allclose(estimator_poles("pi", lam, gamma=0.5)[:, 0], -(lam[1:] + 0.5))
    poles = estimator_poles("ramp", lam, alpha=2.0)
    s = poles[:, 0] + 1j * poles[:, 1]
    for l in lam[1:]:
        roots = np.roots([1 + l, 4.0 * l, 4.0 * l])
        for r in roots:
            assert np.min(np.abs(s - r)) < 1e-9
    assert np.all(poles[:, 0] < 0)
    # and python-control's poles of the mode transfer functions (hyswarm.consensus_tf)
    from hyswarm.consensus_tf import mode_poles

    for kind, kw in (("dynamic", {}), ("pi", {"gamma": 0.5}), ("ramp", {"alpha": 2.0})):
        mine = estimator_poles(kind, lam, **kw)
        mine_c = np.sort_complex(mine[:, 0] + 1j * mine[:, 1])
        theirs = np.sort_complex(np.concatenate([mode_poles(l, kind, **kw) for l in lam[1:]]))
        np.testing.assert_allclose(mine_c, theirs, atol=1e-9)


def test_tracking_check_without_trace_fails_only_the_sparse_graph_ramp() -> None:
    ramp = {"waypoints": [
        {"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0},
        {"t": 10.0, "mu": [2.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0},
    ]}  # fmt: skip
    complete = small(reference=ramp, estimator={"kind": "dynamic"}, sim={"t_end": 10.0})
    path = small(reference=ramp, estimator={"kind": "dynamic"}, network={"topology": "path"},
                 sim={"t_end": 10.0})  # fmt: skip
    c1, c2 = tracking_check(complete, None), tracking_check(path, None)
    # rigid translation at speed r = 0.2: the M2x slope of agent i is 2 r q_ix, the Mxy slope
    # r q_iy; on the complete graph L^+ = I/n on the disagreement space
    q = np.asarray(complete.swarm.p0) - np.asarray(complete.swarm.p0).mean(axis=0)
    e = np.zeros((5, 5))
    e[:, 2] = 2 * 0.2 * q[:, 0] / 5
    e[:, 3] = 0.2 * q[:, 1] / 5
    rms = np.sqrt(np.mean(np.sum(e**2, axis=1)))
    np.testing.assert_allclose(c1.data["evaluations"][0]["predicted_rms"], rms, rtol=1e-9)
    assert c1.status == "pass" and c2.status == "fail"
    assert c2.margin < 0 < c1.margin


# ----------------------------------------------------------------------------- audit relevance


def _ob(id: str, status: str) -> Obligation:
    return Obligation(id, "claim", "eq. (19)", status, None, "a counterexample", {})  # type: ignore[arg-type]


def test_refuted_delta0_fails_only_when_relied_on() -> None:
    relied = small(gains={"Gamma": [1.0, 1.0, 0.5, 0.5, 0.5]})
    cancel = small(gains={"Gamma": 2.0, "nu": 1.0})  # Gamma = (1 + nu) I: no cross term
    assert relied_on(relied, "eq19.delta0")[0] and not relied_on(cancel, "eq19.delta0")[0]
    ramp14 = small(gains={"Gamma": [1.0, 1.0, 0.5, 0.5, 0.5]}, estimator={"kind": "ramp"})
    assert not relied_on(ramp14, "eq19.delta0")[0]  # (19) is derived for (17)/(13), not (14)
    assert audit_checks(relied, [_ob("eq19.delta0", "refuted")])[0].status == "fail"
    assert audit_checks(cancel, [_ob("eq19.delta0", "refuted")])[0].status == "info"
    # an undecided obligation the gain set relies on is inconclusive, never a pass
    assert audit_checks(relied, [_ob("eq19.delta0", "unknown")])[0].status == "inconclusive"
    # refuted-but-informational: the ramp claim is judged by the constant-interval Psi check
    assert audit_checks(relied, [_ob("eq19.ramp", "refuted")])[0].status == "info"


def test_gamma_positive_relies_on_refuted_eq19_gamma() -> None:
    cfg = small(estimator={"kind": "pi", "gamma": 0.5})
    assert audit_checks(cfg, [_ob("eq19.gamma", "refuted")])[0].status == "fail"
    assert audit_checks(small(), [_ob("eq19.gamma", "refuted")])[0].status == "info"


# ----------------------------------------------------------------------------- perturbations


def test_perturbations_are_seeded_and_keep_agents_apart() -> None:
    cfg = small()
    s = Settings(seed=3)
    p1, v1, seed1 = perturbed_initial_conditions(cfg, 2, s)
    p2, v2, seed2 = perturbed_initial_conditions(cfg, 2, s)
    p3, _, _ = perturbed_initial_conditions(cfg, 3, s)
    assert seed1 == seed2 == 5
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(v1, v2)
    assert not np.allclose(p1, p3) and not np.allclose(p1, cfg.swarm.p0)
    d = np.linalg.norm(p1[:, None] - p1[None], axis=-1) + np.eye(5) * 1e9
    assert d.min() >= 0.5 * cfg.swarm.min_separation


def test_a_start_that_kept_the_nominal_positions_is_said(monkeypatch: pytest.MonkeyPatch) -> None:
    # after 100 rejected draws a start falls back to the nominal positions; it was still
    # counted as a perturbed start without a word (found by review)
    from hyswarm.validate import batch

    real = batch.perturbed_initial_conditions

    def fallback_for_k1(config, k, settings):  # type: ignore[no-untyped-def]
        p, v, seed = real(config, k, settings)
        return (np.array(config.swarm.p0) if k == 1 else p), v, seed

    monkeypatch.setattr(batch, "perturbed_initial_conditions", fallback_for_k1)
    cfg = small(sim={"t_end": 2.0})
    chk, runs = batch.perturbation_check(cfg, Settings.for_mode(True, perturbations=2, workers=1))
    assert [r["nominal_positions"] for r in runs] == [False, True]
    assert chk.data["nominal_position_seeds"] == [runs[1]["seed"]]
    assert "1 of 2 starts kept the nominal positions" in chk.detail


# ----------------------------------------------------------------------------- end to end


def test_validate_small_passing_scenario_all_pieces() -> None:
    # the audit's time budget is generous here: under load a cold obligation took > 10 s (the
    # quick default) and came back undecided; this test is about the pieces, not the budget
    cfg = small(sim={"t_end": 7.0})
    v = run(cfg, settings=Settings.for_mode(True, perturbations=2, workers=1, audit_budget_s=60.0))
    ids = {c.id for c in v.result.checks}
    for want in ("gains.B", "graph.initial", "gains.psi_decrease", "sim.psi-decrease",
                 "sim.target-reached", "estimator.tracking", "perturbed.batch", "audit.eq19"):  # fmt: skip
        assert want in ids, want
    bad = [(c.id, c.detail) for c in v.result.checks if c.status not in ("pass", "info")]
    assert v.result.verdict == "pass", bad
    assert v.result.meta["estimator"]["poles"] and v.trace is not None
    batch = next(c for c in v.result.checks if c.id == "perturbed.batch")
    assert batch.data["seeds"] == [0, 1]


def test_cli_bad_config_exit_2_and_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (EXAMPLES / "gains_disconnected.toml").read_text().replace("B = 2.0", "B = -1.0")
    )
    out = tmp_path / "out.json"
    rep = tmp_path / "out.html"
    code = main(["validate", str(bad), "--json", str(out), "--report", str(rep), "--quick"])
    assert code == 2
    err = capsys.readouterr().err
    assert "gains.B" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == [bad]


def test_cli_json_verdict_and_trace(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    code = main(
        ["validate", str(EXAMPLES / "gains_disconnected.toml"), "--json", str(out), "--quick"]
    )
    doc = json.loads(out.read_text())
    assert code == 1 and doc["verdict"] == "fail"
    for c in doc["checks"]:
        assert set(c) >= {"id", "title", "status", "margin", "detail", "evidence"}
        assert c["status"] in ("pass", "fail", "inconclusive", "info")
        assert c["evidence"] in ("exact", "interval", "floating-point", "sampled", "simulation")
        assert c["margin"] is None or isinstance(c["margin"], (int, float))
    failing = {c["id"] for c in doc["checks"] if c["status"] == "fail"}
    assert "graph.initial" in failing
    # info rows (claims not relied on) are counted apart and never decide the verdict
    info = [c for c in doc["checks"] if c["status"] == "info"]
    assert info and all(
        c["id"].startswith(("audit.", "deployment."))
        or c["id"] in ("sim.final-xi", "sim.moment-conditioning", "sim.step")
        for c in info
    )
    assert (tmp_path / doc["meta"]["trace"]).exists()


# ----------------------------------------------------------------------------- example gain sets

EXPECTED = {
    "gains_cross_terms.toml": ("fail", {"gains.psi_decrease", "audit.eq19.delta0"}),
    "gains_ramp_dynamic.toml": ("fail", {"estimator.tracking"}),
    "gains_disconnected.toml": ("fail", {"graph.initial", "sim.connectivity"}),
    "gains_weak_braking.toml": ("fail", {"sim.clearance"}),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_gain_sets_fail_for_the_stated_reason(name: str) -> None:
    verdict, failing = EXPECTED[name]
    # no perturbation batch: more checks can only add failures, never remove one
    res = run(load_config(EXAMPLES / name), settings=FAST).result
    got = {c.id for c in res.checks if c.status == "fail"}
    assert res.verdict == verdict
    assert failing <= got, (failing, got)


def test_quick_perturbation_horizon() -> None:
    from hyswarm.validate.batch import perturb_horizon

    ramp = {"waypoints": [
        {"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0},
        {"t": 3.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0},
        {"t": 9.0, "mu": [2.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0},
    ]}  # fmt: skip
    cfg = small(reference=ramp, sim={"t_end": 40.0})
    assert perturb_horizon(cfg, Settings.for_mode(True)) == 10.0  # max(3, 40 / 4)
    assert perturb_horizon(cfg, Settings.for_mode(False)) == 40.0
    assert perturb_horizon(cfg, Settings(perturb_t_end=100.0)) == 40.0
    short = small(reference=ramp, sim={"t_end": 8.0})
    assert perturb_horizon(short, Settings.for_mode(True)) == 3.0


def test_thin_trace_keeps_ends_and_extremes() -> None:
    from hyswarm.simulate import simulate
    from hyswarm.validate import thin_trace

    tr = simulate(small(), check_halving=False)
    th = thin_trace(tr, 50)
    assert len(th.t) <= 50 < len(tr.t) and th.meta["thinned_from"] == len(tr.t)
    assert th.t[0] == tr.t[0] and th.t[-1] == tr.t[-1]
    assert th.min_distance.min() == tr.min_distance.min()
    assert th.p.shape == (len(th.t), 5, 2) and th.mode.shape == (len(th.t), 5)
    np.testing.assert_array_equal(th.psi, tr.psi[np.searchsorted(tr.t, th.t)])


def test_structural_gain_checks_are_decided_exactly() -> None:
    # gains.Delta passed a Delta with eigenvalue -1e-13 (absolute tolerance 1e-12); the
    # definiteness of B + B^T, Gamma and Delta is now decided by exact LDL^T (evidence exact)
    import dataclasses

    cfg = small()
    by = {c.id: c for c in structural_checks(cfg)}
    for cid in ("gains.B", "gains.Gamma", "gains.Delta", "gains.nu"):
        assert by[cid].status == "pass" and by[cid].evidence == "exact", cid
    d = np.zeros(np.shape(cfg.gains.Delta))
    d[..., 0, 0] = -1e-13
    neg = dataclasses.replace(cfg, gains=dataclasses.replace(cfg.gains, Delta=d))
    assert {c.id: c for c in structural_checks(neg)}["gains.Delta"].status == "fail"
    # an exactly singular PSD Delta (rank one) passes; Gamma singular (PSD, not PD) fails
    one = np.zeros((5, 5))
    one[:2, :2] = [[0.3, 0.3], [0.3, 0.3]]
    d1 = np.broadcast_to(one, np.shape(cfg.gains.Delta)).copy()
    sing = dataclasses.replace(cfg, gains=dataclasses.replace(cfg.gains, Delta=d1, Gamma=one))
    by = {c.id: c for c in structural_checks(sing)}
    assert by["gains.Delta"].status == "pass" and by["gains.Gamma"].status == "fail"


def _runs(*checks: list[tuple[str, str, float | None, str]]) -> list[dict[str, object]]:
    return [
        {"k": k, "seed": k, "nominal_positions": False, "checks": c} for k, c in enumerate(checks)
    ]


def test_perturbed_batch_margin_is_one_quantity() -> None:
    # the batch's margin is the deciding check's worst run, never a minimum across checks in
    # different units (a Psi round-off margin of 2.8e-11 was shown as the batch's margin in metres)
    from hyswarm.validate import Settings
    from hyswarm.validate.batch import perturbation_check

    cfg = load_config(EXAMPLES.parent / "formation_pass.toml")
    st = Settings.for_mode(True, perturbations=2, workers=1)
    both_pass = _runs(
        [("sim.collision", "pass", 0.30, "m"), ("sim.psi-decrease", "pass", 2.8e-11, "rate")],
        [("sim.collision", "pass", 0.20, "m"), ("sim.psi-decrease", "pass", 5e-11, "rate")],
    )
    chk, _ = perturbation_check(cfg, st, both_pass)
    assert chk.status == "pass" and chk.margin is None and chk.data["margin_of"] is None
    assert chk.data["margins"]["sim.collision"]["margin"] == 0.20
    assert chk.data["margins"]["sim.psi-decrease"]["seed"] == 0
    one_fails = _runs(
        [("sim.collision", "fail", -0.05, "m"), ("sim.psi-decrease", "pass", 2.8e-11, "rate")],
        [("sim.collision", "fail", -0.10, "m"), ("sim.psi-decrease", "pass", 5e-11, "rate")],
    )
    chk, _ = perturbation_check(cfg, st, one_fails)
    assert chk.status == "fail" and chk.margin == -0.10 and chk.data["margin_of"] == "sim.collision"
