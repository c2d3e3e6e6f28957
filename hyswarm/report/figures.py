"""Figures of a stability report, rendered with matplotlib's Agg backend to PNG bytes.

Every function takes plain arrays (or a trace-like object with the attributes of
:class:`hyswarm.simulate.Trace`) and returns ``(name, title, png_bytes)``; nothing
is written to disk here.  Long traces are thinned to at most ``max_points``
samples for plotting (a named setting; the data are not altered).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Figure",
    "MODE_COLOURS",
    "mode_intervals",
    "render_all",
    "fig_xi",
    "fig_psi",
    "fig_moments",
    "fig_distance",
    "fig_paths",
    "fig_spectrum",
    "fig_poles",
    "fig_margins",
]

Figure = tuple[str, str, bytes]
"""``(name, title, png)``: a file-name stem, a caption and the PNG bytes."""

MODE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")
"""Colours of the modes N, TLB, TRB (hyswarm.hybrid mode codes 0, 1, 2)."""
MODE_NAMES = ("N", "TLB", "TRB")
MAX_POINTS = 2000
DPI = 96


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    _plt().close(fig)
    return buf.getvalue()


def _thin(t: NDArray[Any], max_points: int) -> NDArray[np.intp]:
    """Indices of at most ``max_points`` samples, always keeping the first and last."""
    T = len(t)
    if T <= max_points:
        return np.arange(T)
    idx = np.unique(np.linspace(0, T - 1, max_points).round().astype(np.intp))
    return idx


def mode_intervals(t: NDArray[Any], mode: NDArray[Any]) -> list[tuple[float, float, int]]:
    """Maximal time intervals on which at least one agent is outside mode N.

    Returns ``(t0, t1, k)`` where ``k`` is the largest number of agents in TLB/TRB inside
    the interval.  ``mode`` has shape ``(T, n)``.
    """
    busy = np.asarray(mode) != 0
    count = busy.sum(axis=1)
    on = count > 0
    out: list[tuple[float, float, int]] = []
    if not on.any():
        return out
    edges = np.flatnonzero(np.diff(on.astype(np.int8)))
    starts = [0] if on[0] else []
    ends: list[int] = []
    for e in edges:
        if on[e + 1]:
            starts.append(int(e + 1))
        else:
            ends.append(int(e))
    if on[-1]:
        ends.append(len(on) - 1)
    for a, b in zip(starts, ends, strict=True):
        out.append((float(t[a]), float(t[b]), int(count[a : b + 1].max())))
    return out


def _bands(ax: Any, t: NDArray[Any], mode: NDArray[Any] | None) -> None:
    if mode is None:
        return
    for k, (a, b, _) in enumerate(mode_intervals(t, mode)):
        ax.axvspan(
            a,
            max(b, a + 1e-9),
            color="#ff7f0e",
            alpha=0.15,
            lw=0,
            label="TLB/TRB" if k == 0 else None,
        )


def _log_or_linear(ax: Any, y: NDArray[Any]) -> None:
    y = np.asarray(y, dtype=float)
    finite = y[np.isfinite(y)]
    if finite.size and np.all(finite > 0) and finite.max() / max(finite.min(), 1e-300) > 50:
        ax.set_yscale("log")


def fig_xi(trace: Any, *, max_points: int = MAX_POINTS) -> Figure:
    """Potential Ξ(t) of (15), with the intervals where some agent avoids an obstacle."""
    plt = _plt()
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    mode = getattr(trace, "mode", None)
    _bands(ax, t, None if mode is None else np.asarray(mode))
    ax.plot(t[i], np.asarray(trace.xi)[i], color="k", lw=1.2, label="Ξ")
    _log_or_linear(ax, np.asarray(trace.xi)[i])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Ξ = (f−f*)ᵀΓ(f−f*)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return "xi", "Potential Ξ(t), eq. (15); shaded: some agent in TLB/TRB", _png(fig)


def fig_psi(
    trace: Any,
    *,
    constant_intervals: Sequence[Sequence[float]] = (),
    max_points: int = MAX_POINTS,
) -> Figure:
    """Ψ(t) of (18) with mode bands, switch marks and the constant-f* intervals."""
    plt = _plt()
    t = np.asarray(trace.t)
    psi = np.asarray(trace.psi)
    i = _thin(t, max_points)
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    mode = getattr(trace, "mode", None)
    _bands(ax, t, None if mode is None else np.asarray(mode))
    for k, iv in enumerate(constant_intervals):
        a, b = float(iv[0]), float(iv[1])
        ax.axvspan(a, b, ymin=0.0, ymax=0.04, color="#2ca02c", alpha=0.6, lw=0,
                   label="f* constant" if k == 0 else None)  # fmt: skip
    ax.plot(t[i], psi[i], color="k", lw=1.2, label="Ψ = V + (1+ν)U")
    _log_or_linear(ax, psi[i])
    events = list(getattr(trace, "events", []) or [])
    if events:
        te = np.array([float(e.t) for e in events])
        to = np.array([int(e.to_mode) for e in events])
        for m in range(3):
            sel = te[to == m]
            if sel.size:
                ax.plot(sel, np.full(sel.shape, 0.97), "|", ms=8, color=MODE_COLOURS[m],
                        transform=ax.get_xaxis_transform(), label=f"switch → {MODE_NAMES[m]}")  # fmt: skip
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Ψ")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    return (
        "psi",
        "Lyapunov function Ψ(t), eq. (18): orange bands = some agent in TLB/TRB, ticks = mode "
        "switches, green bar = intervals with constant f* (where (19) claims Ψ decreases)",
        _png(fig),
    )


def fig_moments(trace: Any, *, max_points: int = MAX_POINTS) -> Figure:
    """The five moment errors f − f* and the relative second moments a1, a2 (7)."""
    from .. import moments

    plt = _plt()
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    f = np.asarray(trace.f)[i]
    fs = np.asarray(trace.f_star)[i]
    err = f - fs
    _, _, a1, a2 = moments.shape_from_moments(f)
    _, _, a1s, a2s = moments.shape_from_moments(fs)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True)
    for k, lab in enumerate(("μx", "μy", "M2x", "Mxy", "M2y")):
        ax1.plot(t[i], err[:, k], lw=1.0, label=f"{lab} − {lab}*")
    ax1.set_ylabel("f − f*")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7, ncol=5, loc="upper right")
    ax2.plot(t[i], a1, color="C0", lw=1.2, label="a1")
    ax2.plot(t[i], a2, color="C1", lw=1.2, label="a2")
    ax2.plot(t[i], a1s, color="C0", lw=0.8, ls="--", label="a1*")
    ax2.plot(t[i], a2s, color="C1", lw=0.8, ls="--", label="a2*")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("a1, a2")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, ncol=4, loc="upper right")
    return "moments", "Moment errors f − f* and relative second moments a1, a2 (eq. (7))", _png(fig)


def fig_distance(
    trace: Any, *, safety_radius: float | None = None, max_points: int = MAX_POINTS
) -> Figure:
    """Minimum inter-agent distance and minimum obstacle clearance."""
    plt = _plt()
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    ax.plot(t[i], np.asarray(trace.min_distance)[i], color="C0", lw=1.2, label="min agent distance")
    clearance = getattr(trace, "clearance", None)
    if clearance is not None and np.any(np.isfinite(np.asarray(clearance))):
        ax.plot(t[i], np.asarray(clearance)[i], color="C3", lw=1.2, label="min obstacle clearance")
    if safety_radius is not None and safety_radius > 0:
        ax.axhline(
            safety_radius, color="k", ls=":", lw=1.0, label=f"safety radius {safety_radius:g}"
        )
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return "distance", "Minimum distance between agents and to obstacles", _png(fig)


def _draw_obstacles(ax: Any, obstacles: Sequence[Mapping[str, Any]]) -> None:
    from matplotlib.patches import Circle, Polygon

    for ob in obstacles:
        if ob.get("kind") == "circle":
            ax.add_patch(Circle(tuple(ob["center"]), float(ob["radius"]), color="0.6", alpha=0.6))
        elif ob.get("kind") == "polygon":
            ax.add_patch(Polygon(np.asarray(ob["vertices"]), closed=True, color="0.6", alpha=0.6))


def fig_paths(
    trace: Any,
    *,
    obstacles: Sequence[Mapping[str, Any]] = (),
    max_points: int = MAX_POINTS,
) -> Figure:
    """Agent paths in the plane, each segment coloured by the agent's mode (N, TLB, TRB)."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    plt = _plt()
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    p = np.asarray(trace.p)[i]  # (T, n, 2)
    mode = getattr(trace, "mode", None)
    m = np.zeros(p.shape[:2], dtype=int) if mode is None else np.asarray(mode)[i].astype(int)
    seg = np.stack([p[:-1], p[1:]], axis=2).reshape(-1, 2, 2)  # ((T-1)*n, 2, 2)
    col = np.asarray(MODE_COLOURS)[np.clip(m[1:], 0, 2).reshape(-1)]
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    _draw_obstacles(ax, obstacles)
    ax.add_collection(LineCollection(list(seg), colors=col, linewidths=0.9))
    ax.plot(p[0, :, 0], p[0, :, 1], "o", ms=3, color="k", label="start")
    ax.plot(p[-1, :, 0], p[-1, :, 1], "s", ms=3, color="0.3", mfc="none", label="end")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    handles = [
        Line2D([], [], color=c, lw=2, label=nm)
        for c, nm in zip(MODE_COLOURS, MODE_NAMES, strict=True)
    ]
    handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.grid(alpha=0.3)
    return (
        "paths",
        "Agent paths coloured by mode (N blue, TLB red, TRB green); grey: obstacles",
        _png(fig),
    )


