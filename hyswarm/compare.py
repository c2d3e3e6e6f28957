"""``hyswarm compare A.toml B.toml``: two gain sets / scenarios side by side.

Both files are validated (:func:`hyswarm.validate.run`, ``--quick`` passed through) and
every check is shown with both statuses and both margins, followed by what changed
between the files (a key-level diff of the TOML documents: dotted keys such as
``gains.Delta`` or ``reference.waypoints[2].t``).

B is the *candidate*: the exit status is B's verdict (0 pass, 1 fail, 3 inconclusive;
2 for bad input in either file, before anything runs).  ``--json PATH`` writes
``{"verdict", "checks", "a", "b", "diff"}``: ``verdict`` and each row's ``status``,
``margin``, ``detail``, ``evidence`` are B's (the DESIGN.md check fields), and each row's
``a`` holds A's; a check present in only one file has ``null`` on the other side.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ._toml import format_value, key_diff
from .config import Config, load_config
from .errors import ConfigError
from .verdict import EXIT_CODES, Check, Result

__all__ = ["cli_main", "compare_results", "format_comparison"]


def _side(c: Check | None) -> dict[str, Any] | None:
    if c is None:
        return None
    return {"status": c.status, "margin": c.margin, "detail": c.detail, "evidence": c.evidence}


def compare_results(
    a: Result,
    b: Result,
    raw_a: Mapping[str, Any],
    raw_b: Mapping[str, Any],
    *,
    names: tuple[str, str] = ("A", "B"),
) -> dict[str, Any]:
    """The comparison document (see the module docstring) of two results and their TOML docs.

    Rows follow A's check order, then checks only B has.  ``changed`` is true when the
    status differs or the check exists on one side only.
    """
    by_a = {c.id: c for c in a.checks}
    by_b = {c.id: c for c in b.checks}
    ids = list(by_a) + [i for i in by_b if i not in by_a]
    rows = []
    for i in ids:
        ca, cb = by_a.get(i), by_b.get(i)
        ref = cb if cb is not None else ca
        assert ref is not None
        side_b = _side(cb)
        rows.append(
            {
                "id": i,
                "title": ref.title,
                "status": None if cb is None else cb.status,
                "margin": None if cb is None else cb.margin,
                "detail": None if cb is None else cb.detail,
                "evidence": None if cb is None else cb.evidence,
                "a": _side(ca),
                "b": side_b,
                "changed": ca is None or cb is None or ca.status != cb.status,
            }
        )
    return {
        "verdict": b.verdict,
        "a": {"name": names[0], "verdict": a.verdict, "summary": a.summary_line()},
        "b": {"name": names[1], "verdict": b.verdict, "summary": b.summary_line()},
        "checks": rows,
        "diff": key_diff(raw_a, raw_b),
    }


def _cell(side: Mapping[str, Any] | None) -> str:
    if side is None:
        return "—"
    m = side["margin"]
    return str(side["status"]) + ("" if m is None else f" [{m:.4g}]")


def _short(v: Any, width: int = 60) -> str:
    if v is None:
        return "(absent)"
    s = format_value(v)
    return s if len(s) <= width else s[: width - 3] + "..."


def format_comparison(doc: Mapping[str, Any]) -> str:
    """The text table ``hyswarm compare`` prints: one line per check, then the key diff."""
    rows = doc["checks"]
    wid = max((len(r["id"]) for r in rows), default=5)
    cells = [(_cell(r["a"]), _cell(r["b"])) for r in rows]
    wa = max([len(x) for x, _ in cells] + [len(doc["a"]["name"]), 6])
    lines = [f"{'check':<{wid}}  {doc['a']['name']:<{wa}}  {doc['b']['name']}"]
    for r, (ca, cb) in zip(rows, cells, strict=True):
        mark = "  <- changed" if r["changed"] else ""
        lines.append(f"{r['id']:<{wid}}  {ca:<{wa}}  {cb}{mark}")
    lines.append(
        f"verdict: {doc['a']['name']} {doc['a']['verdict']} ({doc['a']['summary']}); "
        f"{doc['b']['name']} {doc['b']['verdict']} ({doc['b']['summary']})"
    )
    diff = doc["diff"]
    lines.append(f"what changed ({len(diff)} key{'s' if len(diff) != 1 else ''}):")
    if not diff:
        lines.append("  nothing: the documents are identical key for key")
    for d in diff:
        lines.append(f"  {d['key']}: {_short(d['a'])} -> {_short(d['b'])}")
    return "\n".join(lines)


def _load_both(paths: Sequence[str]) -> tuple[Config, Config]:
    a = load_config(paths[0])
    b = load_config(paths[1])
    return a, b


def cli_main(args: Any) -> int:
    """``hyswarm compare A.toml B.toml [--json P] [--quick]``; returns B's verdict's exit code."""
    from ._io import write_json
    from .validate import run

    cfg_a, cfg_b = _load_both([args.a, args.b])
    if args.json:
        out = Path(args.json).resolve()
        for src in (args.a, args.b):
            if out == Path(src).resolve():
                raise ConfigError("--json", f"output {args.json!r} would overwrite {src!r}")
    quick = bool(getattr(args, "quick", False))
    res_a = run(cfg_a, quick=quick).result
    res_b = run(cfg_b, quick=quick).result
    doc = compare_results(res_a, res_b, cfg_a.raw, cfg_b.raw, names=(args.a, args.b))
    print(format_comparison(doc))
    if args.json:
        write_json(args.json, doc)
    return EXIT_CODES[res_b.verdict]
