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
