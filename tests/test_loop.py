"""The compiled loop (hyswarm._numba_loop) against the reference path.

Runs without mode switches: traces of ``loop="auto"`` and ``loop="python"`` must be the same
run (times, states, modes, targets, λ2, events, run info).  Runs with switches: the kernel
locates them itself (the same Illinois on the same Hermite estimate and re-integrations as
:func:`hyswarm.events.locate_exact`; f* is one compiled function and the guard's
``arctan2``/``arcsin`` are libm's on both paths), so the two paths give the same mode
sequence, switch times within ``event_tol`` and states within :data:`STATE_RTOL`
(:func:`_close`: the run information too), and on the shipped scenarios the same trace bit for
bit (:func:`_identical`); the compiled path replays itself bit for bit.  The kernels are
compiled twins of the numpy reference (:func:`hyswarm.solver.rk4_step` of :meth:`ClosedLoop.rhs`,
:func:`hyswarm.events.full_selection`, :meth:`hyswarm.model.Graph.build`,
:func:`hyswarm.solver.illinois`, :meth:`hyswarm.config.Reference.f_star`) and are compared with
it on random states.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hyswarm import _numba_loop as nl
from hyswarm import _numba_reference as ns_ref
from hyswarm import _numba_solver as ns
from hyswarm import moments
from hyswarm._loop import STOP_PYTHON, CompiledLoop
from hyswarm.config import config_from_dict, load_config
from hyswarm.errors import ConfigError
from hyswarm.events import full_selection
from hyswarm.model import ClosedLoop, Graph
from hyswarm.simulate import Settings, _run_batch, simulate, simulate_batch
from hyswarm.solver import rk4_step
from hyswarm.trace import RunStatus

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-12
"""Relative agreement asked of the two paths (in practice they agree bit for bit)."""

SQUARE = {"kind": "polygon", "vertices": [[5.0, -1.0], [7.0, -1.0], [7.0, 1.0], [5.0, 1.0]]}
DISC = {"kind": "circle", "center": [5.5, 3.0], "radius": 0.8}


def _same(a, b, *, nfev: bool = True) -> None:
    """Two traces of the same run: samples to RTOL (relative to each quantity's scale), events equal."""
    assert a.run.status is b.run.status, (a.run.message, b.run.message)
    assert a.t.shape == b.t.shape
    np.testing.assert_allclose(a.t, b.t, rtol=RTOL, atol=0)
    for name in ("p", "v", "x"):
        A, B = getattr(a, name), getattr(b, name)
        scale = float(np.max(np.abs(B))) or 1.0
        np.testing.assert_allclose(A, B, rtol=0, atol=RTOL * scale, err_msg=name)
    np.testing.assert_array_equal(a.mode, b.mode)
    np.testing.assert_array_equal(a.target, b.target)
    np.testing.assert_allclose(a.lambda2, b.lambda2, rtol=RTOL, equal_nan=True)
    assert len(a.events) == len(b.events)
    for ea, eb in zip(a.events, b.events, strict=True):
        assert (ea.agent, ea.from_mode, ea.to_mode, ea.cause) == (eb.agent, eb.from_mode, eb.to_mode,
                                                                  eb.cause)  # fmt: skip
        assert ea.t == pytest.approx(eb.t, rel=RTOL, abs=1e-15)
    ra, rb = a.run, b.run
    assert (ra.steps, ra.graph_changes, ra.graph_events_logged, ra.late_switches) == (
        rb.steps, rb.graph_changes, rb.graph_events_logged, rb.late_switches)
    if nfev:  # a batch counts the evaluations of all its runs
        assert ra.nfev == rb.nfev


STATE_RTOL = 1e-6
"""States of the two paths of a run with switches, relative to each quantity's scale.  A
switch located ``δ <= event_tol = 1e-9 s`` apart changes the avoidance force's onset by ``δ``:
the velocity by ``|ΔF| δ`` (``|ΔF| <= 10 m/s²`` here) and then everything downstream, by at
most a factor ``e^{λT}`` with the closed loop's growth over the rest of the run; 1e-6 of the
scale allows ``|ΔF| e^{λT} T <= 10³`` (measured: 3e-11 on the paper scenario).  A missed or
extra switch moves states by O(1) of their scale."""


def _close(a, b, *, tol: float, nfev: bool = True) -> None:
    """Two traces of a run with switches on the two paths (module docstring): same mode
    sequence, switch times within ``tol``, states within :data:`STATE_RTOL` of their scale."""
    assert a.run.status is b.run.status, (a.run.message, b.run.message)
    assert a.t.shape == b.t.shape
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=tol + 1e-12)
    for name in ("p", "v", "x"):
        A, B = getattr(a, name), getattr(b, name)
        scale = float(np.max(np.abs(B))) or 1.0
        np.testing.assert_allclose(A, B, rtol=0, atol=STATE_RTOL * scale, err_msg=name)
    np.testing.assert_array_equal(a.mode, b.mode)
    np.testing.assert_array_equal(a.target, b.target)
    assert len(a.events) == len(b.events)
    for ea, eb in zip(a.events, b.events, strict=True):
        assert (ea.agent, ea.from_mode, ea.to_mode, ea.cause) == (eb.agent, eb.from_mode, eb.to_mode,
                                                                  eb.cause)  # fmt: skip
        assert abs(ea.t - eb.t) <= tol + 1e-12
    ra, rb = a.run, b.run
    assert (ra.steps, ra.graph_changes, ra.graph_events_logged, ra.late_switches) == (
        rb.steps, rb.graph_changes, rb.graph_events_logged, rb.late_switches)
    if nfev:
        assert ra.nfev == rb.nfev


