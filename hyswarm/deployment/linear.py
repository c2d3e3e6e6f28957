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

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import graphs, moments

__all__ = [
    "Linearisation",
    "biased_equilibrium",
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
    gamma: float = 0.0
    r"""Forgetting factor of (17); with ``gamma > 0`` the state includes :math:`\delta p`."""
    H: Array | None = None
    r"""(n, 2, 2) position feedback :math:`\partial_p(D\phi(p)^T)\Gamma(\bar x_i - f^*)` of the
    biased equilibrium (``gamma > 0``); ``None`` when the estimates are unbiased."""
    alpha: float | None = None
    """Gain of (14) when the estimator is (14): the state is ``(δv, δx, δẋ)``, 12 per agent."""
    x_bias: Array | None = None
    r"""(n, 5) :math:`\bar x_i - f^*` at the biased equilibrium (``gamma > 0``)."""

    @property
    def n(self) -> int:
        return int(self.J.shape[0])

    @property
    def with_p(self) -> bool:
        """Positions feed back (``gamma > 0``): the state is ``(δp, δv, δx)``, 9 per agent."""
        return self.gamma > 0.0

    @property
    def ramp(self) -> bool:
        """Estimator (14): ``(I + L)ẍ = -2αLẋ - α²Lx + z̈``, state ``(δv, δx, δẋ)``."""
        return self.alpha is not None

    @property
    def per_agent(self) -> int:
        """States per agent: 7 ``(δv, δx)``, 9 ``(δp, δv, δx)`` with ``gamma > 0``, 12
        ``(δv, δx, δẋ)`` for (14)."""
        return 12 if self.ramp else (9 if self.with_p else 7)

    def H_block(self) -> Array:
        """Block-diagonal :math:`H` (2n×2n) (zero when unbiased)."""
        n = self.n
        Hb = np.zeros((2 * n, 2 * n))
        if self.H is not None:
            for i in range(n):  # assembly only
                Hb[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = self.H[i]
        return Hb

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
        """The delay-free closed loop ``A``: 7n×7n in ``(δv, δx)``, or with ``gamma > 0``
        9n×9n in ``(δp, δv, δx)`` (module docstring)."""
        Kv, Kx, J = self.blocks()
        L5 = self.laplacian_kron()
        if self.ramp:  # (I + L) x'' = -2 a L x' - a^2 L x + J v', v' = -Kv v - Kx x
            a = float(self.alpha)  # type: ignore[arg-type]
            n = self.n
            vdot = np.hstack([-Kv, -Kx, np.zeros((2 * n, 5 * n))])
            rhs = np.hstack([np.zeros((5 * n, 2 * n)), -a * a * L5, -2 * a * L5]) + J @ vdot
            xdd = np.linalg.solve(np.eye(5 * n) + L5, rhs)
            mid = np.hstack([np.zeros((5 * n, 7 * n)), np.eye(5 * n)])
            return np.vstack([vdot, mid, xdd])
        if not self.with_p:
            return np.block([[-Kv, -Kx], [J, -L5]])
        n = self.n
        g = self.gamma
        Z = np.zeros
        return np.block([
            [Z((2 * n, 2 * n)), np.eye(2 * n), Z((2 * n, 5 * n))],
            [-self.H_block(), -Kv, -Kx],
            [g * J, J, -(g * np.eye(5 * n) + L5)],
        ])  # fmt: skip

    def invariants(self) -> Array:
        r"""Left null vectors of :meth:`continuous` (rows): conserved quantities, zero along
        every run of the loop.  (14) conserves :math:`\dot{\bar x} - \overline{J v}` (5 of
        them: :math:`\mathbf 1^T(I + L)\ddot x = \mathbf 1^T J\dot v`), zero by its start
        :math:`\dot x(0) = D\phi(p_0)v_0`; the other estimators have none here."""
        n = self.n
        if not self.ramp:
            return np.zeros((0, self.per_agent * n))
        ell = np.zeros((5, 12 * n))
        for k in range(5):  # on dx'_{i,k}: 1/n; on dv_i: -J_i[k, :]/n
            ell[k, 7 * n + k :: 5] = 1.0 / n
            ell[k, : 2 * n] = -self.J[:, k, :].reshape(-1) / n
        return ell

    def spectrum(self) -> NDArray[np.complex128]:
        """Eigenvalues of :meth:`continuous` on the invariant subspace where every
        :meth:`invariants` quantity is zero (the structural zeros removed)."""
        A = self.continuous()
        ell = self.invariants()
        if not ell.shape[0]:
            return np.asarray(np.linalg.eigvals(A))
        _, sv, vt = np.linalg.svd(ell)
        Z = vt[ell.shape[0] :].T  # orthonormal basis of {z : ell z = 0}, invariant under A
        return np.asarray(np.linalg.eigvals(Z.T @ A @ Z))

    # ------------------------------------------------------------------ loop transfer functions
    def actuation_loop(self, omega: Array) -> Array:
        r""":math:`G_a(i\omega) = K(i\omega I - A_0)^{-1}B_u`, ``(len(omega), 2n, 2n)``.

        Characteristic equation with actuation delay: :math:`\det(I - e^{-s\tau}G_a(s)) = 0`,
        (14): :math:`G_a(s) = -[\frac{K^v}{s} + K^x\,U\mathrm{diag}(q_k(s)^{-1})U^T J]`,
        :math:`q_k = (1 + \lambda_k)s^2 + 2\alpha\lambda_k s + \alpha^2\lambda_k`.  (17):
        :math:`G_a(s) = -[\frac{H}{s^2} + \frac{K^v}{s}
        + K^x (sI + \gamma I + L\otimes I_5)^{-1} J\,\frac{s + \gamma}{s^2}]`
        (:math:`\gamma = 0`, :math:`H = 0`: :math:`-\frac1s[K^v + K^x(sI + L\otimes I_5)^{-1}J]`).
        """
        Kv, Kx, J = self.blocks()
        Uk = np.kron(self.U, np.eye(5))
        Jh = Uk.T @ J  # (5n, 2n)
        Kh = Kx @ Uk  # (2n, 5n)
        lam5 = np.repeat(self.lam, 5) + self.gamma
        s = 1j * np.asarray(omega, dtype=float)
        if self.ramp:  # (14): q_k(s) x = J u per mode, q_k = (1 + l)s^2 + 2 a l s + a^2 l
            a = float(self.alpha)  # type: ignore[arg-type]
            lr = np.repeat(self.lam, 5)[None, None, :]
            sc = s[:, None, None]
            q = (1 + lr) * sc * sc + 2 * a * lr * sc + a * a * lr
            G = Kv[None] / sc + (Kh[None, :, :] / q) @ Jh[None]
            return np.asarray(-G)
        inner = Kh[None, :, :] / (s[:, None, None] + lam5[None, None, :])
        G = Kv[None] + inner @ Jh[None]
        if self.with_p:
            G = G + (self.gamma / s)[:, None, None] * (inner @ Jh[None])
            G = G + self.H_block()[None] / s[:, None, None]
        return np.asarray(-G / s[:, None, None])

    def comm_loop(self, omega: Array) -> Array:
        r""":math:`G_c(i\omega) = (A\otimes I_5)H(i\omega)`, ``(len(omega), 5n, 5n)``.

        :math:`H` is block diagonal: agent ``i``'s resolvent of its own loop (neighbour values
        cut) from the neighbour input to :math:`\delta x_i`,
        :math:`H_i(s) = ((s + \gamma + d_i)I + (s + \gamma)J_i M_i(s)^{-1}K^x_i)^{-1}`,
        :math:`M_i = s^2 I + sK^v_i + H_i` (:math:`\gamma = 0`, :math:`H_i = 0`:
        :math:`((s + d_i)I + J_i(sI + K^v_i)^{-1}K^x_i)^{-1}`).  Characteristic equation with
        communication delay: :math:`\det(I - e^{-s\tau}G_c(s)) = 0`.
        """
        n = self.n
        s = 1j * np.asarray(omega, dtype=float)
        I2, I5 = np.eye(2), np.eye(5)
        g = self.gamma
        if self.with_p:
            Hp = self.H if self.H is not None else np.zeros((n, 2, 2))
            Mi = (s * s)[:, None, None, None] * I2 + s[:, None, None, None] * self.Kv[None] + Hp[None]
            inner = (s + g)[:, None, None, None] * np.linalg.solve(
                Mi, np.broadcast_to(self.Kx[None].astype(complex), Mi.shape[:2] + (2, 5)))
        else:
            inner = np.linalg.solve(
                s[:, None, None, None] * I2 + self.Kv[None], self.Kx[None].astype(complex)
            )  # (W, n, 2, 5)
        M = (s[:, None] + g + self.deg[None, :])[:, :, None, None] * I5 + self.J[None] @ inner
        H = np.linalg.inv(M)  # (W, n, 5, 5)
        A5 = np.kron(self.adj, I5)
        Hb = np.zeros((len(s), 5 * n, 5 * n), dtype=complex)
        for i in range(n):  # block placement
            Hb[:, 5 * i : 5 * i + 5, 5 * i : 5 * i + 5] = H[:, i]
        return np.asarray(A5[None] @ Hb)


def _laplacian_at(config: Any, p: Array) -> Array:
    net = config.network
    edges = np.asarray(net.edges) if net.edges is not None else graphs.radius_edges(p, net.radius)
    return np.asarray(graphs.laplacian(edges.reshape(-1, 2), n=config.n).toarray())


def _hessian_term(g: Array) -> Array:
    r""":math:`\partial_p(D\phi(p)^T g) = [[2g_3, g_4], [g_4, 2g_5]]` per row of ``g`` (n, 5)."""
    return np.stack([np.stack([2 * g[:, 2], g[:, 3]], -1), np.stack([g[:, 3], 2 * g[:, 4]], -1)], 1)


BIAS_RTOL = 1e-12
r"""Newton's stopping test for the biased equilibrium: the force residual relative to its scale
:math:`\|\Gamma\|\,\max(1, \max|f^*|)\,\max(1, \max|p|)`."""


def biased_equilibrium(config: Any, p_start: Any, *, max_iter: int = 60) -> tuple[Array, Array]:
    r"""The equilibrium of (16) + (17) with :math:`\gamma > 0`: positions and estimates.

    At rest :math:`\dot w = 0` gives :math:`(\gamma I + L)x = \gamma\phi(p)` (each Laplacian
    mode of :math:`\phi` scaled by :math:`\gamma/(\gamma + \lambda_k)`: the steady bias of
    MODEL.md; the mean is exact, :math:`\sum_i w_i = 0`), and :math:`\dot v = 0` gives
    :math:`F_i(p) = D\phi(p_i)^T\Gamma(x_i(p) - f^*) = 0`: ``2n`` equations in ``p``, solved by
    Newton from ``p_start`` with the exact Jacobian
    :math:`\partial F_i/\partial p_j = \delta_{ij}H_i + \gamma[(\gamma I + L)^{-1}]_{ij}
    D\phi_i^T\Gamma D\phi_j`.  The estimates are *not* :math:`f^*` there, so the loop is
    linearised about this biased point (:func:`linearise`).  Raises ``ValueError`` when Newton
    does not reach :data:`BIAS_RTOL`.

    Found with it: the biased equilibria reached are *clustered* — agents coincide (the
    12-agent example with :math:`\gamma = 1` simulated for 300 s: closest pair 7e-13 m, Ξ
    settles at 0.147, not 0), so the forgetting factor both biases the estimates and merges
    agents.  Several equilibria exist; the margins are those of the one found.
    """
    gam = float(config.estimator.gamma)
    G = np.asarray(config.gains.Gamma, dtype=float)
    f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
    p = np.array(p_start, dtype=float)
    n = p.shape[0]
    L = _laplacian_at(config, p)
    R = gam * np.linalg.inv(gam * np.eye(n) + L)
    scale0 = float(np.linalg.norm(G, 2)) * max(1.0, float(np.max(np.abs(f_star))))
    best = math.inf
    for _ in range(max_iter):
        x = R @ moments.phi(p)
        g = (x - f_star) @ G.T
        J = moments.dphi(p)
        F = np.einsum("nki,nk->ni", J, g)
        res = float(np.max(np.abs(F)))
        if res <= BIAS_RTOL * scale0 * max(1.0, float(np.max(np.abs(p)))):
            return p, x
        best = min(best, res)
        K = np.einsum("nki,kl->nil", J, G)  # (n, 2, 5)
        jac = np.einsum("ij,iak,jkb->iajb", R, K, J)
        H = _hessian_term(g)
        jac[np.arange(n), :, np.arange(n), :] += H
        dp = np.linalg.solve(jac.reshape(2 * n, 2 * n), -F.reshape(-1)).reshape(n, 2)
        p = p + dp
    raise ValueError(f"the biased equilibrium (gamma = {gam:g}) was not found: Newton's force "
                     f"residual {best:.3g} after {max_iter} iterations")  # fmt: skip


def linearise(config: Any, p_eq: Any = None) -> Linearisation:
    r"""The reduced linearisation of ``config`` about ``p_eq`` (default :func:`target_configuration`).

    Estimator (17) with ``gamma = 0`` and (13) (identical in ``(δv, δx)``): about
    :math:`f(\bar p) = f^*`, :math:`x_i = f^*`.  (17) with ``gamma > 0``: about the *biased*
    equilibrium of :func:`biased_equilibrium` (started from ``p_eq``), whose estimates differ
    from :math:`f^*`: the state includes :math:`\delta p` and the position feedback
    :math:`H_i` (module docstring).  The communication graph is the configured one (for
    ``radius``, the graph of ``p_eq``).
    """
    p = target_configuration(config) if p_eq is None else np.asarray(p_eq, dtype=float)
    gam = float(config.estimator.gamma) if config.estimator.kind == "pi" else 0.0
    alpha = float(config.estimator.alpha) if config.estimator.kind == "ramp" else None
    H = x_bias = None
    if gam > 0.0:
        p, x = biased_equilibrium(config, p)
        f_star = np.asarray(config.reference.waypoints[-1].f, dtype=float)
        x_bias = x - f_star
        H = _hessian_term(x_bias @ np.asarray(config.gains.Gamma, dtype=float).T)
    g = config.gains
    J = moments.dphi(p)
    Kv = np.asarray(g.B) + np.einsum("nki,nkl,nlj->nij", J, np.asarray(g.Delta), J)
    Kx = np.einsum("nki,kl->nil", J, np.asarray(g.Gamma))
    L = _laplacian_at(config, p)
    lam, U = np.linalg.eigh(L)
    adj = np.diag(np.diag(L)) - L
    return Linearisation(Kv, Kx, J, adj, np.diag(L).copy(), lam, U, p,
                         np.asarray(g.Gamma, dtype=float), gam, H, alpha, x_bias)  # fmt: skip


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

    State ``[(δp,) δv, δx, u_{k-1}, ..., u_{k-q-1}, x_{k-1}, ..., x_{k-m}]`` (``δp`` with
    ``gamma > 0``) where the actuation delay is ``act_delay = q T + r`` (``0 <= r < T``; over
    the period the vehicle applies ``u_{k-q-1}`` for ``r`` seconds then ``u_{k-q}``) and
    neighbours' values arrive ``comm_steps = m`` periods late (the agent's own value is
    current).  The estimator integrates :math:`\dot w = -\gamma w - (	ext{held Laplacian
    term})` exactly over the period: :math:`w_{k+1} = e^{-\gamma T}w_k - c\,(\ldots)`,
    :math:`c = (1 - e^{-\gamma T})/\gamma` (:math:`c = T` at :math:`\gamma = 0`), and
    :math:`\delta x = \delta w + J\delta p`.
    """
    n = lin.n
    Kv, Kx, J = lin.blocks()
    npp = 2 * n if lin.with_p else 0
    nv, nx = 2 * n, 5 * n
    q = int(np.floor(act_delay / T + 1e-12))
    r = act_delay - q * T
    if r < 1e-12 * T:
        r = 0.0
    nu_ = q + 1 if r > 0 else q  # held commands needed: u_{k-1}..u_{k-nu_}
    m = int(comm_steps)
    base = npp + nv + nx
    dim = base + nu_ * nv + m * nx
    Phi = np.zeros((dim, dim))
    ip = slice(0, npp)
    iv = slice(npp, npp + nv)
    ix = slice(npp + nv, base)

    def iu(j: int) -> slice:  # u_{k-j}, j >= 1
        a = base + (j - 1) * nv
        return slice(a, a + nv)

    def ixh(j: int) -> slice:  # x_{k-j}, j >= 1
        a = base + nu_ * nv + (j - 1) * nx
        return slice(a, a + nx)

    # u_k as a row operator on the state
    U_k = np.zeros((nv, dim))
    U_k[:, iv] = -Kv
    U_k[:, ix] = -Kx
    if lin.with_p:
        U_k[:, ip] = -lin.H_block()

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
    step_p = T * Vrow + dp  # p(T) - p(0)
    if lin.with_p:
        Prow = np.zeros((nv, dim))
        Prow[:, ip] = np.eye(nv)
        Phi[ip] = Prow + step_p
    # estimator: w integrates -gamma w - (d_i x_i - sum_j a_ij x_j) with the values of the
    # exchange at the sample held (its own included; neighbours' from m periods ago), so
    # x = w + phi(p) moves by that + J (p(T) - p(0))
    g = lin.gamma
    decay = math.exp(-g * T) if g > 0 else 1.0
    c = -math.expm1(-g * T) / g if g > 0 else T
    A5 = np.kron(lin.adj, np.eye(5))
    Xrow = np.zeros((nx, dim))
    Xrow[:, ix] = np.diag(decay - c * np.repeat(lin.deg, 5))
    src = ix if m == 0 else ixh(m)
    Xrow[:, src] += c * A5
    if lin.with_p:  # w = x - J p decays: (1 - e^{-gamma T}) J p_k stays in x
        Xrow[:, ip] += (1.0 - decay) * J
    Phi[ix] = Xrow + J @ step_p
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
