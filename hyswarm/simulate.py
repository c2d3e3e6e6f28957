r"""Hybrid simulation of the swarm: law (16), estimator (13)/(14)/(17), avoidance (21).

Integrator
    Classical fixed-step RK4 with step ``h = sim.max_step``, vectorised over
    agents.  Within a step the modes, the avoidance *targets* (which obstacle or
    which agent each avoiding agent reacts to; the distance to it is
    re-evaluated at every stage) and the communication graph are held fixed.

Event location (no sample-and-switch; :mod:`hyswarm.events`)
    After each step every agent's guard is evaluated (shell membership and
    side, :mod:`hyswarm.avoidance`).  If some agent's mode no longer matches
    the state, ``event_location="exact"`` (default for ``n <= 200``) locates
    the earliest crossing on re-integrations of the step from its start with
    shorter steps ``s`` (started from the dense-output root, refined by
    Illinois until the bracket is narrower than ``sim.event_tol``); the run
    advances to the right end of the bracket (the first state where the guard
    has crossed), applies every switch found there, logs them, and continues.
    The located time is that of the numerical trajectory, so its error is
    ``event_tol`` plus the integrator's error in the state.  ``"batch"``
    (default above 200 agents, where many agents switch in every step) locates
    all switches of a step at once on its dense output and re-integrates the
    step once with each switch blended in at its own time (O(n) per step;
    local error O(h^2) across a switch).  A guard that crosses and returns
    within one step is not seen (the step bounds that).

Zeno
    The automaton as printed can be Zeno (an agent sliding along a shell
    boundary).  ``avoidance.hysteresis_r`` / ``hysteresis_deg`` regularise it
    in the model; independently, an agent that switches more than
    ``sim.chatter_count`` times within ``sim.chatter_window`` is held in its
    mode for ``window / count`` after each switch, so that the run goes on;
    this is reported (``meta["regularised"]``) and the chattering check fails.

Communication graph
    For ``network.topology = "radius"`` the edges are recomputed with a k-d
    tree at the end of every step.  Each link change is logged as a ``"graph"``
    event whose time is located on the step's cubic Hermite interpolant of the
    positions (root of ``|p_i - p_j| - radius``, bisection to ``event_tol``);
    the estimator uses the new Laplacian from the end of that step (a link
    change acts at most one step late: the estimator sees it with an O(h) delay).

Estimators, with ``x_i`` the estimate of agent ``i``:
    ``pi`` (17) ``ẇ = -γw - Lx``, ``x = w + φ(p)``, ``w(0) = estimator.w0``;
    ``dynamic`` (13) ``ẋ = -Lx + Dφ(p)v``, ``x(0) = φ(p0)``;
    ``ramp`` (14) ``(I+L)ẍ = -2αLẋ - α²Lx + z̈`` with
    ``z̈ = Dφ(p)a + hessian_terms(v)`` (``a`` the control acceleration, computed
    first: no algebraic loop); the sparse LU of ``I + L`` is reused while the
    graph is unchanged; ``x(0) = φ(p0)``, ``ẋ(0) = Dφ(p0)v0``.

Trouble is recorded, never raised: a non-finite state stops the run
(status ``"nonfinite"``), as does exhausting ``max_events``
(``"event-budget"``, a Zeno guard).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from . import _io, consensus, controller, graphs, moments
from .avoidance import ObstacleSet, Selection, Shell, avoidance_acceleration
from .config import check_step_budget
from .errors import ConfigError
from .events import ShellEval, locate_batch, locate_exact, rk4, rk4_scheduled
from .hybrid import Event, cause_of, chattering
from .safety import assess_trace
from .trace import Trace, psi_rise, psi_tolerance, trace_checks
from .verdict import Result

__all__ = ["Trace", "cli_main", "simulate", "trace_checks"]

Array = NDArray[np.float64]

BATCH_MIN_N = 200
"""``event_location="auto"`` locates switches exactly up to this many agents, in batch above."""

HALVING_SURVIVES = 0.5
"""A rise that keeps at least this fraction with half the step is a genuine rise."""
HALVING_SHRINKS = 0.25
"""A rise that shrinks below this fraction with half the step is integration error (RK4: ~1/16)."""


class _Model:
    """Right-hand side of the closed loop with the held hybrid data (modes, targets, graph)."""

    def __init__(self, config: Any) -> None:
        self.cfg = config
        n = config.n
        self.n = n
        g = config.gains
        self.B = np.ascontiguousarray(g.B)
        self.Gamma = np.asarray(g.Gamma)
        self.Delta = None if not np.any(g.Delta) else np.ascontiguousarray(g.Delta)
        est = config.estimator
        self.kind = est.kind
        self.gamma = est.gamma
        self.alpha = est.alpha
        self.ne = 10 if est.kind == "ramp" else 5
        self.av = config.avoidance
        self.obstacles = ObstacleSet(self.av.obstacles if self.av is not None else ())
        self.mode = np.zeros(n, dtype=np.int8)
        self.target = np.full(n, -1, dtype=np.int64)
        self.active = np.zeros(0, dtype=np.int64)
        self.ref = config.reference
        self._ref_t = np.array([w.t for w in config.reference.waypoints])
        self._ref_shape = np.array(
            [[w.mu[0], w.mu[1], w.a1, w.a2, w.theta] for w in config.reference.waypoints]
        )
        self.L: sp.csr_array = sp.csr_array((n, n))
        self.lu: Any = None
        self.edges = np.zeros((0, 2), dtype=np.int64)
        self.nfev = 0
        self.blend: tuple[Any, Any, Any, Any] | None = None
        """Batch switches inside a step: (agents, theta, new modes, new targets)."""

    # state layout: [p (2n), v (2n), estimator (ne*n)]
    def split(self, y: Array) -> tuple[Array, Array, Array]:
        n = self.n
        return (
            y[: 2 * n].reshape(n, 2),
            y[2 * n : 4 * n].reshape(n, 2),
            y[4 * n :].reshape(n, self.ne),
        )

    def pack(self, p: Array, v: Array, s: Array) -> Array:
        return np.concatenate([p.ravel(), v.ravel(), s.ravel()])

    def set_graph(self, edges: NDArray[np.int64]) -> None:
        self.edges = edges
        self.L = graphs.laplacian(edges, n=self.n) if edges.size else sp.csr_array((self.n, self.n))
        if self.kind == "ramp":
            self.lu = spla.splu(sp.csc_array(sp.eye_array(self.n) + self.L))

    def set_hybrid(self, sel: Selection) -> None:
        self.mode = sel.mode.copy()
        self.target = sel.target.copy()
        self.active = np.flatnonzero(self.target >= 0)

    def estimates(self, p: Array, s: Array) -> Array:
        if self.kind == "pi":
            return s + moments.phi(p)
        return s[:, :5]

    def initial_estimator(self, p0: Array, v0: Array) -> Array:
        if self.kind == "pi":
            return np.array(self.cfg.estimator.w0, dtype=float)
        if self.kind == "dynamic":
            return moments.phi(p0)
        xd = np.einsum("nkj,nj->nk", moments.dphi(p0), v0)
        return np.concatenate([moments.phi(p0), xd], axis=1)

    def f_star(self, t: float) -> Array:
        """Scalar-time f*(t): the config's piecewise-linear shape schedule mapped by (9)."""
        tk = self._ref_t
        if t <= tk[0]:
            s = self._ref_shape[0]
        elif t >= tk[-1]:
            s = self._ref_shape[-1]
        else:
            j = int(np.searchsorted(tk, t, side="right")) - 1
            w = (t - tk[j]) / (tk[j + 1] - tk[j])
            s = (1.0 - w) * self._ref_shape[j] + w * self._ref_shape[j + 1]
        mx, my, a1, a2, th = (float(u) for u in s)
        c2 = math.cos(2.0 * th)
        d = a1 - a2
        return np.array([mx, my, 0.5 * (2 * mx * mx + a1 + a2 + d * c2), mx * my +
                         d * math.sin(th) * math.cos(th), 0.5 * (2 * my * my + a1 + a2 - d * c2)])  # fmt: skip

    def accel(self, t: float, p: Array, v: Array, x: Array, jac: Array) -> Array:
        fs = self.f_star(t)
        a = controller.control_law(p, v, x, fs, self.B, self.Gamma, self.Delta, jac=jac)
        if self.active.size:
            assert self.av is not None
            a += avoidance_acceleration(p, v, self.mode, self.target, self.obstacles,
                                        k_gyro=self.av.k_gyro, k_brake=self.av.k_brake,
                                        active=self.active)  # fmt: skip
        if self.blend is not None:
            assert self.av is not None
            ag, th, nm, nt = self.blend
            mode = self.mode.copy()
            target = self.target.copy()
            mode[ag], target[ag] = nm, nt
            kw = {"k_gyro": self.av.k_gyro, "k_brake": self.av.k_brake}
            old = avoidance_acceleration(p, v, self.mode, self.target, self.obstacles,
                                         active=ag[self.target[ag] >= 0], **kw)  # fmt: skip
            new = avoidance_acceleration(p, v, mode, target, self.obstacles,
                                         active=ag[nt >= 0], **kw)  # fmt: skip
            a[ag] += th[:, None] * (new[ag] - old[ag])
        return a

    def rhs(self, t: float, y: Array) -> Array:
        self.nfev += 1
        p, v, s = self.split(y)
        jac = moments.dphi(p)
        x = self.estimates(p, s)
        a = self.accel(t, p, v, x, jac)
        if self.kind == "pi":  # (17)
            ds = consensus.pi_rhs(s, self.L, x - s, gamma=self.gamma)
        elif self.kind == "dynamic":  # (13), z = phi(p), z' = Dphi(p) v
            ds = consensus.dynamic_rhs(x, self.L, np.einsum("nkj,nj->nk", jac, v))
        else:  # (14), z'' = Dphi(p) a + hessian_terms(v); LU of I + L reused (set_graph)
            xd = s[:, 5:]
            zdd = np.einsum("nkj,nj->nk", jac, a) + moments.hessian_terms(v)
            b = consensus.ramp_rhs_b(x, xd, self.L, zdd, alpha=self.alpha)
            ds = np.concatenate([xd, self.lu.solve(np.ascontiguousarray(b))], axis=1)
        return np.concatenate([v.ravel(), a.ravel(), ds.ravel()])


