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

import numpy as np

from .._io import atomic_write_bytes, atomic_write_text, to_json
from ..errors import ConfigError
from ..verdict import EVIDENCE, STATUSES, Check, Result, combine
from . import figures as _figures
from .advice import AdviceContext, advise_all
from .gainset import format_value, gain_set
from .html import render_html
from .markdown import render_markdown

__all__ = [
    "cli_main",
    "gain_rows",
    "gain_set",
    "load_result",
    "report_content",
    "sort_checks",
    "summary_line",
    "trace_report_meta",
    "write_report",
]

_DETAIL_SKIP = (
    "graph", "estimator", "obstacles", "constant_intervals", "notes", "trace", "gain_set",
)  # fmt: skip

STATUS_ORDER: dict[str, int] = {"fail": 0, "inconclusive": 1, "pass": 2, "info": 3}
"""Order of the check table: what needs action first."""


def _as_dict(result: Any) -> dict[str, Any]:
    if result is None:
        return {"verdict": None, "checks": [], "meta": {}}
    if hasattr(result, "to_dict"):
        d = result.to_dict()
    else:
        d = dict(result)
    # JSON round trip: numpy values become plain numbers, NaN/inf become null
    d = json.loads(to_json(d))
    d.setdefault("checks", [])
    d.setdefault("meta", {})
    return d


