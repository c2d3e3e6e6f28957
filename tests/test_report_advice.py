"""Tests of hyswarm.report.advice (one per rule) and hyswarm.report.gainset."""

from __future__ import annotations

import copy
import importlib
import math
from typing import Any

import numpy as np
import pytest

from hyswarm.config import config_from_dict
from hyswarm.report.advice import (
    DELTA_SAFETY,
    STEP_SAFETY,
    AdviceContext,
    advise,
    advise_all,
    delta_threshold,
    nice_floor,
    round_up,
)
from hyswarm.report.gainset import (
    RK4_REAL_STABILITY,
    compact,
    gain_set,
    rk4_stable_step,
)
from hyswarm.solver import RK4_DISK_STABILITY

from .test_report import RAW

THR = [18.05, 18.05, 0.0475, 0.0475, 0.0475]


def _gains(**over: Any) -> dict[str, Any]:
    g: dict[str, Any] = {
        "B": [{"agents": "all", "value": 4.0}],
        "Delta": [{"agents": "all", "value": 0.0}],
        "Gamma": [40.0, 40.0, 0.05, 0.05, 0.05],
        "nu": 1.0,
        "estimator": {"kind": "pi", "gamma": 0.0, "alpha": 1.0},
        "avoidance": {
            "r_s": 0.8,
            "alpha_s_deg": 40.0,
            "k_gyro": 6.0,
            "k_brake": 1.0,
            "agents_as_obstacles": True,
            "safety_radius": 0.05,
            "hysteresis_r": 0.0,
            "hysteresis_deg": 0.0,
        },  # fmt: skip
        "max_step": 0.01,
        "t_end": 30.0,
        "topology": "complete",
        "radius": None,
        "last_waypoint_t": 21.0,
        "formation_points": [[17.0 + x, 17.0 + y] for x in (-4, 4) for y in (-4, 4)],
    }
    g.update(over)
    return g


def _chk(id: str, status: str = "fail", margin: float | None = -1.0, detail: str = "d",
         **data: Any) -> dict[str, Any]:  # fmt: skip
    return {"id": id, "title": id, "status": status, "margin": margin, "detail": detail,
            "data": data}  # fmt: skip


def _psd(m: Any) -> bool:
    a = np.asarray(m, dtype=float)
    return bool(np.linalg.eigvalsh(0.5 * (a + a.T)).min() >= -1e-12 * max(np.abs(a).max(), 1))


# ----------------------------------------------------------------------------- numbers


def test_round_up_and_nice_floor() -> None:
    assert round_up(19.855) == 19.9 and round_up(0.05225) == 0.0523 and round_up(2.0) == 2.0
    assert round_up(19.8000001) == 19.9  # up, never to nearest
    assert nice_floor(0.0195) == 0.01 and nice_floor(0.05) == 0.05 and nice_floor(0.0499) == 0.02
    assert nice_floor(7.0) == 5.0 and nice_floor(1.0) == 1.0 and nice_floor(0.99) == 0.5


def test_rk4_real_stability_boundary() -> None:
    def amp(x: float) -> float:  # RK4's amplification of dv/dt = -lam v at x = h lam
        z = -x
        return abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)

    assert amp(RK4_REAL_STABILITY) == pytest.approx(1.0, abs=1e-12)
    assert amp(RK4_REAL_STABILITY * (1 - 1e-6)) < 1.0 < amp(RK4_REAL_STABILITY * (1 + 1e-6))


