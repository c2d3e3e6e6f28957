"""Benchmark: campaign throughput on 1 vs 2 Dask workers, and falsification vs random sampling.

Run:  python sims/bench/bench_campaign.py --config sims/campaign_small.toml [--trials 200]
            [--reps 3] [--compare [--budget 200] [--no-falsify]]

0. Trials per CPU-second in one process (no Dask, no database; best of 3).
1. Issue 11's figure: the campaign on 2 workers, a LocalCluster (2 processes, 1 thread each)
   started and stopped inside each of ``--reps`` repetitions.  Printed per repetition:
   steady-state trials/s (first task submitted to last stored — drawing, building,
   simulating, checks and the database all inside; cluster start-up and worker warm-up
   excluded and printed apart), trials per worker CPU-second (what two free cores would
   deliver, on a shared machine), the load average; then the best of the repetitions.
With ``--compare``:
2. The same 200-trial campaign (CPU-bound numpy simulations of ~0.2-0.5 s) runs on a
   LocalCluster of 1 and on one of 2 single-threaded worker processes
   (OMP/OPENBLAS_NUM_THREADS=1), each into its own database, in 4 interleaved slices
   (``run_campaign(limit=..., resume=True)``) so that both see the same background
   load; prints trials/s and the speed-up (target >= 1.6x on a 2-core machine; other
   processes on the machine lower it — the load average is printed).  Cluster
   start-up is excluded; the records of both runs are checked to be identical
   (figures bit for bit).  ``--config FILE`` runs that scenario's ``[campaign]`` instead of
   the built-in 10-agent one (issue 11's target is on ``sims/campaign_small.toml``: 200 trials/s
   on 2 workers).
3. A case with a known violation: 4 agents, complete graph, Gamma = 0.2 I far
   from (1 + nu) I, and ranges B in [0.1, 2.0], Delta in [0, 0.3].  Psi rises only
   in the corner where B is small *and* Delta is nearly 0.  Random sampling of the
   gain box and the differential-evolution search (objective: max relative dPsi/dt)
   each run ``--reps`` times with different seeds; printed: simulations to the first
   violation per repetition and their mean (a repetition that finds none within
   the budget counts as the budget, a lower bound).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hyswarm.campaign import dask_client, run_campaign  # noqa: E402
from hyswarm.campaign import falsify as fz  # noqa: E402
from hyswarm.campaign import spec as sp  # noqa: E402
from hyswarm.campaign.run import client_mapper  # noqa: E402
from hyswarm.config import config_from_dict  # noqa: E402

WAYPOINT = {"t": 0.0, "mu": [0.0, 0.0], "a1": 3.0, "a2": 3.0, "theta": 0.0}

THROUGHPUT = {
    "name": "bench_throughput",
    "swarm": {"n": 10},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 2.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [WAYPOINT]},
    "sim": {"t_end": 1.5, "max_step": 0.01},
    "campaign": {
        "n": [8, 14],
        "topology": ["complete", "path", "radius", "erdos_renyi", "tree"],
        "B": [0.5, 4.0],
        "Gamma": [0.5, 3.0],
        "Delta": [0.0, 1.0],
        "speed": [0.0, 1.0],
        "t_end": 1.5,
        "max_step": 0.01,
        "checks": ["sim.psi-decrease", "sim.collision", "sim.finite"],
        "shrink": 0,
    },
}

CORNER = {
    "name": "bench_corner",
    "swarm": {"n": 4},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 1.0, "Gamma": 0.2, "nu": 1.0},
    "reference": {"waypoints": [{**WAYPOINT, "a1": 2.0, "a2": 2.0}]},
    "sim": {"t_end": 1.5, "max_step": 0.02},
    "campaign": {
        "n": 4,
        "topology": "complete",
        "B": [0.1, 2.0],
        "Delta": [0.0, 0.3],
        "box": [-3.0, 3.0],
        "min_separation": 0.5,
        "t_end": 1.5,
        "max_step": 0.02,
        "checks": ["sim.psi-decrease"],
        "falsify_vary": ["B", "Delta"],
        "falsify_popsize": 3,
    },
}


def _warm() -> None:
    import hyswarm.campaign.trials  # noqa: F401
    import hyswarm.simulate  # noqa: F401


def throughput(
    trials: int, tmp: Path, *, slices: int = 4, config_path: str | None = None
) -> dict[int, dict]:
    """The same campaign on 1 and on 2 workers, run in interleaved slices (ABBA order).

    Other processes on the machine come and go; alternating slices of the two runs
    exposes both to the same load.  Returns per worker count: trials/s, figures by
    trial index, mean in-task time per trial, busy fraction of the workers.
    """
    if config_path is not None:
        from hyswarm.config import load_config

        config = load_config(config_path)
    else:
        config = config_from_dict(copy.deepcopy(THROUGHPUT))
    per = -(-trials // slices)
    out: dict[int, dict] = {1: {"wall": 0.0}, 2: {"wall": 0.0}}
    with dask_client(workers=1) as c1, dask_client(workers=2) as c2:
        clients = {1: c1, 2: c2}
        for k, c in clients.items():
            c.wait_for_workers(k)
            c.run(_warm)  # imports done before the clock starts
        for s in range(slices):
            for k in (1, 2) if s % 2 == 0 else (2, 1):
                res = run_campaign(
                    config,
                    trials=trials,
                    db=tmp / f"w{k}.sqlite",
                    client=clients[k],
                    progress=False,
                    resume=True,
                    limit=per,
                )
                out[k]["wall"] += res.wall_s
    for k in (1, 2):
        con = sqlite3.connect(tmp / f"w{k}.sqlite")
        # the random trials only (a failing trial's shrink steps are stored too, after the clock)
        q = " FROM trials WHERE kind = 'random'"
        out[k]["figs"] = dict(con.execute("SELECT trial_index, figures_json" + q))
        busy = float(con.execute("SELECT SUM(wall_s)" + q).fetchone()[0])
        n = int(con.execute("SELECT COUNT(*)" + q).fetchone()[0])
        con.close()
        assert n == trials, (k, n)
        out[k].update(rate=n / out[k]["wall"], task=busy / n, busy=busy / (k * out[k]["wall"]))
    return out


def in_process(trials: int, config_path: str | None, repeat: int = 3) -> float:
    """Trials per CPU-second in this process (``time.process_time``, best of ``repeat``): the
    campaign's tasks of up to TRIALS_PER_TASK trials run one after another, no Dask, no
    database — the per-core figure two workers would each reach on free cores."""
    from hyswarm.campaign import trials as tr
    from hyswarm.campaign.run import TRIALS_PER_TASK
    from hyswarm.config import load_config

    config = load_config(config_path) if config_path else config_from_dict(copy.deepcopy(THROUGHPUT))
    base, spec = dict(config.raw), dict(config.campaign or {})
    tr.random_trials(base, spec, 0, list(range(4)))  # warm (imports, compiled kernels)
    best = float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        for a in range(0, trials, TRIALS_PER_TASK):
            tr.random_trials(base, spec, 0, list(range(a, min(a + TRIALS_PER_TASK, trials))))
        best = min(best, time.process_time() - c0)
    return trials / best


def two_workers(trials: int, config_path: str | None, repeat: int = 3) -> list[dict]:
    """The campaign on a LocalCluster of 2 single-threaded worker processes started (and
    stopped) inside each repetition, into a fresh database each time.  Per repetition:
    cluster start-up (processes up and connected), the campaign's own start-up (database,
    workers warmed: imports, compiled kernels loaded, one trial discarded), steady-state
    trials/s (first task submitted to last task stored: drawing, building, simulating, checks
    and the database, as :attr:`CampaignResult.trials_per_s`), and trials per worker
    CPU-second (the workers' ``process_time`` over that interval)."""
    from hyswarm.config import load_config

    config = load_config(config_path) if config_path else config_from_dict(copy.deepcopy(THROUGHPUT))
    out = []
    for r in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            cm = dask_client(workers=2)  # what `hyswarm campaign --workers 2` starts
            client = cm.__enter__()
            client.wait_for_workers(2)
            up = time.perf_counter() - t0
            try:
                res = run_campaign(config, trials=trials, db=Path(tmp) / "c.sqlite",
                                   client=client, progress=False, seed=0)  # fmt: skip
            finally:
                t1 = time.perf_counter()
                cm.__exit__(None, None, None)
                down = time.perf_counter() - t1
            con = sqlite3.connect(Path(tmp) / "c.sqlite")
            n = int(con.execute("SELECT COUNT(*) FROM trials WHERE kind = 'random'").fetchone()[0])
            con.close()
            assert n == trials == res.ran, (n, trials, res.ran)
            out.append({"rate": res.trials_per_s, "per_cpu": res.trials_per_cpu_s,
                        "per_total_cpu": res.trials_per_total_cpu_s,
                        "client_cpu": res.client_cpu_s,
                        "cluster_up": up, "startup": res.startup_s, "wall": res.wall_s,
                        "down": down, "load": os.getloadavg()[0]})  # fmt: skip
            o = out[-1]
            print(f"  rep {r}: {o['rate']:.1f} trials/s steady ({trials} trials in {o['wall']:.2f} s),"
                  f" {o['per_cpu']:.1f} trials per worker CPU-second, {o['per_total_cpu']:.1f} per CPU-second "
                  f"of workers + main process (main {o['client_cpu']:.2f} s); cluster start {up:.2f} s, "
                  f"campaign start-up (db, warm workers) {o['startup']:.2f} s, stop {down:.2f} s; "
                  f"load {o['load']:.2f}", flush=True)  # fmt: skip
    return out


def falsification(reps: int, budget: int, workers: int) -> dict[str, list]:
    config = config_from_dict(copy.deepcopy(CORNER))
    spec = sp.parse_spec(config.campaign, config)
    disc, u, _ = sp.draw_trial(spec, config, 0, 0)
    out: dict[str, list] = {"random": [], "de": []}
    with dask_client(workers=workers) as client:
        mapper = client_mapper(client)
        for method in ("random", "de"):
            for r in range(reps):
                res = fz.search(
                    config.raw,
                    config.campaign,
                    spec,
                    disc,
                    mapper=mapper,
                    method=method,
                    budget=budget,
                    seed=r,
                    x0=u,
                    batch=2 * workers,
                )
                out[method].append(res["first_violation"])
                print(
                    f"  {method:6s} rep {r}: first violation after "
                    f"{res['first_violation'] or f'> {budget}'} simulations",
                    flush=True,
                )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--config", default=None, help="a scenario with a [campaign] section")
    ap.add_argument("--no-falsify", action="store_true", help="throughput only")
    ap.add_argument("--compare", action="store_true",
                    help="also 1 vs 2 workers in interleaved slices, and the falsification part")
    a = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    rate = in_process(a.trials, a.config)
    print(f"in one process: {rate:.1f} trials per CPU-second ({a.trials} trials in tasks of up to "
          "128, best of 3)")
    print(f"{a.trials}-trial campaign {a.config or '(built-in)'} on 2 workers (LocalCluster "
          "started in each repetition, 1 thread each):")
    two = two_workers(a.trials, a.config, a.reps)
    best = max(two, key=lambda o: o["rate"])
    print(f"  best of {len(two)}: {best['rate']:.1f} trials/s steady state on 2 workers (load "
          f"{best['load']:.2f}); best trials per worker CPU-second "
          f"{max(o['per_cpu'] for o in two):.1f}; per CPU-second of workers and main process "
          f"together {max(o['per_total_cpu'] for o in two):.1f}, i.e. at most "
          f"{2 * max(o['per_total_cpu'] for o in two):.0f} trials/s on two free cores")
    if not a.compare:
        print(f"load average now: {os.getloadavg()[0]:.2f}")
        print(json.dumps({"per_cpu_s": rate, "two_workers": two}))
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        m = throughput(a.trials, Path(tmp), config_path=a.config)
        r1, r2 = m[1]["rate"], m[2]["rate"]
        same = m[1]["figs"] == m[2]["figs"]
        print(
            f"{a.trials}-trial campaign {a.config or '(built-in, 8-14 agents)'}, interleaved slices ({time.perf_counter() - t0:.0f} s in all):"
        )
        for k in (1, 2):
            print(
                f"  {k} worker{'s' if k > 1 else ' '}: {m[k]['rate']:.2f} trials/s; a trial takes "
                f"{m[k]['task']:.3f} s in its task; workers busy {m[k]['busy']:.0%}"
            )
        print(f"  speed-up 2 vs 1 workers: {r2 / r1:.2f}x (target >= 1.6x)")
        print(
            f"  in-task time per trial, 2 vs 1 workers: {m[2]['task'] / m[1]['task']:.2f}x (it excludes"
            " dispatch, so a ratio above 1 is each worker getting less CPU: the 2 cores are shared)"
        )
        print(f"  records identical on 1 and 2 workers (figures bit for bit): {same}")
    print(f"load average now: {os.getloadavg()[0]:.2f}")
    if a.no_falsify:
        print(json.dumps({"speedup": r2 / r1, "trials_per_s": [r1, r2], "per_cpu_s": rate}))
        return
    print(f"falsification on a case with a known violation (budget {a.budget} per repetition):")
    res = falsification(a.reps, a.budget, 2)
    means = {}
    for method, hits in res.items():
        vals = [h if h is not None else a.budget for h in hits]
        means[method] = sum(vals) / len(vals)
        found = sum(h is not None for h in hits)
        print(
            f"  {method:6s}: simulations to first violation {hits} -> mean "
            f"{'>= ' if found < len(hits) else ''}{means[method]:.1f} ({found}/{len(hits)} found)"
        )
    print(f"  random / DE simulations-to-first-violation: {means['random'] / means['de']:.2f}x")
    print(json.dumps({"speedup": r2 / r1, "trials_per_s": [r1, r2], "falsify": res}))


if __name__ == "__main__":
    main()
