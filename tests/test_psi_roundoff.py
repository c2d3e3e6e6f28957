"""The Ψ-rise round-off floor is relative to Ψ's own scale (hyswarm.trace.psi_roundoff_scale).

The scenario starts on the target formation with velocities and estimation errors of size
eps, so Ψ ~ eps² (Ψ ratio 1e-6 between eps = 1e-2 and 1e-5): a genuine rise (Γ ≠ (1+ν)I,
Δ = 0) must be seen at every scale, and round-off (Γ = (1+ν)I: Ψ non-increasing exactly) must
never be called a rise.
"""

from __future__ import annotations

import numpy as np
import pytest

from hyswarm import moments
from hyswarm.config import config_from_dict
from hyswarm.simulate import simulate
from hyswarm.trace import PSI_RTOL, trace_checks


def _cfg(eps: float, Gamma: list[float], shift: tuple[float, float] = (0.0, 0.0)):
    P = np.array([[0.0, 0.0], [1.0, 0.2], [0.1, 1.0], [1.2, 1.1]]) + np.asarray(shift)
    rng = np.random.default_rng(0)
    V = eps * rng.normal(size=(4, 2))
    f = moments.swarm_moments(P)
    r = rng.normal(size=(4, 5))
    r -= r.mean(axis=0)  # sum of the estimation errors zero, as (19) assumes
    return config_from_dict({
        "name": "eps",
        "swarm": {"n": 4, "initial": {"kind": "explicit", "positions": P.tolist(),
                                      "velocities": V.tolist()}},
        "network": {"topology": "path"},
        "estimator": {"kind": "pi", "gamma": 0.0, "w0": (f - moments.phi(P) + eps * r).tolist()},
        "gains": {"B": 0.5, "Delta": 0.0, "Gamma": Gamma, "nu": 1.0},
        "reference": {"waypoints": [{"t": 0.0, "f": f.tolist()}]},
        "sim": {"t_end": 4.0, "max_step": 0.01},
    })  # fmt: skip


@pytest.mark.parametrize("eps", [1e-2, 1e-5])
def test_a_genuine_rise_is_seen_at_every_scale(eps: float) -> None:
    """Measured: Ψ(0) = 2.6e-3 and 2.6e-9, rise 1.3e-4 and 1.3e-10 (5% of Ψ) surviving
    halving; main's absolute floor 1e-9 passed the second."""
    cfg = _cfg(eps, [6.0, 6.0, 2.0, 2.0, 2.0])
    tr = simulate(cfg)
    c = {k.id: k for k in trace_checks(tr, cfg)}["sim.psi-decrease"]
    assert tr.analysis.increase_max > 0.01 * tr.psi.max()
    assert c.status == "fail", c.detail


def test_round_off_is_not_a_rise() -> None:
    """Γ = (1+ν)I: dΨ/dt = -2 Σ v^T B v - 2(1+ν) e^T L e <= 0 exactly.  At eps = 1e-14 the
    sampled Ψ (2.6e-27) wiggles up by 5% of itself from the cancellation in f - f*: far above
    PSI_RTOL Ψ, far below PSI_RTOL times the terms' magnitude."""
    cfg = _cfg(1e-14, [2.0] * 5)
    tr = simulate(cfg)
    assert tr.analysis.increase_max > PSI_RTOL * tr.psi.max()  # a Ψ-relative floor would fail
    c = {k.id: k for k in trace_checks(tr, cfg)}["sim.psi-decrease"]
    assert c.status == "pass", c.detail



def test_a_rise_far_from_the_origin_is_not_hidden_by_the_floor() -> None:
    """Found by review: the floor is relative to the size of Ψ's terms, which grow like |p|²,
    so shifting the whole swarm by 1000 m widened it.  With eps = 1e-3 the rise (2.4e-6, 9%
    of Ψ(0) = 2.6e-5, scaling exactly as eps²: genuine) sat under a floor of 1e-9 x 5.3e3
    and passed; the real round-off of Ψ at that scale is about 1e-12."""
    cfg = _cfg(1e-3, [1.0, 1.0, 8.0, 0.5, 8.0], shift=(1000.0, 0.0))
    tr = simulate(cfg)
    assert tr.analysis.increase_max > 0.05 * tr.psi[0]
    c = {k.id: k for k in trace_checks(tr, cfg)}["sim.psi-decrease"]
    assert c.status == "fail", c.detail
