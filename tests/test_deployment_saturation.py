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
                                      ("sims/formation_pass.toml", 2.1)])  # fmt: skip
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
    # ... outside the proved set (a witness inside it would refute the bound), and close:
    # the remaining gap is the Cauchy-Schwarz combination of the velocity, estimate and
    # centre terms and |Dphi^T M| bounded at the largest radius R for every term at once
    assert psi > reg["c"]
    assert psi / reg["c"] < gap, psi / reg["c"]


def test_the_region_is_less_conservative_than_before():
    """formation_pass at accel_max = 4 m/s^2: 0.046 m/s before (disc of radius
    sqrt((n-1) tr C)); the ellipse (q - mu)^T C^-1 (q - mu) <= n - 1 gives 0.055 m/s; the
    example 0.19 -> 0.22 m/s."""
    fp = saturation_region(hyswarm.load_config(ROOT / "sims/formation_pass.toml"), 4.0)
    ex = saturation_region(hyswarm.load_config(ROOT / "sims/examples/deployment.toml"), 4.0)
    assert fp["speed_max"] > 0.054 and ex["speed_max"] > 0.22
