"""gains.psi_decrease with the weight P of Psi_P = V + sum e_i^T P e_i (gains.P)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hyswarm.certificates import run_checks
from hyswarm.certificates.gain_condition import gain_condition_check, gain_condition_weighted
from hyswarm.certificates.portable import write_certificates
from hyswarm.config import config_from_dict
from hyswarm.rigorous.certificate import CertificateError, verify

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "sims" / "paper_fig4_7.toml"
G = np.diag([40.0, 40.0, 0.05, 0.05, 0.05])  # the paper scenario's Gamma
L4 = 4 * np.eye(4) - np.ones((4, 4))  # complete graph on 4 nodes, lambda2 = 4
P0 = np.array([[0.0, 0.0], [1.0, 0.5], [-0.7, 1.2], [0.3, -1.1]])


def _paper(p_line: str | None) -> dict:
    text = PAPER.read_text()
    if p_line is not None:
        text = text.replace("\nnu = 1.0", f"\nnu = 1.0\n{p_line}", 1)
        assert p_line in text
    return tomllib.loads(text)


def _psi_check(raw: dict):
    cfg = config_from_dict(raw, source=str(PAPER))
    return cfg, next(c for c in run_checks(cfg) if c.id == "gains.psi_decrease")


def test_paper_gains_certified_with_p_gamma_not_with_the_papers_psi() -> None:
    _, paper = _psi_check(_paper(None))
    assert paper.status != "pass"  # Delta = 0 with Gamma != (1+nu)I: the paper's Psi fails
    assert "lyapunov" not in paper.data
    _, c = _psi_check(_paper('P = "Gamma"'))
    assert c.status == "pass" and c.evidence == "exact"
    assert "P = Gamma" in c.detail and c.data["lyapunov"] == "Psi with P = Gamma"


def test_p_just_beyond_gamma_with_zero_delta_does_not_pass() -> None:
    # P = (1 + 1e-9) Gamma: the cross term 2 e^T(P - Gamma)y is tiny but Delta = 0 cannot dominate it
    d = np.zeros((5, 5))
    ok = gain_condition_check(d, G, 4.0, nu=1.0, P=G, p=P0, L=L4, B=np.eye(2))
    bad = gain_condition_check(d, G, 4.0, nu=1.0, P=(1 + 1e-9) * G, p=P0, L=L4, B=np.eye(2))
    assert ok.status == "pass"
    assert bad.status in ("fail", "inconclusive")
    assert bad.data["exact"]["status"] == "not_psd"


def test_weighted_threshold_is_sharp() -> None:
    """P = 2I, Gamma = I: Q >= 0 iff Delta >= (P-G)^2/(2(2 lambda2 P - eta)) -> (P-G)^2/(8 lambda2)
    as eta -> 0; at the threshold + 1e-3 it passes, 1e-3 below it it does not."""
    Gm, Pm, lam2 = np.eye(5), 2.0 * np.eye(5), 4.0
    thr = (Pm - Gm) @ (Pm - Gm) / (4 * lam2 * 2.0)  # K^2 / (2 * 2 lam2 p), p = 2
    above = gain_condition_check(thr * 1.001, Gm, lam2, nu=1.0, P=Pm)
    below = gain_condition_check(thr * 0.999, Gm, lam2, nu=1.0, P=Pm, p=P0, L=L4, B=np.eye(2))
    assert above.status == "pass"
    assert below.status != "pass" and below.data["exact"]["status"] == "not_psd"


def test_p_equal_papers_weight_agrees_with_the_default_path() -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        a = rng.normal(size=(5, 5))
        Gm = a @ a.T + 0.5 * np.eye(5)
        nu = float(rng.uniform(0.2, 2.0))
        D = 2.0 * rng.uniform(0.5, 3.0) * np.eye(5)
        r0 = gain_condition_check(D, Gm, 3.0, nu=nu)
        r1 = gain_condition_weighted(D, Gm, (1 + nu) * np.eye(5), 3.0)
        assert (r0.status == "pass") == (r1.status == "pass")


def test_certificate_carries_p_and_verifies(tmp_path: Path) -> None:
    cfg, c = _psi_check(_paper('P = "Gamma"'))
    files = write_certificates([c], cfg, tmp_path)
    assert len(files) == 1
    cert = json.loads(files[0].read_text())
    assert cert["config"]["gains"]["P"] == "Gamma" and "P" in cert["data"]
    assert "Psi_P" in verify(cert)
    bad = json.loads(files[0].read_text())
    bad["data"]["P"][0][0] = str(2 * float(bad["data"]["P"][0][0]))  # not config's P any more
    with pytest.raises(CertificateError, match="data.P"):
        verify(bad)
    gone = json.loads(files[0].read_text())
    del gone["config"]["gains"]["P"]  # a certificate about Psi_P for a config about the paper's Psi
    with pytest.raises(CertificateError, match="data.P"):
        verify(gone)



def test_certificate_bound_to_config_checks_the_weight(tmp_path: Path) -> None:
    from hyswarm.certificates.portable import check_bound

    raw = _paper('P = "Gamma"')
    cfg, c = _psi_check(raw)
    (f,) = write_certificates([c], cfg, tmp_path / "c")
    cert = json.loads(f.read_text())
    from hyswarm import _toml

    with_p = tmp_path / "with_p.toml"
    with_p.write_text(_toml.dumps(raw))
    check_bound(cert, with_p)  # the config it was made for
    without = tmp_path / "without_p.toml"
    without.write_text(PAPER.read_text())  # same gains, the paper's Psi
    with pytest.raises(CertificateError, match="data.P"):
        check_bound(cert, without)
