"""Tests of hyswarm._progress: shown only on a terminal, silent otherwise; the commands' use."""

from __future__ import annotations

import io
import sys
from typing import Any

import pytest

from hyswarm._progress import Progress, enabled
from hyswarm.cli import main
from hyswarm.verdict import Check, Result


class FakeTTY(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


class Closed(io.StringIO):
    def isatty(self) -> bool:
        raise ValueError("I/O operation on closed file")


@pytest.mark.parametrize(
    ("stdout", "stderr", "kw", "expect"),
    [
        (FakeTTY, FakeTTY, {}, True),
        (FakeTTY, FakeTTY, {"json": "out.json"}, True),
        (io.StringIO, FakeTTY, {}, False),  # stdout piped
        (FakeTTY, io.StringIO, {}, False),  # stderr redirected
        (FakeTTY, FakeTTY, {"json": "-"}, False),  # the JSON goes to stdout
        (FakeTTY, FakeTTY, {"no_progress": True}, False),
        (FakeTTY, Closed, {}, False),
        (FakeTTY, object, {}, False),  # no isatty at all
    ],
    ids=[
        "tty",
        "tty-json-file",
        "stdout-pipe",
        "stderr-file",
        "json-stdout",
        "no-progress",
        "closed",
        "not-a-stream",
    ],  # fmt: skip
)
def test_enabled_only_on_a_terminal(stdout: Any, stderr: Any, kw: dict, expect: bool) -> None:
    assert enabled(stdout=stdout(), stderr=stderr(), **kw) is expect


def test_progress_draws_stages_on_a_terminal_and_nothing_otherwise() -> None:
    for on in (True, False):
        s = FakeTTY()
        with Progress("validate", ["certificates", "simulation"], on=on, stream=s) as pg:
            with pg.stage("certificates"):
                pass
            with pg.stage("simulation", total=3, unit="run") as bar:
                for _ in range(3):
                    bar.update(1)
                bar.set_postfix_str("x")
            pg.close(final="FAIL in 1.0 s")
        text = s.getvalue()
        if on:
            assert "validate [1/2] certificates" in text
            assert "validate [2/2] simulation" in text and "/3 [" in text  # the inner bar
            assert "2/2 stages" in text and "validate: FAIL in 1.0 s" in text
        else:
            assert text == ""


def test_an_unknown_stage_is_counted_in_order() -> None:
    s = FakeTTY()
    pg = Progress("x", ["a"], on=True, stream=s)
    with pg.stage("a"):
        pass
    with pg.stage("extra"):
        pass
    pg.close()
    assert "x [1/1] a" in s.getvalue() and "x [2/1] extra" in s.getvalue()


def _prove(monkeypatch: pytest.MonkeyPatch, tty: bool, *extra: str) -> tuple[str, str, int]:
    out, err = (FakeTTY(), FakeTTY()) if tty else (io.StringIO(), io.StringIO())
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    code = main(["prove", "--only", "eq22.skew", "--only", "eq22.brake", *extra])
    return out.getvalue(), err.getvalue(), code


def test_prove_shows_progress_on_a_terminal_only(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    monkeypatch.chdir(tmp_path)  # `--json -` below must not leave a file behind
    out, err, code = _prove(monkeypatch, True)
    assert code == 0 and "prove [1/1] section6" in err and "obligation" in err
    assert "2 obligations, 0 unknown" in err
    assert "eq22.skew" in out and "prove [" not in out  # the table stays clean
    out2, err2, code2 = _prove(monkeypatch, False)
    assert code2 == 0 and "prove [" not in err2 and "eq22.skew" in out2
    _, err3, _ = _prove(monkeypatch, True, "--json", "-")
    assert "prove [" not in err3


def test_prove_keeps_the_order_of_only(monkeypatch: pytest.MonkeyPatch) -> None:
    from hyswarm.symbolic import _audit_with_progress

    got = [o.id for o in _audit_with_progress(["eq22.brake", "eq22.skew"], 30.0, None)]
    assert got == ["eq22.brake", "eq22.skew"]


def test_campaign_verdict_line() -> None:
    from hyswarm.campaign import verdict_line

    fail = Result((Check("campaign-trials", "t", "pass", None, "0 failed"),
                   Check("falsification", "f", "fail", -0.1, "violation after 12 simulations")))  # fmt: skip
    line = verdict_line(fail)
    assert line.startswith("FAIL: ") and "violation after 12 simulations" in line
    ok = Result((Check("campaign-trials", "t", "pass", None, "0 failed"),
                 Check("falsification", "f", "pass", None, "no violation")))  # fmt: skip
    assert verdict_line(ok) == "PASS: campaign-trials pass; falsification pass"


TINY = (
    'name = "tiny"\n[swarm]\nn = 3\ninitial = { kind = "explicit", positions = '
    "[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]] }\n"
    '[network]\ntopology = "complete"\n[estimator]\nkind = "pi"\n'
    "[gains]\nB = 2.0\nDelta = 0.0\nGamma = 2.0\nnu = 1.0\n"
    "[reference]\nwaypoints = [{ t = 0.0, mu = [0.5, 0.5], a1 = 0.2, a2 = 0.2, theta = 0.0 }]\n"
    "[sim]\nt_end = 1.0\nmax_step = 0.01\n"
)


def test_validate_names_every_stage_on_a_terminal(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hyswarm.validate import STAGES

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out, err = FakeTTY(), FakeTTY()
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    code = main(["validate", str(cfg), "--quick"])
    text = err.getvalue()
    for k, name in enumerate(STAGES, 1):
        assert f"validate [{k}/{len(STAGES)}] {name}" in text
    assert f"{len(STAGES)}/{len(STAGES)} stages" in text
    assert "validate [" not in out.getvalue()  # stdout keeps only the check lines
    assert out.getvalue().splitlines()[-1].startswith("verdict: ") and code in (0, 1, 3)
