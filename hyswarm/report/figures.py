r"""Figures of a stability report, rendered with matplotlib's Agg backend to PNG bytes.

Every function takes plain arrays (or a trace-like object with the attributes of
:class:`hyswarm.simulate.Trace`) and returns ``(name, title, png_bytes)``; nothing
is written to disk here.  Long traces are thinned to at most ``max_points``
samples for plotting (a named setting; the data are not altered).

Every chart shows one quantity with its unit on every axis, and draws the requirement
it is judged against: the safety radius and the collision times on the distances, the
failing Ψ interval of ``sim.psi-decrease``, the shape tolerances of the target check,
λ2 > 0, the stable half-plane of the poles.  Requirements come from the checks' own
``data`` (:func:`requirements`); a key that is absent draws nothing.

Units: positions in m, time in s, Laplacian eigenvalues in 1/s; Ξ and Ψ in m²/s² (Ψ
adds Σ|v|² to nΞ, so Γ carries 1/s² on the centre and 1/(m² s²) on the second moments).
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Figure",
    "FIG_WIDTH_IN",
    "MODE_COLOURS",
    "MARGIN_UNITS",
    "margin_groups",
    "margin_unit",
    "mode_intervals",
    "render_all",
    "requirements",
    "fig_xi",
    "fig_psi",
    "fig_shape",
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
DPI = 110
FIG_WIDTH_IN = 11.0
"""Width of every figure: 1210 px at :data:`DPI`, the width of the report's text column."""
FAIL_COLOUR = "#c62828"
REQ_COLOUR = "#6a1b9a"
"""Colour of drawn requirements (limits, tolerance bands)."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    _plt().close(fig)
    return buf.getvalue()


def _thin(t: NDArray[Any], max_points: int) -> NDArray[np.intp]:
    """Indices of at most ``max_points`` samples, always keeping the first and last."""
    T = len(t)
    if T <= max_points:
        return np.arange(T)
    idx = np.unique(np.linspace(0, T - 1, max_points).round().astype(np.intp))
    return idx


def _num(x: Any) -> float | None:
    """``x`` as a finite float, else ``None`` (bools are not numbers here)."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.floating | np.integer):
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def mode_intervals(t: NDArray[Any], mode: NDArray[Any]) -> list[tuple[float, float, int]]:
    """Maximal time intervals on which at least one agent is outside mode N.

    Returns ``(t0, t1, k)`` where ``k`` is the largest number of agents in TLB/TRB inside
    the interval.  ``mode`` has shape ``(T, n)``.
    """
    busy = np.asarray(mode) != 0
    count = busy.sum(axis=1)
    on = count > 0
    return [(float(t[a]), float(t[b]), int(count[a : b + 1].max())) for a, b in _runs(on)]


