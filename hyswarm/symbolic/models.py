"""Sympy models of one agent's closed loop in the modes N, TLB, TRB (21) and of the estimators.

This is the only place where hyswarm builds sympy objects for the control loop; the models are
compiled once (``lambdify``, cached) into plain numpy functions that take arrays over agents.

Generic symbols: :math:`B_i` (2x2, not symmetric), :math:`\\Delta_i` and :math:`\\Gamma`
(5x5 symmetric), :math:`S` skew (2x2, one symbol per mode), :math:`D` symmetric (2x2).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MODES",
    "AgentSymbols",
    "agent_acceleration",
    "agent_accel_fn",
    "agent_psi_dot",
    "agent_psi_dot_fn",
    "agent_symbols",
    "dphi_sym",
    "estimator_error_rhs",
    "estimator_error_fn",
    "mode_transfer_function",
    "phi_sym",
    "psi_dot",
    "ramp_error_fn",
    "ramp_error_relation",
    "skew",
    "sym_matrix",
]

MODES: tuple[str, ...] = ("N", "TLB", "TRB")


def sym_matrix(name: str, k: int, *, symmetric: bool = False) -> sp.Matrix:
    """A ``k x k`` matrix of generic symbols (``name_ij``; ``i <= j`` shared when symmetric)."""
    if symmetric:
        return sp.Matrix(k, k, lambda i, j: sp.Symbol(f"{name}_{min(i, j)}{max(i, j)}", real=True))
    return sp.Matrix(k, k, lambda i, j: sp.Symbol(f"{name}_{i}{j}", real=True))


def skew(s: sp.Expr) -> sp.Matrix:
    """The general 2x2 skew-symmetric matrix ``s J``, ``J = [[0, -1], [1, 0]]``."""
    return sp.Matrix([[0, -s], [s, 0]])


def phi_sym(p: sp.Matrix) -> sp.Matrix:
    """Moment generating function (2) of a symbolic position."""
    x, y = p[0], p[1]
    return sp.Matrix([x, y, x**2, x * y, y**2])


def dphi_sym(p: sp.Matrix) -> sp.Matrix:
    """Jacobian :math:`D\\phi(p)` (5x2) of (2)."""
    return phi_sym(p).jacobian(sp.Matrix(p))


def _vec(name: str, k: int) -> sp.Matrix:
    return sp.Matrix([sp.Symbol(f"{name}{i}", real=True) for i in range(k)])


@dataclass(frozen=True)
class AgentSymbols:
    """Symbols of one agent's model: state, estimate, reference, gains and avoidance matrices."""

    p: sp.Matrix
    v: sp.Matrix
    e: sp.Matrix  # estimate error e_i = x_i - f
    f: sp.Matrix  # true moments f(p)
    fstar: sp.Matrix
    fstar_dot: sp.Matrix
    fdot: sp.Matrix
    Le: sp.Matrix  # (L e)_i, the neighbour sum of the estimator
    B: sp.Matrix
    Delta: sp.Matrix
    Gamma: sp.Matrix
    s_L: sp.Symbol
    s_R: sp.Symbol
    D: sp.Matrix
    nu: sp.Symbol
    gamma: sp.Symbol

    @property
    def x(self) -> sp.Matrix:
        """The agent's estimate :math:`x_i = e_i + f`."""
        return self.e + self.f

    @property
    def w(self) -> sp.Matrix:
        """The estimator state of (17), :math:`w_i = x_i - \\phi(p_i)`."""
        return self.x - phi_sym(self.p)

    def S(self, mode: str) -> sp.Matrix:
        """Skew matrix of the gyroscopic force (20) in ``mode`` (zero in N)."""
        if mode == "N":
            return sp.zeros(2, 2)
        return skew(self.s_L if mode == "TLB" else self.s_R)

    def brake(self, mode: str) -> sp.Matrix:
        """Braking matrix ``D`` of (20) in ``mode`` (zero in N)."""
        return sp.zeros(2, 2) if mode == "N" else self.D


