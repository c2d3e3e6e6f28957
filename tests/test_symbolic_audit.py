"""hyswarm prove: the audit runner, its CLI contract and the proofs/ scripts."""

import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from hyswarm.errors import ConfigError
from hyswarm.symbolic import audit, cli_main, obligation_ids, run_audit
from hyswarm.symbolic._spec import Outcome, Spec

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ["section3_moments", "section4_consensus", "section5_lyapunov", "section6_hybrid"]

# The audit's conclusions (what the derivations and counterexamples establish).  A change in the
# code that flips one of these must be looked at, not just re-recorded.
EXPECTED = {
    "eq6": "conditional",
    "sec4.static": "proved",
    "eq14.jacobi": "proved",
    "eq15": "conditional",
    "eq18.radial": "conditional", "eq8": "proved", "eq9": "proved", "eq10": "conditional",
    "eq11": "refuted", "eq12": "refuted", "eq13.tf": "proved", "eq13.steady": "conditional",
    "Hez.spectral": "proved", "Hez.hurwitz": "proved", "Hez.steady": "conditional",
    "eq14.derivation": "proved", "eq14.input": "refuted", "eq17.form": "proved",
    "eq17.mean": "conditional", "eq17.bias": "refuted", "eq16.gradient": "proved",
    "eq19.psidot": "proved", "eq19": "refuted", "eq19.condition": "conditional",
    "eq19.delta_free": "conditional",
    "eq19.delta0": "refuted", "eq19.gamma": "refuted", "eq19.ramp": "refuted",
    "eq19.sumw": "refuted", "eq22.skew": "proved", "eq22.brake": "proved", "eq23": "conditional",
    "eq24": "conditional", "eq22.clf": "conditional", "hybrid.switching": "conditional",
}  # fmt: skip


