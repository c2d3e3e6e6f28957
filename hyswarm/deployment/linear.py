r"""The closed loop (16) + (17)/(13) linearised about the target, with delay and sampling.

Equilibrium
    With estimator (17) and :math:`\gamma = 0` (or (13)), every configuration :math:`\bar p`
    with :math:`f(\bar p) = f^*`, :math:`v = 0` and every estimate :math:`x_i = f^*` is an
    equilibrium.  :func:`target_configuration` picks the affine image of the start
    :math:`\bar p_i = \mu^* + S^* S_0^{-1}(p_i(0) - \mu_0)` (:math:`S` the symmetric square root of
    the covariance): with perfect estimates law (16) moves the agents by a common affine map
    (:math:`-D\phi(p)^T g` is affine in :math:`p` with a symmetric linear part), so the swarm
    settles near this point.  Callers may pass another equilibrium (e.g. a run's last sample).

Reduced coordinates
    Perturbations :math:`(\delta v_i, \delta x_i)` (:math:`x_i` relative to :math:`f^*`) form a
    closed system: positions enter (17) only through :math:`x_i = w_i + \phi(p_i)` and (16) only
    through :math:`D\phi(\bar p_i) = J_i` (the term :math:`\partial(J_i^T)\Gamma(x_i - f^*)`
    vanishes at :math:`x_i = f^*`).  With :math:`K^v_i = B_i + J_i^T\Delta_i J_i`,
    :math:`K^x_i = J_i^T\Gamma`:

    .. math::
        \dot{\delta v_i} = u_i,\quad u_i = -K^v_i\,\delta v_i - K^x_i\,\delta x_i,\qquad
        \dot{\delta x_i} = J_i\,\delta v_i - d_i\,\delta x_i + \textstyle\sum_j a_{ij}\,\delta x_j .

    Actuation delay :math:`\tau`: :math:`\dot{\delta v}(t) = u(t-\tau)`.  Communication delay
    :math:`\tau` (own state current): :math:`\sum_j a_{ij}\delta x_j(t-\tau)`.

Per Laplacian mode
    If every agent had the same :math:`J` and gains, the loop would decouple in the Laplacian
    eigenbasis into 7-state modes :math:`[[-K^v, -K^x], [J, -\lambda_k I_5]]`
    (:func:`mode_matrix`; the tests check this against the full linearisation).  For a real
    formation the :math:`J_i = D\phi(\bar p_i)` differ from agent to agent and the modes
    couple (the tests show the mismatch), so the margins are computed on the full
    :math:`7n`-state linearisation; its structure keeps each frequency evaluation cheap:
    the resolvent of the delay-free part is per-agent block diagonal (communication delay) or
    diagonal in the Laplacian eigenbasis (actuation delay).  The *estimator* alone does
    decouple per mode (:func:`consensus_mode_quasi_polynomial`).

Sampled control (period :math:`T`, zero-order hold)
    At each sample an agent measures, computes (16) and holds the acceleration, and
    broadcasts its estimate; over the period its estimator integrates (17)/(13) with the
    values of that exchange held, its own included (the engine's loop with the
    ``accel_hold`` and ``seen`` hooks, :mod:`.sim`), so
    :math:`\delta x_{k+1} = (I - T D)\delta x_k + T A\,\delta x_{k-m} + J(\delta p_{k+1} - \delta p_k)`
    (:math:`\gamma = 0`).  The vehicle (a double integrator under piecewise-constant
    acceleration) is exact.  :func:`sampled_matrix` is the one-period map in
    :math:`(\delta v, \delta x)` plus the held commands of an actuation delay
    :math:`\tau = qT + r` and the received values of a communication delay of :math:`m`
    periods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import graphs, moments

__all__ = [
    "Linearisation",
    "consensus_mode_quasi_polynomial",
    "linearise",
    "mode_matrix",
    "sampled_matrix",
    "target_configuration",
]

Array = NDArray[np.float64]


def _sqrtm_spd(c: Array) -> Array:
    w, q = np.linalg.eigh(c)
    return (q * np.sqrt(np.maximum(w, 0.0))) @ q.T


def target_configuration(config: Any, p0: Any = None) -> Array:
    r"""An equilibrium configuration :math:`\bar p` with :math:`f(\bar p) = f^*` (final waypoint).

    The affine image of ``p0`` (default: the start) described in the module docstring.
    Raises ``ValueError`` when the start's covariance is singular (collinear agents).
    """
    p = np.asarray(config.swarm.p0 if p0 is None else p0, dtype=float)
    f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
    mu0 = p.mean(axis=0)
    c0 = np.cov(p.T, bias=True)
    w0 = np.linalg.eigvalsh(c0)
    if w0[0] <= 1e-12 * max(w0[1], 1e-300):
        raise ValueError("the start configuration is collinear: no affine image has f = f*")
    s_star = _sqrtm_spd(moments.covariance(f_star))
    s0_inv = np.linalg.inv(_sqrtm_spd(c0))
    return np.asarray(f_star[:2] + (p - mu0) @ (s_star @ s0_inv).T)


@dataclass(frozen=True)
class Linearisation:
    """The reduced linearisation about :math:`\\bar p` (see the module docstring).

    ``Kv`` ``(n, 2, 2)``, ``Kx`` ``(n, 2, 5)``, ``J`` ``(n, 5, 2)``, ``adj`` the dense adjacency
    ``(n, n)``, ``deg`` ``(n,)``, ``lam``/``U`` the Laplacian spectrum and eigenvectors, ``p_eq``
    the equilibrium positions.
    """

    Kv: Array
    Kx: Array
    J: Array
    adj: Array
    deg: Array
    lam: Array
    U: Array
    p_eq: Array
    Gamma: Array | None = None
    """The (5, 5) weight of (16), for the communication-delay theorem's weighted norm."""

    @property
    def n(self) -> int:
        return int(self.J.shape[0])

    # ------------------------------------------------------------------ dense matrices
    def blocks(self) -> tuple[Array, Array, Array]:
        """Block-diagonal ``Kv`` (2n×2n), ``Kx`` (2n×5n), ``J`` (5n×2n)."""
        n = self.n
        Kv = np.zeros((2 * n, 2 * n))
        Kx = np.zeros((2 * n, 5 * n))
        J = np.zeros((5 * n, 2 * n))
        for i in range(n):  # assembly only (O(n) small blocks), not a hot path
            Kv[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = self.Kv[i]
            Kx[2 * i : 2 * i + 2, 5 * i : 5 * i + 5] = self.Kx[i]
            J[5 * i : 5 * i + 5, 2 * i : 2 * i + 2] = self.J[i]
        return Kv, Kx, J

    def laplacian_kron(self) -> Array:
        L = np.diag(self.deg) - self.adj
        return np.asarray(np.kron(L, np.eye(5)), dtype=float)

    def continuous(self) -> Array:
        """The delay-free closed loop ``A`` (7n×7n) in ``(δv, δx)``."""
        Kv, Kx, J = self.blocks()
        return np.block([[-Kv, -Kx], [J, -self.laplacian_kron()]])

    # ------------------------------------------------------------------ loop transfer functions
    def actuation_loop(self, omega: Array) -> Array:
        r""":math:`G_a(i\omega) = K(i\omega I - A_0)^{-1}B_u`, ``(len(omega), 2n, 2n)``.

        Characteristic equation with actuation delay: :math:`\det(I - e^{-s\tau}G_a(s)) = 0`,
        :math:`G_a(s) = -\frac1s\,[K^v + K^x (sI + L\otimes I_5)^{-1} J]`.
        """
        Kv, Kx, J = self.blocks()
        Uk = np.kron(self.U, np.eye(5))
        Jh = Uk.T @ J  # (5n, 2n)
        Kh = Kx @ Uk  # (2n, 5n)
        lam5 = np.repeat(self.lam, 5)
        s = 1j * np.asarray(omega, dtype=float)
        inner = Kh[None, :, :] / (s[:, None, None] + lam5[None, None, :])
        G = Kv[None] + inner @ Jh[None]
        return np.asarray(-G / s[:, None, None])

    def comm_loop(self, omega: Array) -> Array:
        r""":math:`G_c(i\omega) = (A\otimes I_5)H(i\omega)`, ``(len(omega), 5n, 5n)``.

        :math:`H` is block diagonal: agent ``i``'s resolvent of its own loop (neighbour values
        cut) from the neighbour input to :math:`\delta x_i`,
        :math:`H_i(s) = (sI + d_iI + J_i(sI + K^v_i)^{-1}K^x_i)^{-1}`.  Characteristic
        equation with communication delay: :math:`\det(I - e^{-s\tau}G_c(s)) = 0`.
        """
        n = self.n
        s = 1j * np.asarray(omega, dtype=float)
        I2, I5 = np.eye(2), np.eye(5)
        inner = np.linalg.solve(
            s[:, None, None, None] * I2 + self.Kv[None], self.Kx[None].astype(complex)
        )  # (W, n, 2, 5)
        M = (s[:, None] + self.deg[None, :])[:, :, None, None] * I5 + self.J[None] @ inner
        H = np.linalg.inv(M)  # (W, n, 5, 5)
        A5 = np.kron(self.adj, I5)
        Hb = np.zeros((len(s), 5 * n, 5 * n), dtype=complex)
        for i in range(n):  # block placement
            Hb[:, 5 * i : 5 * i + 5, 5 * i : 5 * i + 5] = H[:, i]
        return np.asarray(A5[None] @ Hb)


def linearise(config: Any, p_eq: Any = None) -> Linearisation:
    """The reduced linearisation of ``config`` about ``p_eq`` (default :func:`target_configuration`).

    Valid for estimator (17) with ``gamma = 0`` and (13) (identical in ``(δv, δx)``); the
    callers refuse other estimators.  The communication graph is the configured one (for
    ``radius``, the graph of ``p_eq``).
    """
    p = target_configuration(config) if p_eq is None else np.asarray(p_eq, dtype=float)
    g = config.gains
    J = moments.dphi(p)
    Kv = np.asarray(g.B) + np.einsum("nki,nkl,nlj->nij", J, np.asarray(g.Delta), J)
    Kx = np.einsum("nki,kl->nil", J, np.asarray(g.Gamma))
    net = config.network
    edges = np.asarray(net.edges) if net.edges is not None else graphs.radius_edges(p, net.radius)
    L = graphs.laplacian(edges.reshape(-1, 2), n=config.n).toarray()
    lam, U = np.linalg.eigh(L)
    adj = np.diag(np.diag(L)) - L
    return Linearisation(Kv, Kx, J, adj, np.diag(L).copy(), lam, U, p, np.asarray(g.Gamma, dtype=float))


def mode_matrix(Kv: Array, Kx: Array, J: Array, lam: float) -> Array:
    r"""The 7-state mode of a *homogeneous* swarm (every agent the same ``J``, ``Kv``, ``Kx``).

    :math:`[[-K^v, -K^x], [J, -\lambda_k I_5]]`; exact only when all agents share ``J`` (see
    the module docstring).
    """
    return np.block([[-Kv, -Kx], [J, -lam * np.eye(5)]])


def consensus_mode_quasi_polynomial(d: Any, lam: Any) -> tuple[Any, Any]:
    r"""Per-mode characteristic quasi-polynomial of consensus with delayed neighbours.

    On a ``d``-regular graph :math:`\dot x = -dx + A x(t-\tau)` decouples per Laplacian
    eigenvalue :math:`\lambda` (eigenvalue :math:`d - \lambda` of :math:`A`):
    :math:`P(s) + Q(s)e^{-s\tau}` with :math:`P = s + d`, :math:`Q = -(d - \lambda)`.
    Returns ``(P, Q)`` as sympy expressions in ``s`` (symbols or numbers accepted).
    """
    import sympy as sp

    s = sp.Symbol("s")
    return s + d, -(d - lam)


def sampled_matrix(
    lin: Linearisation, T: float, *, act_delay: float = 0.0, comm_steps: int = 0
) -> Array:
    r"""One-period map of the sampled loop (module docstring), augmented with held data.

    State ``[δv, δx, u_{k-1}, ..., u_{k-q-1}, x_{k-1}, ..., x_{k-m}]`` where the actuation
    delay is ``act_delay = q T + r`` (``0 <= r < T``; over the period the vehicle applies
    ``u_{k-q-1}`` for ``r`` seconds then ``u_{k-q}``) and neighbours' values arrive
    ``comm_steps = m`` periods late (the agent's own value is current).
    """
    n = lin.n
    Kv, Kx, J = lin.blocks()
    nv, nx = 2 * n, 5 * n
    q = int(np.floor(act_delay / T + 1e-12))
    r = act_delay - q * T
    if r < 1e-12 * T:
        r = 0.0
    nu_ = q + 1 if r > 0 else q  # held commands needed: u_{k-1}..u_{k-nu_}
    m = int(comm_steps)
    dim = nv + nx + nu_ * nv + m * nx
    Phi = np.zeros((dim, dim))
    iv = slice(0, nv)
    ix = slice(nv, nv + nx)

    def iu(j: int) -> slice:  # u_{k-j}, j >= 1
        a = nv + nx + (j - 1) * nv
        return slice(a, a + nv)

    def ixh(j: int) -> slice:  # x_{k-j}, j >= 1
        a = nv + nx + nu_ * nv + (j - 1) * nx
        return slice(a, a + nx)

    # u_k as a row operator on the state
    U_k = np.zeros((nv, dim))
    U_k[:, iv] = -Kv
    U_k[:, ix] = -Kx

    def u_lag(j: int) -> Array:  # u_{k-j} as a row operator
        if j == 0:
            return U_k
        out = np.zeros((nv, dim))
        out[:, iu(j)] = np.eye(nv)
        return out

    # applied commands over the period: u_{k-q-1} on [0, r), u_{k-q} on [r, T)
    if r > 0:
        ua, ub = u_lag(q + 1), u_lag(q)
        dv = r * ua + (T - r) * ub
        dp = r * r / 2 * ua + r * (T - r) * ua + (T - r) ** 2 / 2 * ub
    else:
        ub = u_lag(q)
        dv = T * ub
        dp = T * T / 2 * ub
    Vrow = np.zeros((nv, dim))
    Vrow[:, iv] = np.eye(nv)
    Phi[iv] = Vrow + dv
    # estimator: w integrates -(d_i x_i - sum_j a_ij x_j) with the values of the exchange at
    # the sample held (its own included; neighbours' from m periods ago), so
    # x = w + phi(p) moves by T (that rate) + J (p(T) - p(0))
    A5 = np.kron(lin.adj, np.eye(5))
    Xrow = np.zeros((nx, dim))
    Xrow[:, ix] = np.diag(1.0 - T * np.repeat(lin.deg, 5))
    src = ix if m == 0 else ixh(m)
    Xrow[:, src] += T * A5
    Phi[ix] = Xrow + J @ (T * Vrow + dp)
    # shift registers
    if nu_ >= 1:
        Phi[iu(1)] = U_k
        for j in range(2, nu_ + 1):
            Phi[iu(j), iu(j - 1)] = np.eye(nv)
    if m >= 1:
        Phi[ixh(1), ix] = np.eye(nx)
        for j in range(2, m + 1):
            Phi[ixh(j), ixh(j - 1)] = np.eye(nx)
    return Phi