def _hermite_pos(p0: Array, v0: Array, p1: Array, v1: Array, h: float, s: Array) -> Array:
    """Cubic Hermite interpolant of positions at fractions ``s`` (per row) of a step."""
    s = s[:, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1


def _graph_change_times(
    model: _Model,
    y0: Array,
    y1: Array,
    h: float,
    pairs: NDArray[np.int64],
    radius: float,
    tol: float,
) -> Array:
    """Times (fractions of ``h``) where ``|p_i - p_j| = radius`` on the step's Hermite interpolant."""
    p0, v0, _ = model.split(y0)
    p1, v1, _ = model.split(y1)
    i, j = pairs[:, 0], pairs[:, 1]
    args = (p0[i] - p0[j], v0[i] - v0[j], p1[i] - p1[j], v1[i] - v1[j])
    g0 = np.hypot(*args[0].T) - radius
    lo = np.zeros(len(pairs))
    hi = np.ones(len(pairs))
    for _ in range(max(1, int(math.ceil(math.log2(max(h / tol, 2.0)))))):
        mid = 0.5 * (lo + hi)
        gm = np.hypot(*_hermite_pos(*args, h, mid).T) - radius
        same = np.sign(gm) == np.sign(g0)
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return hi


def _edge_keys(e: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    return e[:, 0] * n + e[:, 1]


class _Recorder:
    def __init__(self, model: _Model, *, lambda2_max_n: int) -> None:
        self.m = model
        self.rows: dict[str, list[Any]] = {k: [] for k in ("t", "p", "v", "x", "mode", "target",
                                                            "min_distance", "clearance", "lambda2")}  # fmt: skip
        self.lambda2_max_n = lambda2_max_n
        self._l2_key: int | None = None
        self._l2 = math.nan
        self.graph_version = 0

    def lambda2(self) -> float:
        if self._l2_key != self.graph_version:
            L = self.m.L
            if self.m.n > self.lambda2_max_n:
                self._l2 = math.nan if graphs.is_connected(L) else 0.0
            else:
                self._l2 = graphs.lambda2(L)
            self._l2_key = self.graph_version
        return self._l2

    def record(self, t: float, y: Array) -> None:
        m = self.m
        p, v, s = m.split(y)
        r = self.rows
        if r["t"] and r["t"][-1] == t:  # a switch at the start of a step: replace the sample
            for col in r.values():
                col.pop()
        r["t"].append(t)
        r["p"].append(p.copy())
        r["v"].append(v.copy())
        r["x"].append(m.estimates(p, s).copy())
        r["mode"].append(m.mode.copy())
        r["target"].append(m.target.copy())
        d, _ = cKDTree(p).query(p, k=2)
        r["min_distance"].append(float(np.min(d[:, 1])))
        r["clearance"].append(
            float(np.min(m.obstacles.clearance(p))) if m.obstacles.k else math.inf
        )
        r["lambda2"].append(self.lambda2())

    def trace(self, config: Any, events: list[Event], wall: float, meta: dict[str, Any]) -> Trace:
        r = self.rows
        t = np.array(r["t"], dtype=float)
        p = np.array(r["p"], dtype=float)
        v = np.array(r["v"], dtype=float)
        x = np.array(r["x"], dtype=float)
        fs = config.reference.f_star(t)
        G = config.gains.Gamma
        with np.errstate(all="ignore"):  # a run that blew up records huge (finite) values
            f = moments.swarm_moments(p)
            xi = controller.xi(f, fs, G)
            V = controller.V_function(v, f, fs, G)
            U = controller.U_function(x, f)
            psi = V + (1.0 + config.gains.nu) * U
        return Trace(t=t, p=p, v=v, x=x, f=f, f_star=np.asarray(fs), mode=np.array(r["mode"], dtype=np.int8),
                     target=np.array(r["target"], dtype=np.int64), xi=xi, V=V, U=U, psi=psi,
                     min_distance=np.array(r["min_distance"]), clearance=np.array(r["clearance"]),
                     lambda2=np.array(r["lambda2"]), events=events, config_name=config.name,
                     wall_s=wall, meta=meta)  # fmt: skip


def _run(
    config: Any, *, t_end: float, h: float, p0: Array, v0: Array, progress: bool,
    record_every: float | None, max_events: int, lambda2_max_n: int, event_location: str,
) -> Trace:  # fmt: skip
    wall0 = time.perf_counter()
    n = config.n
    model = _Model(config)
    net = config.network
    radius_graph = net.topology == "radius"
    tol = config.sim.event_tol
    y = model.pack(p0, v0, model.initial_estimator(p0, v0))
    model.set_graph(graphs.radius_edges(p0, net.radius) if radius_graph else np.asarray(net.edges))
    shell = ShellEval(model, Shell.from_config(model.av)) if model.av is not None else None
    if shell is not None:
        model.set_hybrid(shell.full(y))
    # Zeno guard: an agent that switches more than chatter_count times within
    # chatter_window is held in its mode for dwell = window / count after each
    # switch (reported in meta["regularised"]; the chattering check fails).
    ring = np.full((n, config.sim.chatter_count), -np.inf)
    ring_pos = np.zeros(n, dtype=np.int64)
    hold_until = np.full(n, -np.inf)
    dwell = config.sim.chatter_window / config.sim.chatter_count
    regularised: dict[int, float] = {}
    batch = event_location == "batch" or (event_location == "auto" and n > BATCH_MIN_N)
    late_switches = 0
    rec = _Recorder(model, lambda2_max_n=lambda2_max_n)
    rec.record(0.0, y)
    events: list[Event] = []
    status, message = "completed", ""
    t = 0.0
    steps = 0
    last_rec = 0.0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=t_end, unit="s", file=sys.stderr, disable=not sys.stderr.isatty(),
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")  # fmt: skip
    with np.errstate(all="ignore"):
        while t < t_end * (1 - 1e-14) - 1e-15:
            hs = min(h, t_end - t)
            k1 = model.rhs(t, y)
            y1 = rk4(model, t, y, hs, k1)
            if not np.all(np.isfinite(y1)):
                status = "nonfinite"
                bad = np.flatnonzero(~np.isfinite(model.split(y1)[0]).all(axis=1) |
                                     ~np.isfinite(model.split(y1)[1]).all(axis=1))  # fmt: skip
                message = (f"non-finite state in the step from t = {t:.9g} (h = {hs:.3g}); "
                           f"agents {bad[:10].tolist()}")  # fmt: skip
                break
            event_here = False
            if shell is not None:
                sel = shell.full(y1)
                diff = sel.mode != model.mode
                held_now = hold_until > t
                if held_now.any():
                    diff &= ~held_now
                changed = np.flatnonzero(diff)
                if changed.size and batch:
                    br = locate_batch(model, shell, t, y, hs, k1, y1, changed, tol)
                    y1 = rk4_scheduled(model, t, y, hs, k1, br)
                    if not np.all(np.isfinite(y1)):
                        status, message = (
                            "nonfinite",
                            f"non-finite state in the step from t = {t:.9g}",
                        )
                        break
                    sw_t = []
                    for i, a in enumerate(br.agents):
                        fm, tm = int(model.mode[a]), int(br.mode[i])
                        if fm != tm:
                            events.append(
                                Event(t + float(br.tau[i]), int(a), fm, tm, cause_of(fm, tm))
                            )
                            sw_t.append((int(a), t + float(br.tau[i])))
                    mode_upd = model.mode.copy()
                    tgt_upd = model.target.copy()
                    mode_upd[br.agents] = br.mode
                    tgt_upd[br.agents] = br.target
                    model.mode, model.target = mode_upd, tgt_upd
                    sel = shell.full(y1)
                    diff = sel.mode != model.mode
                    if held_now.any():
                        diff &= ~held_now
                    late = np.flatnonzero(diff)
                    for a in late:  # a second crossing in the step, or one induced by a neighbour
                        fm, tm = int(model.mode[a]), int(sel.mode[a])
                        events.append(Event(t + hs, int(a), fm, tm, cause_of(fm, tm)))
                        sw_t.append((int(a), t + hs))
                    late_switches += late.size
                    if sw_t:
                        sw = np.array([a for a, _ in sw_t], dtype=np.int64)
                        te_arr = np.array([tt for _, tt in sw_t])
                        for a, te in zip(sw, te_arr, strict=True):
                            oldest = ring[a, ring_pos[a]]
                            ring[a, ring_pos[a]] = te
                            ring_pos[a] = (ring_pos[a] + 1) % ring.shape[1]
                            if te - oldest < config.sim.chatter_window:
                                hold_until[a] = te + dwell
                                regularised.setdefault(int(a), float(te))
                    event_here = False  # the switch instants are inside the step: not sampled
                elif changed.size:
                    s_ev, y_ev = locate_exact(model, shell, t, y, hs, k1, y1, changed, tol)
                    if s_ev < hs:
                        y1, hs = y_ev, s_ev
                        sel = shell.full(y1)
                    diff = sel.mode != model.mode
                    if held_now.any():
                        diff &= ~held_now
                    sw = np.flatnonzero(diff)
                    te = t + hs
                    for a in sw:
                        fm, tm = int(model.mode[a]), int(sel.mode[a])
                        events.append(Event(te, int(a), fm, tm, cause_of(fm, tm)))
                    if sw.size:
                        oldest = ring[sw, ring_pos[sw]]
                        ring[sw, ring_pos[sw]] = te
                        ring_pos[sw] = (ring_pos[sw] + 1) % ring.shape[1]
                        zeno = sw[te - oldest < config.sim.chatter_window]
                        hold_until[zeno] = te + dwell
                        for a in zeno:
                            regularised.setdefault(int(a), te)
                    event_here = sw.size > 0
                if held_now.any():  # keep held agents' modes and targets
                    keep = np.flatnonzero(held_now)
                    sel.mode[keep] = model.mode[keep]
                    sel.target[keep] = model.target[keep]
                model.set_hybrid(sel)
            t_new = t + hs
            if radius_graph:
                p1 = model.split(y1)[0]
                e_new = graphs.radius_edges(p1, net.radius)
                if not np.array_equal(e_new, model.edges):
                    k_old = _edge_keys(model.edges, n)
                    k_new = _edge_keys(e_new, n)
                    added = np.setdiff1d(k_new, k_old)
                    removed = np.setdiff1d(k_old, k_new)
                    ch = np.concatenate([added, removed])
                    pr = np.stack([ch // n, ch % n], axis=1)
                    frac = (
                        _graph_change_times(model, y, y1, hs, pr, net.radius, tol)
                        if hs > 0
                        else np.zeros(len(pr))
                    )
                    for kk in range(len(pr)):
                        on = kk < added.size
                        events.append(Event(t + frac[kk] * hs, int(pr[kk, 0]), 0 if on else 1,
                                            1 if on else 0, "graph", int(pr[kk, 1])))  # fmt: skip
                    model.set_graph(e_new)
                    rec.graph_version += 1
            t, y = t_new, y1
            steps += 1
            if bar is not None:
                bar.update(hs)
            if (
                record_every is None
                or event_here
                or t - last_rec >= record_every - 1e-12
                or t >= t_end * (1 - 1e-14)
            ):
                rec.record(t, y)
                last_rec = t
            if len(events) > max_events:
                status = "event-budget"
                message = f"more than max_events = {max_events} events by t = {t:.9g} (Zeno-like?)"
                break
    if bar is not None:
        bar.close()
    if rec.rows["t"][-1] != t:
        rec.record(t, y)
    events.sort(key=lambda e: e.t)
    meta = {"status": status, "message": message, "t_end": t_end, "max_step": h, "steps": steps,
            "nfev": model.nfev, "dwell": dwell,
            "event_location": "batch" if batch else "exact", "late_switches": late_switches,
            "regularised": [{"agent": a, "from_t": tt} for a, tt in sorted(regularised.items())]}  # fmt: skip
    return rec.trace(config, events, time.perf_counter() - wall0, meta)


def _analyse(trace: Trace, config: Any, intervals: list[tuple[float, float]]) -> None:
    raw, pair, where = psi_rise(trace.t, trace.psi, intervals)
    tol = psi_tolerance(trace.t, trace.psi, where)
    m = trace.meta
    m["constant_intervals"] = [list(iv) for iv in intervals]
    m["psi_increase_raw"] = raw
    m["psi_increase_max"] = max(raw, 0.0)
    m["psi_increase_interval"] = list(pair) if pair is not None and raw > 0 else None
    m["psi_increase_where"] = list(where) if where is not None else None
    m["psi_tolerance"] = tol
    m["psi_increase_half_step"] = None
    m["psi_increase_survives_halving"] = None
    m["chattering"] = chattering(trace.events, window=config.sim.chatter_window,
                                 count=config.sim.chatter_count)  # fmt: skip
    safety = config.avoidance.safety_radius if config.avoidance is not None else 0.0
    m["collisions"] = int(np.sum(trace.min_distance <= safety))
    m["safety"] = assess_trace(trace, config)  # distances between samples (hyswarm.safety)


def simulate(
    config: Any,
    *,
    t_end: float | None = None,
    max_step: float | None = None,
    p0: Any = None,
    v0: Any = None,
    progress: bool = False,
    record_every: float | None = None,
    check_halving: bool = True,
    max_events: int = 200_000,
    lambda2_max_n: int = 2000,
    event_location: str = "auto",
) -> Trace:
    """Simulate the hybrid closed loop of ``config`` (see the module docstring).

    Parameters
    ----------
    config : hyswarm.config.Config
    t_end, max_step : float, optional
        Override ``sim.t_end`` / ``sim.max_step``.
    p0, v0 : array_like (n, 2), optional
        Override the initial positions / velocities.
    progress : bool
        tqdm progress bar on stderr (shown only when stderr is a terminal).
    record_every : float, optional
        Record a sample every this many seconds (plus every event time);
        default every step.
    check_halving : bool
        When Ψ rises above round-off on a constant-``f*`` interval, re-run up to
        the end of the rise with half the step and classify the rise
        (``psi_increase_survives_halving``).
    max_events : int
        Stop (status ``"event-budget"``) after this many events.
    lambda2_max_n : int
        Largest ``n`` for which λ2 is computed at each graph change; above it
        only connectivity is recorded (``0`` disconnected, ``nan`` connected).
    event_location : {"auto", "exact", "batch"}
        How switches are located (:mod:`hyswarm.events`): ``exact`` re-integrates
        to each switch; ``batch`` locates every switch of a step at once on the
        dense output (O(n) per step, first-order across a switch); ``auto`` uses
        ``exact`` for ``n <= BATCH_MIN_N`` and ``batch`` above.

    Returns
    -------
    Trace
    """
    n = config.n
    te = float(config.sim.t_end if t_end is None else t_end)
    h = float(config.sim.max_step if max_step is None else max_step)
    if not (math.isfinite(te) and te > 0):
        raise ConfigError("t_end", f"expected a positive finite end time, got {t_end!r}")
    if not (math.isfinite(h) and h > 0):
        raise ConfigError("max_step", f"expected a positive finite step, got {max_step!r}")
    check_step_budget(te, h, "sim.t_end" if t_end is None else "t_end")
    pp = np.array(config.swarm.p0 if p0 is None else p0, dtype=float)
    vv = np.array(config.swarm.v0 if v0 is None else v0, dtype=float)
    for name, arr in (("p0", pp), ("v0", vv)):
        if arr.shape != (n, 2) or not np.all(np.isfinite(arr)):
            raise ConfigError(
                name, f"expected a finite array of shape ({n}, 2), got shape {arr.shape}"
            )
    if event_location not in ("auto", "exact", "batch"):
        raise ConfigError(
            "event_location", f"expected 'auto', 'exact' or 'batch', got {event_location!r}"
        )
    if record_every is not None and not record_every > 0:
        raise ConfigError("record_every", f"expected a positive interval, got {record_every!r}")
    trace = _run(config, t_end=te, h=h, p0=pp, v0=vv, progress=progress, record_every=record_every,
                 max_events=max_events, lambda2_max_n=lambda2_max_n,
                 event_location=event_location)  # fmt: skip
    intervals = config.reference.constant_intervals(te)
    _analyse(trace, config, intervals)
    m = trace.meta
    if check_halving and m["psi_increase_max"] > m["psi_tolerance"] and m["status"] == "completed":
        t1, t2 = m["psi_increase_interval"]
        a, b = m["psi_increase_where"]
        half = _run(config, t_end=min(te, t2 + h), h=0.5 * h, p0=pp, v0=vv, progress=False,
                    record_every=None, max_events=max_events, lambda2_max_n=lambda2_max_n,
                    event_location=event_location)  # fmt: skip
        rh, _, _ = psi_rise(half.t, half.psi, [(a, min(b, t2))])
        m["psi_increase_half_step"] = max(rh, 0.0)
        ratio = max(rh, 0.0) / m["psi_increase_max"]
        m["psi_increase_ratio"] = ratio
        if ratio >= HALVING_SURVIVES:
            m["psi_increase_survives_halving"] = True
        elif ratio <= HALVING_SHRINKS:
            m["psi_increase_survives_halving"] = False
        trace.wall_s += half.wall_s
    return trace


def cli_main(args: Any) -> int:
    """``hyswarm simulate CONFIG [--out TRACE] [--json SUMMARY] [--t-end T] [--no-progress]``."""
    from .config import load_config

    config = load_config(args.config)
    t_end = getattr(args, "t_end", None)
    if t_end is not None and not (math.isfinite(t_end) and t_end > 0):
        raise ConfigError("--t-end", f"expected a positive end time, got {t_end!r}")
    if t_end is not None:
        check_step_budget(t_end, config.sim.max_step, "--t-end")
    trace = simulate(config, t_end=t_end, progress=not getattr(args, "no_progress", False))
    checks = trace_checks(trace, config)
    result = Result(tuple(checks))
    s = trace.summary()
    print(f"{config.name}: t = {s['t_final']:.6g} s ({s['status']}), final Xi = {s['Xi']:.6g}, "
          f"min distance = {s['min_distance']:.6g}, min clearance = {s['min_clearance']:.6g}, "
          f"switches = {s['switches']}, psi rise = {s['psi_increase_max']:.3g}, "
          f"wall = {s['wall_s']:.2f} s")  # fmt: skip
    for c in checks:
        print(f"  [{c.status}] {c.id}: {c.detail}")
    print(f"verdict: {result.verdict}")
    if getattr(args, "out", None):
        from .report import trace_report_meta

        # `hyswarm report TRACE.npz` shows these checks and the gain set
        trace.meta["checks"] = [c.to_dict() for c in checks]
        trace.meta["report"] = trace_report_meta(config)
        trace.save(args.out)
    if getattr(args, "json", None):
        _io.write_json(args.json, {**s, **result.to_dict()})
    return result.exit_code
