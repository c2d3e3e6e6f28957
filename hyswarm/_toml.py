"""A minimal TOML writer for scenario documents (``tomllib`` only reads).

:func:`dumps` writes the subset of TOML that scenario files use: top-level keys, one
``[table]`` per section, nested tables and lists of tables as inline tables (one per line
for lists), strings, booleans, integers, floats (``inf``/``nan`` too) and nested arrays.
``tomllib.loads(dumps(doc)) == doc`` for every such document (tested).  Written here rather
than adding a dependency: the subset is small and the round trip is what matters.

:func:`flatten` and :func:`key_diff` give the key-level view (dotted keys such as
``gains.Delta`` or ``reference.waypoints[2].t``) that ``hyswarm compare`` and
``hyswarm tune`` print.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps", "flatten", "format_value", "key_diff", "set_dotted"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = out.replace("\n", "\\n").replace("\t", "\\t").replace("\r", "\\r")
    out = "".join(c if 0x20 <= ord(c) != 0x7F else f"\\u{ord(c):04x}" for c in out)
    return f'"{out}"'


def format_value(v: Any) -> str:
    """One TOML value (inline form)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest round-tripping repr; always has '.', 'e' or is inf/nan
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_key(str(k))} = {format_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return format_value(v.tolist())
    raise TypeError(f"cannot write {type(v).__name__} as TOML: {v!r}")


def _entry(k: str, v: Any) -> str:
    if isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
        rows = ",\n".join("  " + format_value(x) for x in v)
        return f"{_key(k)} = [\n{rows},\n]"
    return f"{_key(k)} = {format_value(v)}"


def dumps(doc: Mapping[str, Any], *, header: str = "") -> str:
    """TOML text of ``doc`` (top-level scalars first, then one ``[table]`` per mapping).

    ``header`` is written first as ``#`` comment lines.
    """
    lines: list[str] = [f"# {h}".rstrip() for h in header.splitlines()] if header else []
    tables = [(k, v) for k, v in doc.items() if isinstance(v, Mapping)]
    for k, v in doc.items():
        if not isinstance(v, Mapping):
            lines.append(_entry(str(k), v))
    for k, v in tables:
        if lines:
            lines.append("")
        lines.append(f"[{_key(str(k))}]")
        lines.extend(_entry(str(kk), vv) for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def flatten(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted keys to leaf values: tables recurse (``a.b``), lists of tables index (``a[0].b``).

    Lists of numbers (vectors, matrices) are leaves.
    """
    out: dict[str, Any] = {}
    if isinstance(doc, Mapping):
        for k, v in doc.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(doc, list) and doc and all(isinstance(x, Mapping) for x in doc):
        for i, v in enumerate(doc):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = doc
    return out


def key_diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Key-level difference of two documents: ``[{"key", "a", "b", "change"}]``, sorted by key.

    ``change`` is ``changed``, ``added`` (only in ``b``) or ``removed`` (only in ``a``);
    the missing side is ``None``.  Values compare exactly (``1`` and ``1.0`` are equal).
    """
    fa, fb = flatten(a), flatten(b)
    out = []
    for k in sorted(set(fa) | set(fb)):
        if k in fa and k in fb:
            if fa[k] != fb[k]:
                out.append({"key": k, "a": fa[k], "b": fb[k], "change": "changed"})
        elif k in fb:
            out.append({"key": k, "a": None, "b": fb[k], "change": "added"})
        else:
            out.append({"key": k, "a": fa[k], "b": None, "change": "removed"})
    return out


def set_dotted(doc: dict[str, Any], key: str, value: Any) -> None:
    """Set ``doc["a"]["b"] = value`` for ``key = "a.b"`` (tables created as needed)."""
    parts = key.split(".")
    cur = doc
    for p in parts[:-1]:
        nxt = cur.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            cur[p] = nxt
        cur = nxt
    cur[parts[-1]] = value