def test_rk4_stable_step_is_the_engines_bound() -> None:
    """The advice's step comes from hyswarm.stiffness with the gain set's Γ, estimator, n."""
    from hyswarm import stiffness

    p = np.array([[3.0, -1.0], [0.5, 2.0]])
    delta = [1.0, 2.0, 3.0, 4.0, 5.0]
    g = _gains(n=20)
    rate = stiffness.rate_bound(p, 2.0 * np.eye(2), np.diag(g["Gamma"]), np.diag(delta),
                                lam_max=20.0)[0]  # fmt: skip
    assert rk4_stable_step(2.0, delta, p, g) == pytest.approx(stiffness.stable_step(rate))
    # Delta on the first moments only: Dphi's first rows are the identity, |p| does not
    # matter for the damping, which is then at least B + Delta = 1354 /s
    far = np.array([[1e3, 1e3]])
    h = rk4_stable_step(4.0, [1350, 1350, 0, 0, 0], far, _gains(Gamma=1e-9))
    assert h <= RK4_DISK_STABILITY / 1354.0


def test_compact_and_gain_set_groups() -> None:
    assert compact(np.eye(5) * 3) == 3.0
    assert compact(np.diag([1.0, 2.0])) == [1.0, 2.0]
    assert compact([[1.0, 0.5], [0.5, 1.0]]) == [[1.0, 0.5], [0.5, 1.0]]
    raw = copy.deepcopy(RAW)
    raw["gains"]["B"] = [2.0, 2.0, 3.0, 2.0]
    gs = gain_set(config_from_dict(raw))
    assert gs["B"] == [{"agents": [0, 1, 3], "value": 2.0}, {"agents": [2], "value": 3.0}]
    assert gs["Delta"] == [{"agents": "all", "value": 0.0}] and gs["Gamma"] == 2.0
    assert gs["max_step"] == 0.01 and gs["avoidance"]["k_brake"] == 0.5
    assert gs["avoidance"]["alpha_s_deg"] == pytest.approx(60.0)
    # start positions and the target's spanning-rectangle corners (8): 4 + 4 points
    assert np.asarray(gs["formation_points"]).shape == (8, 2)


def test_gain_table_shows_psi_weight_P() -> None:
    """gains.P in the report's gain table: absent -> the paper's (1+nu)I, "Gamma", a matrix."""
    from hyswarm.report import gain_rows

    def p_row(raw: dict) -> str:
        rows = {k: v for k, _, v in gain_rows(gain_set(config_from_dict(raw)))}
        return rows["gains.P"]

    raw = copy.deepcopy(RAW)
    assert "(1+ν)I" in p_row(raw)
    raw["gains"]["P"] = "Gamma"
    assert p_row(raw) == "Gamma: P = Γ"
    raw["gains"]["P"] = [3.0, 3.0, 1.0, 1.0, 1.0]
    assert "3" in p_row(raw) and "Gamma" not in p_row(raw)


# ----------------------------------------------------------------------------- Δ rules


def test_delta_threshold_reads_every_form() -> None:
    assert delta_threshold({}) is None and delta_threshold({"min_delta": "x"}) is None
    np.testing.assert_allclose(delta_threshold({"min_delta_at_eps_2lam2": np.diag(THR)}),
                               np.diag(THR))  # fmt: skip
    # a named threshold wins over the legacy key
    d = {"min_delta_at_eps_2lam2": np.eye(5), "delta_threshold": THR}
    np.testing.assert_allclose(delta_threshold(d), np.diag(THR))
    np.testing.assert_allclose(delta_threshold({"Delta_threshold": 2.0}), 2.0 * np.eye(5))
    # per agent: a Delta that dominates each agent's threshold
    a = np.stack([np.diag([1.0, 0, 0, 0, 0]), np.diag([0, 2.0, 0, 0, 0])])
    np.testing.assert_allclose(delta_threshold({"delta_threshold": a}), np.diag([1, 2, 0, 0, 0]))
    full = np.stack([np.ones((5, 5)), np.eye(5)])
    t = delta_threshold({"delta_threshold": full})
    assert all(_psd(t - m) for m in full)


