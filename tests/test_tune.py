"""hyswarm tune: Psi-decrease synthesis, the stable step, blockers, and the shipped examples."""

from __future__ import annotations

import copy
import importlib
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyswarm import _toml, load_config
from hyswarm.certificates import run_checks
from hyswarm.certificates.gain_condition import gain_condition, psi_block, psi_block_expr
from hyswarm.cli import main
from hyswarm.config import config_from_dict
from hyswarm.simulate import simulate
from hyswarm.solver import RK4_DISK_STABILITY
from hyswarm.tune import TUNABLE, stable_step, synthesize

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "sims" / "paper_fig4_7.toml"
CYCLE = REPO / "sims" / "examples" / "cycle12.toml"

TINY: dict[str, Any] = {
    "name": "tiny",
    "swarm": {"n": 4, "initial": {"kind": "random", "box": [-2.0, 2.0], "seed": 3,
                                  "min_separation": 0.5}},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 2.0, "Delta": 0.0, "Gamma": [3.0, 3.0, 2.5, 2.5, 2.5], "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0,
                                 "theta": 0.0}]},
    "sim": {"t_end": 8.0, "max_step": 0.02},
}  # fmt: skip


def _lam2(cfg) -> float:
    return float(next(c for c in run_checks(cfg) if c.id == "gains.psi_decrease").data["lam2_lower"])


