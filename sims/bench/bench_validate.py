"""Benchmark: wall and CPU time of ``hyswarm validate``, stage by stage, against a baseline tree.

Run:  python sims/bench/bench_validate.py [--reps 3] [--full] [--baseline REV] [SCENARIO ...]

Every measurement is one fresh ``hyswarm validate [--quick] SCENARIO`` process, as a user runs
it (interpreter start-up and imports included; the numba on-disk cache and the proof-obligation
cache warmed by one untimed run per tree).  Each is run twice per repetition: with the
deployment-margin stage (:mod:`hyswarm.deployment`, owned separately) and with that stage
replaced by nothing, so the remaining figures are those of the rest of validate.

The baseline is the same command on another source tree in the same run: ``--baseline REV``
(default ``7cf139f``, main when this benchmark was written) is checked out with
``git worktree add --detach`` into a temporary directory; repetitions alternate between the
two trees (ABBA) so that both see the same background load.  ``--baseline none`` skips it.

Printed, per tree, scenario, mode and deployment on/off: the best of ``--reps`` wall and CPU
(user + system of the process and of the side process validate forks), and for the run with the
least CPU its stage wall times as :func:`hyswarm.validate.run` records them (``meta.timings_s``;
``side_process`` is the forked process's whole time) plus ``imports``: the CPU from process
start to the first stage.
The load average is printed at start and end: on the shared 2-core machine wall time is only
meaningful when it is low; CPU time is the steadier figure.  Also ``hyswarm --help``.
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

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ("sims/formation_pass.toml", "sims/paper_fig4_7_certified.toml")

# runs inside the measured process: CPU from start to validate.run ("imports"), the deployment
# stage optionally removed (validate.run looks its stage functions up as module globals)
CHILD = r"""
import json, sys, time
import hyswarm.validate as V
from hyswarm.cli import main
out, nodep = sys.argv[1], sys.argv[2] == "off"
first = []
run = V.run
def run_timed(*a, **k):
    first.append(time.process_time())
    return run(*a, **k)
V.run = run_timed
if nodep:
    V._deployment = lambda *a, **k: []
code = main(["validate", "--json", out + ".result.json", *sys.argv[3:]])
timings = json.load(open(out + ".result.json"))["meta"]["timings_s"]
json.dump({"exit": code, "imports": first[0] if first else None, "timings": timings},
          open(out, "w"))
"""


def _run(tree: Path, scenario: str, quick: bool, dep: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        name = str(Path(tmp) / "measure.json")
        args = [sys.executable, "-c", CHILD, name, dep, *(["--quick"] if quick else []),
                str(tree / scenario)]  # fmt: skip
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(args, cwd=tree, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode not in (0, 1, 3):
            raise SystemExit(f"{tree}: validate {scenario} exited {proc.returncode}:\n"
                             f"{proc.stderr[-2000:]}")  # fmt: skip
        res = json.loads(Path(name).read_text())
    verdict = next((ln.split()[1] for ln in proc.stdout.splitlines()
                    if ln.startswith("verdict:")), "?")  # fmt: skip
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stages = {"imports (CPU)": res["imports"], **res["timings"]}
    return {"wall": wall, "cpu": cpu, "stages": stages, "verdict": verdict}


def _help_time(tree: Path, reps: int) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "hyswarm", "--help"], cwd=tree, env=env,
                       capture_output=True, check=True)  # fmt: skip
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="also full mode (slow)")
    ap.add_argument("--baseline", default="7cf139f", help="git revision, or 'none'")
    a = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    trees = {"this tree": ROOT}
    tmp = None
    if a.baseline != "none":
        tmp = tempfile.mkdtemp(prefix="hyswarm-baseline-")
        subprocess.run(["git", "worktree", "add", "--detach", tmp, a.baseline], cwd=ROOT,
                       check=True, capture_output=True)  # fmt: skip
        trees = {f"baseline {a.baseline}": Path(tmp), **trees}
    modes = [True, False] if a.full else [True]
    try:
        for tree in trees.values():  # numba cache and audit cache: one untimed run per tree
            _run(tree, a.scenarios[0], True, "off")
        runs: dict[tuple, list[dict]] = {}
        names = list(trees)
        for r in range(a.reps):
            order = names if r % 2 == 0 else names[::-1]
            for sc in a.scenarios:
                for quick in modes:
                    for dep in ("on", "off"):
                        for name in order:
                            m = _run(trees[name], sc, quick, dep)
                            runs.setdefault((name, sc, quick, dep), []).append(m)
        best = {k: min(v, key=lambda m: m["cpu"]) | {"wall_best": min(m["wall"] for m in v)}
                for k, v in runs.items()}  # fmt: skip
        print(f"best of {a.reps} (wall, CPU = user + sys of the process, seconds):")
        for (name, sc, quick, dep), m in best.items():
            st = m["stages"]
            stages = ", ".join(f"{k} {v:.2f}" for k, v in st.items() if k != "total")
            print(
                f"  {name:18s} {Path(sc).stem:24s} {'quick' if quick else 'full ':5s} "
                f"deployment {dep:3s}: wall {m['wall_best']:6.2f}  CPU {m['cpu']:6.2f}  "
                f"verdict {m['verdict']}\n      stages (wall; side_process: the forked one): "
                f"{stages}"
            )
        for name, tree in trees.items():
            print(f"  {name:18s} hyswarm --help: {_help_time(tree, 5):.3f} s wall (best of 5)")
    finally:
        if tmp is not None:
            subprocess.run(["git", "worktree", "remove", "--force", tmp], cwd=ROOT,
                           capture_output=True)  # fmt: skip
    print(f"load average now: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
