"""Tests of hyswarm.safety: distances between samples, on each step's cubic Hermite interpolant."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from hyswarm import safety
from hyswarm.avoidance import ObstacleSet
from hyswarm.config import Obstacle, config_from_dict
from hyswarm.simulate import simulate
from hyswarm.trace import trace_checks


def _lines(t, p0, v):
    """Samples of agents moving on straight lines (Hermite reproduces them exactly)."""
    t = np.asarray(t, dtype=float)
    p = p0[None] + t[:, None, None] * v[None]
    return t, p, np.broadcast_to(v, p.shape).copy()


# --------------------------------------------------------------------------- building blocks
def test_hermite_coefficients_interpolate_positions_and_velocities():
    rng = np.random.default_rng(0)
    p0, v0, p1, v1 = rng.normal(size=(4, 7, 2))
    h = rng.uniform(0.01, 2.0, size=7)
    P = safety.hermite_coefficients(p0, v0, p1, v1, h)
    np.testing.assert_allclose(P.sum(axis=1), p1, atol=1e-12)  # s = 1
    np.testing.assert_allclose(P[:, 0], p0)
    dp1 = P[:, 1] + 2 * P[:, 2] + 3 * P[:, 3]
    np.testing.assert_allclose(P[:, 1] / h[:, None], v0, atol=1e-12)
    np.testing.assert_allclose(dp1 / h[:, None], v1, atol=1e-12)


def test_hermite_coefficients_are_the_solvers_interpolant():
    """The safety check's monomial coefficients describe the curve solver.hermite evaluates (the
    simulator's dense output): the same interpolant in two bases, equal to rounding of |p|."""
    from hyswarm.solver import hermite

    rng = np.random.default_rng(2)
    p0, v0, p1, v1 = rng.normal(size=(4, 7, 2))
    h = rng.uniform(0.01, 2.0, size=7)
    P = safety.hermite_coefficients(p0, v0, p1, v1, h)
    for s in rng.uniform(size=5):
        mono = P[:, 0] + s * (P[:, 1] + s * (P[:, 2] + s * P[:, 3]))
        np.testing.assert_allclose(mono, hermite(p0, v0, p1, v1, h, s), rtol=0, atol=1e-13)


def test_unit_minimum_matches_a_dense_search():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(300, 4, 2))
    P[:20, 3] = 0.0  # quadratic curves: lower effective degree
    P[20:40, 2:] = 0.0  # straight lines
    g = safety._squared_norm(P)
    gmin, smin = safety.unit_minimum(g)
    s = np.linspace(0.0, 1.0, 20001)
    dense = safety._eval(g, np.broadcast_to(s, (300, s.size)))
    # never below the true minimum (every value is one the polynomial takes) ...
    np.testing.assert_allclose(safety._eval(g, smin[:, None])[:, 0], gmin, rtol=1e-12, atol=1e-12)
    assert np.all(gmin <= dense.min(axis=1) + 1e-12)
    # ... and at least as good as a 2e4-point grid: the grid's error is O(1/20000^2)
    assert np.all(gmin >= dense.min(axis=1) - 1e-6 * (1 + np.abs(g).sum(axis=1)))


def test_swept_ball_holds_the_interpolant():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.05, 0.3, size=30))
    p = rng.normal(size=(30, 5, 2))
    v = 5 * rng.normal(size=(30, 5, 2))
    k, h, c, r = safety.swept_balls(t, p, v)
    s = np.linspace(0, 1, 101)
    for q in range(k.size):
        P = safety.hermite_coefficients(p[k[q]], v[k[q]], p[k[q] + 1], v[k[q] + 1], h[q])
        pts = safety._curve(P, np.broadcast_to(s, (5, s.size)))
        assert np.all(np.linalg.norm(pts - c[q][:, None], axis=-1) <= r[q][:, None] + 1e-12)


