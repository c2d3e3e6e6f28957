"""verify-certificate re-checks a radius network's λ2 premise (Fiedler's 2(1 - cos(pi/n))) in
exact rationals, standard library only."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from hyswarm import _toml
from hyswarm.certificates.portable import _with_fiedler_premise, check_bound
from hyswarm.certificates.rigorous_checks import psi_certificate, psi_exact
from hyswarm.rigorous.bounds import path_lambda2_lower, sin_lower
from hyswarm.rigorous.certificate import FORMAT, CertificateError, verify

ROOT = Path(__file__).resolve().parents[1]
N = 20


@pytest.fixture(scope="module")
def radius_cfg(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sims/formation_pass.toml on a radius network, Delta above the threshold at Fiedler's
    bound: 35^2 / (4 (1+nu) lambda2) = 2490 with lambda2 = 2(1 - cos(pi/20)) = 0.0246."""
    import tomllib

    doc = tomllib.loads((ROOT / "sims" / "formation_pass.toml").read_text())
    doc["network"] = {"topology": "radius", "radius": 100.0}
    doc["gains"]["Delta"] = [5000.0, 5000.0, 0.0, 0.0, 0.0]
    path = tmp_path_factory.mktemp("fiedler") / "radius.toml"
    path.write_text(_toml.dumps(doc))
    return path


def _cert(path: Path, lam2: Fraction, *, premise: int | None) -> dict:
    """A psi_decrease certificate of the config at ``path`` proved at ``lam2``."""
    from hyswarm import load_config
    from hyswarm.certificates.portable import _gains
    from hyswarm.rigorous.certificate import config_sha256

    cfg = load_config(path)
    ex = psi_exact(cfg.gains.Delta, cfg.gains.Gamma, float(cfg.gains.nu), lam2)
    assert ex.proved
    payload = psi_certificate(ex)
    payload = _with_fiedler_premise(payload, premise) if premise else payload
    conf = {"name": cfg.name, "sha256": config_sha256(cfg.raw), "gains": _gains(cfg)}
    return {"format": FORMAT, "check": "gains.psi_decrease", "evidence": "interval",
            "config": conf, **payload}  # fmt: skip


def test_fiedler_bound_is_below_and_tight() -> None:
    for n in (2, 3, 20, 10**4, 10**9):
        q = path_lambda2_lower(n)
        true = 4 * np.sin(np.pi / (2 * n)) ** 2
        assert float(q) <= true and float(q) >= true * (1 - 1e-11)
    assert sin_lower(Fraction(1)) < Fraction(np.sin(1.0)) * (1 + Fraction(1, 10**15))
    with pytest.raises(ValueError):
        path_lambda2_lower(1)


def test_the_premise_is_written_and_re_checked(radius_cfg: Path) -> None:
    good = _cert(radius_cfg, path_lambda2_lower(N), premise=N)
    assert good["data"]["lam2_premise"] == {"fiedler_n": N}
    assert "Fiedler, re-checked" in verify(good)


def test_a_tampered_lambda2_premise_is_rejected(radius_cfg: Path) -> None:
    """lam2_lower raised to twice Fiedler's bound, Q_i refactored so the factors are valid: the
    claim 'lambda2 >= lam2_lower for every connected graph on 20 nodes' is false (the path)."""
    forged = _cert(radius_cfg, 2 * path_lambda2_lower(N), premise=None)
    verify(forged)  # without a premise the claim is only conditional
    forged["data"]["lam2_premise"] = {"fiedler_n": N}
    with pytest.raises(CertificateError, match="lam2_lower.*Fiedler"):
        verify(forged)
    for bad in ({"fiedler_n": 1}, {"fiedler_n": "20"}, {"fiedler_n": True}, [N]):
        forged["data"]["lam2_premise"] = bad
        with pytest.raises(CertificateError, match="lam2_premise"):
            verify(forged)


def test_a_premise_for_another_n_is_rejected_with_the_config(radius_cfg: Path) -> None:
    """fiedler_n = 3 (a larger bound) verifies alone; --config's 20 agents reject it."""
    cert = _cert(radius_cfg, path_lambda2_lower(N), premise=N)
    check_bound(cert, radius_cfg)  # the right n: bound to the config
    cert["data"]["lam2_premise"] = {"fiedler_n": 3}
    verify(cert)
    with pytest.raises(CertificateError, match="lam2_premise"):
        check_bound(cert, radius_cfg)


def test_the_premise_is_re_checked_without_numpy_or_flint(radius_cfg: Path, tmp_path: Path) -> None:
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps(_cert(radius_cfg, path_lambda2_lower(N), premise=N)))
    forged = _cert(radius_cfg, 2 * path_lambda2_lower(N), premise=None)
    forged["data"]["lam2_premise"] = {"fiedler_n": N}
    bad.write_text(json.dumps(forged))
    code = textwrap.dedent(
        f"""
        import importlib.util, sys
        for mod in ("numpy", "numpy.linalg", "scipy", "cvxpy", "hyswarm", "flint"):
            sys.modules[mod] = None
        spec = importlib.util.spec_from_file_location(
            "rig", {str(ROOT / "hyswarm" / "rigorous" / "__init__.py")!r},
            submodule_search_locations=[{str(ROOT / "hyswarm" / "rigorous")!r}])
        rig = importlib.util.module_from_spec(spec)
        sys.modules["rig"] = rig
        spec.loader.exec_module(rig)
        from rig.certificate import CertificateError, verify_file
        print(verify_file({str(good)!r}))
        try:
            verify_file({str(bad)!r})
        except CertificateError as exc:
            print("REJECTED", exc)
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert "Fiedler, re-checked" in r.stdout and "REJECTED data.lam2_lower" in r.stdout


def test_every_certificate_of_a_radius_network_verifies_against_its_config(
    radius_cfg: Path, tmp_path: Path
) -> None:
    """`hyswarm check`'s certificates of a radius network rest on one premise, Fiedler's bound
    for every connected graph on n agents; the estimator_modes one used the initial graph's
    lambda2 (above that bound), so ``verify-certificate --config`` rejected it."""
    from hyswarm import load_config
    from hyswarm.certificates import run_checks
    from hyswarm.certificates.portable import write_certificates
    from hyswarm.rigorous.certificate import verify_file

    cfg = load_config(radius_cfg)
    checks = run_checks(cfg)
    paths = write_certificates(checks, cfg, tmp_path / "certs")
    kinds = {json.loads(p.read_text())["kind"]: p for p in paths}
    assert {"estimator_modes", "psi_decrease"} <= set(kinds)
    for p in paths:
        verify_file(p, config=radius_cfg)
    modes = json.loads(kinds["estimator_modes"].read_text())
    assert Fraction(modes["data"]["lam2_lower"]) <= path_lambda2_lower(N)
    assert modes["data"]["lam2_premise"] == {"fiedler_n": N}
