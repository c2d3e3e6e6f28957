"""Tests of hyswarm.simulate: integrator accuracy and order, event location, traces, trouble."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from hyswarm import controller, graphs, moments
from hyswarm.avoidance import ObstacleSet, avoidance_acceleration, target_distance
from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError
from hyswarm.hybrid import TLB, TRB, replay_modes
from hyswarm.simulate import cli_main, simulate
from hyswarm.trace import Trace, trace_checks


def _raw(n: int, positions, velocities, *, t_end=2.0, h=0.01, avoidance=None, topology="complete",
         estimator=None, B=2.0, Gamma=(1.0, 1.0, 0.5, 0.5, 0.5), waypoints=None, radius=None):  # fmt: skip
    raw = {
        "name": "t",
        "swarm": {
            "n": n,
            "initial": {"kind": "explicit", "positions": positions, "velocities": velocities},
        },  # fmt: skip
        "network": {"topology": topology},
        "estimator": estimator or {"kind": "pi", "gamma": 0.0},
        "gains": {"B": B, "Delta": 0.0, "Gamma": list(Gamma), "nu": 1.0},
        "reference": {
            "waypoints": waypoints
            or [{"t": 0.0, "mu": [0.5, -0.25], "a1": 2.0, "a2": 1.0, "theta": 0.3}]
        },  # fmt: skip
        "sim": {"t_end": t_end, "max_step": h},
    }
    if radius is not None:
        raw["network"]["radius"] = radius
    if avoidance is not None:
        raw["avoidance"] = avoidance
    return raw


def _first_moment_only(cfg, g=(1.5, 0.8)):
    """Gamma acting on the first moments only: (p, v, w_{0:2}) is then a linear system."""
    G = np.diag([g[0], g[1], 0.0, 0.0, 0.0])
    return dataclasses.replace(cfg, gains=dataclasses.replace(cfg.gains, Gamma=G))


def _linear_solution(cfg, t):
    """Exact (p, v) at time t of the first-moment-only closed loop, via expm of the affine system."""
    n = cfg.n
    B = np.asarray(cfg.gains.B)
    G = np.asarray(cfg.gains.Gamma)[:2, :2]
    L = graphs.laplacian(cfg.network.edges, n=n).toarray()
    gam = cfg.estimator.gamma
    c = cfg.reference.f_star(0.0)[:2]
    # state z = [p (2n), v (2n), w (2n), 1], agent-major (i, axis)
    m = 6 * n + 1
    A = np.zeros((m, m))
    P, V, W, one = 0, 2 * n, 4 * n, 6 * n
    for i in range(n):
        for k in range(2):
            A[P + 2 * i + k, V + 2 * i + k] = 1.0
            for l in range(2):
                A[V + 2 * i + k, V + 2 * i + l] -= B[i, k, l]
                # - G (w_i + p_i - c)
                A[V + 2 * i + k, W + 2 * i + l] -= G[k, l]
                A[V + 2 * i + k, P + 2 * i + l] -= G[k, l]
            A[V + 2 * i + k, one] += (G @ c)[k]
            # w' = -gamma w - sum_j L_ij (w_j + p_j)
            A[W + 2 * i + k, W + 2 * i + k] -= gam
            for j in range(n):
                A[W + 2 * i + k, W + 2 * j + k] -= L[i, j]
                A[W + 2 * i + k, P + 2 * j + k] -= L[i, j]
    z0 = np.concatenate([np.asarray(cfg.swarm.p0).ravel(), np.asarray(cfg.swarm.v0).ravel(),
                         np.asarray(cfg.estimator.w0)[:, :2].ravel(), [1.0]])  # fmt: skip
    z = scipy.linalg.expm(A * t) @ z0
    return z[P:V].reshape(n, 2), z[V:W].reshape(n, 2)


@pytest.fixture(scope="module")
def linear_cfg():
    rng = np.random.default_rng(3)
    n = 4
    B = rng.uniform(0.5, 1.5, size=(n, 2, 2))
    B[:, 0, 1] += 0.7  # non-symmetric, B + B^T still positive definite
    B += 2.0 * np.eye(2)
    raw = _raw(n, rng.uniform(-2, 2, (n, 2)).tolist(), rng.uniform(-1, 1, (n, 2)).tolist(),
               B=B.tolist(), estimator={"kind": "pi", "gamma": 0.3}, t_end=3.0)  # fmt: skip
    return _first_moment_only(config_from_dict(raw))


def test_rk4_matches_expm_and_has_order_four(linear_cfg):
    errs = []
    p_ex, v_ex = _linear_solution(linear_cfg, 3.0)
    for h in (0.1, 0.05, 0.025):
        tr = simulate(linear_cfg, max_step=h, check_halving=False)
        assert tr.t[-1] == pytest.approx(3.0, abs=1e-12)
        errs.append(max(np.max(np.abs(tr.p[-1] - p_ex)), np.max(np.abs(tr.v[-1] - v_ex))))
    # fourth order: halving h divides the error by ~16 (12..20 allows the O(h^5) terms)
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(12.0 < r < 20.0 for r in ratios), (errs, ratios)
    # and the finest run is accurate in absolute terms (C h^4 with C ~ errs[0] / 0.1^4)
    assert errs[2] < errs[0] / 200


def test_estimator_mean_tracks_moments_pi_gamma0():
    """(17) with gamma = 0 and sum w(0) = 0: the mean estimate equals f(p) at all times."""
    rng = np.random.default_rng(5)
    raw = _raw(5, rng.uniform(-2, 2, (5, 2)).tolist(), np.zeros((5, 2)).tolist(), topology="path",
               t_end=2.0)  # fmt: skip
    tr = simulate(config_from_dict(raw), check_halving=False)
    np.testing.assert_allclose(tr.x.mean(axis=1), tr.f, atol=1e-10)


def test_ramp_estimator_initial_derivative_and_consistency():
    """(14): x(0) = phi(p0); the mean of x tracks f (1^T L = 0) up to integration error."""
    rng = np.random.default_rng(6)
    wps = [{"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 2.0, "theta": 0.0},
           {"t": 5.0, "mu": [3.0, 1.0], "a1": 2.0, "a2": 2.0, "theta": 0.0}]  # fmt: skip
    raw = _raw(4, rng.uniform(-2, 2, (4, 2)).tolist(), rng.uniform(-1, 1, (4, 2)).tolist(),
               topology="path", estimator={"kind": "ramp", "alpha": 1.0}, waypoints=wps)  # fmt: skip
    cfg = config_from_dict(raw)
    tr = simulate(cfg, check_halving=False)
    np.testing.assert_allclose(tr.x[0], moments.phi(cfg.swarm.p0), atol=1e-15)
    np.testing.assert_allclose(tr.x.mean(axis=1), tr.f, atol=1e-8)
    assert np.max(np.abs(tr.x[-1] - tr.f[-1])) > 1e-6  # the estimates really are dynamic


def _shell_entry_cfg(event_tol=1e-9):
    av = {"r_s": 1.0, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 0.5,
          "agents_as_obstacles": False,
          "obstacles": [{"kind": "circle", "center": [-2.0, 0.0], "radius": 0.5}]}  # fmt: skip
    raw = _raw(2, [[-6.0, 0.0], [6.0, 0.0]], [[2.0, 0.0], [0.0, 0.0]], avoidance=av, t_end=2.5, B=0.5,
               waypoints=[{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0}])  # fmt: skip
    raw["sim"]["event_tol"] = event_tol
    return _first_moment_only(config_from_dict(raw))


def test_shell_entry_time_located_to_tolerance():
    cfg = _shell_entry_cfg()
    tr = simulate(cfg, check_halving=False)
    ev = [e for e in tr.events if e.agent == 0]
    assert ev and ev[0].cause == "enter-shell"
    assert ev[0].to_mode == TLB  # head-on approach (angle exactly 0): TLB by convention
    # exact: agent 0 stays on the x axis (linear dynamics) and enters when |p - c| - r = r_s
    t_exact = scipy.optimize.brentq(lambda t: _linear_solution(cfg, t)[0][0, 0] + 3.5, 0.1, 2.4,
                                    xtol=1e-14)  # fmt: skip
    # error budget: event_tol (1e-9) + RK4 state error (~1e-11 at h = 0.01) / speed (~1)
    assert abs(ev[0].t - t_exact) < 2e-9, (ev[0].t, t_exact)
    # not on the step grid: the switch was located, not sampled
    assert abs(ev[0].t / 0.01 - round(ev[0].t / 0.01)) > 1e-3


def test_event_tol_is_honoured():
    cfg = _shell_entry_cfg(event_tol=1e-5)
    t_loose = [e.t for e in simulate(cfg, check_halving=False).events][0]
    t_tight = [e.t for e in simulate(_shell_entry_cfg(), check_halving=False).events][0]
    assert abs(t_loose - t_tight) <= 1e-5 + 1e-9


# ----------------------------------------------------------------------------- the paper scenario

PAPER = "sims/paper_fig4_7.toml"


@pytest.fixture(scope="module")
def paper_trace():
    from hyswarm.config import load_config

    cfg = load_config(PAPER)
    return cfg, simulate(cfg, t_end=12.0, check_halving=False)


def test_paper_scenario_is_clean_over_the_obstacle_passage(paper_trace):
    cfg, tr = paper_trace
    s = tr.summary()
    assert s["status"] == "completed" and not s["nonfinite"]
    assert s["chattering"] == []
    assert s["collisions"] == 0
    assert s["min_distance"] > cfg.avoidance.safety_radius
    assert s["min_clearance"] > cfg.avoidance.safety_radius
    assert s["switches"] > 0  # the obstacle is met
    checks = {c.id: c.status for c in trace_checks(tr, cfg)}
    for cid in ("sim.collision", "sim.clearance", "sim.chattering", "sim.finite"):
        assert checks[cid] == "pass", cid


def test_event_log_consistent_with_mode_array(paper_trace):
    _, tr = paper_trace
    replay = replay_modes(tr.mode[0], tr.events, tr.t)
    np.testing.assert_array_equal(replay, tr.mode)
    # every switch has a sample at its time, and the from-mode is the mode before it
    for e in [e for e in tr.events if e.cause != "graph"][:200]:
        k = int(np.searchsorted(tr.t, e.t))
        assert tr.t[k] == e.t
        assert tr.mode[k, e.agent] == e.to_mode
        assert tr.mode[k - 1, e.agent] == e.from_mode


def test_S_does_no_work_and_D_only_removes_energy_along_the_trace(paper_trace):
    cfg, tr = paper_trace
    av = cfg.avoidance
    obs = ObstacleSet(av.obstacles)
    checked = 0
    for k in range(tr.t.size):
        act = np.flatnonzero(tr.target[k] >= 0)
        if act.size == 0:
            continue
        p, v = tr.p[k], tr.v[k]
        d = target_distance(p, tr.target[k], obs, act)
        sigma = np.where(tr.mode[k, act] == TRB, -1.0, 1.0)
        from hyswarm.avoidance import brake_matrix, gyro_matrix

        S = gyro_matrix(d, sigma, av.k_gyro)
        D = brake_matrix(d, av.k_brake)
        va = v[act]
        work_S = np.einsum("ni,nij,nj->n", va, S, va)
        work_D = -np.einsum("ni,nij,nj->n", va, D, va)
        scale = np.abs(S).max(axis=(1, 2)) * np.sum(va * va, axis=1)
        assert np.all(np.abs(work_S) <= 1e-14 * scale + 1e-300)
        assert np.all(work_D <= 0.0)
        # the simulator's avoidance force has exactly the braking power
        a = avoidance_acceleration(p, v, tr.mode[k], tr.target[k], obs, k_gyro=av.k_gyro,
                                   k_brake=av.k_brake)  # fmt: skip
        np.testing.assert_allclose(np.einsum("ni,ni->n", a[act], va), work_D, rtol=1e-10,
                                   atol=1e-14)  # fmt: skip
        checked += act.size
    assert checked > 100


def test_trace_save_load_is_lossless(paper_trace, tmp_path):
    _, tr = paper_trace
    path = tmp_path / "trace.npz"
    tr.save(path)
    back = Trace.load(path)
    for name in ("t", "p", "v", "x", "f", "f_star", "mode", "target", "xi", "V", "U", "psi",
                 "min_distance", "clearance", "lambda2"):  # fmt: skip
        a, b = getattr(tr, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert back.events == tr.events
    assert back.config_name == tr.config_name and back.wall_s == tr.wall_s
    assert json.dumps(back.meta, sort_keys=True) == json.dumps(
        json.loads(json.dumps(tr.meta)), sort_keys=True
    )
    assert back.summary() == json.loads(json.dumps(tr.summary()))


def test_trace_quantities_are_the_controller_functions(paper_trace):
    cfg, tr = paper_trace
    k = tr.t.size // 2
    f = moments.swarm_moments(tr.p[k])
    np.testing.assert_allclose(tr.f[k], f, rtol=1e-13)
    np.testing.assert_allclose(tr.f_star[k], cfg.reference.f_star(tr.t[k]), rtol=1e-13)
    np.testing.assert_allclose(tr.xi[k], controller.xi(f, tr.f_star[k], cfg.gains.Gamma),
                               rtol=1e-12)  # fmt: skip
    psi = controller.psi(tr.v[k], tr.x[k], f, tr.f_star[k], cfg.gains.Gamma, cfg.gains.nu)
    np.testing.assert_allclose(tr.psi[k], psi, rtol=1e-12)
    d = np.linalg.norm(tr.p[k][:, None] - tr.p[k][None], axis=-1) + np.diag(np.full(cfg.n, np.inf))
    np.testing.assert_allclose(tr.min_distance[k], d.min(), rtol=1e-13)


# ----------------------------------------------------------------------------- trouble detectors


def test_collision_is_detected():
    av = {"r_s": 0.5, "alpha_s_deg": 30.0, "agents_as_obstacles": False, "safety_radius": 0.1}
    raw = _raw(2, [[-1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [-1.0, 0.0]], avoidance=av, B=0.5,
               t_end=4.0, waypoints=[{"t": 0.0, "mu": [0.0, 0.0], "a1": 1.0, "a2": 1.0}])  # fmt: skip
    cfg = _first_moment_only(config_from_dict(raw))
    tr = simulate(cfg, check_halving=False)
    assert tr.summary()["collisions"] > 0
    checks = {c.id: c for c in trace_checks(tr, cfg)}
    assert checks["sim.collision"].status == "fail"
    assert checks["sim.collision"].margin < 0


def test_nonfinite_state_stops_the_run_without_raising(monkeypatch):
    # the engine's stiffness prediction would pick a stable step: take the configured one
    monkeypatch.setattr(importlib.import_module("hyswarm.simulate"), "stable_step",
                        lambda r: np.full(np.shape(r), np.inf))
    rng = np.random.default_rng(9)
    raw = _raw(3, rng.uniform(-1, 1, (3, 2)).tolist(), np.zeros((3, 2)).tolist(), h=0.1,
               t_end=5.0, Gamma=(1e6,) * 5)  # fmt: skip
    cfg = config_from_dict(raw)
    tr = simulate(cfg)
    s = tr.summary()
    assert s["nonfinite"] and s["status"] == "nonfinite"
    assert tr.t[-1] < 5.0
    assert np.all(np.isfinite(tr.p))  # only finite states are recorded
    checks = {c.id: c.status for c in trace_checks(tr, cfg)}
    assert checks["sim.finite"] == "inconclusive"


def _sliding_cfg(hysteresis_deg: float):
    """Agent 0 glides slowly past a circle while the swarm is pulled towards it (exact
    estimates from t = 0: w0 = f - phi(p0), so the pull is a pure translation)."""
    av = {"r_s": 1.5, "alpha_s_deg": 30.0, "k_gyro": 3.0, "k_brake": 0.2,
          "agents_as_obstacles": False, "hysteresis_deg": hysteresis_deg,
          "obstacles": [{"kind": "circle", "center": [0.0, 0.0], "radius": 0.5}]}  # fmt: skip
    p = np.array([[0.0, 1.2], [0.0, -10.0]])
    f = moments.swarm_moments(p)
    raw = _raw(2, p.tolist(), [[0.3, 0.0], [0.3, 0.0]], avoidance=av, B=1.0, t_end=4.0,
               estimator={"kind": "pi", "gamma": 0.0, "w0": (f - moments.phi(p)).tolist()},
               waypoints=[{"t": 0.0, "mu": (f[:2] + [0.0, -3.0]).tolist(), "a1": 1.0,
                           "a2": 1.0}])  # fmt: skip
    return _first_moment_only(config_from_dict(raw), g=(2.0, 2.0))


def test_zeno_chattering_is_detected_and_regularised():
    """Pulled towards the obstacle that its gyroscope steers it away from, without hysteresis
    the agent slides along the shell boundary: Zeno.  The run goes on (dwell regularisation)."""
    cfg = _sliding_cfg(0.0)
    tr = simulate(cfg, check_halving=False, max_events=5000)
    s = tr.summary()
    assert s["status"] == "completed"
    assert [c["agent"] for c in s["chattering"]] == [0]
    assert tr.meta["regularised"] and tr.meta["regularised"][0]["agent"] == 0
    checks = {c.id: c.status for c in trace_checks(tr, cfg)}
    assert checks["sim.chattering"] == "fail"
    # the switches really pile up at one instant before the regularisation kicks in
    t = np.array([e.t for e in tr.events])
    assert np.sum(np.abs(t - tr.meta["regularised"][0]["from_t"]) < 1e-6) > cfg.sim.chatter_count
    # with a hysteresis band the same approach is clean
    clean = simulate(_sliding_cfg(15.0), check_halving=False)
    assert clean.summary()["chattering"] == [] and clean.summary()["switches"] > 0


# ----------------------------------------------------------------------------- CLI and input checks


def _write_toml(path, raw):
    import tomllib  # noqa: F401  (the writer below emits TOML that tomllib reads)

    def val(x):
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, str):
            return json.dumps(x)
        if isinstance(x, dict):
            return "{ " + ", ".join(f"{k} = {val(v)}" for k, v in x.items()) + " }"
        if isinstance(x, list | tuple):
            return "[" + ", ".join(val(v) for v in x) + "]"
        return repr(float(x)) if isinstance(x, float) else str(x)

    lines = []
    for k, v in raw.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {val(v)}")
    for k, v in raw.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cli_writes_trace_and_summary(tmp_path, capsys):
    rng = np.random.default_rng(11)
    raw = _raw(4, rng.uniform(-2, 2, (4, 2)).tolist(), np.zeros((4, 2)).tolist(), t_end=1.0)
    cfg_path = _write_toml(tmp_path / "s.toml", raw)
    args = argparse.Namespace(config=str(cfg_path), out=str(tmp_path / "t.npz"),
                              json=str(tmp_path / "s.json"), t_end=0.5, no_progress=True)  # fmt: skip
    code = cli_main(args)
    summary = json.loads((tmp_path / "s.json").read_text())
    for key in (
        "Xi",
        "min_distance",
        "switches",
        "psi_increase_max",
        "wall_s",
        "verdict",
        "checks",
    ):
        assert key in summary
    assert summary["t_final"] == pytest.approx(0.5)
    assert code == {"pass": 0, "fail": 1, "inconclusive": 3}[summary["verdict"]]
    # the run ends before the reference settles: final-xi is inconclusive, so is the verdict
    assert summary["verdict"] == "inconclusive" and code == 3
    assert Trace.load(tmp_path / "t.npz").t[-1] == pytest.approx(0.5)
    assert "verdict" in capsys.readouterr().out


def test_cli_nonfinite_run_exits_inconclusive(tmp_path, monkeypatch):
    # the engine's stiffness prediction would pick a stable step: take the configured one
    monkeypatch.setattr(importlib.import_module("hyswarm.simulate"), "stable_step",
                        lambda r: np.full(np.shape(r), np.inf))
    raw = _raw(3, [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], np.zeros((3, 2)).tolist(), h=0.1,
               t_end=3.0, Gamma=(1e6,) * 5)  # fmt: skip
    args = argparse.Namespace(config=str(_write_toml(tmp_path / "bad.toml", raw)), out=None,
                              json=None, t_end=None, no_progress=True)  # fmt: skip
    assert cli_main(args) == 3


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"t_end": -1.0}, "t_end"),
        ({"max_step": 0.0}, "max_step"),
        ({"p0": np.zeros((3, 2))}, "p0"),
        ({"v0": np.full((4, 2), np.nan)}, "v0"),
        ({"record_every": 0.0}, "record_every"),
    ],  # fmt: skip
    ids=["t_end", "max_step", "p0-shape", "v0-nan", "record_every"],
)
def test_bad_settings_raise_config_error(kwargs, field):
    rng = np.random.default_rng(12)
    cfg = config_from_dict(_raw(4, rng.uniform(-2, 2, (4, 2)).tolist(), np.zeros((4, 2)).tolist()))
    with pytest.raises(ConfigError) as exc:
        simulate(cfg, **kwargs)
    assert exc.value.field == field


def test_radius_graph_events_are_located():
    """Two agents drifting apart at constant relative speed: the link breaks at a known time."""
    raw = _raw(3, [[0.0, 0.0], [1.0, 0.0], [0.5, 0.5]], [[-0.5, 0.0], [0.5, 0.0], [0.0, 0.0]],
               topology="radius", radius=1.5, t_end=1.0, h=0.01, B=1e-3)  # fmt: skip
    cfg = _first_moment_only(config_from_dict(raw), g=(1e-6, 1e-6))
    tr = simulate(cfg, check_halving=False)
    ev = [e for e in tr.events if e.cause == "graph" and {e.agent, e.other} == {0, 1}]
    assert len(ev) == 1 and ev[0].from_mode == 1 and ev[0].to_mode == 0
    # |p0 - p1| = 1 + ~t (B, Gamma ~ 0): the link (radius 1.5) breaks at t ~ 0.5
    d = np.linalg.norm(tr.p[:, 0] - tr.p[:, 1], axis=1)
    t_cross = np.interp(1.5, d, tr.t)
    assert abs(ev[0].t - t_cross) < 1e-6
    assert abs(ev[0].t / 0.01 - round(ev[0].t / 0.01)) > 1e-3


def test_fig4_7_script_runs_briefly(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    res = subprocess.run([sys.executable, str(root / "sims" / "fig4_7.py"), "--t-end", "1.0",
                          "--no-halving", "--out-dir", str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    for name in ("fig4_trajectory.png", "fig5_xi.png", "fig6_moments.png", "fig7_min_distance.png"):
        assert (tmp_path / name).stat().st_size > 1000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["t_final"] == pytest.approx(1.0)
    assert "final Xi" in res.stdout and "switches" in res.stdout


def test_batch_event_location_matches_exact_on_the_shell_entry():
    """The batch locator (large swarms) finds the same switch time on the step's dense output."""
    cfg = _shell_entry_cfg()
    exact = simulate(cfg, check_halving=False, event_location="exact")
    batch = simulate(cfg, check_halving=False, event_location="batch")
    assert batch.meta["event_location"] == "batch" and exact.meta["event_location"] == "exact"
    te = [e for e in exact.events if e.agent == 0]
    tb = [e for e in batch.events if e.agent == 0]
    assert [(e.cause, e.to_mode) for e in tb[:2]] == [(e.cause, e.to_mode) for e in te[:2]]
    # first switch: cubic Hermite dense output error ~ h^4 |p''''| / 384 ~ 1e-10 plus event_tol
    assert abs(tb[0].t - te[0].t) < 1e-8
    # after it the batch step has local error O(h^2 |dF|) across each switch (measured 2e-5)
    np.testing.assert_allclose(batch.p[-1], exact.p[-1], atol=1e-4)