def fig_spectrum(
    eigenvalues: Sequence[float],
    *,
    t: Any | None = None,
    lambda2: Any | None = None,
    max_points: int = MAX_POINTS,
) -> Figure:
    """Laplacian spectrum at the start and, if given, λ2 along the run."""
    plt = _plt()
    ev = np.asarray(eigenvalues, dtype=float)
    two = t is not None and lambda2 is not None and len(t) > 1
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(7.5, 3.0), squeeze=False)
    ax = axes[0, 0]
    ax.stem(np.arange(1, ev.size + 1), ev, basefmt=" ")
    ax.set_xlabel("k")
    ax.set_ylabel("λ_k(L)")
    ax.set_title("Laplacian spectrum at t = 0", fontsize=9)
    ax.grid(alpha=0.3)
    if two:
        tt = np.asarray(t, dtype=float)
        i = _thin(tt, max_points)
        ax2 = axes[0, 1]
        ax2.plot(tt[i], np.asarray(lambda2, dtype=float)[i], color="C2", lw=1.2)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("λ2(L(t))")
        ax2.set_title("algebraic connectivity along the run", fontsize=9)
        ax2.set_ylim(bottom=0.0)
        ax2.grid(alpha=0.3)
    return "spectrum", "Laplacian spectrum of the communication graph", _png(fig)


