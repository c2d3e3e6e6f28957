r"""Simulation of the deployed loop on the engine: sampling, delays, message loss, saturation.

The continuous parts run on the engine's closed loop (:class:`hyswarm.model.ClosedLoop`) and
its integrator (:func:`hyswarm.solver.rk4_step`); the sampled controller and the radio sit
around it and reach it only through the two hooks of :class:`hyswarm.model.Hybrid`:

* ``accel_hold``: the vehicle applies the commanded acceleration, held (zero-order hold)
  between the instants where it changes;
* ``seen``: each agent's estimator uses its neighbours' values *as received* — one value per
  directed link (delayed or lost messages: the last value that arrived), passed as a graph
  with one column per link (:func:`link_graph`).

Two controllers:

* ``control_period > 0``, a digital agent: at each sample it measures, computes (16) and its
  broadcast estimate; over the period the vehicle applies the held command and the estimator
  (17)/(13) integrates with the values of the last exchange held, *its own broadcast value
  included* (so with an ideal radio every agent uses the same values and (17) keeps
  :math:`\sum_i w_i` exactly, as in continuous time);
* ``control_period = 0``, continuous control: the law (16) and the estimator run
  continuously in the engine.  The estimator's own state is current; its neighbours' values
  are those received (messages sent, and received values taking effect, at the sensing
  instants, every ``deployment.sensing_period``), or the current ones with an ideal radio
  (no delay, no loss: the engine's own consensus).  Saturation acts inside the
  right-hand side (``Hybrid.accel_max``), and shell switches are located
  (:func:`_continuous_span`: :func:`hyswarm.events.locate_exact`, Illinois on the Hermite
  dense output and re-integrations, to ``sim.event_tol``), as in the idealised engine.
  Position noise: the measured position is :math:`p(t) + o_k`, the error :math:`o_k` redrawn
  every ``deployment.sensing_period`` (default 0.01 s, a 100 Hz sensor) and held in between
  (the engine integrates the measured state), so neither a run's noise nor its radio
  depends on ``sim.max_step``: the engine's steps are at most ``max_step`` and end exactly
  at the sensing instants (tested: max_step 0.01 and 0.005 give the same run to
  integration error, with noise, with a fixed or ``[lo, hi]`` comm_delay and with loss).
  An actuation delay :math:`\tau` applies the command of :math:`\tau` ago,
  :math:`u(t - \tau)`, read from the dense-output history of the steps taken
  (:class:`_History`: the one interpolant, :func:`hyswarm.solver.hermite`), at every RK4 stage; steps end where the delayed command jumps (a mode switch or a new measurement
  :math:`\tau` earlier) and are at most :math:`\tau` long; switches are located as above,
  with the re-integrations reading the history too.

One period :math:`T` of every agent (``control_period``; with ``control_period = 0`` and
position noise or a real radio, ``sensing_period``: the measurements and messages, integrated
in equal steps of the largest divisor of ``sensing_period`` not above ``sim.max_step``; with
neither, the step ``sim.max_step``):

1. measure the position :math:`\tilde p_i = p_i + \sigma\,\mathcal N(0, I_2)` (``position_noise``);
2. form its estimate from the measurement, (17) :math:`x_i = w_i + \phi(\tilde p_i)`,
   (13) the estimator state, and broadcast it; each message is lost with probability
   ``packet_loss`` and otherwise arrives ``comm_delay`` later (``[lo, hi]``: uniform per
   message).  A receiver uses, from its next sample on, the newest value (by send time)
   among those arrived, and keeps it while later ones are lost or late; a delay ``d`` acts
   as ``ceil(d/T)`` periods.  The swarm rests before ``t = 0``: every receiver starts holding
   its neighbours' ``x(0)``; a link of a radius graph that appears later is left out of the
   sum until its first message arrives;
3. compute (16) with the avoidance mode chosen at the sample (the engine's guards,
   :meth:`~hyswarm.model.ClosedLoop.guards`, on the measured state), saturate it in norm to
   ``accel_max``, and apply it ``actuation_delay`` later, held until the next command
   applies (before the first command the acceleration is zero);
4. between samples the engine integrates the vehicle and each estimator (17)/(13) as above,
   split at the instant the delayed command changes: one RK4 step per span when everything
   is held and :math:`\gamma = 0` (the right-hand side is then a cubic in time, which RK4
   integrates exactly), otherwise steps of at most ``sim.max_step``;
5. the radius graph follows the true positions at every sample.

This is the loop whose linearisation is :func:`~.linear.sampled_matrix` (the margins'
model).  Seeds: ``deployment.seed`` drives noise, losses and delays, in that order per period.
Vectorised over agents, directed links and the runs of a batch
(:func:`simulate_deployment_batch`).  With a sampled command, mode switches happen at
samples (the controller sees the shells only there); with continuous control (delayed or
not) they are located.  A config whose ``[deployment]`` section is
absent or idealised (:attr:`~.config.Deployment.trivial`) never reaches this module
(:func:`hyswarm.simulate.simulate` keeps its own loop, bit for bit).
"""

from __future__ import annotations

import math
import time
from bisect import bisect_left, bisect_right
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .. import controller, graphs, moments
from ..errors import ConfigError
from ..events import locate_exact
from ..hybrid import Event, cause_of
from ..model import ClosedLoop, EstimatorKind, Graph, Hybrid, saturate
from ..solver import hermite, rk4_step
from ..trace import RunInfo, RunStatus, Trace
from .config import Deployment, check_sample_budget, ramp_supported