def _psi_cfg(gamma_diag, nu, seed=21):
    rng = np.random.default_rng(seed)
    n = 4
    raw = _raw(n, rng.uniform(-2, 2, (n, 2)).tolist(), np.zeros((n, 2)).tolist(), t_end=3.0,
               h=0.02, Gamma=gamma_diag, topology="path")  # fmt: skip
    w0 = rng.normal(size=(n, 5))
    raw["estimator"]["w0"] = (w0 - w0.mean(axis=0)).tolist()  # sum w0 = 0: mean estimate exact
    raw["gains"]["nu"] = nu
    return config_from_dict(raw)


def test_psi_rise_that_survives_halving_is_a_violation_of_19():
    """Gamma != (1 + nu) I and Delta = 0: the cross term makes Psi grow (counterexample to (19))."""
    cfg = _psi_cfg((6.0, 6.0, 3.0, 3.0, 3.0), 0.1)
    tr = simulate(cfg)
    m = tr.meta
    assert m["psi_increase_max"] > 1.0
    assert m["psi_increase_survives_halving"] is True
    assert m["psi_increase_half_step"] > 0.5 * m["psi_increase_max"]
    checks = {c.id: c for c in trace_checks(tr, cfg)}
    assert checks["sim.psi-decrease"].status == "fail"
    # independent of the integrator: the exact derivative is positive inside the rise
    t1, t2 = m["psi_increase_interval"]
    k = int(np.searchsorted(tr.t, 0.5 * (t1 + t2)))
    L = graphs.laplacian(cfg.network.edges, n=cfg.n).toarray()
    p, v, x = tr.p[k], tr.v[k], tr.x[k]
    a = controller.control_law(p, v, x, tr.f_star[k], cfg.gains.B, cfg.gains.Gamma)
    xd = -L @ x + np.einsum("nkj,nj->nk", moments.dphi(p), v)  # (17), gamma = 0
    assert controller.psi_dot(p, v, a, x, xd, tr.f_star[k], np.zeros(5), cfg.gains.Gamma,
                              cfg.gains.nu) > 0  # fmt: skip