def test_psi_decrease_gives_the_threshold_matrix_and_the_step() -> None:
    c = _chk("gains.psi_decrease", min_delta_at_eps_2lam2=np.diag(THR).tolist(),
             counterexample={"recomputed_excess": 1920.0})  # fmt: skip
    a = advise(c, AdviceContext(gains=_gains(max_step=0.05)))
    delta = np.asarray(a.settings["gains.Delta"])
    assert np.all(delta >= DELTA_SAFETY * np.array(THR) * (1 - 1e-12))
    assert np.all(delta <= DELTA_SAFETY * np.array(THR) * 1.01)  # rounded up to 3 digits only
    assert "gains.Delta = [19.9, 19.9, 0.0523, 0.0523, 0.0523]" in a.change
    h = rk4_stable_step(4.0, a.settings["gains.Delta"], _gains()["formation_points"], _gains())
    assert 0.05 > STEP_SAFETY * h  # the configured 0.05 s is too large for this Δ ...
    assert a.settings["sim.max_step"] <= STEP_SAFETY * h  # ... and the advice is within the bound
    assert "1.92e+03" in a.problem
    # just inside the bound: no step change
    ok = advise(c, AdviceContext(gains=_gains(max_step=nice_floor(0.5 * h))))
    assert "sim.max_step" not in ok.settings


def test_psi_decrease_full_threshold_is_dominated() -> None:
    t = np.full((5, 5), 0.5) + np.eye(5)
    a = advise(_chk("gains.psi_decrease", delta_threshold=t.tolist()), AdviceContext())
    assert _psd(np.asarray(a.settings["gains.Delta"]) - t)


def test_psi_decrease_without_threshold_and_with_forgetting() -> None:
    a = advise(_chk("gains.psi_decrease"), AdviceContext(gains=_gains()))
    assert a.settings == {"gains.Gamma": [2.0] * 5}  # (1 + nu) I cancels the cross term
    g = _gains(estimator={"kind": "pi", "gamma": 0.5, "alpha": 1.0})
    b = advise(_chk("gains.psi_decrease", status="inconclusive"), AdviceContext(gains=g))
    assert b.settings == {"estimator.gamma": 0.0}


def test_sim_psi_decrease_borrows_the_gain_threshold() -> None:
    gc = _chk("gains.psi_decrease", min_delta_at_eps_2lam2=np.diag(THR).tolist())
    sc = _chk("sim.psi-decrease", interval=[21.148, 21.197], rise=0.3726)
    [a_gc, a_sc] = advise_all([gc, sc], AdviceContext(gains=_gains()))
    assert "21.15" in a_sc.problem and "0.373" in a_sc.problem
    assert a_sc.settings["gains.Delta"] == a_gc.settings["gains.Delta"]
    alone = advise_all([sc], AdviceContext(gains=_gains()))[0]
    assert alone.settings == {"gains.Gamma": [2.0] * 5}


def test_audit_delta0_offers_delta_or_gamma() -> None:
    gc = _chk("gains.psi_decrease", min_delta_at_eps_2lam2=np.diag(THR).tolist())
    au = _chk("audit.eq19.delta0", margin=None)
    a = advise_all([gc, au], AdviceContext(gains=_gains()))[1]
    assert "gains.Delta = [19.9" in a.change and "gains.Gamma = [2, 2, 2, 2, 2]" in a.change
    assert advise(_chk("audit.eq19.gamma"), AdviceContext()).settings == {"estimator.gamma": 0.0}


# ----------------------------------------------------------------------------- other rules


def test_tracking_rule_by_estimator_kind() -> None:
    c = _chk("estimator.tracking", tol=0.1, evaluations=[{"rel": 0.33}, {"rel": 0.1}])
    a = advise(c, AdviceContext(gains=_gains()))
    assert a.settings == {"estimator.kind": "ramp", "estimator.alpha": 1.0}
    assert "estimator.kind = 'ramp'" in a.change and "33%" in a.problem
    ramp = _gains(estimator={"kind": "ramp", "gamma": 0.0, "alpha": 1.5})
    assert advise(c, AdviceContext(gains=ramp)).settings == {"estimator.alpha": 3.0}
    forget = _gains(estimator={"kind": "pi", "gamma": 0.2, "alpha": 1.0})
    assert advise(c, AdviceContext(gains=forget)).settings == {"estimator.gamma": 0.0}