def sort_checks(checks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Checks by status (fail, inconclusive, pass, info), keeping their order within a status."""
    return sorted(checks, key=lambda c: STATUS_ORDER.get(str(c.get("status")), 4))


def summary_line(checks: list[dict[str, Any]]) -> str:
    """:meth:`hyswarm.verdict.Result.summary_line` of checks given as dicts."""
    rows = []
    for c in checks:
        st = str(c.get("status"))
        ev = str(c.get("evidence") or "floating-point")
        rows.append(Check(str(c.get("id", "")), "", st if st in STATUSES else "inconclusive",  # type: ignore[arg-type]
                          None, "", {}, ev if ev in EVIDENCE else "floating-point"))  # type: ignore[arg-type]  # fmt: skip
    return Result(tuple(rows)).summary_line()


def _agents(a: Any) -> str:
    if a == "all":
        return "all agents"
    idx = list(a)
    return (
        ("agent " if len(idx) == 1 else "agents ")
        + ", ".join(str(i) for i in idx[:12])
        + (" ..." if len(idx) > 12 else "")
    )


def gain_rows(gs: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """The gain set as ``(config key, meaning, value)`` rows, values as the TOML writes them."""
    if not gs:
        return []
    rows: list[tuple[str, str, str]] = []
    for key, meaning in (
        ("B", "velocity damping B_i of law (16) [1/s]"),
        ("Delta", "second damping Δ_i of law (16), 5×5 on the moments"),
    ):
        groups = gs.get(key) or []
        val = "; ".join(
            (f"{_agents(g['agents'])}: " if len(groups) > 1 else "") + format_value(g["value"])
            for g in groups
        )
        rows.append((f"gains.{key}", meaning, val))
    rows.append(
        ("gains.Gamma", "weight Γ of the potential Ξ (15), 5×5", format_value(gs.get("Gamma")))
    )
    rows.append(
        ("gains.nu", "weight ν of the estimation error in Ψ (18)", format_value(gs.get("nu")))
    )
    pw = gs.get("P")
    rows.append(
        ("gains.P", "weight P of the estimation error in Ψ = V + Σ e_iᵀ P e_i",
         "absent: (1+ν)I, the paper's Ψ (18)" if pw is None
         else ("Gamma: P = Γ" if pw == "Gamma" else format_value(pw)))
    )  # fmt: skip
    est = gs.get("estimator") or {}
    kind = est.get("kind")
    extra = {"pi": f", gamma = {format_value(est.get('gamma'))}",
             "ramp": f", alpha = {format_value(est.get('alpha'))}"}.get(str(kind), "")  # fmt: skip
    rows.append(("estimator.kind", "moment estimator: pi (17), dynamic (13), ramp (14)",
                 f"{kind!r}{extra}"))  # fmt: skip
    av = gs.get("avoidance")
    if av:
        for k, meaning in (
            ("r_s", "detection shell radius [m]"),
            ("alpha_s_deg", "detection shell half-angle [deg]"),
            ("k_gyro", "gyroscopic gain k_g (20)"),
            ("k_brake", "braking gain k_b (20)"),
            ("agents_as_obstacles", "agents avoid each other"),
            ("safety_radius", "a distance below this is a collision [m]"),
            ("hysteresis_r", "shell leave band (fraction of r_s)"),
            ("hysteresis_deg", "shell side/leave band [deg]"),
        ):
            rows.append((f"avoidance.{k}", meaning, format_value(av.get(k))))
    else:
        rows.append(("avoidance", "obstacle and collision avoidance", "none (no [avoidance])"))
    rows.append(("sim.max_step", "integrator step (RK4) [s]", format_value(gs.get("max_step"))))
    rows.append(("sim.t_end", "simulated time [s]", format_value(gs.get("t_end"))))
    for k, v in (gs.get("deployment") or {}).items():
        rows.append((f"deployment.{k}", "deployment model", format_value(v)))
    return rows


def _positions(trace: Any) -> Any:
    """Positions the advice's step bounds use: the trace's, else none."""
    if trace is None:
        return None
    return np.asarray(trace.p, dtype=float)


def report_content(result: Any, trace: Any | None) -> dict[str, Any]:
    """Everything a report shows, independent of the output format.

    Returns a dict with ``title, verdict, summary, advice, gains, checks, certificates,
    facts, notes, details, figures`` (the figures as ``(name, caption, png)``; the checks
    sorted failures first).  A bare trace (``result`` None) shows the checks stored in it
    by ``hyswarm simulate --out`` (``trace.report``).
    """
    d = _as_dict(result)
    if result is None and trace is not None:
        tm = getattr(trace, "report", None) or {}
        stored = tm.get("checks")
        if isinstance(stored, list) and stored:
            d["checks"] = [dict(c) for c in stored if isinstance(c, Mapping)]
            d["verdict"] = combine(str(c.get("status")) for c in d["checks"])
        if isinstance(tm.get("meta"), Mapping):
            d["meta"] = json.loads(to_json(tm["meta"]))
    meta: dict[str, Any] = d.get("meta") or {}
    checks: list[dict[str, Any]] = sort_checks(list(d.get("checks") or []))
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
            for k, label in (
                ("Xi", "final Ξ [m²/s²]"),
                ("min_distance", "min agent distance [m]"),
                ("min_clearance", "min obstacle clearance [m]"),
                ("switches", "mode switches"),
                ("psi_increase_max", "largest Ψ rise, f* constant [m²/s²]"),
            ):
                if k in s and s[k] is not None:
                    v = s[k]
                    facts.append((label, f"{v:.4g}" if isinstance(v, float) else v))
        except Exception as exc:  # a trace without a usable summary still gets its figures
            facts.append(("trace summary", f"unavailable ({type(exc).__name__})"))
    notes = [str(n) for n in meta.get("notes") or []]
    details = {k: v for k, v in meta.items() if k not in _DETAIL_SKIP}
    gs = meta.get("gain_set") or {}
    ctx = AdviceContext(gains=gs, positions=_positions(trace),
                        checks={str(c.get("id")): c for c in checks})  # fmt: skip
    advice = advise_all(checks, ctx)
    figs = _figures.render_all(trace=trace, checks=checks, meta=meta)
    return {
        "title": title,
        "verdict": d.get("verdict"),
        "summary": summary_line(checks) if checks else "",
        "advice": advice,
        "gains": gain_rows(gs),
        "checks": checks,
        "certificates": certificates,
        "facts": facts,
        "notes": notes,
        "details": details,
        "figures": figs,
    }


def trace_report_meta(config: Any) -> dict[str, Any]:
    """What a report of a bare trace needs from its config (gain set, obstacles, graph...).

    ``hyswarm simulate --out`` stores it in the trace (``Trace.report["meta"]``) with the
    simulation's checks (``Trace.report["checks"]``), so ``hyswarm report TRACE.npz`` shows both.
    """
    from ..validate import Settings, report_meta
    from ..validate.checks import initial_laplacian

    meta = report_meta(config, Settings(), initial_laplacian(config))
    for k in ("mode", "settings"):
        meta.pop(k, None)
    meta["gain_set"] = gain_set(config)
    return meta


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
            summary=content["summary"],
            advice=content["advice"],
            gains=content["gains"],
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
            summary=content["summary"],
            advice=content["advice"],
            gains=content["gains"],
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