def test_psi_does_not_rise_when_gamma_is_one_plus_nu():
    """Gamma = (1 + nu) I cancels the cross term: Psi is non-increasing (MODEL.md's reconstruction)."""
    cfg = _psi_cfg((1.1,) * 5, 0.1)
    tr = simulate(cfg)
    assert tr.meta["psi_increase_max"] <= tr.meta["psi_tolerance"]
    assert tr.meta["psi_increase_survives_halving"] is None
    assert {c.id: c.status for c in trace_checks(tr, cfg)}["sim.psi-decrease"] == "pass"


def test_batch_mode_on_a_large_swarm_keeps_the_log_consistent():
    """n > 200: switches located in batch; the log still replays to the recorded modes."""
    rng = np.random.default_rng(4)
    side = 16
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
    p0 = g + rng.uniform(-0.2, 0.2, size=g.shape) - side / 2
    v0 = rng.normal(scale=0.3, size=g.shape)
    f0 = moments.swarm_moments(p0)
    c = moments.covariance(f0)
    av = {"r_s": 0.8, "alpha_s_deg": 40.0, "k_gyro": 1.0, "k_brake": 0.5,
          "agents_as_obstacles": True, "hysteresis_deg": 10.0}  # fmt: skip
    wp = [{"t": 0.0, "mu": f0[:2].tolist(), "a1": float(c[0, 0]), "a2": float(c[1, 1])}]
    raw = _raw(side * side, p0.tolist(), v0.tolist(), avoidance=av, topology="radius", radius=1.6,
               B=0.5, Gamma=(1.0, 1.0, 0.004, 0.004, 0.004), waypoints=wp, t_end=0.3)  # fmt: skip
    tr = simulate(config_from_dict(raw), check_halving=False)
    assert tr.meta["event_location"] == "batch"
    assert tr.meta["status"] == "completed"
    assert tr.switches > 10
    np.testing.assert_array_equal(replay_modes(tr.mode[0], tr.events, tr.t), tr.mode)
    # located inside the steps, not on the grid
    inner = [e.t for e in tr.events if e.cause != "graph" and e.t > 0.011]
    assert any(abs(t / 0.01 - round(t / 0.01)) > 1e-3 for t in inner)


