"""Benchmark: agent-steps per second of hyswarm.simulate vs a dense all-pairs baseline.

Scenario (same for both): ``n`` agents on a jittered square lattice (spacing
1, constant density), moving (random initial velocities; the reference is the
initial moments, second-moment gain scaled with the swarm's size so that the
per-agent activity does not depend on ``n``), radius communication graph (radius 1.6), PI
estimator (17), law (16), avoidance on with agents as obstacles (``r_s`` 0.8)
and one circular obstacle.  Each implementation runs a few RK4 steps of
``h = 0.01``.

The baseline, written here, is a straightforward dense vectorised
implementation: every step it forms all ``n^2`` pairwise distances (in row
blocks, to bound memory) to build the radius graph and to find each agent's
nearest in-shell neighbour, and applies the Laplacian by dense block products.
It does no event location, so it does *less* work per step than hyswarm (whose
steps include root-finding of every mode switch and located graph events).

Printed: agent-steps/s for both at n = 20, 1,000, 10,000, the speed-up, and
hyswarm's growth of cost per agent-step from 1,000 to 10,000 agents.
Targets (issue 4): speed-up >= 10 at 10,000 agents; growth < 1.5.

Run: ``python sims/bench/bench_simulate.py [--quick]`` (a couple of minutes).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hyswarm import moments
from hyswarm.config import config_from_dict
from hyswarm.simulate import simulate

H = 0.01
RADIUS = 1.6
R_S = 0.8
ALPHA_S = np.radians(40.0)
K_GYRO, K_BRAKE = 1.0, 0.5


def scenario(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    p0 = g + rng.uniform(-0.2, 0.2, size=(n, 2)) - side / 2
    v0 = rng.normal(scale=0.3, size=(n, 2))
    f0 = moments.swarm_moments(p0)
    mu = f0[:2]
    c = moments.covariance(f0)
    # second-moment forces grow like x^2: scale their gain with the swarm's size so every n
    # sees the same per-agent activity (f* = the initial moments: the motion comes from v0)
    g2 = 0.1 * (10.0 / side) ** 2
    raw = {
        "name": f"bench{n}",
        "swarm": {
            "n": n,
            "initial": {"kind": "explicit", "positions": p0.tolist(), "velocities": v0.tolist()},
        },  # fmt: skip
        "network": {"topology": "radius", "radius": RADIUS},
        "estimator": {"kind": "pi", "gamma": 0.0},
        "gains": {"B": 0.5, "Delta": 0.0, "Gamma": [1.0, 1.0, g2, g2, g2], "nu": 1.0},
        "avoidance": {
            "r_s": R_S,
            "alpha_s_deg": float(np.degrees(ALPHA_S)),
            "k_gyro": K_GYRO,
            "k_brake": K_BRAKE,
            "agents_as_obstacles": True,
            "hysteresis_deg": 10.0,
            "obstacles": [{"kind": "circle", "center": [side / 2 + 3.0, 0.0], "radius": 1.0}],
        },  # fmt: skip
        "reference": {
            "waypoints": [
                {
                    "t": 0.0,
                    "mu": mu.tolist(),
                    "a1": float(c[0, 0]),
                    "a2": float(c[1, 1]),
                    "theta": 0.0,
                }
            ]
        },  # fmt: skip
        "sim": {"t_end": 1.0, "max_step": H},
    }
    return config_from_dict(raw)


# ----------------------------------------------------------------------------- dense baseline


class Dense:
    """All-pairs dense implementation of the same closed loop (no event location)."""

    def __init__(self, cfg, block: int = 1024):
        self.cfg = cfg
        self.n = cfg.n
        self.block = block
        self.B = np.asarray(cfg.gains.B)
        self.G = np.asarray(cfg.gains.Gamma)
        ob = cfg.avoidance.obstacles[0]
        self.oc, self.orad = np.asarray(ob.center), ob.radius
        self.fs = cfg.reference.f_star(0.0)

    def adjacency(self, p):
        """Dense radius adjacency (bool n x n) and nearest in-shell neighbour, from all pairs."""
        n = self.n
        A = np.zeros((n, n), dtype=bool)
        best = np.full(n, np.inf)
        tgt = np.full(n, -1)
        for s in range(0, n, self.block):
            e = min(n, s + self.block)
            r = p[None, :, :] - p[s:e, None, :]  # (b, n, 2)
            d = np.sqrt(np.einsum("bni,bni->bn", r, r))
            blk = d <= RADIUS
            blk[np.arange(e - s), np.arange(s, e)] = False
            A[s:e] = blk
            self._shell_block(s, e, r, d, best, tgt)
        return A, best, tgt

    def _shell_block(self, s, e, r, d, best, tgt):
        v = self.v_cur[s:e, None, :]
        cross = v[..., 0] * r[..., 1] - v[..., 1] * r[..., 0]
        dot = np.einsum("bni,bni->bn", np.broadcast_to(v, r.shape), r)
        ins = (d < R_S) & (np.abs(np.arctan2(cross, dot)) < ALPHA_S) & (d > 0)
        dd = np.where(ins, d, np.inf)
        j = np.argmin(dd, axis=1)
        m = dd[np.arange(e - s), j]
        best[s:e] = m
        tgt[s:e] = np.where(np.isfinite(m), j, -1)

    def rhs(self, y, A, deg, tgt, side):
        n = self.n
        p, v, w = y
        x = w + moments.phi(p)
        J = moments.dphi(p)
        a = -np.einsum("nij,nj->ni", self.B, v) - np.einsum("nki,nk->ni", J, (x - self.fs) @ self.G)
        act = tgt >= 0
        if act.any():
            rr = p[tgt[act]] - p[act]
            d = np.maximum(np.hypot(rr[:, 0], rr[:, 1]), 1e-9)
            va = v[act]
            Jv = np.stack([-va[:, 1], va[:, 0]], 1)
            a[act] += (side[act] * K_GYRO / d)[:, None] * Jv - (K_BRAKE / d)[:, None] * va
        Ax = np.zeros_like(x)
        for s in range(0, n, self.block):
            e = min(n, s + self.block)
            Ax[s:e] = A[s:e].astype(np.float64) @ x
        dw = -(deg[:, None] * x - Ax)
        return (v, a, dw)

    def run(self, steps: int) -> float:
        cfg = self.cfg
        p = np.array(cfg.swarm.p0)
        v = np.array(cfg.swarm.v0)
        y = (p, v, np.zeros((self.n, 5)))

        def axpy(a, k):
            return tuple(yi + a * ki for yi, ki in zip(y, k, strict=True))

        t0 = time.perf_counter()
        for _ in range(steps):
            self.v_cur = y[1]
            A, _, tgt = self.adjacency(y[0])
            deg = A.sum(axis=1).astype(float)
            side = np.ones(self.n)
            k1 = self.rhs(y, A, deg, tgt, side)
            k2 = self.rhs(axpy(0.5 * H, k1), A, deg, tgt, side)
            k3 = self.rhs(axpy(0.5 * H, k2), A, deg, tgt, side)
            k4 = self.rhs(axpy(H, k3), A, deg, tgt, side)
            y = tuple(yi + (H / 6) * (a + 2 * b + 2 * c + d)
                      for yi, a, b, c, d in zip(y, k1, k2, k3, k4, strict=True))  # fmt: skip
        assert all(np.all(np.isfinite(yi)) for yi in y)
        return time.perf_counter() - t0


def time_hyswarm(cfg, steps: int) -> tuple[float, dict]:
    t0 = time.perf_counter()
    tr = simulate(cfg, t_end=steps * H, check_halving=False, record_every=1e9, lambda2_max_n=0)
    wall = time.perf_counter() - t0
    s = tr.summary()
    return wall, {"switches": s["switches"], "graph_events": s["graph_events"],
                  "steps": tr.meta["steps"], "nfev": tr.meta["nfev"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    args = ap.parse_args()
    plan = {20: (200, 200), 1000: (40, 10), 10000: (10, 2)}
    if args.quick:
        plan = {20: (20, 20), 1000: (5, 2), 10000: (3, 1)}
    rows = []
    for n, (steps_h, steps_d) in plan.items():
        cfg = scenario(n)
        simulate(cfg, t_end=H, check_halving=False, record_every=1e9, lambda2_max_n=0)  # warm-up
        wall_h, info = time_hyswarm(cfg, steps_h)
        wall_d = Dense(cfg).run(steps_d)
        rate_h = n * steps_h / wall_h
        rate_d = n * steps_d / wall_d
        rows.append((n, rate_h, rate_d, wall_h / (n * steps_h), info))
        print(f"n={n:6d}  hyswarm {rate_h:12.0f} agent-steps/s ({steps_h} steps, "
              f"{info['switches']} switches, {info['graph_events']} graph events, "
              f"{info['nfev'] / max(info['steps'], 1):.1f} rhs/step)   dense {rate_d:12.0f} "
              f"agent-steps/s ({steps_d} steps)   speed-up {rate_h / rate_d:7.1f}x", flush=True)  # fmt: skip
    c = {n: cost for n, _, _, cost, _ in rows}
    if 1000 in c and 10000 in c:
        growth = c[10000] / c[1000]
        print(f"cost per agent-step growth 1,000 -> 10,000: {growth:.2f}x (target < 1.5)")
    big = [r for r in rows if r[0] == 10000]
    if big:
        print(f"speed-up at 10,000 agents: {big[0][1] / big[0][2]:.1f}x (target >= 10)")


if __name__ == "__main__":
    main()
