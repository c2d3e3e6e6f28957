"""Portable certificates: written for every sims/ config, re-checked without solver or numpy."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hyswarm import load_config
from hyswarm.certificates import run_checks
from hyswarm.certificates.portable import certificate_payloads, rigorous, write_certificates
from hyswarm.rigorous.certificate import CertificateError, verify, verify_file
from hyswarm.verdict import Check

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted([*ROOT.glob("sims/*.toml"), *ROOT.glob("sims/examples/*.toml")])


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    base = tmp_path_factory.mktemp("certs")
    for path in CONFIGS:
        cfg = load_config(path)
        checks = run_checks(cfg)
        proofs = [c for c in checks if c.is_proof and certificate_payloads(c)]
        files = write_certificates(checks, cfg, base / path.stem)
        assert len(files) >= len(proofs)
        out[path.stem] = files
    return out


def test_every_sims_config_with_a_proof_writes_files_that_verify(
    written: dict[str, list[Path]],
) -> None:
    assert len(written) == len(CONFIGS) >= 5
    kinds = set()
    for stem, files in written.items():
        assert files, f"{stem}: no certificate written"
        src = next(p for p in CONFIGS if p.stem == stem)
        for f in files:
            assert "verified" not in verify_file(f, config=src)  # returns the claim
            kinds.add(json.loads(f.read_text())["kind"])
    # every kind of certificate is exercised by the shipped scenarios
    assert kinds >= {
        "psi_decrease", "lambda2", "lambda_max", "covariance", "lyapunov", "estimator_modes"
    }  # fmt: skip


def test_certificate_is_bound_to_its_config(written: dict[str, list[Path]]) -> None:
    f = next(p for p in written["paper_fig4_7_certified"] if p.name == "gains.psi_decrease.json")
    with pytest.raises(CertificateError, match="sha256"):
        verify_file(f, config=ROOT / "sims" / "paper_fig4_7.toml")


def _corrupt(path: Path, tmp: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    cert = json.loads(path.read_text())
    edit(cert)
    out = tmp / ("bad_" + path.name)
    out.write_text(json.dumps(cert))
    return out


@pytest.mark.parametrize(
    ("name", "edit", "message"),
    [
        ("gains.psi_decrease.json",
         lambda c: c["data"]["factors"][0]["D"].__setitem__(0, "25"), "L D L^T"),
        ("gains.psi_decrease.json",
         lambda c: c["data"]["Gamma"][0].__setitem__(0, "41"), "Gamma"),
        ("gains.psi_decrease.json",
         lambda c: c["data"].__setitem__("lam2_lower", "21"), "L D L^T"),
        ("spectral.lambda2.json", lambda c: c["data"].__setitem__("tau", "20"), "inertia"),
        ("spectral.lambda_max.json", lambda c: c["data"].__setitem__("tau", "19"), "definite"),
        ("reference.realisable_2.json", lambda c: c["data"]["f"].__setitem__(4, "289"), "D"),
        ("avoidance.cqlf.json",
         lambda c: c["data"]["A"][0][3].__setitem__(3, "10"), "L D L^T"),
        ("estimator.modes_lyapunov.json",
         lambda c: c["data"].__setitem__("lam2_lower", "0"), "must be > 0"),
        # a billion-digit integer: the verifier used to hang building it
        ("spectral.lambda2.json",
         lambda c: c["data"].__setitem__("tau", "1e999999999"), "at most 4096 digits"),
    ],
)  # fmt: skip
def test_corrupted_entry_is_rejected_with_exit_1(
    written: dict[str, list[Path]],
    tmp_path: Path,
    name: str,
    edit,
    message: str,  # type: ignore[no-untyped-def]
) -> None:
    src = next(p for p in written["paper_fig4_7_certified"] if p.name == name)
    bad = _corrupt(src, tmp_path, edit)
    with pytest.raises(CertificateError, match=re.escape(message)):
        verify(json.loads(bad.read_text()))
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "verify-certificate", str(bad)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 1
    assert r.stderr.startswith("REJECTED") and len(r.stderr.strip().splitlines()) == 1
    ok = subprocess.run(
        [sys.executable, "-m", "hyswarm", "verify-certificate", str(src)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr


def test_unreadable_file_is_bad_input(tmp_path: Path) -> None:
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "verify-certificate", str(bad)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and "cannot read" in r.stderr


def test_verifier_runs_without_numpy_scipy_cvxpy(written: dict[str, list[Path]]) -> None:
    # load hyswarm/rigorous as a standalone package with numpy (hence numpy.linalg), scipy,
    # cvxpy and the rest of hyswarm blocked: the verifier trusts no solver and no LAPACK
    files = [str(f) for fs in written.values() for f in fs]
    code = textwrap.dedent(
        f"""
        import importlib.util, json, sys
        for mod in ("numpy", "numpy.linalg", "scipy", "cvxpy", "hyswarm", "clarabel"):
            sys.modules[mod] = None
        spec = importlib.util.spec_from_file_location(
            "rig", {str(ROOT / "hyswarm" / "rigorous" / "__init__.py")!r},
            submodule_search_locations=[{str(ROOT / "hyswarm" / "rigorous")!r}])
        rig = importlib.util.module_from_spec(spec)
        sys.modules["rig"] = rig
        spec.loader.exec_module(rig)
        from rig.certificate import verify_file
        files = json.loads(sys.argv[1])
        for f in files:
            verify_file(f)
        bad = [m for m in ("numpy", "scipy", "cvxpy") if sys.modules.get(m) is not None]
        print(len(files), bad)
        """
    )
    r = subprocess.run(
        [sys.executable, "-c", code, json.dumps(files)], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(len(files)), "[]"]


def test_rigorous_turns_floating_point_passes_inconclusive() -> None:
    checks = [
        Check("a", "t", "pass", 1.0, "d", evidence="floating-point"),
        Check("b", "t", "pass", 1.0, "d", evidence="exact"),
        Check("c", "t", "pass", 1.0, "d", evidence="interval"),
        Check("d", "t", "pass", 1.0, "d", evidence="sampled"),
        Check("sim", "t", "pass", 1.0, "d", evidence="simulation"),  # not a certificate
        Check("e", "t", "fail", -1.0, "d", evidence="floating-point"),
    ]
    out = {c.id: c.status for c in rigorous(checks, ["a", "b", "c", "d", "e"])}
    assert out == {"a": "inconclusive", "b": "pass", "c": "pass", "d": "inconclusive",
                   "sim": "pass", "e": "fail"}  # fmt: skip


@pytest.mark.parametrize("name", ["paper_fig4_7_certified", "formation_pass"])
def test_every_certificate_pass_is_a_proof(name: str) -> None:
    cfg = load_config(ROOT / "sims" / f"{name}.toml")
    checks = run_checks(cfg)
    passes = [c for c in checks if c.status == "pass"]
    assert passes and all(c.is_proof for c in passes), [
        (c.id, c.evidence) for c in passes if not c.is_proof
    ]


TINY = """
name = "tiny"
[swarm]
n = 4
initial = { kind = "random", box = [-1.0, 1.0], seed = 2, min_separation = 0.3 }
[network]
topology = "complete"
[estimator]
kind = "pi"
gamma = 0.0
[gains]
B = 2.0
Delta = 0.0
Gamma = 2.0
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [0.0, 0.0], a1 = 0.5, a2 = 0.3, theta = 0.0 }]
[sim]
t_end = 2.0
max_step = 0.01
"""


def test_validate_rigorous_writes_certificates_that_verify(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out, certs = tmp_path / "out.json", tmp_path / "certs"
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "validate", "--quick", "--rigorous",
         "--certificates", str(certs), "--json", str(out), str(cfg)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode in (0, 1, 3), r.stderr
    res = json.loads(out.read_text())
    assert res["meta"]["rigorous"] is True
    ids = set(res["meta"]["certificate_ids"])
    cert_checks = [c for c in res["checks"] if c["id"] in ids]
    # Gamma = (1+nu)I, Delta = 0: the boundary design is proved, under --rigorous too
    (psi,) = [c for c in cert_checks if c["id"] == "gains.psi_decrease"]
    assert (psi["status"], psi["evidence"]) == ("pass", "exact")
    assert all(c["evidence"] in ("exact", "interval") for c in cert_checks if c["status"] == "pass")
    files = [Path(p) for p in res["meta"]["certificate_files"]]
    assert {p.name for p in files} >= {"gains.psi_decrease.json", "spectral.lambda2.json"}
    for p in files:
        verify_file(p, config=cfg)
    assert "proofs)" in r.stdout.splitlines()[-1]


def test_validate_certificates_dir_that_is_a_file_is_bad_input(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "validate", "--quick", "--certificates", str(blocker),
         str(cfg)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and "--certificates" in r.stderr


@pytest.mark.parametrize(
    ("name", "edit"),
    [
        ("gains.psi_decrease.json", ("Gamma = [40.0, 40.0, 5.0, 5.0, 5.0]",
                                     "Gamma = [400.0, 400.0, 50.0, 50.0, 50.0]")),
        ("spectral.lambda2.json", ('topology = "complete"', 'topology = "cycle"')),
        ("spectral.lambda_max.json", ('topology = "complete"', 'topology = "cycle"')),
        ("reference.realisable_0.json", ("mu = [0.0, 0.0], a1 = 3.0", "mu = [0.0, 0.0], a1 = 3.5")),
        ("estimator.modes_lyapunov.json", ('kind = "pi"', 'kind = "dynamic"')),
        ("avoidance.cqlf.json", ("k_brake = 1.0", "k_brake = 0.001")),
    ],
)  # fmt: skip
def test_certificate_rebound_to_another_config_is_rejected(
    written: dict[str, list[Path]], tmp_path: Path, name: str, edit: tuple[str, str]
) -> None:
    # forgery: formation_pass's certificate with config.sha256 rewritten to that of a config
    # with 10x Gamma / a 20-cycle (lambda2 = 0.098, not > 19.99) / another waypoint / another
    # estimator.  Main verified all five against the other config ("(19) holds", exit 0):
    # the sha256 is written by whoever writes the file, so it binds nothing by itself.
    import tomllib

    from hyswarm.rigorous.certificate import config_sha256

    text = (ROOT / "sims" / "formation_pass.toml").read_text()
    assert edit[0] in text
    other = tmp_path / "other.toml"
    other.write_text(text.replace(edit[0], edit[1], 1))
    src = next(p for p in written["formation_pass"] if p.name == name)
    verify_file(src, config=ROOT / "sims" / "formation_pass.toml")  # the honest binding holds
    cert = json.loads(src.read_text())
    cert["config"]["sha256"] = config_sha256(tomllib.loads(other.read_text()))
    forged = tmp_path / name
    forged.write_text(json.dumps(cert))
    with pytest.raises(CertificateError, match=r"data\.\w+: is not"):
        verify_file(forged, config=other)
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "verify-certificate", "--config", str(other),
         str(forged)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 1 and r.stderr.startswith("REJECTED"), r.stderr


def test_psi_certificate_with_an_asymmetric_gamma_is_rejected(
    written: dict[str, list[Path]],
) -> None:
    # forgery: Gamma[0][1] = 0.1, Gamma[1][0] = 0 in formation_pass's certificate (and in its
    # config.gains copy), Q_i rebuilt and refactored exactly: Q_i is PSD and main verified
    # "(19) holds", but Q_i is the matrix of dPsi/dt only for a symmetric Gamma
    from fractions import Fraction

    from hyswarm.rigorous.certificate import factor_payload, psi_matrix
    from hyswarm.rigorous.exact import ldl_psd

    src = next(p for p in written["formation_pass"] if p.name == "gains.psi_decrease.json")
    cert = json.loads(src.read_text())
    d = cert["data"]
    d["Gamma"][0][1] = "1/10"
    cert["config"]["gains"]["Gamma"][0][1] = 0.1
    q = psi_matrix([[Fraction(x) for x in r] for r in d["Delta"][0]],
                   [[Fraction(x) for x in r] for r in d["Gamma"]], Fraction(d["nu"]),
                   Fraction(d["lam2_lower"]), Fraction(d["eps"]))  # fmt: skip
    res = ldl_psd(q)
    assert res.psd  # the forged Q_i is PSD: only the symmetry of Gamma can reject it
    d["factors"] = [factor_payload(res)]
    with pytest.raises(CertificateError, match="not symmetric"):
        verify(cert)


def test_psi_certificate_on_a_false_lambda2_premise_is_rejected(
    written: dict[str, list[Path]], tmp_path: Path
) -> None:
    # forgery: formation_pass with Delta_mu = 1.0 (exact threshold M^TM/(4(1+nu)lambda2) =
    # 35^2/400 = 3.06: (19) fails), certificate claiming lam2_lower = 1000 for its K20
    # (lambda2 = 20); Q_i refactored exactly, PSD.  Main verified it against that config
    # ("(19) holds", exit 0): the premise was never compared with the config's graph.
    import tomllib
    from fractions import Fraction

    from hyswarm.rigorous.certificate import config_sha256, factor_payload, psi_matrix
    from hyswarm.rigorous.exact import ldl_psd

    text = (ROOT / "sims" / "formation_pass.toml").read_text()
    old = "Delta = [3.83, 3.83, 0.0, 0.0, 0.0]"
    assert old in text
    other = tmp_path / "weak.toml"
    other.write_text(text.replace(old, "Delta = [1.0, 1.0, 0.0, 0.0, 0.0]"))
    src = next(p for p in written["formation_pass"] if p.name == "gains.psi_decrease.json")
    cert = json.loads(src.read_text())
    d = cert["data"]
    dl = [[Fraction(int(i == j and i < 2)) for j in range(5)] for i in range(5)]
    d["Delta"] = [[[str(x) for x in r] for r in dl]]
    d["lam2_lower"] = "1000"
    q = psi_matrix(dl, [[Fraction(x) for x in r] for r in d["Gamma"]], Fraction(d["nu"]),
                   Fraction(1000), Fraction(d["eps"]))  # fmt: skip
    res = ldl_psd(q)
    assert res.psd
    d["factors"] = [factor_payload(res)]
    cert["config"]["gains"]["Delta"] = [[[float(x) for x in r] for r in dl]] * 20
    cert["config"]["sha256"] = config_sha256(tomllib.loads(other.read_text()))
    forged = tmp_path / "psi.json"
    forged.write_text(json.dumps(cert))
    verify(cert)  # self-consistent: Q_i >= 0 given lambda2 >= 1000
    with pytest.raises(CertificateError, match="lam2_lower = 1000: not a lambda2 lower bound"):
        verify_file(forged, config=other)


@pytest.mark.parametrize("body", ["[1, 2]", "DATA"])
def test_malformed_certificate_with_config_is_rejected_not_a_crash(
    tmp_path: Path, body: str
) -> None:
    # with --config, a JSON list (or a certificate whose data is a list) crashed with
    # AttributeError: exit 3 "internal error" for a file that is simply not a certificate
    import tomllib

    from hyswarm.rigorous.certificate import FORMAT, config_sha256

    cfg = ROOT / "sims" / "formation_pass.toml"
    sha = config_sha256(tomllib.loads(cfg.read_text()))
    bad = tmp_path / "bad.json"
    bad.write_text(body if body != "DATA" else json.dumps(
        {"format": FORMAT, "kind": "lambda2", "config": {"sha256": sha}, "data": [1]}))
    r = subprocess.run(
        [sys.executable, "-m", "hyswarm", "verify-certificate", "--config", str(cfg), str(bad)],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 1 and r.stderr.startswith("REJECTED"), r.stderr
    assert "internal error" not in r.stderr