def test_psi_block_expr_is_psi_block() -> None:
    rng = np.random.default_rng(0)
    a = rng.standard_normal((5, 5))
    d, g = a @ a.T, np.diag(rng.uniform(0.5, 3.0, 5))
    expr = psi_block_expr(d, g, 0.7, 1.3, 0.7 * 0.2).value
    np.testing.assert_allclose(expr, psi_block(d, g, 0.7, 1.3, 0.2), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("fix", [(), ("Gamma", "nu"), ("Gamma",)], ids=str)
@pytest.mark.parametrize("objective", ["min-gain", "max-margin"])
def test_synthesis_passes_the_recheck_and_the_boundary_does_not(fix, objective) -> None:
    cfg = load_config(PAPER)
    lam2 = _lam2(cfg)
    s = synthesize(cfg, lam2, objective=objective, fix=fix)
    assert s.status == "pass"
    # independent re-check, at the certified lambda2 and the written nu
    assert gain_condition(s.Delta, s.Gamma, lam2, nu=s.nu).status == "pass"
    if "Gamma" in fix:
        np.testing.assert_array_equal(s.Gamma, np.asarray(cfg.gains.Gamma))
    if "nu" in fix:
        assert s.nu == cfg.gains.nu
    # just beyond the boundary: the least Delta at the certified lambda2 is M^T M / (4 (1+nu) lam2)
    # (eps -> 0); 2% below it on the live rows the condition must not hold
    m = (1 + s.nu) * np.eye(5) - s.Gamma
    dmin = m.T @ m / (4 * (1 + s.nu) * lam2)
    assert np.all(np.diag(s.Delta) >= np.diag(dmin) * (1 + s.margin) * (1 - 1e-9))
    assert gain_condition(0.98 * dmin, s.Gamma, lam2, nu=s.nu).status != "pass"


def test_synthesis_with_everything_fixed_keeps_the_gains() -> None:
    cfg = load_config(PAPER)
    s = synthesize(cfg, _lam2(cfg), fix=("Gamma", "nu", "Delta"))
    np.testing.assert_array_equal(s.Delta, np.zeros((5, 5)))
    assert s.status == "inconclusive"  # Delta = 0 with Gamma != (1+nu) I cannot pass


def test_stiff_delta_gets_a_stable_step(monkeypatch) -> None:
    """Issue 14: Delta = diag(1350, 1350, 0, 0, 0) with max_step = 0.01 diverges."""
    # the engine's stiffness prediction would pick a stable step: take the configured one
    monkeypatch.setattr(importlib.import_module("hyswarm.simulate"), "stable_step",
                        lambda r: np.full(np.shape(r), np.inf))
    doc = copy.deepcopy(dict(load_config(PAPER).raw))
    doc["gains"].update(Delta=[1350.0, 1350.0, 0.0, 0.0, 0.0], Gamma=[40.0, 40.0, 2.0, 2.0, 2.0])
    cfg = config_from_dict(doc)
    h, rho, why = stable_step(cfg)
    assert rho >= 1350.0 and h < 0.01 and "max_step 0.01 ->" in why
    assert h * rho <= RK4_DISK_STABILITY  # inside RK4's stable half-disk
    assert h > RK4_DISK_STABILITY / rho / 4  # halving stops at the first stable step
    fast = simulate(cfg, t_end=0.3, max_step=h, check_halving=False)
    slow = simulate(cfg, t_end=0.3, check_halving=False)
    assert fast.meta["status"] == "completed" and np.all(np.isfinite(fast.psi))
    assert slow.meta["status"] == "nonfinite"  # the step tune replaces


def _run_tune(tmp_path: Path, doc: dict[str, Any], *extra: str) -> tuple[int, Path, str]:
    src = tmp_path / "in.toml"
    src.write_text(_toml.dumps(doc))
    out = tmp_path / "out.toml"
    rc = main(["tune", str(src), "--out", str(out), "--quick", *extra])
    return rc, out, str(src)


def test_disconnected_network_is_blocked_without_search(tmp_path: Path, capsys) -> None:
    doc = copy.deepcopy(TINY)
    doc["network"] = {"topology": "explicit", "edges": [[0, 1], [2, 3]]}
    rc, out, _ = _run_tune(tmp_path, doc)
    text = capsys.readouterr()
    assert rc == 1 and not out.exists()
    assert "blocked by graph.initial" in text.out and "validating" not in text.out
    assert "graph.initial" in text.err


def test_ramp_estimator_is_blocked(tmp_path: Path, capsys) -> None:
    doc = copy.deepcopy(TINY)
    doc["estimator"] = {"kind": "ramp", "alpha": 1.0}
    rc, out, _ = _run_tune(tmp_path, doc)
    assert rc == 1 and not out.exists()
    assert "blocked by gains.psi_decrease" in capsys.readouterr().out


def test_tiny_tune_passes_and_changes_only_gains(tmp_path: Path, capsys) -> None:
    rc, out, src = _run_tune(tmp_path, TINY, "--fix", "Gamma,nu")
    text = capsys.readouterr().out
    assert rc == 0, text
    new = tomllib.loads(out.read_text())
    diff = _toml.key_diff(tomllib.loads(Path(src).read_text()), new)
    assert [d["key"] for d in diff] == ["gains.Delta"]
    assert {d["key"] for d in diff} <= set(TUNABLE)
    assert new["gains"]["Gamma"] == TINY["gains"]["Gamma"] and new["gains"]["nu"] == 1.0
    assert "-Delta = 0.0" in text and "+Delta = [" in text  # the TOML diff is printed
    res = tmp_path / "v.json"
    assert main(["validate", str(out), "--quick", "--json", str(res)]) == 0
    assert json.loads(res.read_text())["verdict"] == "pass"


def test_bad_arguments_are_bad_input(tmp_path: Path) -> None:
    src = tmp_path / "in.toml"
    src.write_text(_toml.dumps(TINY))
    out = str(tmp_path / "o.toml")
    assert main(["tune", str(src), "--out", out, "--fix", "k_gyro"]) == 2
    assert main(["tune", str(src), "--out", out, "--objective", "fastest"]) == 2
    assert main(["tune", str(src), "--out", str(src)]) == 2
    assert main(["tune", str(src), "--out", out, "--budget", "-1"]) == 2


def test_search_moves_respect_the_config_bounds() -> None:
    from hyswarm.tune import _apply_move

    vals = {"k_gyro": 1.0, "k_brake": 1.0, "r_s": 1.0, "alpha_s_deg": 150.0,
            "hysteresis_r": 0.0, "hysteresis_deg": 20.0, "max_step": 0.01}  # fmt: skip
    up = _apply_move(vals, ("alpha_s_deg", "times", 1.5))
    assert up is not None and up["alpha_s_deg"] + up["hysteresis_deg"] == 180.0
    assert _apply_move(up, ("alpha_s_deg", "times", 1.5)) is None  # already at the bound
    h = _apply_move(vals, ("hysteresis_r", "atleast", 0.25))
    assert h is not None and h["hysteresis_r"] == 0.25
    h2 = _apply_move(h, ("hysteresis_r", "atleast", 0.25))
    assert h2 is not None and h2["hysteresis_r"] == 0.5  # already there: doubled
    assert _apply_move(vals, ("k_brake", "times", 2.0))["k_brake"] == 2.0  # type: ignore[index]


def test_search_stops_at_its_budget() -> None:
    from hyswarm.tune import avoidance_search

    doc = copy.deepcopy(TINY)
    doc["avoidance"] = {"r_s": 0.5, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 1.0,
                        "obstacles": [{"kind": "circle", "center": [5.0, 5.0], "radius": 0.5}]}  # fmt: skip
    cfg = config_from_dict(doc)
    seen: list[str] = []
    found, log = avoidance_search(cfg, budget_s=0.0, quick=True, accept=lambda d: True,
                                  say=seen.append)  # fmt: skip
    assert found is None and log.evaluations <= 1 + 2  # the starting point only
    assert not log.exhausted  # the budget ran out: tune reports inconclusive (exit 3), not fail


# ----------------------------------------------------------------------------- settling mode


def _at_final_waypoint(path: Path, **gains: Any) -> dict[str, Any]:
    """The scenario held at its final waypoint from t = 0, without avoidance."""
    doc = copy.deepcopy(dict(load_config(path).raw))
    last = dict(doc["reference"]["waypoints"][-1], t=0.0)
    doc["reference"]["waypoints"] = [last]
    doc.pop("avoidance", None)
    doc["gains"].update(gains)
    return doc


def test_final_formation_has_the_target_moments() -> None:
    from hyswarm.moments import phi
    from hyswarm.tune import final_formation

    cfg = load_config(PAPER)
    f = phi(final_formation(cfg)).mean(axis=0)
    f_star = np.asarray(cfg.reference.waypoints[-1].f)
    np.testing.assert_allclose(f, f_star, rtol=1e-12, atol=1e-12 * float(np.abs(f_star).max()))


def test_settling_mode_is_the_simulated_decay() -> None:
    """The linearised slowest shape mode is what a simulation near the target decays at."""
    from hyswarm.tune import final_formation, settling_mode

    cfg = config_from_dict(_at_final_waypoint(CYCLE))
    sm = settling_mode(cfg)
    assert sm is not None and 1.0 < sm.tau < 20.0
    p = final_formation(cfg) + 0.02 * np.random.default_rng(0).standard_normal((cfg.n, 2))
    tr = simulate(cfg, p0=p, t_end=10 * sm.tau, max_step=0.02, check_halving=False)
    err = np.linalg.norm(tr.f - tr.f_star, axis=1)
    i, j = np.searchsorted(tr.t, [7 * sm.tau, 10 * sm.tau - 1e-9])
    tau_sim = (tr.t[j] - tr.t[i]) / np.log(err[i] / err[j])
    assert abs(tau_sim - sm.tau) <= 0.1 * sm.tau, (tau_sim, sm.tau)
    # and a loop twice as damped is measurably slower (the rate is not a constant)
    slow = settling_mode(config_from_dict(_at_final_waypoint(CYCLE, B=8.0)))
    assert slow is not None and slow.tau > 1.5 * sm.tau


def test_paper_target_is_slow_because_it_is_far_from_the_origin() -> None:
    """Issue 14's root cause, pinned: at the paper's final centre (17, 17) m the raw second
    moments trade a covariance error for a small centre error, and the slowest shape mode of
    the paper's gains is far slower than the 9 s between the last waypoint and t_end; the same
    gains with the final centre at the origin are several times faster.  Raising Gamma's
    second-moment weights to 1 + nu (tune's second variant) makes it slower still: the
    certificate's Delta on the centre rows damps that mode."""
    from hyswarm.tune import settling_mode

    cfg = load_config(PAPER)
    sm = settling_mode(cfg)
    assert sm is not None and sm.window == 9.0
    assert sm.tau > 3 * sm.window and sm.residual > 0.7
    doc = copy.deepcopy(dict(cfg.raw))
    doc["reference"]["waypoints"][-1]["mu"] = [0.0, 0.0]
    near = settling_mode(config_from_dict(doc))
    assert near is not None and near.tau < sm.tau / 3
    doc = copy.deepcopy(dict(cfg.raw))
    doc["gains"].update(Gamma=[40.0, 40.0, 2.0, 2.0, 2.0], Delta=[11.29, 11.29, 0.0, 0.0, 0.0])
    raised = settling_mode(config_from_dict(doc))
    assert raised is not None and raised.tau > 3 * sm.tau


def _ramp_to(mu: float, t_end: float = 30.0) -> dict[str, Any]:
    """6 agents, weak second-moment weights, a ramp of the centre to (mu, mu) over 1..9 s."""
    doc = copy.deepcopy(TINY)
    doc["swarm"]["n"] = 6
    doc["gains"] = {"B": 2.0, "Delta": 0.0, "Gamma": [20.0, 20.0, 0.02, 0.02, 0.02], "nu": 1.0}
    wp = {"mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0, "theta": 0.0}
    doc["reference"] = {"waypoints": [dict(wp, t=0.0), dict(wp, t=1.0),
                                      dict(wp, t=9.0, mu=[mu, mu])]}  # fmt: skip
    doc["sim"] = {"t_end": t_end, "max_step": 0.02}
    return doc


def test_target_sweep_reaches_a_near_target_and_not_a_far_one() -> None:
    """The sweep of Gamma's second-moment weights (certified nu, Delta for each) finds gains that
    reach a target 1.4 m from the origin although the configured ones are too slow (tau = 135 s);
    the same family, the same swarm and a target 24 m out: no point reaches it, and every
    point's slowest shape mode is far slower than the 21 s left after the ramp."""
    from hyswarm.tune import settling_mode, target_sweep

    near = config_from_dict(_ramp_to(1.0))
    sm = settling_mode(near)
    assert sm is not None and sm.tau > 5 * sm.window  # the configured gains are too slow
    pts = target_sweep(near, _lam2(near), _ramp_to(1.0))
    assert len(pts) >= 3
    reached = [p for p in pts if p.target.status == "pass"]
    assert reached and all(p.tau < sm.window / 2 for p in reached)
    for p in pts:  # the certificate holds for every point, at the written values
        cfg = config_from_dict(p.doc)
        assert gain_condition(np.asarray(cfg.gains.Delta)[0], cfg.gains.Gamma, _lam2(cfg),
                              nu=cfg.gains.nu).status == "pass"  # fmt: skip
    far = config_from_dict(_ramp_to(17.0))
    pts_far = target_sweep(far, _lam2(far), _ramp_to(17.0))
    assert len(pts_far) >= 3 and not any(p.target.status == "pass" for p in pts_far)
    assert min(p.tau for p in pts_far) > 10 * 21.0


def test_tune_end_to_end_near_target_passes_far_target_says_why(tmp_path: Path, capsys) -> None:
    """The two shipped tune runs in small (README: `tune sims/paper_fig4_7.toml`, minutes):
    the weak second-moment weights are raised and the near target passes validate; the far
    target: every family certified with the paper's Psi is blocked by sim.target-reached (the
    sweep's numbers and the slow mode), the centred family with Psi weighted by P = Gamma
    (Delta = 0) reaches it, and what blocks is then the PI estimator's ramp lag
    (estimator.tracking: a 24 m ramp in 8 s), outside the gains."""
    rc, out, _ = _run_tune(tmp_path, _ramp_to(1.0))
    text = capsys.readouterr().out
    assert rc == 0, text
    res = tmp_path / "v.json"
    assert main(["validate", str(out), "--quick", "--json", str(res)]) == 0
    assert json.loads(res.read_text())["verdict"] == "pass"
    capsys.readouterr()
    far = tmp_path / "far"
    far.mkdir()
    rc, out, _ = _run_tune(far, _ramp_to(17.0))
    text = capsys.readouterr()
    assert rc == 1 and not out.exists()
    assert "blocked by sim.target-reached" in text.out
    assert "why, in numbers: the loop linearised at the final formation" in text.out
    assert "weighting the error in centred coordinates" in text.out  # the second family
    assert "T centred at (8.5, 8.5) m" in text.out
    assert text.out.count("  Gamma = [20 x2, ") >= 3  # the sweep's rows
    assert "tuning on from the swept gain set" in text.out and "P = Gamma, Delta = 0" in text.out
    assert "already holds: Psi with P = Gamma" in text.out
    assert "blocked by estimator.tracking" in text.out and "estimator.tracking" in text.err


def test_search_tries_the_aimed_fixes_together_first(monkeypatch) -> None:
    """A candidate failing chattering and shell guards gets hysteresis and a halved step in one
    run (FIXES), not one move per run through the round robin."""
    import hyswarm.tune as tune_mod

    doc = copy.deepcopy(TINY)
    doc["avoidance"] = {"r_s": 0.5, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 1.0,
                        "obstacles": [{"kind": "circle", "center": [5.0, 5.0], "radius": 0.5}]}  # fmt: skip
    cfg = config_from_dict(doc)
    seen: list[dict[str, float]] = []

    def fake(config, p0=None, v0=None, t_end=None):
        av, h = config.raw["avoidance"], config.sim.max_step
        bad = ([] if av.get("hysteresis_deg", 0.0) >= 20.0 else ["sim.chattering"]) + (
            [] if h <= 0.01 else ["sim.shell-guards"])  # fmt: skip
        if p0 is None:
            seen.append({"hyst": av.get("hysteresis_deg", 0.0), "h": h})
        return [(len(bad), 1.0, bad)] * (1 if p0 is None else len(p0))

    monkeypatch.setattr(tune_mod, "_score_run", fake)
    found, log = tune_mod.avoidance_search(cfg, budget_s=60.0, quick=True,
                                           accept=lambda d: True, say=lambda s: None)  # fmt: skip
    assert found is not None
    assert len(seen) == 2  # the start, then both fixes at once
    assert found["avoidance"]["hysteresis_deg"] == 20.0 and found["sim"]["max_step"] == 0.01
    # one fix alone is not enough here: the round robin alone would need more runs
    seen.clear()
    monkeypatch.setattr(tune_mod, "FIXES", {})
    found2, _ = tune_mod.avoidance_search(cfg, budget_s=60.0, quick=True,
                                          accept=lambda d: True, say=lambda s: None)  # fmt: skip
    assert found2 is not None and len(seen) > 2


def test_nominal_checks_are_cached_across_written_out_defaults(monkeypatch) -> None:
    """The search's first candidate is the start with its avoidance defaults written out: the
    same run, simulated once; a changed gain is a new run."""
    import importlib

    import hyswarm.tune as tune_mod

    sim_mod = importlib.import_module("hyswarm.simulate")
    doc = copy.deepcopy(TINY)
    doc["sim"]["t_end"] = 2.0
    doc["avoidance"] = {"r_s": 0.5, "alpha_s_deg": 30.0,
                        "obstacles": [{"kind": "circle", "center": [5.0, 5.0], "radius": 0.5}]}  # fmt: skip
    calls: list[int] = []
    real = sim_mod.simulate
    monkeypatch.setattr(sim_mod, "simulate", lambda *a, **k: calls.append(1) or real(*a, **k))
    tune_mod._NOMINAL.clear()
    first = tune_mod._nominal_checks(config_from_dict(doc))
    vals = tune_mod._avoid_values(doc)
    written = copy.deepcopy(doc)
    written["avoidance"].update(k_gyro=1.0, hysteresis_r=0.0)  # defaults written out
    assert "hysteresis_r" not in tune_mod._doc_of(doc, vals)["avoidance"]  # no diff noise
    again = tune_mod._nominal_checks(config_from_dict(written))
    assert len(calls) == 1 and [c.id for c in again] == [c.id for c in first]
    tune_mod._nominal_checks(config_from_dict(tune_mod._doc_of(doc, dict(vals, k_brake=2.0))))
    assert len(calls) == 2


def test_a_move_must_improve_by_more_than_round_off() -> None:
    from hyswarm.tune import _improves

    assert _improves((1, -0.5), (2, -0.9))  # fewer failures
    assert not _improves((2, -0.9), (1, -0.5))
    assert _improves((1, -0.52), (1, -0.5))  # 2 cm more margin
    assert not _improves((1, -0.5000001), (1, -0.5))  # a halved step's round-off
    assert not _improves((1, -0.5049), (1, -0.5))  # just under 1%


# --------------------------------------------------------------------------- centred weights


def _engine_jacobian(cfg) -> tuple[np.ndarray, np.ndarray]:
    """settling_mode's finite-difference Jacobian of the engine at the final formation."""
    from hyswarm.model import ClosedLoop, Graph, Hybrid
    from hyswarm.moments import phi
    from hyswarm.tune import _fd_jacobian, final_formation

    model = ClosedLoop.from_configs([cfg])
    p = final_formation(cfg)
    graph = Graph.build(model.graph_edges(p), model.N, ramp=False)
    hyb = Hybrid(np.zeros(model.N, np.int8), np.full(model.N, -1, np.int64), graph)
    y0 = model.initial_state(p, np.zeros_like(p))
    y0[:, 4:9] = phi(p).mean(axis=0) - phi(p)
    return _fd_jacobian(model, float(cfg.reference.waypoints[-1].t), y0, hyb), p


@pytest.mark.parametrize("case", ["paper", "centred-full-delta", "cycle-gamma"])
def test_linear_jacobian_is_the_engines(case) -> None:
    """The closed-form linearisation tune screens with is the engine's own (finite differences
    of ClosedLoop.rhs), with a full 5x5 Delta, per-agent B and gamma > 0; 1% off Delta is not."""
    from hyswarm.tune import _dense_laplacian, centring, linear_jacobian

    if case == "paper":
        cfg = load_config(PAPER)
    else:
        doc = _at_final_waypoint(CYCLE if case == "cycle-gamma" else PAPER)
        if case == "cycle-gamma":
            doc["estimator"]["gamma"] = 0.3
            doc["gains"]["B"] = [[[1.0 + 0.1 * i, 0.3], [-0.3, 2.0]] for i in range(12)]
        else:
            t = centring((17.0, 17.0))
            g = t.T @ np.diag([2.0, 3.0, 0.3, 0.5, 0.25]) @ t
            m = 1.2 * np.eye(5) - g
            doc["gains"].update(Gamma=((g + g.T) / 2).tolist(), nu=0.2,
                                Delta=(m.T @ m / 40.0).tolist())  # fmt: skip
        cfg = config_from_dict(doc)
    fd, p = _engine_jacobian(cfg)
    L = _dense_laplacian(cfg, p)
    g = cfg.gains
    gam = cfg.estimator.gamma
    jac = linear_jacobian(p, g.Gamma, g.Delta, g.B, L, gam)
    scale = float(np.abs(fd).max())
    assert np.abs(jac - fd).max() <= 1e-6 * scale, np.abs(jac - fd).max() / scale
    off = linear_jacobian(p, g.Gamma, 1.01 * np.asarray(g.Delta) + 0.01, g.B, L, gam)
    assert np.abs(off - fd).max() > 1e-4 * scale


def test_centring_gives_the_jacobian_of_the_centred_moments() -> None:
    from hyswarm.moments import dphi
    from hyswarm.tune import centring

    rng = np.random.default_rng(1)
    p, mu, a = rng.normal(0, 9, (7, 2)), rng.normal(0, 9, 2), rng.normal(0, 9, 2)
    np.testing.assert_allclose(centring(mu) @ dphi(p), dphi(p - mu), atol=1e-12 * 81)
    np.testing.assert_allclose(centring(a) @ np.linalg.inv(centring(mu)), centring(a - mu),
                               atol=1e-12 * 81)  # fmt: skip
    assert not np.allclose(centring(mu) @ dphi(p), dphi(p - 1.01 * mu), atol=1e-3)


def test_isotropic_gamma_is_slow_through_the_estimator_lag() -> None:
    """Issue 14's tau ~ 1.6e4 s for Gamma = g I at (17, 17) m, whatever g and B: estimator (17)
    lags the motion by e_i ~ Dphi_i v_i / lambda2, a damping Dphi_i^T Gamma Dphi_i / lambda2 that
    grows with g like the stiffness Gamma * mean(Dphi Dphi^T) does.  The rate scales with
    lambda2 (a 10x faster network is ~10x faster) and not with g or B."""
    from hyswarm.tune import _dense_laplacian, final_formation, shape_rate

    cfg = load_config(PAPER)
    p = final_formation(cfg)
    L = _dense_laplacian(cfg, p)
    z = np.zeros((5, 5))
    r = {(g, b, k): shape_rate(p, g * np.eye(5), z, b * np.eye(2), k * L)
         for g, b, k in [(2.0, 4.0, 1), (40.0, 4.0, 1), (2.0, 0.5, 1), (2.0, 4.0, 10)]}  # fmt: skip
    base = r[(2.0, 4.0, 1)]
    assert 1e4 < 1 / base < 3e4
    assert abs(r[(40.0, 4.0, 1)] / base - 1) < 0.05 and abs(r[(2.0, 0.5, 1)] / base - 1) < 0.05
    assert 8 < r[(2.0, 4.0, 10)] / base < 12


def test_centred_weights_are_faster_at_the_paper_target_and_still_certified() -> None:
    """Gamma = T^T W T (centre/covariance weights at the final centre, the family tune searches
    after the diagonal sweep): the slowest shape mode at (17, 17) m drops from the paper gains'
    76 s to under 30 s, with (19) certified at the written values; the certificate's least
    Delta is what limits it (2% less Delta and the certificate fails; the same Gamma without
    Delta would be faster)."""
    from hyswarm.tune import (
        _dense_laplacian,
        _least_delta,
        centred_design,
        final_formation,
        shape_rate,
        synthesize,
    )

    cfg = load_config(PAPER)
    lam2 = _lam2(cfg)
    d = centred_design(cfg, lam2, (17.0, 17.0))
    assert 1 / d.rate < 30.0
    doc = copy.deepcopy(dict(cfg.raw))
    doc["gains"].update(Gamma=d.Gamma.tolist(), nu=d.nu, B=d.B)
    c2 = config_from_dict(doc)
    s = synthesize(c2, lam2, fix=("Gamma", "nu"))
    assert s.status == "pass"
    assert gain_condition(s.Delta, c2.gains.Gamma, lam2, nu=d.nu).status == "pass"
    dmin = _least_delta(c2.gains.Gamma, d.nu, lam2, 0.0)
    assert gain_condition(0.98 * dmin, c2.gains.Gamma, lam2, nu=d.nu).status != "pass"
    p = final_formation(cfg)
    L = _dense_laplacian(cfg, p)
    with_delta = shape_rate(p, c2.gains.Gamma, s.Delta, c2.gains.B, L)
    assert abs(1 / with_delta - 1 / d.rate) < 0.3 * (1 / d.rate)  # written values ~ designed
    assert shape_rate(p, c2.gains.Gamma, np.zeros((5, 5)), c2.gains.B, L) > 3 * with_delta


def test_search_runs_the_starts_that_failed_before_first(monkeypatch) -> None:
    """Full mode's 64 perturbed starts: once starts have failed, a candidate runs those first and
    the other starts only if it is not already worse than the best; the document returned has
    passed all 64 (a start that fails only among the rest still blocks)."""
    import hyswarm.tune as tune_mod
    import hyswarm.validate as val_mod

    doc = copy.deepcopy(TINY)
    doc["avoidance"] = {"r_s": 0.5, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 1.0,
                        "obstacles": [{"kind": "circle", "center": [5.0, 5.0], "radius": 0.5}]}  # fmt: skip
    cfg = config_from_dict(doc)
    monkeypatch.setattr(val_mod, "perturbed_initial_conditions",
                        lambda c, k, s: (np.full((c.n, 2), float(k)), np.zeros((c.n, 2))))  # fmt: skip
    batches: list[list[int]] = []

    def fake(config, p0=None, v0=None, t_end=None):
        if p0 is None:
            return [(0, 1.0, [])]
        av, h = config.raw["avoidance"], config.sim.max_step
        ks = [int(x[0, 0]) for x in p0]
        batches.append(ks)
        out = []
        deg, r = av.get("hysteresis_deg", 0.0), av.get("hysteresis_r", 0.0)
        for k in ks:  # start 9 needs 20 deg of hysteresis (more breaks it and 50), 5 needs
            # hysteresis_r 0.25, 50 a step of 0.01 s
            bad = (["sim.chattering"] if (k == 9 and deg != 20.0) or (k == 5 and r < 0.25)
                   else ["sim.shell-guards"] if k == 50 and (h > 0.01 or deg > 20.0) else [])  # fmt: skip
            out.append((len(bad), 1.0, bad))
        return out

    monkeypatch.setattr(tune_mod, "_score_run", fake)
    found, log = tune_mod.avoidance_search(cfg, budget_s=600.0, quick=False,
                                           accept=lambda d: True, say=lambda s: None)  # fmt: skip
    assert found is not None
    assert found["avoidance"]["hysteresis_deg"] == 20.0 and found["avoidance"]["hysteresis_r"] >= 0.25
    assert found["sim"]["max_step"] <= 0.01
    assert batches[0] == list(range(64))
    assert sorted(batches[-2]) == [5, 9, 50] and len(batches[-1]) == 61  # the last: all 64
    # 40 deg is worse than the best on the hard starts: it ran only those
    short = [i for i, b in enumerate(batches[1:-1], 1)
             if sorted(b) == [5, 9, 50] and len(batches[i + 1]) != 61]  # fmt: skip
    assert short, [len(b) for b in batches]
    candidates = sum(len(b) != 61 for b in batches)  # each opens with a full or a hard batch
    assert sum(len(b) for b in batches) <= 64 * candidates - 61


TUNED_CYCLE = REPO / "sims" / "examples" / "cycle12_tuned.toml"


def test_shipped_cycle12_tuned_passes_and_only_tunable_keys_changed(tmp_path: Path) -> None:
    """sims/examples/cycle12_tuned.toml: the full validate (64 perturbed starts) passes it, in
    about 9 min on the loaded machine -- too long for the suite, so --quick here; it differs
    from cycle12.toml only in TUNABLE keys; without the hysteresis the nominal run chatters."""
    res = tmp_path / "v.json"
    assert main(["validate", str(TUNED_CYCLE), "--quick", "--json", str(res)]) == 0
    assert json.loads(res.read_text())["verdict"] == "pass"
    a = tomllib.loads(CYCLE.read_text())
    b = tomllib.loads(TUNED_CYCLE.read_text())
    changed = {d["key"].split("[")[0] for d in _toml.key_diff(a, b)} - {"name", "description"}
    assert changed and changed <= set(TUNABLE), changed - set(TUNABLE)
    import hyswarm.tune as tune_mod

    doc = copy.deepcopy(b)
    doc["avoidance"].update(hysteresis_deg=0.0, hysteresis_r=0.0)
    cks = {c.id: c for c in tune_mod._nominal_checks(config_from_dict(doc))}
    assert cks["sim.chattering"].status == "fail"


def test_weight_gamma_design_is_fast_at_the_paper_target_with_zero_delta() -> None:
    """Psi weighted by P = Gamma (gains.P = "Gamma"): Delta = 0 is certified for every Gamma, so
    the centred design is no longer over-damped: the slowest shape mode at (17, 17) m is an
    order of magnitude faster than the paper-Psi design (24 s), and the certificate validate
    runs passes exactly; the same gains under the paper's Psi do not."""
    from hyswarm.certificates import run_checks
    from hyswarm.tune import centred_design

    cfg = load_config(PAPER)
    lam2 = _lam2(cfg)
    d = centred_design(cfg, lam2, (17.0, 17.0), weight_gamma=True)
    paper = centred_design(cfg, lam2, (17.0, 17.0))
    assert 1 / d.rate < 0.1 * (1 / paper.rate)
    doc = copy.deepcopy(dict(cfg.raw))
    doc["gains"].update(Gamma=d.Gamma.tolist(), B=d.B, Delta=0.0, P="Gamma")
    c = next(x for x in run_checks(config_from_dict(doc)) if x.id == "gains.psi_decrease")
    assert c.status == "pass" and c.evidence == "exact" and "P = Gamma" in c.detail
    del doc["gains"]["P"]
    c0 = next(x for x in run_checks(config_from_dict(doc)) if x.id == "gains.psi_decrease")
    assert c0.status != "pass"