def test_chattering_rule_gives_hysteresis_values() -> None:
    a = advise(_chk("sim.chattering", chattering=[1, 2]), AdviceContext(gains=_gains()))
    assert a.settings == {"avoidance.hysteresis_r": 0.25, "avoidance.hysteresis_deg": 20.0}
    av = dict(_gains()["avoidance"], hysteresis_r=0.25, hysteresis_deg=20.0)
    b = advise(_chk("sim.chattering"), AdviceContext(gains=_gains(avoidance=av)))
    assert b.settings == {"avoidance.hysteresis_r": 0.5, "avoidance.hysteresis_deg": 40.0}
    assert "2 agent(s)" in a.problem


def test_collision_rule() -> None:
    c = _chk("sim.collision", margin=-0.02, t_min=10.81)
    a = advise(c, AdviceContext(gains=_gains()))
    assert a.settings == {"avoidance.k_brake": 2.0}
    assert "0.03 m apart" in a.problem and "t = 10.81 s" in a.problem
    off = dict(_gains()["avoidance"], agents_as_obstacles=False)
    assert advise(c, AdviceContext(gains=_gains(avoidance=off))).settings == {
        "avoidance.agents_as_obstacles": True
    }
    none = advise(c, AdviceContext(gains=_gains(avoidance=None)))
    assert none.settings == {"avoidance.agents_as_obstacles": True} and "[avoidance]" in none.change


def test_clearance_rule() -> None:
    a = advise(_chk("sim.clearance", margin=-0.05), AdviceContext(gains=_gains()))
    assert a.settings == {"avoidance.k_brake": 2.0, "avoidance.r_s": 1.0}
    assert "within 0 m of an obstacle (safety radius 0.05 m)" in a.problem


def test_nonfinite_run_gets_the_largest_stable_step() -> None:
    """The issue's case: a large Δ on the first moments at max_step = 0.01 diverges."""
    g = _gains(Delta=[{"agents": "all", "value": [1350.0, 1350.0, 0.0, 0.0, 0.0]}])
    c = _chk("sim.finite", status="inconclusive", margin=None,
             detail="run stopped (nonfinite): non-finite state in the step from t = 0.076")  # fmt: skip
    a = advise(c, AdviceContext(gains=g))
    h = rk4_stable_step(4.0, [1350.0, 1350.0, 0.0, 0.0, 0.0], g["formation_points"], g)
    assert h <= RK4_DISK_STABILITY / 1354.0  # B + Delta on the first moments: 4 + 1350
    assert a.settings["sim.max_step"] <= STEP_SAFETY * h and a.settings["sim.max_step"] > 0.4 * h
    assert "t = 0.076" in a.problem
    # the simulator's own prediction (sim.step) is used when it is the smaller bound
    step = {"sim.step": _chk("sim.step", "info", stable_step=1e-4)}
    c2 = advise(c, AdviceContext(gains=g, checks=step))
    assert c2.settings["sim.max_step"] == 5e-5 and "<= 0.0001 s" in c2.problem
    # a step already inside the bound: the stiffness is elsewhere, quarter the step
    b = advise(c, AdviceContext(gains=_gains(max_step=0.001)))
    assert b.settings == {"sim.max_step": 0.0002}
    ev = advise(_chk("sim.finite", status="inconclusive", detail="run stopped (event-budget)"),
                AdviceContext(gains=_gains()))  # fmt: skip
    assert "avoidance.hysteresis_r" in ev.settings