def _runs(on: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Index pairs ``(a, b)`` (inclusive) of the maximal runs of ``True``."""
    on = np.asarray(on, dtype=bool)
    if not on.any():
        return []
    d = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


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
            label="some agent in TLB/TRB" if k == 0 else None,
        )


def _log_or_linear(ax: Any, y: NDArray[Any]) -> None:
    y = np.asarray(y, dtype=float)
    finite = y[np.isfinite(y)]
    if finite.size and np.all(finite > 0) and finite.max() / max(finite.min(), 1e-300) > 50:
        ax.set_yscale("log")


def _axes(n: int, height: float) -> tuple[Any, list[Any]]:
    plt = _plt()
    fig, axes = plt.subplots(n, 1, figsize=(FIG_WIDTH_IN, height), squeeze=False,
                             sharex=True, layout="constrained")  # fmt: skip
    return fig, list(axes[:, 0])


def _finish(ax: Any, *, ylabel: str, xlabel: str | None = "t [s]", legend: bool = True) -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8, framealpha=0.85)


# ----------------------------------------------------------------------------- requirements


def _check(checks: Sequence[Mapping[str, Any]], *prefixes: str) -> Mapping[str, Any] | None:
    for p in prefixes:
        for c in checks:
            if str(c.get("id", "")).startswith(p):
                return c
    return None


def _flat(d: Any, prefix: str = "") -> Iterable[tuple[str, Any]]:
    """``(dotted.key, value)`` of a nested mapping (lists are values)."""
    if isinstance(d, Mapping):
        for k, v in d.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping):
                yield from _flat(v, key)
            else:
                yield key, v


def _times(v: Any) -> list[float]:
    if _num(v) is not None:
        return [float(v)]
    if isinstance(v, Sequence) and not isinstance(v, str):
        out: list[float] = []
        for x in v:
            if _num(x) is not None:
                out.append(float(x))
            elif isinstance(x, Mapping):
                out += [float(x[k]) for k in ("t", "time") if _num(x.get(k)) is not None]
        return out
    return []


_TIME_KEY = re.compile(r"(^|[._])(t|t_min|time|times|t_collision|collision_t|collision_times"
                       r"|t_contact|contact_times|t_first)$")  # fmt: skip


def requirements(checks: Sequence[Mapping[str, Any]], meta: Mapping[str, Any]) -> dict[str, Any]:
    """What the figures draw, read from the checks' data and the report meta.

    Keys (each present only when the data give it): ``safety_radius`` [m],
    ``collision_times`` [s] (agent pairs) and ``clearance_times`` [s] (obstacles) of a
    failing check, ``collision_min`` / ``clearance_min`` ``(t, distance)`` between samples,
    ``psi_interval`` ``(t1, t2)`` [s] and ``psi_rise``, ``xi_tol``, ``centre_tol`` [m],
    ``axes_rtol`` (relative), ``theta_tol`` [rad].
    """
    out: dict[str, Any] = {}
    sr = _num(meta.get("safety_radius"))
    gs = meta.get("gain_set") or {}
    if sr is None and isinstance(gs.get("avoidance"), Mapping):
        sr = _num(gs["avoidance"].get("safety_radius"))
    if sr is not None:
        out["safety_radius"] = sr
    for cid, key in (("sim.collision", "collision"), ("sim.clearance", "clearance")):
        c = _check(checks, cid)
        if c is None:
            continue
        data = c.get("data") if isinstance(c.get("data"), Mapping) else {}
        assert isinstance(data, Mapping)
        d, tm = _num(data.get("distance")), _num(data.get("t"))
        if d is not None and tm is not None:
            out[f"{key}_min"] = (tm, d)  # the minimum between samples (hyswarm.safety)
        if c.get("status") != "fail":
            continue  # a time of closest approach is not a collision
        ts: list[float] = []
        for k, v in _flat(data):
            if _TIME_KEY.search(k.lower()):
                ts += _times(v)
        if ts:
            out[f"{key}_times"] = sorted(set(ts))
    psi = _check(checks, "sim.psi-decrease")
    if psi is not None and psi.get("status") in ("fail", "inconclusive"):
        iv = (psi.get("data") or {}).get("interval")
        if isinstance(iv, Sequence) and len(iv) == 2 and all(_num(x) is not None for x in iv):
            out["psi_interval"] = (float(iv[0]), float(iv[1]))
            if _num((psi.get("data") or {}).get("rise")) is not None:
                out["psi_rise"] = float(psi["data"]["rise"])
    tgt = _check(checks, "sim.target", "sim.final-shape", "sim.final-xi", "sim.final")
    if tgt is not None:
        for k, v in _flat(tgt.get("data") or {}):
            kl = k.lower()
            if "tol" not in kl or _num(v) is None:
                continue
            if "theta" in kl:
                out["theta_tol"] = float(v)
            elif "cent" in kl or "mu" in kl:
                out["centre_tol"] = float(v)
            elif any(w in kl for w in ("a1", "a2", "axes", "axis", "rel", "shape")):
                out["axes_rtol"] = float(v)
            elif "xi" in kl:
                out["xi_tol"] = float(v)
    return out


# ----------------------------------------------------------------------------- trace figures


def fig_xi(trace: Any, *, xi_tol: float | None = None, max_points: int = MAX_POINTS) -> Figure:
    """Potential Ξ(t) of (15), with the intervals where some agent avoids an obstacle."""
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    fig, (ax,) = _axes(1, 3.4)
    mode = getattr(trace, "mode", None)
    _bands(ax, t, None if mode is None else np.asarray(mode))
    ax.plot(t[i], np.asarray(trace.xi)[i], color="k", lw=1.2, label="Ξ")
    _log_or_linear(ax, np.asarray(trace.xi)[i])
    if xi_tol is not None and xi_tol > 0:
        ax.axhline(xi_tol, color=REQ_COLOUR, ls="--", lw=1.2, label=f"final-Ξ tolerance {xi_tol:g}")
    _finish(ax, ylabel="Ξ = (f−f*)ᵀΓ(f−f*) [m²/s²]")
    return "xi", "Potential Ξ(t), eq. (15); shaded: some agent in TLB/TRB", _png(fig)


def fig_psi(
    trace: Any,
    *,
    constant_intervals: Sequence[Sequence[float]] = (),
    psi_interval: Sequence[float] | None = None,
    psi_rise: float | None = None,
    max_points: int = MAX_POINTS,
) -> Figure:
    """Ψ(t) of (18) with mode bands, switch marks, the constant-f* intervals and a failing rise."""
    t = np.asarray(trace.t)
    psi = np.asarray(trace.psi)
    i = _thin(t, max_points)
    fig, (ax,) = _axes(1, 3.6)
    mode = getattr(trace, "mode", None)
    _bands(ax, t, None if mode is None else np.asarray(mode))
    for k, iv in enumerate(constant_intervals):
        a, b = float(iv[0]), float(iv[1])
        ax.axvspan(a, b, ymin=0.0, ymax=0.04, color="#2ca02c", alpha=0.6, lw=0,
                   label="f* constant: Ψ must not rise" if k == 0 else None)  # fmt: skip
    ax.plot(t[i], psi[i], color="k", lw=1.2, label="Ψ = V + (1+ν)U")
    _log_or_linear(ax, psi[i])
    if psi_interval is not None:
        a, b = float(psi_interval[0]), float(psi_interval[1])
        rise = f" by {psi_rise:.3g} m²/s²" if psi_rise is not None else ""
        ax.axvspan(a, max(b, a + 1e-9), color=FAIL_COLOUR, alpha=0.35, lw=0,
                   label=f"Ψ rises{rise} on [{a:.4g}, {b:.4g}] s (fails)")  # fmt: skip
        ax.axvline(a, color=FAIL_COLOUR, lw=0.8)
        ax.axvline(b, color=FAIL_COLOUR, lw=0.8)
    events = list(getattr(trace, "events", []) or [])
    if events:
        te = np.array([float(e.t) for e in events])
        to = np.array([int(e.to_mode) for e in events])
        for m in range(3):
            sel = te[to == m]
            if sel.size:
                ax.plot(sel, np.full(sel.shape, 0.97), "|", ms=8, color=MODE_COLOURS[m],
                        transform=ax.get_xaxis_transform(), label=f"switch → {MODE_NAMES[m]}")  # fmt: skip
    _finish(ax, ylabel="Ψ [m²/s²]")
    return (
        "psi",
        "Lyapunov function Ψ(t), eq. (18): green bar = constant f* (where (19) claims Ψ does not "
        "rise), red = the rise that fails sim.psi-decrease, orange = some agent in TLB/TRB, "
        "ticks = mode switches",
        _png(fig),
    )


def fig_shape(
    trace: Any,
    *,
    centre_tol: float | None = None,
    axes_rtol: float | None = None,
    theta_tol: float | None = None,
    max_points: int = MAX_POINTS,
) -> Figure:
    """The formation in shape variables against the reference: centre error, a1 and a2, θ."""
    from .. import moments

    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    f = np.asarray(trace.f)[i]
    fs = np.asarray(trace.f_star)[i]
    mu, th, a1, a2 = moments.shape_from_moments(f)
    mus, ths, a1s, a2s = moments.shape_from_moments(fs)
    aniso = bool(np.any(np.abs(a1s - a2s) > 1e-9 * np.maximum(np.abs(a1s + a2s), 1e-300)))
    fig, axes = _axes(3 if aniso else 2, 7.4 if aniso else 5.2)
    ax = axes[0]
    ax.plot(t[i], np.linalg.norm(mu - mus, axis=-1), color="k", lw=1.2, label="|μ − μ*|")
    if centre_tol is not None:
        ax.axhline(centre_tol, color=REQ_COLOUR, ls="--", lw=1.2,
                   label=f"centre tolerance {centre_tol:g} m")  # fmt: skip
    ax.set_ylim(bottom=0.0)
    _finish(ax, ylabel="centre error [m]", xlabel=None)
    ax = axes[1]
    for a, s, c, nm in ((a1, a1s, "C0", "a1"), (a2, a2s, "C1", "a2")):
        ax.plot(t[i], a, color=c, lw=1.2, label=nm)
        ax.plot(t[i], s, color=c, lw=0.9, ls="--", label=f"{nm}*")
        if axes_rtol is not None:
            ax.fill_between(t[i], s * (1 - axes_rtol), s * (1 + axes_rtol), color=c, alpha=0.12,
                            lw=0, label=f"{nm}* ± {100 * axes_rtol:g}%")  # fmt: skip
    _finish(ax, ylabel="a1, a2 (variances) [m²]", xlabel=None if aniso else "t [s]")
    if aniso:
        ax = axes[2]
        d = np.angle(np.exp(2j * (th - ths))) / 2  # θ is defined modulo π
        ax.plot(t[i], d, color="k", lw=1.2, label="θ − θ* (mod π)")
        if theta_tol is not None:
            for sign in (-1.0, 1.0):
                ax.axhline(sign * theta_tol, color=REQ_COLOUR, ls="--", lw=1.2,
                           label=f"θ tolerance ±{theta_tol:g} rad" if sign > 0 else None)  # fmt: skip
        _finish(ax, ylabel="θ error [rad]")
    return (
        "shape",
        "The formation in shape variables (eq. (7)-(9)) against the reference: centre error, "
        "a1 and a2 with their targets (dashed)"
        + (", orientation error" if aniso else "")
        + (
            "; tolerances of the target check drawn"
            if any(x is not None for x in (centre_tol, axes_rtol, theta_tol))
            else ""
        ),  # fmt: skip
        _png(fig),
    )


def _mark_times(ax: Any, times: Sequence[float], label: str, colour: str = FAIL_COLOUR) -> None:
    for k, tc in enumerate(times[:50]):
        ax.axvline(tc, color=colour, lw=1.0, ls="-.", label=label if k == 0 else None)


def fig_distance(
    trace: Any,
    *,
    safety_radius: float | None = None,
    collision_times: Sequence[float] = (),
    clearance_times: Sequence[float] = (),
    collision_min: tuple[float | None, float | None] = (None, None),
    clearance_min: tuple[float | None, float | None] = (None, None),
    max_points: int = MAX_POINTS,
) -> Figure:
    """Minimum inter-agent distance and obstacle clearance against the safety radius.

    Two charts of the same quantity: the whole range, and a zoom on the safety radius.
    """
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    md = np.asarray(trace.min_distance, dtype=float)
    cl = np.asarray(getattr(trace, "clearance", np.full_like(md, np.inf)), dtype=float)
    has_cl = bool(np.any(np.isfinite(cl)))
    sr = safety_radius if safety_radius is not None else 0.0
    below = md <= sr
    if has_cl:
        below |= cl <= sr
    fin = np.isfinite(md)
    lows = [float(np.min(md[fin]))] if fin.any() else []
    if has_cl:
        lows.append(float(np.min(cl[np.isfinite(cl)])))
    fig, axes = _axes(2, 6.2)
    for k, ax in enumerate(axes):
        ax.plot(t[i], md[i], color="C0", lw=1.2, label="min agent–agent distance")
        if has_cl:
            ax.plot(t[i], cl[i], color="C3", lw=1.2, label="min agent–obstacle clearance")
        ax.axhline(sr, color=REQ_COLOUR, ls="--", lw=1.2, label=f"safety radius {sr:g} m")
        for r, (a, b) in enumerate(_runs(below)):
            ax.axvspan(t[a], max(t[b], t[a] + 1e-9), color=FAIL_COLOUR, alpha=0.25, lw=0,
                       label="below the safety radius" if r == 0 else None)  # fmt: skip
        if fin.any():
            j = int(np.argmin(np.where(fin, md, np.inf)))
            ax.plot(t[j], md[j], "v", color="C0", ms=8,
                    label=f"closest agents {md[j]:.3g} m at t = {t[j]:.4g} s")  # fmt: skip
        if has_cl:
            j = int(np.argmin(np.where(np.isfinite(cl), cl, np.inf)))
            ax.plot(t[j], cl[j], "v", color="C3", ms=8,
                    label=f"closest obstacle {cl[j]:.3g} m at t = {t[j]:.4g} s")  # fmt: skip
        for mk, (tm, dm) in zip(("C0", "C3"), (collision_min, clearance_min), strict=True):
            if tm is not None and dm is not None:
                ax.plot(tm, dm, "o", mfc="none", mec=mk, mew=1.6, ms=9,
                        label=f"between samples: {dm:.3g} m at t = {tm:.4g} s")  # fmt: skip
        _mark_times(ax, list(collision_times), "collision (sim.collision)")
        _mark_times(ax, list(clearance_times), "obstacle contact (sim.clearance)", "#8d6e63")
        if k == 0:
            tops = [float(np.max(md[fin]))] if fin.any() else [1.0]
            if has_cl:
                tops.append(float(np.max(cl[np.isfinite(cl)])))
            ax.set_ylim(min([0.0, *lows]), 1.05 * max(max(tops), sr, 1e-9))
            _finish(ax, ylabel="distance [m]", xlabel=None)
        else:
            lo = min([0.0, *lows])
            hi = max(4.0 * sr, 2.0 * max(lows) if lows else 1.0, 1e-9)
            hi = min(hi, max(4.0 * sr, 3.0 * min(lows) if lows else 1.0, 1e-9))
            ax.set_ylim(lo - 0.05 * (hi - lo), hi)
            ax.set_title("zoom on the safety radius", fontsize=9)
            _finish(ax, ylabel="distance [m]", legend=False)
    return (
        "distance",
        "Minimum distance between agents and to obstacles (top: whole run; bottom: zoom on the "
        "safety radius); dashed: the safety radius, red: below it",
        _png(fig),
    )


def _draw_obstacles(
    ax: Any, obstacles: Sequence[Mapping[str, Any]], safety_radius: float | None = None
) -> None:
    from matplotlib.patches import Circle, Polygon

    for k, ob in enumerate(obstacles):
        lab = "obstacle" if k == 0 else None
        if ob.get("kind") == "circle":
            c, r = tuple(ob["center"]), float(ob["radius"])
            ax.add_patch(Circle(c, r, color="0.6", alpha=0.6, label=lab))
            if safety_radius:
                ax.add_patch(Circle(c, r + safety_radius, fill=False, ec=REQ_COLOUR, ls="--",
                                    lw=1.0, label="safety radius" if k == 0 else None))  # fmt: skip
        elif ob.get("kind") == "polygon":
            ax.add_patch(Polygon(np.asarray(ob["vertices"]), closed=True, color="0.6",
                                 alpha=0.6, label=lab))  # fmt: skip


def fig_paths(
    trace: Any,
    *,
    obstacles: Sequence[Mapping[str, Any]] = (),
    safety_radius: float | None = None,
    max_points: int = MAX_POINTS,
) -> Figure:
    """Agent paths in the plane coloured by mode, obstacles with their safety ring, closest pair."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    plt = _plt()
    t = np.asarray(trace.t)
    i = _thin(t, max_points)
    p_all = np.asarray(trace.p)
    p = p_all[i]  # (T, n, 2)
    mode = getattr(trace, "mode", None)
    m = np.zeros(p.shape[:2], dtype=int) if mode is None else np.asarray(mode)[i].astype(int)
    seg = np.stack([p[:-1], p[1:]], axis=2).reshape(-1, 2, 2)  # ((T-1)*n, 2, 2)
    col = np.asarray(MODE_COLOURS)[np.clip(m[1:], 0, 2).reshape(-1)]
    ok = np.all(np.isfinite(seg), axis=(1, 2))
    fig, ax = plt.subplots(figsize=(FIG_WIDTH_IN, 0.62 * FIG_WIDTH_IN), layout="constrained")
    _draw_obstacles(ax, obstacles, safety_radius)
    ax.add_collection(LineCollection(list(seg[ok]), colors=col[ok], linewidths=0.9))
    ax.plot(p[0, :, 0], p[0, :, 1], "o", ms=3, color="k", label="start")
    ax.plot(p[-1, :, 0], p[-1, :, 1], "s", ms=3, color="0.3", mfc="none", label="end")
    md = np.asarray(getattr(trace, "min_distance", []), dtype=float)
    if md.size == len(t) and np.any(np.isfinite(md)):
        j = int(np.argmin(np.where(np.isfinite(md), md, np.inf)))
        pj = p_all[j]
        if np.all(np.isfinite(pj)) and pj.shape[0] > 1:
            d = np.linalg.norm(pj[:, None] - pj[None], axis=-1) + np.diag(np.full(len(pj), np.inf))
            a, b = np.unravel_index(int(np.argmin(d)), d.shape)
            ax.plot(pj[[a, b], 0], pj[[a, b], 1], "x-", color=FAIL_COLOUR, ms=9, mew=2,
                    label=f"closest pair {md[j]:.3g} m at t = {t[j]:.4g} s")  # fmt: skip
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    handles = [
        Line2D([], [], color=c, lw=2, label=f"mode {nm}")
        for c, nm in zip(MODE_COLOURS, MODE_NAMES, strict=True)
    ]
    handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, fontsize=8, loc="best", framealpha=0.85)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    return (
        "paths",
        "Agent paths coloured by mode (N blue, TLB red, TRB green); grey: obstacles, dashed: "
        "their safety radius; red ×: the closest pair of agents",
        _png(fig),
    )


