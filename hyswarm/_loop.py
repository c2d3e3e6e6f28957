"""Python side of the compiled quiet stretch (:mod:`hyswarm._numba_loop`), used by :mod:`hyswarm.simulate`.

:class:`CompiledLoop` packs the model's arrays once per run (the references for
:func:`~hyswarm._numba_reference.fstar_at`: :func:`pack_references`), and :meth:`CompiledLoop.stretch`
runs :func:`~hyswarm._numba_loop.advance` on the next chunk of rows of steps and returns what
it did (:class:`Stretch`); the driver
(:func:`hyswarm.simulate._integrate`) then logs the link changes, records the samples and, if
the kernel stopped on a step that needs Python, does that step on its reference path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .avoidance import ObstacleSet
from .model import ClosedLoop, EstimatorKind, FixedGraph, Hybrid

__all__ = ["AGENT_PAIRS_MAX_N", "CompiledLoop", "Stretch", "clearance", "pack_obstacles"]

# counters of hyswarm._numba_loop.advance
STEPS, RECORDS, CHANGES, CODE, REASON, EVENTS, LOCATED, NFEV = 0, 1, 2, 3, 4, 5, 6, 7
# why a step went to the reference path (counters[REASON] with STOP_PYTHON)
WHY_SWITCH, WHY_NONFINITE, WHY_REBUILD, WHY_BUFFER = 1, 3, 4, 5
# why it returned
STOP_CHUNK = 0
"""Every step of the chunk was committed."""
STOP_PYTHON = 1
"""Step ``counters[STEPS]`` was not committed for any run: a Verlet rebuild beyond the skin or
a full buffer; the reference path does it.  (A run whose own step needs the reference path
waits with ``Stretch.to_python`` set while the other runs go on.)"""
STOP_RECORDS = 2
"""The record buffer is full (the last step was committed and recorded), or the switch buffer
would overflow in the next row (not committed)."""
STOP_LAMBDA2 = 3
"""The last committed step was recorded after a graph change: Python computes λ2 for it."""
STOP_PAUSED = 4
"""Enough runs wait (after a located switch, or for the reference path: ``to_python``), or
no run has a step left in the chunk."""

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

AGENT_PAIRS_MAX_N = 256
"""With ``agents_as_obstacles`` the compiled guard scans all pairs of a run: used up to this
``n`` (above it the reference path's k-d tree is cheaper)."""

CHUNK_MIN, CHUNK_MAX = 64, 4096
"""Steps planned per call of the kernel: from ``CHUNK_MIN`` after a stop, doubling to ``CHUNK_MAX``."""

_NO_DELTA = np.zeros((0, 5, 5))
_KIND = {EstimatorKind.PI: 0, EstimatorKind.DYNAMIC: 1}


@dataclass
class Stretch:
    """What one call of the kernel did: ``steps`` committed, why it stopped (``code``)."""

    steps: int
    code: int
    reason: int
    ts: Array
    hs: Array
    live: NDArray[np.bool_]
    ended: NDArray[np.bool_]
    t: Array
    """Each run's time after the stretch."""
    done: NDArray[np.bool_]
    steps_run: IntArray
    """Steps each run took."""
    y: Array
    target: IntArray
    records: int
    """Rows written at the recorder's :meth:`~hyswarm.simulate._Recorder.room` (not committed)."""
    mode: NDArray[np.int8]
    ev_step: IntArray
    """Mode switches located in the kernel: row of the schedule, agent, from, to, time."""
    ev_agent: IntArray
    ev_from: NDArray[np.int8]
    ev_to: NDArray[np.int8]
    ev_t: Array
    located: int
    """Rows of the schedule with a located switch."""
    nfev: int
    """Right-hand-side evaluations, counted as the reference path counts them."""
    to_python: NDArray[np.bool_]
    """Runs waiting at a step that the reference path does."""
    ch_step: IntArray
    ch_pairs: IntArray
    ch_on: NDArray[np.bool_]
    ch_y: Array
    cand: IntArray | None
    on: NDArray[np.bool_] | None
    p_build: Array | None
    rebuilds: int


def pack_obstacles(obstacles: ObstacleSet) -> tuple[IntArray, Array, Array, IntArray]:
    """Obstacles in the kernels' layout: kinds (0 circle, 1 polygon), circles ``(k, 3)``
    (centre, radius), the polygons' vertices stacked and their offsets ``(k + 1,)``."""
    obs = obstacles.obstacles
    kind = np.array([0 if o.kind == "circle" else 1 for o in obs], dtype=np.int64)
    circ = np.zeros((len(obs), 3))
    verts: list[Array] = []
    voff = [0]
    for q, o in enumerate(obs):
        if o.kind == "circle":
            circ[q] = (o.center[0], o.center[1], o.radius)
            voff.append(voff[-1])
        else:
            v = np.asarray(o.vertices, dtype=float).reshape(-1, 2)
            verts.append(v)
            voff.append(voff[-1] + v.shape[0])
    vv = np.ascontiguousarray(np.concatenate(verts)) if verts else np.zeros((0, 2))
    return kind, circ, vv, np.array(voff, dtype=np.int64)


def clearance(obstacles: ObstacleSet, p: Array) -> Array:
    """:meth:`ObstacleSet.clearance` of points ``p`` (m, 2), compiled (the same operations) for
    finite points below 1e150 in magnitude (no overflow in the squares), numpy otherwise."""
    p = np.ascontiguousarray(p, dtype=float)
    if not (p.size and float(np.max(np.abs(p))) < 1e150):
        return obstacles.clearance(p)
    from . import _numba_loop

    out = np.empty(p.shape[0])
    _numba_loop.clearance(p, *pack_obstacles(obstacles), out)
    return out


def pack_references(refs: Any) -> tuple[Array, Array, IntArray, Array, Array, IntArray]:
    """Each run's reference in the layout of :func:`hyswarm._numba_reference.fstar_at`
    (:func:`hyswarm._numba_reference.pack`)."""
    from ._numba_reference import pack

    return pack(refs)


class CompiledLoop:
    """The model's arrays in the kernel's layout (see the module docstring)."""

    def __init__(self, model: ClosedLoop) -> None:
        from . import _numba_loop

        self.nl: Any = _numba_loop  # compiled functions (untyped)
        self.model = model
        K = model.K
        self.G = model.Gamma if K == 1 else np.ascontiguousarray(model.Gamma_agent)
        self.D = model.Delta if model.Delta is not None else _NO_DELTA
        self.kind = _KIND[model.kind]
        self.ob_kind, self.ob_circ, self.ob_verts, self.ob_voff = pack_obstacles(model.obstacles)
        sh = model.shell
        av = model.avoidance
        self.shell_on = sh is not None
        self.shell = ((float(sh.r_s), float(sh.alpha_s), float(sh.band_r), float(sh.band_alpha))
                      if sh is not None else (0.0, 0.0, 0.0, 0.0))  # fmt: skip
        self.agents_obs = bool(av is not None and av.agents_as_obstacles)
        self.gains = ((float(av.k_gyro), float(av.k_brake)) if av is not None else (0.0, 0.0))
        self.radius_on = not isinstance(model.provider, FixedGraph)
        N = model.N
        self.fixed_csr: tuple[IntArray, IntArray, Array] | None = None
        self.ch_cap = max(1024, 16 * N)
        self.ev_cap = max(1024, 16 * N)
        self.fsd = pack_references(model.references)

    def rk4(self, t: Array, y: Array, h: Array, hyb: Hybrid) -> Array:
        """One RK4 step of every run (run ``k`` by ``h[k]``): :func:`hyswarm.solver.rk4_step` of
        :meth:`ClosedLoop.rhs` with ``hyb`` held, compiled (the same floating-point operations)."""
        assert hyb.blend is None and hyb.accel_hold is None and hyb.seen is None
        model = self.model
        N = model.N
        fs_tab = model.f_star_steps(t[None], (t + 0.5 * h)[None], (t + h)[None])
        if self.fixed_csr is None or self.radius_on:
            L = hyb.graph.L
            csr = (np.asarray(L.indptr, dtype=np.int64), np.asarray(L.indices, dtype=np.int64),
                   np.array(L.data, dtype=float))  # fmt: skip
            if not self.radius_on:
                self.fixed_csr = csr
        else:
            csr = self.fixed_csr
        y = np.ascontiguousarray(y)
        out = np.empty_like(y)
        W = y.shape[1]
        scratch = [np.empty_like(y), np.empty_like(y), np.empty((0, W)), np.empty((0, W)),
                   np.empty_like(y)]  # k1 (the sum), k2 (a stage), unused k3, k4, the stage state
        self.nl.rk4_closed_loop(y, h[model.run_of], fs_tab, 0, model.run_of, model.B, self.G, self.D,
                                self.kind, model.gamma, model.alpha, *csr, hyb.mode, hyb.target,
                                hyb.active, *self.gains, self.ob_kind, self.ob_circ, self.ob_verts,
                                self.ob_voff, out, *scratch, np.empty((N, 5)), np.empty((N, 2)),
                                np.empty((N, 5)))  # fmt: skip
        return out

    @staticmethod
    def supports(model: ClosedLoop) -> bool:
        """Estimators (17)/(13) (the LU solve of (14) stays on the reference path); agents as
        obstacles up to :data:`AGENT_PAIRS_MAX_N` agents."""
        if model.kind not in _KIND:
            return False
        av = model.avoidance
        return not (av is not None and av.agents_as_obstacles and model.n > AGENT_PAIRS_MAX_N)

    def _csr(self, hyb: Hybrid, tracker: Any) -> tuple[IntArray, IntArray, Array]:
        N = self.model.N
        if tracker is None:
            L = hyb.graph.L
            return (np.asarray(L.indptr, dtype=np.int64), np.asarray(L.indices, dtype=np.int64),
                    np.array(L.data, dtype=float))  # fmt: skip
        cap = N + 2 * tracker.cand.shape[0]
        indptr = np.empty(N + 1, np.int64)
        indices = np.empty(cap, np.int64)
        data = np.empty(cap)
        self.nl.build_csr(tracker.cand, tracker.on, N, indptr, indices, data)
        return indptr, indices, data

    def stretch(self, *, y: Array, hyb: Hybrid, t: Array, h: Array, t_end: Array, finish: Array,
                done: NDArray[np.bool_], zeno: Any, tracker: Any,
                stale: NDArray[np.bool_], last_rec: Array, record_every: float | None,
                chunk: int, recorder: Any, locate: bool, tol: float, max_events: int,
                n_mode: IntArray) -> Stretch:  # fmt: skip
        """Run the kernel on the next ``chunk`` steps (``y``, ``last_rec``, ``n_mode`` and the
        ``zeno`` arrays are updated in place; samples are written at ``recorder.room(R)``)."""
        nl, model = self.nl, self.model
        K = model.K
        ts = np.empty((chunk, K))
        hs = np.empty((chunk, K))
        th = np.empty((chunk, K))
        t1 = np.empty((chunk, K))
        live = np.empty((chunk, K), np.bool_)
        ended = np.empty((chunk, K), np.bool_)
        m = chunk
        t = np.array(t, dtype=float)
        done = np.array(done, dtype=np.bool_)
        steps = np.zeros(K, np.int64)
        if self.fixed_csr is None or tracker is not None:
            csr = self._csr(hyb, tracker)
            if tracker is None:
                self.fixed_csr = csr
        else:
            csr = self.fixed_csr
        if record_every is None:
            R = m
        else:
            span = m * float(np.max(h))
            R = min(m, K * (int(span / record_every) + 2))
        R = max(1, min(R, recorder.free()))  # the recorder grows only when it is full
        mode = hyb.mode.copy()
        target = hyb.target.copy()
        if tracker is not None:
            cand, on, p_build = tracker.cand, tracker.on.copy(), tracker.p_build
            radius, half = float(tracker.r), 0.5 * float(tracker.skin)
            r_cand = float(tracker.r + tracker.skin)
            C = self.ch_cap
        else:
            cand, on, p_build = np.zeros((0, 2), np.int64), np.zeros(0, np.bool_), np.zeros((0, 2))
            radius, half, r_cand, C = 0.0, 0.0, 0.0, 0
        ch_step = np.empty(C, np.int64)
        ch_i = np.empty(C, np.int64)
        ch_j = np.empty(C, np.int64)
        ch_on = np.empty(C, np.bool_)
        ch_y = np.empty((C, 2, 2, 4))
        E = self.ev_cap if self.shell_on else 0
        ev_step = np.empty(E, np.int64)
        ev_agent = np.empty(E, np.int64)
        ev_from = np.empty(E, np.int8)
        ev_to = np.empty(E, np.int8)
        ev_t = np.empty(E)
        to_python = np.zeros(K, np.bool_)
        z_first = np.full(model.N, np.nan)
        dirty = stale.copy()
        rec_t, rec_y, rec_mode, rec_target, rec_mask = recorder.room(R)
        counters = np.zeros(8, np.int64)
        r_s, alpha_s, band_r, band_alpha = self.shell
        pause_stop = max(1, K // 4)
        cand, on, p_build, _, _, rebuilds = nl.advance(y, model.run_of, model.n, t, h, t_end, finish, done, steps, ts, hs, th, t1, live, ended, m,
                   model.B, self.G, self.D, self.kind, model.gamma, model.alpha, *csr,
                   mode, target, zeno.hold_until,
                   self.shell_on, r_s, alpha_s, band_r, band_alpha, self.agents_obs, *self.gains,
                   self.ob_kind, self.ob_circ, self.ob_verts, self.ob_voff,
                   self.radius_on, cand, on, p_build, radius, r_cand, half,
                   ch_step, ch_i, ch_j, ch_on, ch_y, dirty,
                   -1.0 if record_every is None else float(record_every), last_rec,
                   np.zeros(K), rec_t, rec_y, rec_mode, rec_target, rec_mask,
                   bool(locate), float(tol), self.fsd, int(max_events), n_mode,
                   zeno.ring, zeno.pos, float(zeno.window), float(zeno.dwell), z_first,
                   ev_step, ev_agent, ev_from, ev_to, ev_t, to_python, pause_stop,
                   counters)  # fmt: skip
        for a in np.flatnonzero(~np.isnan(z_first)).tolist():
            zeno.regularised.setdefault(a, float(z_first[a]))
        s, r, c, e = int(counters[STEPS]), int(counters[RECORDS]), int(counters[CHANGES]), int(counters[EVENTS])
        radius_graph = tracker is not None
        return Stretch(s, int(counters[CODE]), int(counters[REASON]), ts[:s], hs[:s], live[:s],
                       ended[:s], t, done, steps, y, target, r, mode, ev_step[:e], ev_agent[:e], ev_from[:e],
                       ev_to[:e], ev_t[:e], int(counters[LOCATED]), int(counters[NFEV]), to_python,
                       ch_step[:c], np.stack([ch_i[:c], ch_j[:c]], axis=1), ch_on[:c], ch_y[:c],
                       cand if radius_graph else None, on if radius_graph else None,
                       p_build if radius_graph else None, int(rebuilds))  # fmt: skip