# --------------------------------------------------------------------------- between samples
def test_pair_passing_inside_one_step_is_found_with_its_time():
    # head-on at 10 m/s each, lateral offset 0.04 m; samples 0.15 s apart miss it
    t, p, v = _lines([0.0, 0.15, 0.3], np.array([[-1.0, 0.02], [1.0, -0.02]]),
                     np.array([[10.0, 0.0], [-10.0, 0.0]]))  # fmt: skip
    a = safety.pair_minimum(t, p, v, threshold=0.05)
    assert a.sampled > 0.9
    assert a.distance == pytest.approx(0.04, abs=1e-12)
    assert a.t == pytest.approx(0.1, abs=1e-12)
    assert a.step == (0.0, 0.15)
    assert a.contacts == 1 and a.first_contact_t == pytest.approx(0.1)
    # just beyond the boundary: a threshold below the true minimum counts no contact
    assert safety.pair_minimum(t, p, v, threshold=0.0399).contacts == 0


@pytest.mark.parametrize("kind", ["circle", "polygon"])
def test_obstacle_crossed_inside_one_step_is_found(kind):
    if kind == "circle":
        ob = Obstacle("circle", center=np.array([0.0, 0.0]), radius=0.1)
    else:  # a thin CCW square, 0.2 m wide
        ob = Obstacle("polygon", vertices=np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1],
                                                    [-0.1, 0.1]]))  # fmt: skip
    obs = ObstacleSet([ob])
    t, p, v = _lines([0.0, 0.15, 0.3], np.array([[-1.0, 0.0], [-1.0, 0.5]]),
                     np.array([[10.0, 0.0], [10.0, 0.0]]))  # fmt: skip
    a = safety.obstacle_minimum(t, p, v, obs, threshold=0.05)
    assert a.sampled > 0.3  # the samples see the agent 0.4 m from the obstacle at best
    assert a.distance == pytest.approx(-0.1, abs=1e-9)  # the centre is 0.1 m inside
    assert a.who == (0, 0)
    assert 0.0 < a.t < 0.15
    assert a.contacts == 1  # agent 1 passes 0.4 m from the obstacle: no contact
    assert 0.08 < a.first_contact_t < 0.1


def test_polygon_clearance_of_a_passing_curve_is_exact():
    sq = np.array([[-0.1, 0.05], [0.1, 0.05], [0.1, 0.3], [-0.1, 0.3]])
    obs = ObstacleSet([Obstacle("polygon", vertices=sq)])
    t, p, v = _lines([0.0, 0.15, 0.3], np.array([[-1.0, 0.02]]), np.array([[10.0, 0.0]]))
    a = safety.obstacle_minimum(t, p, v, obs, threshold=0.0)
    assert a.distance == pytest.approx(0.03, abs=1e-12)
    assert 0.09 - 1e-12 <= a.t <= 0.11 + 1e-12


def test_shell_entered_and_left_within_a_step_is_reported():
    obs = ObstacleSet([Obstacle("circle", center=np.array([0.0, 0.3]), radius=0.05)])
    t, p, v = _lines([0.0, 0.15, 0.3], np.array([[-1.0, 0.0]]), np.array([[10.0, 0.0]]))
    target = np.full((3, 1), -1, dtype=np.int64)
    kw = {"r_s": 0.5, "alpha_s": np.radians(60.0), "agents_as_obstacles": False}
    m = safety.shell_misses(t, p, v, target, obs, **kw)
    assert m.count == 1 and m.first[0]["target"] == "obstacle 0"
    assert 0.0 < m.first[0]["t"] < 0.15
    # a logged switch inside that step: seen, not a miss
    seen = safety.shell_misses(t, p, v, target, obs, switch_times={0: np.array([0.05])}, **kw)
    assert seen.count == 0
    # just beyond: a shell too narrow to contain the obstacle at any point of the pass
    narrow = safety.shell_misses(t, p, v, target, obs, **{**kw, "alpha_s": np.radians(5.0)})
    assert narrow.count == 0


