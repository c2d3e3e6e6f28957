"""The deployment simulation (hyswarm.deployment.sim) and its validate rows."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

import hyswarm
from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment
from hyswarm.deployment.checks import sim_checks
from hyswarm.deployment.sim import _Links
from hyswarm.errors import ConfigError

SMALL = """
name = "small"
[swarm]
n = 5
initial = { kind = "random", box = [-2.0, 2.0], seed = 3, min_separation = 0.4 }
[network]
topology = "cycle"
[estimator]
kind = "pi"
[gains]
B = 2.0
Gamma = 2.0
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.5, 0.0], a1 = 1.0, a2 = 0.5, theta = 0.0 }]
[sim]
t_end = 2.0
max_step = 0.01
"""

ZERO = """
[deployment]
control_period = 0.0
actuation_delay = 0.0
comm_delay = 0.0
packet_loss = 0.0
accel_max = inf
position_noise = 0.0
"""


def small(extra: str = ""):
    return config_from_dict(tomllib.loads(SMALL + extra))


def test_all_zero_section_is_the_idealised_model_bit_for_bit():
    a = hyswarm.simulate(small())
    b = hyswarm.simulate(small(ZERO))
    assert b.deployment is None and small(ZERO).deployment.trivial
    for name in ("t", "p", "v", "x", "f", "psi", "xi", "min_distance", "lambda2"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.events == b.events


def test_all_zero_section_gives_the_same_verdict():
    from hyswarm.validate import Settings, run

    s = Settings.for_mode(True, perturbations=0)
    ra = run(small(), settings=s).result
    rb = run(small(ZERO), settings=s).result
    assert ra.verdict == rb.verdict
    assert [(c.id, c.status, c.margin) for c in ra.checks] == [
        (c.id, c.status, c.margin) for c in rb.checks
    ]
    assert any(c.id == "deployment.sample_period" for c in ra.checks)


def test_nonzero_section_uses_the_deployment_engine():
    tr = hyswarm.simulate(small("[deployment]\ncontrol_period = 0.05\n"))
    assert tr.deployment is not None
    np.testing.assert_allclose(np.diff(tr.t), 0.05, rtol=1e-12)


def test_seeded_noise_and_loss_replay_exactly_and_differ_by_seed():
    sec = "[deployment]\ncontrol_period = 0.02\npacket_loss = 0.3\nposition_noise = 0.01\nseed = {}\n"
    a = hyswarm.simulate(small(sec.format(1)))
    b = hyswarm.simulate(small(sec.format(1)))
    c = hyswarm.simulate(small(sec.format(2)))
    assert np.array_equal(a.p, b.p) and np.array_equal(a.x, b.x)
    assert not np.array_equal(a.p, c.p)


def test_saturation_bounds_the_applied_acceleration():
    amax = 0.5
    tr = hyswarm.simulate(small(f"[deployment]\ncontrol_period = 0.02\naccel_max = {amax}\n"))
    acc = np.diff(tr.v, axis=0) / np.diff(tr.t)[:, None, None]
    assert np.max(np.hypot(acc[..., 0], acc[..., 1])) <= amax * (1 + 1e-9)
    free = hyswarm.simulate(small("[deployment]\ncontrol_period = 0.02\n"))
    acc_free = np.diff(free.v, axis=0) / np.diff(free.t)[:, None, None]
    assert np.max(np.hypot(acc_free[..., 0], acc_free[..., 1])) > amax  # the limit did bind


def test_actuation_delay_holds_the_vehicle_until_the_first_command():
    tr = hyswarm.simulate(small("[deployment]\ncontrol_period = 0.02\nactuation_delay = 0.1\n"))
    k = int(np.searchsorted(tr.t, 0.1 - 1e-12))
    assert np.all(tr.v[: k + 1] == 0.0)  # at rest until the first command applies
    assert np.any(tr.v[k + 2] != 0.0)


def test_links_deliver_after_the_delay_and_keep_the_last_value_when_lost():
    links = _Links(2, 5)
    links.set_edges(np.array([[0, 1]]))
    no_loss = np.zeros(2, dtype=bool)
    lag = np.full(2, 3, dtype=np.int64)
    for k in range(8):
        lost = np.ones(2, dtype=bool) if k == 5 else no_loss
        links.exchange(k, np.full((2, 5), float(k)), lost, lag)
        d, s = links.sums()
        if k < 3:
            assert np.all(d == 0)  # nothing has arrived yet
        else:
            assert np.all(d == 1) and np.all(s == k - 3), (k, s)  # sent 3 periods ago
    # period 8 would deliver period 5's message, which was lost: period 4's value is kept
    links.exchange(8, np.full((2, 5), 8.0), no_loss, lag)
    assert np.all(links.sums()[1] == 4.0)


def test_ramp_estimator_with_deployment_is_refused():
    text = SMALL.replace('kind = "pi"', 'kind = "ramp"') + "[deployment]\ncontrol_period = 0.02\n"
    with pytest.raises(ConfigError) as exc:
        config_from_dict(tomllib.loads(text))
    assert exc.value.field == "deployment"


RADIUS50 = """
name = "loss50"
[swarm]
n = 50
initial = { kind = "random", box = [-6.0, 6.0], seed = 4, min_separation = 0.5 }
[network]
topology = "radius"
radius = 4.5
[estimator]
kind = "pi"
[gains]
B = 2.0
Gamma = 2.0
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 9.0, a2 = 9.0, theta = 0.0 }]
[sim]
t_end = 8.0
max_step = 0.01
[deployment]
control_period = 0.02
packet_loss = 0.3
seed = 5
"""


def test_thirty_percent_loss_on_a_50_agent_radius_swarm_runs_to_the_end():
    cfg = config_from_dict(tomllib.loads(RADIUS50))
    tr = hyswarm.simulate(cfg, check_halving=False)
    assert tr.run.status.value == "completed"
    assert tr.t[-1] == pytest.approx(8.0)
    assert np.all(np.isfinite(tr.p)) and np.all(np.isfinite(tr.x))
    sent, lost = tr.deployment["messages_sent"], tr.deployment["messages_lost"]
    assert 0.28 < lost / sent < 0.32
    rows = {c.id: c for c in sim_checks(cfg, tr)}
    assert rows["deployment.sim.finite"].status == "pass"
    series = rows["deployment.sim.estimate-error"].data
    assert len(series["t"]) == len(series["max"]) > 100
    assert series["t"][-1] == pytest.approx(8.0)
    # loss slows consensus: the estimate error is larger than without loss
    ideal = dataclasses.replace(cfg, deployment=Deployment(control_period=0.02, seed=5))
    tr0 = hyswarm.simulate(ideal, check_halving=False)
    e0 = np.linalg.norm(tr0.x - tr0.f[:, None, :], axis=2).max(axis=1)
    e1 = np.asarray(tr.deployment["estimate_error"]["max"])
    k = len(e0) // 4
    assert np.mean(e1[k:]) > np.mean(e0[k:])
    assert math.isfinite(float(np.max(e1)))


def test_example_fails_on_settling_because_of_the_message_delay():
    """sims/examples/deployment.toml: margins pass, but delayed and lost messages break (17)'s
    mean tracking and the swarm settles off target; with an ideal radio it settles."""
    from pathlib import Path

    cfg = hyswarm.load_config(Path(__file__).resolve().parents[1] / "sims/examples/deployment.toml")
    rows = {c.id: c for c in sim_checks(cfg, hyswarm.simulate(cfg, check_halving=False))}
    assert rows["deployment.sim.settles"].status == "fail"
    assert rows["deployment.sim.estimate-error"].data["mean_drift"][-1] > 0.5
    ideal_radio = dataclasses.replace(cfg.deployment, comm_delay=(0.0, 0.0), packet_loss=0.0)
    no_delay = dataclasses.replace(cfg, deployment=ideal_radio)
    rows = {c.id: c for c in sim_checks(no_delay, hyswarm.simulate(no_delay, check_halving=False))}
    assert rows["deployment.sim.settles"].status == "pass"
    assert rows["deployment.sim.estimate-error"].data["mean_drift"][-1] < 0.05