# ----------------------------------------------------------------------------- graph, poles


def fig_spectrum(
    eigenvalues: Sequence[float],
    *,
    t: Any | None = None,
    lambda2: Any | None = None,
    max_points: int = MAX_POINTS,
) -> Figure:
    """Laplacian spectrum at the start and, if given, λ2 along the run (λ2 > 0 required)."""
    plt = _plt()
    ev = np.asarray(eigenvalues, dtype=float)
    two = t is not None and lambda2 is not None and len(t) > 1
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(FIG_WIDTH_IN, 3.4), squeeze=False,
                             layout="constrained")  # fmt: skip
    ax = axes[0, 0]
    ax.stem(np.arange(1, ev.size + 1), ev, basefmt=" ")
    ax.set_xlabel("k (mode index, ascending)")
    ax.set_ylabel("λ_k(L) [1/s]")
    ax.set_title("Laplacian spectrum at t = 0", fontsize=9)
    ax.grid(alpha=0.3)
    if two:
        tt = np.asarray(t, dtype=float)
        i = _thin(tt, max_points)
        ax2 = axes[0, 1]
        l2 = np.asarray(lambda2, dtype=float)
        ax2.plot(tt[i], l2[i], color="C2", lw=1.2, label="λ2(L(t))")
        ax2.axhline(0.0, color=REQ_COLOUR, ls="--", lw=1.2, label="λ2 = 0: disconnected")
        ax2.set_title("algebraic connectivity along the run (must stay > 0)", fontsize=9)
        top = float(np.nanmax(np.abs(l2))) if np.any(np.isfinite(l2)) else 1.0
        ax2.set_ylim(bottom=-0.05 * max(top, 1e-9))
        _finish(ax2, ylabel="λ2 [1/s]")
    return "spectrum", "Laplacian spectrum of the communication graph", _png(fig)