@functools.cache
def agent_symbols() -> AgentSymbols:
    """The (cached) symbols of the one-agent model."""
    return AgentSymbols(
        p=_vec("p", 2),
        v=_vec("v", 2),
        e=_vec("e", 5),
        f=_vec("f", 5),
        fstar=_vec("fs", 5),
        fstar_dot=_vec("fsd", 5),
        fdot=_vec("fd", 5),
        Le=_vec("Le", 5),
        B=sym_matrix("B", 2),
        Delta=sym_matrix("Delta", 5, symmetric=True),
        Gamma=sym_matrix("Gamma", 5, symmetric=True),
        s_L=sp.Symbol("s_L", real=True),
        s_R=sp.Symbol("s_R", real=True),
        D=sym_matrix("D", 2, symmetric=True),
        nu=sp.Symbol("nu", positive=True),
        gamma=sp.Symbol("gamma", nonnegative=True),
    )


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")


def agent_acceleration(mode: str) -> sp.Matrix:
    """:math:`\\ddot p_i` of (21) in ``mode``, with :math:`g` the last two terms of law (16).

    ``N``: :math:`-B v + g`; ``TLB``/``TRB``: :math:`-Bv - Dv + S_{L/R} v + g`,
    :math:`g = -D\\phi^T\\Delta D\\phi\\, v - D\\phi^T\\Gamma (x - f^*)`.
    """
    _check_mode(mode)
    a = agent_symbols()
    J = dphi_sym(a.p)
    g = -J.T * a.Delta * J * a.v - J.T * a.Gamma * (a.x - a.fstar)
    return -a.B * a.v + (a.S(mode) - a.brake(mode)) * a.v + g


def estimator_error_rhs(kind: str = "pi") -> sp.Matrix:
    """:math:`\\dot e_i` for estimator (17) (``"pi"``) or (13) (``"dynamic"``, input z = phi(p)).

    (17): :math:`\\dot e_i = -\\gamma w_i - (Le)_i + D\\phi(p_i)v_i - \\dot f`, using
    :math:`(Lx)_i = (Le)_i` (:math:`L\\mathbf 1 = 0`).  (13) is the same with :math:`\\gamma = 0`.
    For (14) see :func:`mode_transfer_function` (its per-agent form is implicit in
    :math:`\\ddot x`).
    """
    a = agent_symbols()
    J = dphi_sym(a.p)
    if kind == "pi":
        return -a.gamma * a.w - a.Le + J * a.v - a.fdot
    if kind == "dynamic":
        return -a.Le + J * a.v - a.fdot
    raise ValueError(f"kind: expected 'pi' or 'dynamic', got {kind!r}")


def mode_transfer_function(kind: str) -> sp.Expr:
    """Per-Laplacian-mode transfer function :math:`z_k \\to x_k` of an estimator (section 4).

    ``dynamic`` (13): :math:`s/(s+\\lambda)`; ``ramp`` (14): :math:`G/(G+\\lambda)`,
    :math:`G = s^2/(s+\\alpha)^2`; ``pi`` (17): :math:`(s+\\gamma)/(s+\\gamma+\\lambda)`.
    Symbols: ``s``, ``lambda`` (positive), ``alpha`` (positive), ``gamma`` (nonnegative).
    """
    s = sp.Symbol("s")
    lam = sp.Symbol("lambda", positive=True)
    alpha = sp.Symbol("alpha", positive=True)
    gamma = sp.Symbol("gamma", nonnegative=True)
    if kind == "dynamic":
        return s / (s + lam)
    if kind == "ramp":
        G = s**2 / (s + alpha) ** 2
        return G / (G + lam)
    if kind == "pi":
        return (s + gamma) / (s + gamma + lam)
    raise ValueError(f"kind: expected 'dynamic', 'ramp' or 'pi', got {kind!r}")


def agent_psi_dot(mode: str) -> sp.Expr:
    """Agent i's share of :math:`\\dot\\Psi` along (21) in ``mode`` with estimator (17).

    :math:`\\dot\\Psi = \\sum_i \\psi_i`, with
    :math:`\\psi_i = 2v_i^T\\ddot p_i + 2(f-f^*)^T\\Gamma(D\\phi_i v_i - \\dot f^*)
    + 2(1+\\nu)e_i^T\\dot e_i` (chain rule on (18); :math:`n\\,\\dot\\Xi` split over agents
    through :math:`\\dot f = \\frac1n\\sum_i D\\phi_i v_i`).
    """
    a = agent_symbols()
    J = dphi_sym(a.p)
    acc = agent_acceleration(mode)
    edot = estimator_error_rhs("pi")
    d = a.f - a.fstar
    expr = (
        2 * (a.v.T * acc)[0]
        + 2 * (d.T * a.Gamma * (J * a.v - a.fstar_dot))[0]
        + 2 * (1 + a.nu) * (a.e.T * edot)[0]
    )
    return expr