def fig_poles(poles: Sequence[Sequence[float]], *, kind: str = "") -> Figure:
    """Pole map of the estimator's error dynamics, one set of poles per Laplacian mode."""
    plt = _plt()
    pz = np.asarray(poles, dtype=float).reshape(-1, 2) if len(poles) else np.zeros((0, 2))
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5)
    if pz.size:
        ax.plot(pz[:, 0], pz[:, 1], "x", color="C3", ms=7, mew=1.5)
        span = max(float(np.abs(pz).max()), 1e-3)
        ax.set_xlim(-1.1 * span, 0.15 * span)
    ax.set_xlabel("Re s")
    ax.set_ylabel("Im s")
    ax.grid(alpha=0.3)
    title = f"Estimator error poles per Laplacian mode ({kind})" if kind else "Estimator poles"
    ax.set_title(title, fontsize=9)
    return "poles", title, _png(fig)


def fig_margins(checks: Sequence[Mapping[str, Any]]) -> Figure | None:
    """Horizontal bars of the margins of the checks that have one (symlog scale)."""
    rows = [c for c in checks if isinstance(c.get("margin"), int | float)]
    if not rows:
        return None
    plt = _plt()
    colours = {"pass": "#2ca02c", "fail": "#d62728", "inconclusive": "#ff7f0e"}
    fig, ax = plt.subplots(figsize=(7.5, 0.28 * len(rows) + 1.0))
    y = np.arange(len(rows))
    ax.barh(
        y, [float(c["margin"]) for c in rows], color=[colours.get(c["status"], "0.5") for c in rows]
    )
    ax.set_yticks(y, [str(c["id"]) for c in rows], fontsize=7)
    ax.invert_yaxis()
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_xlabel("margin (positive: holds with room)")
    ax.grid(alpha=0.3, axis="x")
    return "margins", "Margins of the checks (green pass, red fail, orange inconclusive)", _png(fig)


def render_all(
    *,
    trace: Any | None,
    checks: Sequence[Mapping[str, Any]] = (),
    meta: Mapping[str, Any] | None = None,
) -> list[Figure]:
    """Every figure the inputs allow, in report order."""
    meta = dict(meta or {})
    figs: list[Figure] = []
    if trace is not None:
        figs.append(fig_xi(trace))
        figs.append(fig_psi(trace, constant_intervals=meta.get("constant_intervals", ())))
        figs.append(fig_moments(trace))
        figs.append(fig_distance(trace, safety_radius=meta.get("safety_radius")))
        figs.append(fig_paths(trace, obstacles=meta.get("obstacles", ())))
    graph = meta.get("graph") or {}
    if graph.get("spectrum"):
        figs.append(
            fig_spectrum(
                graph["spectrum"],
                t=None if trace is None else np.asarray(trace.t),
                lambda2=None if trace is None else np.asarray(trace.lambda2),
            )
        )
    est = meta.get("estimator") or {}
    if est.get("poles"):
        figs.append(fig_poles(est["poles"], kind=str(est.get("kind", ""))))
    m = fig_margins(checks)
    if m is not None:
        figs.append(m)
    return figs
