r"""Per-Laplacian-mode characteristic quasi-polynomials, derived symbolically (sympy).

The margins (:mod:`.margins`) evaluate loop transfer functions numerically
(:meth:`~.linear.Linearisation.actuation_loop`, :meth:`~.linear.Linearisation.comm_loop`);
this module derives, independently, what those functions must be from the per-mode
differential equations, so that a wrong formula in either place is caught by a test
(``tests/test_deployment_quasi.py``).  Sympy stays here; callers get numbers or lambdified
functions.

Estimator alone, one Laplacian mode (a ``d``-regular graph: adjacency eigenvalue
:math:`\mu = d - \lambda`), neighbours' values delayed by :math:`\tau` (:math:`E = e^{-s\tau}`),
input :math:`z` (the agent's own :math:`\phi(p_i)`):

* (17), :math:`\dot w = -\gamma w - d\,x + \mu E x`, :math:`x = w + z`:
  :math:`P(s) + Q(s)E` with :math:`P = s + \gamma + d`, :math:`Q = -\mu`; at :math:`E = 1`,
  :math:`x/z = (s + \gamma)/(s + \gamma + \lambda)`, whose value at :math:`s = 0` is MODEL.md's
  steady bias :math:`\gamma/(\gamma + \lambda)`;
* (14), :math:`(1 + d)\ddot x - \mu E\ddot x = -2\alpha(d\dot x - \mu E\dot x)
  - \alpha^2(dx - \mu E x) + \ddot z`: :math:`P = (1 + d)s^2 + 2\alpha d s + \alpha^2 d`,
  :math:`Q = -\mu(s + \alpha)^2` — a *neutral* quasi-polynomial (:math:`Q` has the degree of
  :math:`P`); at :math:`E = 1` the printed :math:`s^2/((1 + \lambda)s^2 + 2\alpha\lambda s +
  \alpha^2\lambda)`, i.e. :math:`G/(G + \lambda)` with :math:`G = s^2/(s + \alpha)^2`.

Closed loop, one mode of a *homogeneous* swarm (every agent the same ``J``, ``Kv``, ``Kx``,
``H``): :func:`closed_loop_mode_polynomial` is :math:`\det(sI - A(E))` of the mode's state
equations written out here (not the code's transfer functions), with the delay factor
:math:`E` on the delayed channel (the applied command, or the neighbours' values).
"""

from __future__ import annotations

from functools import cache
from typing import Any

__all__ = [
    "closed_loop_mode_polynomial",
    "estimator_mode_quasi_polynomial",
]


@cache
def estimator_mode_quasi_polynomial(kind: str) -> dict[str, Any]:
    """``{"P", "Q", "x_over_z", "symbols"}`` for estimator ``kind`` ('pi' (17) or 'ramp' (14)).

    Derived by solving the mode's Laplace-domain equation for ``x``; ``P + Q E`` is the
    denominator collected in ``E`` (see the module docstring).
    """
    import sympy as sp

    s, d, lam, E, g, a = sp.symbols("s d lambda E gamma alpha")
    x, z = sp.symbols("x z")
    mu = d - lam
    if kind == "pi":
        w = x - z
        eq = sp.Eq(s * w, -g * w - d * x + mu * E * x)
    elif kind == "ramp":
        eq = sp.Eq((1 + d) * s**2 * x - mu * E * s**2 * x,
                   -2 * a * (d * s * x - mu * E * s * x) - a**2 * (d * x - mu * E * x) + s**2 * z)
    else:
        raise ValueError(f"kind must be 'pi' or 'ramp', got {kind!r}")
    sol = sp.solve(eq, x)[0]
    num, den = sp.fraction(sp.together(sol / z))
    den = sp.expand(den)
    P = den.subs(E, 0)  # the E-free part (leading coefficient 1, resp. 1 + d)
    Q = sp.expand((den - P) / E)
    return {"P": sp.factor(P), "Q": sp.factor(Q), "x_over_z": sp.simplify(num / (P + Q * E)),
            "symbols": {"s": s, "d": d, "lambda": lam, "E": E, "gamma": g, "alpha": a}}


def closed_loop_mode_polynomial(kind: str, Kv: Any, Kx: Any, J: Any, *, H: Any = None,
                                gamma: Any = 0, alpha: Any = 1, delay: str = "actuation",
                                d: Any = None, lam: Any = None) -> Any:
    r""":math:`sI - A(E)` of one mode of a homogeneous swarm, a sympy matrix in ``s``, ``E``
    (and ``d``, ``lambda`` unless given); its determinant is the mode's characteristic
    quasi-polynomial (left to the caller: symbolically minutes for (14)'s 12 states,
    numerically microseconds).

    ``kind`` 'pi' (17): state :math:`(\delta p, \delta v, \delta x)`,
    :math:`\dot{\delta p} = \delta v`, :math:`\dot{\delta v} = u^{d}`,
    :math:`u = -H\delta p - K^v\delta v - K^x\delta x`,
    :math:`\dot{\delta x} = \gamma J\delta p + J\delta v - (\gamma + d)\delta x + \mu\,\delta x^{d}`;
    'ramp' (14): state :math:`(\delta v, \delta x, \delta\dot x)`,
    :math:`(1 + d)\ddot{\delta x} - \mu\ddot{\delta x}^{d} = -2\alpha(d\dot{\delta x}
    - \mu\dot{\delta x}^{d}) - \alpha^2(d\delta x - \mu\delta x^{d}) + J\dot{\delta v}`.
    ``delay`` says which channel carries :math:`E` (superscript d): 'actuation' (the applied
    command :math:`u^d = Eu`; neighbours current) or 'comm' (the neighbours' values).
    ``d``, ``lam``: numbers for the degree and the mode (symbols when omitted; numbers keep
    the determinant of (14)'s 12-state mode cheap).
    """
    import sympy as sp

    s, E = sp.symbols("s E")
    d = sp.Symbol("d") if d is None else sp.nsimplify(d)
    lam = sp.Symbol("lambda") if lam is None else sp.nsimplify(lam)
    mu = d - lam
    Kv, Kx, J = sp.Matrix(Kv), sp.Matrix(Kx), sp.Matrix(J)
    Hm = sp.zeros(2, 2) if H is None else sp.Matrix(H)
    g, a = sp.nsimplify(gamma), sp.nsimplify(alpha)
    ea = E if delay == "actuation" else 1
    ec = E if delay == "comm" else 1
    I2, I5 = sp.eye(2), sp.eye(5)
    if kind == "pi":
        # rows: dp' = dv; dv' = ea (-H dp - Kv dv - Kx dx); dx' = g J dp + J dv - (g + d - mu ec) dx
        A = sp.BlockMatrix([
            [sp.zeros(2, 2), I2, sp.zeros(2, 5)],
            [-ea * Hm, -ea * Kv, -ea * Kx],
            [g * J, J, -(g + d - mu * ec) * I5],
        ]).as_explicit()
    elif kind == "ramp":
        vdot = ea * (-Kv).row_join(-Kx).row_join(sp.zeros(2, 5))  # (v, x, xd) -> v'
        c0 = 1 + d - mu * ec
        xdd = (sp.zeros(5, 2).row_join(-(a**2) * (d - mu * ec) * I5).row_join(
            -2 * a * (d - mu * ec) * I5) + J * vdot) / c0
        A = sp.Matrix.vstack(vdot, sp.zeros(5, 7).row_join(I5), xdd)
    else:
        raise ValueError(f"kind must be 'pi' or 'ramp', got {kind!r}")
    n = A.shape[0]
    return s * sp.eye(n) - A