# ----------------------------------------------------------------------------- compiled models


def _upper(k: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(k) for j in range(i, k)]


def _arg_symbols() -> list[sp.Symbol]:
    a = agent_symbols()
    syms: list[Any] = [*a.p, *a.v, *a.e, *a.f, *a.fstar, *a.fstar_dot, *a.fdot, *a.Le]
    syms += [a.B[i, j] for i in range(2) for j in range(2)]
    syms += [a.Delta[i, j] for i, j in _upper(5)]
    syms += [a.Gamma[i, j] for i, j in _upper(5)]
    syms += [a.s_L, a.s_R, a.D[0, 0], a.D[0, 1], a.D[1, 1], a.nu, a.gamma]
    return syms


def _arg_values(
    n: int,
    p: ArrayLike,
    v: ArrayLike,
    e: ArrayLike,
    f: ArrayLike,
    fstar: ArrayLike,
    fstar_dot: ArrayLike,
    fdot: ArrayLike,
    Le: ArrayLike,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    s: ArrayLike,
    D: ArrayLike,
    nu: float,
    gamma: float,
) -> list[NDArray[np.float64]]:
    def rows(a: ArrayLike, k: int) -> NDArray[np.float64]:
        return np.broadcast_to(np.asarray(a, dtype=float), (n, k))

    def mats(a: ArrayLike, k: int) -> NDArray[np.float64]:
        return np.broadcast_to(np.asarray(a, dtype=float), (n, k, k))

    cols: list[NDArray[np.float64]] = []
    for arr, k in ((p, 2), (v, 2), (e, 5), (f, 5), (fstar, 5), (fstar_dot, 5), (fdot, 5), (Le, 5)):
        r = rows(arr, k)
        cols += [r[:, i] for i in range(k)]
    Bm = mats(B, 2)
    cols += [Bm[:, i, j] for i in range(2) for j in range(2)]
    Dl, G = mats(Delta, 5), mats(Gamma, 5)
    cols += [Dl[:, i, j] for i, j in _upper(5)]
    cols += [G[:, i, j] for i, j in _upper(5)]
    sv = np.broadcast_to(np.asarray(s, dtype=float), (n,))
    Dm = mats(D, 2)
    cols += [sv, sv, Dm[:, 0, 0], Dm[:, 0, 1], Dm[:, 1, 1]]
    cols += [np.full(n, float(nu)), np.full(n, float(gamma))]
    return cols


def _compile(exprs: Sequence[sp.Expr]) -> Callable[..., Any]:
    return sp.lambdify(_arg_symbols(), list(exprs), modules="numpy", cse=True)


@functools.cache
def _accel_compiled(mode: str) -> Callable[..., Any]:
    return _compile(list(agent_acceleration(mode)))


@functools.cache
def _psi_dot_compiled(mode: str) -> Callable[..., Any]:
    return _compile([agent_psi_dot(mode)])


@functools.cache
def _edot_compiled() -> Callable[..., Any]:
    return _compile(list(estimator_error_rhs("pi")))


def _stack(out: Sequence[Any], n: int) -> NDArray[np.float64]:
    return np.stack([np.broadcast_to(np.asarray(c, dtype=float), (n,)) for c in out], axis=-1)


def _network_terms(
    p: NDArray[np.float64], v: NDArray[np.float64], w: NDArray[np.float64], L: ArrayLike
) -> tuple[NDArray[np.float64], ...]:
    x, y = p[:, 0], p[:, 1]
    ph = np.stack([x, y, x * x, x * y, y * y], axis=-1)
    f = ph.mean(axis=0)
    e = w + ph - f
    J = np.zeros((p.shape[0], 5, 2))
    J[:, 0, 0] = J[:, 1, 1] = 1.0
    J[:, 2, 0], J[:, 3, 0], J[:, 3, 1], J[:, 4, 1] = 2 * x, y, x, 2 * y
    fdot = np.einsum("nij,nj->ni", J, v).mean(axis=0)
    Le = np.asarray(L @ e)
    return f, e, fdot, Le


