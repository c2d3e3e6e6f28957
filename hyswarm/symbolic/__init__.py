"""Symbolic models of the closed loop and the audit of the paper's claims (``hyswarm prove``).

Public names: :func:`run_audit`, :func:`obligation_ids`, :func:`cli_main`, and
:func:`~hyswarm.symbolic.conditions.psi_condition_matrix` (plain numpy).  sympy is only imported
when an obligation is decided or a model is built (``hyswarm.symbolic.models``).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from .audit import format_table, obligation_ids, run_audit, write_certificate
from .conditions import (
    delta_lower_bound,
    delta_threshold,
    psi_condition_margin,
    psi_condition_matrix,
)

__all__ = [
    "cli_main",
    "delta_lower_bound",
    "delta_threshold",
    "format_table",
    "obligation_ids",
    "psi_condition_margin",
    "psi_condition_matrix",
    "run_audit",
    "write_certificate",
]

EXIT_OK = 0
EXIT_UNDECIDED = 3


def _audit_with_progress(only: Any, budget_s: float, json: Any) -> list[Any]:
    """``run_audit(only)`` one obligation at a time, with a stage per paper section and a bar
    over its obligations on a terminal (:mod:`hyswarm._progress`); same results, same order."""
    from .._progress import Progress, enabled
    from .audit import _select

    selected = _select(only)  # raises ConfigError for an unknown id before any work
    sections = list(dict.fromkeys(sp.section for sp in selected))
    out: list[Any] = []
    with Progress("prove", sections, on=enabled(json=json)) as pg:
        for sec in sections:
            mine = [sp for sp in selected if sp.section == sec]
            with pg.stage(sec, total=len(mine), unit="obligation") as bar:
                for sp in mine:
                    bar.set_postfix_str(sp.id)
                    out += run_audit([sp.id], budget_s=budget_s)
                    bar.update(1)
        unknown = sum(o.status == "unknown" for o in out)
        pg.close(final=f"{len(out)} obligations, {unknown} unknown")
    by_id = {o.id: o for o in out}
    return [by_id[sp.id] for sp in selected]


def cli_main(args: Any) -> int:
    """``hyswarm prove [--json PATH] [--only ID ...] [--latex DIR] [--budget S]``.

    Prints the table of obligations; exit 0 when the audit ran (a refuted claim is a finding),
    3 when an obligation stayed ``unknown`` (budget exhausted or undecided).  An unknown
    ``--only`` id raises :class:`~hyswarm.errors.ConfigError` (exit 2 in the CLI).
    """
    from .audit import write_json_report, write_latex_dir

    only = getattr(args, "only", None)
    if isinstance(only, str):
        only = [only]
    budget = getattr(args, "budget", None)
    budget_s = 60.0 if budget is None else float(budget)
    t0 = time.perf_counter()
    obligations = _audit_with_progress(only, budget_s, getattr(args, "json", None))
    wall = time.perf_counter() - t0
    print(format_table(obligations))
    print(f"wall time: {wall:.1f} s")
    if getattr(args, "json", None):
        write_json_report(args.json, obligations)
    if getattr(args, "latex", None):
        write_latex_dir(args.latex, obligations)
    for o in obligations:
        if o.data.get("discrepancies"):
            print(
                f"{o.id}: numeric experiment disagrees with the derivation "
                f"(status unchanged): {o.data['discrepancies']}",
                file=sys.stderr,
            )
    if any(o.status == "unknown" for o in obligations):
        print("some obligations are undecided (status unknown)", file=sys.stderr)
        return EXIT_UNDECIDED
    return EXIT_OK
