"""The shape of one audited claim: its identity, where it is printed, and how it is decided."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Outcome:
    """What deciding an obligation produced (the runner adds id, claim and source)."""

    status: str
    condition: str | None
    detail: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Spec:
    """One proof obligation: ``run()`` decides it (sympy derivation + numpy re-check)."""

    id: str
    source: str
    claim: str
    section: str
    run: Callable[[], Outcome]


def latex(expr: Any) -> str:
    """LaTeX of a sympy expression (imported lazily)."""
    import sympy as sp

    return str(sp.latex(expr))


def num(a: Any) -> Any:
    """Plain JSON-friendly numbers (lists of floats) from numpy / sympy values."""
    arr = np.asarray(a, dtype=float)
    return arr.tolist() if arr.ndim else float(arr)


def experiment(
    name: str,
    measured: float,
    predicted: float,
    *,
    scale: float,
    scale_name: str,
    rtol: float,
    kind: str = "equal",
) -> dict[str, Any]:
    """A numeric experiment recorded beside a status as evidence (it never decides the status).

    ``kind`` is ``"equal"`` (``|measured - predicted| <= rtol*scale``), ``"at_most"``
    (``measured <= predicted + rtol*scale``) or ``"at_least"`` (``measured >= predicted -
    rtol*scale``).  ``scale`` is the size of the quantity (named by ``scale_name``), so the
    tolerance is relative (a negative ``rtol`` demands a clearance: a strict inequality that
    round-off cannot fake).  An experiment that does not agree is listed by the runner in
    ``data["discrepancies"]``: a bug in the derivation or in the experiment, and a failing test.
    """
    m, p, sc = float(measured), float(predicted), abs(float(scale))
    tol = rtol * sc
    if kind == "equal":
        agrees = abs(m - p) <= tol
    elif kind == "at_most":
        agrees = m <= p + tol
    elif kind == "at_least":
        agrees = m >= p - tol
    else:
        raise ValueError(f"kind: expected equal|at_most|at_least, got {kind!r}")
    return {
        "name": name,
        "kind": kind,
        "measured": m,
        "predicted": p,
        "scale": sc,
        "scale_name": scale_name,
        "rtol": rtol,
        "tolerance": tol,
        "agrees": bool(agrees and np.isfinite(m)),
    }


def discrepancies(data: dict[str, Any]) -> list[str]:
    """Names of the experiments in ``data["evidence"]`` that disagree with the derivation."""
    return [e["name"] for e in data.get("evidence", []) if not e["agrees"]]