def test_exact_psi_dot_matches_finite_differences_along_a_trace():
    cfg = _psi_cfg((6.0, 6.0, 3.0, 3.0, 3.0), 0.1)
    h = 1e-3
    tr = simulate(cfg, t_end=0.2, max_step=h, check_halving=False)
    L = graphs.laplacian(cfg.network.edges, n=cfg.n).toarray()
    for k in (20, 100, 180):
        p, v, x = tr.p[k], tr.v[k], tr.x[k]
        a = controller.control_law(p, v, x, tr.f_star[k], cfg.gains.B, cfg.gains.Gamma)
        xd = -L @ x + np.einsum("nkj,nj->nk", moments.dphi(p), v)
        exact = controller.psi_dot(p, v, a, x, xd, tr.f_star[k], np.zeros(5), cfg.gains.Gamma,
                                   cfg.gains.nu)  # fmt: skip
        fd1 = (tr.psi[k + 1] - tr.psi[k - 1]) / (2 * h)
        fd2 = (tr.psi[k + 2] - tr.psi[k - 2]) / (4 * h)
        # Richardson: (4 fd1 - fd2) / 3 has error O(h^4) ~ 1e-12 relative, plus the RK4 state
        # error (~1e-12) amplified by 1/h and round-off 1e-16 |Psi| / h: 1e-7 relative is ample
        np.testing.assert_allclose((4 * fd1 - fd2) / 3, exact, rtol=1e-7)
        assert abs(fd1 - exact) > 10 * abs((4 * fd1 - fd2) / 3 - exact)  # the FD error is real


