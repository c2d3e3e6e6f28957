"""Tests of hyswarm.target: the final formation judged in shape space, in physical units."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyswarm import controller, moments, target
from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _raw(**sim):
    return {
        "name": "t",
        "swarm": {"n": 3, "initial": {"kind": "explicit",
                                      "positions": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]}},
        "network": {"topology": "complete"},
        "gains": {"B": 2.0, "Delta": 0.0, "Gamma": [40.0, 40.0, 2.0, 2.0, 2.0], "nu": 1.0},
        "reference": {"waypoints": [
            {"t": 0.0, "mu": [0.0, 0.0], "a1": 3.0, "a2": 3.0, "theta": 0.0},
            {"t": 21.0, "mu": [17.0, 17.0], "a1": 3.0, "a2": 3.0, "theta": 0.0}]},
        "sim": {"t_end": 60.0, "max_step": 0.01, **sim},
    }  # fmt: skip


def _f(mu, theta, a1, a2):
    return moments.moments_from_shape(np.asarray(mu, dtype=float), theta, a1, a2)


def _check(f_final, cfg, t_final=60.0):
    t = np.array([0.0, t_final])
    f = np.stack([_f([0.0, 0.0], 0.0, 3.0, 3.0), f_final])
    return target.target_check(t, f, cfg)


def test_the_shipped_final_state_passed_on_xi_but_is_not_the_formation():
    # sims/paper_fig4_7_pass.toml at t = 60 s (issue 12): a2 is 44% short of the target
    cfg = config_from_dict(_raw())
    # its recorded final moments (hyswarm 0.x, t = 60 s): (a1, a2) = (3.00, 1.67), theta -0.89
    f_end = np.array([17.02298099207336, 17.015272369471568, 291.98615308639916,
                      289.0005254433971, 291.9906847515243])  # fmt: skip
    f_star = cfg.reference.f_star(60.0)
    xi = float(controller.xi(f_end[None], f_star[None], cfg.gains.Gamma)[0])
    assert xi < 0.05  # what main's sim.final-xi accepted
    c = _check(f_end, cfg)
    assert c.status == "fail" and c.evidence == "simulation"
    assert c.data["errors"]["a2_rel"] == pytest.approx(1 - 1.674041376986194 / 3.0, rel=1e-6)
    assert c.data["tolerances"] == {"center_m": 0.1, "axes_rtol": 0.05, "theta_rad": 0.05}
    assert "empirical" in c.detail and "not f -> f*" in c.detail


def test_tolerance_boundaries_in_user_units():
    cfg = config_from_dict(_raw())
    inside = _check(_f([17.09, 17.0], 0.0, 3.12, 2.88), cfg)
    assert inside.status == "pass" and inside.margin > 0
    # just beyond each tolerance: centre 0.11 m, a1 5.3% long
    assert _check(_f([17.11, 17.0], 0.0, 3.0, 3.0), cfg).status == "fail"
    assert _check(_f([17.0, 17.0], 0.0, 3.16, 3.0), cfg).status == "fail"
    assert _check(_f([17.0, 17.0], 0.0, 3.16, 3.0), cfg).margin < 0


def test_tolerances_are_config_keys():
    cfg = config_from_dict(_raw(target_center_tol=0.5, target_axes_rtol=0.5))
    assert _check(_f([17.3, 17.0], 0.0, 4.0, 2.0), cfg).status == "pass"
    assert _check(_f([17.6, 17.0], 0.0, 3.0, 3.0), cfg).status == "fail"


@pytest.mark.parametrize(
    "key, value",
    [("target_center_tol", 0.0), ("target_axes_rtol", -0.1), ("target_axes_rtol", 1.0),
     ("target_theta_tol", 2.0), ("target_theta_tol", "x")],  # fmt: skip
    ids=["center-zero", "axes-negative", "axes-one", "theta-above-pi/2", "theta-string"],
)
def test_bad_tolerances_name_the_field(key, value):
    with pytest.raises(ConfigError, match=rf"sim\.{key}"):
        config_from_dict(_raw(**{key: value}))


def test_orientation_canonical_form_and_mod_pi():
    mu = np.array([2.0, -1.0])
    f = _f(mu, 0.3, 4.0, 1.0)
    # the same ellipse written (theta + pi/2, a2, a1) and (theta + pi, a1, a2): no error
    for th, a1, a2 in ((0.3 + np.pi / 2, 1.0, 4.0), (0.3 + np.pi, 4.0, 1.0), (0.3 - np.pi, 4.0, 1.0)):
        e = target.shape_errors(f, mu, th, a1, a2, axes_rtol=0.05)
        assert e.theta_judged
        assert float(e.theta) == pytest.approx(0.0, abs=1e-9)
        assert float(e.a1) == pytest.approx(0.0, abs=1e-12)
        assert float(e.a2) == pytest.approx(0.0, abs=1e-12)
    # near the +-pi/2 wrap the error is the short way round
    e = target.shape_errors(_f(mu, np.pi / 2 - 0.01, 4.0, 1.0), mu, -np.pi / 2 + 0.02, 4.0, 1.0,
                            axes_rtol=0.05)  # fmt: skip
    assert float(e.theta) == pytest.approx(0.03, abs=1e-9)


def test_theta_is_judged_only_for_an_anisotropic_target():
    cfg_raw = _raw()
    cfg_raw["reference"]["waypoints"][-1].update(a1=4.0, a2=2.0, theta=0.0)
    cfg = config_from_dict(cfg_raw)
    rotated = _check(_f([17.0, 17.0], 0.2, 4.0, 2.0), cfg)
    assert rotated.status == "fail" and rotated.data["errors"]["theta_rad"] == pytest.approx(0.2)
    assert _check(_f([17.0, 17.0], 0.04, 4.0, 2.0), cfg).status == "pass"
    # isotropic target (3, 3): theta undefined, any orientation of a shape within the axes tol
    iso = _check(_f([17.0, 17.0], 1.0, 3.05, 2.95), config_from_dict(_raw()))
    assert iso.status == "pass" and iso.data["theta_judged"] is False


def test_run_too_short_is_inconclusive():
    cfg = config_from_dict(_raw())
    c = _check(_f([17.0, 17.0], 0.0, 3.0, 3.0), cfg, t_final=24.0)
    assert c.status == "inconclusive"


def test_moment_conditioning_grows_like_the_square_of_the_centre():
    assert target.moment_conditioning([0.0, 0.0]) == pytest.approx(1.0)
    c17 = target.moment_conditioning([17.0, 17.0])
    c34 = target.moment_conditioning([34.0, 34.0])
    assert c17 > 1000
    assert c34 / c17 == pytest.approx(4.0, rel=0.02)
    cfg = config_from_dict(_raw())
    info = target.moment_conditioning_check(_f([17.0, 17.0], 0.0, 3.0, 3.0), cfg, xi_tol=0.05)
    assert info.status == "info"
    assert info.data["condition_number"] == pytest.approx(c17)
    # with Gamma = [40, 40, 2, 2, 2], Xi <= 0.05 admits a shape error above 1 (m^2)
    assert info.data["hidden_shape_error"] > 1.0


def test_shipped_pass_scenario_really_reaches_its_formation():
    from hyswarm import load_config
    from hyswarm.simulate import simulate
    from hyswarm.trace import trace_checks

    cfg = load_config(ROOT / "sims" / "formation_pass.toml")
    tr = simulate(cfg, check_halving=False)
    c = {k.id: k for k in trace_checks(tr, cfg)}["sim.target-reached"]
    assert c.status == "pass", c.detail
    # the certified paper scenario does not reach its formation: no longer a pass
    cert = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    c2 = {k.id: k for k in trace_checks(simulate(cert, check_halving=False), cert)}
    assert c2["sim.target-reached"].status == "fail"
    assert c2["sim.target-reached"].data["errors"]["a2_rel"] > 0.3


def test_a_small_gamma_no_longer_passes_a_swarm_that_never_moved():
    # Xi scales with Gamma: with Gamma = 1e-7 I a swarm still at its start (centre 17 m away)
    # had Xi < 0.05 and passed main's sim.final-xi
    raw = _raw()
    raw["gains"].update(Gamma=[1e-7] * 5)
    cfg = config_from_dict(raw)
    f_start = _f([0.0, 0.0], 0.0, 3.0, 3.0)
    xi = float(controller.xi(f_start[None], cfg.reference.f_star(60.0)[None], cfg.gains.Gamma)[0])
    assert xi < 0.05
    c = _check(f_start, cfg)
    assert c.status == "fail"
    assert c.data["errors"]["center_m"] == pytest.approx(17 * np.sqrt(2))


def test_near_isotropic_target_turned_by_a_right_angle_does_not_pass():
    # target (a1, a2) = (3, 2.72): (a1 - a2)/(a1 + a2) = 4.9% < 5%, so theta is not judged.
    # Main passed the same ellipse turned by pi/2: along the target's major axis the reached
    # variance is 2.72 against 3 (9.3% short), along its minor axis 3 against 2.72 (10.3%
    # over), both beyond the 5% axes tolerance the unjudged theta was said to stay within.
    raw = _raw()
    raw["reference"]["waypoints"][-1].update(a1=3.0, a2=2.72, theta=0.0)
    cfg = config_from_dict(raw)
    turned = _check(_f([17.0, 17.0], np.pi / 2, 3.0, 2.72), cfg)
    assert turned.data["theta_judged"] is False
    assert turned.status == "fail"
    assert turned.data["errors"]["a1_rel"] == pytest.approx(0.28 / 3.0)
    assert turned.data["errors"]["a2_rel"] == pytest.approx(0.28 / 2.72)
    # just inside: turned by 0.2 rad the target-frame variances are within 0.3%: pass
    near = _check(_f([17.0, 17.0], 0.2, 3.0, 2.72), cfg)
    assert near.status == "pass" and near.data["errors"]["a1_rel"] < 0.004
    # an exactly isotropic target is unchanged: any orientation of a shape within tolerance
    iso = _check(_f([17.0, 17.0], np.pi / 2, 3.05, 2.95), config_from_dict(_raw()))
    assert iso.status == "pass" and iso.data["errors"]["a1_rel"] == pytest.approx(0.05 / 3)


def test_a_point_target_is_judged_in_units_of_the_centre_tolerance():
    # a1* = a2* = 0 (all agents to one point): relative axis errors were 0/0 (nan, with a
    # divide-by-zero warning); the axes are now judged against (centre tolerance)^2
    raw = _raw()
    raw["reference"]["waypoints"][-1].update(a1=0.0, a2=0.0)
    cfg = config_from_dict(raw)
    tol = cfg.sim.target_center_tol
    with np.errstate(divide="raise", invalid="raise"):
        tight = _check(_f([17.0, 17.0], 0.0, 0.04 * tol**2, 0.02 * tol**2), cfg)
        loose = _check(_f([17.0, 17.0], 0.0, 0.06 * tol**2, 0.02 * tol**2), cfg)
    assert tight.status == "pass" and tight.margin > 0
    assert loose.status == "fail" and loose.margin < 0
    with pytest.raises(ValueError, match="axis_floor"):
        target.shape_errors(_f([0, 0], 0, 0, 0), [0, 0], 0.0, 0.0, 0.0, axes_rtol=0.05)
