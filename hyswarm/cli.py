"""The ``hyswarm`` command line.

Every subcommand follows the exit-code convention of DESIGN.md:
``0`` pass/success, ``1`` verification failed, ``2`` bad input (one line on
stderr naming the field, no traceback, nothing half-written), ``3``
inconclusive.  An unexpected internal error is never ``1`` (a CI reads ``1`` as
"these gains are unsafe"): it is ``3``, with one ``hyswarm: internal error:``
line on stderr naming a log file that holds the traceback (see
:func:`crash_log_dir`).  Output paths are checked before any work starts
(:data:`OUTPUT_OPTIONS`).  Each subcommand is implemented by a
``cli_main(args) -> int`` function in the module that owns the concept; this
file only parses arguments and turns errors into exit codes.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from ._io import check_output_path
from .errors import ConfigError, HyswarmError

# the exit codes of DESIGN.md (hyswarm.verdict.EXIT_CODES maps verdicts onto 0, 1, 3; importing
# it here would load numpy before ``--help``)
EXIT_BAD_INPUT = 2
EXIT_INCONCLUSIVE = 3

# subcommand -> (module, function)
_COMMANDS: dict[str, tuple[str, str]] = {
    "validate": ("hyswarm.validate", "cli_main"),
    "check": ("hyswarm.certificates", "cli_main"),
    "prove": ("hyswarm.symbolic", "cli_main"),
    "simulate": ("hyswarm.simulate", "cli_main"),
    "report": ("hyswarm.report", "cli_main"),
    "campaign": ("hyswarm.campaign", "cli_main"),
    "replay": ("hyswarm.campaign", "replay_main"),
    "compare": ("hyswarm.compare", "cli_main"),
    "verify-certificate": ("hyswarm.rigorous.certificate", "cli_main"),
    "tune": ("hyswarm.tune", "cli_main"),
    "sweep": ("hyswarm.sweep", "cli_main"),
}

# argparse destination -> (option as the user wrote it, "file" | "dir"): every option that names
# an output.  main() checks each one that is set before the subcommand starts.  A new subcommand
# that writes must use one of these destinations or add its own here.
OUTPUT_OPTIONS: dict[str, tuple[str, str]] = {
    "json": ("--json", "file"),
    "report": ("--report", "file"),
    "markdown": ("--markdown", "file"),
    "html": ("--html", "file"),
    "out": ("--out", "file"),
    "toml": ("--toml", "file"),
    "latex": ("--latex", "dir"),
    "certificates": ("--certificates", "dir"),
}
# subcommand-specific outputs (``db`` is an input of ``replay``, an output of ``campaign``)
_COMMAND_OUTPUTS: dict[str, dict[str, tuple[str, str]]] = {"campaign": {"db": ("--db", "file")}}
# destinations that name input files, which no output may overwrite
_INPUTS = ("config", "result", "db", "configs", "a", "b", "file", "files", "certificate")


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as exit status 2 with one line (its default is 2 too)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="hyswarm",
        description="Verify decentralized swarm controllers before they fly.",
        epilog="exit status: 0 pass, 1 fail, 2 bad input, 3 inconclusive",
    )
    p.add_argument("--version", action="version", version=f"hyswarm {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    v = sub.add_parser("validate", help="deployment gate: every check on one gain set and scenario")
    v.add_argument("config", help="scenario TOML file")
    v.add_argument("--json", metavar="PATH", help="write the verdict and checks as JSON")
    v.add_argument("--report", metavar="PATH.html", help="write a self-contained HTML report")
    v.add_argument(
        "--markdown", metavar="PATH.md", help="write a Markdown report (images beside it)"
    )
    v.add_argument("--quick", action="store_true", help="shorter simulation and perturbation batch")
    v.add_argument(
        "--rigorous",
        action="store_true",
        help="a certificate pass needs exact or interval evidence (else inconclusive)",
    )
    v.add_argument(
        "--certificates", metavar="DIR", help="write portable certificate files into DIR"
    )

    vc = sub.add_parser(
        "verify-certificate", help="re-check certificate files in exact arithmetic (no solver)"
    )
    vc.add_argument("files", nargs="+", metavar="FILE", help="certificate JSON file(s)")
    vc.add_argument("--config", metavar="TOML", help="also check the files are about this config")

    c = sub.add_parser("check", help="config well-formedness plus the LMI/SDP certificates")
    c.add_argument("config", help="scenario TOML file")
    c.add_argument("--json", metavar="PATH", help="write the verdict and checks as JSON")

    pr = sub.add_parser("prove", help="symbolic audit of the paper's claims")
    pr.add_argument("--json", metavar="PATH", help="write the obligations as JSON")
    pr.add_argument(
        "--only", metavar="ID", action="append", help="run only this obligation (repeatable)"
    )
    pr.add_argument("--latex", metavar="DIR", help="write the LaTeX of the key expressions here")
    pr.add_argument(
        "--budget",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="time budget per obligation; over it the obligation is 'unknown' and the exit status 3",
    )

    s = sub.add_parser("simulate", help="hybrid simulation with located mode switches")
    s.add_argument("config", help="scenario TOML file")
    s.add_argument("--out", metavar="TRACE", help="save the full trace (.npz)")
    s.add_argument("--json", metavar="SUMMARY", help="write the summary as JSON")
    s.add_argument("--t-end", type=float, default=None, help="override sim.t_end")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")

    r = sub.add_parser("report", help="HTML/Markdown stability report from a result or trace")
    r.add_argument("result", help="a validation result (.json) or a saved trace (.npz)")
    r.add_argument("--html", metavar="PATH", help="HTML output (default: RESULT with .html)")
    r.add_argument("--markdown", metavar="PATH", help="Markdown output")

    ca = sub.add_parser("campaign", help="property-based / Monte-Carlo trials on Dask")
    ca.add_argument("config", help="scenario TOML file with a [campaign] section")
    ca.add_argument("--trials", type=int, required=True, help="number of trials")
    g = ca.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local Dask workers")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None, help="existing Dask scheduler")
    ca.add_argument("--db", metavar="PATH", default="campaign.sqlite", help="SQLite results")
    ca.add_argument("--seed", type=int, default=0, help="campaign seed")
    ca.add_argument("--resume", action="store_true", help="continue an interrupted campaign")
    ca.add_argument("--falsify", action="store_true", help="also run the falsification search")
    ca.add_argument("--json", metavar="PATH", help="write the campaign verdict as JSON")
    ca.add_argument("--no-progress", action="store_true", help="no progress bar")

    rp = sub.add_parser("replay", help="reproduce a stored campaign trial")
    rp.add_argument("db", help="campaign SQLite file")
    rp.add_argument("trial_id", type=int, help="trial id")
    rp.add_argument("--report", metavar="PATH.html", help="write the trial's report")
    rp.add_argument("--json", metavar="PATH", help="write the replayed trial's checks as JSON")
    rp.add_argument("--toml", metavar="OUT.toml", help="write the trial as a scenario file")
    _design_parsers(sub)
    return p


def _design_parsers(sub: Any) -> None:
    """``compare``, ``tune``, ``sweep``: from verdict to design (engineer "design")."""
    cm = sub.add_parser("compare", help="two scenario files side by side: checks and key diff")
    cm.add_argument("a", metavar="A.toml", help="reference scenario")
    cm.add_argument("b", metavar="B.toml", help="candidate scenario (its verdict is the exit code)")
    cm.add_argument("--json", metavar="PATH", help="write the comparison as JSON")
    cm.add_argument("--quick", action="store_true", help="validate both with --quick")

    tu = sub.add_parser("tune", help="synthesise a gain set that passes validate, or say what blocks it")
    tu.add_argument("config", help="scenario TOML file")
    tu.add_argument("--out", metavar="NEW.toml", required=True, help="the tuned scenario (written only on pass)")
    tu.add_argument("--objective", default="min-gain", help="min-gain (default) or max-margin")
    tu.add_argument("--fix", metavar="KEYS", help="comma-separated gains to hold: Delta, Gamma, nu")
    tu.add_argument("--quick", action="store_true", help="quick validations (shorter runs and batch)")
    tu.add_argument("--budget", type=float, default=600.0, metavar="SECONDS",
                    help="wall-time budget of the avoidance-gain search (default 600)")  # fmt: skip

    sw = sub.add_parser("sweep", help="margins and verdicts over a grid of config values (Dask)")
    sw.add_argument("config", help="scenario TOML file")
    sw.add_argument("--vary", metavar="KEY=LO:HI:N", action="append", required=True,
                    help="dotted config key and grid, e.g. gains.Delta=0:20:11 (once or twice)")
    sw.add_argument("--mode", default="quick", choices=("certificates", "quick", "full"),
                    help="per point: certificates only, validate --quick (default) or validate")
    sw.add_argument("--workers", type=int, default=2, help="local Dask workers (default 2)")
    sw.add_argument("--report", metavar="OUT.html", help="self-contained HTML report")
    sw.add_argument("--json", metavar="PATH", help="write the grid's verdicts and margins as JSON")


def _fail(message: str) -> int:
    print(f"hyswarm: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def check_outputs(args: argparse.Namespace) -> None:
    """Raise a ConfigError naming the option if any output of ``args`` cannot be written.

    Checked: a writable folder, not an existing directory, not one of the input files, and no
    two outputs on the same path.  ``hyswarm report RESULT`` without ``--html``/``--markdown``
    writes RESULT with ``.html``, so that default is checked too.
    """
    inputs: list[str] = []
    for dest in _INPUTS:
        if dest == "db" and args.command == "campaign":
            continue
        v = getattr(args, dest, None)
        if isinstance(v, str):
            inputs.append(v)
        elif isinstance(v, list):
            inputs.extend(x for x in v if isinstance(x, str))
    options = {**OUTPUT_OPTIONS, **_COMMAND_OUTPUTS.get(args.command, {})}
    outputs: list[tuple[str, str, str]] = []
    for dest, (option, kind) in options.items():
        v = getattr(args, dest, None)
        if isinstance(v, str) and v:
            outputs.append((option, v, kind))
    if args.command == "report" and not getattr(args, "html", None) and not getattr(
        args, "markdown", None
    ):
        outputs.append(("--html", str(Path(args.result).with_suffix(".html")), "file"))
    seen: dict[str, str] = {}
    for option, path, kind in outputs:
        if path == "-" and option != "--json":  # found by review: it wrote a file named '-'
            raise ConfigError(option, "'-' (standard output) is accepted by --json only")
        check_output_path(path, option, inputs=tuple(inputs), directory=kind == "dir")
        if path == "-":
            continue
        key = os.path.abspath(path)
        if key in seen:
            raise ConfigError(option, f"{path!r} is also the output of {seen[key]}")
        seen[key] = option


def crash_log_dir() -> Path:
    """Where internal-error logs go: ``$XDG_CACHE_HOME/hyswarm`` (default ``~/.cache/hyswarm``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hyswarm"


def _write_crash_log(argv: Sequence[str] | None, exc: BaseException) -> str:
    """Write the traceback to a new log file; return its path (or say why there is none)."""
    import platform
    import tempfile

    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    body = (
        f"hyswarm {__version__} internal error at {stamp}Z\n"
        f"command: hyswarm {' '.join(sys.argv[1:] if argv is None else argv)}\n"
        f"python {platform.python_version()} on {platform.platform()}\n\n"
        + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    )
    name = f"error-{stamp}-{os.getpid()}.log"
    for folder in (crash_log_dir(), Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / name
            path.write_text(body, encoding="utf-8")
            return str(path)
        except OSError:
            continue
    return "no log file (cache and temporary folders not writable)"  # pragma: no cover


def _internal_error(argv: Sequence[str] | None, exc: BaseException) -> int:
    log = _write_crash_log(argv, exc)
    what = (str(exc).strip().splitlines() or [""])[0][:200]
    print(
        f"hyswarm: internal error: {type(exc).__name__}: {what} (a bug, not a verdict: exit 3; "
        f"traceback in {log})",
        file=sys.stderr,
    )
    return EXIT_INCONCLUSIVE


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("hyswarm: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an unexpected error is never exit 1 ("the gains are unsafe")
        return _internal_error(argv, exc)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    if getattr(args, "trials", 1) is not None and getattr(args, "trials", 1) < 1:
        return _fail(f"--trials: expected a positive integer, got {args.trials}")
    module, func = _COMMANDS[args.command]
    try:
        check_outputs(args)
        handler: Any = getattr(importlib.import_module(module), func)
        from ._io import json_to_stdout

        with json_to_stdout(getattr(args, "json", None)):  # --json -: stdout is pure JSON
            return int(handler(args))
    except ConfigError as exc:
        return _fail(str(exc))
    except HyswarmError as exc:
        print(f"hyswarm: {exc}", file=sys.stderr)
        return EXIT_INCONCLUSIVE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
