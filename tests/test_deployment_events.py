"""Issue 15, deployed runs: located shell switches with continuous control, saturation inside
the right-hand side, and deployed batches (each run its solo run, bit for bit)."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import scipy.integrate
import scipy.optimize

import hyswarm
from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment, parse_deployment
from hyswarm.deployment.sim import simulate_deployment, simulate_deployment_batch
from hyswarm.errors import ConfigError
from tests.test_simulate import _linear_solution, _shell_entry_cfg


def _deployed(cfg, **dep):
    return dataclasses.replace(cfg, deployment=parse_deployment(dep, t_end=cfg.sim.t_end,
                                                                max_step=cfg.sim.max_step))  # fmt: skip


def _t_exact(cfg):
    # agent 0 stays on the x axis and enters the shell when |p - c| - r = r_s, i.e. x = -3.5
    return scipy.optimize.brentq(lambda t: _linear_solution(cfg, t)[0][0, 0] + 3.5, 0.1, 2.4,
                                 xtol=1e-14)  # fmt: skip


def test_saturation_that_never_binds_is_the_idealised_loop_with_located_switches():
    """accel_max = 1e5 with continuous control: the saturation is part of the right-hand side
    and never active, so the run is the idealised loop, and its shell entry is located as
    the idealised engine locates it (2e-9 of the exact time; event_tol 1e-9).  Before, the
    command was held over max_step and the switch happened at a sample (0.01 s grid)."""
    base = _shell_entry_cfg()
    t_ex = _t_exact(base)
    tr = hyswarm.simulate(_deployed(base, accel_max=1e5), check_halving=False)
    assert tr.run.event_location == "exact"
    ev = [e for e in tr.events if e.agent == 0]
    assert ev and ev[0].cause == "enter-shell"
    assert abs(ev[0].t - t_ex) < 2e-9, (ev[0].t, t_ex)
    assert abs(ev[0].t / 0.01 - round(ev[0].t / 0.01)) > 1e-3  # not on the sample grid
    # the trace has a sample at the switch, on the shell boundary
    k = int(np.argmin(np.abs(tr.t - ev[0].t)))
    assert tr.t[k] == ev[0].t and abs(tr.p[k, 0, 0] + 3.5) < 1e-8


@pytest.mark.parametrize("dep", [{"comm_delay": 0.015}, {"packet_loss": 0.3, "seed": 3},
                                 {"comm_delay": [0.0, 0.03], "packet_loss": 0.2}])  # fmt: skip
def test_continuous_control_with_a_real_radio_locates_the_shell_entry(dep):
    """Delayed or lost messages change the trajectory (no exact solution), but agent 0 still
    moves on the x axis, so its entry is where x = -3.5: the recorded state at the switch is
    there to the event tolerance (speed ~2 m/s, tol 1e-9 s), not up to a step away."""
    tr = hyswarm.simulate(_deployed(_shell_entry_cfg(), **dep), check_halving=False)
    ev = [e for e in tr.events if e.agent == 0 and e.cause == "enter-shell"]
    assert ev
    k = int(np.flatnonzero(tr.t == ev[0].t)[0])
    assert np.max(np.abs(tr.p[: k + 1, 0, 1])) < 1e-12  # on the axis
    assert abs(tr.p[k, 0, 0] + 3.5) < 1e-8, tr.p[k, 0, 0]
    assert abs(ev[0].t / 0.01 - round(ev[0].t / 0.01)) > 1e-3


def test_sampled_control_still_switches_at_its_samples():
    """A digital controller sees the shells at its samples only: the boundary just beyond
    the located case, where a sample time is the right answer."""
    tr = hyswarm.simulate(_deployed(_shell_entry_cfg(), control_period=0.02), check_halving=False)
    ev = [e for e in tr.events if e.agent == 0]
    assert ev and abs(ev[0].t / 0.02 - round(ev[0].t / 0.02)) < 1e-9
    assert tr.run.event_location == "sampled"


def test_saturation_is_applied_continuously_with_continuous_control():
    """Only accel_max set: the applied acceleration is the saturated law at every instant
    (not a command held over max_step).  Against an independent fine integration of the
    saturated loop (scipy's DOP853 on the same right-hand side written out here)."""
    base = _shell_entry_cfg()
    cfg = dataclasses.replace(_deployed(base, accel_max=0.6),
                              avoidance=None)  # fmt: skip
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, t_end=1.0))
    tr = hyswarm.simulate(cfg, check_halving=False)
    n = cfg.n
    B = float(np.asarray(cfg.gains.B)[0, 0, 0])
    G = np.asarray(cfg.gains.Gamma)[:2, :2]
    fs = np.asarray(cfg.reference.f_star(0.0))[:2]

    def rhs(_t, s):
        p, v, w = s[: 2 * n].reshape(n, 2), s[2 * n : 4 * n].reshape(n, 2), s[4 * n :].reshape(n, 2)
        x = w + p  # first moments of (17): x_i = w_i + p_i (Gamma acts on them only)
        u = -B * v - (x - fs) @ G.T
        un = np.hypot(u[:, 0], u[:, 1])
        u = u * np.minimum(1.0, 0.6 / un)[:, None]
        lap = n * x - x.sum(axis=0)  # complete graph
        return np.concatenate([v.ravel(), u.ravel(), (-lap).ravel()])

    w0 = np.asarray(cfg.estimator.w0)[:, :2]
    s0 = np.concatenate([np.asarray(cfg.swarm.p0).ravel(), np.asarray(cfg.swarm.v0).ravel(), w0.ravel()])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, 1.0), s0, method="DOP853", rtol=1e-12, atol=1e-12,
                                    dense_output=True)  # fmt: skip
    ref = sol.sol(tr.t)[: 2 * n].T.reshape(-1, n, 2)
    err = float(np.max(np.abs(tr.p - ref)))
    acc = np.diff(tr.v, axis=0) / np.diff(tr.t)[:, None, None]
    assert np.max(np.hypot(acc[..., 0], acc[..., 1])) <= 0.6 * (1 + 1e-9)
    assert np.max(np.hypot(acc[..., 0], acc[..., 1])) > 0.59  # the limit binds
    # the held command (the old loop) is off by O(h): a control_period of max_step shows it
    held = hyswarm.simulate(dataclasses.replace(cfg, deployment=Deployment(control_period=0.01,
                                                                           accel_max=0.6)),
                            check_halving=False)  # fmt: skip
    err_held = float(np.max(np.abs(held.p - ref)))
    assert err < err_held / 10, (err, err_held)
    # and it converges: the saturation's kink inside a step costs RK4 its order there, but
    # halving the step still shrinks the error (the held command's would stay O(T))
    half = hyswarm.simulate(cfg, max_step=0.005, check_halving=False)
    err_half = float(np.max(np.abs(half.p - sol.sol(half.t)[: 2 * n].T.reshape(-1, n, 2))))
    assert err_half < err / 3, (err_half, err)


