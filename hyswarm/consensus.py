r"""Consensus estimators of section 4 and eq. (17), vectorised over agents and moments.

Every right-hand side takes the estimator state as an ``(n, k)`` array (``k = 5``
moments in hyswarm, any ``k`` works), the graph Laplacian ``L`` (sparse or dense,
passed on every call so the graph may change between calls) and the input
``z`` (``z_i = phi(p_i)``) or its derivatives.

* static consensus            :math:`\dot x = -Lx`
* dynamic consensus (13)      :math:`\dot x = -Lx + \dot z`
* ramp-tracking (14)          :math:`(I+L)\ddot x = -2\alpha L\dot x - \alpha^2 L x + \ddot z`
  -- implicit in :math:`\ddot x`; solved centrally by a cached sparse LU of
  :math:`I+L` (:class:`RampSolver`) or decentrally by Jacobi rounds in which
  agent ``i`` only uses its neighbours' messages (:func:`ramp_accel_jacobi`).
* PI estimator (17)           :math:`\dot w_i = -\gamma w_i + \sum_{j\in N_i}(x_j - x_i)`,
  :math:`x_i = w_i + \phi(p_i)`.

:func:`run_estimator` integrates any of them against a prescribed input with the
package's fixed-step RK4 (:func:`hyswarm.solver.rk4_step`; the graph may be a callable of time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .errors import ConfigError
from .solver import rk4_step

Array = NDArray[np.float64]
Signal = Callable[[float], Array]

__all__ = [
    "KINDS",
    "static_rhs",
    "dynamic_rhs",
    "pi_rhs",
    "pi_estimate",
    "ramp_rhs_b",
    "RampSolver",
    "ramp_accel",
    "ramp_accel_jacobi",
    "EstimatorRun",
    "run_estimator",
]

#: Estimator kinds understood by :func:`run_estimator`.
KINDS = ("static", "dynamic", "ramp", "ramp_jacobi", "pi")


def _lap(L: Any) -> Any:
    """``L`` as something with ``@``: sparse, an array, or a coupling operator (``__matmul__``)."""
    if sp.issparse(L) or (hasattr(L, "__matmul__") and not isinstance(L, (np.ndarray, list))):
        return L
    return np.asarray(L, dtype=np.float64)


def static_rhs(x: Array, L: Any) -> Array:
    r"""Static consensus :math:`\dot x = -Lx` (section 4)."""
    return -(_lap(L) @ x)


def dynamic_rhs(x: Array, L: Any, zdot: Array) -> Array:
    r"""Dynamic consensus (13): :math:`\dot x = -Lx + \dot z`."""
    return -(_lap(L) @ x) + zdot


def pi_estimate(w: Array, z: Array) -> Array:
    r"""Estimate of (17): :math:`x = w + \phi(p)` with ``z = phi(p)``."""
    return w + z


def pi_rhs(w: Array, L: Any, z: Array, *, gamma: float | Array = 0.0) -> Array:
    r"""PI estimator with forgetting factor (17).

    :math:`\dot w = -\gamma w - L x`, :math:`x = w + z`, ``z = phi(p)``.  In
    ``x`` this is :math:`\dot x = -\gamma w - Lx + \dot z` (the paper's line
    after (17)).  ``gamma >= 0`` (a scalar, or per agent ``(n, 1)``); ``w(0)`` arbitrary.
    """
    if not np.all(np.asarray(gamma) >= 0):
        raise ConfigError("estimator.gamma", f"expected gamma >= 0, got {gamma!r}")
    return -gamma * w - (_lap(L) @ (w + z))


def ramp_rhs_b(x: Array, xdot: Array, L: Any, zddot: Array, *, alpha: float | Array) -> Array:
    r"""Right-hand side ``b`` of (14): :math:`b = -2\alpha L\dot x - \alpha^2 L x + \ddot z`."""
    lap = _lap(L)
    return -(lap @ (2.0 * alpha * xdot + alpha * alpha * x)) + zddot


def _edge_key(L: Any) -> tuple[tuple[int, int], bytes, bytes, bytes]:
    m = sp.csr_array(L, dtype=np.float64)
    m.sum_duplicates()
    m.sort_indices()
    return (m.shape, m.indptr.tobytes(), m.indices.tobytes(), m.data.tobytes())


class RampSolver:
    r"""Centralised solve of (14): a sparse LU of :math:`I+L`, reused while ``L`` is unchanged.

    ``solver.accel(x, xdot, L, zddot, alpha=...)`` refactorises only when ``L``
    differs (entry by entry) from the matrix of the last factorisation, so a
    radius graph that changes now and then costs one LU per change.
    ``n_factorisations`` counts them.
    """

    def __init__(self, L: Any | None = None) -> None:
        self._key: Any = None
        self._lu: Any = None
        self.n_factorisations = 0
        if L is not None:
            self._factor(L)

    def _factor(self, L: Any) -> None:
        # no shortcut on object identity: an array changed in place would keep a stale LU
        # (the key costs ~10% of one solve on a 2000-agent radius graph)
        key = _edge_key(L)
        if key == self._key:
            return
        n = key[0][0]
        m = sp.identity(n, format="csc", dtype=np.float64) + sp.csc_array(L, dtype=np.float64)
        self._lu = spla.splu(sp.csc_matrix(m))
        self._key = key
        self.n_factorisations += 1

    def solve(self, rhs: Array, L: Any) -> Array:
        """Solve ``(I+L) y = rhs`` for ``rhs`` of shape (n,) or (n, k)."""
        self._factor(L)
        return np.asarray(self._lu.solve(np.asarray(rhs, dtype=np.float64)))

    def solve_factored(self, rhs: Array) -> Array:
        """Solve ``(I+L) y = rhs`` with the current factorisation (no comparison of ``L``).

        For callers that own the graph and build one solver per graph (the simulator's
        :class:`hyswarm.model.Graph`); :meth:`solve` re-checks ``L`` on every call.
        """
        return np.asarray(self._lu.solve(np.ascontiguousarray(rhs, dtype=np.float64)))

    def accel(self, x: Array, xdot: Array, L: Any, zddot: Array, *, alpha: float) -> Array:
        r""":math:`\ddot x` of (14), solved exactly (to rounding)."""
        return self.solve(ramp_rhs_b(x, xdot, L, zddot, alpha=alpha), L)


def ramp_accel(
    x: Array,
    xdot: Array,
    L: Any,
    zddot: Array,
    *,
    alpha: float,
    solver: RampSolver | None = None,
) -> Array:
    r"""Centralised :math:`\ddot x` of (14); pass ``solver`` to reuse its factorisation."""
    s = solver if solver is not None else RampSolver()
    return s.accel(x, xdot, L, zddot, alpha=alpha)


def ramp_accel_jacobi(
    x: Array,
    xdot: Array,
    L: Any,
    zddot: Array,
    *,
    alpha: float,
    rounds: int,
    xddot0: Array | None = None,
) -> tuple[Array, float]:
    r"""Decentralised :math:`\ddot x` of (14) by ``rounds`` Jacobi message rounds.

    Agent ``i`` iterates the printed per-vehicle form of (14),

    .. math:: \ddot x_i^{(r+1)} = \frac{1}{1+|N_i|}\Big(\sum_{j\in N_i}\ddot x_j^{(r)}
              + 2\alpha\sum_{j\in N_i}(\dot x_j-\dot x_i)
              + \alpha^2\sum_{j\in N_i}(x_j-x_i) + \ddot z_i\Big),

    using only its neighbours' broadcast ``x, xdot, xddot``.  ``I+L`` is strictly
    diagonally dominant, so the iteration contracts with factor at most
    ``d_max/(1+d_max)`` per round (in the max norm).  ``xddot0`` is the
    warm start (the agents' previous values; zeros if omitted).

    Returns
    -------
    xddot : ndarray, (n, k)
        The iterate after ``rounds`` rounds.
    residual : float
        ``max |(I+L) xddot - b|`` over agents and moments (0 only when converged).
    """
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 1:
        raise ConfigError("rounds", f"expected a positive integer number of rounds, got {rounds!r}")
    lap = sp.csr_array(L, dtype=np.float64) if sp.issparse(L) else np.asarray(L, dtype=np.float64)
    d = lap.diagonal()
    b = ramp_rhs_b(x, xdot, lap, zddot, alpha=alpha)
    y = np.zeros_like(b) if xddot0 is None else np.array(xddot0, dtype=np.float64)
    shape = (-1,) + (1,) * (b.ndim - 1)
    dd = d.reshape(shape)
    inv = 1.0 / (1.0 + dd)
    for _ in range(int(rounds)):
        # sum_j A_ij y_j = d_i y_i - (L y)_i: one neighbour exchange per round
        y = inv * (dd * y - lap @ y + b)
    res = y + lap @ y - b
    return y, float(np.max(np.abs(res))) if res.size else 0.0


# -- driver -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EstimatorRun:
    """Result of :func:`run_estimator`.

    ``t`` (T,); ``x`` estimates (T, n, k); ``f`` the true mean of the input (T, k);
    ``e = x - f`` (T, n, k); ``xdot`` (T, n, k) for the ramp estimator (else None);
    ``w`` (T, n, k) for the PI estimator (else None); ``residual_max`` the largest
    Jacobi residual over the run (0.0 for the exact solves); ``rounds`` used.
    """

    t: Array
    x: Array
    f: Array
    e: Array
    xdot: Array | None
    w: Array | None
    residual_max: float
    rounds: int | None
    n_factorisations: int


def _graph_at(graph: Any, t: float) -> Any:
    return graph(t) if callable(graph) else graph


def run_estimator(
    kind: str,
    graph: Any,
    z: Signal,
    zdot: Signal,
    zddot: Signal | None = None,
    *,
    t_end: float,
    dt: float,
    alpha: float = 1.0,
    gamma: float = 0.0,
    x0: Array | None = None,
    xdot0: Array | None = None,
    w0: Array | None = None,
    rounds: int = 20,
    record_every: int = 1,
) -> EstimatorRun:
    r"""Integrate one estimator against a prescribed input ``z(t)`` with fixed-step RK4.

    Parameters
    ----------
    kind : {"static", "dynamic", "ramp", "ramp_jacobi", "pi"}
        ``static`` (``x(0)=x0``, input ignored), ``dynamic`` (13), ``ramp`` (14)
        centralised, ``ramp_jacobi`` (14) with ``rounds`` Jacobi rounds per RHS
        evaluation (warm-started from the previous evaluation), ``pi`` (17).
    graph : sparse/array Laplacian, or callable ``t -> L``
        A callable models a time-varying (e.g. radius) graph; it is evaluated at
        every RK stage.
    z, zdot, zddot : callables ``t -> (n, k)``
        The input (``phi(p(t))``) and its first two derivatives (``zddot`` only
        for the ramp estimator).
    t_end, dt : float, keyword-only
        Horizon and fixed step (``t_end/dt`` is rounded to whole steps).
    x0, xdot0, w0 : arrays, optional
        Initial states; defaults ``x(0) = z(0)``, ``xdot(0) = zdot(0)``, ``w(0) = 0``,
        the choices that make ``sum_i x_i = sum_i z_i`` invariant.

    Returns
    -------
    EstimatorRun
    """
    if kind not in KINDS:
        raise ConfigError("estimator.kind", f"unknown estimator {kind!r}; expected one of {KINDS}")
    if not (np.isfinite(dt) and dt > 0 and np.isfinite(t_end) and t_end >= 0):
        raise ConfigError("dt", f"expected dt > 0 and t_end >= 0, got dt={dt!r}, t_end={t_end!r}")
    if kind in ("ramp", "ramp_jacobi") and zddot is None:
        raise ConfigError("zddot", "the ramp-tracking estimator (14) needs zddot")
    steps = int(round(t_end / dt))
    z0 = np.asarray(z(0.0), dtype=np.float64)
    solver = RampSolver()
    res_max = 0.0
    warm: list[Array | None] = [None]

    if kind == "static":
        y = (z0 if x0 is None else np.asarray(x0, dtype=np.float64)).copy()

        def rhs(t: float, y: Array) -> Array:
            return static_rhs(y, _graph_at(graph, t))

    elif kind == "dynamic":
        y = (z0 if x0 is None else np.asarray(x0, dtype=np.float64)).copy()

        def rhs(t: float, y: Array) -> Array:
            return dynamic_rhs(y, _graph_at(graph, t), zdot(t))

    elif kind == "pi":
        y = np.zeros_like(z0) if w0 is None else np.array(w0, dtype=np.float64)

        def rhs(t: float, y: Array) -> Array:
            return pi_rhs(y, _graph_at(graph, t), z(t), gamma=gamma)

    else:
        xa = z0 if x0 is None else np.asarray(x0, dtype=np.float64)
        va = np.asarray(zdot(0.0), dtype=np.float64) if xdot0 is None else np.asarray(xdot0)
        y = np.stack([xa, va]).astype(np.float64)
        assert zddot is not None
        zdd = zddot

        def rhs(t: float, y: Array) -> Array:
            nonlocal res_max
            L = _graph_at(graph, t)
            if kind == "ramp":
                acc = solver.accel(y[0], y[1], L, zdd(t), alpha=alpha)
            else:
                acc, r = ramp_accel_jacobi(
                    y[0], y[1], L, zdd(t), alpha=alpha, rounds=rounds, xddot0=warm[0]
                )
                warm[0] = acc
                res_max = max(res_max, r)
            return np.stack([y[1], acc])

    ts, ys = [0.0], [y.copy()]
    t = 0.0
    for k in range(steps):
        y = rk4_step(rhs, t, y, dt)
        t = (k + 1) * dt
        if (k + 1) % record_every == 0 or k + 1 == steps:
            ts.append(t)
            ys.append(y.copy())
    tt = np.asarray(ts)
    Y = np.stack(ys)
    Z = np.stack([np.asarray(z(s), dtype=np.float64) for s in tt])
    xdot = None
    w = None
    if kind == "pi":
        w = Y
        X = Y + Z
    elif kind in ("ramp", "ramp_jacobi"):
        X, xdot = Y[:, 0], Y[:, 1]
    else:
        X = Y
    f = Z.mean(axis=1)
    return EstimatorRun(
        t=tt,
        x=X,
        f=f,
        e=X - f[:, None],
        xdot=xdot,
        w=w,
        residual_max=res_max,
        rounds=rounds if kind == "ramp_jacobi" else None,
        n_factorisations=solver.n_factorisations,
    )
