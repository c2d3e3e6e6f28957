r"""Compiled per-sample series of recorded runs (numba, ``cache=True``).

One pass per quantity over ``(T, n, ·)`` arrays, sample by sample, in place of numpy
expressions that each allocate a ``(T, n, 5)`` temporary:

* :func:`run_samples`: a run's positions, velocities and estimates out of the recorder's
  ``(S, N, w)`` batch state (estimator (17): ``x = w + φ(p)``) and its moments ``f`` (1) (the
  mean of φ over agents, summed agent by agent as numpy's mean over that axis: the same bits
  as :func:`hyswarm.moments.swarm_moments`); :func:`hyswarm.simulate._traces` builds the
  trace from it;
* :func:`xi_rows`, :func:`v_rows`, :func:`u_rows`: Ξ (15), V and U (18) (U_P with the weight
  ``P``), the implementation behind :func:`hyswarm.controller.xi`,
  :func:`~hyswarm.controller.V_function`, :func:`~hyswarm.controller.U_function` and
  :func:`~hyswarm.controller.estimator_term` (so the trace's Ψ and ``controller.psi`` are one
  Ψ);
* :func:`scale_rows`: :func:`hyswarm.trace.psi_roundoff_scale`.

The numpy formulas they replaced are their test oracles (``tests/test_series.py``: equal to a
few units in the last place of each quantity's scale on random data).  ``error_model="numpy"``:
a run that blew up gives inf/nan as numpy does, never an exception.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def run_samples(Y, idx, lo, n, pi, p, v, x, f):  # pragma: no cover - compiled
    """Samples ``idx`` of agents ``lo .. lo + n - 1`` of ``Y`` (S, N, w) into ``p``, ``v``
    (T, n, 2), ``x`` (T, n, 5) (``w + φ(p)`` when ``pi``, else ``w``) and ``f`` (T, 5), the mean
    of φ(p) over the agents (the sum from the first agent on, then divided by ``n``)."""
    for s in range(idx.shape[0]):
        r = idx[s]
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        f3 = 0.0
        f4 = 0.0
        for q in range(n):
            i = lo + q
            px = Y[r, i, 0]
            py = Y[r, i, 1]
            ph2 = px * px
            ph3 = px * py
            ph4 = py * py
            p[s, q, 0] = px
            p[s, q, 1] = py
            v[s, q, 0] = Y[r, i, 2]
            v[s, q, 1] = Y[r, i, 3]
            if pi:
                x[s, q, 0] = Y[r, i, 4] + px
                x[s, q, 1] = Y[r, i, 5] + py
                x[s, q, 2] = Y[r, i, 6] + ph2
                x[s, q, 3] = Y[r, i, 7] + ph3
                x[s, q, 4] = Y[r, i, 8] + ph4
            else:
                for c in range(5):
                    x[s, q, c] = Y[r, i, 4 + c]
            if q == 0:
                f0 = px
                f1 = py
                f2 = ph2
                f3 = ph3
                f4 = ph4
            else:
                f0 += px
                f1 += py
                f2 += ph2
                f3 += ph3
                f4 += ph4
        f[s, 0] = f0 / n
        f[s, 1] = f1 / n
        f[s, 2] = f2 / n
        f[s, 3] = f3 / n
        f[s, 4] = f4 / n


@njit(cache=True, error_model="numpy", inline="always")
def _xi(f, fs, G, s):  # pragma: no cover - compiled
    """Ξ = (f - f*)ᵀ Γ (f - f*) of sample ``s``: sum over k of e_k (Γ e)_k."""
    out = 0.0
    for k in range(5):
        g = 0.0
        for m in range(5):
            g += G[k, m] * (f[s, m] - fs[s, m])
        out += (f[s, k] - fs[s, k]) * g
    return out


@njit(cache=True, error_model="numpy")
def xi_rows(f, fs, G, out):  # pragma: no cover - compiled
    """Ξ (15) of every sample: ``f``, ``fs`` (T, 5), ``G`` (5, 5), into ``out`` (T,)."""
    for s in range(f.shape[0]):
        out[s] = _xi(f, fs, G, s)


@njit(cache=True, error_model="numpy")
def v_rows(v, f, fs, G, out):  # pragma: no cover - compiled
    """V = Σ_i |v_i|² + n Ξ (18) of every sample: ``v`` (T, n, 2)."""
    n = v.shape[1]
    for s in range(v.shape[0]):
        kin = 0.0
        for q in range(n):
            kin += v[s, q, 0] * v[s, q, 0] + v[s, q, 1] * v[s, q, 1]
        out[s] = kin + n * _xi(f, fs, G, s)


@njit(cache=True, error_model="numpy")
def u_rows(x, f, P, out):  # pragma: no cover - compiled
    """U = Σ_i |x_i - f|² (18) of every sample, or U_P = Σ_i e_iᵀ P e_i when ``P`` is (5, 5)
    (``P`` of shape (0, 0): the identity); ``x`` (T, n, 5)."""
    weighted = P.shape[0] > 0
    for s in range(x.shape[0]):
        tot = 0.0
        for q in range(x.shape[1]):
            if weighted:
                for a in range(5):
                    g = 0.0
                    for b in range(5):
                        g += P[a, b] * (x[s, q, b] - f[s, b])
                    tot += (x[s, q, a] - f[s, a]) * g
            else:
                for a in range(5):
                    e = x[s, q, a] - f[s, a]
                    tot += e * e
        out[s] = tot


@njit(cache=True, error_model="numpy")
def scale_rows(v, x, f, fs, G, c, P, out):  # pragma: no cover - compiled
    r"""The magnitude of Ψ's terms before cancellation of every sample
    (:func:`hyswarm.trace.psi_roundoff_scale`): Σ|v_i|² + n (|f|+|f*|)ᵀ|Γ||f - f*| +
    c Σ_i (|x_i|+|f|)ᵀ|x_i - f| (``P`` (0, 0)), or Σ_i (|x_i|+|f|)ᵀ|P||x_i - f| (``P`` (5, 5))."""
    n = v.shape[1]
    weighted = P.shape[0] > 0
    for s in range(v.shape[0]):
        kin = 0.0
        for q in range(n):
            kin += v[s, q, 0] * v[s, q, 0] + v[s, q, 1] * v[s, q, 1]
        pot = 0.0
        for k in range(5):
            g = 0.0
            for m in range(5):
                g += abs(G[k, m]) * abs(f[s, m] - fs[s, m])
            pot += (abs(f[s, k]) + abs(fs[s, k])) * g
        est = 0.0
        for q in range(n):
            if weighted:
                for a in range(5):
                    g = 0.0
                    for b in range(5):
                        g += abs(P[a, b]) * abs(x[s, q, b] - f[s, b])
                    est += (abs(x[s, q, a]) + abs(f[s, a])) * g
            else:
                for a in range(5):
                    est += (abs(x[s, q, a]) + abs(f[s, a])) * abs(x[s, q, a] - f[s, a])
        if not weighted:
            est = c * est
        out[s] = kin + n * pot + est
