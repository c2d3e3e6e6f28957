"""Reproduce the paper's Figures 1-2: dynamic consensus (13) vs ramp-tracking consensus (14).

25 agents on a path graph, a ramp on the centre of mass with a1, a2 held constant and
the second moments from (9) (scenario ``sims/paper_fig1_2.toml``).  Plotted: the
minimum and maximum over agents of the estimation error of mu_x and mu_y, (13)
dotted, (14) solid.  Two drives of the agents:

* **closed loop** (the paper's setting): the agents follow law (16) under
  ``hyswarm.simulate`` with estimator (13), then with (14).
* **prescribed**: each agent's position is a fixed formation offset (covariance
  exactly diag(a1, a2)) plus the reference centre mu*(t), fed to
  ``hyswarm.consensus.run_estimator``; the kinks of the piecewise-linear
  reference are applied exactly (for (14) the jump of z' at a kink is an impulse
  in z'', which makes xdot jump by (I+L)^{-1} dz').

Printed: the max error of each estimator over the last quarter of the ramp and its
prediction.  Prescribed drive: the ramp is common to all agents, so the final-value
theorem gives zero steady error for both estimators (mode k carries no slope) and the
prediction is the modal decay of the initial offsets.  Closed loop: the recorded input
replayed through hyswarm.consensus (the linear map fixed by the transfer function).

Run: ``MPLBACKEND=Agg python sims/fig1_2_consensus.py [--t-end 60] [--out reports]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

from hyswarm import consensus, consensus_tf, graphs, load_config, moments

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "paper_fig1_2.toml"


def _offsets(n: int, a1: float, a2: float, seed: int) -> np.ndarray:
    """n planar offsets with zero mean and covariance exactly diag(a1, a2)."""
    o = np.random.default_rng(seed).standard_normal((n, 2))
    o -= o.mean(0)
    c = o.T @ o / n
    w, v = np.linalg.eigh(c)
    o = o @ v @ np.diag(w**-0.5) @ v.T  # whiten: covariance I
    return o * np.sqrt([a1, a2])


def prescribed(cfg, L, t_end: float, dt: float):
    """Rigid formation riding on the reference centre; returns {kind: (t, e)}."""
    wps = cfg.reference.waypoints
    n = cfg.swarm.n
    a1, a2 = wps[0].a1, wps[0].a2
    off = _offsets(n, a1, a2, seed=1)
    knots = sorted({0.0, t_end, *[w.t for w in wps if 0.0 < w.t < t_end]})

    def mu(t):
        return np.asarray(cfg.reference.f_star(t))[:2]

    def vel(ta, tb):  # slope of mu on (ta, tb)
        return (mu(tb) - mu(ta)) / (tb - ta)

    out = {}
    for kind in ("dynamic", "ramp"):
        ts, es = [], []
        x0 = xd0 = None
        zd_prev_end = np.zeros((n, 5))
        for ta, tb in zip(knots[:-1], knots[1:], strict=True):
            v = vel(ta, tb)
            base = mu(ta)

            def z(t, base=base, v=v, ta=ta):
                p = off + base + v * (t - ta)
                return moments.phi(p)

            def zd(t, base=base, v=v, ta=ta):
                p = off + base + v * (t - ta)
                return np.einsum("nij,j->ni", moments.dphi(p), v)

            def zdd(t, v=v):
                return np.broadcast_to(moments.hessian_terms(v), (n, 5)).copy()

            if x0 is not None and kind == "ramp":
                # impulse in z'' at the kink: xdot jumps by (I+L)^-1 (z'(ta+) - z'(ta-))
                xd0 = xd0 + consensus.RampSolver(L).solve(zd(0.0 + ta) - zd_prev_end, L)
            run = consensus.run_estimator(
                kind,
                L,
                lambda t, z=z, ta=ta: z(t + ta),
                lambda t, zd=zd, ta=ta: zd(t + ta),
                lambda t, zdd=zdd: zdd(t),
                t_end=tb - ta,
                dt=dt,
                alpha=cfg.estimator.alpha,
                x0=x0,
                xdot0=xd0,
            )
            ts.append(run.t + ta)
            es.append(run.e)
            x0 = run.x[-1]
            xd0 = run.xdot[-1] if run.xdot is not None else None
            zd_prev_end = zd(tb)
        out[kind] = (np.concatenate(ts), np.concatenate(es))
    out["offsets"] = off
    return out


def _prescribed_prediction(o, lam, V, alpha, kind, tw):
    """Max over agents of the predicted mu error on the times ``tw`` (prescribed drive).

    The rigid formation's ramp is common to all agents (mode 1 only), so the final-value
    theorem predicts zero steady error for both estimators; what remains is the decay of
    the initial offsets o_k (x(0) = z(0), xdot(0) = zdot(0)) through each mode's poles:
    (13) e_k = o_k exp(-lambda_k t); (14) e_k from (1+l) e'' + 2 a l e' + a^2 l e = 0.
    """
    from scipy.linalg import expm

    if tw.size == 0:
        return float("nan")
    ok = V.T @ o
    modes = np.zeros((tw.size, lam.size))
    for k in range(1, lam.size):
        lk = lam[k]
        if kind == "dynamic":
            modes[:, k] = ok[k] * np.exp(-lk * tw)
        else:
            M = np.array([[0.0, 1.0], [-(alpha**2) * lk / (1 + lk), -2 * alpha * lk / (1 + lk)]])
            modes[:, k] = [(expm(M * t) @ np.array([ok[k], 0.0]))[0] for t in tw]
    return float(np.max(np.abs(modes @ V.T)))


def _replay(tr, L, kind, alpha, comp, tw):
    """Replay the recorded closed-loop input z = phi(p(t)) through hyswarm.consensus.

    The estimator is linear in z, so given the input the error is fixed by the
    transfer function (tests/test_consensus_tf.py checks consensus.run_estimator
    against H_xz); this cross-checks the simulator's estimator.  p(t) is a cubic
    spline of the recorded positions.
    """
    from scipy.interpolate import CubicSpline

    if tw.size == 0:
        return float("nan")
    sp_ = CubicSpline(tr.t, tr.p, axis=0)
    v_, a_ = sp_.derivative(1), sp_.derivative(2)

    def z(t):
        return moments.phi(sp_(t))

    def zd(t):
        return np.einsum("nij,nj->ni", moments.dphi(sp_(t)), v_(t))

    def zdd(t):
        return np.einsum("nij,nj->ni", moments.dphi(sp_(t)), a_(t)) + moments.hessian_terms(v_(t))

    x0 = tr.x[0]
    run = consensus.run_estimator(
        kind, L, z, zd, zdd, t_end=float(tw[-1]), dt=0.01, alpha=alpha, x0=x0,
        xdot0=zd(0.0), record_every=5,
    )  # fmt: skip
    sel = (run.t >= tw[0] - 1e-9) & (run.t <= tw[-1] + 1e-9)
    return float(np.max(np.abs(run.e[sel][:, :, comp])))


def closed_loop(cfg, t_end: float):
    """Law (16) with estimator (13) then (14) under hyswarm.simulate; {kind: (t, e, trace)}."""
    from hyswarm.simulate import simulate

    out = {}
    for kind in ("dynamic", "ramp"):
        c = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, kind=kind))
        tr = simulate(c, t_end=t_end, record_every=0.05, check_halving=False)
        out[kind] = (tr.t, tr.x - tr.f[:, None, :], tr)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(SCENARIO))
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument("--dt", type=float, default=0.01, help="RK4 step of the prescribed drive")
    ap.add_argument("--out", default=str(HERE.parent / "reports"))
    ap.add_argument("--no-closed-loop", action="store_true", help="prescribed drive only")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = load_config(args.scenario)
    t_end = float(args.t_end if args.t_end is not None else cfg.sim.t_end)
    n = cfg.swarm.n
    L = graphs.laplacian(np.asarray(cfg.network.edges), n=n)
    lam, V = np.linalg.eigh(L.toarray())
    alpha = cfg.estimator.alpha
    wp = cfg.reference.waypoints
    ramp_win = [(a.t, b.t) for a, b in zip(wp[:-1], wp[1:], strict=True) if a.t != b.t]
    ramp_win = [w for w in ramp_win if np.any(wp[0].mu != wp[-1].mu)] or [(0.0, t_end)]
    t0, t1 = ramp_win[-1]
    t1 = min(t1, t_end)
    t_steady = t0 + 0.75 * (t1 - t0)  # last quarter of the ramp: "steady" window
    print(f"Figures 1-2: n={n}, {cfg.network.topology} graph, lambda_2={lam[1]:.5f}, alpha={alpha}")
    print(f"ramp of the centre on [{t0:g}, {t1:g}] s; steady window [{t_steady:g}, {t1:g}] s")
    tr14 = consensus_tf.tracking_class(lam, "ramp", alpha=alpha)
    tr13 = consensus_tf.tracking_class(lam, "dynamic")
    print(f"TF (FVT): (13) tracks {tr13.tracked}s, unit ramp error per mode 1/lambda_k "
          f"(worst {tr13.worst['ramp']:.2f}); (14) tracks {tr14.tracked}s "
          f"(ramp error {tr14.worst['ramp']:g}, unit parabola error worst "
          f"{tr14.worst['parabola']:.2f})")  # fmt: skip

    drives = {"prescribed": prescribed(cfg, L, t_end, args.dt)}
    if not args.no_closed_loop:
        drives["closed loop (16)"] = closed_loop(cfg, t_end)

    fig, axes = plt.subplots(len(drives), 2, figsize=(11, 3.6 * len(drives)), squeeze=False)
    for row, (name, res) in enumerate(drives.items()):
        for col, (comp, label) in enumerate([(0, "mu_x"), (1, "mu_y")]):
            ax = axes[row, col]
            for kind, style in (("dynamic", ":"), ("ramp", "-")):
                t, e = res[kind][0], res[kind][1]
                lab = "(13)" if kind == "dynamic" else "(14)"
                ax.plot(t, e[:, :, comp].max(1), style, color="C0", label=f"{lab} max")
                ax.plot(t, e[:, :, comp].min(1), style, color="C3", label=f"{lab} min")
                w = (t >= t_steady) & (t <= t1)
                steady = float(np.max(np.abs(e[w][:, :, comp]))) if w.any() else float("nan")
                if name == "prescribed":
                    pred = _prescribed_prediction(
                        res["offsets"][:, comp], lam, V, alpha, kind, t[w]
                    )
                else:
                    pred = _replay(res[kind][2], L, kind, alpha, comp, t[w])
                print(f"[{name:>16}] {label} {lab}: steady max|e| = {steady:.4g}; "
                      f"TF prediction {pred:.4g}")  # fmt: skip
            ax.set_title(f"{label} estimation error, {name}", fontsize=10)
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
            if row == 0 and col == 0:
                ax.legend(fontsize=8, ncol=2)
    drive_note = "prescribed rigid formation" + (
        "" if args.no_closed_loop else " (top) and closed loop law (16) (bottom)"
    )
    fig.suptitle(
        f"Figs. 1-2: {n} agents, path graph, ramp on centre; (13) dotted, (14) solid; {drive_note}",
        fontsize=10,
    )
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fig1_2_consensus.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
