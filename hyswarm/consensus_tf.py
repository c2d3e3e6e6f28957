r"""Transfer functions of the consensus estimators (13), (14), (17) with python-control.

For an undirected graph :math:`L = \sum_k \lambda_k P_k` (section 4) every
estimator acts mode by mode.  With input ``z`` (``z_i = phi(p_i)``), estimate
``x`` and error :math:`e = x - \tfrac1n \mathbf 1\mathbf 1^T z`, the mode-``k``
transfer functions (derived from the ODEs, zero initial state) are

============  =============================================  ==============================
estimator     :math:`h^{xz}_k(s)`                            :math:`h^{ez}_k(s)` (``k > 1``)
============  =============================================  ==============================
(13)          :math:`s/(s+\lambda_k)`                        same
(14)          :math:`s^2/((1+\lambda_k)s^2+2\alpha\lambda_k s+\alpha^2\lambda_k)`   same
(17)          :math:`(s+\gamma)/(s+\gamma+\lambda_k)`        same
============  =============================================  ==============================

and :math:`h^{xz}_1 = 1`, :math:`h^{ez}_1 = 0` (mode 1 is the mean, :math:`\lambda_1 = 0`).
(14)'s entry is the paper's :math:`G(GI+L)^{-1}` with :math:`G = s^2/(s+\alpha)^2`;
the tests check it against the ODE of :mod:`hyswarm.consensus`.

Steady-state errors come from the final-value theorem applied to a unit input of
order ``m`` (step ``m=0``: :math:`Z=1/s`; ramp ``m=1``: :math:`Z=1/s^2`;
parabola ``t^2/2``, ``m=2``: :math:`Z=1/s^3`):
:math:`e_\infty = \lim_{s\to0} s\,h(s)\,s^{-(m+1)}`, computed from the
polynomial coefficients (:func:`final_value`) -- valid only when the poles are
in the open left half-plane, which :func:`final_value` checks.  A pure-numpy
closed form (:func:`steady_error_closed_form`) gives the same numbers fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError

if TYPE_CHECKING:  # python-control is imported where a TF or a state space is built (~1 s)
    import control

Array = NDArray[np.float64]

__all__ = [
    "TF_KINDS",
    "INPUT_CLASSES",
    "mode_tf",
    "mode_poles",
    "closed_form_poles",
    "network_ss",
    "final_value",
    "steady_errors",
    "steady_error_closed_form",
    "TrackingResult",
    "tracking_class",
]

#: Estimators with an input: (13) "dynamic", (14) "ramp", (17) "pi".
TF_KINDS = ("dynamic", "ramp", "pi")
#: Polynomial input classes in order of degree.
INPUT_CLASSES = ("step", "ramp", "parabola")


def _check(kind: str, alpha: float, gamma: float) -> None:
    if kind not in TF_KINDS:
        raise ConfigError("estimator.kind", f"expected one of {TF_KINDS}, got {kind!r}")
    if kind == "ramp" and not (np.isfinite(alpha) and alpha > 0):
        raise ConfigError("estimator.alpha", f"expected alpha > 0 for (14), got {alpha!r}")
    if kind == "pi" and not (np.isfinite(gamma) and gamma >= 0):
        raise ConfigError("estimator.gamma", f"expected gamma >= 0 for (17), got {gamma!r}")


def _num_den(lam: float, kind: str, alpha: float, gamma: float) -> tuple[list[float], list[float]]:
    if kind == "dynamic":
        return [1.0, 0.0], [1.0, lam]
    if kind == "ramp":
        return [1.0, 0.0, 0.0], [1.0 + lam, 2.0 * alpha * lam, alpha * alpha * lam]
    return [1.0, gamma], [1.0, gamma + lam]


def mode_tf(
    lam: float,
    kind: str,
    *,
    alpha: float = 1.0,
    gamma: float = 0.0,
    which: str = "ez",
) -> control.TransferFunction:
    r"""Transfer function of one Laplacian mode (eigenvalue ``lam``).

    ``which="xz"``: input -> estimate; ``which="ez"``: input -> error (zero for
    the mean mode ``lam == 0``).  See the module docstring for the formulas.
    """
    import control

    _check(kind, alpha, gamma)
    if which not in ("xz", "ez"):
        raise ConfigError("which", f"expected 'xz' or 'ez', got {which!r}")
    lam = float(lam)
    if lam == 0.0:
        return control.tf([1.0 if which == "xz" else 0.0], [1.0])
    num, den = _num_den(lam, kind, alpha, gamma)
    return control.tf(num, den)


def mode_poles(lam: float, kind: str, *, alpha: float = 1.0, gamma: float = 0.0) -> Array:
    """Poles of the mode-``lam`` error transfer function, from python-control."""
    return np.sort_complex(np.asarray(mode_tf(lam, kind, alpha=alpha, gamma=gamma).poles()))


def closed_form_poles(lam: ArrayLike, *, alpha: float) -> NDArray[np.complex128]:
    r"""Roots of :math:`(1+\lambda)s^2 + 2\alpha\lambda s + \alpha^2\lambda` (14), in closed form.

    The discriminant is :math:`-4\alpha^2\lambda`, so for :math:`\lambda > 0` the roots
    are :math:`s = \alpha(-\lambda \pm i\sqrt\lambda)/(1+\lambda)`: always complex, with
    damping ratio :math:`\sqrt{\lambda/(1+\lambda)}`.  Returns shape ``(..., 2)``,
    ``[-, +]`` imaginary part order.
    """
    lam_a = np.asarray(lam, dtype=np.float64)
    re = -alpha * lam_a / (1.0 + lam_a)
    im = alpha * np.sqrt(lam_a) / (1.0 + lam_a)
    return np.stack([re - 1j * im, re + 1j * im], axis=-1)


def _eigh(L: Any) -> tuple[Array, Array]:
    m = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=np.float64)
    w, v = np.linalg.eigh(m)
    return w, v


def network_ss(
    L: Any,
    kind: str,
    *,
    alpha: float = 1.0,
    gamma: float = 0.0,
    which: str = "xz",
    zero_tol: float = 1e-9,
) -> control.StateSpace:
    r"""Whole-network MIMO system (n inputs ``z``, n outputs ``x`` or ``e``) as a StateSpace.

    Built from the modal decomposition :math:`H = V\,\mathrm{diag}(h_k)\,V^T`
    (``V`` orthonormal eigenvectors of ``L``, dense, so meant for small ``n``):
    block-diagonal modal realisations, ``B = blkdiag(B_k) V^T``, ``C = V blkdiag(C_k)``,
    ``D = V diag(D_k) V^T``.  Eigenvalues below ``zero_tol`` count as the mean
    mode.  For ``which="ez"`` the mean mode contributes nothing, so
    ``H_ez = H_xz - 11^T/n`` (section 4).
    """
    import control

    _check(kind, alpha, gamma)
    lam, V = _eigh(L)
    n = lam.size
    As, Bs, Cs, Ds = [], [], [], []
    for lk in lam:
        lk = 0.0 if abs(lk) < zero_tol else float(lk)
        if lk == 0.0:
            As.append(np.zeros((0, 0)))
            Bs.append(np.zeros((0, 1)))
            Cs.append(np.zeros((1, 0)))
            Ds.append(1.0 if which == "xz" else 0.0)
            continue
        sk = control.ss(mode_tf(lk, kind, alpha=alpha, gamma=gamma, which="xz"))
        As.append(np.asarray(sk.A))
        Bs.append(np.asarray(sk.B))
        Cs.append(np.asarray(sk.C))
        Ds.append(float(np.asarray(sk.D).item()))
    from scipy.linalg import block_diag

    A = block_diag(*As) if any(a.size for a in As) else np.zeros((0, 0))
    nx = A.shape[0]
    Bb = np.zeros((nx, n))
    Cb = np.zeros((n, nx))
    r = 0
    for k in range(n):
        q = As[k].shape[0]
        Bb[r : r + q, k] = Bs[k][:, 0]
        Cb[k, r : r + q] = Cs[k][0, :]
        r += q
    B = Bb @ V.T
    C = V @ Cb
    D = V @ np.diag(Ds) @ V.T
    if nx == 0:
        return control.ss([], [], [], D)
    return control.ss(A, B, C, D)


def final_value(h: control.TransferFunction, order: int, *, stab_tol: float = 0.0) -> float:
    r"""Final-value theorem for a unit polynomial input of the given order.

    :math:`e_\infty = \lim_{s\to 0} s\,h(s)/s^{m+1} = \lim_{s\to0} h(s)/s^m`, evaluated
    from the lowest-order non-zero coefficients of numerator and denominator:
    with ``r`` zeros and ``q`` poles at the origin, the limit is ``0`` when
    ``r - q > m``, the coefficient ratio when ``r - q == m`` and ``inf`` when
    ``r - q < m``.  Returns ``nan`` when ``h`` has a pole with real part
    ``>= -stab_tol`` other than at the origin (the theorem does not apply).
    """
    return _final_value(h.num[0][0], h.den[0][0], order, stab_tol=stab_tol)


def _final_value(num_in: Any, den_in: Any, order: int, *, stab_tol: float = 0.0) -> float:
    """:func:`final_value` of the transfer function ``num/den`` (coefficients, highest first)."""
    num = np.atleast_1d(np.squeeze(np.asarray(num_in, dtype=np.float64)))
    den = np.atleast_1d(np.squeeze(np.asarray(den_in, dtype=np.float64)))
    if not np.any(num != 0):
        return 0.0
    rz = int(np.argmax(num[::-1] != 0))  # trailing zero coefficients = zeros at s = 0
    rq = int(np.argmax(den[::-1] != 0))  # ... = poles at s = 0, counted exactly, not by roots
    poles = np.roots(den[: den.size - rq])
    if np.any(poles.real >= -stab_tol):
        return float("nan")
    excess = rz - rq - int(order)
    if excess > 0:
        return 0.0
    if excess < 0:
        return float("inf")
    return float(num[::-1][rz] / den[::-1][rq])


def steady_errors(
    lam: float, kind: str, *, alpha: float = 1.0, gamma: float = 0.0
) -> dict[str, float]:
    """Steady mode-``lam`` error for unit step, ramp and parabola inputs (via :func:`final_value`)."""
    h = mode_tf(lam, kind, alpha=alpha, gamma=gamma, which="ez")
    return {c: final_value(h, m) for m, c in enumerate(INPUT_CLASSES)}


def steady_error_closed_form(
    lam: ArrayLike, kind: str, order: int, *, alpha: float = 1.0, gamma: float = 0.0
) -> Array:
    r"""Pure-numpy steady error per mode for a unit input of ``order`` (0, 1, 2).

    ==========  ============================  ==========  ====================
    estimator   step                          ramp        parabola
    ==========  ============================  ==========  ====================
    (13)        0                             1/λ         inf
    (14)        0                             0           1/(α²λ)
    (17) γ=0    0                             1/λ         inf
    (17) γ>0    γ/(γ+λ)                       inf         inf
    ==========  ============================  ==========  ====================

    Mean mode (``lam == 0``) -> 0.  Vectorised over ``lam``.
    """
    _check(kind, alpha, gamma)
    lam_a = np.asarray(lam, dtype=np.float64)
    pos = lam_a > 0
    safe = np.where(pos, lam_a, 1.0)
    inf = np.full_like(safe, np.inf)
    if kind == "pi" and gamma > 0:
        table = [gamma / (gamma + safe), inf, inf]
    elif kind in ("dynamic", "pi"):
        table = [np.zeros_like(safe), 1.0 / safe, inf]
    else:
        table = [np.zeros_like(safe), np.zeros_like(safe), 1.0 / (alpha * alpha * safe)]
    if order not in (0, 1, 2):
        raise ConfigError("order", f"expected 0 (step), 1 (ramp) or 2 (parabola), got {order!r}")
    return np.where(pos, table[order], 0.0)


@dataclass(frozen=True)
class TrackingResult:
    """Which polynomial inputs an estimator tracks on a graph, and the steady errors.

    ``tracked`` is the highest class of :data:`INPUT_CLASSES` tracked with zero
    steady error by every mode (``"none"`` if not even steps; ``"untracked"``
    when the graph is disconnected and the FVT fails).  ``per_mode[c]`` is the
    steady error per non-mean mode for a unit input of class ``c`` in that
    mode; ``worst[c]`` its maximum (attained on ``lambda_2`` for these
    estimators).  ``eigenvalues`` are the non-mean eigenvalues used.
    """

    kind: str
    tracked: str
    eigenvalues: Array
    per_mode: dict[str, Array]
    worst: dict[str, float]
    connected: bool


def tracking_class(
    L_or_eigenvalues: Any,
    kind: str,
    *,
    alpha: float = 1.0,
    gamma: float = 0.0,
    method: str = "tf",
    zero_tol: float = 1e-9,
) -> TrackingResult:
    r"""Input class tracked with zero steady error, and the steady error otherwise.

    Parameters
    ----------
    L_or_eigenvalues : Laplacian (sparse/dense (n, n)) or 1-D array of its eigenvalues
    kind : {"dynamic", "ramp", "pi"}
    method : {"tf", "closed"}, keyword-only
        ``"tf"`` applies :func:`final_value` to each mode TF's coefficients (those
        :func:`mode_tf` gives python-control; the same numbers, tested);
        ``"closed"`` uses :func:`steady_error_closed_form` (fast, numpy only).

    Notes
    -----
    A disconnected graph has a second zero eigenvalue: that mode's error TF is
    ``h(s)`` with ``lambda = 0`` treated as a mean mode of its component, i.e. the
    estimate of that component never learns the other component's input.  The
    result then reports ``connected=False`` and ``tracked="untracked"``.
    """
    _check(kind, alpha, gamma)
    arr = L_or_eigenvalues
    if sp.issparse(arr) or (np.ndim(arr) == 2):
        lam = np.linalg.eigvalsh(arr.toarray() if sp.issparse(arr) else np.asarray(arr, float))
    else:
        lam = np.sort(np.asarray(arr, dtype=np.float64).ravel())
    zero = np.abs(lam) < zero_tol
    connected = int(zero.sum()) == 1
    modes = lam[~zero]
    if method not in ("tf", "closed"):
        raise ConfigError("method", f"expected 'tf' or 'closed', got {method!r}")
    per: dict[str, Array] = {}
    for m, c in enumerate(INPUT_CLASSES):
        if method == "closed":
            per[c] = steady_error_closed_form(modes, kind, m, alpha=alpha, gamma=gamma)
        else:  # the coefficients mode_tf hands to python-control, without building the TF
            per[c] = np.array(
                [0.0 if lk == 0 else _final_value(*_num_den(float(lk), kind, alpha, gamma), m)
                 for lk in modes]  # fmt: skip
            )
    worst = {c: float(np.max(v)) if v.size else 0.0 for c, v in per.items()}
    if not connected:
        tracked = "untracked"
    else:
        tracked = "none"
        for c in INPUT_CLASSES:
            if worst[c] == 0.0:
                tracked = c
            else:
                break
    return TrackingResult(kind, tracked, modes, per, worst, connected)