def fig_poles(poles: Sequence[Sequence[float]], *, kind: str = "") -> Figure:
    """Pole map of the estimator's error dynamics, one set of poles per Laplacian mode."""
    plt = _plt()
    pz = np.asarray(poles, dtype=float).reshape(-1, 2) if len(poles) else np.zeros((0, 2))
    fig, ax = plt.subplots(figsize=(FIG_WIDTH_IN, 3.6), layout="constrained")
    span = max(float(np.abs(pz).max()), 1e-3) if pz.size else 1.0
    ax.axvspan(0.0, 0.2 * span, color=FAIL_COLOUR, alpha=0.12, lw=0,
               label="Re s ≥ 0: unstable (not allowed)")  # fmt: skip
    ax.axvline(0.0, color=REQ_COLOUR, ls="--", lw=1.2)
    ax.axhline(0.0, color="k", lw=0.5)
    if pz.size:
        ax.plot(pz[:, 0], pz[:, 1], "x", color="C0", ms=7, mew=1.5, label="pole")
    ax.set_xlim(-1.1 * span, 0.2 * span)
    title = f"Estimator error poles per Laplacian mode ({kind})" if kind else "Estimator poles"
    ax.set_title(title, fontsize=9)
    _finish(ax, ylabel="Im s [rad/s]", xlabel="Re s [1/s]")
    return "poles", title, _png(fig)