def test_sweep_notes_name_what_the_step_is_coarse_for():
    obs = ObstacleSet([Obstacle("circle", center=np.array([0.0, 3.0]), radius=0.1)])
    t, _, v = _lines([0.0, 0.15], np.array([[0.0, 0.0]]), np.array([[10.0, 0.0]]))
    sweep, notes = safety.sweep_notes(t, v, safety_radius=0.05, r_s=20.0, obstacles=obs)
    assert sweep == pytest.approx(1.5)
    assert any("safety radius" in n for n in notes) and any("obstacle 0" in n for n in notes)
    assert not any("r_s" in n for n in notes)  # 1.5 m is small against r_s = 20 m


# --------------------------------------------------------------------------- a whole scenario
def _fast_pass_config(h: float):
    """Agents 0 and 1 pass 0.04 m apart, agent 2 crosses a 0.1 m obstacle, inside one step."""
    return config_from_dict({
        "name": "fast-pass",
        "swarm": {"n": 3, "initial": {"kind": "explicit",
                                      "positions": [[-1.0, 0.02], [1.0, -0.02], [-1.0, 3.0]],
                                      "velocities": [[10.0, 0.0], [-10.0, 0.0], [10.0, 0.0]]}},
        "network": {"topology": "complete"},
        "estimator": {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 2.0, "Delta": 0.0, "Gamma": [0.01] * 5, "nu": 1.0},
        "avoidance": {"r_s": 0.02, "alpha_s_deg": 30.0, "k_gyro": 1.0, "k_brake": 1.0,
                      "agents_as_obstacles": False, "safety_radius": 0.05,
                      "obstacles": [{"kind": "circle", "center": [0.0, 3.0], "radius": 0.1}]},
        "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 1.0], "a1": 1.0, "a2": 1.0,
                                     "theta": 0.0}]},
        "sim": {"t_end": 0.3, "max_step": h},
    })  # fmt: skip


def _phi(p):
    x, y = p[:, 0], p[:, 1]
    return np.stack([x, y, x * x, x * y, y * y], axis=1)


def _dop853_minima(cfg, t_end):
    """Law (16) + estimator (17) on the complete graph, integrated by scipy's DOP853.

    Written here from the equations, independently of hyswarm's integrator; no avoidance
    force (the agents reach the safety radius before any enters its 0.02 m shell).
    """
    n = cfg.n
    L = n * np.eye(n) - np.ones((n, n))
    B = 2.0
    G = 0.01
    fs = cfg.reference.f_star(0.0)

    def rhs(_t, y):
        p = y[: 2 * n].reshape(n, 2)
        v = y[2 * n : 4 * n].reshape(n, 2)
        w = y[4 * n :].reshape(n, 5)
        x = w + _phi(p)
        e = G * (x - fs)  # Gamma (x - f*)
        grad = np.stack([e[:, 0] + 2 * p[:, 0] * e[:, 2] + p[:, 1] * e[:, 3],
                         e[:, 1] + p[:, 0] * e[:, 3] + 2 * p[:, 1] * e[:, 4]], axis=1)  # fmt: skip
        return np.concatenate([v.ravel(), (-B * v - grad).ravel(), (-L @ x).ravel()])

    y0 = np.concatenate([np.asarray(cfg.swarm.p0).ravel(), np.asarray(cfg.swarm.v0).ravel(),
                         np.zeros(5 * n)])  # fmt: skip
    sol = scipy.integrate.solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-11,
                                    atol=1e-12, dense_output=True)  # fmt: skip
    assert sol.success
    tt = np.linspace(0.0, t_end, 30001)
    p = sol.sol(tt)[: 2 * n].reshape(n, 2, -1)
    d01 = np.linalg.norm(p[0] - p[1], axis=0)
    c2 = np.linalg.norm(p[2] - np.array([[0.0], [3.0]]), axis=0) - 0.1
    return tt, d01, c2