__all__ = ["link_graph", "simulate_deployment", "simulate_deployment_batch"]

Array = NDArray[np.float64]


NONE = -(2**62)
"""Send stamp of a link that has received nothing (the history before t = 0 has stamp -1)."""


class _Links:
    """Directed links ``j -> i`` with the receiver's held value and in-flight messages."""

    def __init__(self, n: int, slots: int) -> None:
        self.n = n
        self.slots = slots
        self.keys = np.zeros(0, dtype=np.int64)
        self.held = np.zeros((0, 5))
        self.stamp = np.zeros(0, dtype=np.int64)  # send index of the held value; NONE: nothing
        self.p_val = np.zeros((slots, 0, 5))
        self.p_arr = np.zeros((slots, 0), dtype=np.int64)  # arrival index, -1 empty
        self.p_stamp = np.zeros((slots, 0), dtype=np.int64)

    @property
    def recv(self) -> NDArray[np.int64]:
        return self.keys // self.n

    @property
    def send(self) -> NDArray[np.int64]:
        return self.keys % self.n

    def set_edges(self, edges: NDArray[np.int64]) -> None:
        """Directed keys ``recv * n + send`` of undirected ``edges``; carry state of kept links."""
        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        keys = np.unique(np.concatenate([e[:, 0] * self.n + e[:, 1], e[:, 1] * self.n + e[:, 0]]))
        m = keys.size
        held = np.zeros((m, 5))
        stamp = np.full(m, NONE, dtype=np.int64)
        p_val = np.zeros((self.slots, m, 5))
        p_arr = np.full((self.slots, m), -1, dtype=np.int64)
        p_stamp = np.full((self.slots, m), NONE, dtype=np.int64)
        if self.keys.size and m:
            pos = np.searchsorted(self.keys, keys)
            pos = np.minimum(pos, self.keys.size - 1)
            kept = self.keys[pos] == keys
            src = pos[kept]
            held[kept] = self.held[src]
            stamp[kept] = self.stamp[src]
            p_val[:, kept] = self.p_val[:, src]
            p_arr[:, kept] = self.p_arr[:, src]
            p_stamp[:, kept] = self.p_stamp[:, src]
        self.keys, self.held, self.stamp = keys, held, stamp
        self.p_val, self.p_arr, self.p_stamp = p_val, p_arr, p_stamp

    def exchange(self, k: int, x: Array, lost: NDArray[np.bool_], lag: NDArray[np.int64]) -> None:
        """Send ``x[send]`` at index ``k``; deliver what arrives at ``k`` (newest send wins).

        In-flight messages sit in the slot of their arrival index (mod ``slots`` > the largest
        lag), so each period touches one slot: O(links).
        """
        val = x[self.send]
        later = np.flatnonzero(~lost & (lag > 0))
        if later.size:
            slot = (k + lag[later]) % self.slots
            newer = self.p_stamp[slot, later] < k  # a later send to the same arrival wins
            sl, li = slot[newer], later[newer]
            self.p_val[sl, li] = val[li]
            self.p_arr[sl, li] = k + lag[li]
            self.p_stamp[sl, li] = k
        s = k % self.slots
        due = (self.p_arr[s] == k) & (self.p_stamp[s] > self.stamp)
        self.held[due] = self.p_val[s, due]
        self.stamp[due] = self.p_stamp[s, due]
        self.p_arr[s] = -1
        now = ~lost & (lag == 0)
        self.held[now] = val[now]
        self.stamp[now] = k

    def sums(self) -> tuple[Array, Array]:
        """Per receiver: number of neighbours with a value ``d_i`` and the sum of their values."""
        have = self.stamp > NONE
        r = self.recv[have]
        d = np.bincount(r, minlength=self.n).astype(float)
        s = np.zeros((self.n, 5))
        np.add.at(s, r, self.held[have])
        return d, s


def link_graph(N: int, recv: NDArray[np.int64], have: NDArray[np.bool_], *, own_held: bool) -> Graph:
    r"""The engine graph of directed links: ``N`` rows, ``N + m (+ N)`` columns.

    Row ``i`` has ``-1`` in column ``N + l`` for each link ``l`` into ``i`` that holds a value,
    and its degree ``d_i`` (those links) either on the diagonal (``own_held = False``: its own
    value current, the engine's state) or in column ``N + m + i`` (``own_held = True``: the
    value it broadcast at the sample, held).  With
    ``seen = [anything (N rows); received values (m rows); own broadcast values (N rows)]`` the
    engine's estimator product :math:`(Lu)_i = L_{ii}u_i + \sum_{j \ne i} L_{ij}\,seen_j` is
    :math:`d_i x_i - \sum_{l \to i} \hat x_l` (the ``seen`` hook of :class:`hyswarm.model.Hybrid`).
    """
    m = recv.size
    links = np.flatnonzero(have)
    r = recv[links]
    deg = np.bincount(r, minlength=N).astype(np.float64)
    diag_col = N + m + np.arange(N) if own_held else np.arange(N)
    rows = np.concatenate([np.arange(N), r])
    cols = np.concatenate([diag_col, N + links])
    data = np.concatenate([deg, -np.ones(links.size)])
    order = np.lexsort((cols, rows))
    indptr = np.zeros(N + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=N), out=indptr[1:])
    L = sp.csr_array((data[order], cols[order], indptr), shape=(N, N + m + (N if own_held else 0)))
    return Graph(np.zeros((0, 2), np.int64), L, deg, None)