def _identical(a, b) -> None:
    """The same trace bit for bit (a compiled run replayed)."""
    for name in ("t", "p", "v", "x", "mode", "target", "psi"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.events == b.events
    assert a.run.steps == b.run.steps and a.run.regularised == b.run.regularised


LAST = {"rebuilds": 0, "python": 0, "located": 0}
"""Verlet rebuilds made inside the compiled loop during the last :func:`_both`."""


def _both(cfg, *, compiled_share=0.5, **kw):
    """The run on both paths; at least ``compiled_share`` of the steps ran compiled."""
    kw = {"check_halving": False, "assess_safety": False, **kw}
    committed = []
    stretch = CompiledLoop.stretch
    LAST.update(rebuilds=0, python=0, located=0)

    def counting(self, **a):
        out = stretch(self, **a)
        committed.append(out.steps)
        LAST["rebuilds"] += out.rebuilds
        LAST["python"] += int(out.code == STOP_PYTHON or out.to_python.any())
        LAST["located"] += out.located
        return out

    CompiledLoop.stretch = counting
    try:
        a = simulate(cfg, **kw)
    finally:
        CompiledLoop.stretch = stretch
    b = simulate(cfg, loop="python", **kw)
    assert sum(committed) >= compiled_share * b.run.steps
    return a, b


def _swarm(n, seed, *, box=3.0, vmax=1.0, vx=0.0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-box, box, size=(n, 2))
    v = rng.uniform(-vmax, vmax, size=(n, 2)) + np.array([vx, 0.0])
    return p.tolist(), v.tolist()


def _raw(n, p, v, *, t_end=3.0, h=0.01, topology="complete", radius=None, avoidance=None,
         estimator=None, Delta=0.0, Gamma=(1.0, 1.0, 0.5, 0.5, 0.5), mu_end=(8.0, 0.0)):  # fmt: skip
    raw = {
        "name": "loop",
        "swarm": {"n": n, "initial": {"kind": "explicit", "positions": p, "velocities": v}},
        "network": {"topology": topology},
        "estimator": estimator or {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 1.0, "Delta": Delta, "Gamma": list(Gamma), "nu": 1.0},
        "reference": {"waypoints": [
            {"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 1.0, "theta": 0.0},
            {"t": 0.5 * t_end, "mu": list(mu_end), "a1": 2.0, "a2": 1.0, "theta": 0.3}]},
        "sim": {"t_end": t_end, "max_step": h},
    }  # fmt: skip
    if radius is not None:
        raw["network"]["radius"] = radius
    if avoidance is not None:
        raw["avoidance"] = avoidance
    return raw


def _avoid(obstacles, *, agents=False, hyst_r=0.0, hyst_deg=0.0, r_s=1.2, alpha_deg=60.0):
    return {"r_s": r_s, "alpha_s_deg": alpha_deg, "k_gyro": 1.0, "k_brake": 0.5,
            "agents_as_obstacles": agents, "safety_radius": 0.05, "obstacles": obstacles,
            "hysteresis_r": hyst_r, "hysteresis_deg": hyst_deg}  # fmt: skip


# ------------------------------------------------------------------------------ whole runs


def test_paper_scenario_same_run_switches_located_in_the_kernel():
    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    a, b = _both(cfg)
    assert b.switches >= 10  # the scenario switches
    assert LAST["python"] == 0 and LAST["located"] == b.switches  # every one located compiled
    _close(a, b, tol=cfg.sim.event_tol)
    _identical(a, b)  # and bit for bit: f* and the guards are libm on both paths
    _identical(a, simulate(cfg, check_halving=False, assess_safety=False))  # bit-exact replay


def _grid(side, *, seed, vmax, t_end, radius=1.3, jitter=0.15):
    """Jittered grid, exact estimates at t = 0 and f* = f(p0) (as sims/bench/bench_simulate.py)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2).astype(float)
    p0 = g + rng.uniform(-jitter, jitter, size=g.shape) - side / 2
    v0 = rng.uniform(-vmax, vmax, size=g.shape)
    f0 = moments.swarm_moments(p0)
    c = moments.covariance(f0)
    raw = _raw(side * side, p0.tolist(), v0.tolist(), topology="radius", radius=radius,
               t_end=t_end, estimator={"kind": "pi", "gamma": 0.0,
                                       "w0": (f0 - moments.phi(p0)).tolist()})  # fmt: skip
    raw["reference"] = {"waypoints": [{"t": 0.0, "mu": f0[:2].tolist(), "a1": float(c[0, 0]),
                                       "a2": float(c[1, 1]), "theta": 0.0}]}  # fmt: skip
    return config_from_dict(raw)


def test_radius_graph_same_trace_and_lambda2_at_every_change():
    cfg = _grid(7, seed=3, vmax=0.8, t_end=1.5)
    a, b = _both(cfg)
    assert b.run.graph_changes > 20 and b.run.graph_events_logged > 20
    _same(a, b)
    # the graph is the one in force: λ2 moves with the changes
    assert np.unique(np.round(b.lambda2, 12)).size > 3


def test_radius_graph_record_every_and_log_budget():
    cfg = _grid(8, seed=4, vmax=1.0, t_end=2.0)
    a, b = _both(cfg, compiled_share=0.8, record_every=0.25, max_graph_events=7)
    assert b.run.graph_changes > b.run.graph_events_logged == 7
    _same(a, b)


def test_dynamic_estimator_with_obstacles_circle_and_polygon():
    p, v = _swarm(12, 5, box=1.5, vmax=0.3, vx=1.5)
    cfg = config_from_dict(_raw(12, p, v, t_end=6.0, estimator={"kind": "dynamic"},
                                avoidance=_avoid([SQUARE, DISC])))  # fmt: skip
    a, b = _both(cfg)
    assert b.switches >= 4
    assert np.any(b.target[b.target >= 0] == 12) and np.any(b.target == 13)  # both obstacles react
    _close(a, b, tol=cfg.sim.event_tol)
    _identical(a, b)  # and bit for bit: f* and the guards are libm on both paths


def test_agents_as_obstacles_with_hysteresis():
    p, v = _swarm(16, 6, box=2.0, vmax=1.0)
    cfg = config_from_dict(_raw(16, p, v, t_end=4.0,
                                avoidance=_avoid([DISC], agents=True, hyst_r=0.2, hyst_deg=10.0)))  # fmt: skip
    a, b = _both(cfg, compiled_share=0.9)
    assert b.switches >= 10 and np.any((b.target >= 0) & (b.target < 16))
    assert LAST["located"] > 0
    _close(a, b, tol=cfg.sim.event_tol)
    _identical(a, b)  # and bit for bit: f* and the guards are libm on both paths


def test_batch_of_perturbed_starts_with_different_ends():
    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    rng = np.random.default_rng(2)
    K = 4
    p0 = np.asarray(cfg.swarm.p0)[None] + rng.normal(scale=0.05, size=(K, cfg.n, 2))
    v0 = np.repeat(np.asarray(cfg.swarm.v0)[None], K, axis=0)
    ends = np.array([20.0, 25.0, 19.0, 22.5])
    runs = []
    for loop in ("auto", "python"):
        s = Settings(loop=loop, check_halving=False, assess_safety=False)
        runs.append(_run_batch([cfg] * K, p0.reshape(-1, 2), v0.reshape(-1, 2), ends, s,
                               cfg.sim.max_step))  # fmt: skip
    for a, b, te in zip(*runs, ends, strict=True):
        assert b.t[-1] == pytest.approx(te)
        assert b.switches > 0
        _close(a, b, tol=cfg.sim.event_tol, nfev=False)
    # and simulate_batch (equal ends) agrees with the solo runs: bit for bit compiled (nothing
    # crosses runs), within the tolerances on the reference path
    s = Settings(check_halving=False, assess_safety=False, t_end=19.0)
    batch = simulate_batch(cfg, p0=p0, v0=v0, settings=s)
    for k in range(K):
        _identical(batch[k], simulate(cfg, p0=p0[k], v0=v0[k], settings=s))
    solo = simulate(cfg, p0=p0[1], v0=v0[1], settings=dataclasses.replace(s, loop="python"))
    _close(batch[1], solo, tol=cfg.sim.event_tol, nfev=False)


def test_run_that_ends_nonfinite():
    # anti-damping B = -30 I (the config refuses it; set past validation): |v| grows like
    # e^{30 t} and passes DIVERGED = 1e100 before t = 8 s at a step the stiffness bound accepts
    p, v = _swarm(6, 7, box=3.0, vmax=1.0)
    cfg = config_from_dict(_raw(6, p, v, t_end=10.0))
    cfg = dataclasses.replace(cfg, gains=dataclasses.replace(
        cfg.gains, B=np.repeat(-30.0 * np.eye(2)[None], 6, axis=0)))  # fmt: skip
    a, b = _both(cfg)
    assert b.run.status is RunStatus.NONFINITE and b.t[-1] < 9.0
    assert a.run.message == b.run.message
    _same(a, b)


def test_loop_setting_is_checked():
    with pytest.raises(ConfigError, match="loop"):
        Settings(loop="numba").checked()


def test_ramp_estimator_stays_on_the_reference_path():
    p, v = _swarm(5, 8)
    cfg = config_from_dict(_raw(5, p, v, estimator={"kind": "ramp", "alpha": 2.0}))
    assert not CompiledLoop.supports(ClosedLoop.from_configs([cfg]))
    assert CompiledLoop.supports(ClosedLoop.from_configs([dataclasses.replace(
        cfg, estimator=dataclasses.replace(cfg.estimator, kind="pi"))]))  # fmt: skip


# ------------------------------------------------------------------------------ twins


def _model(n, *, obstacles=(SQUARE, DISC), agents=True, hyst_r=0.15, hyst_deg=8.0, K=1,
           topology="complete"):  # fmt: skip
    p, v = _swarm(n, 0)
    cfgs = [config_from_dict(_raw(n, p, v, topology=topology, radius=2.0 if topology == "radius" else None,
                                  Delta=[1.0, 1.0, 0.0, 0.0, 0.0],
                                  avoidance=_avoid(list(obstacles), agents=agents, hyst_r=hyst_r,
                                                   hyst_deg=hyst_deg, r_s=1.5, alpha_deg=50.0)))
            for _ in range(K)]  # fmt: skip
    return ClosedLoop.from_configs(cfgs)


def _state(model, seed):
    rng = np.random.default_rng(seed)
    N = model.N
    p = rng.uniform(2.0, 8.0, size=(N, 2))
    v = rng.normal(size=(N, 2)) * rng.choice([0.0, 1.0], p=[0.05, 0.95], size=(N, 1))
    return model.initial_state(p, v) + np.pad(rng.normal(scale=0.1, size=(N, 5)), ((0, 0), (4, 0)))


def _held(model, y, seed):
    """Random held modes and targets (some consistent with the state, some not)."""
    rng = np.random.default_rng(seed)
    N = model.N
    h0 = model.initial_hybrid(y)
    mode = h0.mode.copy()
    target = h0.target.copy()
    flip = rng.random(N) < 0.3
    mode[flip] = rng.integers(0, 3, size=int(flip.sum()))
    k = model.obstacles.k
    run = model.run_of
    for i in np.flatnonzero(flip):
        if mode[i] == 0:
            target[i] = -1
        elif rng.random() < 0.5 and k:
            target[i] = N + int(rng.integers(0, k))
        else:
            target[i] = run[i] * model.n + int(rng.integers(0, model.n))
            if target[i] == i:
                target[i] = N + int(rng.integers(0, k)) if k else -1
                mode[i] = mode[i] if k else 0
    return h0.with_selection(mode, target)


def _kernel_args(model):
    cl = CompiledLoop(model)
    return cl, (*cl.shell, cl.agents_obs, cl.ob_kind, cl.ob_circ, cl.ob_verts, cl.ob_voff)


def _kernel_guard(model, y, hyb):
    _, args = _kernel_args(model)
    N = model.N
    sm, stg, G = np.empty(N, np.int8), np.empty(N, np.int64), np.empty(N)
    nl.select_all(y, hyb.mode, hyb.target, model.run_of, model.n, *args, sm, stg, G)
    return sm, stg, G


@given(seed=st.integers(0, 2**31 - 1), agents=st.booleans(), K=st.sampled_from([1, 3]))
def test_guard_kernel_is_full_selection(seed, agents, K):
    model = _model(14, agents=agents, K=K)
    y = _state(model, seed)
    hyb = _held(model, y, seed + 1)
    ref = full_selection(model, y, hyb)
    sm, stg, G = _kernel_guard(model, y, hyb)
    np.testing.assert_array_equal(sm, ref.mode)  # every agent: libm atan2/asin on both sides
    np.testing.assert_array_equal(stg, ref.target)
    ev = np.isfinite(ref.G)  # the agents the reference evaluated (others: far from everything)
    assert np.array_equal(G[ev], ref.G[ev])


def _far(model, y, i, reach=None):
    cl, (r_s, _, band_r, _, agents, *ob) = _kernel_args(model)
    reach = r_s * (1.0 + band_r) + nl.FAR_SLACK * r_s if reach is None else reach
    return nl.far_agent(i, y, model.n, int(model.run_of[i]), reach, agents, *ob)


@given(seed=st.integers(0, 2**31 - 1), agents=st.booleans(), K=st.sampled_from([1, 3]))
def test_far_shortcut_of_the_step_end_guard_selects_what_the_guard_selects(seed, agents, K):
    # advance() skips the guard of an agent in mode N without a target that far_agent finds far
    # from everything: the full selection must then be N and no target (and it is not skipped
    # just inside the reach, below)
    model = _model(14, agents=agents, K=K)
    y = _state(model, seed)
    y[:, 0:2] *= np.random.default_rng(seed).choice([1.0, 3.0], size=(model.N, 1))  # some far
    hyb = model.initial_hybrid(y).with_selection(np.zeros(model.N, np.int8), np.full(model.N, -1))
    ref = full_selection(model, y, hyb)
    far = np.array([_far(model, y, i) for i in range(model.N)])
    assert np.all(ref.mode[far] == 0) and np.all(ref.target[far] == -1)


def test_far_shortcut_on_its_reach():
    model = _model(2, obstacles=(DISC,), agents=True, hyst_r=0.0, hyst_deg=0.0)
    cx, cy, r = 5.5, 3.0, 0.8
    y = model.initial_state(np.array([[cx - r - 1.5, cy], [cx - r - 1.5, cy - 40.0]]),
                            np.array([[1.0, 0.0], [0.0, -1.0]]))  # fmt: skip
    d = nl.nearest(y[0, 0], y[0, 1], 0, *_kernel_args(model)[1][5:])[2]
    assert not _far(model, y, 0, reach=d)  # on the reach: not far (the guard decides)
    assert not _far(model, y, 0, reach=np.nextafter(d, np.inf))
    assert _far(model, y, 0, reach=np.nextafter(d, 0.0))
    y[1, 0:2] = y[0, 0:2] + [0.0, 0.25]  # a neighbour within reach (agents as obstacles)
    assert not _far(model, y, 0, reach=np.nextafter(d, 0.0))
    assert _far(model, y, 0, reach=0.24)


def test_guard_kernel_on_its_threshold_decides_as_numpy():
    model = _model(2, obstacles=(DISC,), agents=False, hyst_r=0.0, hyst_deg=0.0)
    N = model.N
    # agent 0 heads at the disc's centre from exactly r_s off its boundary (g = 0: outside the
    # open shell), one ulp nearer and farther, and with the velocity turned by 1e-16 rad steps
    # (the side test beta > 0 on its threshold): the kernel decides each as numpy does
    cx, cy, r = 5.5, 3.0, 0.8
    seen = set()
    for d in (np.nextafter(1.5, 0.0), 1.5, np.nextafter(1.5, 2.0), 1.5 - 1e-12, 1.5 + 1e-12):
        for ang in (-2e-16, 0.0, 2e-16, 1e-9):
            p = np.array([[cx - r - d, cy], [0.0, -5.0]])
            v = np.array([[np.cos(ang), np.sin(ang)], [0.0, -1.0]])
            y = model.initial_state(p, v)
            hyb = model.initial_hybrid(y).with_selection(np.zeros(N, np.int8), np.full(N, -1))
            ref = full_selection(model, y, hyb)
            sm, stg, _ = _kernel_guard(model, y, hyb)
            assert (sm[0], stg[0]) == (ref.mode[0], ref.target[0]), (d, ang)
            seen.add(int(sm[0]))
    assert seen == {0, 1, 2}  # outside, turn left and turn right all occur on these thresholds


def test_libm_ufuncs_are_the_kernels_elementary_functions():
    import math

    from hyswarm._libm import asin, atan2

    rng = np.random.default_rng(0)
    a = rng.normal(size=20000) * rng.choice([1e-8, 1.0, 1e8], size=20000)
    b = rng.uniform(-4, 4, size=20000)
    assert np.array_equal(atan2(a, b), [math.atan2(u, w) for u, w in zip(a, b, strict=True)])
    assert np.array_equal(asin(b / 4), [math.asin(u) for u in b / 4])


@given(seed=st.integers(0, 2**31 - 1), K=st.sampled_from([1, 2]))
def test_rk4_kernel_is_rk4_step_of_the_model_rhs(seed, K):
    model = _model(10, K=K)
    y = _state(model, seed)
    hyb = _held(model, y, seed + 7)
    # a consistent set of targets is not needed: the forces of whatever is held
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.0, 3.0, size=K)
    h = rng.uniform(0.001, 0.02, size=K)
    model.prefetch(t, h)
    ref = rk4_step(model.stage_rhs, t, y, h, stages=(hyb,) * 4, rows=model.run_of)
    cl, _ = _kernel_args(model)
    th, t1 = t + 0.5 * h, t + h
    fs_tab = model.f_star_steps(t[None], th[None], t1[None])
    L = hyb.graph.L
    csr = (np.asarray(L.indptr, np.int64), np.asarray(L.indices, np.int64), np.array(L.data))
    N, W = y.shape
    out = np.empty_like(y)
    scratch = [np.empty_like(y) for _ in range(5)]
    nl.rk4_closed_loop(y, h[model.run_of], fs_tab, 0, model.run_of, model.B, cl.G, cl.D, cl.kind,
                       model.gamma, model.alpha, *csr, hyb.mode, hyb.target, hyb.active,
                       *cl.gains, cl.ob_kind, cl.ob_circ, cl.ob_verts, cl.ob_voff, out, *scratch,
                       np.empty((N, 5)), np.empty((N, 2)), np.empty((N, 5)))  # fmt: skip
    scale = np.max(np.abs(ref), axis=0)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13 * float(np.max(scale)))
    assert np.array_equal(out, ref)  # the same operations in the same order


@given(seed=st.integers(0, 2**31 - 1))
def test_csr_kernel_is_graph_build(seed):
    rng = np.random.default_rng(seed)
    N = 30
    iu = np.triu_indices(N, 1)
    cand = np.stack(iu, axis=1).astype(np.int64)
    keep = rng.random(cand.shape[0]) < 0.3
    cand = cand[keep]
    on = rng.random(cand.shape[0]) < 0.6
    ref = Graph.build(cand[on], N, ramp=False).L
    cap = N + 2 * cand.shape[0]
    indptr, indices, data = np.empty(N + 1, np.int64), np.empty(cap, np.int64), np.empty(cap)
    nl.build_csr(cand, on, N, indptr, indices, data)
    np.testing.assert_array_equal(indptr, ref.indptr)
    nnz = int(indptr[-1])
    np.testing.assert_array_equal(indices[:nnz], ref.indices)
    np.testing.assert_array_equal(data[:nnz], ref.data)


def test_f_star_steps_are_the_prefetched_values():
    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    model = ClosedLoop.from_configs([cfg])
    ts = np.arange(0.0, 25.0, 0.01)[:, None]
    h = 0.01
    tab = model.f_star_steps(ts, ts + 0.5 * h, ts + h)
    for m in (0, 299, 300, 301, 1000, 2099, 2100, 2101, 2499):
        model.prefetch(ts[m], h)
        for s, tt in enumerate((ts[m], ts[m] + 0.5 * h, ts[m] + h)):
            assert np.array_equal(tab[m, s], model.f_star_runs(tt))


@pytest.mark.parametrize("kind", [0, 1, 2], ids=["pi", "dynamic", "ramp"])
def test_ideal_estimator_kernel_is_the_general_one_with_own_values(kind):
    from hyswarm import _numba_kernels as nk

    rng = np.random.default_rng(kind)
    N = 12
    W = 14 if kind == 2 else 9
    y = rng.normal(size=(N, W))
    x = rng.normal(size=(N, 5))
    a = rng.normal(size=(N, 2))
    cand = np.stack(np.triu_indices(N, 1), axis=1).astype(np.int64)
    L = Graph.build(cand[rng.random(cand.shape[0]) < 0.4], N, ramp=False).L
    gamma, alpha = rng.uniform(0, 1, (N, 1)), rng.uniform(0.5, 2, (N, 1))
    seen = np.ascontiguousarray(y[:, 4:14]) if kind == 2 else x
    ref, out = np.zeros_like(y), np.zeros_like(y)
    nk.estimator(y, x, a, seen, L.indptr, L.indices, L.data, gamma, alpha, kind, ref)
    nk.estimator_ideal(y, x, a, L.indptr, L.indices, L.data, gamma, alpha, kind, out)
    assert np.array_equal(out, ref)
    # and a neighbour's value as received does enter the general kernel
    seen2 = seen.copy()
    seen2[L.indices[L.indices != 0][0]] += 1.0
    nk.estimator(y, x, a, seen2, L.indptr, L.indices, L.data, gamma, alpha, kind, ref)
    assert not np.array_equal(out, ref)


def test_trace_psi_is_controller_psi():
    from hyswarm import controller

    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    tr = simulate(cfg, t_end=1.0, check_halving=False, assess_safety=False)
    fs = cfg.reference.f_star(tr.t)
    ref = controller.psi(tr.v, tr.x, tr.f, fs, cfg.gains.Gamma, cfg.gains.nu)
    assert np.array_equal(tr.psi, ref)


@given(seed=st.integers(0, 2**31 - 1), K=st.sampled_from([1, 3]), spread=st.sampled_from([2.0, 8.0]))
def test_verlet_kernel_is_radius_pairs(seed, K, spread):
    from hyswarm._kernels import _exact

    def radius_pairs(p, r, n, K):  # the k-d tree, every candidate decided by hypot
        from scipy.spatial import cKDTree

        out = []
        for k in range(K):
            q = p[k * n:(k + 1) * n]
            pr = cKDTree(q).query_pairs(r * 1.001, output_type="ndarray").astype(np.int64)
            pr = pr[_exact(q, pr[:, 0], pr[:, 1], r)] + k * n
            pr = np.sort(pr, axis=1)
            out.append(pr[np.lexsort((pr[:, 1], pr[:, 0]))])
        return np.concatenate(out)

    rng = np.random.default_rng(seed)
    n = 40
    p = rng.uniform(-spread, spread, size=(K * n, 2))
    rc = 1.3
    ok, pairs = nl.verlet_pairs(p, n, K, rc)
    assert ok
    np.testing.assert_array_equal(pairs, radius_pairs(p, rc, n, K))


@pytest.mark.parametrize(("rc", "ties"), [(0.5, True), (0.75, True), (1.3, False)])
def test_verlet_kernel_is_hypot_on_exact_ties(rc, ties):
    """Agents on a lattice of 0.25 m, many pairs exactly at distance ``rc`` (a 3-4-5 pair
    too): the pairs are those of ``hypot(p_j - p_i) <= rc`` over all pairs, in row order,
    per run; a radius one ulp smaller drops exactly the ties."""
    rng = np.random.default_rng(7)
    n, K = 60, 2
    p = np.round(rng.uniform(-2, 2, size=(K * n, 2)) * 4) / 4

    def brute(r):
        out = []
        for k in range(K):
            i, j = np.triu_indices(n, 1)
            d = p[k * n + j] - p[k * n + i]
            m = np.hypot(d[:, 0], d[:, 1]) <= r
            out.append(np.stack([i[m], j[m]], axis=1) + k * n)
        return np.concatenate(out)

    ok, pairs = nl.verlet_pairs(p, n, K, rc)
    assert ok
    np.testing.assert_array_equal(pairs, brute(rc))
    below = np.nextafter(rc, 0.0)
    ok, fewer = nl.verlet_pairs(p, n, K, below)
    np.testing.assert_array_equal(fewer, brute(below))
    assert (fewer.shape[0] < pairs.shape[0]) == ties  # 1.3 m is no lattice distance


@pytest.mark.parametrize("K", [1, 2])
def test_radius_pairs_is_hypot_on_ties_with_the_kd_tree_too(K):
    """radius_pairs decides every pair by hypot, by the cell list or (a run too spread out
    for its cells: one agent 10^6 m away) by the k-d tree: on a 0.25 m lattice with many
    pairs exactly at 0.5 m both give the brute-force hypot pairs (a batch run equals its solo
    run on ties too)."""
    from hyswarm._kernels import radius_pairs

    rng = np.random.default_rng(9)
    n = 50
    p = np.round(rng.uniform(-2, 2, size=(K * n, 2)) * 4) / 4
    far = p.copy()
    far[n - 1] = [1e6, 1e6]
    assert nl.verlet_pairs(far, n, K, 0.5)[0] is False
    for pts in (p, far):
        out = []
        for k in range(K):
            i, j = np.triu_indices(n, 1)
            d = pts[k * n + j] - pts[k * n + i]
            m = np.hypot(d[:, 0], d[:, 1]) <= 0.5
            out.append(np.stack([i[m], j[m]], axis=1) + k * n)
        np.testing.assert_array_equal(radius_pairs(pts, 0.5, n, K), np.concatenate(out))


def test_verlet_kernel_declines_a_run_too_spread_out_for_its_cells():
    p = np.array([[0.0, 0.0], [1e6, 1e6], [0.5, 0.0]])
    ok, _ = nl.verlet_pairs(p, 3, 1, 1.0)
    assert not ok
    ok, pairs = nl.verlet_pairs(p[[0, 2, 2]] + np.array([[0, 0], [0, 0], [0.3, 0]]), 3, 1, 1.0)
    assert ok and pairs.tolist() == [[0, 1], [0, 2], [1, 2]]


def test_radius_graph_verlet_rebuilds_inside_the_compiled_loop():
    cfg = _grid(8, seed=5, vmax=1.5, t_end=2.0)
    a, b = _both(cfg, compiled_share=0.95, record_every=0.5)
    assert LAST["rebuilds"] >= 3
    _same(a, b)


@given(seed=st.integers(0, 2**31 - 1))
def test_clearance_kernel_is_obstacle_set_clearance(seed):
    from hyswarm._loop import clearance
    from hyswarm.avoidance import ObstacleSet

    model = _model(4)
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 9.0, size=(500, 2))
    obs = model.obstacles
    assert isinstance(obs, ObstacleSet) and obs.k == 2
    assert np.array_equal(clearance(obs, p), obs.clearance(p))
    assert np.any(clearance(obs, p) < 0)  # points inside the obstacles too


def test_link_test_is_hypot_on_and_near_the_radius():
    r = 1.3
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 20000)
    # distances spread over the band where the squares alone could decide wrongly
    d = r * (1.0 + rng.uniform(-4e-12, 4e-12, ang.size))
    d[:50] = r
    dx, dy = d * np.cos(ang), d * np.sin(ang)
    r_in2, r_out2 = (r * (1 - 1e-12)) ** 2, (r * (1 + 1e-12)) ** 2
    got = np.array([nl._linked(a, b, r, r_in2, r_out2) for a, b in zip(dx, dy, strict=True)])
    np.testing.assert_array_equal(got, np.hypot(dx, dy) <= r)
    assert 0 < got.sum() < got.size


def test_recorder_grows_past_its_preallocation(monkeypatch):
    import importlib

    sim = importlib.import_module("hyswarm.simulate")
    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    ref = simulate(cfg, t_end=12.0, loop="python", check_halving=False, assess_safety=False)
    monkeypatch.setattr(sim, "RECORD_BYTES", 1)  # 64 rows preallocated, doubled as needed
    small = simulate(cfg, t_end=12.0, check_halving=False, assess_safety=False)
    assert small.t.size == ref.t.size > 1000
    _same(small, ref)


def test_zeno_dwell_holds_same_trace():
    """The chattering agent of test_simulate's sliding scenario is held (dwell regularisation):
    the compiled guard skips held agents exactly as the reference path does."""
    from tests.test_simulate import _sliding_cfg

    cfg = _sliding_cfg(0.0)
    a, b = _both(cfg, compiled_share=0.9, max_events=5000)
    assert b.run.regularised and b.switches > 50
    assert [r[0] for r in a.run.regularised] == [r[0] for r in b.run.regularised]
    for (_, ta), (_, tb) in zip(a.run.regularised, b.run.regularised, strict=True):
        assert abs(ta - tb) <= cfg.sim.event_tol
    _close(a, b, tol=cfg.sim.event_tol)
    _identical(a, b)  # and bit for bit: f* and the guards are libm on both paths


# ------------------------------------------------------------------------------ event location


def _illinois_compiled(f, a, b, fa, fb, tol, max_iter=200, bisect_after=60):
    """:func:`hyswarm.solver.illinois`'s loop for one bracket, with the compiled trial and update."""
    side, it = 0, 0
    while b - a > tol and it < max_iter:
        it += 1
        c = ns.illinois_trial(a, b, fa, fb, tol, it, bisect_after)
        a, b, fa, fb, side, _ = ns.illinois_update(a, b, fa, fb, side, c, f(c))
    return a, b, fb


@given(seed=st.integers(0, 2**31 - 1))
def test_compiled_illinois_is_solver_illinois(seed):
    from hyswarm.solver import illinois

    rng = np.random.default_rng(seed)
    k = 8
    root = rng.uniform(0.05, 0.95, size=k)
    curv = rng.normal(scale=5.0, size=k)
    steep = rng.choice([1e-6, 1.0, 1e3], size=k)

    def g(c, q):  # decreasing through the root, curved, flat or steep
        return -steep[q] * (c - root[q]) * (1.0 + curv[q] * (c - root[q]) ** 2)

    tol = 1e-9
    fa = np.array([g(0.0, q) for q in range(k)])
    fb = np.array([g(1.0, q) for q in range(k)])
    ok = (fa > 0) & (fb <= 0)
    assert ok.any()
    ref = illinois(lambda c: (np.array([g(c[q], q) for q in range(k)]), ()), np.zeros(k),
                   np.ones(k), np.where(ok, fa, 1.0), np.where(ok, fb, -1.0), tol)  # fmt: skip
    for q in np.flatnonzero(ok):
        a, b, fbq = _illinois_compiled(lambda c, q=q: g(c, q), 0.0, 1.0, fa[q], fb[q], tol)
        assert (a, b, fbq) == (ref[0][q], ref[1][q], ref[2][q])  # the same iterates, bit for bit
        assert b - a <= tol and a <= root[q] + 1e-12 and b >= root[q] - 1e-12


def test_fstar_kernel_is_reference_f_star():
    """One f*: the compiled loop's tables of several runs (with the constant-interval shortcut)
    give Reference.f_star's values bit for bit, the shortcut gives what the interpolation gives,
    the interpolation is np.interp's bit for bit, and eq. (9) is moments.moments_from_shape's
    (numpy's cos/sin there, libm's in the kernel: equal to rounding)."""
    from hyswarm._loop import pack_references

    cfgs = [load_config(ROOT / "sims" / "paper_fig4_7_certified.toml"),
            config_from_dict(_raw(3, *_swarm(3, 1), t_end=4.0))]  # fmt: skip
    fsd = pack_references([c.reference for c in cfgs])
    no_shortcut = (*fsd[:5], np.zeros_like(fsd[5]))
    assert fsd[5].min() >= 1  # every run has a constant interval to shortcut
    rng = np.random.default_rng(0)
    out = np.empty(5)
    plain = np.empty(5)
    for k, c in enumerate(cfgs):
        wp = np.asarray(c.reference._t)
        ts = np.concatenate([rng.uniform(-1.0, 70.0, 3000), wp, np.nextafter(wp, -1), [0.0, 1e9]])
        ref = np.asarray(c.reference.f_star(ts))
        for t, want in zip(ts, ref, strict=True):
            ns_ref.fstar_at(t, k, *fsd, out)
            ns_ref.fstar_at(t, k, *no_shortcut, plain)
            assert np.array_equal(out, want) and np.array_equal(plain, want), t
        s = np.stack([np.interp(ts, wp, c.reference._shape[:, q]) for q in range(5)], axis=-1)
        np.testing.assert_array_equal(c.reference.shape_at(ts), s)
        eq9 = moments.moments_from_shape(s[:, 0:2], s[:, 4], s[:, 2], s[:, 3])  # numpy's (9)
        scale = np.abs(eq9).max()  # the largest moment of the reference
        np.testing.assert_allclose(ref, eq9, rtol=0, atol=8 * np.finfo(float).eps * scale)


def _recorded_locations(cfg, **kw):
    """Inputs and results of every :func:`hyswarm.events.locate_exact` of a reference run."""
    import importlib

    sim = importlib.import_module("hyswarm.simulate")
    calls = []
    orig = sim.locate_exact

    def rec(model, hyb, t, y, h, k1, y1, changed, tol, step=None):
        out = orig(model, hyb, t, y, h, k1, y1, changed, tol, step=step)
        calls.append((model, hyb, t.copy(), y.copy(), h.copy(), y1.copy(), changed.copy(), tol, out))
        return out

    sim.locate_exact = rec
    try:
        simulate(cfg, loop="python", check_halving=False, assess_safety=False, **kw)
    finally:
        sim.locate_exact = orig
    return calls


@pytest.mark.parametrize("case", ["paper", "agents"])
def test_locate_run_is_locate_exact(case):
    if case == "paper":
        cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
        calls = _recorded_locations(cfg, t_end=16.0)
    else:
        p, v = _swarm(16, 6, box=2.0, vmax=1.0)
        cfg = config_from_dict(_raw(16, p, v, t_end=2.0, avoidance=_avoid(
            [DISC], agents=True, hyst_r=0.2, hyst_deg=10.0)))  # fmt: skip
        calls = _recorded_locations(cfg)
    assert len(calls) >= 8
    inside = 0
    for model, hyb, t, y, h, y1, changed, tol, (s_ref, y_ref) in calls:
        cl = CompiledLoop(model)
        fs = model.f_star_steps(t[None], (t + 0.5 * h)[None], (t + h)[None])
        L = hyb.graph.L
        csr = (np.asarray(L.indptr, np.int64), np.asarray(L.indices, np.int64), np.array(L.data))
        s, Y = nl.locate_run(0, model.n, t[0], h[0], tol, y, y1, fs[0, 0, 0], fs[0, 2, 0], cl.fsd,
                             model.B, cl.G, cl.D, cl.kind, model.gamma, model.alpha, *csr,
                             hyb.mode, hyb.target, changed, changed.size, cl.shell, cl.agents_obs,
                             *cl.gains, cl.ob_kind, cl.ob_circ, cl.ob_verts, cl.ob_voff)  # fmt: skip
        assert s == s_ref[0] and np.array_equal(Y, y_ref)  # the same method, bit for bit
        inside += 0.0 < s < h[0]
    assert inside >= len(calls) // 2  # most crossings are inside the step


def test_batch_with_agent_avoidance_stays_compiled_and_equals_its_solo_runs():
    """A switch in one run of a batch does not stop the others: no step of any run goes to
    the reference path, and each run is its solo run bit for bit."""
    p, v = _swarm(10, 9, box=2.0, vmax=1.0)
    cfg = config_from_dict(_raw(10, p, v, t_end=3.0, avoidance=_avoid(
        [DISC], agents=True, hyst_r=0.2, hyst_deg=10.0)))  # fmt: skip
    rng = np.random.default_rng(3)
    K = 6
    p0 = np.asarray(cfg.swarm.p0)[None] + rng.normal(scale=0.2, size=(K, cfg.n, 2))
    v0 = np.repeat(np.asarray(cfg.swarm.v0)[None], K, axis=0)
    s = Settings(check_halving=False, assess_safety=False)
    python = []
    stretch = CompiledLoop.stretch

    def counting(self, **a):
        out = stretch(self, **a)
        python.append(int(out.code == STOP_PYTHON) + int(out.to_python.sum()))
        return out

    CompiledLoop.stretch = counting
    try:
        batch = simulate_batch(cfg, p0=p0, v0=v0, settings=s)
    finally:
        CompiledLoop.stretch = stretch
    assert sum(python) == 0
    assert all(tr.switches >= 5 for tr in batch)
    # a switch buffer of 3 switches: the kernel returns before a row that would overflow it
    # (nothing committed) and is called again; the same runs
    def small(self, **a):
        self.ev_cap = 3
        return stretch(self, **a)

    CompiledLoop.stretch = small
    try:
        again = simulate_batch(cfg, p0=p0, v0=v0, settings=s)
    finally:
        CompiledLoop.stretch = stretch
    for a, b in zip(again, batch, strict=True):
        _identical(a, b)
    assert len({tr.switches for tr in batch}) > 1  # the runs switch at different steps
    for k in range(K):
        _identical(batch[k], simulate(cfg, p0=p0[k], v0=v0[k], settings=s))
    ref = simulate(cfg, p0=p0[2], v0=v0[2], settings=dataclasses.replace(s, loop="python"))
    _close(batch[2], ref, tol=cfg.sim.event_tol, nfev=False)


def test_equidistant_candidates_tie_goes_to_the_lower_id_in_any_order():
    """Two agents exactly as near: the step-end guard and event location list candidates in
    different orders, and a tie decided by the order made them disagree (a located switch at
    s = 0 that switched nothing, repeated forever: formation_pass with agents as obstacles,
    perturbed start 40).  The lower target id wins whatever the order; 2 ulps nearer wins."""
    from hyswarm.avoidance import candidates, select

    model = _model(3, obstacles=(), agents=True, hyst_r=0.0, hyst_deg=0.0)
    sh = model.shell
    for dy2, want in ((0.5, 1), (0.5 - 1e-15, 2)):
        p = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, -dy2]])
        v = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
        y = model.initial_state(p, v)
        hyb = model.initial_hybrid(y).with_selection(np.zeros(3, np.int8), np.full(3, -1))
        got = []
        for pairs in ([[0, 1], [0, 2]], [[0, 2], [0, 1]]):
            c = candidates(p, v, radius=sh.r_out, alpha=sh.alpha_s, obstacles=model.obstacles,
                           agents_as_obstacles=True, agents=np.array([0]),
                           pairs=np.array(pairs, np.int64))  # fmt: skip
            got.append(int(select(c, 3, sh, hyb.mode, hyb.target).target[0]))
        sm, stg, _ = _kernel_guard(model, y, hyb)
        assert got == [want, want] and int(stg[0]) == want and sm[0] != 0
        assert full_selection(model, y, hyb).target[0] == want
