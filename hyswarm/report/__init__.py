"""Stability reports: one self-contained HTML page and the same content as Markdown.

``hyswarm report RESULT`` reads a validation result (the JSON written by
``hyswarm validate --json``; its ``meta.trace`` names the saved trace, relative to
the JSON file) or a saved trace (``.npz``), and writes the report.  The
``--report``/``--markdown`` options of ``hyswarm validate`` call :func:`write_report`
directly.

Public functions: :func:`write_report`, :func:`load_result`, :func:`cli_main`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._io import atomic_write_bytes, atomic_write_text
from ..errors import ConfigError
from . import figures as _figures
from .html import render_html
from .markdown import render_markdown

__all__ = ["cli_main", "load_result", "write_report", "report_content"]

_DETAIL_SKIP = ("graph", "estimator", "obstacles", "constant_intervals", "notes", "trace")


def _as_dict(result: Any) -> dict[str, Any]:
    if result is None:
        return {"verdict": None, "checks": [], "meta": {}}
    if hasattr(result, "to_dict"):
        d = result.to_dict()
    else:
        d = dict(result)
    # JSON round trip: numpy values become plain numbers, NaN/inf become null
    from .._io import to_json

    d = json.loads(to_json(d))
    d.setdefault("checks", [])
    d.setdefault("meta", {})
    return d


def report_content(result: Any, trace: Any | None) -> dict[str, Any]:
    """Everything a report shows, independent of the output format.

    Returns a dict with ``title, verdict, checks, certificates, facts, notes, details,
    figures`` (the figures as ``(name, caption, png)``).
    """
    d = _as_dict(result)
    meta: dict[str, Any] = d.get("meta") or {}
    checks: list[dict[str, Any]] = list(d.get("checks") or [])
    title = str(meta.get("name") or getattr(trace, "config_name", None) or "scenario")
    cert_ids = set(meta.get("certificate_ids") or [])
    certificates = [
        c for c in checks if c.get("id") in cert_ids or str(c.get("id", "")).startswith("cert")
    ]
    facts: list[tuple[str, Any]] = []
    for key, label in (
        ("config", "scenario file"),
        ("description", "description"),
        ("mode", "validation mode"),
        ("n", "agents"),
        ("estimator_kind", "estimator"),
        ("topology", "network"),
        ("wall_s", "validation wall time [s]"),
        ("hyswarm_version", "hyswarm version"),
    ):
        if meta.get(key) not in (None, ""):
            v = meta[key]
            facts.append((label, f"{v:.1f}" if isinstance(v, float) else v))
    if trace is not None:
        try:
            s = trace.summary()
            for k in ("Xi", "min_distance", "min_clearance", "switches", "psi_increase_max"):
                if k in s and s[k] is not None:
                    v = s[k]
                    facts.append((f"trace {k}", f"{v:.4g}" if isinstance(v, float) else v))
        except Exception as exc:  # a trace without a usable summary still gets its figures
            facts.append(("trace summary", f"unavailable ({type(exc).__name__})"))
    notes = [str(n) for n in meta.get("notes") or []]
    details = {k: v for k, v in meta.items() if k not in _DETAIL_SKIP}
    figs = _figures.render_all(trace=trace, checks=checks, meta=meta)
    return {
        "title": title,
        "verdict": d.get("verdict"),
        "checks": checks,
        "certificates": certificates,
        "facts": facts,
        "notes": notes,
        "details": details,
        "figures": figs,
    }


def write_report(
    result: Any,
    trace: Any | None = None,
    *,
    html: str | os.PathLike[str] | None = None,
    markdown: str | os.PathLike[str] | None = None,
) -> list[Path]:
    """Write the HTML and/or Markdown report of ``result`` (a Result or its dict) and ``trace``.

    The Markdown's PNG files go to ``<stem>_files/`` beside it.  Every file is written
    atomically; the figures are rendered before anything is written.  Returns the paths
    written.
    """
    content = report_content(result, trace)
    written: list[Path] = []
    if html is not None:
        page = render_html(
            title=content["title"],
            verdict=content["verdict"],
            checks=content["checks"],
            figures=content["figures"],
            certificates=content["certificates"],
            facts=content["facts"],
            notes=content["notes"],
            details=content["details"],
        )
        atomic_write_text(html, page)
        written.append(Path(html))
    if markdown is not None:
        md = Path(markdown)
        folder = md.parent / f"{md.stem}_files"
        images: list[tuple[str, str]] = []
        for name, cap, png in content["figures"]:
            atomic_write_bytes(folder / f"{name}.png", png)
            written.append(folder / f"{name}.png")
            images.append((f"{folder.name}/{name}.png", cap))
        text = render_markdown(
            title=content["title"],
            verdict=content["verdict"],
            checks=content["checks"],
            images=images,
            certificates=content["certificates"],
            facts=content["facts"],
            notes=content["notes"],
            details=content["details"],
        )
        atomic_write_text(md, text)
        written.append(md)
    return written


def _load_trace(path: Path, field: str) -> Any:
    try:
        from ..simulate import Trace
    except ImportError as exc:  # pragma: no cover - the simulator is part of the package
        raise ConfigError(
            field, f"cannot read traces: hyswarm.simulate unavailable ({exc})"
        ) from None
    try:
        return Trace.load(path)
    except FileNotFoundError:
        raise ConfigError(field, f"trace file not found: {str(path)!r}") from None
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(field, f"cannot read trace {str(path)!r}: {exc}") from None


def load_result(path: str | os.PathLike[str]) -> tuple[dict[str, Any] | None, Any | None]:
    """Read ``RESULT``: a validation JSON (and the trace its ``meta.trace`` names) or a trace.

    Returns ``(result_dict_or_None, trace_or_None)``.  Raises :class:`ConfigError` for a
    missing, unreadable or malformed file.
    """
    p = Path(path)
    if not p.exists():
        raise ConfigError("result", f"file not found: {str(p)!r}")
    if p.suffix == ".npz":
        return None, _load_trace(p, "result")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(
            "result",
            f"{str(p)!r} is not a validation result JSON ({exc}); expected the file "
            "written by `hyswarm validate --json` or a trace .npz",
        ) from None
    if not isinstance(d, Mapping) or "verdict" not in d or not isinstance(d.get("checks"), list):
        raise ConfigError(
            "result", f"{str(p)!r}: expected a JSON object with 'verdict' and a 'checks' list"
        )
    d = dict(d)
    trace = None
    meta = d.get("meta") or {}
    rel = meta.get("trace") if isinstance(meta, Mapping) else None
    if rel:
        tp = Path(rel) if Path(rel).is_absolute() else p.parent / rel
        trace = _load_trace(tp, "result.meta.trace")
    return d, trace


def cli_main(args: Any) -> int:
    """``hyswarm report RESULT [--html PATH] [--markdown PATH]``: exit 0 once written."""
    result, trace = load_result(args.result)
    html_out: Path | None = Path(args.html) if getattr(args, "html", None) else None
    md_out: Path | None = Path(args.markdown) if getattr(args, "markdown", None) else None
    if html_out is None and md_out is None:
        html_out = Path(args.result).with_suffix(".html")
    for out in (html_out, md_out):
        if out is not None and out.resolve() == Path(args.result).resolve():
            raise ConfigError("--html", f"output {str(out)!r} would overwrite the input")
    write_report(result, trace, html=html_out, markdown=md_out)
    return 0