def test_nonfinite_advice_makes_the_run_finite(monkeypatch) -> None:
    """End to end: the suggested max_step integrates a run that diverged at 0.01 s."""
    # the engine's stiffness prediction would pick a stable step: take the configured one
    monkeypatch.setattr(importlib.import_module("hyswarm.simulate"), "stable_step",
                        lambda r: np.full(np.shape(r), np.inf))
    from hyswarm.simulate import simulate
    from hyswarm.trace import trace_checks

    raw = copy.deepcopy(RAW)
    raw["gains"]["Delta"] = 300.0
    raw["sim"]["t_end"] = 0.3
    raw["name"] = "stiff"
    cfg = config_from_dict(raw)
    tr = simulate(cfg, check_halving=False)
    fin = next(c.to_dict() for c in trace_checks(tr, cfg) if c.id == "sim.finite")
    assert fin["status"] == "inconclusive"  # diverges at the configured 0.01 s
    a = advise(fin, AdviceContext(gains=gain_set(cfg), positions=tr.p))
    raw["sim"]["max_step"] = a.settings["sim.max_step"]
    tr2 = simulate(config_from_dict(raw), check_halving=False)
    assert tr2.meta["status"] == "completed" and np.all(np.isfinite(tr2.p))


def test_final_target_rule() -> None:
    a = advise(_chk("sim.final-xi", status="inconclusive"), AdviceContext(gains=_gains()))
    assert a.settings == {"sim.t_end": 32.0}  # 21 + max(10, 10.5) = 31.5, rounded up
    b = advise(_chk("sim.target", detail="centre 1.2 m off"), AdviceContext(gains=_gains()))
    assert b.settings == {"sim.t_end": 45.0} and "centre 1.2 m off" in b.problem
    # hyswarm.target's data: the component that misses gets 4x its Gamma weight
    tol = {"center_m": 0.1, "axes_rtol": 0.05, "theta_rad": 0.05}
    shape = _chk("sim.target-reached", errors={"center_m": 0.03, "a1_rel": 0.0005, "a2_rel": 0.442,
                                               "theta_rad": None}, tolerances=tol)  # fmt: skip
    a = advise(shape, AdviceContext(gains=_gains()))
    assert a.settings == {"gains.Gamma": [40.0, 40.0, 0.2, 0.2, 0.2]} and "a2 44.2% off" in a.problem
    centre = _chk("sim.target-reached", errors={"center_m": 0.5, "a1_rel": 0.0, "a2_rel": 0.0},
                  tolerances=tol)  # fmt: skip
    full = [[2.0, 1.0, 0, 0, 0], [1.0, 2.0, 0, 0, 0]] + [[0, 0, 1.0, 0, 0], [0, 0, 0, 1.0, 0],
                                                         [0, 0, 0, 0, 1.0]]  # fmt: skip
    c = advise(centre, AdviceContext(gains=_gains(Gamma=full)))
    new = np.asarray(c.settings["gains.Gamma"])
    np.testing.assert_allclose(new[:2, :2], 4.0 * np.asarray(full)[:2, :2])
    np.testing.assert_allclose(new[2:, 2:], np.eye(3))
    assert np.linalg.eigvalsh(new).min() > 0
    # inside every tolerance: no Gamma change (falls back to the run length)
    inside = _chk("sim.target-reached", errors={"center_m": 0.05, "a1_rel": 0.01, "a2_rel": 0.04},
                  tolerances=tol)  # fmt: skip
    assert "gains.Gamma" not in advise(inside, AdviceContext(gains=_gains())).settings


def test_connectivity_rule() -> None:
    g = _gains(topology="radius", radius=4.0)
    assert advise(_chk("sim.connectivity"), AdviceContext(gains=g)).settings == {
        "network.radius": 6.0
    }
    a = advise(_chk("graph.initial"), AdviceContext(gains=_gains()))
    assert a.settings == {} and "network.edges" in a.change


def test_perturbed_rule_collects_the_sub_advice() -> None:
    runs = [{"seed": 4, "checks": [["sim.collision", "fail", -0.04, "min 0.01"],
                                   ["sim.finite", "pass", None, "ok"]]},
            {"seed": 5, "checks": [["sim.chattering", "fail", None, "2 agents"]]}]  # fmt: skip
    a = advise(_chk("perturbed.batch", runs=runs), AdviceContext(gains=_gains()))
    assert "sim.collision (seed 4)" in a.problem and "sim.chattering (seed 5)" in a.problem
    assert "sim.finite" not in a.problem
    assert a.settings["avoidance.k_brake"] == 2.0 and "avoidance.hysteresis_r" in a.settings