# ----------------------------------------------------------------------------- margins

MARGIN_UNITS: dict[str, str] = {
    "m": "distance margin [m]",
    "s": "time margin [s]",
    "psi": "Ψ decrease margin (− largest rise) [m²/s²]",
    "psidot": "dΨ/dt margin at a constructed state (− excess over the bound (19)) [m²/s³]",
    "xi": "final-Ξ margin [m²/s²]",
    "lambda": "Laplacian eigenvalue margin (λ2 and its bounds) [1/s]",
    "cov": "covariance eigenvalue of f* [m²]",
    "rel": "relative tracking margin (fraction of a1 + a2)",
    "slack": "target slack: 1 − error/tolerance, worst shape component (dimensionless)",
    "eig": "matrix eigenvalue margin (gain and LMI conditions)",
}
"""The units the margin charts are split by (one chart per unit)."""


def margin_unit(check: Mapping[str, Any]) -> str | None:
    """The :data:`MARGIN_UNITS` key of a check's margin, or ``None`` when it has no single unit.

    A check may state it in ``data["margin_unit"]`` (a key above); otherwise it follows
    from the id.
    """
    data = check.get("data") or {}
    u = data.get("margin_unit") if isinstance(data, Mapping) else None
    if isinstance(u, str) and u in MARGIN_UNITS:
        return u
    cid = str(check.get("id", ""))
    if any(w in cid for w in ("sample_period", "actuation_delay", "comm_delay")):
        return "s"
    if cid.startswith(("sim.collision", "sim.clearance")):
        return "m"
    if cid.startswith("sim.psi-decrease"):
        return "psi"
    if cid.startswith("gains.psi_decrease") and check.get("status") == "fail":
        return "psidot"  # margin = -(excess of dPsi/dt at the counterexample)
    if cid.startswith("sim.final-xi"):
        return "xi"
    if cid.startswith(("graph.", "sim.connectivity", "spectral.lambda")):
        return "lambda"
    if cid.startswith("reference.realisable"):
        return "cov"
    if cid.startswith("estimator.tracking"):
        return "rel"
    if cid.startswith("sim.target"):
        return "slack"
    if cid.startswith(("gains.", "estimator.modes", "avoidance.cqlf", "estimator.mean")):
        return "eig"
    return None