# ----------------------------------------------------------------------------- actuation delay


def _end_error(a, b):
    return float(max(np.max(np.abs(a.p[-1] - b.p[-1])), np.max(np.abs(a.v[-1] - b.v[-1]))))


def test_actuation_delay_with_continuous_control_converges_to_a_tiny_step_reference():
    """Continuous control with an actuation delay of 0.05 s: the applied acceleration is the
    command of 0.05 s ago read from the dense-output history (Hermite), the shell switches
    are located, and the applied avoidance starts exactly tau later (a breakpoint).  Against
    the same run at max_step / 8: positions (scale 6 m) and velocities within 1e-6 at the
    end (1.3 s, after both switches), the switch times within 1e-8 s, fourth order (halving the step
    shrinks the error by > 8; measured 17).  The held command (the old loop: the command
    sampled every max_step and held; here a digital controller at that period) is 0.1 m
    off: the boundary this test separates."""
    base = _shell_entry_cfg()
    base = dataclasses.replace(base, sim=dataclasses.replace(base.sim, t_end=1.3))
    cfg = _deployed(base, actuation_delay=0.05)
    h = base.sim.max_step
    runs = {f: hyswarm.simulate(cfg, max_step=h / f, check_halving=False) for f in (1, 2, 8)}
    ref = runs[8]
    assert all(tr.run.event_location == "exact" for tr in runs.values())
    ev = [(e.agent, e.cause) for e in ref.events]
    assert ev == [(0, "enter-shell"), (0, "leave-shell")]
    for tr in (runs[1], runs[2]):
        assert [(e.agent, e.cause) for e in tr.events] == ev
        assert max(abs(a.t - b.t) for a, b in zip(tr.events, ref.events, strict=True)) < 1e-8
    assert abs(ref.events[0].t / h - round(ref.events[0].t / h)) > 1e-3  # located, off the grid
    e1, e2 = _end_error(runs[1], ref), _end_error(runs[2], ref)
    assert e1 < 1e-6 and e2 < e1 / 8, (e1, e2)
    held = hyswarm.simulate(_deployed(base, actuation_delay=0.05, control_period=h),
                            check_halving=False)  # fmt: skip
    assert _end_error(held, ref) > 1e-2