# ----------------------------------------------------------------------------- model, batch, budget


def _complete_cfg(n, h, t_end=0.2):
    rng = np.random.default_rng(40)
    return config_from_dict(_raw(n, rng.uniform(-5, 5, (n, 2)).tolist(), np.zeros((n, 2)).tolist(),
                                 h=h, t_end=t_end))  # fmt: skip


def test_stiff_complete_graph_gets_a_stable_step_or_a_named_refusal():
    """Complete graph of 60: lambda_max = 60 (the consensus rate) and the Gamma coupling
    bound the fastest rate; RK4 stable below 2.6156 / rate (hyswarm.stiffness)."""
    from hyswarm.model import ClosedLoop
    from hyswarm.solver import RK4_DISK_STABILITY

    cfg = _complete_cfg(60, h=0.05)
    model = ClosedLoop.from_configs([cfg])
    y0 = model.initial_state(np.asarray(cfg.swarm.p0), np.asarray(cfg.swarm.v0))
    rate = float(model.fastest_linear_rate(y0, model.initial_hybrid(y0))[0])
    assert rate >= 60.0
    stable = RK4_DISK_STABILITY / rate
    tr = simulate(cfg, check_halving=False)
    assert tr.run.status.value == "completed" and np.all(np.isfinite(tr.x))
    assert tr.run.stable_step == pytest.approx(stable, rel=1e-12)
    assert tr.run.max_step < stable < tr.run.requested_step == 0.05
    assert {c.id: c.status for c in trace_checks(tr, cfg)}["sim.step"] == "info"
    with pytest.raises(ConfigError) as exc:
        simulate(cfg, check_halving=False, stiffness="refuse")
    assert exc.value.field == "sim.max_step" and f"{stable:.6g}" in str(exc.value)
    # just inside the bound: the requested step is kept
    ok = simulate(cfg, check_halving=False, max_step=0.999 * stable, stiffness="refuse")
    assert ok.run.max_step == 0.999 * stable


