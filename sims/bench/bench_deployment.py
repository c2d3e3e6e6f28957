"""Benchmark: K deployed runs as one state (``simulate_deployment_batch``) against the same K
runs one at a time (``simulate_deployment``), CPU seconds, best of 3, in the same run.

The scenario is the 6-agent radius swarm of ``tests/test_deployment_events.py`` (agents as
obstacles, one circle), sampled control at 0.02 s with per-run packet loss and seeds.  The
baseline is the plain way to get the same K traces: K solo runs.

Run from the repository root: ``python sims/bench/bench_deployment.py [--K 8 32]``.
"""

from __future__ import annotations

import argparse
import os
import time
import tomllib

from hyswarm.config import config_from_dict
from hyswarm.deployment.sim import simulate_deployment, simulate_deployment_batch
from tests.test_deployment_events import BATCH as SCENARIO  # the tests' scenario


def configs(K: int) -> list:
    out = []
    for k in range(K):
        raw = tomllib.loads(SCENARIO + f"[deployment]\ncontrol_period = 0.02\n"
                            f"packet_loss = {0.1 + 0.05 * (k % 8)}\nseed = {k}\n")  # fmt: skip
        raw["swarm"]["initial"]["seed"] = 3 + k
        out.append(config_from_dict(raw))
    return out


def best_cpu(f, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        f()
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, nargs="+", default=[8, 32])
    args = ap.parse_args()
    simulate_deployment_batch(configs(2))  # compile and warm the caches outside the timing
    print(f"load average {os.getloadavg()[0]:.1f}")
    for K in args.K:
        cfgs = configs(K)
        solo = best_cpu(lambda cfgs=cfgs: [simulate_deployment(c) for c in cfgs])
        batch = best_cpu(lambda cfgs=cfgs: simulate_deployment_batch(cfgs))
        print(f"K = {K:3d}: {K} solo runs {solo:.3f} s, one batch {batch:.3f} s "
              f"= {solo / batch:.2f}x (CPU, best of 3)")  # fmt: skip


if __name__ == "__main__":
    main()
