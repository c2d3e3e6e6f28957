"""Whether the idealised run settled (:func:`hyswarm.deployment.checks.settled`) is judged
relative to the target formation's size, so the same run in other units gets the same answer.

The former thresholds were absolute (final speed <= 1e-3 m/s, final Xi <= 1e-6 max(|f*|, 1)²):
formation_pass written in millimetres was "not settled" (its final speed 4.9e-5 m/s is
0.049 mm/s), and the run cut off at 10 s (still moving at 5 cm/s) passed as settled in kilometres.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import hyswarm
from hyswarm.config import config_from_dict
from hyswarm.deployment import checks

ROOT = Path(__file__).resolve().parents[1]
RUN_END = "the idealised run's last sample"


def _in_units(raw: dict, c: float) -> dict:
    """The scenario with lengths multiplied by ``c`` (positions, centres ×c, a1, a2 ×c²)."""
    raw = {k: dict(v) if isinstance(v, dict) else v for k, v in raw.items()}
    ini = dict(raw["swarm"]["initial"])
    ini["box"] = [c * b for b in ini["box"]]
    ini["min_separation"] = c * ini["min_separation"]
    raw["swarm"] = {**raw["swarm"], "initial": ini}
    raw.pop("avoidance", None)
    raw["reference"] = {"waypoints": [
        {**w, "mu": [c * m for m in w["mu"]], "a1": c * c * w["a1"], "a2": c * c * w["a2"]}
        for w in raw["reference"]["waypoints"]]}  # fmt: skip
    return raw


def _scaled(trace, cfg, k: int, c: float) -> SimpleNamespace:
    """The first ``k`` samples of ``trace`` in units ×c (Xi recomputed with the config's Gamma)."""
    deg = np.array([1.0, 1.0, 2.0, 2.0, 2.0])
    f = trace.f[:k] * c**deg
    e = f - trace.f_star[:k] * c**deg
    G = np.asarray(cfg.gains.Gamma, dtype=float)
    return SimpleNamespace(meta={"status": "completed"}, t=trace.t[:k], p=c * trace.p[:k],
                           v=c * trace.v[:k], f=f, xi=np.einsum("ti,ij,tj->t", e, G, e))  # fmt: skip


@pytest.fixture(scope="module")
def run():
    raw = tomllib.loads((ROOT / "sims" / "formation_pass.toml").read_text())
    cfg = config_from_dict(_in_units(raw, 1.0))
    tr = hyswarm.simulate(cfg, check_halving=False, assess_safety=False)
    return raw, tr


@pytest.mark.parametrize("c", [1e-3, 1.0, 1e3], ids=["km", "m", "mm"])
def test_a_settled_run_is_settled_in_any_units(run, c):
    raw, tr = run
    cfg = config_from_dict(_in_units(raw, c))
    labels = [lab for lab, _ in checks._equilibria(cfg, _scaled(tr, cfg, tr.t.size, c))]
    assert labels[0] == RUN_END
    p_end = dict(checks._equilibria(cfg, _scaled(tr, cfg, tr.t.size, c)))[RUN_END]
    np.testing.assert_array_equal(p_end, c * tr.p[-1])


@pytest.mark.parametrize("c", [1e-3, 1.0, 1e3], ids=["km", "m", "mm"])
def test_a_run_cut_off_early_is_not_settled_in_any_units(run, c):
    raw, tr = run
    k = int(np.searchsorted(tr.t, 10.0))  # 2 s after the ramp: still at 5 cm/s, Xi 6e-3
    cfg = config_from_dict(_in_units(raw, c))
    assert RUN_END not in [lab for lab, _ in checks._equilibria(cfg, _scaled(tr, cfg, k, c))]


def _moments(mu, C) -> np.ndarray:
    mx, my = mu
    return np.array([mx, my, C[0, 0] + mx * mx, C[0, 1] + mx * my, C[1, 1] + my * my])


def test_settled_speed_and_shape_boundaries(run):
    """Just inside and just outside each threshold (metres)."""
    raw, tr = run
    cfg = config_from_dict(_in_units(raw, 1.0))
    ell = float(np.sqrt(3.0 + 3.0))  # a1* + a2* = 6 m²
    f_star = np.asarray(cfg.reference.waypoints[-1].f, dtype=float)
    mu, C = f_star[:2], hyswarm.moments.covariance(f_star)
    base = _scaled(tr, cfg, tr.t.size, 1.0)
    assert checks.settled(cfg, base)
    v_lim = checks.SETTLE_DRIFT * ell / float(tr.t[-1])
    d_mu = checks.SETTLE_RTOL * ell
    d_c = checks.SETTLE_RTOL * ell**2
    still = base.v.copy()
    still[-1] = 0.0
    for factor, want in ((0.99, True), (1.01, False)):
        v = still.copy()
        v[-1, 7] = [0.6 * factor * v_lim, 0.8 * factor * v_lim]  # one agent's speed
        assert checks.settled(cfg, SimpleNamespace(**{**vars(base), "v": v})) is want
        shifts = (_moments(mu + [0.0, factor * d_mu], C),  # centre off by that many metres
                  _moments(mu, C + [[0.0, factor * d_c], [factor * d_c, 0.0]]))  # covariance
        for f_end in shifts:
            f = base.f.copy()
            f[-1] = f_end
            assert checks.settled(cfg, SimpleNamespace(**{**vars(base), "f": f, "v": still})) is want


def test_biased_equilibrium_needs_only_the_speed(run):
    raw, tr = run
    raw = {**raw, "estimator": {"kind": "pi", "gamma": 1.0}}
    cfg = config_from_dict(_in_units(raw, 1.0))
    base = _scaled(tr, cfg, tr.t.size, 1.0)
    f = base.f.copy()
    f[-1, 0] += 1.0  # a biased end: f != f* by a metre
    assert checks.settled(cfg, SimpleNamespace(**{**vars(base), "f": f}))
    gamma0 = config_from_dict(_in_units({**raw, "estimator": {"kind": "pi", "gamma": 0.0}}, 1.0))
    assert not checks.settled(gamma0, SimpleNamespace(**{**vars(base), "f": f}))