def test_step_budget_refuses_a_run_that_would_not_end():
    from hyswarm.config import MAX_STEPS

    cfg = _complete_cfg(3, h=0.01, t_end=1.0)
    with pytest.raises(ConfigError) as exc:
        simulate(cfg, t_end=1e308)
    assert exc.value.field == "t_end"  # the override is named
    with pytest.raises(ConfigError) as exc:
        config_from_dict(_raw(3, [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], np.zeros((3, 2)).tolist(),
                              t_end=1e308))  # fmt: skip
    assert exc.value.field == "sim.t_end"
    # the budget is on the step actually used: a stiff graph's smaller automatic step counts
    stiff = _complete_cfg(60, h=0.05, t_end=0.05 * MAX_STEPS)
    with pytest.raises(ConfigError) as exc:
        simulate(stiff, check_halving=False)
    assert exc.value.field == "sim.t_end"
    with pytest.raises(ConfigError):
        simulate(cfg, t_end=0.01 * MAX_STEPS * 1.001)
    # one step under the budget is accepted (checked without integrating: max_step = t_end)
    simulate(cfg, t_end=0.01, max_step=0.01, check_halving=False)


def test_batch_runs_equal_their_solo_runs():
    """simulate_batch integrates K runs as one state; each run is its solo run (events included)."""
    from hyswarm import simulate_batch

    cfg = _shell_entry_cfg()
    rng = np.random.default_rng(8)
    p0 = np.stack([np.asarray(cfg.swarm.p0) + rng.normal(0, 0.05, (2, 2)) for _ in range(3)])
    v0 = np.stack([np.asarray(cfg.swarm.v0)] * 3)
    batch = simulate_batch(cfg, p0=p0, v0=v0, check_halving=False)
    assert len(batch) == 3
    for k in range(3):
        solo = simulate(cfg, p0=p0[k], v0=v0[k], check_halving=False)
        assert [(e.t, e.agent, e.cause) for e in batch[k].events] == [
            (e.t, e.agent, e.cause) for e in solo.events
        ]
        np.testing.assert_array_equal(batch[k].t, solo.t)  # bit for bit: nothing crosses runs
        np.testing.assert_array_equal(batch[k].p, solo.p)
        np.testing.assert_array_equal(batch[k].psi, solo.psi)
    # the runs really differ (the perturbation moved the switch)
    assert batch[0].events[0].t != batch[1].events[0].t


