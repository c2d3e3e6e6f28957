"""One self-contained HTML page: verdict, checks, figures (base64 PNG), details.

The page loads nothing from the network: no external URL, no script, styles
inline, images as ``data:`` URIs, and a Content-Security-Policy that forbids
everything else.  Every user-supplied string (scenario name, file names, check
details) goes through :func:`html.escape`.
"""

from __future__ import annotations

import base64
import html
import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

from .advice import Advice
from .figures import Figure

__all__ = ["render_html", "fmt_margin"]

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;max-width:1240px;
color:#222;padding:0 1.2em}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;border-bottom:1px solid #ddd;
padding-bottom:.2em;margin-top:1.6em}
.verdict{display:inline-block;font-size:1.6em;font-weight:700;padding:.25em .8em;
border-radius:.3em;color:#fff;letter-spacing:.05em}
.v-pass{background:#2e7d32} .v-fail{background:#c62828} .v-inconclusive{background:#ef6c00}
.v-none{background:#666}
table{border-collapse:collapse;width:100%;font-size:.88em} th,td{border:1px solid #ddd;
padding:.3em .5em;vertical-align:top;text-align:left} th{background:#f5f5f5}
td.num{text-align:right;font-family:ui-monospace,monospace;white-space:nowrap}
.s-pass{color:#2e7d32;font-weight:600} .s-fail{color:#c62828;font-weight:700}
.s-inconclusive{color:#ef6c00;font-weight:600} .s-info{color:#777}
tr.r-fail{background:#fff3f3} tr.r-inconclusive{background:#fff8ee} tr.r-info{color:#666}
.evidence{font-size:.85em;white-space:nowrap}
.todo{border:2px solid #c62828;border-radius:.4em;padding:.4em 1em .8em 1em;margin:1em 0;
background:#fffafa} .todo.ok{border-color:#2e7d32;background:#f7fff7}
.todo h2{border:none;margin-top:.5em} .todo ol{padding-left:1.4em;margin:.3em 0}
.todo li{margin:.5em 0} .todo .change{display:block;margin-top:.2em;font-family:ui-monospace,
monospace;font-size:.88em;background:#f3f3f3;padding:.2em .4em;border-radius:.2em}
figure{margin:1em 0} figure img{width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.85em;color:#555} code,pre{font-family:ui-monospace,monospace;font-size:.85em}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto} .summary{margin:.6em 0 1em 0;font-size:1.05em}
"""

_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def fmt_margin(m: Any) -> str:
    """A margin as text: ``—`` when absent, 4 significant digits otherwise."""
    if m is None:
        return "—"
    try:
        return f"{float(m):.4g}"
    except (TypeError, ValueError):
        return str(m)


def _anchor(check_id: Any) -> str:
    """The element id of a check's row in the check table (letters, digits, ``-``, ``_``, ``.``)."""
    return "check-" + re.sub(r"[^A-Za-z0-9_.-]", "_", str(check_id))


def _check_rows(checks: Sequence[Mapping[str, Any]], *, anchors: bool = False) -> str:
    rows = []
    for c in checks:
        st = str(c.get("status", ""))
        rid = f' id="{_anchor(c.get("id", ""))}"' if anchors else ""
        rows.append(
            f'<tr class="r-{_e(st)}" data-status="{_e(st)}"{rid}>'
            f'<td class="s-{_e(st)}">{_e(st)}</td>'
            f'<td class="evidence">{_e(c.get("evidence") or "—")}</td>'
            f"<td><code>{_e(c.get('id', ''))}</code></td>"
            f"<td>{_e(c.get('title', ''))}</td>"
            f'<td class="num">{_e(fmt_margin(c.get("margin")))}</td>'
            f"<td>{_e(c.get('detail', ''))}</td>"
            "</tr>"
        )
    return "\n".join(rows)


_CHECK_HEAD = (
    "<thead><tr><th>status</th><th>evidence</th><th>id</th><th>check</th><th>margin</th>"
    "<th>detail</th></tr></thead>"
)


def _advice_box(verdict: str | None, advice: Sequence[Advice]) -> str:
    if not advice:
        if verdict == "pass":
            return (
                '<section class="todo ok" id="advice"><h2>What failed and what to change</h2>'
                "<p>Nothing: every check passed.</p></section>"
            )
        return ""
    items = []
    for a in advice:
        items.append(
            f'<li data-check="{_e(a.check_id)}"><span class="s-{_e(a.status)}">{_e(a.status)}</span> '
            f'<a href="#{_anchor(a.check_id)}"><code>{_e(a.check_id)}</code></a>: {_e(a.problem)}'
            f'<span class="change">change: {_e(a.change)}</span></li>'
        )
    return (
        '<section class="todo" id="advice"><h2>What failed and what to change</h2>'
        "<p>One entry per check that did not pass. The changes are derived from the check's "
        "data; validate the new gain set again.</p>"
        f"<ol>{''.join(items)}</ol></section>"
    )


def _figure(fig: Figure) -> str:
    name, title, png = fig
    b64 = base64.b64encode(png).decode("ascii")
    return (
        f'<figure id="fig-{_e(name)}"><img alt="{_e(title)}" '
        f'src="data:image/png;base64,{b64}"><figcaption>{_e(title)}</figcaption></figure>'
    )


def render_html(
    *,
    title: str,
    verdict: str | None,
    checks: Sequence[Mapping[str, Any]],
    figures: Sequence[Figure],
    summary: str = "",
    advice: Sequence[Advice] = (),
    gains: Sequence[tuple[str, str, str]] = (),
    certificates: Sequence[Mapping[str, Any]] = (),
    facts: Sequence[tuple[str, Any]] = (),
    notes: Sequence[str] = (),
    details: Mapping[str, Any] | None = None,
) -> str:
    """The report page as a string.

    Parameters
    ----------
    title : str
        Scenario name (escaped).
    verdict : str or None
        ``pass | fail | inconclusive``, or ``None`` for a trace-only report.
    checks : sequence of mapping
        Checks as in the JSON output (``id, title, status, margin, detail, evidence``), in
        the order shown (the caller sorts them failures first).
    figures : sequence of Figure
        ``(name, caption, png)`` triples, embedded as base64.
    summary : str, keyword-only
        The summary line (``4 fail, 20 pass (7 proofs), 12 info``).
    advice : sequence of Advice, keyword-only
        The "What failed and what to change" entries (:mod:`hyswarm.report.advice`).
    gains : sequence of (key, meaning, value), keyword-only
        The gain set under test.
    certificates : sequence of mapping, keyword-only
        The certificate checks, listed again with their margins.
    facts : sequence of (label, value), keyword-only
        Short key/value lines shown under the verdict (config file, timings...).
    notes : sequence of str, keyword-only
        Free-text paragraphs (parameters chosen by hyswarm, caveats).
    details : mapping, keyword-only
        Extra machine-readable data shown as escaped JSON at the end.
    """
    vclass = f"v-{verdict}" if verdict in ("pass", "fail", "inconclusive") else "v-none"
    vtext = verdict.upper() if verdict else "NO VERDICT (trace only, no checks stored)"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n<link rel="icon" href="data:,">',
        f"<title>hyswarm report: {_e(title)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>hyswarm stability report: {_e(title)}</h1>",
        f'<div class="verdict {vclass}" id="verdict">{_e(vtext)}</div>',
        f'<p class="summary" id="summary">{_e(summary)}</p>' if summary else "",
        _advice_box(verdict, advice),
    ]
    if gains:
        parts += [
            "<h2>Gain set under test</h2>",
            '<table id="gains"><thead><tr><th>key</th><th>meaning</th><th>value</th></tr>'
            "</thead><tbody>",
            *[f"<tr><td><code>{_e(k)}</code></td><td>{_e(m)}</td><td><code>{_e(v)}</code></td></tr>"
              for k, m, v in gains],
            "</tbody></table>",
        ]  # fmt: skip
    if checks:
        parts += [
            "<h2>Checks</h2>",
            "<p>Failures first, then inconclusive, pass and info rows (info rows do not bear on "
            "the verdict). Evidence: what a status rests on (exact or interval arithmetic is a "
            "proof; floating-point, sampled and simulation are not).</p>",
            f'<table id="checks">{_CHECK_HEAD}<tbody>',
            _check_rows(checks, anchors=True),
            "</tbody></table>",
        ]
    if facts:
        parts.append("<h2>Scenario</h2>")
        parts.append('<table id="facts"><tbody>')
        parts += [f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in facts]
        parts.append("</tbody></table>")
    if figures:
        parts.append("<h2>Figures</h2>")
        parts += [_figure(f) for f in figures]
    if certificates:
        parts += [
            "<h2>Certificates and their margins</h2>",
            "<p>Each certificate is re-checked independently of the solver status: in exact "
            "rational or interval arithmetic where the evidence column says <em>exact</em> or "
            "<em>interval</em> (a proof), in floating point otherwise; the margin is that "
            "re-check.</p>",
            f'<table id="certificates">{_CHECK_HEAD}<tbody>',
            _check_rows(certificates),
            "</tbody></table>",
        ]
    if notes:
        parts.append("<h2>Notes</h2>")
        parts += [f"<p>{_e(n)}</p>" for n in notes]
    if details:
        text = json.dumps(details, indent=1, default=str, allow_nan=True)
        parts += ["<h2>Details</h2>", f"<pre>{_e(text)}</pre>"]
    parts.append(
        "<p><small>Generated by hyswarm. Self-contained: no network access needed.</small></p>"
    )
    parts.append("</body></html>")
    return "\n".join(p for p in parts if p) + "\n"
