"""The command line: help, version, and the bad-input contract (exit 2, one line, no output file).

The bad-config table is the one of tests/test_config.py, run through every
subcommand that reads a scenario file.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hyswarm import __version__
from hyswarm.cli import main

from .test_config import BAD

COMMANDS_WITH_JSON = ["check", "simulate", "validate"]


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's --help/--version/usage errors
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and __version__ in out
    code, out, _ = run(["--help"], capsys)
    assert code == 0
    for cmd in ("validate", "check", "prove", "simulate", "report", "campaign", "replay"):
        assert cmd in out


def test_usage_error_is_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["simulate"], capsys)
    assert code == 2 and "config" in err
    code, _, err = run(["frobnicate"], capsys)
    assert code == 2


@pytest.mark.parametrize("command", COMMANDS_WITH_JSON)
@pytest.mark.parametrize(("text", "field"), [pytest.param(t, f, id=i) for i, t, f in BAD])
def test_bad_config_exit_2_one_line_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, text: str, field: str
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out_json = tmp_path / "out.json"
    code, _, err = run([command, str(cfg), "--json", str(out_json)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"hyswarm: error: {field}:")
    assert "Traceback" not in err
    assert not out_json.exists()
    assert list(tmp_path.iterdir()) == [cfg]


def test_missing_file_through_a_real_process(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hyswarm", "check", str(tmp_path / "nope.toml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("hyswarm: error: config: file not found")
    assert "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- output paths


def _scenario(tmp_path: Path) -> Path:
    from .test_config import BASE

    cfg = tmp_path / "ok.toml"
    cfg.write_text(BASE)
    return cfg


def _no_work(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Replace every subcommand's handler by one that records it was called."""
    import hyswarm.cli as cli

    called: list[str] = []
    import types

    fake = types.ModuleType("fake_handlers")

    def handler(args: object) -> int:
        called.append("ran")
        return 0

    fake.cli_main = handler  # type: ignore[attr-defined]
    fake.replay_main = handler  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_handlers", fake)
    monkeypatch.setattr(
        cli, "_COMMANDS", {k: ("fake_handlers", f) for k, (_, f) in cli._COMMANDS.items()}
    )
    return called


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["validate", "{cfg}", "--report", "/proc/x.html"], "--report"),
        (["validate", "{cfg}", "--json", "{tmp}"], "--json"),  # an existing directory
        (["validate", "{cfg}", "--markdown", "{cfg}"], "--markdown"),  # the input itself
        (["validate", "{cfg}", "--json", "{cfg}/x.json"], "--json"),  # parent is a file
        (["validate", "{cfg}", "--json", "{tmp}/a.json", "--report", "{tmp}/a.json"], "--report"),
        (["check", "{cfg}", "--json", "/proc/x.json"], "--json"),
        (["simulate", "{cfg}", "--out", "/proc/t.npz"], "--out"),
        (["simulate", "{cfg}", "--json", "/proc/s.json"], "--json"),
        (["prove", "--latex", "{cfg}"], "--latex"),  # a directory output that is a file
        (["prove", "--json", "/proc/p.json"], "--json"),
        (["report", "{tmp}/r.json", "--html", "{tmp}/r.json"], "--html"),
        (["report", "/proc/r.json"], "--html"),  # the default output RESULT.html
        (["campaign", "{cfg}", "--trials", "2", "--db", "/proc/c.sqlite"], "--db"),
        (["replay", "{tmp}/c.sqlite", "1", "--report", "/proc/x.html"], "--report"),
        (["validate", "{cfg}", "--certificates", "{cfg}"], "--certificates"),  # dir is a file
        (["compare", "{cfg}", "{cfg}", "--json", "{cfg}"], "--json"),
        (["replay", "{tmp}/r.json", "1", "--toml", "{tmp}/r.json"], "--toml"),
    ],
    ids=lambda a: " ".join(a) if isinstance(a, list) else a,
)
def test_unwritable_output_is_exit_2_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    option: str,
) -> None:
    cfg = _scenario(tmp_path)
    (tmp_path / "r.json").write_text("{}")
    before = sorted(tmp_path.iterdir())
    called = _no_work(monkeypatch)
    argv = [a.format(cfg=cfg, tmp=tmp_path) for a in argv]
    code, _, err = run(argv, capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"hyswarm: error: {option}:"), err
    assert called == []  # refused before the subcommand started
    assert sorted(tmp_path.iterdir()) == before  # nothing written, no probe left behind