def test_batch_of_radius_graphs_keeps_runs_apart():
    """Two overlapping runs on radius graphs: no link ever joins agents of different runs."""
    from hyswarm import simulate_batch

    raw = _raw(3, [[0.0, 0.0], [1.0, 0.0], [0.5, 0.5]], [[-0.5, 0.0], [0.5, 0.0], [0.0, 0.0]],
               topology="radius", radius=1.5, t_end=1.0, h=0.01, B=1e-3)  # fmt: skip
    cfg = _first_moment_only(config_from_dict(raw), g=(1e-6, 1e-6))
    p0 = np.stack([cfg.swarm.p0, cfg.swarm.p0 + 0.01])
    v0 = np.stack([cfg.swarm.v0, cfg.swarm.v0])
    a, b = simulate_batch(cfg, p0=p0, v0=v0, check_halving=False)
    solo = simulate(cfg, check_halving=False)
    assert [(e.t, e.agent, e.other) for e in a.events] == [(e.t, e.agent, e.other) for e in solo.events]
    assert all(0 <= e.other < 3 for e in a.events + b.events)
    np.testing.assert_array_equal(a.lambda2, solo.lambda2)


def test_event_budget_scales_with_n_and_counts_mode_switches_only():
    cfg = _sliding_cfg(0.0)
    tr = simulate(cfg, check_halving=False, max_events=3)
    assert tr.run.status.value == "event-budget" and "max_events = 3" in tr.run.message
    assert tr.switches == 4  # stopped at the first switch beyond the budget
    assert simulate(cfg, check_halving=False).run.status.value == "completed"  # default 2000 n


def test_settings_object_and_unknown_keywords():
    from hyswarm.simulate import Settings

    cfg = _complete_cfg(4, h=0.01)
    s = Settings(t_end=0.05, check_halving=False)
    tr = simulate(cfg, settings=s)
    assert tr.t[-1] == pytest.approx(0.05)
    assert simulate(cfg, settings=s, t_end=0.03).t[-1] == pytest.approx(0.03)
    with pytest.raises(TypeError):
        simulate(cfg, t_ned=1.0)


def test_model_rhs_is_pure_and_matches_the_controller():
    """ClosedLoop.rhs writes nothing: the hybrid value in is the value out; accel is law (16)."""
    from hyswarm.model import ClosedLoop

    cfg = load_paper()
    m = ClosedLoop.from_configs([cfg])
    y = m.initial_state(cfg.swarm.p0, np.ones((cfg.n, 2)))
    h = m.initial_hybrid(y)
    before = (h.mode.copy(), h.target.copy(), h.graph.version)
    d1 = m.rhs(0.0, y, h)
    d2 = m.rhs(0.0, y, h)
    np.testing.assert_array_equal(d1, d2)
    assert (h.mode.tolist(), h.target.tolist(), h.graph.version) == (
        before[0].tolist(), before[1].tolist(), before[2])  # fmt: skip
    p, v = y[:, 0:2], y[:, 2:4]
    x = m.estimates(y)
    law = controller.control_law(p, v, x, cfg.reference.f_star(0.0), cfg.gains.B, cfg.gains.Gamma,
                                 cfg.gains.Delta)  # fmt: skip
    np.testing.assert_allclose(d1[:, 2:4][h.target < 0], law[h.target < 0], rtol=1e-13)
    # a held acceleration (deployment's zero-order hold) replaces the law
    import dataclasses

    held = dataclasses.replace(h, accel_hold=np.full((cfg.n, 2), 0.25))
    assert np.all(m.rhs(0.0, y, held)[:, 2:4] == 0.25)


def load_paper():
    from hyswarm.config import load_config

    return load_config("sims/paper_fig4_7_certified.toml")


