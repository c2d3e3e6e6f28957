"""The deployment simulation (hyswarm.deployment.sim) and its validate rows."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

import hyswarm
from hyswarm import moments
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


# ----------------------------------------------------------------------------- on the engine


def test_link_graph_gives_the_engine_one_received_value_per_link():
    """The estimator derivative of the engine's rhs with the link graph and ``seen`` equals
    (17) written out per link: w_i' = -gamma w_i - d_i x_i + sum_{l -> i} x^_l."""
    from hyswarm.deployment.sim import link_graph
    from hyswarm.model import ClosedLoop, Hybrid

    cfg = small()
    model = ClosedLoop.from_configs([cfg])
    rng = np.random.default_rng(0)
    y = model.initial_state(np.asarray(cfg.swarm.p0), rng.normal(size=(5, 2)))
    y[:, 4:9] += rng.normal(size=(5, 5))
    links = _Links(5, 3)
    links.set_edges(np.asarray(cfg.network.edges))
    m = links.keys.size
    held = rng.normal(size=(m, 5))
    have = rng.random(m) < 0.6  # some links have delivered nothing
    acc = rng.normal(size=(5, 2))
    x = model.estimates(y)
    d = np.bincount(links.recv[have], minlength=5)
    s = np.zeros((5, 5))
    np.add.at(s, links.recv[have], held[have])
    own = rng.normal(size=(5, 5))  # the values broadcast at the sample (digital agent)
    for own_held, mine in ((False, x), (True, own)):
        g = link_graph(5, links.recv, have, own_held=own_held)
        seen = np.concatenate([np.zeros((5, 5)), held] + ([own] if own_held else []))
        hyb = Hybrid(np.zeros(5, np.int8), np.full(5, -1), g, accel_hold=acc, seen=seen)
        out = model.rhs(0.0, y, hyb)
        np.testing.assert_allclose(out[:, 4:9], -d[:, None] * mine + s, rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(out[:, 2:4], acc)  # the held acceleration
        np.testing.assert_array_equal(out[:, 0:2], y[:, 2:4])


def test_digital_estimator_keeps_the_sum_of_w_with_an_ideal_radio():
    """control_period > 0, no delay or loss: every agent integrates with the same exchanged
    values, its own included, so (17)'s sum of w stays at its start (w0 = 0) to round-off;
    with a delay it drifts (deployment.audit.mean_tracking)."""
    tr = hyswarm.simulate(small("[deployment]\ncontrol_period = 0.05\n"), check_halving=False)
    w_sum = (tr.x - moments.phi(tr.p)).sum(axis=1)
    lat = hyswarm.simulate(small("[deployment]\ncontrol_period = 0.05\ncomm_delay = 0.1\n"),
                           check_halving=False)  # fmt: skip
    w_lat = (lat.x - moments.phi(lat.p)).sum(axis=1)
    assert np.max(np.abs(w_lat)) > 1e-2
    scale = float(np.max(np.abs(moments.phi(tr.p))))  # the size of the moments summed
    assert np.max(np.abs(w_sum)) < 1e-11 * scale


def test_a_fast_clean_radio_approaches_the_idealised_engine_run():
    """No delay, loss or noise and a short period: the deployed loop tends to the idealised
    one (error O(T)); ten times the period, roughly ten times the error."""
    ideal = hyswarm.simulate(small(), check_halving=False)
    errs = []
    for T in (0.001, 0.01):
        tr = hyswarm.simulate(small(f"[deployment]\ncontrol_period = {T}\n"), check_halving=False)
        k = np.searchsorted(ideal.t, tr.t[-1] - 1e-12)
        errs.append(float(np.max(np.abs(tr.p[-1] - ideal.p[k]))))
    assert errs[0] < 1e-3 and 4 < errs[1] / errs[0] < 25, errs


def test_one_engine_step_per_held_span_is_exact():
    """With the command and the exchanged values held and gamma = 0 the right-hand side is a
    cubic in time: one RK4 step per span equals the same loop in 50 substeps to round-off."""
    from hyswarm.deployment import sim as dsim

    cfg = small("[deployment]\ncontrol_period = 0.05\nactuation_delay = 0.013\n")
    one = hyswarm.simulate(cfg, check_halving=False)
    fine = dsim.simulate_deployment(dataclasses.replace(cfg, estimator=dataclasses.replace(
        cfg.estimator, gamma=1e-300)), max_step=0.001)  # gamma > 0 forces substeps; 1e-300 is 0
    scale = float(np.max(np.abs(one.p)))
    assert np.max(np.abs(one.p - fine.p)) < 1e-11 * scale
    assert np.max(np.abs(one.x - fine.x)) < 1e-11 * float(np.max(np.abs(one.x)))


def test_collision_between_samples_is_a_collision():
    """Found by review: two agents crossing at 20 m/s relative, 3 cm apart at closest approach
    (t = 0.0125 s, inside the step [0.01, 0.015] s), every sample at least 5.8 cm apart: the
    sampled minimum passed against the 5 cm safety radius.  Now the row is sim.collision's
    (distance between samples included)."""

    def cfg(off):
        P = np.array([[-0.125, 0.0], [0.125, 0.03 + off], [-3.0, 3.0], [3.0, -3.0]])
        V = np.zeros((4, 2))
        V[0], V[1] = [10.0, 0.0], [-10.0, 0.0]
        f = moments.swarm_moments(P)
        return config_from_dict({
            "name": "cross",
            "swarm": {"n": 4, "initial": {"kind": "explicit", "positions": P.tolist(),
                                          "velocities": V.tolist()}},
            "network": {"topology": "complete"},
            "estimator": {"kind": "pi", "gamma": 0.0, "w0": (f - moments.phi(P)).tolist()},
            "gains": {"B": 0.1, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
            "reference": {"waypoints": [{"t": 0.0, "f": f.tolist()}]},
            "avoidance": {"r_s": 0.01, "alpha_s_deg": 10.0, "k_gyro": 1e-9, "k_brake": 1e-9,
                          "safety_radius": 0.05, "obstacles": []},
            "sim": {"t_end": 0.1, "max_step": 0.005},
            "deployment": {"accel_max": 1e5},
        })  # fmt: skip

    c = cfg(0.0)
    tr = hyswarm.simulate(c, check_halving=False)
    assert float(np.min(tr.min_distance)) > 0.055  # every sample is clear of the radius
    row = {k.id: k for k in sim_checks(c, tr)}["deployment.sim.collision"]
    assert row.status == "fail" and row.margin == pytest.approx(0.03 - 0.05, abs=2e-3)
    assert {k.id: k for k in sim_checks(c, tr)}["deployment.sim.clearance"].status == "pass"
    far = cfg(1.0)  # the boundary: the same crossing 1 m apart passes
    assert {k.id: k for k in sim_checks(far, hyswarm.simulate(far, check_halving=False))}[
        "deployment.sim.collision"].status == "pass"
