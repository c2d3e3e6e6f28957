"""Tests of hyswarm.avoidance: geometry, shell membership, turning side, S and D."""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm.avoidance import (
    J,
    ObstacleSet,
    Shell,
    approach_angle,
    avoidance_acceleration,
    brake_matrix,
    candidates,
    consistency,
    gyro_matrix,
    select,
)
from hyswarm.config import Obstacle
from hyswarm.hybrid import TLB, TRB, N

CIRCLE = Obstacle("circle", center=np.array([3.0, 0.0]), radius=1.0)
SQUARE = Obstacle("polygon", vertices=np.array([[2.0, -1.0], [4.0, -1.0], [4.0, 1.0], [2.0, 1.0]]))


def _boundary_samples(ob: Obstacle, m: int = 20000) -> np.ndarray:
    if ob.kind == "circle":
        th = np.linspace(0, 2 * np.pi, m, endpoint=False)
        return ob.center + ob.radius * np.stack([np.cos(th), np.sin(th)], 1)
    v = ob.vertices
    e = np.roll(v, -1, axis=0) - v
    s = np.linspace(0, 1, m // len(v), endpoint=False)
    return np.concatenate([v[k] + s[:, None] * e[k] for k in range(len(v))])


@pytest.mark.parametrize("ob", [CIRCLE, SQUARE], ids=["circle", "polygon"])
def test_nearest_point_matches_dense_boundary_sampling(ob):
    rng = np.random.default_rng(0)
    p = rng.uniform(-2, 8, size=(200, 2))
    q, d = ObstacleSet([ob]).nearest(p, 0)
    bnd = _boundary_samples(ob)
    dist = np.linalg.norm(p[:, None, :] - bnd[None], axis=-1).min(axis=1)
    inside = ob.contains(p)
    # sampling resolution: boundary length / 20000 < 1e-3
    np.testing.assert_allclose(np.abs(d), dist, atol=1e-3)
    assert np.all((d < 0) == inside)
    np.testing.assert_allclose(np.linalg.norm(q - p, axis=1), np.abs(d), atol=1e-12)


@pytest.mark.parametrize("ob", [CIRCLE, SQUARE], ids=["circle", "polygon"])
def test_ray_entry_matches_marching(ob):
    rng = np.random.default_rng(1)
    p = rng.uniform(-3, 0.5, size=(300, 2))
    th = rng.uniform(-np.pi, np.pi, 300)
    u = np.stack([np.cos(th), np.sin(th)], 1)
    s = ObstacleSet([ob]).ray_entry(p, u, 0)
    grid = np.linspace(0, 12, 60001)
    for i in range(0, 300, 15):
        hit = ob.contains(p[i] + grid[:, None] * u[i])
        if hit.any():
            assert s[i] == pytest.approx(grid[np.argmax(hit)], abs=3e-4)
        else:
            assert s[i] == np.inf


def test_approach_angle_sign_convention():
    v = np.array([[1.0, 0.0]] * 3)
    r = np.array([[1.0, 1.0], [1.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(approach_angle(v, r), [np.pi / 4, -np.pi / 4, 0.0])


SHELL = Shell(r_s=2.0, alpha_s=np.radians(45))


def _sel(p, v, obstacles=(CIRCLE,), shell=SHELL, held=None, agents=False, target=None):
    c = candidates(np.asarray(p, float), np.asarray(v, float), radius=shell.r_out,
                   alpha=shell.alpha_s, obstacles=ObstacleSet(obstacles),
                   agents_as_obstacles=agents, alpha_held=shell.alpha_out,
                   held_target=target)  # fmt: skip
    return select(c, len(p), shell, held, target)


def test_modes_side_head_on_and_standing_agent():
    p = [[0.5, 0.3], [0.5, -0.3], [0.5, 0.0], [0.5, 0.0], [-5.0, 0.0], [0.5, 0.0]]
    v = [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]
    sel = _sel(p, v)
    # obstacle ahead-right of agent 0 (it sits above the axis) -> turn left; agent 1 mirror
    assert sel.mode[0] == TLB and sel.beta[0] < 0
    assert sel.mode[1] == TRB and sel.beta[1] > 0
    assert sel.mode[2] == TLB and sel.beta[2] == 0.0  # head-on: TLB by convention
    assert sel.mode[3] == N  # standing agent: the shell has no direction
    assert sel.mode[4] == N  # too far
    assert sel.mode[5] == N  # moving away
    assert np.all(sel.G[:3] < 0) and np.all(sel.G[3:] > 0)


def test_grazing_approach_reacts_to_nearest_point_inside_the_shell():
    """The nearest obstacle point is 80 deg off the velocity, but the obstacle is in the shell."""
    p = [[3.0 - 1.2 * np.cos(np.radians(80)), 1.2 * np.sin(np.radians(80))]]
    # velocity pointing 60 deg below the direction of travel along +x, towards the circle's side
    v = [[np.cos(np.radians(-60)), np.sin(np.radians(-60))]]
    sel = _sel(p, v)
    assert sel.mode[0] != N
    assert 0.0 < sel.d[0] < 2.0
    assert abs(sel.beta[0]) <= np.radians(45) + 1e-12


def test_nearest_candidate_wins_among_agents_and_obstacles():
    p = [[0.5, 0.0], [1.2, 0.4], [10.0, 10.0]]
    v = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    sel = _sel(p, v, agents=True)
    assert sel.target[0] == 1  # agent 1 at 0.81 is nearer than the circle at 1.5
    assert sel.mode[0] == TRB  # agent 1 is on the left


def test_candidates_via_tree_match_all_pairs():
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 10, size=(300, 2))
    v = rng.normal(size=(300, 2))
    sel = _sel(p, v, obstacles=(), agents=True)
    # brute force
    r = p[None, :, :] - p[:, None, :]
    d = np.linalg.norm(r, axis=-1)
    beta = approach_angle(np.broadcast_to(v[:, None, :], r.shape), r)
    ins = (d < SHELL.r_s) & (np.abs(beta) < SHELL.alpha_s) & ~np.eye(300, dtype=bool)
    dd = np.where(ins, d, np.inf)
    has = ins.any(axis=1)
    assert np.array_equal(sel.mode != N, has)
    np.testing.assert_array_equal(sel.target[has], np.argmin(dd[has], axis=1))


def test_hysteresis_band_keeps_mode_and_consistency_margin_sign():
    shell = Shell(r_s=2.0, alpha_s=np.radians(45), band_r=0.25, band_alpha=np.radians(10))
    # agent 1 is 50 deg right of agent 0's velocity, at 2.2 > r_s: outside the nominal shell,
    # inside the enlarged one (55 deg, 2.5)
    ang = np.radians(-50)
    p = np.array([[0.0, 0.0], [2.2 * np.cos(ang), 2.2 * np.sin(ang)]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    held_n = np.array([N, N], np.int8)
    held_l = np.array([TLB, N], np.int8)
    held_r = np.array([TRB, N], np.int8)
    tgt = np.array([1, -1])
    none = np.array([-1, -1])
    sel_n = _sel(p, v, obstacles=(), shell=shell, held=held_n, agents=True, target=none)
    assert sel_n.mode[0] == N
    ok, margin = consistency(sel_n, held_n, shell)
    assert ok[0] and margin[0] > 0
    sel = _sel(p, v, obstacles=(), shell=shell, held=held_l, agents=True, target=tgt)
    assert sel.mode[0] == TLB and sel.target[0] == 1
    ok, margin = consistency(sel, held_l, shell)
    assert ok[0] and margin[0] > 0
    # hysteresis is per target: an avoiding agent whose held target is elsewhere does not
    # pick up agent 1 through the enlarged shell
    sel = _sel(p, v, obstacles=(), shell=shell, held=held_l, agents=True, target=none)
    assert sel.mode[0] == N
    # a TRB agent keeps TRB while the point is less than the band to its right (-50 deg is not)
    sel = _sel(p, v, obstacles=(), shell=shell, held=held_r, agents=True, target=tgt)
    assert sel.mode[0] == TLB
    ok, margin = consistency(sel, held_r, shell)
    assert not ok[0] and margin[0] < 0
    p[1] = [2.2 * np.cos(np.radians(-5)), 2.2 * np.sin(np.radians(-5))]
    sel = _sel(p, v, obstacles=(), shell=shell, held=held_r, agents=True, target=tgt)
    assert sel.mode[0] == TRB


def test_S_is_skew_and_D_is_spd_and_unbounded():
    d = np.array([2.0, 0.5, 1e-3])
    S = gyro_matrix(d, np.array([1.0, -1.0, 1.0]), 3.0)
    D = brake_matrix(d, 0.7)
    np.testing.assert_array_equal(S + np.swapaxes(S, -1, -2), 0.0)
    assert np.all(np.linalg.eigvalsh(D) > 0)
    np.testing.assert_allclose(D[:, 0, 0], 0.7 / d)
    np.testing.assert_allclose(S[0], 1.5 * J)


def test_avoidance_acceleration_turns_away_and_only_brakes():
    rng = np.random.default_rng(3)
    n = 50
    p = rng.uniform(-1, 1, size=(n, 2))
    v = rng.normal(size=(n, 2))
    obs = ObstacleSet([CIRCLE])
    mode = rng.choice([TLB, TRB], size=n).astype(np.int8)
    target = np.full(n, n, dtype=np.int64)  # every agent reacts to the circle
    a = avoidance_acceleration(p, v, mode, target, obs, k_gyro=2.0, k_brake=0.5)
    _, d = obs.nearest(p, 0)
    power = np.einsum("ni,ni->n", a, v)
    # S does no work: the power is exactly the braking power -(k_b/d)|v|^2 <= 0
    np.testing.assert_allclose(power, -(0.5 / d) * np.sum(v * v, axis=1), rtol=1e-12)
    assert np.all(power <= 0)
    # turning: the transverse component has the sign of the mode (left = +J v)
    turn = np.einsum("ni,ni->n", a, v @ J.T)
    assert np.all(np.sign(turn) == np.where(mode == TLB, 1, -1))
    # N agents feel nothing
    none = avoidance_acceleration(p, v, mode, np.full(n, -1), obs, k_gyro=2.0, k_brake=0.5)
    np.testing.assert_array_equal(none, 0.0)