def test_contact_inside_a_step_fails_and_agrees_with_dop853_and_a_fine_step():
    coarse = _fast_pass_config(0.15)
    tt, d01, c2 = _dop853_minima(coarse, 0.3)
    # the independent integration: both contacts happen, near t = 0.11 s
    assert d01.min() < 0.05 and c2.min() < 0.05
    t_pair, t_obst = tt[np.argmin(d01)], tt[np.argmin(c2)]
    assert 0.0 < t_pair < 0.15 and 0.0 < t_obst < 0.15
    # hyswarm at a fine step sees both at the samples
    fine = simulate(_fast_pass_config(1e-4), check_halving=False, t_end=0.15)
    assert fine.min_distance.min() < 0.05 and fine.clearance.min() < 0.05
    # hyswarm at the coarse step: the samples miss both (main's verdict was "pass") ...
    tr = simulate(coarse, check_halving=False)
    assert tr.min_distance.min() > 0.5 and tr.clearance.min() > 0.15
    checks = {c.id: c for c in trace_checks(tr, coarse)}
    # ... the interpolant does not: fail, with the contact time inside the first step
    col, clr = checks["sim.collision"], checks["sim.clearance"]
    assert col.status == "fail" and clr.status == "fail"
    assert col.evidence == "simulation"
    assert col.data["step"] == [0.0, 0.15] and clr.data["step"] == [0.0, 0.15]
    assert col.data["t"] == pytest.approx(t_pair, abs=0.01)
    assert col.margin == pytest.approx(d01.min() - 0.05, abs=0.01)
    assert 0.0 < clr.data["first_contact_t"] < 0.15
    assert "max speed × h" in col.detail and "safety radius" in col.detail
    # agent 2 enters (and leaves) the 0.02 m shell of the obstacle inside the step, unseen
    sh = checks["sim.shell-guards"]
    assert sh.status == "inconclusive" and sh.evidence == "sampled"
    assert sh.data["first"][0]["agent"] == 2 and 0.0 < sh.data["first"][0]["t"] < 0.15
    s = tr.summary()
    assert s["min_distance"] == pytest.approx(col.data["distance"])
    assert s["min_distance_t"] == pytest.approx(col.data["t"])
    assert s["min_distance_sampled"] > 0.5


def test_a_pass_at_a_safe_distance_is_not_a_contact():
    # the same scenario with the obstacle moved away and the agents 0.2 m apart: pass
    cfg = _fast_pass_config(0.15)
    raw = cfg.raw
    raw["swarm"]["initial"]["positions"] = [[-1.0, 0.1], [1.0, -0.1], [-1.0, 3.5]]
    ok = config_from_dict(raw)
    tr = simulate(ok, check_halving=False)
    checks = {c.id: c for c in trace_checks(tr, ok)}
    assert checks["sim.collision"].status == "pass"
    assert checks["sim.clearance"].status == "pass"
    assert checks["sim.collision"].data["distance"] == pytest.approx(0.2, abs=0.02)
    assert checks["sim.shell-guards"].status == "pass"  # 0.4 m from the obstacle, r_s = 0.02 m


def test_sparse_recording_cannot_pass():
    cfg = _fast_pass_config(0.01)
    raw = cfg.raw
    raw["swarm"]["initial"]["positions"] = [[-1.0, 0.5], [1.0, -0.5], [-1.0, 3.5]]
    ok = config_from_dict(raw)
    tr = simulate(ok, check_halving=False, record_every=0.1)
    checks = {c.id: c for c in trace_checks(tr, ok)}
    assert checks["sim.collision"].status == "inconclusive"
    assert "not recorded at every step" in checks["sim.collision"].detail


# --------------------------------------------------------------------------- against brute force
def _random_run(seed, T=25, n=12):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.02, 0.2, size=T - 1))])
    v = np.cumsum(rng.normal(scale=2.0, size=(T, n, 2)), axis=0)
    p = rng.uniform(-3, 3, size=(n, 2))[None] + np.cumsum(
        np.concatenate([np.zeros((1, n, 2)), 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None, None]]),
        axis=0)  # fmt: skip
    return t, p + rng.normal(scale=0.05, size=p.shape), v