def test_deployment_rule_in_seconds() -> None:
    g = _gains(deployment={"control_period": 0.05})
    a = advise(_chk("deploy.sample_period", margin=-0.01), AdviceContext(gains=g))
    ((key, value),) = a.settings.items()
    assert key == "deployment.control_period" and value <= 0.8 * 0.04 and value > 0
    b = advise(_chk("deploy.actuation_delay", margin=-0.002, limit_s=0.01), AdviceContext())
    assert b.settings == {"deployment.actuation_delay": 0.005}
    c = advise(_chk("x.comm_delay", margin=-1.0, limit_s=-0.5), AdviceContext())
    assert c.settings == {} and "reduce" in c.change
    # hyswarm.deployment's data: "bound" and "value" in seconds
    d = advise(_chk("deployment.sample_period", margin=-0.02, bound=0.03, value=0.05),
               AdviceContext())  # fmt: skip
    assert d.settings == {"deployment.control_period": 0.02} and "(0.05 s)" in d.problem
    z = advise(_chk("deployment.actuation_delay", margin=-0.01, bound=0.0, value=0.01),
               AdviceContext())  # fmt: skip
    assert z.settings == {} and "not tolerated" in z.problem


def test_unknown_and_malformed_checks_never_raise() -> None:
    a = advise(_chk("user.thing", detail="it broke"), AdviceContext())
    assert "it broke" in a.problem and "no automatic change" in a.change
    for data in ({"interval": 5}, {"runs": "x"}, {"evaluations": [None, {"rel": "a"}]},
                 {"min_delta": [[1, 2], [3]]}, {"chattering": 3}):  # fmt: skip
        for cid in ("sim.psi-decrease", "perturbed.batch", "estimator.tracking",
                    "gains.psi_decrease", "sim.chattering"):  # fmt: skip
            adv = advise({"id": cid, "status": "fail", "data": data}, AdviceContext())
            assert adv.problem and adv.change


def test_advise_all_orders_fail_then_inconclusive_and_skips_passes() -> None:
    checks = [_chk("a", "pass"), _chk("b", "inconclusive"), _chk("c", "fail"), _chk("d", "info")]
    assert [a.check_id for a in advise_all(checks)] == ["c", "b"]
    assert math.isfinite(round_up(1.0))


def test_shell_guards_rule_gives_a_step_from_the_sweep() -> None:
    c = _chk("sim.shell-guards", status="inconclusive", margin=None, count=6, sweep_m=0.0655)
    a = advise(c, AdviceContext(gains=_gains()))
    h = a.settings["sim.max_step"]
    assert h * 0.0655 / 0.01 <= 0.25 * 0.05  # new sweep (speed x h) within a quarter radius
    assert h > 0.4 * 0.01 * 0.25 * 0.05 / 0.0655 and "6 detection-shell" in a.problem
    slow = advise(dict(c, data={"sweep_m": 1e-4}), AdviceContext(gains=_gains()))
    assert slow.settings["sim.max_step"] == 0.005  # never more than half the current step


def test_perturbed_rule_uses_the_nominal_checks_data() -> None:
    tol = {"center_m": 0.1, "axes_rtol": 0.05, "theta_rad": 0.05}
    nominal = _chk("sim.target-reached", errors={"center_m": 0.0, "a1_rel": 0.5, "a2_rel": 0.0},
                   tolerances=tol)  # fmt: skip
    runs = [{"seed": 0, "checks": [["sim.target-reached", "fail", -3.0, "not reached"]]}]
    adv = advise_all([nominal, _chk("perturbed.batch", runs=runs)], AdviceContext(gains=_gains()))
    assert adv[1].settings == adv[0].settings == {"gains.Gamma": [40.0, 40.0, 0.2, 0.2, 0.2]}
    alone = advise(_chk("perturbed.batch", runs=runs), AdviceContext(gains=_gains()))
    assert "gains.Gamma" not in alone.settings  # no data: only the run-length fallback