def agent_accel_fn(mode: str) -> Callable[..., NDArray[np.float64]]:
    """Compiled :func:`agent_acceleration`: ``accel(p, v, x, fstar, *, B, Delta, Gamma, S=0, D=0)``.

    Arrays over agents: ``p, v`` (n,2), ``x`` (n,5), ``B`` (n,2,2) or (2,2), ``Delta`` (n,5,5)
    or (5,5), ``Gamma`` (5,5), ``S`` the skew coefficient per agent (n,) (``S_i = s_i J``),
    ``D`` (n,2,2) or (2,2).  Returns (n,2).  ``Delta`` and ``Gamma`` are read as symmetric
    (upper triangle).
    """
    _check_mode(mode)
    fn = _accel_compiled(mode)

    def accel(
        p: ArrayLike,
        v: ArrayLike,
        x: ArrayLike,
        fstar: ArrayLike,
        *,
        B: ArrayLike,
        Delta: ArrayLike,
        Gamma: ArrayLike,
        S: ArrayLike = 0.0,
        D: ArrayLike = 0.0,
    ) -> NDArray[np.float64]:
        p = np.asarray(p, dtype=float)
        n = p.shape[0]
        z5 = np.zeros(5)
        D2 = np.asarray(D, dtype=float) * (np.eye(2) if np.ndim(D) == 0 else 1.0)
        args = _arg_values(
            n, p, v, np.asarray(x) - z5, z5, fstar, z5, z5, z5, B, Delta, Gamma, S, D2, 0.0, 0.0
        )
        return _stack(fn(*args), n)

    return accel


def estimator_error_fn() -> Callable[..., NDArray[np.float64]]:
    """Compiled :func:`estimator_error_rhs` for (17): ``edot(p, v, w, L, *, gamma)`` -> (n,5)."""
    fn = _edot_compiled()

    def edot(p: ArrayLike, v: ArrayLike, w: ArrayLike, L: ArrayLike, *, gamma: float = 0.0):
        p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
        n = p.shape[0]
        f, e, fdot, Le = _network_terms(p, v, w, L)
        z5, z2 = np.zeros(5), np.zeros((2, 2))
        args = _arg_values(
            n, p, v, e, f, z5, z5, fdot, Le, z2, np.zeros((5, 5)), np.zeros((5, 5)), 0.0, z2,
            0.0, gamma,
        )  # fmt: skip
        return _stack(fn(*args), n)

    return edot


def ramp_error_relation() -> sp.Matrix:
    r"""Agent i's error relation for the ramp estimator (14), zero along its trajectories.

    From :math:`(I+L)\ddot x = -2\alpha L\dot x - \alpha^2 L x + \ddot z` with
    :math:`e = x - \mathbf 1 f^T` and :math:`L\mathbf 1 = 0`:
    :math:`\ddot e_i + (L\ddot e)_i + 2\alpha (L\dot e)_i + \alpha^2 (Le)_i
    - (\ddot z_i - \ddot f) = 0`, where
    :math:`\ddot z_i = D\phi(p_i)\ddot p_i + [0, 0, 2v_x^2, 2v_xv_y, 2v_y^2]` is *not* the
    acceleration alone (obligation ``eq14.input``).  Symbols: ``edd``, ``Ledd``, ``Led``,
    ``Le`` (neighbour sums), ``fdd``, ``a`` (acceleration), ``alpha``.
    """
    a = agent_symbols()
    alpha = sp.Symbol("alpha", positive=True)
    edd, Ledd, Led, fdd = _vec("edd", 5), _vec("Ledd", 5), _vec("Led", 5), _vec("fdd", 5)
    acc = _vec("a", 2)
    zdd = dphi_sym(a.p) * acc + sp.Matrix(
        [0, 0, 2 * a.v[0] ** 2, 2 * a.v[0] * a.v[1], 2 * a.v[1] ** 2]
    )
    return edd + Ledd + 2 * alpha * Led + alpha**2 * a.Le - (zdd - fdd)


