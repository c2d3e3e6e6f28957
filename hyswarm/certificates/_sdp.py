"""Shared solve-and-recheck machinery for every certificate.

Every semidefinite programme in :mod:`hyswarm.certificates` goes through
:func:`solve`, which runs cvxpy with Clarabel and records the solver's status,
but **the status is never the verdict**.  The verdict comes from
:func:`classify`, which looks at the margin recomputed in numpy
(:func:`psd_margin`: smallest eigenvalue of the symmetrised returned matrix)
and downgrades to ``inconclusive`` when the solver failed, reported
``optimal_inaccurate``, or the re-checked margin is not positive.

Named settings
--------------
``EPS``
    The strictness margin handed to solvers in place of strict inequalities
    (``P >> EPS * I`` rather than ``P > 0``).  Problems are normalised (trace or
    norm of the Lyapunov matrix fixed) so that this number is scale-free.
``RECHECK_TOL``
    A re-checked margin must exceed this for a ``pass``; it sits well above the
    round-off of the eigenvalue computation of the small matrices involved
    (``n * ||M|| * 2.2e-16`` with ``n <= 10`` and ``||M|| = O(1)``).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..verdict import Check, Status

__all__ = [
    "EPS",
    "OK_STATUSES",
    "RECHECK_TOL",
    "SolveInfo",
    "classify",
    "make_check",
    "psd_margin",
    "solve",
    "sym",
]

EPS = 1e-6
RECHECK_TOL = 1e-9
OK_STATUSES = ("optimal",)
Array = NDArray[np.float64]


@dataclass(frozen=True)
class SolveInfo:
    """What the solver said: status string, objective value, wall time, iterations."""

    status: str
    value: float | None
    seconds: float
    iterations: int | None = None
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in OK_STATUSES

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "value": self.value,
            "seconds": self.seconds,
            "iterations": self.iterations,
            **({"message": self.message} if self.message else {}),
        }


def solve(problem: cp.Problem, *, solver: str = "CLARABEL", **solver_options: Any) -> SolveInfo:
    """Solve ``problem`` with ``solver`` (Clarabel by default), never raising on solver failure.

    Returns
    -------
    SolveInfo
        ``status`` is cvxpy's status string, or ``"solver_error"`` when the solver
        raised; ``value`` is ``None`` unless the status is (possibly inaccurately) optimal.
    """
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cvxpy warns on inaccurate solutions; we classify them
            problem.solve(solver=solver, **solver_options)
    except cp.error.SolverError as exc:
        return SolveInfo("solver_error", None, time.perf_counter() - t0, None, str(exc))
    seconds = time.perf_counter() - t0
    status = str(problem.status)
    iters = None
    stats = problem.solver_stats
    if stats is not None and stats.num_iters is not None:
        iters = int(stats.num_iters)
    value = problem.value if status in ("optimal", "optimal_inaccurate") else None
    val = None if value is None else float(value)
    return SolveInfo(status, val, seconds, iters)


def sym(m: ArrayLike) -> Array:
    """Symmetric part ``(M + M^T) / 2`` of a square matrix (or a stack of them)."""
    a = np.asarray(m, dtype=float)
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def psd_margin(m: ArrayLike) -> float:
    """Smallest eigenvalue of the symmetric part of ``m`` (numpy ``eigvalsh``): the re-check.

    A stack ``(k, d, d)`` returns the minimum over the stack.
    """
    a = sym(m)
    if a.size == 0:
        return float("inf")
    return float(np.min(np.linalg.eigvalsh(a)))


def classify(info: SolveInfo | None, margin: float | None, *, tol: float = RECHECK_TOL) -> Status:
    """``pass`` only if the solver (when there was one) reported ``optimal`` AND ``margin > tol``.

    Everything else is ``inconclusive``: a ``fail`` needs a separate, explicit
    counterexample and is never inferred from a solver status.
    """
    if info is not None and not info.ok:
        return "inconclusive"
    if margin is None or not np.isfinite(margin) or margin <= tol:
        return "inconclusive"
    return "pass"


def make_check(
    id: str,
    title: str,
    status: Status,
    margin: float | None,
    detail: str,
    **data: Any,
) -> Check:
    """Build a :class:`~hyswarm.verdict.Check`, converting numpy values in ``data`` to lists."""
    clean: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, np.ndarray):
            clean[k] = v.tolist()
        elif isinstance(v, SolveInfo):
            clean[k] = v.to_dict()
        elif isinstance(v, np.generic):
            clean[k] = v.item()
        else:
            clean[k] = v
    m = None if margin is None or not np.isfinite(margin) else float(margin)
    return Check(id=id, title=title, status=status, margin=m, detail=detail, data=clean)