@pytest.mark.parametrize("gamma", [[40.0, 40.0, 0.05, 0.05, 0.05], [1.0, 1.0, 1.0, 1.0, 1.0], 5.0])
def test_advised_delta_passes_the_gain_condition(gamma: Any) -> None:
    """The Δ the box advises makes gains.psi_decrease pass; 0.9 × the threshold does not."""
    from hyswarm.certificates.gain_condition import gain_condition
    from hyswarm.symbolic.conditions import delta_threshold as exact

    lam2, nu = 20.0, 1.0
    g = np.asarray(gamma, dtype=float) * (np.eye(5) if np.ndim(gamma) == 0 else 1)
    g = np.diag(g) if g.ndim == 1 else g
    thr = exact(g, nu, lam2)
    c = _chk("gains.psi_decrease", delta_threshold=thr.tolist())
    a = advise(c, AdviceContext(gains=_gains(Gamma=compact(g), nu=nu)))
    delta = np.asarray(a.settings["gains.Delta"], dtype=float)
    delta = delta * np.eye(5) if delta.ndim == 0 else (np.diag(delta) if delta.ndim == 1 else delta)
    assert gain_condition(delta, g, lam2, nu=nu).status == "pass"
    assert gain_condition(0.9 * thr, g, lam2, nu=nu).status != "pass"


def test_cqlf_rule_doubles_the_braking() -> None:
    a = advise(_chk("avoidance.cqlf"), AdviceContext(gains=_gains()))
    assert a.settings == {"avoidance.k_brake": 2.0} and "(21)" in a.problem
    assert advise(_chk("avoidance.cqlf"), AdviceContext(gains=_gains(avoidance=None))).settings == {}


def test_deployed_run_rule_removes_the_lossy_links() -> None:
    g = _gains(deployment={"control_period": 0.05, "comm_delay": [0.01, 0.04], "packet_loss": 0.1})
    c = _chk("deployment.sim.settles", detail="final Xi = 2.018 (tolerance 0.05)")
    a = advise(c, AdviceContext(gains=g))
    assert a.settings == {"deployment.comm_delay": 0.0, "deployment.packet_loss": 0.0}
    assert "estimator.gamma > 0" in a.change and "final Xi = 2.018" in a.problem
    ideal = _gains(deployment={"control_period": 0.05, "comm_delay": 0.0})
    assert advise(c, AdviceContext(gains=ideal)).settings == {}
    col = advise(_chk("deployment.sim.collision", margin=-0.02), AdviceContext(gains=g))
    assert col.settings == {"avoidance.k_brake": 2.0}  # the collision rule, not the lossy links


def test_final_target_far_from_the_origin_blames_the_conditioning() -> None:
    """sims/paper_fig4_7.toml: a2 44% short at (17, 17) m.  Boosting Gamma's shape weights does
    not help there (tests/test_tune.py pins why); the advice says what does.  Just inside the
    threshold (condition number 99) the Gamma rule still applies."""
    tol = {"center_m": 0.1, "axes_rtol": 0.05, "theta_rad": 0.05}
    shape = _chk("sim.target-reached", errors={"center_m": 0.03, "a1_rel": 0.0005, "a2_rel": 0.442,
                                               "theta_rad": None}, tolerances=tol)  # fmt: skip
    for cond, blamed in ((1736.0, True), (99.0, False)):
        cnd = _chk("sim.moment-conditioning", status="info", condition_number=cond)
        ctx = AdviceContext(gains=_gains(), checks={"sim.moment-conditioning": cnd})
        a = advise(shape, ctx)
        assert ("ill-conditioned" in a.problem) is blamed
        assert ("gains.Gamma" in a.settings) is not blamed
        if blamed:
            assert "hyswarm tune" in a.change and "a2 44.2% off" in a.problem
