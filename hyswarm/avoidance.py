r"""Obstacle avoidance (section 6): detection shell, gyroscopic and braking forces.

Forms chosen (the cited papers [10], [11] are not available; see MODEL.md):

* **Detection shell** of agent ``i``: the open sector of radius :math:`r_s` and
  half-angle :math:`\alpha_s` about the velocity :math:`\dot p_i`.  A point
  ``q`` at distance ``d`` with signed approach angle :math:`\beta` (the angle
  from :math:`\dot p_i` to ``q - p_i``, counter-clockwise positive) is in the
  shell iff ``d < r_s`` and :math:`|\beta| < \alpha_s`.  The continuous guard of
  a candidate is :math:`g = \max(d - r_s,\; r_s(|\beta| - \alpha_s))` (``< 0``
  inside); the shell guard of the agent is the minimum over candidates.
* **Candidates**: for each obstacle the nearest point of its boundary (circles
  and convex polygons, vectorised over agents); with
  ``agents_as_obstacles`` every other agent's position, found with a
  ``scipy.spatial.cKDTree`` ball query of radius ``r_s`` (never all pairs).
  An agent reacts to the *nearest* candidate inside its shell only.
* **Turning side** from the approach angle of that candidate: obstacle on the
  left (:math:`\beta > 0`) -> turn right (mode TRB); on the right
  (:math:`\beta < 0`) -> turn left (TLB).  **Head-on** (:math:`\beta = 0`
  exactly): TLB, a deterministic choice.
* **Standing agent** (:math:`\dot p_i = 0`): the shell has no direction, so no
  point is in it; the agent is in mode N and feels no avoidance force (the
  forces below vanish with the velocity anyway).
* **Forces** (20): :math:`F_G = S\dot p`, :math:`S = \sigma (k_g/d) J`,
  :math:`J = [[0, -1], [1, 0]]`, :math:`\sigma = +1` in TLB (``J v`` is ``v``
  turned left) and ``-1`` in TRB; :math:`F_B = -D\dot p`, :math:`D = (k_b/d) I`,
  symmetric positive definite and unbounded as :math:`d \to 0`.  ``S`` is
  skew-symmetric, so :math:`\dot p^T S \dot p = 0`: it does no work.
* Inside an obstacle (a collision, reported by the trace checks) the distance
  used by ``S`` and ``D`` is floored at :data:`MIN_DISTANCE` so that the state
  stays finite long enough for the collision to be recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .hybrid import TLB, TRB, N

__all__ = [
    "J",
    "MIN_DISTANCE",
    "Candidates",
    "ObstacleSet",
    "Selection",
    "Shell",
    "approach_angle",
    "avoidance_acceleration",
    "brake_matrix",
    "candidates",
    "consistency",
    "gyro_matrix",
    "select",
    "target_distance",
    "shell_guard",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

J = np.array([[0.0, -1.0], [1.0, 0.0]])
"""Rotation by +90 degrees: ``J @ v`` is ``v`` turned left."""

MIN_DISTANCE = 1e-9
"""Floor on the distance used by S and D (only reached inside an obstacle or on contact)."""


class ObstacleSet:
    """Static obstacles as arrays, for vectorised nearest-point queries.

    Parameters
    ----------
    obstacles : sequence of :class:`hyswarm.config.Obstacle`
    """

    def __init__(self, obstacles: Any) -> None:
        self.obstacles = tuple(obstacles)
        self.k = len(self.obstacles)

    def nearest(self, p: ArrayLike, k: int) -> tuple[Array, Array]:
        """Nearest boundary point of obstacle ``k`` and signed distance (``< 0`` inside).

        ``p`` is ``(m, 2)``; returns ``q (m, 2)`` and ``d (m,)``.
        """
        p = np.asarray(p, dtype=float)
        ob = self.obstacles[k]
        if ob.kind == "circle":
            rel = p - ob.center
            dist = np.hypot(rel[:, 0], rel[:, 1])
            safe = np.where(dist > 0, dist, 1.0)
            u = np.where((dist > 0)[:, None], rel / safe[:, None], np.array([1.0, 0.0]))
            return ob.center + ob.radius * u, dist - ob.radius
        v = ob.vertices
        e = np.roll(v, -1, axis=0) - v  # (k, 2)
        rel = p[:, None, :] - v[None, :, :]  # (m, k, 2)
        t = np.clip(np.einsum("mki,ki->mk", rel, e) / np.einsum("ki,ki->k", e, e), 0.0, 1.0)
        proj = v[None] + t[..., None] * e[None]
        dd = np.linalg.norm(p[:, None, :] - proj, axis=-1)
        j = np.argmin(dd, axis=1)
        rows = np.arange(p.shape[0])
        q = proj[rows, j]
        d = dd[rows, j]
        cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
        inside = np.all(cross >= 0.0, axis=1)
        return q, np.where(inside, -d, d)

    def ray_entry(self, p: Array, u: Array, k: int) -> Array:
        """Distance along unit rays ``p + s u`` (``s >= 0``) to obstacle ``k`` (``inf`` if missed)."""
        ob = self.obstacles[k]
        if ob.kind == "circle":
            w = ob.center - p
            b = np.einsum("mi,mi->m", u, w)
            disc = b * b - (np.einsum("mi,mi->m", w, w) - ob.radius**2)
            sq = np.sqrt(np.maximum(disc, 0.0))
            s1, s2 = b - sq, b + sq
            out = np.where(s1 >= 0, s1, np.where(s2 >= 0, 0.0, np.inf))
            return np.where(disc >= 0, out, np.inf)
        v = ob.vertices
        e = np.roll(v, -1, axis=0) - v
        m_in = np.stack([-e[:, 1], e[:, 0]], axis=1)  # inward normals (CCW polygon)
        num = np.einsum("ki,mki->mk", m_in, p[:, None, :] - v[None])
        den = u @ m_in.T
        with np.errstate(divide="ignore", invalid="ignore"):
            s_k = -num / den
        lower = np.where(den > 0, s_k, -np.inf).max(axis=1)
        upper = np.where(den < 0, s_k, np.inf).min(axis=1)
        parallel_out = np.any((den == 0) & (num < 0), axis=1)
        lo = np.maximum(lower, 0.0)
        return np.where((lo <= upper) & ~parallel_out, lo, np.inf)

    def clearance(self, p: ArrayLike) -> Array:
        """Per-agent signed distance to the nearest obstacle, ``(m,)`` (``inf`` without obstacles)."""
        p = np.asarray(p, dtype=float)
        out = np.full(p.shape[0], np.inf)
        for k in range(self.k):
            out = np.minimum(out, self.nearest(p, k)[1])
        return out


def approach_angle(v: ArrayLike, r: ArrayLike) -> Array:
    r"""Signed angle from the velocity ``v`` to the vector ``r`` (to the obstacle point).

    :math:`\beta = \operatorname{atan2}(v \times r, v \cdot r) \in (-\pi, \pi]`,
    positive when the point is on the left of the velocity.
    """
    v = np.asarray(v, dtype=float)
    r = np.asarray(r, dtype=float)
    cross = v[..., 0] * r[..., 1] - v[..., 1] * r[..., 0]
    dot = np.einsum("...i,...i->...", v, r)
    from ._libm import atan2  # libm's, as the compiled guard's (hyswarm._libm)

    return np.asarray(atan2(cross, dot))


def shell_guard(d: ArrayLike, gap: ArrayLike, speed: ArrayLike, r_s: Any, alpha_s: Any) -> Array:
    r"""Continuous shell guard of a candidate: :math:`\max(d - r_s, r_s(\mathrm{gap} - \alpha_s))`.

    ``gap`` is the angular distance from the velocity to the target (``|beta|``
    for a point).  Negative iff the candidate is inside the open shell.  For a
    standing agent (``speed == 0``) the gap is taken as :math:`\pi` (no point
    is in the shell).
    """
    b = np.where(np.asarray(speed) > 0, np.asarray(gap), np.pi)
    return np.asarray(np.maximum(np.asarray(d) - r_s, r_s * (b - alpha_s)))


@dataclass(frozen=True)
class Candidates:
    """Candidate obstacle points of a set of agents (flat arrays over candidates).

    ``src`` agent index, ``target`` id (``j < n``: agent ``j``; ``n + k``:
    obstacle ``k``), ``d`` distance to the reacting point, ``beta`` its
    approach angle, ``gap`` the angular distance from the velocity to the
    target (``|beta|`` for a point), ``speed`` of the source agent.
    """

    src: IntArray
    target: IntArray
    d: Array
    beta: Array
    gap: Array
    speed: Array


@dataclass(frozen=True)
class Shell:
    """Detection-shell parameters with the automaton's hysteresis bands.

    A candidate (obstacle or agent) becomes an agent's target when it enters
    the nominal shell ``(r_s, alpha_s)``; the held target is released only when
    it leaves the enlarged shell ``(r_s (1 + band_r), alpha_s + band_alpha)``
    (so an avoiding agent leaves, or changes target, with hysteresis); another
    candidate takes over only when nearer by the factor ``1 - band_r``; the
    side changes only when the approach angle passes ``band_alpha`` beyond zero.  With both bands zero
    this is the automaton as printed, which can be Zeno (an agent sliding along
    the shell boundary switches infinitely often in finite time); the bands
    are the regularisation, chosen per scenario (``avoidance.hysteresis_r``,
    ``avoidance.hysteresis_deg``).
    """

    r_s: float
    alpha_s: float
    band_r: float = 0.0
    band_alpha: float = 0.0

    @classmethod
    def from_config(cls, av: Any) -> Shell:
        return cls(av.r_s, av.alpha_s, float(getattr(av, "hysteresis_r", 0.0)),
                   float(getattr(av, "hysteresis_alpha", 0.0)))  # fmt: skip

    @property
    def alpha_out(self) -> float:
        """Half-angle of the enlarged (leave) shell."""
        return self.alpha_s + self.band_alpha

    @property
    def r_out(self) -> float:
        """Search radius that covers both shells."""
        return self.r_s * (1.0 + self.band_r)


def _wrap(a: Array) -> Array:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi)


def _interval_gap(lo: Array, hi: Array) -> Array:
    """Angular distance from 0 to the arc ``[lo, hi]`` (``hi - lo < 2 pi``), 0 if it contains 0."""
    out = np.full(np.shape(lo), np.inf)
    for sh in (-2 * np.pi, 0.0, 2 * np.pi):
        a, b = lo + sh, hi + sh
        out = np.minimum(out, np.where(a > 0, a, np.where(b < 0, -b, 0.0)))
    return out


def _rotate(u: Array, ang: Array) -> Array:
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=1)


def _obstacle_candidates(
    obstacles: ObstacleSet, k: int, p: Array, v: Array, alpha: Array
) -> tuple[Array, Array, Array, Array]:
    """Reacting point of obstacle ``k`` for agents at ``p`` with velocity ``v`` and half-angles ``alpha``.

    The paper's agent reacts to the nearest obstacle point *inside* its shell.
    For a convex obstacle ``K`` and the sector's cone ``C`` the nearest point of
    ``K ∩ C`` is the nearest point of ``K`` when that lies in ``C``, and otherwise
    lies on one of the two bounding rays (a minimiser interior to ``C`` would be
    a local, hence the global, minimiser over ``K``).  Returns ``d`` (distance to
    that point; the global distance when the cone misses ``K``), ``beta`` (the
    approach angle of ``K``'s nearest point, which sets the turning side as in
    the paper: it moves continuously, unlike the side of the nearest in-cone
    point, which jumps between the two rays), ``gap`` (angular distance from the
    velocity to ``K`` as seen from the agent) and ``d_obj`` (signed distance to ``K``).
    """
    q, d_obj = obstacles.nearest(p, k)
    beta_star = approach_angle(v, q - p)
    ob = obstacles.obstacles[k]
    if ob.kind == "circle":
        w = ob.center - p
        dc = np.hypot(w[:, 0], w[:, 1])
        bc = approach_angle(v, w)
        from ._libm import asin  # libm's, as the compiled guard's (hyswarm._libm)

        half = asin(np.minimum(ob.radius / np.maximum(dc, 1e-300), 1.0))
        lo, hi = bc - half, bc + half
    else:
        vert = ob.vertices
        rel = vert[None, :, :] - p[:, None, :]  # (m, K, 2)
        psi = approach_angle(np.repeat(v[:, None, :], vert.shape[0], axis=1), rel)
        dl = _wrap(psi - beta_star[:, None])
        lo, hi = beta_star + dl.min(axis=1), beta_star + dl.max(axis=1)
    gap = _interval_gap(lo, hi)
    inside = d_obj <= 0
    gap = np.where(inside, 0.0, gap)
    d = d_obj.copy()
    beta = beta_star  # the side always follows the obstacle's nearest point (the paper's n_va)
    speed = np.hypot(v[:, 0], v[:, 1])
    off = (~inside) & (np.abs(beta_star) >= alpha) & (gap < alpha) & (speed > 0)
    if off.any():
        u = v[off] / speed[off, None]
        a = alpha[off]
        s_left = obstacles.ray_entry(p[off], _rotate(u, a), k)
        s_right = obstacles.ray_entry(p[off], _rotate(u, -a), k)
        d[off] = np.minimum(s_left, s_right)
        bad = ~np.isfinite(d[off])  # numerically grazing: fall back to the global point
        if bad.any():
            idx = np.flatnonzero(off)[bad]
            d[idx] = d_obj[idx]
    return d, beta, gap, d_obj


def candidates(
    p: Array,
    v: Array,
    *,
    radius: float,
    alpha: float,
    obstacles: ObstacleSet,
    agents_as_obstacles: bool,
    agents: IntArray | None = None,
    pairs: IntArray | None = None,
    tree: cKDTree | None = None,
    alpha_held: float | None = None,
    held_target: IntArray | None = None,
) -> Candidates:
    """Candidate reacting points of the given agents: one per obstacle, other agents within ``radius``.

    Parameters
    ----------
    p, v : (n, 2) positions and velocities of the whole swarm.
    radius : float
        Search radius for other agents (at least the shell radius; a larger
        radius gives a candidate list that stays valid while agents move).
    alpha : float
        Shell half-angle (for the in-cone distance to obstacles).
    alpha_held, held_target : optional
        Enlarged half-angle used for each agent's held target obstacle (hysteresis).
    agents : int array, optional
        Subset of agents to evaluate (default all).
    pairs : (m, 2) int array, optional
        Precomputed directed (src, target) agent pairs to use instead of a tree query.
    tree : cKDTree, optional
        Tree over ``p`` (built if needed).
    """
    n = p.shape[0]
    rad = radius
    idx = np.arange(n) if agents is None else np.asarray(agents, dtype=np.int64)
    srcs: list[IntArray] = []
    tgts: list[IntArray] = []
    ds: list[Array] = []
    bs: list[Array] = []
    gs: list[Array] = []
    for k in range(obstacles.k):
        al = np.full(idx.size, float(alpha))
        if held_target is not None and alpha_held is not None:
            al = np.where(held_target[idx] == n + k, alpha_held, al)
        d, beta, gap, _ = _obstacle_candidates(obstacles, k, p[idx], v[idx], al)
        srcs.append(idx)
        tgts.append(np.full(idx.size, n + k, dtype=np.int64))
        ds.append(d)
        bs.append(beta)
        gs.append(gap)
    if agents_as_obstacles:
        if pairs is None:
            tr = cKDTree(p) if tree is None else tree
            if agents is None:
                up = tr.query_pairs(rad, output_type="ndarray").astype(np.int64)
                pairs = np.concatenate([up, up[:, ::-1]]) if up.size else np.zeros((0, 2), np.int64)
            else:
                lists = tr.query_ball_point(p[idx], rad)
                lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
                flat = (
                    np.fromiter(
                        (j for x in lists for j in x), dtype=np.int64, count=int(lens.sum())
                    )
                    if lens.sum()
                    else np.zeros(0, np.int64)
                )
                src = np.repeat(idx, lens)
                keep = flat != src
                pairs = np.stack([src[keep], flat[keep]], axis=1)
        if pairs.size:
            r = p[pairs[:, 1]] - p[pairs[:, 0]]
            beta = approach_angle(v[pairs[:, 0]], r)
            srcs.append(pairs[:, 0])
            tgts.append(pairs[:, 1])
            ds.append(np.hypot(r[:, 0], r[:, 1]))
            bs.append(beta)
            gs.append(np.abs(beta))
    if not srcs:
        z = np.zeros(0)
        return Candidates(np.zeros(0, np.int64), np.zeros(0, np.int64), z, z, z, z)
    src = np.concatenate(srcs)
    vs = v[src]
    speed = np.hypot(vs[:, 0], vs[:, 1])
    return Candidates(
        src, np.concatenate(tgts), np.concatenate(ds), np.concatenate(bs), np.concatenate(gs), speed
    )


@dataclass(frozen=True)
class Selection:
    """Per-agent outcome of the shell test (arrays of length ``n``).

    ``mode`` N/TLB/TRB; ``target`` the id of the nearest in-shell candidate
    (``-1`` none); ``d`` and ``beta`` of that candidate (``nan`` none); ``G``
    the shell guard (min over candidates, ``inf`` without candidates).
    """

    mode: NDArray[np.int8]
    target: IntArray
    d: Array
    beta: Array
    G: Array


def select(
    c: Candidates,
    n: int,
    shell: Shell,
    held: NDArray[np.int8] | None = None,
    held_target: IntArray | None = None,
) -> Selection:
    """Mode choice: the nearest in-shell candidate of each agent and its turning side.

    ``held`` are the current modes and ``held_target`` their targets (default:
    all N).  Hysteresis (:class:`Shell`) is per target: the held target stays
    selectable until it leaves the enlarged shell; any other candidate must
    enter the nominal shell, and replaces the held target only when nearer by
    the factor ``1 - band_r``; the side changes only past the side band.
    """
    z = np.zeros(n, dtype=np.int8)
    hm = z if held is None else held
    if held_target is None:
        is_held = np.zeros(c.src.size, dtype=bool)
    else:
        is_held = (hm[c.src] != N) & (c.target == held_target[c.src])
    r_eff = np.where(is_held, shell.r_out, shell.r_s)
    a_eff = np.where(is_held, shell.alpha_s + shell.band_alpha, shell.alpha_s)
    g = shell_guard(c.d, c.gap, c.speed, r_eff, a_eff)
    G = np.full(n, np.inf)
    np.minimum.at(G, c.src, g)
    mode = np.full(n, N, dtype=np.int8)
    target = np.full(n, -1, dtype=np.int64)
    d = np.full(n, np.nan)
    beta = np.full(n, np.nan)
    ins = np.flatnonzero(g < 0)
    if ins.size:
        rank = c.d[ins]
        if shell.band_r > 0:
            rank = np.where(is_held[ins], rank * (1.0 - min(shell.band_r, 0.99)), rank)
        # nearest first; an exact tie goes to the lower target id, whatever the candidates'
        # order (event location and the step-end guard list them differently)
        order = ins[np.lexsort((c.target[ins], rank, c.src[ins]))]
        first = np.ones(order.size, dtype=bool)
        first[1:] = c.src[order[1:]] != c.src[order[:-1]]
        pick = order[first]
        a = c.src[pick]
        target[a] = c.target[pick]
        d[a] = c.d[pick]
        beta[a] = c.beta[pick]
        b = c.beta[pick]
        ha = hm[a]
        band = shell.band_alpha
        right = np.where(ha == TLB, b > band, np.where(ha == TRB, b > -band, b > 0))
        mode[a] = np.where(right, TRB, TLB).astype(np.int8)
    return Selection(mode, target, d, beta, G)


def consistency(
    sel: Selection, held: NDArray[np.int8], shell: Shell
) -> tuple[NDArray[np.bool_], Array]:
    """Whether each agent's held mode still matches the state, and a continuous margin.

    ``sel`` must come from :func:`select` with the same ``held``.  The margin is
    positive while the held mode is valid and crosses zero at the switch:
    ``G`` for N; ``min(-G, band - beta)`` for TLB; ``min(-G, beta + band)`` for TRB.
    """
    ok = sel.mode == held
    b = np.nan_to_num(sel.beta, nan=0.0)
    band = shell.band_alpha
    negG = np.where(np.isfinite(sel.G), -sel.G, -1.0)
    margin = np.where(
        held == N,
        np.where(np.isfinite(sel.G), sel.G, 1.0),
        np.minimum(negG, np.where(held == TLB, band - b, b + band)),
    )
    return ok, margin


def gyro_matrix(d: ArrayLike, sigma: ArrayLike, k_gyro: float) -> Array:
    r"""Gyroscopic matrix :math:`S = \sigma (k_g/d) J`, skew-symmetric, ``(..., 2, 2)``."""
    c = (
        np.asarray(sigma, dtype=float)
        * k_gyro
        / np.maximum(np.asarray(d, dtype=float), MIN_DISTANCE)
    )
    return np.asarray(c[..., None, None] * J)


def brake_matrix(d: ArrayLike, k_brake: float) -> Array:
    r"""Braking matrix :math:`D = (k_b/d) I`, symmetric positive definite, ``(..., 2, 2)``."""
    c = k_brake / np.maximum(np.asarray(d, dtype=float), MIN_DISTANCE)
    return np.asarray(c[..., None, None] * np.eye(2))


def target_distance(
    p: Array, target: IntArray, obstacles: ObstacleSet, active: IntArray | None = None
) -> Array:
    """Distance from each active agent to its held target at positions ``p``.

    ``active`` are the agents with ``target >= 0`` (computed if not given);
    returns ``(len(active),)``.
    """
    n = p.shape[0]
    act = np.flatnonzero(target >= 0) if active is None else active
    tg = target[act]
    d = np.empty(act.size)
    ag = tg < n
    if ag.any():
        r = p[tg[ag]] - p[act[ag]]
        d[ag] = np.hypot(r[:, 0], r[:, 1])
    for k in range(obstacles.k):
        m = tg == n + k
        if m.any():
            d[m] = obstacles.nearest(p[act[m]], k)[1]
    return d


def avoidance_acceleration(
    p: Array,
    v: Array,
    mode: NDArray[np.int8],
    target: IntArray,
    obstacles: ObstacleSet,
    *,
    k_gyro: float,
    k_brake: float,
    active: IntArray | None = None,
) -> Array:
    r"""Avoidance acceleration of (21): :math:`(S - D)\dot p` for agents in TLB/TRB, else 0.

    The target (obstacle or agent) is the one selected for the mode; its
    distance is re-evaluated at ``p`` (so the force is smooth within a step).
    """
    out = np.zeros_like(v)
    act = np.flatnonzero(target >= 0) if active is None else active
    if act.size == 0:
        return out
    d = np.maximum(target_distance(p, target, obstacles, act), MIN_DISTANCE)
    sigma = np.where(mode[act] == TRB, -1.0, 1.0)
    va = v[act]
    Jv = np.stack([-va[:, 1], va[:, 0]], axis=1)
    out[act] = (sigma * k_gyro / d)[:, None] * Jv - (k_brake / d)[:, None] * va
    return out