@pytest.fixture(scope="module")
def certificates(tmp_path_factory) -> dict:
    """Run the four proofs/ scripts (in parallel) and read back their certificates."""
    out = tmp_path_factory.mktemp("certs")
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    procs = {
        name: subprocess.Popen(
            [sys.executable, str(ROOT / "proofs" / f"{name}.py"), "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=out,
        )  # fmt: skip
        for name in SCRIPTS
    }
    # the whole audit once more, with two BLAS threads (different rounding in eigh, matmul)
    procs["blas2"] = subprocess.Popen(
        [sys.executable, "-m", "hyswarm.cli", "prove", "--json", str(out / "blas2.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**env, "OPENBLAS_NUM_THREADS": "2"}, cwd=out,
    )  # fmt: skip
    runs = {name: (p.wait(timeout=300), *p.communicate()) for name, p in procs.items()}
    return {"out": out, "runs": runs, "wall": time.perf_counter() - t0}


@pytest.mark.parametrize("name", SCRIPTS)
def test_proof_script_runs_and_writes_certificate(certificates, name) -> None:
    rc, stdout, stderr = certificates["runs"][name]
    assert rc == 0, stderr
    doc = json.loads((certificates["out"] / f"{name}.json").read_text())
    tex = (certificates["out"] / f"{name}.tex").read_text()
    assert doc["obligations"], name
    for o in doc["obligations"]:
        assert o["status"] in ("proved", "refuted", "conditional")
        assert f"[{o['id']}]" in stdout and f"verdict: {o['status'].upper()}" in stdout
        assert rf"\paragraph{{{o['id'].replace('_', chr(92) + '_')} " in tex


def test_every_obligation_reaches_its_expected_status(certificates) -> None:
    got = {}
    for name in SCRIPTS:
        for o in json.loads((certificates["out"] / f"{name}.json").read_text())["obligations"]:
            got[o["id"]] = o
    assert set(got) == set(obligation_ids()) == set(EXPECTED)
    assert {k: v["status"] for k, v in got.items()} == EXPECTED
    for o in got.values():
        assert o["source"].startswith(("eq.", "sec."))
        if o["status"] == "conditional":
            assert o["condition"]
        if o["status"] == "refuted":
            assert "counterexample" in o["data"] or "Counterexample" in o["detail"]
        # a numeric experiment that disagrees with the derivation is a defect, not a status
        assert o["data"]["discrepancies"] == [], (o["id"], o["data"]["discrepancies"])


def test_statuses_do_not_depend_on_the_blas_thread_count(certificates) -> None:
    rc, stdout, stderr = certificates["runs"]["blas2"]
    assert rc == 0, stderr
    one = {}
    for name in SCRIPTS:
        for o in json.loads((certificates["out"] / f"{name}.json").read_text())["obligations"]:
            one[o["id"]] = (o["status"], o["data"]["discrepancies"])
    two = {
        o["id"]: (o["status"], o["data"]["discrepancies"])
        for o in json.loads((certificates["out"] / "blas2.json").read_text())["obligations"]
    }
    assert one == two
    assert "unknown" not in stdout.split("wall time")[0]


def test_cli_json_contract(tmp_path, capsys) -> None:
    args = types.SimpleNamespace(
        json=str(tmp_path / "p.json"), only=["eq19", "eq9"], latex=str(tmp_path / "tex")
    )
    assert cli_main(args) == 0
    doc = json.loads((tmp_path / "p.json").read_text())
    assert [o["id"] for o in doc["obligations"]] == ["eq19", "eq9"]
    for o in doc["obligations"]:
        assert {"id", "claim", "source", "status", "condition", "detail"} <= set(o)
    assert doc["obligations"][0]["status"] == "refuted"
    assert (tmp_path / "tex" / "eq19.tex").exists() and (tmp_path / "tex" / "audit.tex").exists()
    table = capsys.readouterr().out
    assert "eq19" in table and "refuted" in table and "eq. (19)" in table


def test_unknown_only_id_is_bad_input() -> None:
    with pytest.raises(ConfigError, match="only") as info:
        run_audit(["eq99"])
    assert info.value.field == "only" and "eq99" in str(info.value)


def test_section_selection() -> None:
    ids = [s.id for s in audit._select(["section4"])]
    assert ids and all(i in EXPECTED for i in ids) and "eq14.derivation" in ids and "eq9" not in ids


def test_budget_exhausted_gives_unknown_and_exit_3(monkeypatch, tmp_path) -> None:
    def slow() -> Outcome:
        time.sleep(5)
        return Outcome("proved", None, "never reached")

    def broken() -> Outcome:
        raise ZeroDivisionError("boom")

    fake = [
        Spec("slow", "eq. (0)", "sleeps", "section3", slow),
        Spec("broken", "eq. (0)", "raises", "section3", broken),
    ]
    monkeypatch.setattr(audit, "specs", lambda: fake)
    t0 = time.perf_counter()
    obs = run_audit(budget_s=0.2)
    assert time.perf_counter() - t0 < 3
    assert [o.status for o in obs] == ["unknown", "unknown"]
    assert "budget" in obs[0].detail and "ZeroDivisionError" in obs[1].detail
    args = types.SimpleNamespace(
        json=str(tmp_path / "u.json"), only=["slow"], latex=None, budget=0.2
    )
    assert cli_main(args) == 3
    assert json.loads((tmp_path / "u.json").read_text())["obligations"][0]["status"] == "unknown"


def test_cli_entry_point_exit_codes(tmp_path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    bad = subprocess.run(
        [sys.executable, "-m", "hyswarm.cli", "prove", "--only", "nope"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert bad.returncode == 2 and "only" in bad.stderr and "Traceback" not in bad.stderr
    ok = subprocess.run(
        [sys.executable, "-m", "hyswarm.cli", "prove", "--only", "eq22.skew", "--json", str(tmp_path / "a.json")],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "a.json").read_text())["obligations"][0]["status"] == "proved"


def test_proofs_readme_lists_every_obligation_with_its_status() -> None:
    text = (ROOT / "proofs" / "README.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[2]
    assert rows == EXPECTED


@pytest.mark.parametrize("budget", [0.0, -1.0, float("nan"), "10"])
def test_bad_budget_is_bad_input(budget) -> None:
    with pytest.raises(ConfigError, match="budget_s"):
        run_audit(["eq22.skew"], budget_s=budget)


def test_single_id_string_is_accepted() -> None:
    assert [o.id for o in run_audit("eq22.skew")] == ["eq22.skew"]


def test_readme_audit_summary_matches_the_audit() -> None:
    import re
    from collections import Counter

    text = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(
        r"decides (\d+) obligations: (\d+) \*proved\*, (\d+) \*conditional\* .*? and (\d+) \*refuted\*",
        text,
    )
    assert m, "README: the audit summary sentence is missing"
    counts = Counter(EXPECTED.values())
    assert [int(g) for g in m.groups()] == [
        len(EXPECTED), counts["proved"], counts["conditional"], counts["refuted"]
    ]  # fmt: skip
    # the conditions as derived (issue 12): the weakest (19) threshold, switching, Barbalat
    assert "`Δ_i ⪰ MᵀM/(4(1+ν)λ2)`" in text
    assert "λ2 the smallest over the graphs visited, and Γ ≻ 0" in text
    assert "Barbalat's lemma then gives v → 0, E → 0 and ∇Ξ → 0 under arbitrary switching" in text