def _symlog_ticks(m: NDArray[np.float64]) -> tuple[float, list[float]] | None:
    """``(linthresh, ticks)`` for margins spanning more than 3 decades, else ``None``."""
    nz = np.abs(m[m != 0])
    if not nz.size or nz.max() / nz.min() <= 1e3:
        return None
    lo = int(math.floor(math.log10(nz.min())))
    hi = int(math.ceil(math.log10(nz.max())))
    step = max(1, math.ceil((hi - lo + 1) / 4))
    dec = [10.0**k for k in range(lo, hi + 1, step)]
    ticks = [0.0]
    if np.any(m > 0):
        ticks += dec
    if np.any(m < 0):
        ticks += [-d for d in dec]
    return 10.0**lo, sorted(ticks)


def margin_groups(checks: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """Checks with a finite margin (zero included) by :func:`margin_unit`, in unit order."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for c in checks:
        u = margin_unit(c) if _num(c.get("margin")) is not None else None
        if u is not None:
            groups.setdefault(u, []).append(c)
    return {u: groups[u] for u in MARGIN_UNITS if u in groups}


def fig_margins(checks: Sequence[Mapping[str, Any]]) -> Figure | None:
    """Margins, one chart per unit (stacked): a bar and a diamond per check, zero included."""
    from matplotlib.ticker import NullLocator

    plt = _plt()
    colours = {"pass": "#2ca02c", "fail": "#d62728", "inconclusive": "#ff7f0e", "info": "0.6"}
    groups = margin_groups(checks)
    units = list(groups)
    if not units:
        return None
    heights = [len(groups[u]) + 1.6 for u in units]
    fig, axes = plt.subplots(len(units), 1, figsize=(FIG_WIDTH_IN, 0.3 * sum(heights) + 0.4),
                             squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": heights})  # fmt: skip
    for ax, u in zip(axes[:, 0], units, strict=True):
        rows = groups[u]
        m = np.array([float(c["margin"]) for c in rows])
        col = [colours.get(str(c.get("status")), "0.5") for c in rows]
        y = np.arange(len(rows))
        ax.barh(y, m, color=col, height=0.55)
        ax.scatter(m, y, c=col, marker="D", s=36, edgecolors="k", linewidths=0.6, zorder=3)
        for yy, mm in zip(y, m, strict=True):
            ax.annotate(f"{mm:.3g}", (mm, yy), xytext=(7 if mm >= 0 else -7, 0),
                        textcoords="offset points", va="center", fontsize=7,
                        ha="left" if mm >= 0 else "right")  # fmt: skip
        ax.set_yticks(y, [str(c.get("id")) for c in rows], fontsize=8)
        ax.set_ylim(len(rows) - 0.5, -0.5)
        ax.axvline(0.0, color=REQ_COLOUR, ls="--", lw=1.2)
        sym = _symlog_ticks(m)
        big = float(np.abs(m).max()) or 1.0
        if sym is not None:
            ax.set_xscale("symlog", linthresh=sym[0])
            ax.set_xticks(sym[1], [f"{v:g}" for v in sym[1]])
            ax.xaxis.set_minor_locator(NullLocator())
            ax.set_xlim(-30 * big if m.min() < 0 else -sym[0], 30 * big if m.max() > 0 else sym[0])
        else:
            ax.set_xlim(min(-0.1 * big, 1.3 * m.min()), max(0.1 * big, 1.3 * m.max()))
        ax.set_xlabel(MARGIN_UNITS[u], fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    return (
        "margins",
        "Margins of the checks, one chart per unit (≥ 0 required; green pass, red fail, orange "
        "inconclusive; a diamond marks each value, zero included). Margins without a single "
        "unit are only in the table.",
        _png(fig),
    )


# ----------------------------------------------------------------------------- all


def render_all(
    *,
    trace: Any | None,
    checks: Sequence[Mapping[str, Any]] = (),
    meta: Mapping[str, Any] | None = None,
) -> list[Figure]:
    """Every figure the inputs allow, in report order."""
    meta = dict(meta or {})
    req = requirements(checks, meta)
    figs: list[Figure] = []
    if trace is not None:
        intervals = meta.get("constant_intervals") or (getattr(trace, "meta", {}) or {}).get(
            "constant_intervals", ()
        )
        figs.append(fig_psi(trace, constant_intervals=intervals or (),
                            psi_interval=req.get("psi_interval"), psi_rise=req.get("psi_rise")))  # fmt: skip
        figs.append(fig_distance(trace, safety_radius=req.get("safety_radius"),
                                 collision_times=req.get("collision_times", ()),
                                 clearance_times=req.get("clearance_times", ()),
                                 collision_min=req.get("collision_min", (None, None)),
                                 clearance_min=req.get("clearance_min", (None, None))))  # fmt: skip
        figs.append(fig_shape(trace, centre_tol=req.get("centre_tol"),
                              axes_rtol=req.get("axes_rtol"), theta_tol=req.get("theta_tol")))  # fmt: skip
        xi_tol = req.get("xi_tol")
        tgt = _check(checks, "sim.final-xi")
        if xi_tol is None and tgt is not None and _num(tgt.get("margin")) is not None:
            xi_end = float(np.asarray(trace.xi)[-1])
            if math.isfinite(xi_end):
                xi_tol = float(tgt["margin"]) + xi_end  # margin = tolerance - final Ξ
        figs.append(fig_xi(trace, xi_tol=xi_tol))
        figs.append(fig_paths(trace, obstacles=meta.get("obstacles", ()),
                              safety_radius=req.get("safety_radius")))  # fmt: skip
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
    from ..deployment.figure import deployment_figures  # estimate error under delay/loss

    figs += deployment_figures(checks)
    return figs