@pytest.mark.parametrize("kind", ["pi", "dynamic", "ramp"])
def test_compiled_estimators_match_hyswarm_consensus(kind):
    """The kernels of (17), (13), (14) against the reference formulas of hyswarm.consensus."""
    from hyswarm import consensus
    from hyswarm.model import ClosedLoop

    rng = np.random.default_rng(31)
    n = 6
    est = {"kind": kind, "pi": {"gamma": 0.4}, "ramp": {"alpha": 0.7}}.get(kind, {}) | {"kind": kind}
    if kind == "pi":
        est["w0"] = rng.normal(size=(n, 5)).tolist()
    cfg = config_from_dict(_raw(n, rng.uniform(-2, 2, (n, 2)).tolist(), rng.normal(size=(n, 2)).tolist(),
                                topology="cycle", estimator=est))  # fmt: skip
    m = ClosedLoop.from_configs([cfg])
    y = m.initial_state(cfg.swarm.p0, cfg.swarm.v0)
    y[:, 4:] += rng.normal(scale=0.3, size=y[:, 4:].shape)
    h = m.initial_hybrid(y)
    d = m.rhs(0.7, y, h)
    L = graphs.laplacian(cfg.network.edges, n=n)
    p, v = y[:, 0:2], y[:, 2:4]
    x = m.estimates(y)
    a = controller.control_law(p, v, x, cfg.reference.f_star(0.7), cfg.gains.B, cfg.gains.Gamma)
    np.testing.assert_allclose(d[:, 2:4], a, rtol=1e-13, atol=1e-13)
    if kind == "pi":
        want = consensus.pi_rhs(y[:, 4:9], L, moments.phi(p), gamma=0.4)
        np.testing.assert_allclose(d[:, 4:9], want, rtol=1e-13, atol=1e-13)
    elif kind == "dynamic":
        want = consensus.dynamic_rhs(y[:, 4:9], L, np.einsum("nkj,nj->nk", moments.dphi(p), v))
        np.testing.assert_allclose(d[:, 4:9], want, rtol=1e-13, atol=1e-13)
    else:
        zdd = moments.phi_ddot(p, v, a)
        want = consensus.ramp_accel(y[:, 4:9], y[:, 9:14], L, zdd, alpha=0.7)
        np.testing.assert_allclose(d[:, 4:9], y[:, 9:14], rtol=0, atol=0)
        np.testing.assert_allclose(d[:, 9:14], want, rtol=1e-12, atol=1e-12)
    # delayed neighbour values (deployment's history buffer) enter only the coupling terms
    import dataclasses

    seen = (y[:, 4:14] if kind == "ramp" else x) + 0.5
    d2 = m.rhs(0.7, y, dataclasses.replace(h, seen=seen))
    np.testing.assert_array_equal(d2[:, 0:4], d[:, 0:4])
    assert not np.allclose(d2[:, 4:], d[:, 4:])


def test_verlet_tracker_matches_a_fresh_radius_graph_every_step():
    """The incremental radius graph (Verlet list + link masks) equals graphs.radius_edges after
    every step, including steps that force a rebuild and one that moves farther than the skin."""
    from hyswarm.model import ClosedLoop
    from hyswarm.simulate import SKIN, _RadiusTracker

    rng = np.random.default_rng(17)
    n, radius = 60, 1.0
    p = rng.uniform(-3, 3, (n, 2))
    raw = _raw(n, p.tolist(), np.zeros((n, 2)).tolist(), topology="radius", radius=radius)
    model = ClosedLoop.from_configs([config_from_dict(raw)])
    tr = _RadiusTracker(model, p)
    edges = {tuple(e) for e in graphs.radius_edges(p, radius).tolist()}
    assert {tuple(e) for e in tr.edges().tolist()} == edges
    changes = 0
    for step in range(80):
        scale = 3.0 * SKIN * radius if step == 40 else 0.04  # step 40: beyond the skin
        p1 = p + rng.normal(scale=scale, size=p.shape)
        pr, on = tr.step(p, p1)
        new = {tuple(e) for e in graphs.radius_edges(p1, radius).tolist()}
        assert {tuple(e) for e in tr.edges().tolist()} == new
        added = {tuple(e) for e, o in zip(pr.tolist(), on.tolist(), strict=True) if o}
        removed = {tuple(e) for e, o in zip(pr.tolist(), on.tolist(), strict=True) if not o}
        assert added == new - edges and removed == edges - new  # exactly the changes
        changes += len(pr)
        p, edges = p1, new
    assert changes > 50 and tr.rebuilds > 2


def test_simulation_checks_say_they_rest_on_simulation() -> None:
    # sim.psi-decrease, sim.chattering, sim.finite, sim.connectivity kept the default
    # 'floating-point' evidence although they rest on a simulated run (found by review)
    from pathlib import Path

    from hyswarm.config import load_config

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "sims" / "examples" / "gains_disconnected.toml")
    checks = trace_checks(simulate(cfg, t_end=1.0), cfg)
    assert {c.id for c in checks} >= {"sim.psi-decrease", "sim.chattering", "sim.finite"}
    assert {c.evidence for c in checks} == {"simulation"}


def test_importing_the_simulator_drops_numpy_hugepage_advice_unless_the_user_set_it():
    import os
    import subprocess
    import sys

    code = ("import hyswarm.simulate, numpy._core.multiarray as m; "
            "print(m._set_madvise_hugepage(True))")  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}

    def run(e):
        return subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip

    assert run(env) == "False"  # switched off by the import
    assert run({**env, "NUMPY_MADVISE_HUGEPAGE": "1"}) == "True"  # the user's choice is kept