def _dense(t, p, v, q=400):
    s = np.linspace(0.0, 1.0, q + 1)
    k, h, _, _ = safety.swept_balls(t, p, v)
    P = safety.hermite_coefficients(p[k], v[k], p[k + 1], v[k + 1], h[:, None])  # (K, n, 4, 2)
    K, n = P.shape[:2]
    pts = safety._curve(P.reshape(K * n, 4, 2), np.broadcast_to(s, (K * n, s.size)))
    return pts.reshape(K, n, s.size, 2), h


@pytest.mark.parametrize("seed", range(6))
def test_pair_minimum_agrees_with_a_dense_all_pairs_search(seed):
    t, p, v = _random_run(seed)
    pts, h = _dense(t, p, v)
    d = np.linalg.norm(pts[:, :, None] - pts[:, None, :], axis=-1)
    n = p.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    brute = float(d.min())
    a = safety.pair_minimum(t, p, v, threshold=0.0)
    # never above the dense search (exact minimum), never below it by more than the grid error
    speed = np.linalg.norm(pts[:, :, 1:] - pts[:, :, :-1], axis=-1).max()
    assert a.distance <= brute + 1e-12
    assert a.distance >= brute - 2 * speed


@pytest.mark.parametrize("seed", range(6))
def test_obstacle_minimum_agrees_with_a_dense_search(seed):
    t, p, v = _random_run(seed)
    pts, _ = _dense(t, p, v)
    obs = ObstacleSet([
        Obstacle("circle", center=np.array([0.5, -0.5]), radius=0.7),
        Obstacle("polygon", vertices=np.array([[1.0, 1.0], [2.5, 1.2], [2.0, 2.5], [0.8, 2.0]])),
    ])  # fmt: skip
    brute = float(obs.clearance(pts.reshape(-1, 2)).min())
    a = safety.obstacle_minimum(t, p, v, obs, threshold=0.0)
    speed = np.linalg.norm(pts[:, :, 1:] - pts[:, :, :-1], axis=-1).max()
    assert a.distance <= brute + 1e-12
    assert a.distance >= brute - speed


@pytest.mark.parametrize("big", [1e150, 1e307])
def test_a_run_that_blew_up_is_unevaluated_not_safe(big):
    t = np.array([0.0, 0.1, 0.2])
    p = np.array([[[0, 0], [1, 0], [0, 1]], [[5, 5], [big, 3], [2, 2]],
                  [[big, -big], [1, big], [3, 3]]], dtype=float)  # fmt: skip
    obs = [Obstacle("circle", center=np.array([10.0, 10.0]), radius=1.0)]
    av = type("Av", (), {"safety_radius": 0.05, "obstacles": obs, "r_s": 1.0, "alpha_s": 1.0,
                         "agents_as_obstacles": True})()  # fmt: skip
    with np.errstate(all="ignore"):
        data = safety.assess(t, p, 10 * p, avoidance=av, max_step=0.1,
                             target=np.full((3, 3), -1, dtype=np.int64))  # fmt: skip
    assert data["pair"]["unevaluated"] > 0 and data["obstacle"]["unevaluated"] > 0
    checks = {c.id: c for c in safety.safety_checks(data)}
    assert checks["sim.collision"].status == "inconclusive"
    assert checks["sim.clearance"].status == "inconclusive"