def test_actuation_delay_below_max_step_takes_steps_of_the_delay():
    """A delay shorter than max_step: the history must hold every stage time minus tau, so the
    steps shrink to tau; the run still matches its reference (tau = 0.004 s, max_step 0.01)."""
    base = _shell_entry_cfg()
    cfg = dataclasses.replace(_deployed(base, actuation_delay=0.004),
                              sim=dataclasses.replace(base.sim, t_end=1.2))  # fmt: skip
    a = hyswarm.simulate(cfg, check_halving=False)
    b = hyswarm.simulate(cfg, max_step=0.002, check_halving=False)
    assert [e.cause for e in a.events] == [e.cause for e in b.events] == ["enter-shell",
                                                                          "leave-shell"]
    assert abs(a.events[0].t - b.events[0].t) < 1e-8 and _end_error(a, b) < 1e-6


@pytest.mark.parametrize("delay", [0.0, 0.05])
def test_position_noise_with_continuous_control_does_not_depend_on_max_step(delay):
    """position_noise = 0.01 m with continuous control: the position error is redrawn every
    deployment.sensing_period (0.01 s by default) and held, whatever max_step; so max_step
    0.01 and 0.005 give the same run up to integration error (the noise makes agent 0's
    head-on turning side flip at several measurements: 5-7 switches, the same ones).  Just
    beyond: an error redrawn every max_step (sensing_period = max_step, the old model) changes
    the run by far more than that when max_step changes."""
    base = _shell_entry_cfg()

    def run(h, **extra):
        cfg = _deployed(base, position_noise=0.01, seed=1, actuation_delay=delay, **extra)
        return hyswarm.simulate(cfg, max_step=h, check_halving=False)

    a, b = run(0.01), run(0.005)
    assert len(a.events) >= 3 and [(e.agent, e.cause, e.to_mode) for e in a.events] == [
        (e.agent, e.cause, e.to_mode) for e in b.events]
    assert max(abs(x.t - y.t) for x, y in zip(a.events, b.events, strict=True)) < 1e-6
    assert _end_error(a, b) < 1e-5
    c, d = run(0.01, sensing_period=0.01), run(0.005, sensing_period=0.005)
    assert _end_error(c, a) == 0.0  # the default is 0.01 s
    assert _end_error(c, d) > 1e-3


@pytest.mark.parametrize("dep", [{"comm_delay": 0.015},
                                 {"comm_delay": [0.0, 0.03], "packet_loss": 0.2, "seed": 2}])
def test_the_radio_with_continuous_control_does_not_depend_on_max_step(dep):
    """Continuous control with a real radio: messages are sent (and received values take
    effect) at the sensing instants, every deployment.sensing_period (0.01 s), and a delay d
    acts as ceil(d / sensing_period) of them, whatever max_step; the engine's steps (at most
    max_step) end at those instants.  So max_step 0.01 and 0.005 give the same run to
    integration error (measured 8e-8 and 7.6e-8 m, m/s; before, messages went every max_step
    and the same pair differed by 0.028 and 0.030), with the same message count.  Just beyond:
    a radio at the step's rate (sensing_period = max_step, the old model) changes the run by
    far more when max_step changes."""
    base = _shell_entry_cfg()

    def run(h, **extra):
        return hyswarm.simulate(_deployed(base, **dep, **extra), max_step=h, check_halving=False)

    a, b = run(0.01), run(0.005)
    assert [(e.agent, e.cause, e.to_mode) for e in a.events] == [
        (e.agent, e.cause, e.to_mode) for e in b.events] and a.events
    assert max(abs(x.t - y.t) for x, y in zip(a.events, b.events, strict=True)) < 1e-6
    assert a.deployment["messages_sent"] == b.deployment["messages_sent"] > 0
    assert a.deployment["messages_lost"] == b.deployment["messages_lost"]
    assert b.deployment["radio_period"] == 0.01 and b.run.max_step == 0.005
    assert _end_error(a, b) < 1e-6
    c, d = run(0.01, sensing_period=0.01), run(0.005, sensing_period=0.005)
    assert _end_error(c, a) == 0.0  # the default is 0.01 s
    assert _end_error(c, d) > 1e-3
    # a max_step that does not divide the sensing period: steps of 0.01/3 s end at its instants
    e = run(0.004)
    assert e.run.max_step == pytest.approx(0.01 / 3) and _end_error(a, e) < 1e-6