LOCATE_MAX = 16
"""Located switches per run and period at most (continuous control); beyond them the
remaining switches of that period happen at its end (a chattering guard cannot stall a run)."""


DIVERGED = 1e150
"""A run whose state exceeds this in magnitude has diverged: it stops as non-finite (the
radius graph's k-d tree and the guards overflow on such positions)."""


def _bounded(a: Array, K: int) -> NDArray[np.bool_]:
    """Per run: every value of ``a`` (rows grouped by run) finite and below :data:`DIVERGED`."""
    with np.errstate(invalid="ignore"):
        return np.asarray(np.all(np.abs(a).reshape(K, -1) < DIVERGED, axis=1))


def _ideal_radio(dep: Deployment) -> bool:
    return dep.comm_delay_max == 0.0 and dep.packet_loss == 0.0


def _group_key(c: Any) -> tuple[Any, ...]:
    """Deployed runs with equal keys integrate as one state (:func:`simulate_deployment_batch`)."""
    d: Deployment = c.deployment
    net = c.network
    return (c.n, c.estimator.kind, net.topology == "radius",
            net.radius if net.topology == "radius" else None, repr(c.avoidance),
            d.control_period, d.actuation_delay, _ideal_radio(d),
            d.control_period == 0 and (d.position_noise > 0 or not _ideal_radio(d))
            and d.sensing_period,
            float(c.estimator.gamma) == 0.0, c.sim.event_tol)  # fmt: skip


def simulate_deployment(
    config: Any,
    *,
    t_end: float | None = None,
    max_step: float | None = None,
    p0: Any = None,
    v0: Any = None,
    record_every: float | None = None,
    estimator0: Any = None,
    **_ignored: Any,
) -> Trace:
    """Simulate ``config`` with its ``[deployment]`` section (see the module docstring).

    Returns a :class:`~hyswarm.trace.Trace` with one sample per period (or every
    ``record_every`` seconds) and one at each located switch; ``Trace.deployment`` holds the
    section, the message statistics and ``estimate_error``, the series
    ``t, max_i |x_i - f|, mean_i |x_i - f|``.  The batch of one of
    :func:`simulate_deployment_batch`.
    """
    return simulate_deployment_batch(
        [config], t_end=t_end, max_step=max_step, p0=None if p0 is None else [p0],
        v0=None if v0 is None else [v0], record_every=record_every,
        estimator0=None if estimator0 is None else [estimator0])[0]  # fmt: skip


def simulate_deployment_batch(
    configs: Sequence[Any],
    *,
    t_end: float | None = None,
    max_step: float | None = None,
    p0: Any = None,
    v0: Any = None,
    record_every: float | None = None,
    estimator0: Any = None,
) -> list[Trace]:
    """K deployed runs; those of equal shape (:func:`_group_key`) integrate as one state.

    ``estimator0``: per run, the estimator's state at ``t = 0`` instead of the engine's
    (:meth:`hyswarm.model.ClosedLoop.initial_state`): ``(n, 5)`` (``w`` of (17), ``x`` of
    (13)) or ``(n, 10)`` (``x, ẋ`` of (14), whose engine start ``x(0) = φ(p0)`` is far from
    the target's estimates; the margins' tests start (14) near its equilibrium with it).

    Equal shape: the batch shape of :meth:`hyswarm.model.ClosedLoop.from_configs` plus the
    same ``control_period``, ``actuation_delay``, radio kind (ideal or not), ``sensing_period``
    (continuous control with noise or a real radio), ``gamma = 0`` or not and
    ``sim.event_tol``; loss, delays, noise, saturation, seeds, gains and starts may differ.  Each run draws its losses, delays and noise from its own generator
    (``deployment.seed``) in its solo order, and every operation on its rows is the solo
    run's, so each trace equals :func:`simulate_deployment` of that run alone, bit for bit
    (``wall_s`` is the group's wall time shared out).
    """
    cfgs = list(configs)
    te = float(cfgs[0].sim.t_end if t_end is None else t_end)
    h = float(cfgs[0].sim.max_step if max_step is None else max_step)
    P0 = [np.array(c.swarm.p0 if p0 is None else p0[k], dtype=float) for k, c in enumerate(cfgs)]
    V0 = [np.array(c.swarm.v0 if v0 is None else v0[k], dtype=float) for k, c in enumerate(cfgs)]
    for c, p, v in zip(cfgs, P0, V0, strict=True):
        if p.shape != (c.n, 2) or v.shape != (c.n, 2):
            raise ConfigError("p0", f"expected arrays of shape ({c.n}, 2)")
        if c.estimator.kind == "ramp" and not ramp_supported(c.deployment):
            raise ConfigError(
                "deployment",
                "the deployment simulation of estimator.kind 'ramp' (14) supports "
                "actuation_delay and accel_max only (continuous control, ideal radio): a "
                "sampled or delayed (14) needs the neighbours' accelerations",
            )
        check_sample_budget(c.deployment, te, h, t_field="sim.t_end" if t_end is None else "t_end",
                            h_field="sim.max_step" if max_step is None else "max_step")  # fmt: skip
    S0: list[Array | None] = [None] * len(cfgs)
    if estimator0 is not None:
        for k, c in enumerate(cfgs):
            w = 10 if c.estimator.kind == "ramp" else 5
            S0[k] = np.array(estimator0[k], dtype=float)
            if S0[k].shape != (c.n, w):  # type: ignore[union-attr]
                raise ConfigError("estimator0", f"expected an array of shape ({c.n}, {w})")
    groups: dict[tuple[Any, ...], list[int]] = {}
    for k, c in enumerate(cfgs):
        groups.setdefault(_group_key(c), []).append(k)
    out: list[Trace | None] = [None] * len(cfgs)
    for idx in groups.values():
        trs = _run_group([cfgs[k] for k in idx], [P0[k] for k in idx], [V0[k] for k in idx],
                         te, h, record_every, [S0[k] for k in idx])  # fmt: skip
        for k, tr in zip(idx, trs, strict=True):
            out[k] = tr
    return [tr for tr in out if tr is not None]


