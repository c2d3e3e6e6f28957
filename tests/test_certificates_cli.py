"""Tests for ``hyswarm check`` (hyswarm.certificates.cli_main / run_checks)."""

from __future__ import annotations

import json
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from hyswarm import load_config
from hyswarm.certificates import cli_main, run_checks
from hyswarm.errors import ConfigError

GOOD = """
name = "good"
[swarm]
n = 6
initial = { kind = "random", box = [-2.0, 2.0], seed = 3, min_separation = 0.3 }
[network]
topology = "complete"
[estimator]
kind = "pi"
gamma = 0.0
[gains]
B = 2.0
Delta = 0.0
Gamma = [2.0, 2.0, 2.0, 2.0, 2.0]
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 2.0, a2 = 1.0, theta = 0.0 }]
[sim]
t_end = 1.0
max_step = 0.01
"""


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_config_passes_and_writes_json(tmp_path: Path) -> None:
    cfg = _write(tmp_path, GOOD)
    out = tmp_path / "out.json"
    code = cli_main(Namespace(config=str(cfg), json=str(out)))
    doc = json.loads(out.read_text())
    statuses = {c["id"]: c["status"] for c in doc["checks"]}
    assert code == 0, statuses
    assert doc["verdict"] == "pass"
    for key in (
        "spectral.lambda2",
        "reference.realisable[0]",
        "estimator.modes_lyapunov",
        "gains.psi_decrease",
        "estimator.mean_mode",
    ):
        assert key in statuses


def test_gamma_not_one_plus_nu_without_delta_fails(tmp_path: Path) -> None:
    cfg = _write(
        tmp_path,
        GOOD.replace("Gamma = [2.0, 2.0, 2.0, 2.0, 2.0]", "Gamma = [1.0, 1.0, 0.5, 0.5, 0.5]"),
    )
    checks = {c.id: c for c in run_checks(load_config(cfg))}
    assert checks["gains.psi_decrease"].status == "fail"
    assert cli_main(Namespace(config=str(cfg), json=None)) == 1


def test_radius_ramp_config_switching_fail(tmp_path: Path) -> None:
    text = GOOD.replace('topology = "complete"', 'topology = "radius"\nradius = 10.0')
    text = text.replace("n = 6", "n = 20").replace('kind = "pi"', 'kind = "ramp"\nalpha = 1.0')
    checks = {c.id: c for c in run_checks(load_config(_write(tmp_path, text)))}
    assert checks["estimator.switching_cqlf"].status == "fail"
    assert checks["gains.psi_decrease"].status == "inconclusive"


def test_missing_file_is_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        cli_main(Namespace(config=str(tmp_path / "nope.toml"), json=None))


def test_avoidance_section_adds_the_mode_cqlf(tmp_path: Path) -> None:
    text = (
        GOOD
        + """
[avoidance]
r_s = 2.0
alpha_s_deg = 60.0
k_gyro = 1.0
k_brake = 0.5
agents_as_obstacles = true
safety_radius = 0.1
obstacles = [{ kind = "circle", center = [8.0, 8.0], radius = 1.0 }]
"""
    )
    checks = {c.id: c for c in run_checks(load_config(_write(tmp_path, text)))}
    chk = checks["avoidance.cqlf"]
    assert chk.status == "pass"
    assert chk.data["d_min"] == 0.1
    assert len(chk.data["points"]) == 5


def test_radius_network_gain_check_does_not_trust_the_initial_graph(tmp_path: Path) -> None:
    # Delta = 0.5 I dominates the cross term for the initial (complete, lambda2 = 6) graph, but
    # not for a connected graph the radius network may become (path: lambda2 = 0.27 needs
    # Delta >= M^T M / (4 (1 + nu) lambda2) = 1.05 I): no pass on the initial lambda2 alone.
    base = GOOD.replace("Gamma = [2.0, 2.0, 2.0, 2.0, 2.0]", "Gamma = [1.0, 1.0, 0.5, 0.5, 0.5]")
    base = base.replace("Delta = 0.0", "Delta = 0.5")
    fixed = {c.id: c for c in run_checks(load_config(_write(tmp_path, base, "a.toml")))}
    assert fixed["gains.psi_decrease"].status == "pass"
    text = base.replace('topology = "complete"', 'topology = "radius"\nradius = 10.0')
    checks = {c.id: c for c in run_checks(load_config(_write(tmp_path, text, "b.toml")))}
    assert checks["spectral.lambda2"].status == "pass"  # initially complete
    assert checks["gains.psi_decrease"].status == "inconclusive"
    np.testing.assert_allclose(
        checks["gains.psi_decrease"].data["lam2_lower"], 2 * (1 - np.cos(np.pi / 6)), rtol=1e-12
    )


def test_uncertified_lambda2_is_not_read_as_disconnected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Large-n path (eigenvalue interval instead of the dense spectrum): when the lambda2
    # certificate is merely inconclusive the estimator modes must not "fail" as disconnected.
    import dataclasses

    import hyswarm.certificates as C

    real = C.lambda2_check

    def uncertified(lap, **kw):  # type: ignore[no-untyped-def]
        return dataclasses.replace(real(lap, **kw), status="inconclusive")

    monkeypatch.setattr(C, "DENSE_SPECTRUM_MAX", 3)
    monkeypatch.setattr(C, "lambda2_check", uncertified)
    checks = {c.id: c for c in run_checks(load_config(_write(tmp_path, GOOD)))}
    assert checks["spectral.lambda2"].status == "inconclusive"
    assert checks["estimator.modes_lyapunov"].status == "pass"
    lo = checks["estimator.modes_lyapunov"].data["eigenvalues"][0]
    np.testing.assert_allclose(lo, 2 * (1 - np.cos(np.pi / 6)), rtol=1e-12)
