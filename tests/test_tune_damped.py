"""hyswarm tune's damped centred family: the start kick and the design that keeps it small."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hyswarm import load_config
from hyswarm.config import config_from_dict
from hyswarm.moments import dphi
from hyswarm.simulate import simulate_batch
from hyswarm.tune import START_KICK_MAX, _with, start_kick

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "sims" / "paper_fig4_7.toml"


def test_start_kick_at_the_origin_is_g_over_b_lambda2() -> None:
    """At the origin Dphi = [I2; 0]: K = g I, C = (b + d) I, so the kick is g / ((b + d) lambda2);
    a Delta on the second moments only does not damp there."""
    p0 = np.zeros((1, 2))
    assert start_kick(p0, 3.0 * np.eye(5), np.zeros((5, 5)), 2.0 * np.eye(2), 20.0) == pytest.approx(
        3.0 / (2.0 * 20.0), rel=1e-12)  # fmt: skip
    assert start_kick(p0, 3.0 * np.eye(5), 0.5 * np.eye(5), 2.0 * np.eye(2), 20.0) == pytest.approx(
        3.0 / (2.5 * 20.0), rel=1e-12)  # fmt: skip
    d2 = np.diag([0.0, 0.0, 9.0, 9.0, 9.0])
    assert start_kick(p0, 3.0 * np.eye(5), d2, 2.0 * np.eye(2), 20.0) == pytest.approx(
        3.0 / (2.0 * 20.0), rel=1e-12)  # fmt: skip


def test_start_kick_is_the_displacement_of_the_damped_mass() -> None:
    """The claim behind start_kick: x'' + C x' = -K d exp(-lambda t) from rest moves
    C^-1 K d / lambda in all.  Along the top eigenvector of C^-1 K, integrated by scipy, the
    displacement over |d| is the kick (to the integrator's tolerance); half the rate would
    double it."""
    rng = np.random.default_rng(4)
    p0 = rng.normal(size=(1, 2)) * 3.0
    A = rng.normal(size=(5, 5))
    G = A @ A.T + 0.1 * np.eye(5)
    Dl = 0.05 * G
    B = np.array([[1.5, 0.2], [0.2, 1.0]])
    lam = 20.0
    D = dphi(p0)[0]
    K = D.T @ G @ D
    C = B + D.T @ Dl @ D
    w, V = np.linalg.eig(np.linalg.solve(C, K))
    d = np.real(V[:, int(np.argmax(np.abs(w)))])

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[2:], -C @ y[2:] - K @ d * np.exp(-lam * t)])

    sol = solve_ivp(rhs, (0.0, 60.0 / float(np.linalg.eigvalsh(0.5 * (C + C.T)).min())),
                    np.zeros(4), rtol=1e-10, atol=1e-12)  # fmt: skip
    moved = float(np.linalg.norm(sol.y[:2, -1]))
    kick = start_kick(p0, G, Dl, B, lam)
    assert moved == pytest.approx(kick, rel=1e-6)
    assert start_kick(p0, G, Dl, B, lam / 2) == pytest.approx(2 * kick, rel=1e-12)


def test_damped_design_tames_the_start_of_the_paper_scenario() -> None:
    """On sims/paper_fig4_7.toml the undamped fast design (P = Gamma, Delta = 0) throws the
    swarm together in the first second (min distance below the 0.05 m safety radius, tens of
    m/s); the damped design keeps the start kick at START_KICK_MAX, stays about as fast at the
    target (linearised tau < 1.5 s), and its first second keeps agents > 0.3 m apart."""
    from hyswarm.tune import centred_design, damped_design

    cfg = load_config(PAPER)
    lam2 = 20.0  # complete graph on 20 agents: lambda2 = n
    fast = centred_design(cfg, lam2, (17.0, 17.0), weight_gamma=True)
    d = damped_design(cfg, lam2, (17.0, 17.0), start=fast)
    p0 = np.asarray(cfg.swarm.p0)
    assert start_kick(p0, fast.Gamma, np.zeros((5, 5)), fast.B * np.eye(2), lam2) > 3.0
    assert d.kick <= 1.05 * START_KICK_MAX
    assert 1.0 / d.rate < 1.5
    base = copy.deepcopy(dict(cfg.raw))
    docs = [_with(base, {"gains.Gamma": g.Gamma.tolist(), "gains.B": g.B, "gains.P": "Gamma",
                         "gains.Delta": dl})
            for g, dl in ((fast, 0.0), (d, d.Delta.tolist()))]  # fmt: skip
    trs = simulate_batch([config_from_dict(x) for x in docs], t_end=1.0, max_step=0.005,
                         progress=False)  # fmt: skip
    vmax = [float(np.linalg.norm(tr.v, axis=-1).max()) for tr in trs]
    dmin = [float(np.min(tr.min_distance)) for tr in trs]
    assert dmin[0] < 0.05 < 0.3 < dmin[1], dmin
    assert vmax[1] < 0.5 * vmax[0], vmax


def test_fix_B_keeps_the_configured_damping_in_both_centred_designs() -> None:
    """``--fix B`` (or ``gains.B``) is accepted; with keep_B the centred and damped designs
    report the configured B (4 on the paper scenario) and rate it with that B -- the same
    weights rated with the design's own free B give another rate, so the flag is not ignored."""
    from hyswarm.tune import (
        _dense_laplacian,
        _parse_fix,
        centred_design,
        centring,
        damped_design,
        final_formation,
        shape_rate,
    )

    assert _parse_fix("gains.B,Delta") == ("B", "Delta")
    cfg = load_config(PAPER)
    held = centred_design(cfg, 20.0, (17.0, 17.0), weight_gamma=True, evals=40, keep_B=True)
    free = centred_design(cfg, 20.0, (17.0, 17.0), weight_gamma=True, evals=40)
    assert held.B == 4.0 and free.B != 4.0
    p = final_formation(cfg)
    L = _dense_laplacian(cfg, p)
    assert held.rate == pytest.approx(shape_rate(p, held.Gamma, np.zeros((5, 5)),
                                                 4.0 * np.eye(2), L), rel=1e-9)  # fmt: skip
    dd = damped_design(cfg, 20.0, (17.0, 17.0), evals=40, start=held, keep_B=True)
    t = centring((17.0, 17.0))
    assert dd.B == 4.0
    assert dd.kick == pytest.approx(start_kick(np.asarray(cfg.swarm.p0), t.T @ np.diag(dd.W) @ t,
                                               t.T @ np.diag(dd.WD) @ t, 4.0 * np.eye(2), 20.0),
                                    rel=1e-9)  # fmt: skip


def test_agents_hint_says_agents_as_obstacles_is_the_users_choice() -> None:
    """A collision with agents_as_obstacles = false gets the sentence that no avoidance gain
    can separate agents that ignore each other (tune does not flip the key: not in TUNABLE);
    with the key true, or without a collision, nothing is said."""
    from hyswarm.tune import TUNABLE, agents_hint

    cfg = load_config(PAPER)
    assert cfg.avoidance is not None and cfg.avoidance.agents_as_obstacles
    assert agents_hint(cfg, ["sim.collision"]) == ""
    raw = copy.deepcopy(dict(cfg.raw))
    raw["avoidance"]["agents_as_obstacles"] = False
    off = config_from_dict(raw)
    text = agents_hint(off, ["sim.collision", "sim.chattering"])
    assert "agents_as_obstacles = false" in text and "not a gain" in text
    assert agents_hint(off, ["perturbed.batch"]) == text
    assert agents_hint(off, ["sim.clearance"]) == ""
    assert "avoidance.agents_as_obstacles" not in TUNABLE
