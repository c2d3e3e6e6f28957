"""The paper's Figures 4-7: 20 agents, complete graph, (17) + (16), one obstacle region.

Runs ``sims/paper_fig4_7.toml`` (every gain, the obstacle and the shell are our
choices, documented in that file) and saves under ``--out-dir`` (default
``reports/fig4_7``):

* ``fig4_trajectory.png``  an agent's trajectory coloured by mode (N/TLB/TRB)
  among the other agents' paths, with the obstacle (the paper's Figure 4);
* ``fig5_xi.png``          Ξ(t) (Figure 5);
* ``fig6_moments.png``     the five moment errors f* - f and a1, a2 (Figure 6);
* ``fig7_min_distance.png`` the minimum inter-agent distance (Figure 7);
* ``summary.json``         the simulation summary and the trace checks.

Prints the final Ξ, the minimum distance, the number of switches and the wall
time.  Run: ``MPLBACKEND=Agg python sims/fig4_7.py`` (about a minute; add
``--no-halving`` to skip the Ψ step-halving re-run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hyswarm import _io, moments  # noqa: E402
from hyswarm.config import load_config  # noqa: E402
from hyswarm.hybrid import MODE_NAMES  # noqa: E402
from hyswarm.simulate import simulate, trace_checks  # noqa: E402
from hyswarm.verdict import Result  # noqa: E402

MODE_COLOURS = ("tab:blue", "tab:green", "tab:red")


def _obstacle_patches(ax, cfg):
    import matplotlib.patches as mpatches

    for ob in cfg.avoidance.obstacles if cfg.avoidance else ():
        if ob.kind == "circle":
            ax.add_patch(mpatches.Circle(ob.center, ob.radius, color="0.6", alpha=0.7))
        else:
            ax.add_patch(mpatches.Polygon(ob.vertices, closed=True, color="0.6", alpha=0.7))


def plot(trace, cfg, out: Path, agent: int | None = None) -> dict[str, str]:
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use(os.environ["MPLBACKEND"])
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    out.mkdir(parents=True, exist_ok=True)
    files = {}
    t = trace.t
    # Figure 4: trajectory coloured by mode
    if agent is None:
        counts = np.bincount([e.agent for e in trace.events if e.cause != "graph"],
                             minlength=trace.n)  # fmt: skip
        agent = int(np.argmax(counts))
    fig, ax = plt.subplots(figsize=(6, 6))
    for i in range(trace.n):
        ax.plot(trace.p[:, i, 0], trace.p[:, i, 1], color="0.85", lw=0.6, zorder=1)
    pts = trace.p[:, agent, :]
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    cols = [MODE_COLOURS[m] for m in trace.mode[1:, agent]]
    ax.add_collection(LineCollection(segs, colors=cols, linewidths=2.0, zorder=3))
    _obstacle_patches(ax, cfg)
    for m, c in enumerate(MODE_COLOURS):
        ax.plot([], [], color=c, lw=2, label=MODE_NAMES[m])
    ax.set_aspect("equal")
    ax.set_title(f"agent {agent}: trajectory by mode (Fig. 4)")
    ax.legend(loc="upper left")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    files["fig4"] = str(out / "fig4_trajectory.png")
    fig.savefig(files["fig4"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    # Figure 5: Xi
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(t, np.maximum(trace.xi, 1e-300))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Xi")
    ax.set_title("Global objective function Xi(t) (Fig. 5)")
    ax.grid(True, which="both", alpha=0.3)
    files["fig5"] = str(out / "fig5_xi.png")
    fig.savefig(files["fig5"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    # Figure 6: moment errors and a1, a2
    err = trace.f_star - trace.f
    _, _, a1, a2 = moments.shape_from_moments(trace.f)
    _, _, a1s, a2s = moments.shape_from_moments(trace.f_star)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for k, name in enumerate(("mu_x", "mu_y", "M2x", "Mxy", "M2y")):
        ax1.plot(t, err[:, k], label=name)
    ax1.set_ylabel("f* - f")
    ax1.legend(ncol=5, fontsize=8)
    ax1.set_title("Moment errors and relative second moments (Fig. 6)")
    ax1.grid(alpha=0.3)
    ax2.plot(t, a1, label="a1")
    ax2.plot(t, a2, label="a2")
    ax2.plot(t, a1s, "k--", lw=0.8, label="a1*, a2*")
    ax2.plot(t, a2s, "k--", lw=0.8)
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    files["fig6"] = str(out / "fig6_moments.png")
    fig.savefig(files["fig6"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    # Figure 7: minimum distance
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, trace.min_distance, label="min inter-agent distance")
    if cfg.avoidance is not None and np.isfinite(trace.clearance).any():
        ax.plot(t, trace.clearance, label="min obstacle clearance")
        ax.axhline(cfg.avoidance.safety_radius, color="r", ls=":", label="safety radius")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
    ax.set_title("Minimum distance amongst agents (Fig. 7)")
    ax.grid(alpha=0.3)
    files["fig7"] = str(out / "fig7_min_distance.png")
    fig.savefig(files["fig7"], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Figures 4-7 of the paper")
    ap.add_argument("--config", default=str(ROOT / "sims" / "paper_fig4_7.toml"))
    ap.add_argument("--out-dir", default=str(ROOT / "reports" / "fig4_7"))
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument(
        "--agent", type=int, default=None, help="agent of Figure 4 (default: most switches)"
    )
    ap.add_argument("--no-halving", action="store_true", help="skip the Psi step-halving re-run")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    t0 = time.perf_counter()
    trace = simulate(cfg, t_end=args.t_end, check_halving=not args.no_halving)
    wall = time.perf_counter() - t0
    out = Path(args.out_dir)
    files = plot(trace, cfg, out, args.agent)
    checks = trace_checks(trace, cfg)
    s = trace.summary()
    _io.write_json(out / "summary.json", {**s, **Result(tuple(checks)).to_dict(), "figures": files})
    print(f"final Xi = {s['Xi']:.6g}  min distance = {s['min_distance']:.4g}  "
          f"min clearance = {s['min_clearance']:.4g}  switches = {s['switches']}  "
          f"psi rise = {s['psi_increase_max']:.3g} (survives halving: "
          f"{s['psi_increase_survives_halving']})  wall = {wall:.1f} s")  # fmt: skip
    for c in checks:
        print(f"  [{c.status}] {c.id}: {c.detail}")
    print("figures:", ", ".join(files.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