def _run_group(cfgs: list[Any], p0s: list[Array], v0s: list[Array], te: float, h: float,
               record_every: float | None,
               s0s: Sequence[Array | None] | None = None) -> list[Trace]:  # fmt: skip
    """One batch of deployed runs of equal shape (see :func:`simulate_deployment_batch`)."""
    wall0 = time.perf_counter()
    deps: list[Deployment] = [c.deployment for c in cfgs]
    c0, d0 = cfgs[0], deps[0]
    K, n = len(cfgs), c0.n
    N = K * n
    T = d0.control_period if d0.control_period > 0 else h
    sampled = d0.control_period > 0  # a digital controller and estimator
    per = 1  # loop periods per sensing instant (a measurement and a message exchange)
    if not sampled and (d0.position_noise > 0 or not _ideal_radio(d0)):
        # continuous control: a new noise sample and a message exchange every
        # deployment.sensing_period, whatever max_step; the loop's period (the engine's step)
        # is the largest divisor of it not above max_step, so steps end at the sensing instants
        per = max(int(math.ceil(d0.sensing_period / h - 1e-9)), 1)
        T = d0.sensing_period / per
    T_radio = T * per  # messages are sent (and received values take effect) this often
    # the command is sampled and held (a digital controller); otherwise the law (16) runs
    # continuously in the engine, saturated inside the right-hand side (with an actuation
    # delay: the command of the dense-output history, _History), and its shell switches are
    # located (hyswarm.events.locate_exact)
    held_law = sampled
    # an ideal radio with continuous control: the engine's own consensus (values current)
    use_links = sampled or not _ideal_radio(d0)
    # with everything held over a span the right-hand side is a polynomial in time of degree
    # <= 3 (p quadratic, v linear, Dphi(p) v cubic; w of (17) with gamma = 0 has a constant
    # rate): one RK4 step is exact.  Otherwise steps of at most sim.max_step.
    exact_span = sampled and float(c0.estimator.gamma) == 0.0
    steps = int(math.ceil(te / T - 1e-9))
    model = ClosedLoop.from_configs(cfgs)
    assert model.kind is not EstimatorKind.RAMP or not use_links
    run = model.run_of
    radius_graph = c0.network.topology == "radius"
    rngs = [np.random.default_rng(d.seed) for d in deps]
    lo = np.array([d.comm_delay[0] for d in deps])
    hi = np.array([d.comm_delay[1] for d in deps])
    loss = np.array([d.packet_loss for d in deps])
    sigma = np.array([d.position_noise for d in deps])
    noisy = bool(np.any(sigma > 0))
    amax = np.repeat([d.accel_max for d in deps], n).astype(float)
    saturating = bool(np.any(np.isfinite(amax)))
    slots = int(math.ceil(float(hi.max()) / T_radio - 1e-9)) + 2
    # actuation delay: tau = q T + r; commands u_{k-q-1} then u_{k-q} over period k
    tau = d0.actuation_delay
    q = int(math.floor(tau / T + 1e-9))
    r = tau - q * T
    if r < 1e-9 * T:
        r = 0.0
    cmd = np.zeros((q + 2, N, 2))  # ring of the last q + 2 commands (zero before the first)
    tol = float(c0.sim.event_tol)

    hist = None if held_law or tau == 0.0 else _History(model, tau, amax if saturating else None)
    y = model.initial_state(np.concatenate(p0s), np.concatenate(v0s))
    for j, s0 in enumerate(s0s or ()):
        if s0 is not None:
            y[j * n:(j + 1) * n, 4:] = s0
    hyb = model.initial_hybrid(y)
    links = _Links(N, slots)
    edges = hyb.graph.edges
    links.set_edges(edges)
    history = True  # the swarm rests before t = 0: receivers hold their neighbours' x(0)
    obstacles = model.obstacles
    shell = model.shell

    keys = ("t", "p", "v", "x", "mode", "target", "min_distance", "clearance", "lambda2")
    recs: list[dict[str, list[Any]]] = [{k: [] for k in keys} for _ in range(K)]
    events: list[list[Event]] = [[] for _ in range(K)]
    sent = np.zeros(K, dtype=np.int64)
    lost_total = np.zeros(K, dtype=np.int64)
    l2_cache: dict[int, float] = {}

    def lam2(j: int) -> float:
        if j not in l2_cache:
            e = edges[edges[:, 0] // n == j] - j * n if len(edges) else edges
            L = graphs.laplacian(e, n=n) if len(e) else None
            l2_cache[j] = 0.0 if L is None else (graphs.lambda2(L) if n <= 2000 else
                                                 (math.nan if graphs.is_connected(L) else 0.0))  # fmt: skip
        return l2_cache[j]

    def record(j: int, t: float, yy: Array, x: Array, mode: Any, target: Any) -> None:
        rows = slice(j * n, (j + 1) * n)
        p = yy[rows, 0:2]
        rc = recs[j]
        rc["t"].append(t)
        rc["p"].append(p.copy())
        rc["v"].append(yy[rows, 2:4].copy())
        rc["x"].append(x[rows].copy())
        rc["mode"].append(np.array(mode[rows]))
        tg = np.asarray(target[rows], dtype=np.int64)  # batch rows -> the run's own numbering
        rc["target"].append(np.where(tg < 0, -1, np.where(tg >= N, tg - N + n, tg - j * n)))
        dd, _ = cKDTree(p).query(p, k=2)
        rc["min_distance"].append(float(np.min(dd[:, 1])))
        rc["clearance"].append(float(np.min(obstacles.clearance(p))) if obstacles.k else math.inf)
        rc["lambda2"].append(lam2(j))

    def switch_events(sel_mode: Any, held: Any, mask: Any, times: Array) -> None:
        for a in np.flatnonzero((sel_mode != held) & mask).tolist():
            fm, tm = int(held[a]), int(sel_mode[a])
            events[a // n].append(Event(float(times[a // n]), a % n, fm, tm, cause_of(fm, tm)))

    status = ["completed"] * K
    message = [""] * K
    alive = np.ones(K, dtype=bool)
    steps_done = np.zeros(K, dtype=np.int64)
    last_rec = np.full(K, -math.inf)
    y_start = y.copy()
    k = 0
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            t = k * T if k < steps else te
            redrawn = k % per == 0
            if redrawn:  # a new measurement (held for sensing_period with continuous control)
                off = np.zeros((N, 2))
                for j in range(K):  # each run's own generator, in its solo order: noise first
                    if sigma[j] > 0:
                        off[j * n:(j + 1) * n] = sigma[j] * rngs[j].standard_normal((n, 2))
            ym = y.copy()  # the measured state: noisy positions, true velocities and w
            if noisy:
                ym[:, 0:2] += off
            x = model.estimates(ym)
            fin = _bounded(y, K) & _bounded(x, K)
            for j in np.flatnonzero(alive & ~fin).tolist():
                status[j] = "nonfinite"
                message[j] = f"non-finite state (or beyond {DIVERGED:.0e}) at t = {t:.9g}"
                alive[j] = False
                steps_done[j] = k
                rows = slice(j * n, (j + 1) * n)  # frozen at its last finite sample
                y[rows] = y_start[rows]
                ym[rows] = y_start[rows]
            if not alive.any():
                break
            x = model.estimates(ym)
            due = alive & ((record_every is None) | (t - last_rec >= (record_every or 0.0) - 1e-12)
                           | (k == steps))  # fmt: skip
            for j in np.flatnonzero(due).tolist():
                record(j, t, y, x, hyb.mode, hyb.target)
                last_rec[j] = t
            if k == steps:
                break
            steps_done[alive] = k + 1
            dt = min(T, te - t)
            if redrawn:  # a sensing instant: each agent broadcasts (every T_radio)
                # messages: each run's links are contiguous in the key order (receiver first)
                m_links = links.keys.size
                bounds = np.searchsorted(links.keys, np.arange(K + 1) * n * N)
                lost = np.zeros(m_links, dtype=bool)
                lag = np.zeros(m_links, dtype=np.int64)
                for j in range(K):
                    a, b = int(bounds[j]), int(bounds[j + 1])
                    mj = b - a
                    if loss[j] > 0:
                        lost[a:b] = rngs[j].random(mj) < loss[j]
                    if hi[j] > 0:
                        d = (rngs[j].uniform(lo[j], hi[j], mj) if hi[j] > lo[j]
                             else np.full(mj, lo[j]))  # fmt: skip
                        lag[a:b] = np.ceil(d / T_radio - 1e-9).astype(np.int64)
                    if alive[j]:
                        sent[j] += mj
                        lost_total[j] += int(lost[a:b].sum())
                if history:
                    links.held[:] = x[links.send]
                    links.stamp[:] = -1
                    history = False
                links.exchange(k // per, x, lost, lag)
            if use_links:
                lg = link_graph(N, links.recv, links.stamp > NONE, own_held=sampled)
                seen: Array | None = np.concatenate(
                    [np.zeros((N, 5)), links.held] + ([x] if sampled else []))
            else:
                lg, seen = hyb.graph, None
            live_rows = alive[run]
            y_start = y.copy()
            if held_law:
                # command (16) + avoidance at the sample (measured state), saturated
                if shell is not None:
                    sel = model.guards(ym, hyb)
                    switch_events(sel.mode, hyb.mode, live_rows, np.full(K, t))
                    hyb = hyb.with_selection(np.where(live_rows, sel.mode, hyb.mode),
                                             np.where(live_rows, sel.target, hyb.target))  # fmt: skip
                u = model.accel(t, ym, hyb)
                if saturating:
                    saturate(u, amax)
                cmd = np.roll(cmd, 1, axis=0)
                cmd[0] = u  # cmd[j] = u_{k-j}
                # the engine over the period: u_{k-q-1} on [0, r), u_{k-q} on [r, dt)
                ts = np.full(K, t)
                for a_seg, span in ((cmd[q + 1], min(r, dt)), (cmd[q], dt - min(r, dt))):
                    if span <= 0:
                        continue
                    stage = Hybrid(hyb.mode, hyb.target, lg, accel_hold=a_seg, seen=seen)
                    m_sub = 1 if exact_span else max(int(math.ceil(span / h - 1e-9)), 1)
                    hstep = np.where(alive, span / m_sub, 0.0)
                    for _ in range(m_sub):
                        y = rk4_step(model.stage_rhs, ts, y, hstep, stages=(stage,) * 4, rows=run)
                        ts = ts + hstep
            else:
                y, hyb = _continuous_span(model, y, ym, off if noisy else None, hyb, lg, seen,
                                          amax if saturating else None, t, dt, alive, tol,
                                          switch_events, record, hist, redrawn)  # fmt: skip
            if radius_graph:
                ok = alive & _bounded(y, K)
                if ok.all():
                    e_new = model.graph_edges(y[:, 0:2])
                else:  # a diverging run keeps its links (it stops at the next sample)
                    pg = np.where(ok[run][:, None], y[:, 0:2], 0.0)
                    e_new = model.graph_edges(pg)
                    e_new = np.concatenate([e_new[ok[run[e_new[:, 0]]]],
                                            edges[~ok[run[edges[:, 0]]]]])  # fmt: skip
                    e_new = np.unique(e_new, axis=0) if len(e_new) else e_new
                if not np.array_equal(e_new, edges):
                    old = {(int(i), int(j)) for i, j in edges}
                    new = {(int(i), int(j)) for i, j in e_new}
                    for i, j in sorted(new - old):
                        if alive[i // n]:
                            events[i // n].append(Event(t + dt, i % n, 0, 1, "graph", j % n))
                    for i, j in sorted(old - new):
                        if alive[i // n]:
                            events[i // n].append(Event(t + dt, i % n, 1, 0, "graph", j % n))
                    for j in {i // n for i, _ in new ^ old}:
                        l2_cache.pop(j, None)
                    edges = e_new
                    links.set_edges(edges)
                    hyb = model.regraph(hyb, edges)
    wall = (time.perf_counter() - wall0) / K
    out = []
    for j, c in enumerate(cfgs):
        info = RunInfo(status=RunStatus(status[j]), message=message[j], t_end=te, max_step=T,
                       requested_step=h, steps=int(steps_done[j]),
                       event_location="sampled" if held_law or shell is None else "exact")  # fmt: skip
        out.append(_trace(c, recs[j], events[j], wall, info, {
            "section": deps[j].to_dict(), "period": T, "radio_period": T_radio,
            "messages_sent": int(sent[j]),
            "messages_lost": int(lost_total[j]),
            "engine": "hyswarm.model.ClosedLoop + hyswarm.solver.rk4_step",
            "batch": K}))  # fmt: skip
    return out


SIDE_ULPS = 16
"""Round-off (in ulps of the time) within which a delayed stage time is at a history step's
boundary (:meth:`_History.command`)."""


class _History:
    r"""The delayed command of continuous control: :math:`a(t) = u(t - \tau)`.

    ``u(s)`` is law (16) with the avoidance of the mode held at ``s``, saturated, at the
    (measured) state at ``s``, read from the dense output of the steps already taken: each
    step is stored with its ends and derivatives and evaluated by the one interpolant,
    :func:`hyswarm.solver.hermite` (its error :math:`O(h^4)`, RK4's).  Before ``t = 0`` the
    command is zero.  Every step ends at the next *breakpoint* of its run, where
    :math:`u(t - \tau)` jumps (the first command at :math:`\tau`, a mode switch or a new
    noise sample at :math:`t_b` gives :math:`t_b + \tau`) or first bends
    (:math:`t_b + 2\tau`), and is at most :math:`\tau` long, so every stage time minus
    :math:`\tau` lies in the history.  ``left``: the limit from the left at a breakpoint (the
    end of a step), else from the right (its start).
    """

    def __init__(self, model: ClosedLoop, tau: float, amax: Array | None) -> None:
        self.model = model
        self.tau = tau
        self.amax = amax
        K = model.K
        self.recs: list[tuple[Array, Array, Array, Array, Array, Array, Any, Any, Graph]] = []
        self.first = 0  # index of recs[0] (older records are dropped)
        self.bps: list[list[float]] = [[tau, 2.0 * tau] for _ in range(K)]
        # per run: start, end and record index of each step in the history, in time order
        self.starts: list[list[float]] = [[] for _ in range(K)]
        self.ends: list[list[float]] = [[] for _ in range(K)]
        self.index: list[list[int]] = [[] for _ in range(K)]

    def add(self, ts: Array, hs: Array, z0: Array, d0: Array, z1: Array, d1: Array,
            hyb: Hybrid) -> None:  # fmt: skip
        idx = self.first + len(self.recs)
        self.recs.append((ts.copy(), hs.copy(), z0, d0, z1, d1, hyb.mode, hyb.target, hyb.graph))
        for j in np.flatnonzero(hs > 0).tolist():
            self.starts[j].append(float(ts[j]))
            self.ends[j].append(float(ts[j] + hs[j]))
            self.index[j].append(idx)

    def breakpoint(self, j: int, tb: float) -> None:
        """The command of run ``j`` jumps at ``tb``: the applied one at ``tb + tau``."""
        self.bps[j] += [tb + self.tau, tb + 2.0 * self.tau]

    def step_bound(self, ts: Array, act: NDArray[np.bool_]) -> Array:
        """Per active run the largest step from ``ts``: to its next breakpoint, at most ``tau``.

        A breakpoint within round-off of ``ts`` (:data:`SIDE_ULPS` ulps: e.g. a jump at
        ``t_b + tau`` that is a period's end up to the rounding of the sum) is passed, not
        stepped to (a step of 1e-17 s would read both sides of the jump by round-off).
        """
        out = np.full(ts.shape, self.tau)
        eps = SIDE_ULPS * np.finfo(float).eps
        for j in np.flatnonzero(act).tolist():
            tj = float(ts[j])
            edge = tj + eps * max(abs(tj), self.tau)
            b = self.bps[j] = [x for x in self.bps[j] if x > edge]
            if b:
                out[j] = min(self.tau, min(b) - tj)
        return out

    def prune(self, t: float) -> None:
        """Forget the steps that end before ``t - tau`` (never read again)."""
        keep = t - self.tau
        drop = 0
        while drop < len(self.recs) - 1:
            ts, hs = self.recs[drop][0], self.recs[drop][1]
            if not np.all(ts + hs < keep):
                break
            drop += 1
        if drop:
            del self.recs[:drop]
            self.first += drop
            for j in range(len(self.index)):
                cut = bisect_left(self.index[j], self.first)
                del self.starts[j][:cut], self.ends[j][:cut], self.index[j][:cut]

    def command(self, s: Array, *, left: bool) -> Array:
        """``u(s)`` of every agent (runs at their own times ``s`` (K,)), saturated."""
        model = self.model
        K, n, N = model.K, model.n, model.N
        Z: Array | None = None
        mode = np.zeros(N, dtype=np.int8)
        target = np.full(N, -1, dtype=np.int64)
        graph = None
        past = np.zeros(K, dtype=bool)
        for j in range(K):
            sj = float(s[j])
            if sj < 0.0 or (left and sj <= 0.0):
                continue  # the vehicle rests before the first command
            starts = self.starts[j]
            if not starts:  # a stopped run (its history dropped): its rows do not move
                continue
            # the step holding s: the last starting before s (left limit) or at/before it.
            # A stage time at a step's end is t + h - tau, a breakpoint t_b + tau minus tau:
            # equal to t_b up to the round-off of times of this size (SIDE_ULPS ulps), and
            # which side of a jump it reads must not depend on that round-off
            tol = SIDE_ULPS * np.finfo(float).eps * max(abs(sj), self.tau)
            i = (bisect_left(starts, sj - tol) if left else bisect_right(starts, sj + tol)) - 1
            i = min(max(i, 0), len(starts) - 1)  # round-off just outside the history
            ts, hs, z0, d0, z1, d1, md, tg, gr = self.recs[self.index[j][i] - self.first]
            rows = slice(j * n, (j + 1) * n)
            frac = min(max((sj - float(ts[j])) / float(hs[j]), 0.0), 1.0)
            zz = hermite(z0[rows], d0[rows], z1[rows], d1[rows], float(hs[j]), frac)
            if Z is None:
                Z = np.zeros((N, z0.shape[1]))
            Z[rows] = zz
            mode[rows], target[rows] = md[rows], tg[rows]
            graph = gr
            past[j] = True
        if Z is None or graph is None:
            return np.zeros((N, 2))
        u = model.accel(s, Z, Hybrid(mode, target, graph, accel_max=self.amax))
        u[~past[model.run_of]] = 0.0
        return u


def _continuous_span(
    model: ClosedLoop, y: Array, ym: Array, off: Array | None, hyb: Hybrid, graph: Graph,
    seen: Array | None, amax: Array | None, t: float, dt: float, alive: NDArray[np.bool_],
    tol: float, switch_events: Any, record: Any, hist: _History | None = None,
    redrawn: bool = True,
) -> tuple[Array, Hybrid]:
    r"""One period of continuous control: the law (16) runs in the engine on the measured
    state, saturated inside the right-hand side, and every shell switch is located.

    The engine integrates the *measured* state :math:`z = y + o_k` (``off`` = the position
    noise :math:`o_k`, redrawn every ``sensing_period``; :math:`\dot z = \dot y`), so
    the guards the agents see are those of :math:`z` and
    :func:`hyswarm.events.locate_exact` (Illinois on the step's Hermite dense output, then on
    re-integrations, to ``sim.event_tol``) times each switch on it, as the idealised engine
    does; the run switches there and integrates the rest of the period.  Returns the true
    state at ``t + dt`` (positions :math:`z - o_k`) and the hybrid state.
    """
    K, n = model.K, model.n
    run = model.run_of
    shell = model.shell
    z = ym if off is not None else y
    jumped = off is not None and redrawn  # the measurement jumped at the sample
    if hist is not None and jumped and t > 0:
        for j in np.flatnonzero(alive).tolist():
            hist.breakpoint(j, t)
    if shell is not None and jumped:
        sel = model.guards(z, hyb)
        live = alive[run]
        switch_events(sel.mode, hyb.mode, live, np.full(K, t))
        if hist is not None:
            for j in np.unique(run[(sel.mode != hyb.mode) & live]).tolist():
                hist.breakpoint(j, t)
        hyb = hyb.with_selection(np.where(live, sel.mode, hyb.mode),
                                 np.where(live, sel.target, hyb.target))  # fmt: skip
    stage = Hybrid(hyb.mode, hyb.target, graph, seen=seen,
                   accel_max=amax if hist is None else None)  # fmt: skip
    ts = np.full(K, t)
    t1 = t + dt
    located = np.zeros(K, dtype=np.int64)
    rhs = model.stage_rhs
    tau = 0.0 if hist is None else hist.tau

    def held(a: Array) -> Hybrid:  # the stage with the delayed command applied
        return replace(stage, accel_hold=a)

    def delayed_step(t0: Array, y0: Array, h0: Array, k0: Array, st1: Hybrid) -> tuple[Array, Hybrid]:
        """One RK4 step with the delayed command at the stage times (from the history)."""
        assert hist is not None
        st2 = held(hist.command(t0 + 0.5 * h0 - tau, left=False))
        st4 = held(hist.command(t0 + h0 - tau, left=True))
        return rk4_step(rhs, t0, y0, h0, k1=k0, stages=(st1, st2, st2, st4), rows=run), st4

    while True:
        to_end = np.where(alive & (ts < t1), t1 - ts, 0.0)
        act = to_end > 0
        if not act.any():
            break
        if hist is None:
            hs = to_end
            st1 = stage
            k1 = rhs(ts, z, stage)
            z1 = rk4_step(rhs, ts, z, hs, k1=k1, stages=(stage,) * 4, rows=run)
            st_end = stage
        else:
            hs = np.where(act, np.minimum(to_end, hist.step_bound(ts, act)), 0.0)
            st1 = held(hist.command(ts - tau, left=False))
            k1 = rhs(ts, z, st1)
            z1, st_end = delayed_step(ts, z, hs, k1, st1)
        used = hs
        mode0 = stage
        if shell is not None:
            ok = act & _bounded(z1, K)
            sel = model.guards(z1, stage)
            diff = (sel.mode != stage.mode) & ok[run]
            changed = np.flatnonzero(diff & (located[run] < LOCATE_MAX))
            if changed.size:
                if hist is None:
                    s_ev, z_ev = locate_exact(model, stage, ts, z, hs, k1, z1, changed, tol)
                else:  # re-integrations with the delayed command at their own stage times
                    def again(t0: Array, y0: Array, h0: Array, _h: Hybrid, k0: Array = k1,
                              s1: Hybrid = st1) -> Array:  # fmt: skip
                        return delayed_step(t0, y0, h0, k0, s1)[0]

                    s_ev, z_ev = locate_exact(model, st_end, ts, z, hs, k1, z1, changed, tol,
                                              step=again)  # fmt: skip
                moved = s_ev < hs
                if moved.any():
                    z1, used = z_ev, np.where(moved, s_ev, hs)
                    sel = model.guards(z1, stage)
                located[np.unique(run[changed])] += 1
            te_ev = ts + used
            switch_events(sel.mode, stage.mode, ok[run], te_ev)
            now = (sel.mode != stage.mode) & ok[run]
            if hist is not None:
                for j in np.unique(run[now]).tolist():
                    hist.breakpoint(j, float(te_ev[j]))
            mid = ok & (te_ev < t1) & now.reshape(K, n).any(axis=1)
            stage = stage.with_selection(np.where(ok[run], sel.mode, stage.mode),
                                         np.where(ok[run], sel.target, stage.target))  # fmt: skip
            if mid.any():  # a sample at each located switch inside the period
                yt = z1.copy()
                if off is not None:
                    yt[:, 0:2] -= off
                xt = model.estimates(z1)
                for j in np.flatnonzero(mid).tolist():
                    record(j, float(te_ev[j]), yt, xt, stage.mode, stage.target)
        if hist is not None:  # the step into the history: its ends and derivatives
            if np.any(used < hs):
                st_end = held(hist.command(ts + used - tau, left=True))
            d1 = rhs(ts + used, z1, st_end)
            hist.add(ts, np.where(act, used, 0.0), z, k1, z1, d1, mode0)
        z = z1
        ts = np.where(act & (used >= to_end), t1, ts + used)
    if hist is not None:
        hist.prune(t1)
    hyb = hyb.with_selection(stage.mode, stage.target)
    if off is not None:
        z = z.copy()
        z[:, 0:2] -= off
    return z, hyb


def _f_star(config: Any, t: float) -> Array:
    return np.asarray(config.reference.f_star(t), dtype=float)


def _trace(config: Any, r: dict[str, list[Any]], events: list[Event], wall: float,
           run: RunInfo, meta: dict[str, Any]) -> Trace:  # fmt: skip
    t = np.array(r["t"], dtype=float)
    p = np.array(r["p"], dtype=float)
    v = np.array(r["v"], dtype=float)
    x = np.array(r["x"], dtype=float)
    fs = np.asarray(config.reference.f_star(t))
    G = config.gains.Gamma
    with np.errstate(all="ignore"):
        f = moments.swarm_moments(p)
        xi, V, U, psi = controller.psi_terms(v, x, f, fs, G, config.gains.nu,
                                             controller.gains_weight(config.gains))
        err = np.linalg.norm(x - f[:, None, :], axis=2)
    meta["estimate_error"] = {"t": t.tolist(), "max": err.max(axis=1).tolist(),
                              "mean": err.mean(axis=1).tolist()}  # fmt: skip
    events.sort(key=lambda e: e.t)
    return Trace(t=t, p=p, v=v, x=x, f=f, f_star=fs, mode=np.array(r["mode"], dtype=np.int8),
                 target=np.array(r["target"], dtype=np.int64), xi=xi, V=V, U=U, psi=psi,
                 min_distance=np.array(r["min_distance"]), clearance=np.array(r["clearance"]),
                 lambda2=np.array(r["lambda2"]), events=tuple(events), config_name=config.name,
                 wall_s=wall, run=run, deployment=meta)  # fmt: skip