@functools.cache
def _ramp_compiled() -> Callable[..., Any]:
    a = agent_symbols()
    names = ["edd", "Ledd", "Led", "fdd"]
    syms = [*a.p, *a.v, *_vec("a", 2), *a.Le]
    for nm_ in names:
        syms += list(_vec(nm_, 5))
    syms.append(sp.Symbol("alpha", positive=True))
    return sp.lambdify(syms, list(ramp_error_relation()), modules="numpy", cse=True)


def ramp_error_fn() -> Callable[..., NDArray[np.float64]]:
    """Compiled :func:`ramp_error_relation`: ``residual(p, v, a, e, ed, edd, L, *, alpha)`` -> (n,5)."""
    fn = _ramp_compiled()

    def residual(
        p: ArrayLike,
        v: ArrayLike,
        a: ArrayLike,
        e: ArrayLike,
        ed: ArrayLike,
        edd: ArrayLike,
        L: ArrayLike,
        *,
        alpha: float,
    ) -> NDArray[np.float64]:
        p, v, a, e, ed, edd = (np.asarray(x_, dtype=float) for x_ in (p, v, a, e, ed, edd))
        n = p.shape[0]
        Lm = np.asarray(L, dtype=float)
        x_, y_ = p[:, 0], p[:, 1]
        zdd = np.stack(
            [a[:, 0], a[:, 1], 2 * x_ * a[:, 0] + 2 * v[:, 0] ** 2,
             y_ * a[:, 0] + x_ * a[:, 1] + 2 * v[:, 0] * v[:, 1], 2 * y_ * a[:, 1] + 2 * v[:, 1] ** 2],
            axis=-1,
        )  # fmt: skip
        fdd = np.broadcast_to(zdd.mean(axis=0), (n, 5))
        cols = [p[:, 0], p[:, 1], v[:, 0], v[:, 1], a[:, 0], a[:, 1]]
        for arr in (Lm @ e, edd, Lm @ edd, Lm @ ed, fdd):
            cols += [arr[:, k] for k in range(5)]
        return _stack(fn(*cols, float(alpha)), n)

    return residual


def agent_psi_dot_fn(mode: str) -> Callable[..., Any]:
    """The compiled per-agent share :func:`agent_psi_dot` (raw argument order of the model)."""
    _check_mode(mode)
    return _psi_dot_compiled(mode)


def psi_dot(
    p: ArrayLike,
    v: ArrayLike,
    w: ArrayLike,
    L: ArrayLike,
    *,
    B: ArrayLike,
    Delta: ArrayLike,
    Gamma: ArrayLike,
    nu: float,
    fstar: ArrayLike,
    fstar_dot: ArrayLike | None = None,
    gamma: float = 0.0,
    modes: Sequence[str] | None = None,
    S: ArrayLike = 0.0,
    D: ArrayLike = 0.0,
) -> float:
    """:math:`\\dot\\Psi` of the whole swarm from the compiled per-agent models.

    ``modes`` gives each agent's mode of (21) (default all ``"N"``); ``S`` is the per-agent skew
    coefficient, ``D`` the per-agent braking matrix, used by agents in TLB/TRB.
    """
    p, v, w = (np.asarray(a, dtype=float) for a in (p, v, w))
    n = p.shape[0]
    f, e, fdot, Le = _network_terms(p, v, w, L)
    fsd = np.zeros(5) if fstar_dot is None else fstar_dot
    D2 = np.asarray(D, dtype=float) * (np.eye(2) if np.ndim(D) == 0 else 1.0)
    args = _arg_values(n, p, v, e, f, fstar, fsd, fdot, Le, B, Delta, Gamma, S, D2, nu, gamma)
    modes = ["N"] * n if modes is None else list(modes)
    if len(modes) != n:
        raise ValueError(f"modes: expected {n} entries, got {len(modes)}")
    total = np.zeros(n)
    for mode in MODES:  # three compiled models, each vectorised over its agents
        mask = np.array([m == mode for m in modes])
        if mask.any():
            out = _psi_dot_compiled(mode)(*args)[0]
            total += np.where(mask, np.broadcast_to(out, (n,)), 0.0)
    return float(total.sum())
