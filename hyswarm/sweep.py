r"""``hyswarm sweep CONFIG --vary KEY=LO:HI:N [--vary ...]``: margins and verdicts over a grid.

Each ``--vary`` names a dotted config key (``gains.Delta``, ``gains.nu``,
``avoidance.k_brake``, ``sim.max_step``...) and ``N`` evenly spaced values from ``LO`` to
``HI`` (``N = 1`` takes ``LO``).  A scalar is written in place of the key's value, so a
scalar gain expands as the config allows (``gains.Delta = 5`` is 5·I₅, ``gains.B = 2`` is
2·I₂ for every agent); ``KEY[i]`` sets entry ``i`` of a list value instead (``gains.Gamma[2]``
is the third diagonal entry of a diagonal Γ).  One or two ``--vary`` give a line or a heat
map; every grid point is loaded like a file (a value the config rejects, e.g. Γ ≤ 0, is
bad input naming the key and the grid value, before anything runs).

The grid points run on Dask: a local cluster started inside the command with
:func:`hyswarm.campaign.dask_client` (``--workers``, default 2 single-threaded process
workers), each point one task.  What runs at a point (``--mode``):
``certificates`` the structural checks and ``hyswarm check``'s certificates (seconds per
point; no simulation), ``quick`` ``validate --quick``, ``full`` ``validate``.

Outputs: a table on stdout, ``--report OUT.html`` (self-contained: the verdict map and one
chart per check whose status changes over the grid or that fails somewhere, margins with
their zero line, PNGs embedded as base64, through :func:`hyswarm.report.html.render_html`),
``--json PATH`` (``{"verdict", "checks", "keys", "values", "points"}``; each grid point is
one row of ``checks``, id ``point[KEY=VALUE,...]``, status its verdict, margin that of its
first failing check, in that check's own unit, or null when every check passes).  Exit status: 0 if some grid point passes, 1 if none does and one fails,
3 if every point is inconclusive; 2 for bad input.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _toml
from .config import Config, config_from_dict, load_config
from .errors import ConfigError
from .verdict import EXIT_CODES, Check, combine

__all__ = ["Axis", "cli_main", "parse_vary", "point_doc", "run_point", "sweep"]

MODES = ("certificates", "quick", "full")
MAX_POINTS = 400
"""Largest grid (a guard against a typo such as N = 1000 on two axes)."""
MAX_CHARTS = 8
"""At most this many per-check margin charts in the report."""

_VARY = re.compile(r"^(?P<key>[A-Za-z_][\w.]*?)(?:\[(?P<idx>\d+)\])?=(?P<lo>[^:]+):(?P<hi>[^:]+):(?P<n>[^:]+)$")


@dataclass(frozen=True)
class Axis:
    """One ``--vary``: dotted key, optional list index, and the grid values."""

    key: str
    index: int | None
    values: tuple[float, ...]

    @property
    def label(self) -> str:
        return self.key + ("" if self.index is None else f"[{self.index}]")


def parse_vary(text: str) -> Axis:
    """``KEY=LO:HI:N`` or ``KEY[i]=LO:HI:N`` -> :class:`Axis` (bad input names ``--vary``)."""
    m = _VARY.match(text.strip())
    if m is None:
        raise ConfigError("--vary", f"expected KEY=LO:HI:N (e.g. gains.Delta=0:20:11), got {text!r}")
    try:
        lo, hi, n = float(m["lo"]), float(m["hi"]), int(m["n"])
    except ValueError:
        raise ConfigError("--vary", f"expected numbers LO:HI and an integer N, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or n < 1:
        raise ConfigError("--vary", f"expected finite LO, HI and N >= 1, got {text!r}")
    vals = (lo,) if n == 1 else tuple(float(v) for v in np.linspace(lo, hi, n))
    return Axis(m["key"], None if m["idx"] is None else int(m["idx"]), vals)


def _get(doc: Mapping[str, Any], key: str) -> Any:
    cur: Any = doc
    for p in key.split("."):
        if not isinstance(cur, Mapping) or p not in cur:
            return None
        cur = cur[p]
    return cur


def point_doc(raw: Mapping[str, Any], axes: Sequence[Axis], values: Sequence[float]) -> dict[str, Any]:
    """The scenario document at one grid point (a deep copy of ``raw`` with the values set)."""
    doc = copy.deepcopy(dict(raw))
    for ax, v in zip(axes, values, strict=True):
        if ax.index is None:
            _toml.set_dotted(doc, ax.key, float(v))
            continue
        cur = _get(doc, ax.key)
        if not isinstance(cur, list) or ax.index >= len(cur):
            raise ConfigError("--vary", f"{ax.label}: {ax.key} is not a list with an entry {ax.index} "
                              f"(its value is {cur!r})")  # fmt: skip
        new = list(cur)
        new[ax.index] = float(v)
        _toml.set_dotted(doc, ax.key, new)
    return doc


def _grid(axes: Sequence[Axis]) -> list[tuple[float, ...]]:
    import itertools

    return [tuple(p) for p in itertools.product(*(a.values for a in axes))]


def run_point(doc: dict[str, Any], mode: str) -> dict[str, Any]:
    """Run one grid point (a Dask task): ``{"verdict", "checks": [{id, title, status, margin}]}``."""
    from .certificates import run_checks
    from .validate import run
    from .validate.checks import structural_checks

    try:
        cfg = config_from_dict(doc)
    except ConfigError as exc:  # validated up front; a defensive record, not a crash
        return {"verdict": "inconclusive", "checks": [], "error": str(exc)}
    if mode == "certificates":
        checks: list[Check] = [*structural_checks(cfg), *run_checks(cfg)]
    else:
        checks = list(run(cfg, quick=mode == "quick").result.checks)
    return {
        "verdict": combine(c.status for c in checks),
        "checks": [{"id": c.id, "title": c.title, "status": c.status, "margin": c.margin}
                   for c in checks],  # fmt: skip
        "error": None,
    }


def sweep(
    config: Config,
    axes: Sequence[Axis],
    *,
    mode: str = "certificates",
    workers: int = 2,
    client: Any = None,
) -> dict[str, Any]:
    """Run every grid point on Dask; the JSON document of the module docstring."""
    from .campaign import dask_client

    if not axes or len(axes) > 2:
        raise ConfigError("--vary", f"expected one or two --vary, got {len(axes)}")
    if mode not in MODES:
        raise ConfigError("--mode", f"expected one of {', '.join(MODES)}, got {mode!r}")
    grid = _grid(axes)
    if len(grid) > MAX_POINTS:
        raise ConfigError("--vary", f"grid of {len(grid)} points; at most {MAX_POINTS}")
    docs = []
    for pt in grid:  # every point is loaded before any work: bad values are bad input
        doc = point_doc(config.raw, axes, pt)
        try:
            config_from_dict(doc, source=config.source)
        except ConfigError as exc:
            where = ", ".join(f"{a.label}={v:g}" for a, v in zip(axes, pt, strict=True))
            msg = str(exc).removeprefix(f"{exc.field}: ")
            raise ConfigError(exc.field, f"{msg} (at grid point {where})") from None
        docs.append(doc)
    with dask_client(workers=workers, client=client) as c:
        futs = [c.submit(run_point, d, mode, pure=False) for d in docs]
        recs = c.gather(futs)
    points = []
    rows = []
    for pt, rec in zip(grid, recs, strict=True):
        vals = {a.label: v for a, v in zip(axes, pt, strict=True)}
        points.append({"values": vals, **rec})
        failing = [ch for ch in rec["checks"] if ch["status"] in ("fail", "inconclusive")]
        first = next((ch for ch in failing if ch["status"] == "fail"), failing[0] if failing else None)
        rows.append(
            {
                "id": "point[" + ",".join(f"{k}={v:g}" for k, v in vals.items()) + "]",
                "title": "grid point " + ", ".join(f"{k} = {v:g}" for k, v in vals.items()),
                "status": rec["verdict"],
                "margin": None if first is None else first["margin"],
                "detail": (f"{first['id']} {first['status']}"
                           + (f" (margin {first['margin']:.4g})" if first["margin"] is not None else "")
                           + (f"; also not passing: {', '.join(ch['id'] for ch in failing if ch is not first)}"
                              if len(failing) > 1 else ""))
                if first is not None else "every check passes",  # fmt: skip
                "evidence": "floating-point" if mode == "certificates" else "simulation",
            }
        )
    verdicts = [r["status"] for r in rows]
    if "pass" in verdicts:
        overall = "pass"
    elif "fail" in verdicts:
        overall = "fail"
    else:
        overall = "inconclusive"
    return {
        "verdict": overall,
        "mode": mode,
        "config": config.source,
        "keys": [a.label for a in axes],
        "values": [list(a.values) for a in axes],
        "checks": rows,
        "points": points,
    }


# ----------------------------------------------------------------------------- report


_COLOURS = {"pass": "#2e7d32", "fail": "#c62828", "inconclusive": "#ef6c00", "info": "#888888"}
_CODE = {"fail": 0, "inconclusive": 1, "pass": 2}


def _chart_ids(doc: Mapping[str, Any]) -> list[str]:
    """Checks whose status changes over the grid or that fail somewhere, in first-seen order."""
    seen: dict[str, set[str]] = {}
    for p in doc["points"]:
        for ch in p["checks"]:
            if ch["status"] != "info":
                seen.setdefault(ch["id"], set()).add(ch["status"])
    ids = [i for i, s in seen.items() if len(s) > 1 or s & {"fail", "inconclusive"}]
    return ids[:MAX_CHARTS]


def _lookup(p: Mapping[str, Any], cid: str) -> tuple[str | None, float | None]:
    for ch in p["checks"]:
        if ch["id"] == cid:
            return ch["status"], ch["margin"]
    return None, None


def figures(doc: Mapping[str, Any]) -> list[tuple[str, str, bytes]]:
    """``(name, caption, png)``: the verdict line/map, then one margin chart per changing check."""
    from .report.figures import _plt, _png

    plt = _plt()
    keys = doc["keys"]
    vals = [np.asarray(v, dtype=float) for v in doc["values"]]
    pts = doc["points"]
    out = []
    if len(keys) == 1:
        x = vals[0]
        fig, ax = plt.subplots(figsize=(11, 2.2))
        for xi, p in zip(x, pts, strict=True):
            ax.scatter([xi], [0], s=120, color=_COLOURS[p["verdict"]], marker="s")
        for st, col in _COLOURS.items():
            if st != "info":
                ax.scatter([], [], color=col, marker="s", label=st)
        ax.set_yticks([])
        ax.set_xlabel(keys[0])
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.45), ncol=3, frameon=False)
        ax.set_title("verdict at each grid point")
        out.append(("verdict", f"Verdict over {keys[0]}", _png(fig)))
        for cid in _chart_ids(doc):
            sm = [_lookup(p, cid) for p in pts]
            y = np.array([np.nan if m is None else m for _, m in sm], dtype=float)
            fig, ax = plt.subplots(figsize=(11, 3.2))
            ax.plot(x, y, "-", color="#555555", lw=1)
            for xi, yi, (status, _) in zip(x, y, sm, strict=True):
                if status is not None and np.isfinite(yi):
                    ax.scatter([xi], [yi], color=_COLOURS.get(status, "#000"), zorder=3)
            ax.axhline(0.0, color="#c62828", lw=1, ls="--", label="margin 0 (pass above)")
            ax.set_xlabel(keys[0])
            ax.set_ylabel(f"margin of {cid}")
            ax.set_title(cid)
            ax.legend(loc="best", fontsize=8)
            out.append((f"margin-{cid}", f"Margin of {cid} over {keys[0]}; colour = status",
                        _png(fig)))  # fmt: skip
        return out
    from matplotlib.colors import BoundaryNorm, ListedColormap, Normalize, TwoSlopeNorm

    nx, ny = len(vals[0]), len(vals[1])
    code = np.array([_CODE[p["verdict"]] for p in pts], dtype=float).reshape(nx, ny)
    cmap = ListedColormap([_COLOURS["fail"], _COLOURS["inconclusive"], _COLOURS["pass"]])
    fig, ax = plt.subplots(figsize=(11, 6))
    im = ax.pcolormesh(_edges(vals[1]), _edges(vals[0]), code, cmap=cmap,
                       norm=BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3), shading="flat")  # fmt: skip
    cb = fig.colorbar(im, ax=ax, ticks=[0, 1, 2])
    cb.ax.set_yticklabels(["fail", "inconclusive", "pass"])
    ax.set_xlabel(keys[1])
    ax.set_ylabel(keys[0])
    ax.set_title("verdict at each grid point")
    out.append(("verdict", f"Verdict over {keys[0]} x {keys[1]}", _png(fig)))
    for cid in _chart_ids(doc):
        z = np.array([np.nan if m is None else m for _, m in (_lookup(p, cid) for p in pts)],
                     dtype=float).reshape(nx, ny)  # fmt: skip
        if not np.any(np.isfinite(z)):
            continue
        fig, ax = plt.subplots(figsize=(11, 6))
        lo, hi = float(np.nanmin(z)), float(np.nanmax(z))
        # red below zero and green above, each side on its own scale (a counterexample's
        # margin can be 1000x a passing one); white at zero
        norm: Any = (TwoSlopeNorm(0.0, lo, hi) if lo < 0 < hi
                     else Normalize(min(lo, -abs(hi) or -1.0), max(hi, abs(lo) or 1.0)))  # fmt: skip
        im = ax.pcolormesh(_edges(vals[1]), _edges(vals[0]), z, cmap="RdYlGn", norm=norm,
                           shading="flat")  # fmt: skip
        fig.colorbar(im, ax=ax, label=f"margin of {cid} (green > 0 passes; two scales)")
        if np.nanmin(z) < 0 < np.nanmax(z) and nx > 1 and ny > 1:
            ax.contour(vals[1], vals[0], z, levels=[0.0], colors="k", linewidths=1.5)
        ax.set_xlabel(keys[1])
        ax.set_ylabel(keys[0])
        ax.set_title(cid)
        out.append((f"margin-{cid}", f"Margin of {cid}; black line: margin 0", _png(fig)))
    return out


def _edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def render(doc: Mapping[str, Any]) -> str:
    """The self-contained HTML page of a sweep."""
    from .report.html import render_html

    facts: list[tuple[str, Any]] = [("config", doc.get("config")), ("mode", doc["mode"]),
             ("grid", " x ".join(f"{k} ({len(v)} values)" for k, v in
                                 zip(doc["keys"], doc["values"], strict=True)))]  # fmt: skip
    return render_html(
        title=f"sweep of {', '.join(doc['keys'])}",
        verdict=doc["verdict"],
        checks=doc["checks"],
        figures=figures(doc),
        facts=facts,
        notes=[
            "Each row is one grid point: its status is the point's verdict and its margin that of "
            "its first failing check (in that check's unit). The sweep's verdict is pass when "
            "some grid point passes.",
        ],
    )


def _print_table(doc: Mapping[str, Any]) -> None:
    w = max(len(r["id"]) for r in doc["checks"])
    for r in doc["checks"]:
        print(f"{r['status']:<12} {r['id']:<{w}}  {r['detail']}")
    n_pass = sum(r["status"] == "pass" for r in doc["checks"])
    print(f"sweep: {n_pass} of {len(doc['checks'])} grid points pass ({doc['mode']} mode)")


def cli_main(args: Any) -> int:
    """``hyswarm sweep CONFIG --vary KEY=LO:HI:N [...] [--mode M] [--report P] [--json P]``."""
    from pathlib import Path

    from ._io import atomic_write_text, write_json

    config = load_config(args.config)
    axes = [parse_vary(v) for v in args.vary]
    for out in (args.report, args.json):
        if out and Path(out).resolve() == Path(args.config).resolve():
            raise ConfigError("--report/--json", f"output {out!r} would overwrite the config")
    workers = int(args.workers)
    if workers < 1:
        raise ConfigError("--workers", f"expected a positive integer, got {workers}")
    doc = sweep(config, axes, mode=args.mode, workers=workers)
    _print_table(doc)
    if args.report:
        atomic_write_text(args.report, render(doc))
    if args.json:
        write_json(args.json, doc)
    return EXIT_CODES[doc["verdict"]]