def _numpy_balls(t, p, v):
    """swept_balls as the numpy formula it compiles (the reference)."""
    k = np.flatnonzero(np.diff(t) > 0)
    h = t[k + 1] - t[k]
    p0, p1 = p[k], p[k + 1]
    b1 = p0 + (h[:, None, None] / 3.0) * v[k]
    b2 = p1 - (h[:, None, None] / 3.0) * v[k + 1]
    ctrl = np.stack([p0, b1, b2, p1], axis=0)
    centre = 0.5 * (ctrl.min(axis=0) + ctrl.max(axis=0))
    return k, h, centre, np.max(np.linalg.norm(ctrl - centre[None], axis=-1), axis=0)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_screens_equal_the_numpy_balls_and_the_kd_tree(seed, monkeypatch):
    """The compiled swept balls are the numpy formula's bit for bit; the compiled all-pairs
    screen keeps exactly the couples of the k-d tree screen (sorted), also with a repeated
    sample time, balls that overflowed (not judgeable) and pairs whose bound is exactly at the
    threshold (kept only strictly below it)."""
    t, p, v = _random_run(seed)
    t = np.insert(t, 3, t[3])  # an event at a sample time: a zero-length step, skipped
    p = np.insert(p, 3, p[3], axis=0)
    v = np.insert(v, 3, v[3], axis=0)
    with np.errstate(all="ignore"):
        p[5, 1] = 1e200
        v[7, 2] = np.nan
    with np.errstate(all="ignore"):
        ref = _numpy_balls(t, p, v)
        got = safety.swept_balls(t, p, v)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    k, h, centre, radius = got
    # a threshold equal to one couple's bound: that couple is not kept (strict <)
    lb = (np.linalg.norm(centre[2, :, None] - centre[2, None, :], axis=-1)
          - radius[2, :, None] - radius[2, None, :])  # fmt: skip
    i0, j0 = np.argwhere(np.triu(lb > 0, 1))[0]
    d = float(lb[i0, j0])
    for thr in (0.05, 0.5, d, np.nextafter(d, np.inf)):
        fast = np.stack(safety._close_pairs(centre, radius, thr), axis=1)
        monkeypatch.setattr(safety, "PAIR_BRUTE_MAX_N", 0)
        with np.errstate(all="ignore"):
            tree = np.stack(safety._close_pairs(centre, radius, thr), axis=1)
        monkeypatch.undo()
        tree = tree[np.lexsort(tree.T[::-1])]  # the tree's couples in (step, i, j) order
        np.testing.assert_array_equal(fast, tree)
        kept = bool(np.any((fast[:, 0] == 2) & (fast[:, 1] == i0) & (fast[:, 2] == j0)))
        assert kept == (thr > d) or thr < d
    # the balls that overflowed (agent 1 in the steps from samples 4 and 5, agent 2 in those
    # from samples 6 and 7: step positions 3-4 and 5-6) are in no couple
    for steps_, agent in (((3, 4), 1), ((5, 6), 2)):
        bad = np.isin(fast[:, 0], steps_) & ((fast[:, 1] == agent) | (fast[:, 2] == agent))
        assert not bad.any()
        assert not np.all(np.isfinite(radius[list(steps_), agent]))


@pytest.mark.parametrize("case", ["random", "lattice", "line", "clustered"])
def test_min_distance_runs_cell_list_is_the_all_pairs_minimum(case):
    """Above 64 agents the sampled minimum distance comes from a compiled cell list: the
    smallest hypot over all pairs of each run (brute force here), per run of a batch, for
    scattered, lattice (many equal distances), collinear and clustered runs; a run too spread
    out for cells (one agent 10^6 m away) takes the k-d tree and gives the same minimum."""
    from hyswarm._kernels import min_distance_runs

    rng = np.random.default_rng(4)
    n, K = 150, 3
    if case == "random":
        P = rng.uniform(-20, 20, size=(K, n, 2))
    elif case == "lattice":
        P = np.round(rng.uniform(-10, 10, size=(K, n, 2)) * 2) / 2 + 0.25 * np.arange(K)[:, None, None]
    elif case == "line":
        P = np.stack([rng.uniform(0, 100, size=(K, n)), np.zeros((K, n))], axis=-1)
    else:
        P = np.concatenate([rng.normal(scale=1e-3, size=(K, 5, 2)),
                            rng.uniform(500, 900, size=(K, n - 5, 2))], axis=1)  # fmt: skip
    i, j = np.triu_indices(n, 1)
    d = P[:, j] - P[:, i]
    brute = np.hypot(d[..., 0], d[..., 1]).min(axis=1)
    np.testing.assert_array_equal(min_distance_runs(P.reshape(-1, 2), n, K), brute)
    far = P.copy()
    far[0, 0] = [1e6, 1e6]
    d = far[:, j] - far[:, i]
    np.testing.assert_array_equal(min_distance_runs(far.reshape(-1, 2), n, K),
                                  np.hypot(d[..., 0], d[..., 1]).min(axis=1))  # fmt: skip
