r"""Moment statistics of a planar swarm (section 3 of the paper).

The moment generating function (2) is

.. math:: \phi(p) = [x,\; y,\; x^2,\; xy,\; y^2]^T,

and the swarm moments (1) are :math:`f(p) = \frac1n \sum_i \phi(p_i)`, in the
order ``[mu_x, mu_y, M2x, Mxy, M2y]`` used everywhere in hyswarm.

Shape variables are the centre :math:`\mu`, the orientation :math:`\theta` and
the relative second moments :math:`a_1, a_2` (5)-(7).  The map shape ->
moments is (9), which the audit (``hyswarm prove``) confirms symbolically.  The
printed inverse (10)-(12) is **not** used: (11) and (12) carry typesetting
errors (``sin^2`` where ``sin 2θ`` is meant, and in (12) a wrong sign on
``μx μy``), and (10) recovers θ only on (-π/4, π/4) because it uses ``atan``.
:func:`shape_from_moments` diagonalises the covariance instead.

Canonical form of the inverse map (the map is not injective:
``(θ + π/2, a2, a1)`` and ``(θ + π, a1, a2)`` give the same moments):

* ``a1 >= a2`` — ``a1`` is the variance along the major axis;
* ``θ ∈ (-π/2, π/2]`` is the angle of the major axis;
* ``θ = 0`` when the covariance is isotropic (``a1 - a2 <= ISOTROPY_RTOL * (a1 + a2)``),
  where the orientation is undefined.

All functions are vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ISOTROPY_RTOL",
    "covariance",
    "dphi",
    "hessian_terms",
    "moments_from_shape",
    "phi",
    "phi_ddot",
    "realisability_margin",
    "relative_coordinates",
    "shape_from_moments",
    "spanning_rectangle",
    "swarm_moments",
]

ISOTROPY_RTOL = 1e-12
"""Relative gap ``(a1 - a2)/(a1 + a2)`` under which θ is reported as 0."""

Array = NDArray[np.float64]


def _as_points(p: ArrayLike, name: str = "p") -> Array:
    arr = np.asarray(p, dtype=float)
    if arr.shape[-1:] != (2,):
        raise ValueError(f"{name}: expected an array of shape (..., 2), got shape {arr.shape}")
    return arr


def phi(p: ArrayLike) -> Array:
    """Moment generating function (2): ``(..., 2) -> (..., 5)``."""
    p = _as_points(p)
    x, y = p[..., 0], p[..., 1]
    return np.stack([x, y, x * x, x * y, y * y], axis=-1)


def dphi(p: ArrayLike) -> Array:
    r"""Jacobian :math:`D\phi(p)` of (2): ``(..., 2) -> (..., 5, 2)``."""
    p = _as_points(p)
    x, y = p[..., 0], p[..., 1]
    out = np.zeros(p.shape[:-1] + (5, 2))
    out[..., 0, 0] = 1.0
    out[..., 1, 1] = 1.0
    out[..., 2, 0] = 2.0 * x
    out[..., 3, 0] = y
    out[..., 3, 1] = x
    out[..., 4, 1] = 2.0 * y
    return out


def hessian_terms(v: ArrayLike) -> Array:
    r"""The velocity-quadratic part of :math:`\ddot\phi`: :math:`[v^T H_k v]_k`.

    :math:`\frac{d^2}{dt^2}\phi(p) = D\phi(p)\,\ddot p + [0, 0, 2v_x^2, 2v_xv_y, 2v_y^2]`.
    """
    v = _as_points(v, "v")
    vx, vy = v[..., 0], v[..., 1]
    z = np.zeros_like(vx)
    return np.stack([z, z, 2.0 * vx * vx, 2.0 * vx * vy, 2.0 * vy * vy], axis=-1)


def phi_ddot(p: ArrayLike, v: ArrayLike, a: ArrayLike) -> Array:
    """Second time derivative of φ(p(t)) given position, velocity and acceleration."""
    a = _as_points(a, "a")
    return np.einsum("...kj,...j->...k", dphi(p), a) + hessian_terms(v)


def swarm_moments(p: ArrayLike) -> Array:
    """Swarm moments (1): the mean of φ over agents, ``(..., n, 2) -> (..., 5)``."""
    return phi(p).mean(axis=-2)


def moments_from_shape(mu: ArrayLike, theta: ArrayLike, a1: ArrayLike, a2: ArrayLike) -> Array:
    r"""Shape variables -> moments, eq. (9).

    .. math::
        M_{2x} &= \tfrac12\,(2\mu_x^2 + a_1 + a_2 + (a_1 - a_2)\cos 2\theta) \\
        M_{2y} &= \tfrac12\,(2\mu_y^2 + a_1 + a_2 - (a_1 - a_2)\cos 2\theta) \\
        M_{xy} &= \mu_x\mu_y + (a_1 - a_2)\sin\theta\cos\theta

    Returns ``[mu_x, mu_y, M2x, Mxy, M2y]`` broadcast over the inputs' leading axes.
    """
    mu = _as_points(mu, "mu")
    th = np.asarray(theta, dtype=float)
    a1 = np.asarray(a1, dtype=float)
    a2 = np.asarray(a2, dtype=float)
    mx, my = mu[..., 0], mu[..., 1]
    c2 = np.cos(2.0 * th)
    d = a1 - a2
    m2x = 0.5 * (2.0 * mx * mx + a1 + a2 + d * c2)
    m2y = 0.5 * (2.0 * my * my + a1 + a2 - d * c2)
    mxy = mx * my + d * np.sin(th) * np.cos(th)
    return np.stack(np.broadcast_arrays(mx, my, m2x, mxy, m2y), axis=-1)


def covariance(f: ArrayLike) -> Array:
    """Covariance implied by moments ``f``: ``(..., 5) -> (..., 2, 2)``."""
    f = np.asarray(f, dtype=float)
    if f.shape[-1:] != (5,):
        raise ValueError(f"f: expected an array of shape (..., 5), got shape {f.shape}")
    mx, my, m2x, mxy, m2y = (f[..., k] for k in range(5))
    cxx = m2x - mx * mx
    cxy = mxy - mx * my
    cyy = m2y - my * my
    return np.stack([np.stack([cxx, cxy], -1), np.stack([cxy, cyy], -1)], -2)


def realisability_margin(f: ArrayLike) -> Array:
    """Smallest eigenvalue of the covariance implied by ``f``.

    A target ``f*`` is realisable by some swarm (of at least 2 agents) iff this
    is ``>= 0``; its magnitude is the margin reported by the checks.
    """
    return np.asarray(np.linalg.eigvalsh(covariance(f))[..., 0], dtype=float)


def shape_from_moments(f: ArrayLike) -> tuple[Array, Array, Array, Array]:
    """Moments -> shape variables ``(mu, theta, a1, a2)`` in the canonical form.

    Diagonalises the covariance in closed form (the printed (10)-(12) are not
    used; see the module docstring).  ``a1 >= a2``, ``θ ∈ (-π/2, π/2]``, ``θ = 0``
    for an isotropic covariance.  Unrealisable ``f`` (indefinite covariance)
    yields ``a2 < 0``; callers that need a realisable target check
    :func:`realisability_margin` first.
    """
    c = covariance(f)
    f = np.asarray(f, dtype=float)
    mu = f[..., 0:2].copy()
    cxx, cxy, cyy = c[..., 0, 0], c[..., 0, 1], c[..., 1, 1]
    mean = 0.5 * (cxx + cyy)
    rad = 0.5 * np.hypot(cxx - cyy, 2.0 * cxy)
    a1 = mean + rad
    a2 = mean - rad
    theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    theta = np.where(theta <= -np.pi / 2, theta + np.pi, theta)
    iso = (a1 - a2) <= ISOTROPY_RTOL * np.maximum(np.abs(a1 + a2), np.finfo(float).tiny)
    theta = np.where(iso, 0.0, theta)
    return mu, np.asarray(theta, dtype=float), np.asarray(a1), np.asarray(a2)


def _rotation(theta: ArrayLike) -> Array:
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def relative_coordinates(p: ArrayLike, mu: ArrayLike, theta: float) -> Array:
    r"""Relative coordinates (5): :math:`[x^{rel}, y^{rel}]^T = R(\theta)^T (p - \mu)`."""
    p = _as_points(p)
    r = _rotation(theta)
    return np.einsum("ji,...j->...i", r, p - np.asarray(mu, dtype=float))


def spanning_rectangle(mu: ArrayLike, theta: float, a1: float, a2: float, n: int) -> Array:
    r"""Corners of the spanning rectangle (8), shape ``(4, 2)``.

    Centred at μ, rotated by θ, half-sides :math:`\sqrt{n a_1}` and
    :math:`\sqrt{n a_2}`.  The bound holds because
    :math:`n a_1 = \sum_i (x_i^{rel})^2 \ge (x_j^{rel})^2` for every agent ``j``.
    """
    hx, hy = np.sqrt(n * a1), np.sqrt(n * a2)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return np.asarray(mu, dtype=float) + local @ _rotation(theta).T
