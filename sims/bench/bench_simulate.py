"""Benchmark: hyswarm.simulate against a plain vectorised numpy RK4 of the same ODE.

The baseline (written here, measured in the same run) integrates law (16) with the PI
estimator (17) on the *fixed initial* sparse graph (scipy CSR), f* evaluated once per stage
time in one vectorised call before the loop, no events, no recording, no avoidance: the
cheapest honest implementation of the same closed loop in numpy.  hyswarm does more work per
step (radius graph maintained and its changes located, guards, events, recording).

Cases (issue 11):

``grid``   1,024 agents on a jittered 32 x 32 grid (spacing 1 m, jitter 0.15 m), radius graph
           (1.3 m, just above connectivity) maintained every step, exact estimates at t = 0,
           random velocities up to 0.5 m/s, 200 steps of 0.01 s.  Target: >= 3x the baseline.
``paper``  sims/paper_fig4_7_certified.toml (20 agents, complete graph, avoidance with exact
           event location, 60 s = 6,000 steps) against the baseline on the same 20 agents
           without avoidance.  Target: >= 10x.
``large``  10^5 agents on a unit grid moving at up to 2 m/s, radius 1.2 m (edges change every
           step), 100 steps; peak memory and cost per agent-step against 10^3 agents of the same
           construction.  Targets: completes, < 4 GB, within 1.5x.

Times are best-of-N CPU seconds (``time.process_time``) and wall seconds; the machine this
ran on is shared, so wall times are noisy and CPU times are the figure to compare.
``reference_path_cpu_s`` is the same run with ``loop="python"`` (every step on the reference
path, no compiled stretches; one run).
``hyswarm.simulate`` runs with ``check_halving=False, assess_safety=False`` (the safety
assessment between samples belongs to the checks, not the integrator) and records only the
end points for ``grid`` and ``large`` (``record_every`` = the horizon).

Run: ``python sims/bench/bench_simulate.py [--case grid|paper|large|compile] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from hyswarm import graphs, moments
from hyswarm.config import config_from_dict, load_config
from hyswarm.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]


def grid_config(side: int, *, radius: float, vmax: float, jitter: float = 0.15, seed: int = 0,
                t_end: float = 2.0, h: float = 0.01):  # fmt: skip
    """Jittered ``side x side`` grid, exact estimates at t = 0 (w0 = f - phi(p0)), f* = f(p0)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2).astype(float)
    p0 = g + rng.uniform(-jitter, jitter, size=g.shape) - side / 2
    v0 = rng.uniform(-vmax, vmax, size=g.shape)
    f0 = moments.swarm_moments(p0)
    c = moments.covariance(f0)
    raw = {
        "name": f"grid{side * side}",
        "swarm": {"n": side * side,
                  "initial": {"kind": "explicit", "positions": p0.tolist(), "velocities": v0.tolist()}},
        "network": {"topology": "radius", "radius": radius},
        "estimator": {"kind": "pi", "gamma": 0.0, "w0": (f0 - moments.phi(p0)).tolist()},
        "gains": {"B": 0.2, "Delta": 0.0, "Gamma": [1.0, 1.0, 1e-3, 1e-3, 1e-3], "nu": 1.0},
        "reference": {"waypoints": [{"t": 0.0, "mu": f0[:2].tolist(), "a1": float(c[0, 0]),
                                     "a2": float(c[1, 1]), "theta": 0.0}]},
        "sim": {"t_end": t_end, "max_step": h},
    }  # fmt: skip
    return config_from_dict(raw)


def numpy_baseline(cfg, steps: int, h: float) -> np.ndarray:
    """Plain vectorised numpy RK4 of (16)+(17) on the fixed initial graph (module docstring)."""
    n = cfg.n
    p0 = np.asarray(cfg.swarm.p0, float)
    if cfg.network.topology == "radius":
        edges = graphs.radius_edges(p0, cfg.network.radius)
    else:
        edges = np.asarray(cfg.network.edges)
    L = sp.csr_array(graphs.laplacian(edges, n=n))
    B = np.asarray(cfg.gains.B, float)
    G = np.asarray(cfg.gains.Gamma, float)
    D = np.asarray(cfg.gains.Delta, float)
    has_d = bool(np.any(D))
    gam = cfg.estimator.gamma
    t = np.arange(steps) * h
    fs_all = cfg.reference.f_star(np.stack([t, t + 0.5 * h, t + h], axis=1))  # (steps, 3, 5)

    def rhs(y, fs):
        p, v, w = y[:, 0:2], y[:, 2:4], y[:, 4:9]
        x, y_, px, py = w.copy(), None, p[:, 0], p[:, 1]
        x[:, 0] += px
        x[:, 1] += py
        x[:, 2] += px * px
        x[:, 3] += px * py
        x[:, 4] += py * py
        J = np.zeros((n, 5, 2))
        J[:, 0, 0] = 1.0
        J[:, 1, 1] = 1.0
        J[:, 2, 0] = 2 * px
        J[:, 3, 0] = py
        J[:, 3, 1] = px
        J[:, 4, 1] = 2 * py
        a = -np.einsum("nij,nj->ni", B, v) - np.einsum("nki,nk->ni", J, (x - fs) @ G.T)
        if has_d:
            jv = np.einsum("nkj,nj->nk", J, v)
            a -= np.einsum("nki,nk->ni", J, np.einsum("nkl,nl->nk", D, jv))
        out = np.empty_like(y)
        out[:, 0:2] = v
        out[:, 2:4] = a
        out[:, 4:9] = -gam * w - L @ x
        del y_
        return out

    y = np.concatenate([p0, np.asarray(cfg.swarm.v0, float), np.asarray(cfg.estimator.w0, float)],
                       axis=1)  # fmt: skip
    for k in range(steps):
        f0, fm, f1 = fs_all[k]
        k1 = rhs(y, f0)
        k2 = rhs(y + 0.5 * h * k1, fm)
        k3 = rhs(y + 0.5 * h * k2, fm)
        k4 = rhs(y + h * k3, f1)
        y = y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def _best(fn, repeat: int) -> tuple[float, float, object]:
    cpu, wall, out = np.inf, np.inf, None
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return cpu, wall, out


