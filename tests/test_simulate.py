"""Tests of hyswarm.simulate: integrator accuracy and order, event location, traces, trouble."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from hyswarm import graphs, moments
from hyswarm.config import config_from_dict
from hyswarm.hybrid import TLB
from hyswarm.simulate import simulate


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
