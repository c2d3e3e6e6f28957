"""The provable no-saturation level set of Psi against a saturating state found by search
(issue 15 item 4): the set's level c is a lower bound of the exact c* = inf{Psi : |u_i| >=
accel_max}, the witness's Psi an upper bound; the gap is measured, and a witness inside the
claimed set would refute the bound."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hyswarm
from hyswarm import controller, moments
from hyswarm.deployment.checks import saturation_region, saturation_witness

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name,gap", [("sims/examples/deployment.toml", 1.35),
                                      ("sims/formation_pass.toml", 1.5)])  # fmt: skip
def test_a_state_just_outside_the_claimed_region_saturates(name, gap):
    cfg = hyswarm.load_config(ROOT / name)
    amax = 4.0
    reg = saturation_region(cfg, amax)
    w = saturation_witness(cfg, amax)
    # the witness, recomputed here: agent 0's command of law (16) reaches the limit ...
    f = moments.swarm_moments(w["p"])
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    u = controller.control_law(w["p"], w["v"], w["x"], fs, cfg.gains.B, cfg.gains.Gamma, cfg.gains.Delta)
    assert np.hypot(*u[0]) >= amax * (1 - 1e-9)
    psi = float(controller.psi(w["v"], w["x"], f, fs, cfg.gains.Gamma, cfg.gains.nu))
    assert psi == pytest.approx(w["psi"], rel=1e-9)
    # ... outside the proved set (a witness inside it would refute the bound), and close
    # (measured 1.24x and 1.42x; formation_pass was 1.97x with the Cauchy-Schwarz bound
    # alone): what is left is bounding every agent at the largest radius R with the centre
    # error free, not tied to the positions
    assert psi > reg["c"]
    assert psi / reg["c"] < gap, psi / reg["c"]


def test_the_region_is_less_conservative_than_before():
    """formation_pass at accel_max = 4 m/s^2: 0.046 m/s before (disc of radius
    sqrt((n-1) tr C)); the ellipse (q - mu)^T C^-1 (q - mu) <= n - 1 gives 0.055 m/s; the
    example 0.19 -> 0.22 m/s."""
    fp = saturation_region(hyswarm.load_config(ROOT / "sims/formation_pass.toml"), 4.0)
    ex = saturation_region(hyswarm.load_config(ROOT / "sims/examples/deployment.toml"), 4.0)
    assert fp["speed_max"] > 0.064 and ex["speed_max"] > 0.22  # joint bound: 0.055 -> 0.065


def test_the_joint_bound_is_sound_and_attained_in_its_relaxation():
    """The joint bound treats one agent's position as free on |p| <= R and w = (v,
    sqrt(1+nu) e, sqrt(n) Gamma^1/2 (f - f*)) as free on |w|^2 <= c.  Recomputed with
    controller.control_law (one agent, x = f* + e + (f - f*)) at 720 angles on the circle
    and w along each M(p)'s top singular vector: |u| never exceeds accel_max (sound), and
    comes within 1e-3 of it (the bisection's c is that relaxation's exact level); at 1.01 c
    the same states exceed it."""
    cfg = hyswarm.load_config(ROOT / "sims/formation_pass.toml")
    amax = 4.0
    reg = saturation_region(cfg, amax)
    c, R = reg["c"], reg["radius_max"]
    g = cfg.gains
    G = np.asarray(g.Gamma, dtype=float)
    gw, gq = np.linalg.eigh(G)
    Gh = (gq * np.sqrt(gw)) @ gq.T
    nu, n = float(g.nu), cfg.n
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    B, D = np.asarray(g.B)[:1], np.asarray(g.Delta)[:1]
    assert np.allclose(np.asarray(g.B), B) and np.allclose(np.asarray(g.Delta), D)
    assert np.any(D) and not np.any(D[0, 2:, :]) and not np.any(D[0, :, 2:])  # centre rows
    worst = 0.0
    for th in np.linspace(0.0, 2 * np.pi, 720, endpoint=False):
        p = R * np.array([[np.cos(th), np.sin(th)]])
        J = moments.dphi(p)[0]
        M = np.hstack([B[0] + J.T @ D[0] @ J, J.T @ G / np.sqrt(1 + nu), J.T @ Gh / np.sqrt(n)])
        w = np.linalg.svd(M)[2][0] * np.sqrt(c)
        v, e, dz = w[:2], w[2:7] / np.sqrt(1 + nu), w[7:] / np.sqrt(n)
        df = np.linalg.solve(Gh, dz)  # Gamma^1/2 (f - f*) = dz
        x = fs + e + df
        u = controller.control_law(p, v[None], x[None], fs, B, G, D)
        worst = max(worst, float(np.hypot(*u[0])))
    assert worst <= amax * (1 + 1e-9)
    assert worst >= amax * (1 - 1e-3), worst
    assert worst * np.sqrt(1.01) > amax
