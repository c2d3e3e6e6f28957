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
