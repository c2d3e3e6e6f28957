"""Short notebook representations of :class:`~hyswarm.verdict.Result` and
:class:`~hyswarm.trace.Trace`, and :meth:`Trace.to_xarray`.

The classes keep one-line methods that call these functions, so the representations live
in one place and the classes stay small.  ``repr`` is one line (a trace's arrays are never
dumped: ``repr(trace)`` used to be a 40 KB array dump); ``_repr_html_`` is a small table.
"""

from __future__ import annotations

import html
import math
from typing import Any

__all__ = ["result_html", "result_repr", "trace_html", "trace_repr", "trace_to_xarray"]

_ORDER = {"fail": 0, "inconclusive": 1, "pass": 2, "info": 3}
_COLOUR = {"fail": "#b00020", "inconclusive": "#b26a00", "pass": "#1b7f3b", "info": "#555"}
_MAX_IDS = 4


def _num(x: Any, unit: str = "") -> str:
    if x is None:
        return "n/a"
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(f):
        return "n/a"
    return f"{f:.4g}{(' ' + unit) if unit else ''}"


# ----------------------------------------------------------------------------- Result


def result_repr(result: Any) -> str:
    """``<Result fail: 1 fail, 20 pass (3 proofs), 2 info; failing: a, b>``."""
    bad = [c.id for c in result.checks if c.status in ("fail", "inconclusive")]
    text = f"<Result {result.verdict}: {result.summary_line()}"
    if bad:
        more = f" (+{len(bad) - _MAX_IDS} more)" if len(bad) > _MAX_IDS else ""
        kind = "failing" if any(c.status == "fail" for c in result.checks) else "inconclusive"
        text += f"; {kind}: {', '.join(bad[:_MAX_IDS])}{more}"
    return text + ">"


def result_html(result: Any) -> str:
    """The verdict and every check, failures first, as an HTML table."""
    e = html.escape
    v = result.verdict
    rows = []
    for c in sorted(result.checks, key=lambda c: _ORDER.get(c.status, 9)):
        detail = c.detail if len(c.detail) <= 160 else c.detail[:157] + "..."
        rows.append(
            f"<tr><td style='color:{_COLOUR.get(c.status, '#000')}'><b>{e(c.status)}</b></td>"
            f"<td><code>{e(c.id)}</code></td><td>{e(_num(c.margin))}</td>"
            f"<td>{e(c.evidence)}</td><td>{e(detail)}</td></tr>"
        )
    return (
        f"<div><p><b style='color:{_COLOUR.get(v, '#000')}'>{e(v.upper())}</b> "
        f"&mdash; {e(result.summary_line())}</p>"
        "<table><thead><tr><th>status</th><th>check</th><th>margin</th><th>evidence</th>"
        f"<th>detail</th></tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
    )


# ----------------------------------------------------------------------------- Trace


def _trace_facts(trace: Any) -> list[tuple[str, str]]:
    s = trace.summary()
    t = trace.t
    span = f"{float(t[0]):.4g}..{float(t[-1]):.4g} s" if len(t) else "empty"
    return [
        ("scenario", str(s.get("config") or "?")),
        ("n", f"{trace.n} agents"),
        ("T", f"{len(t)} samples"),
        ("t", span),
        ("status", str(s.get("status", "?"))),
        ("switches", str(s.get("switches", "?"))),
        ("final Xi", _num(s.get("Xi"))),
        ("min distance", _num(s.get("min_distance"), "m")),
        ("psi rise", _num(s.get("psi_increase_max"))),
    ]


def trace_repr(trace: Any) -> str:
    """``<Trace 'name': n=20 agents, T=6001 samples, t=0..60 s, status=completed, ...>``."""
    facts = _trace_facts(trace)
    name = facts[0][1]
    body = ", ".join(f"{k}={v}" for k, v in facts[1:])
    return f"<Trace {name!r}: {body}>"


def trace_html(trace: Any) -> str:
    """A two-column table of the trace's facts (no arrays)."""
    e = html.escape
    rows = "".join(f"<tr><th style='text-align:left'>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in _trace_facts(trace))
    return f"<div><b>hyswarm Trace</b><table>{rows}</table></div>"


# (dims of each recorded array; the ones a trace has are exported)
_DIMS: dict[str, tuple[str, ...]] = {
    "p": ("time", "agent", "axis"),
    "v": ("time", "agent", "axis"),
    "x": ("time", "agent", "moment"),
    "f": ("time", "moment"),
    "f_star": ("time", "moment"),
    "mode": ("time", "agent"),
    "target": ("time", "agent"),
    "xi": ("time",),
    "V": ("time",),
    "U": ("time",),
    "psi": ("time",),
    "min_distance": ("time",),
    "clearance": ("time",),
    "lambda2": ("time",),
}
_UNITS = {"p": "m", "v": "m/s", "min_distance": "m", "clearance": "m", "time": "s"}
MOMENTS = ("mu_x", "mu_y", "M2x", "Mxy", "M2y")


def trace_to_xarray(trace: Any) -> Any:
    """The trace as an :class:`xarray.Dataset` (coordinates ``time`` in seconds, ``agent``,
    ``axis`` = x, y and ``moment`` = mu_x, mu_y, M2x, Mxy, M2y)."""
    try:
        import xarray as xr
    except ImportError:
        raise ImportError(
            "Trace.to_xarray needs xarray, an optional dependency: pip install 'hyswarm[xarray]'"
        ) from None
    import numpy as np

    data = {}
    for name, dims in _DIMS.items():
        arr = getattr(trace, name, None)
        if arr is None:
            continue
        arr = np.asarray(arr)
        if arr.ndim != len(dims):
            continue
        data[name] = xr.Variable(dims, arr, attrs={"units": _UNITS[name]} if name in _UNITS else {})
    coords = {
        "time": ("time", np.asarray(trace.t), {"units": "s"}),
        "agent": np.arange(trace.n),
        "axis": ["x", "y"],
        "moment": list(MOMENTS),
    }
    s = trace.summary()
    attrs = {
        k: v
        for k, v in {
            "scenario": s.get("config"),
            "status": s.get("status"),
            "switches": s.get("switches"),
            "wall_s": s.get("wall_s"),
        }.items()
        if isinstance(v, str | int | float)
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)