def test_sensing_period_is_validated():
    for bad in (0.0, -0.01, "fast", float("nan")):
        with pytest.raises(ConfigError, match="deployment.sensing_period"):
            parse_deployment({"position_noise": 0.01, "sensing_period": bad}, t_end=1.0)
    with pytest.raises(ConfigError, match="deployment.sensing_period"):
        parse_deployment({"position_noise": 0.01, "sensing_period": 1e-6}, t_end=1.0)
    assert parse_deployment({"sensing_period": 0.02}, t_end=1.0).trivial  # no noise: no effect
    # the radio's rate too: 1e6 exchanges over 1 s are refused, naming the field; 1e5 are not
    for radio in ({"packet_loss": 0.1}, {"comm_delay": 0.02}):
        with pytest.raises(ConfigError, match="deployment.sensing_period"):
            parse_deployment({**radio, "sensing_period": 1e-6}, t_end=1.0)
        assert parse_deployment({**radio, "sensing_period": 1e-5}, t_end=1.0).sensing_period
    assert parse_deployment({"packet_loss": 0.1, "control_period": 0.01, "sensing_period": 1e-6},
                            t_end=1.0).control_period  # sampled: no effect
    with pytest.raises(ConfigError, match="deployment.actuation_delay"):
        parse_deployment({"actuation_delay": 1e-6}, t_end=1.0, max_step=0.01)


# ----------------------------------------------------------------------------- batches

BATCH = """
name = "b"
[swarm]
n = 6
initial = { kind = "random", box = [-3.0, 3.0], seed = 3, min_separation = 0.4 }
[network]
topology = "radius"
radius = 3.5
[estimator]
kind = "pi"
[gains]
B = 2.0
Gamma = 2.0
nu = 1.0
[avoidance]
r_s = 1.0
alpha_s_deg = 40.0
k_gyro = 1.0
k_brake = 0.5
agents_as_obstacles = true
obstacles = [{ kind = "circle", center = [2.0, 1.0], radius = 0.4 }]
[reference]
waypoints = [{ t = 0.0, mu = [0.5, 0.0], a1 = 1.5, a2 = 0.8, theta = 0.2 }]
[sim]
t_end = 3.0
max_step = 0.01
"""


def _batch_cfgs(section_fmt, K):
    out = []
    for k in range(K):
        raw = tomllib.loads(BATCH + section_fmt.format(k=k, loss=0.1 + 0.05 * (k % 8),
                                                       noise=0.002 * (k % 3 + 1)))  # fmt: skip
        raw["swarm"]["initial"]["seed"] = 3 + k
        out.append(config_from_dict(raw))
    return out


FIELDS = ("t", "p", "v", "x", "mode", "target", "min_distance", "lambda2", "psi")


@pytest.mark.parametrize("section", [
    "[deployment]\ncontrol_period = 0.02\nactuation_delay = 0.013\ncomm_delay = [0.0, 0.05]\n"
    "packet_loss = {loss}\nposition_noise = {noise}\naccel_max = 3.0\nseed = {k}\n",
    "[deployment]\ncomm_delay = [0.0, 0.03]\npacket_loss = {loss}\nposition_noise = {noise}\n"
    "accel_max = 2.0\nseed = {k}\n",
    "[deployment]\nactuation_delay = 0.03\ncomm_delay = [0.0, 0.03]\npacket_loss = {loss}\n"
    "position_noise = {noise}\naccel_max = 2.0\nseed = {k}\n",
], ids=["sampled", "continuous", "continuous-delayed"])  # fmt: skip
def test_a_deployed_batch_is_its_solo_runs_bit_for_bit(section):
    """K runs with different starts, seeds, loss rates and noise levels as one state: every
    trace (losses, delays and noise drawn from its own seed) equals its solo run exactly."""
    cfgs = _batch_cfgs(section, 4)
    batch = simulate_deployment_batch(cfgs)
    assert batch[0].deployment["batch"] == 4
    for c, tb in zip(cfgs, batch, strict=True):
        ts = simulate_deployment(c)
        assert ts.deployment["batch"] == 1
        for f in FIELDS:
            assert np.array_equal(getattr(ts, f), getattr(tb, f)), f
        assert ts.events == tb.events
        assert ts.deployment["messages_lost"] == tb.deployment["messages_lost"]
    # the runs do differ (a batch of copies would pass the comparison trivially)
    assert not np.array_equal(batch[0].p[-1], batch[1].p[-1])
    assert any(len(tb.events) for tb in batch)


