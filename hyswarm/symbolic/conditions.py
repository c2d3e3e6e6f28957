"""The derived sufficient condition for the decrease claim (19), in plain numpy.

No sympy here: this module is imported by the certificate and validation code.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "delta_lower_bound",
    "delta_threshold",
    "psi_condition_margin",
    "psi_condition_matrix",
]


def _as_square(a: ArrayLike, name: str, k: int) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.ndim < 2 or arr.shape[-2:] != (k, k):
        raise ValueError(f"{name}: expected shape (..., {k}, {k}), got {arr.shape}")
    return arr


def psi_condition_matrix(
    Delta: ArrayLike, Gamma: ArrayLike, nu: float, lam2: float, eps: float
) -> NDArray[np.float64]:
    r"""Block matrix whose positive semidefiniteness makes claim (19) hold.

    Derivation (re-done symbolically in ``hyswarm prove``, obligation ``eq19.condition``).
    With law (16), estimator (17) with :math:`\gamma = 0`, constant :math:`f^*` and
    :math:`\sum_i e_i = 0` (i.e. :math:`\sum_i w_i(0) = 0`), writing
    :math:`y_i = D\phi(p_i)\dot p_i` and :math:`M = (1+\nu)I - \Gamma`,

    .. math::

        \dot\Psi = -\sum_i \dot p_i^T(B_i + B_i^T)\dot p_i - 2\sum_i y_i^T\Delta_i y_i
                   - 2(1+\nu)\, e^T (L\otimes I_5) e + 2\sum_i e_i^T M y_i .

    Since :math:`e^T(L\otimes I)e \ge \lambda_2 |e|^2` when :math:`\sum_i e_i = 0`,

    .. math::

        \dot\Psi + \sum_i\left[\dot p_i^T(B_i+B_i^T)\dot p_i + \nu\epsilon|e_i|^2\right]
        \le -\sum_i \begin{bmatrix} y_i \\ e_i\end{bmatrix}^T Q_i
                    \begin{bmatrix} y_i \\ e_i\end{bmatrix},\qquad
        Q_i = \begin{bmatrix} 2\Delta_i & -M^T \\ -M & (2(1+\nu)\lambda_2 - \nu\epsilon) I_5
              \end{bmatrix},

    so :math:`Q_i \succeq 0` for every agent is sufficient (not necessary: :math:`y_i` only
    ranges over the column space of :math:`D\phi(p_i)`) for (19).  With
    :math:`c = 2(1+\nu)\lambda_2 - \nu\epsilon > 0` the Schur complement gives exactly
    :math:`\Delta_i \succeq M^T M / (2c)` (:func:`delta_threshold`); the threshold grows with
    :math:`\epsilon`, so it is weakest as :math:`\epsilon \to 0`:
    :math:`\Delta_i \succeq M^T M / (4(1+\nu)\lambda_2)`.  The form
    :math:`M^T M/(2\epsilon)` is the case :math:`\epsilon = 2\lambda_2`, stricter by the
    factor :math:`1+\nu`.

    Parameters
    ----------
    Delta : array_like, shape (..., 5, 5)
        Symmetric damping gains :math:`\Delta_i` of law (16), one per agent or a single one.
    Gamma : array_like, shape (5, 5)
        Symmetric weight of the potential (15).
    nu : float
        :math:`\nu > 0` of (18).
    lam2 : float
        Algebraic connectivity :math:`\lambda_2(L)` of the communication graph.
    eps : float
        :math:`\epsilon > 0` of (19).

    Returns
    -------
    ndarray, shape (..., 10, 10)
        :math:`Q_i` for each agent (leading axes of ``Delta``).
    """
    D = _as_square(Delta, "Delta", 5)
    G = _as_square(Gamma, "Gamma", 5)
    M = (1.0 + nu) * np.eye(5) - G
    lead = D.shape[:-2]
    Q = np.zeros((*lead, 10, 10))
    Q[..., :5, :5] = 2.0 * D
    Q[..., :5, 5:] = -M.T
    Q[..., 5:, :5] = -M
    Q[..., 5:, 5:] = (2.0 * (1.0 + nu) * lam2 - nu * eps) * np.eye(5)
    return Q


def psi_condition_margin(
    Delta: ArrayLike, Gamma: ArrayLike, nu: float, lam2: float, eps: float
) -> float:
    """Smallest eigenvalue over agents of :func:`psi_condition_matrix` (>= 0: condition holds)."""
    Q = psi_condition_matrix(Delta, Gamma, nu, lam2, eps)
    Qs = 0.5 * (Q + np.swapaxes(Q, -1, -2))
    return float(np.min(np.linalg.eigvalsh(Qs)))


def delta_lower_bound(Gamma: ArrayLike, nu: float, eps: float) -> NDArray[np.float64]:
    r""":math:`M^T M / (2\epsilon)`, :math:`M = (1+\nu)I - \Gamma`: the Schur-complement bound
    on :math:`\Delta_i` when :math:`\epsilon = 2\lambda_2` (claim (19), obligation ``eq19.condition``)."""
    G = _as_square(Gamma, "Gamma", 5)
    M = (1.0 + nu) * np.eye(5) - G
    return (M.T @ M) / (2.0 * eps)


def delta_threshold(
    Gamma: ArrayLike, nu: float, lam2: float, eps: float = 0.0
) -> NDArray[np.float64]:
    r"""The exact threshold of :func:`psi_condition_matrix` on :math:`\Delta_i`.

    For :math:`c = 2(1+\nu)\lambda_2 - \nu\epsilon > 0`, :math:`Q_i \succeq 0` iff
    :math:`\Delta_i \succeq M^T M / (2c)`, :math:`M = (1+\nu)I - \Gamma` (Schur complement,
    derived in obligation ``eq19.condition``).  ``eps = 0`` (the default) is the limit
    :math:`\epsilon \to 0`, the weakest form :math:`M^T M / (4(1+\nu)\lambda_2)`: at that
    threshold :math:`\dot\Psi \le -\sum_i v_i^T(B_i + B_i^T)v_i`; (19) with some
    :math:`\epsilon > 0` needs :math:`\Delta_i` above it in the directions where
    :math:`M^T M \ne 0`.

    Raises
    ------
    ValueError
        If :math:`c \le 0` (then no :math:`\Delta_i` satisfies the condition unless M = 0).
    """
    G = _as_square(Gamma, "Gamma", 5)
    c = 2.0 * (1.0 + nu) * lam2 - nu * eps
    if not c > 0:
        raise ValueError(f"eps: need 2(1+nu) lambda2 - nu eps > 0, got {c!r}")
    M = (1.0 + nu) * np.eye(5) - G
    return (M.T @ M) / (2.0 * c)