def test_writable_outputs_pass_the_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the boundary case: a missing folder under a writable one is fine (created on write)
    cfg = _scenario(tmp_path)
    called = _no_work(monkeypatch)
    code, _, err = run(
        ["validate", str(cfg), "--json", str(tmp_path / "new" / "v.json")],
        capsys,
    )
    assert code == 0 and called == ["ran"], err
    assert not (tmp_path / "new").exists()


def test_report_to_proc_fails_fast_through_a_real_process(tmp_path: Path) -> None:
    import time

    cfg = _scenario(tmp_path)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "hyswarm", "validate", str(cfg), "--report", "/proc/x.html"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("hyswarm: error: --report: ")
    assert time.perf_counter() - t0 < 20  # validate itself takes longer than this


# --------------------------------------------------------------------------- internal errors


def test_internal_error_is_exit_3_with_a_log_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import hyswarm.certificates as certificates

    def boom(args: object) -> int:
        raise ZeroDivisionError("float division by zero\nsecond line")

    monkeypatch.setattr(certificates, "cli_main", boom)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cfg = _scenario(tmp_path)
    code, _, err = run(["check", str(cfg)], capsys)
    assert code == 3  # never 1: a CI reads 1 as "these gains are unsafe"
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hyswarm: internal error: ZeroDivisionError: float division")
    logs = list((tmp_path / "cache" / "hyswarm").glob("error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in lines[0]
    text = logs[0].read_text()
    assert "Traceback (most recent call last)" in text and "in boom" in text
    assert f"check {cfg}" in text


def test_internal_error_log_falls_back_to_the_temporary_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import hyswarm.certificates as certificates

    def boom(args: object) -> int:
        raise KeyError("x")

    monkeypatch.setattr(certificates, "cli_main", boom)
    blocker = tmp_path / "cache-is-a-file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    code, _, err = run(["check", str(_scenario(tmp_path))], capsys)
    assert code == 3
    logs = list(tmp_path.glob("error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err


def test_step_budget_through_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _scenario(tmp_path)
    code, _, err = run(["simulate", str(cfg), "--t-end", "1e308", "--no-progress"], capsys)
    assert code == 2 and err.startswith("hyswarm: error: --t-end:"), err
    assert list(tmp_path.iterdir()) == [cfg]


def test_help_imports_nothing_heavy() -> None:
    # `hyswarm --help` must not pay for numpy/scipy/cvxpy/matplotlib/dask (was ~2 s of imports)
    code = (
        "import sys\n"
        "from hyswarm.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = {'numpy', 'scipy', 'cvxpy', 'control', 'matplotlib', 'dask', 'sympy', 'numba'}\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & heavy))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


# --------------------------------------------------------------------------- README walk-through


def _walkthrough_toml() -> str:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("### Write your own scenario", 1)[1]
    return section.split("```toml\n", 1)[1].split("```", 1)[0]


@pytest.mark.slow
def test_readme_walkthrough_scenario_passes_validate_quick(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    cfg = tmp_path / "my_swarm.toml"
    cfg.write_text(_walkthrough_toml())
    out = tmp_path / "v.json"
    code, _, err = run(["validate", str(cfg), "--quick", "--json", str(out)], capsys)
    result = json.loads(out.read_text())
    failing = [c["id"] for c in result["checks"] if c["status"] in ("fail", "inconclusive")]
    assert code == 0 and result["verdict"] == "pass", (failing, err)
    ids = {c["id"] for c in result["checks"]}
    assert {"gains.psi_decrease", "sim.collision", "sim.clearance", "perturbed.batch"} <= ids


def test_readme_walkthrough_just_below_the_delta_it_derives_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the README derives Delta >= diag(1, 1, 0, 0, 0) from (19); 0.9 must not pass
    text = _walkthrough_toml()
    old = "Delta = [2.0, 2.0, 0.0, 0.0, 0.0]"
    assert old in text
    cfg = tmp_path / "below.toml"
    cfg.write_text(text.replace(old, "Delta = [0.9, 0.9, 0.0, 0.0, 0.0]"))
    out = tmp_path / "c.json"
    code, _, _ = run(["check", str(cfg), "--json", str(out)], capsys)
    import json

    status = {c["id"]: c["status"] for c in json.loads(out.read_text())["checks"]}
    assert code == 1 and status["gains.psi_decrease"] == "fail"