def case_grid(repeat: int) -> dict:
    cfg = grid_config(32, radius=1.3, vmax=0.5)
    steps, h = 200, 0.01
    kw = {"t_end": steps * h, "check_halving": False, "assess_safety": False,
          "record_every": steps * h}  # fmt: skip
    simulate(cfg, **{**kw, "t_end": 2 * h})  # warm-up (compiled kernels loaded)
    bc, bw, _ = _best(lambda: numpy_baseline(cfg, steps, h), repeat)
    hc, hw, tr = _best(lambda: simulate(cfg, **kw), repeat)
    pc, _, _ = _best(lambda: simulate(cfg, loop="python", **kw), 1)
    return {"case": "grid", "n": cfg.n, "steps": steps, "baseline_cpu_s": bc, "baseline_wall_s": bw,
            "hyswarm_cpu_s": hc, "hyswarm_wall_s": hw, "speedup_cpu": bc / hc,
            "reference_path_cpu_s": pc, "graph_changes": tr.run.graph_changes,
            "target": ">= 3"}  # fmt: skip


def case_paper(repeat: int) -> dict:
    cfg = load_config(ROOT / "sims" / "paper_fig4_7_certified.toml")
    h = cfg.sim.max_step
    steps = round(cfg.sim.t_end / h)
    kw = {"check_halving": False, "assess_safety": False}
    simulate(cfg, **{**kw, "t_end": 0.1})
    bc, bw, _ = _best(lambda: numpy_baseline(cfg, steps, h), repeat)
    hc, hw, tr = _best(lambda: simulate(cfg, **kw), repeat)
    pc, _, _ = _best(lambda: simulate(cfg, loop="python", **kw), 1)
    return {"case": "paper", "n": cfg.n, "steps": tr.run.steps, "switches": tr.switches,
            "baseline_cpu_s": bc, "baseline_wall_s": bw, "hyswarm_cpu_s": hc, "hyswarm_wall_s": hw,
            "speedup_cpu": bc / hc, "reference_path_cpu_s": pc, "target": ">= 10"}  # fmt: skip


def case_large(repeat: int) -> dict:
    out = {"case": "large"}
    steps, h = 100, 0.01
    for side in (32, 316):
        cfg = grid_config(side, radius=1.2, vmax=2.0, jitter=0.0, t_end=steps * h)
        kw = {"t_end": steps * h, "check_halving": False, "assess_safety": False,
              "record_every": steps * h, "lambda2_max_n": 0}  # fmt: skip
        if side == 32:
            simulate(cfg, **{**kw, "t_end": 2 * h})
        c, w, tr = _best(lambda cfg=cfg, kw=kw: simulate(cfg, **kw), 1 if side > 100 else repeat)
        out[f"n{cfg.n}"] = {"cpu_s": c, "wall_s": w, "us_per_agent_step": 1e6 * c / (cfg.n * steps),
                            "graph_changes": tr.run.graph_changes, "status": tr.run.status.value}  # fmt: skip
    out["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    small, big = out["n1024"], out["n99856"]
    out["cost_ratio"] = big["us_per_agent_step"] / small["us_per_agent_step"]
    out["target"] = "completes, < 4 GB, ratio <= 1.5"
    return out


def case_compile() -> dict:
    """First-run compile cost: a fresh numba cache directory, then a second run reusing it."""
    scenario = str(ROOT / "sims" / "paper_fig4_7_certified.toml")
    code = ("import time; t0 = time.perf_counter(); import hyswarm; from hyswarm.simulate import "
            f"simulate; cfg = hyswarm.load_config({scenario!r}); simulate(cfg, t_end=0.02, "
            "check_halving=False, assess_safety=False); print(time.perf_counter() - t0)")  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "NUMBA_CACHE_DIR": d}
        runs = [float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                     text=True, check=True).stdout) for _ in range(3)]  # fmt: skip
    return {"case": "compile", "first_run_s": runs[0], "cached_runs_s": runs[1:],
            "compile_cost_s": runs[0] - min(runs[1:])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=["grid", "paper", "large", "compile", "all"], default="all")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    cases = ["compile", "grid", "paper", "large"] if a.case == "all" else [a.case]
    res = []
    for c in cases:
        r = case_compile() if c == "compile" else globals()[f"case_{c}"](a.repeat)
        print(json.dumps(r, indent=1))
        res.append(r)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