def test_a_batch_of_different_periods_is_grouped_and_each_run_is_still_its_solo_run():
    cfgs = _batch_cfgs("[deployment]\ncontrol_period = {period}\npacket_loss = 0.2\nseed = {k}\n"
                       .replace("{period}", "0.02"), 2)  # fmt: skip
    other = config_from_dict(tomllib.loads(BATCH + "[deployment]\ncontrol_period = 0.05\n"))
    out = hyswarm.simulate_batch([cfgs[0], other, cfgs[1]], check_halving=False)
    assert [tr.deployment["batch"] for tr in out] == [2, 1, 2]
    solo = simulate_deployment(other)
    assert np.array_equal(out[1].p, solo.p)


def test_a_run_that_goes_non_finite_stops_alone():
    """One run of a batch diverges (a huge gain, sampled far beyond its margin): it stops
    non-finite at its solo time; the others run to the end as alone."""
    good = _batch_cfgs("[deployment]\ncontrol_period = 0.05\nseed = {k}\n", 2)
    bad = dataclasses.replace(good[1], gains=dataclasses.replace(good[1].gains,
                                                                  B=np.asarray(good[1].gains.B) * 400))  # fmt: skip
    out = simulate_deployment_batch([good[0], bad])
    solo_bad = simulate_deployment(bad)
    assert solo_bad.run.status.value == "nonfinite"
    assert out[1].run.status.value == "nonfinite" and np.array_equal(out[1].t, solo_bad.t)
    assert out[0].run.status.value == "completed"
    assert np.array_equal(out[0].p, simulate_deployment(good[0]).p)


def test_a_batch_of_equal_shape_is_one_state():
    """K = 8 sampled runs of equal shape are integrated as one state (speed is measured in
    sims/bench/bench_deployment.py, not here: 3.9x at K = 8 when it was written)."""
    cfgs = _batch_cfgs("[deployment]\ncontrol_period = 0.02\npacket_loss = {loss}\nseed = {k}\n", 8)
    out = simulate_deployment_batch(cfgs)
    assert [tr.deployment["batch"] for tr in out] == [8] * 8


def test_campaign_batches_deployed_trials_and_each_record_is_its_solo_record(monkeypatch):
    """Campaign groups of deployed trials (packet_loss drawn per trial) reach
    simulate_deployment_batch as one state; every record equals the trial's solo record."""
    from pathlib import Path

    from hyswarm.campaign import spec as _spec
    from hyswarm.campaign import trials as _trials
    from hyswarm.config import load_config
    from hyswarm.deployment import sim as dsim

    base = load_config(Path(__file__).resolve().parents[1] / "sims" / "campaign_small.toml")
    raw = {**dict(base.raw), "deployment": {"control_period": 0.05, "seed": 1}}
    camp = {**dict(base.campaign), "n": [6, 6], "topology": ["complete"], "packet_loss": [0.0, 0.3],
            "t_end": 1.0}  # fmt: skip
    raw["campaign"] = camp
    raw["sim"] = {**raw["sim"], "t_end": 1.0}
    cfg = config_from_dict(raw)
    sp = _spec.parse_spec(dict(cfg.campaign), cfg)
    params = [_spec.draw_trial(sp, cfg, 7, i)[2] for i in range(6)]
    assert len({p["deployment"]["packet_loss"] for p in params}) == 6
    sizes = []
    real = dsim._run_group

    def spy(cfgs, *a, **k):
        sizes.append(len(cfgs))
        return real(cfgs, *a, **k)

    monkeypatch.setattr(dsim, "_run_group", spy)
    batch = _trials.evaluate_batch(raw, params, checks=sp.checks)
    assert max(sizes) > 1  # deployed trials really shared a state
    for p, rec in zip(params, batch, strict=True):
        solo = _trials.evaluate(raw, p, checks=sp.checks)
        assert rec["error"] is None, rec["error"]
        assert rec["figures"] == solo["figures"]
        assert rec["outcome"] == solo["outcome"]
