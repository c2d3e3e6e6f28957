r"""Hypothesis strategies for hyswarm objects, for the project's and users' own property tests.

Every strategy *builds* a valid object directly; none filters with ``assume``,
so no example is ever thrown away and shrinking stays meaningful:

* graphs are connected by construction — a random spanning tree (each node
  attaches to an earlier one) plus extra edges (:func:`connected_graphs`, kinds
  ``"erdos_renyi"``, ``"tree_plus"``) or, for random geometric graphs, a radius
  of the longest edge of the Euclidean minimum spanning tree plus a margin
  (``"geometric"``);
* symmetric positive-definite matrices are :math:`Q\,\mathrm{diag}(\lambda)\,Q^T` with
  :math:`\lambda \in [lo, hi]` and :math:`Q` orthogonal (:func:`spd_matrices`);
* damping gains :math:`B_i` (16) are a symmetric part with eigenvalues in
  ``[lo, hi]`` plus a skew part, so :math:`B_i + B_i^T \succ 0` (:func:`damping_gains`);
* initial positions sit on a jittered grid whose cell size and jitter guarantee
  the minimum separation and keep every agent outside the obstacles
  (:func:`initial_positions`, built on :func:`jittered_grid`);
* reference schedules are waypoint lists with strictly increasing times and
  ``a1, a2 >= 0`` (:func:`reference_schedules`);
* :func:`configs` returns whole :class:`hyswarm.config.Config` objects through
  :func:`hyswarm.config.config_from_dict`.

The plain constructors (:func:`tree_edges`, :func:`connecting_radius`,
:func:`jittered_grid`, :func:`spd_from_eigen`, :func:`orthogonal_from`) are
shared with :mod:`hyswarm.campaign`, so campaign trials are valid by the same
construction.

Profiles
--------
The test suite registers fixed Hypothesis profiles in ``tests/conftest.py`` and
selects one with the environment variable ``HYPOTHESIS_PROFILE``: ``ci`` (50
derandomised examples, what ``.ci/run`` uses), ``dev`` (20 examples, the local
default) and ``long`` (2000 examples)::

    HYPOTHESIS_PROFILE=long python -m pytest tests/test_testing.py
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError

__all__ = [
    "GRAPH_KINDS",
    "Graph",
    "canonical_edges",
    "configs",
    "connected_graphs",
    "connecting_radius",
    "damping_from",
    "damping_gains",
    "grid_side",
    "initial_positions",
    "jittered_grid",
    "orthogonal_from",
    "random_graph_edges",
    "reference_schedules",
    "spd_from_eigen",
    "spd_matrices",
    "tree_edges",
]

GRAPH_KINDS = ("erdos_renyi", "tree_plus", "geometric")

Array = NDArray[np.float64]


# ----------------------------------------------------------------------------- constructors


def tree_edges(parents: ArrayLike, labels: ArrayLike | None = None) -> NDArray[np.int64]:
    """Edges of the tree in which node ``k`` (``k = 1..n-1``) hangs from ``parents[k-1] < k``.

    ``labels`` (a permutation of ``0..n-1``) relabels the nodes, so that node 0
    is not always the root.  Returns ``(n-1, 2)`` int64 edges with ``i < j``, sorted.
    """
    par = np.asarray(parents, dtype=np.int64)
    n = par.size + 1
    child = np.arange(1, n, dtype=np.int64)
    if np.any(par < 0) or np.any(par >= child):
        raise ConfigError("parents", f"expected parents[k-1] in [0, k), got {par.tolist()}")
    lab = np.arange(n) if labels is None else np.asarray(labels, dtype=np.int64)
    if sorted(lab.tolist()) != list(range(n)):
        raise ConfigError("labels", f"expected a permutation of 0..{n - 1}, got {lab.tolist()}")
    return canonical_edges(np.stack([lab[par], lab[child]], axis=1))


def random_graph_edges(
    kind: str, n: int, rng: np.random.Generator, edge_probability: float | tuple[float, float]
) -> NDArray[np.int64]:
    """Edges of a random connected graph: ``"tree"`` or ``"erdos_renyi"`` (connected by construction).

    ``tree``: node ``k`` hangs from a uniform parent in ``[0, k)``, nodes relabelled by a
    random permutation.  ``erdos_renyi``: that tree plus each other pair with probability
    ``edge_probability`` (a ``(lo, hi)`` pair draws it uniformly first).  The draws from
    ``rng`` come in this order (campaign trials and scenario files share it): parents,
    permutation, probability (only for a pair), pairs.
    """
    parents = (rng.random(n - 1) * np.arange(1, n)).astype(np.int64)  # parent of k in [0, k)
    e = tree_edges(parents, rng.permutation(n))
    if kind == "tree":
        return e
    if kind != "erdos_renyi":
        raise ConfigError("topology", f"expected 'tree' or 'erdos_renyi', got {kind!r}")
    p = rng.uniform(*edge_probability) if isinstance(edge_probability, tuple) else edge_probability
    iu, ju = np.triu_indices(n, k=1)
    extra = np.stack([iu, ju], axis=1)[rng.random(iu.size) < p]
    return canonical_edges(np.concatenate([e, extra]))


def canonical_edges(e: ArrayLike) -> NDArray[np.int64]:
    """Edges ``(m, 2)`` with rows ``i < j``, duplicates removed, sorted lexicographically."""
    e = np.asarray(e, dtype=np.int64).reshape(-1, 2)
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0).reshape(-1, 2)


def connecting_radius(p: ArrayLike) -> float:
    """Longest edge of the Euclidean minimum spanning tree of ``p`` ``(n, 2)``.

    The radius graph of ``p`` is connected for every radius ``>=`` this value
    and disconnected for every smaller one.  Uses the condensed distance matrix
    (O(n^2) memory): meant for test and trial sizes (``n`` up to a few hundred).
    """
    from scipy.sparse.csgraph import minimum_spanning_tree
    from scipy.spatial.distance import pdist, squareform

    pos = np.asarray(p, dtype=float)
    if pos.shape[0] < 2:
        return 0.0
    mst = minimum_spanning_tree(squareform(pdist(pos)))
    return float(mst.data.max()) if mst.nnz else 0.0


def jittered_grid(
    n: int,
    *,
    box: tuple[float, float],
    min_separation: float,
    order: ArrayLike,
    jitter: ArrayLike,
    obstacles: Sequence[Any] = (),
) -> Array:
    r"""``n`` positions in ``box`` at least ``min_separation`` apart and outside ``obstacles``.

    The box ``[lo, hi]^2`` is cut into ``c x c`` square cells of side ``s`` with
    ``c = floor((hi - lo) / min_separation)`` (capped so that there are not
    vastly more cells than needed); an agent sits at a cell centre moved by
    ``jitter * j`` with ``|jitter| <= 1`` per coordinate and
    ``j = (s - min_separation) / 2``.  Two agents in different cells are
    separated along one axis by at least ``s - 2j = min_separation``: the
    separation holds by construction.  Cells whose jitter square meets an
    obstacle are not used.

    Parameters
    ----------
    order : array_like of int
        Preference order of the cells (e.g. a permutation of all cell indices);
        the first ``n`` admissible cells are used.
    jitter : array_like, shape (n, 2)
        Values in ``[-1, 1]``.

    Raises
    ------
    ConfigError
        ``min_separation``/``box`` when fewer than ``n`` cells are admissible.
    """
    lo, hi = float(box[0]), float(box[1])
    width = hi - lo
    if not width > 0:
        raise ConfigError("box", f"expected low < high, got {[lo, hi]}")
    cells = grid_side(n, width, min_separation)
    s = width / cells
    j = max(0.0, (s - min_separation) / 2.0 - 1e-9 * s)  # a hair inside, against round-off
    k = np.arange(cells * cells)
    centres = np.asarray(lo + s * (np.stack([k % cells, k // cells], axis=1) + 0.5), dtype=float)
    ok = _cells_clear(centres, j, obstacles)
    order = np.asarray(order, dtype=np.int64)
    order = order[(order >= 0) & (order < k.size)]
    chosen = order[ok[order]][:n]
    if chosen.size < n:
        raise ConfigError(
            "min_separation",
            f"only {chosen.size} grid cells of side {s:.4g} are free of obstacles in the box "
            f"[{lo}, {hi}]^2 (need {n}); enlarge the box or reduce min_separation={min_separation}",
        )
    jit = np.clip(np.asarray(jitter, dtype=float).reshape(n, 2), -1.0, 1.0)
    return centres[chosen] + j * jit


def grid_side(n: int, width: float, min_separation: float) -> int:
    """Cells per side of the :func:`jittered_grid` for ``n`` agents in a box of ``width``."""
    need = math.ceil(math.sqrt(n))
    if min_separation <= 0:
        return max(need, 1)
    most = int(math.floor(width / min_separation * (1 - 1e-12)))
    if most < need:
        raise ConfigError(
            "min_separation",
            f"{n} agents at least {min_separation} apart do not fit on a grid in a box of width "
            f"{width:g} (at most {most}x{most} cells); enlarge the box or reduce min_separation",
        )
    return min(most, 2 * need + 2)


def _cells_clear(centres: Array, j: float, obstacles: Sequence[Any]) -> NDArray[np.bool_]:
    """Cells whose jitter square ``centre + [-j, j]^2`` (plus a hair) misses every obstacle."""
    ok = np.ones(len(centres), dtype=bool)
    reach = j * math.sqrt(2.0) + 1e-9
    for ob in obstacles:
        if ob.kind == "circle":
            d = np.linalg.norm(centres - np.asarray(ob.center), axis=1)
            ok &= d > float(ob.radius) + reach
        else:  # convex polygon: distance from the centre to the polygon > reach
            ok &= _polygon_distance(centres, np.asarray(ob.vertices)) > reach
    return ok


def _polygon_distance(q: Array, v: Array) -> Array:
    """Distance from points ``q`` (m, 2) to the closed convex polygon ``v`` (k, 2), ccw."""
    a = v
    b = np.roll(v, -1, axis=0)
    ab = b - a
    rel = q[:, None, :] - a[None]
    t = np.clip(np.einsum("mkd,kd->mk", rel, ab) / np.einsum("kd,kd->k", ab, ab), 0.0, 1.0)
    d_edge = np.linalg.norm(rel - t[..., None] * ab, axis=-1).min(axis=1)
    cross = ab[:, 0] * rel[..., 1] - ab[:, 1] * rel[..., 0]
    inside = np.all(cross >= 0.0, axis=1)
    return np.where(inside, 0.0, d_edge)


def orthogonal_from(a: ArrayLike) -> Array:
    """An orthogonal matrix from any square matrix ``a`` (the Q factor of its QR, sign-fixed).

    A Gaussian ``a`` gives a Haar-distributed ``Q``; any ``a`` (even singular)
    gives an orthogonal one.
    """
    q, r = np.linalg.qr(np.asarray(a, dtype=float))
    sign = np.where(np.diag(r) < 0, -1.0, 1.0)
    return q * sign


def spd_from_eigen(eigenvalues: ArrayLike, q: ArrayLike | None = None) -> Array:
    """``Q diag(eigenvalues) Q^T``, exactly symmetrised; ``Q`` orthogonal (identity by default)."""
    lam = np.asarray(eigenvalues, dtype=float)
    Q = np.eye(lam.size) if q is None else np.asarray(q, dtype=float)
    m = (Q * lam) @ Q.T
    return (m + m.T) / 2.0


# ----------------------------------------------------------------------------- strategies


@dataclass(frozen=True)
class Graph:
    """A connected undirected graph: ``n`` nodes, edges ``(m, 2)`` with ``i < j``.

    ``positions`` (``(n, 2)``) and ``radius`` are set for geometric graphs.
    """

    n: int
    edges: NDArray[np.int64]
    kind: str
    positions: Array | None = None
    radius: float | None = None


def _bounds_check(lo: float, hi: float, name: str, *, positive: bool = True) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or (positive and lo <= 0):
        raise ConfigError(
            name,
            f"expected finite bounds {'0 < ' if positive else ''}lo <= hi, got lo={lo}, hi={hi}",
        )


@st.composite
def _tree(draw: Any, n: int) -> tuple[NDArray[np.int64], list[int]]:
    parents = [draw(st.integers(0, k - 1)) for k in range(1, n)]
    labels = draw(st.permutations(range(n)))
    return tree_edges(parents, labels), labels


@st.composite
def connected_graphs(
    draw: Any,
    *,
    min_n: int = 2,
    max_n: int = 12,
    kinds: Sequence[str] = GRAPH_KINDS,
    edge_probability: tuple[float, float] = (0.0, 0.6),
) -> Graph:
    """Connected undirected graphs with ``min_n <= n <= max_n`` nodes.

    ``"erdos_renyi"``: a random spanning tree plus each remaining pair with a
    drawn probability ``p``; ``"tree_plus"``: a tree plus a few drawn extra
    edges; ``"geometric"``: random points (jittered grid) with radius = the longest
    Euclidean-MST edge times ``1 + margin``, ``margin`` in ``[1e-6, 0.5]``.
    """
    if min_n < 1 or max_n < min_n:
        raise ConfigError(
            "min_n", f"expected 1 <= min_n <= max_n, got min_n={min_n}, max_n={max_n}"
        )
    bad = [k for k in kinds if k not in GRAPH_KINDS]
    if bad or not kinds:
        raise ConfigError("kinds", f"expected a non-empty subset of {GRAPH_KINDS}, got {kinds!r}")
    n = draw(st.integers(min_n, max_n))
    kind = draw(st.sampled_from(list(kinds)))
    if n == 1:
        return Graph(1, np.zeros((0, 2), dtype=np.int64), kind)
    if kind == "geometric":
        p = draw(initial_positions(n, box=(0.0, 10.0), min_separation=0.1))
        radius = connecting_radius(p) * (1.0 + draw(st.floats(1e-6, 0.5)))
        from .graphs import radius_edges

        return Graph(n, radius_edges(p, radius), kind, positions=p, radius=radius)
    tree, _ = draw(_tree(n))
    iu, ju = np.triu_indices(n, k=1)
    if kind == "erdos_renyi":
        prob = draw(st.floats(*edge_probability))
        coins = draw(hnp.arrays(np.float64, iu.size, elements=st.floats(0.0, 1.0)))
        extra = np.stack([iu, ju], axis=1)[coins < prob]
    else:
        picks = draw(st.lists(st.integers(0, iu.size - 1), max_size=min(n, 6)))
        extra = np.stack([iu, ju], axis=1)[np.asarray(picks, dtype=np.int64)]
    return Graph(n, canonical_edges(np.concatenate([tree, extra])), kind)


def spd_matrices(dim: int = 5, *, lo: float = 0.1, hi: float = 10.0) -> st.SearchStrategy[Array]:
    """Symmetric positive-definite ``dim x dim`` matrices with every eigenvalue in ``[lo, hi]``."""
    _bounds_check(lo, hi, "lo")
    if dim < 1:
        raise ConfigError("dim", f"expected dim >= 1, got {dim}")
    return _spd(dim, lo, hi)


@st.composite
def _spd(draw: Any, dim: int, lo: float, hi: float) -> Array:
    lam = draw(hnp.arrays(np.float64, dim, elements=st.floats(lo, hi)))
    a = draw(hnp.arrays(np.float64, (dim, dim), elements=st.floats(-1.0, 1.0)))
    return spd_from_eigen(lam, orthogonal_from(a))


def damping_gains(
    n: int, *, lo: float = 0.2, hi: float = 5.0, skew: float = 1.0
) -> st.SearchStrategy[Array]:
    r"""Per-agent damping gains ``B`` ``(n, 2, 2)`` of law (16) with :math:`B_i + B_i^T \succ 0`.

    ``B_i = S_i + c_i J`` with ``S_i`` symmetric, eigenvalues in
    ``[lo, hi]``, ``|c_i| <= skew`` and ``J = [[0, -1], [1, 0]]``, so the
    eigenvalues of :math:`B_i + B_i^T = 2 S_i` lie in ``[2 lo, 2 hi]`` (the
    condition under (19)).
    """
    _bounds_check(lo, hi, "lo")
    if n < 1 or skew < 0:
        raise ConfigError("n", f"expected n >= 1 and skew >= 0, got n={n}, skew={skew}")
    return _damping(n, lo, hi, skew)


@st.composite
def _damping(draw: Any, n: int, lo: float, hi: float, skew: float) -> Array:
    lam = draw(hnp.arrays(np.float64, (n, 2), elements=st.floats(lo, hi)))
    ang = draw(hnp.arrays(np.float64, n, elements=st.floats(-math.pi, math.pi)))
    c = draw(hnp.arrays(np.float64, n, elements=st.floats(-skew, skew))) if skew > 0 else 0.0
    return damping_from(lam, ang, c)


def damping_from(eig: ArrayLike, angle: ArrayLike, skew: ArrayLike = 0.0) -> Array:
    """``B_i = R(angle_i) diag(eig_i) R(angle_i)^T + skew_i J`` for ``eig`` ``(n, 2)``."""
    lam = np.asarray(eig, dtype=float)
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    S = np.einsum("nij,nj,nkj->nik", R, lam, R)
    S = (S + np.swapaxes(S, -1, -2)) / 2.0
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    return S + np.asarray(skew, dtype=float).reshape(-1, 1, 1) * J


@st.composite
def initial_positions(
    draw: Any,
    n: int,
    *,
    box: tuple[float, float] = (-5.0, 5.0),
    min_separation: float = 0.5,
    obstacles: Sequence[Any] = (),
) -> Array:
    """Positions ``(n, 2)`` in ``box^2``, pairwise ``>= min_separation``, outside ``obstacles``.

    Built on :func:`jittered_grid` (no rejection); ``obstacles`` are
    :class:`hyswarm.config.Obstacle` objects.
    """
    width = float(box[1]) - float(box[0])
    cells = grid_side(n, width, min_separation) ** 2
    order = draw(st.permutations(range(cells)))
    jitter = draw(hnp.arrays(np.float64, (n, 2), elements=st.floats(-1.0, 1.0)))
    return jittered_grid(
        n,
        box=box,
        min_separation=min_separation,
        order=order,
        jitter=jitter,
        obstacles=obstacles,
    )


@st.composite
def reference_schedules(
    draw: Any,
    *,
    max_waypoints: int = 4,
    t_max: float = 20.0,
    mu_box: tuple[float, float] = (-10.0, 10.0),
    a_range: tuple[float, float] = (0.0, 5.0),
) -> list[dict[str, Any]]:
    """Waypoint lists (the TOML form of ``[reference] waypoints``) with increasing times.

    Times are cumulative sums of positive gaps (at least ``1e-3 * t_max`` each),
    ``a1, a2`` in ``a_range`` (``>= 0``), ``theta`` in ``(-pi/2, pi/2]``.
    """
    _bounds_check(a_range[0], a_range[1], "a_range", positive=False)
    if a_range[0] < 0:
        raise ConfigError("a_range", f"expected a1, a2 >= 0, got a_range={a_range}")
    k = draw(st.integers(1, max_waypoints))
    gap_min = 1e-3 * t_max
    gaps = draw(st.lists(st.floats(gap_min, t_max / k), min_size=k - 1, max_size=k - 1))
    t0 = draw(st.floats(0.0, t_max / k))
    times = np.concatenate([[t0], t0 + np.cumsum(gaps)]) if gaps else np.array([t0])
    out = []
    coord = st.floats(*mu_box)
    for t in times:
        out.append(
            {
                "t": float(t),
                "mu": [draw(coord), draw(coord)],
                "a1": draw(st.floats(*a_range)),
                "a2": draw(st.floats(*a_range)),
                "theta": draw(st.floats(-math.pi / 2, math.pi / 2)),
            }
        )
    return out


@st.composite
def configs(
    draw: Any,
    *,
    min_n: int = 3,
    max_n: int = 8,
    t_end: float = 1.0,
    max_step: float = 0.01,
    B: tuple[float, float] = (0.5, 3.0),
    Gamma: tuple[float, float] = (0.2, 2.0),
    Delta: tuple[float, float] = (0.0, 1.0),
    estimators: Sequence[str] = ("pi",),
    obstacles: bool = False,
) -> Any:
    """Whole scenarios: a :class:`hyswarm.config.Config` built with ``config_from_dict``.

    Explicit connected edge sets (:func:`connected_graphs`), per-agent ``B``,
    SPD ``Gamma`` and ``Delta = d I``, explicit initial positions (jittered grid,
    outside the obstacle when ``obstacles``), a drawn reference schedule.
    """
    from .config import Obstacle, config_from_dict

    graph = draw(connected_graphs(min_n=min_n, max_n=max_n, kinds=("erdos_renyi", "tree_plus")))
    n = graph.n
    obst: list[dict[str, Any]] = []
    obs_objs: tuple[Any, ...] = ()
    if obstacles:
        c = [draw(st.floats(-3.0, 3.0)), draw(st.floats(-3.0, 3.0))]
        r = draw(st.floats(0.3, 1.5))
        obst = [{"kind": "circle", "center": c, "radius": r}]
        obs_objs = (Obstacle("circle", center=np.array(c), radius=r),)
    p0 = draw(initial_positions(n, box=(-6.0, 6.0), min_separation=0.4, obstacles=obs_objs))
    gains_B = draw(damping_gains(n, lo=B[0], hi=B[1], skew=0.5))
    gam = draw(spd_matrices(5, lo=Gamma[0], hi=Gamma[1]))
    data: dict[str, Any] = {
        "name": "hypothesis",
        "swarm": {
            "n": n,
            "initial": {"kind": "explicit", "positions": p0.tolist(), "min_separation": 0.4},
        },
        "network": (
            {"topology": "explicit", "edges": graph.edges.tolist()}
            if len(graph.edges)
            else {"topology": "complete"}
        ),
        "estimator": {"kind": draw(st.sampled_from(list(estimators)))},
        "gains": {
            "B": gains_B.tolist(),
            "Delta": draw(st.floats(*Delta)),
            "Gamma": gam.tolist(),
            "nu": draw(st.floats(0.1, 2.0)),
        },
        "reference": {"waypoints": draw(reference_schedules(t_max=t_end))},
        "sim": {"t_end": t_end, "max_step": max_step},
    }
    if obstacles:
        data["avoidance"] = {"r_s": 1.5, "alpha_s_deg": 60.0, "obstacles": obst}
    return config_from_dict(data)
