"""Running a campaign on Dask, recording into SQLite, resuming after any interruption.

:func:`run_campaign` opens (or, with ``resume``, re-opens and checks) the
campaign in the database, submits the trials not yet recorded to Dask — a
``LocalCluster(n_workers=K, threads_per_worker=1, processes=True)`` started for
the run, or an existing scheduler — with a bounded number in flight, and stores
the trials of each finished task in one transaction (all or none).  A killed worker's task is
rescheduled by Dask (and resubmitted here if Dask gives up on it); a killed
campaign process loses only the trials in flight, which ``--resume`` reruns.
Then failing trials are shrunk and, on request, the falsification search runs.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import Config
from ..verdict import Check, Result
from . import spec as _spec
from . import trials as _trials
from .db import CampaignDB

__all__ = ["CampaignResult", "dask_client", "run_campaign", "THREAD_ENV"]

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""Set in every worker: one BLAS thread per single-threaded worker, no oversubscription."""

WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
"""Dask settings of the local cluster's workers: no statistical profiler (it samples every
worker thread every 10 ms; the campaign's own figures are trials/s and CPU time)."""

Mapper = Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]


@contextmanager
def dask_client(
    *, workers: int | None = None, scheduler: str | None = None, client: Any = None
) -> Iterator[Any]:
    """A ``distributed.Client``: ``client`` as given, one to ``scheduler``, or a local cluster."""
    from distributed import Client, LocalCluster

    if client is not None:
        yield client
        return
    if scheduler is not None:
        from ..errors import ConfigError

        try:
            c = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError("--scheduler", f"cannot reach {scheduler!r}: {exc}") from None
        with c:
            yield c
        return
    import dask

    k = workers or os.cpu_count() or 1
    with (
        dask.config.set(WORKER_CONFIG),  # read by each worker's nanny as the cluster starts
        LocalCluster(
            n_workers=k,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: several clusters may run on one machine
            silence_logs=logging.ERROR,
            env=THREAD_ENV,
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


def client_mapper(client: Any) -> Mapper:
    """``mapper(fn, [args, ...]) -> [fn(*args), ...]`` evaluated in parallel on ``client``."""

    def mapper(fn: Callable[..., Any], arglist: Sequence[tuple[Any, ...]]) -> list[Any]:
        futs = [client.submit(fn, *a, pure=False) for a in arglist]
        return list(client.gather(futs))

    return mapper


@dataclass
class CampaignResult:
    """What a campaign run did; :meth:`result` gives the verdict with its checks."""

    campaign_id: int
    db: str
    trials: int
    counts: dict[str, int]
    failing_ids: list[int]
    inconclusive_ids: list[int]
    ran: int
    wall_s: float
    """Wall time of the trials alone: first task submitted to last task stored (drawing,
    building, simulating, checking and storing every trial; no cluster start-up)."""
    first_error: str | None = None
    counterexamples: list[dict[str, Any]] = field(default_factory=list)
    falsification: dict[str, Any] | None = None
    startup_s: float = 0.0
    """Wall time before the first task: opening the database, starting (or reaching) the
    cluster, and warming every worker (imports, compiled kernels loaded, one trial run and
    discarded), reported apart from :attr:`wall_s`."""
    workers: int = 0
    worker_cpu_s: float | None = None
    """CPU seconds the workers spent during :attr:`wall_s` (summed over workers)."""
    client_cpu_s: float = 0.0
    """CPU seconds of this process during :attr:`wall_s` (storing the trials, the client, and
    a local cluster's scheduler, which runs in this process)."""

    @property
    def trials_per_s(self) -> float:
        """Steady-state throughput: trials run / :attr:`wall_s` (start-up excluded)."""
        return self.ran / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def trials_per_cpu_s(self) -> float | None:
        """Trials per worker CPU-second: what each worker delivers on a core of its own."""
        cpu = self.worker_cpu_s
        return self.ran / cpu if cpu else None

    @property
    def trials_per_total_cpu_s(self) -> float | None:
        """Trials per CPU-second of the workers and this process together: on K free cores
        the campaign cannot run faster than K times this."""
        cpu = self.worker_cpu_s
        return self.ran / (cpu + self.client_cpu_s) if cpu else None

    def result(self) -> Result:
        fails = self.counts.get("fail", 0)
        inc = self.counts.get("inconclusive", 0)
        status = "fail" if fails else ("inconclusive" if inc else "pass")
        ids = ", ".join(str(i) for i in self.failing_ids[:10])
        checks = [
            Check(
                "campaign-trials",
                f"{self.trials} random trials pass their checks",
                status,  # type: ignore[arg-type]
                None,
                f"{fails} failed{f' (trial ids {ids})' if fails else ''}, {inc} inconclusive, "
                f"{self.counts.get('pass', 0)} passed",
                {
                    "counts": self.counts,
                    "failing_trial_ids": self.failing_ids,
                    "inconclusive_trial_ids": self.inconclusive_ids,
                    "counterexamples": self.counterexamples,
                    "first_error": self.first_error,
                },
            )
        ]
        if self.falsification is not None:
            fz = self.falsification
            found = fz.get("first_violation") is not None
            checks.append(
                Check(
                    "falsification",
                    f"falsification search ({fz['method']}) on objective {fz['objective']!r}",
                    "fail" if found else "pass",
                    fz.get("best_objective"),
                    (
                        f"violation after {fz['first_violation']} simulations (trial id "
                        f"{fz.get('trial_id')})"
                        if found
                        else f"no violation in {fz['evaluations']} simulations"
                    ),
                    fz,
                )
            )
        meta = {
            "campaign_id": self.campaign_id,
            "db": self.db,
            "trials": self.trials,
            "ran_this_session": self.ran,
            "wall_s": self.wall_s,
            "trials_per_s": self.trials_per_s,
            "startup_s": self.startup_s,
            "workers": self.workers,
            "trials_per_worker_cpu_s": self.trials_per_cpu_s,
            "trials_per_total_cpu_s": self.trials_per_total_cpu_s,
        }
        return Result(tuple(checks), meta)


def _drawn(base_raw: dict[str, Any], spec_dict: dict[str, Any], seed: int, i: int) -> dict:
    from ..config import config_from_dict

    base = config_from_dict(base_raw)
    return _spec.draw_trial(_spec.parse_spec(spec_dict, base), base, seed, i)[2]


def _warm_worker(base_raw: dict[str, Any], spec_dict: dict[str, Any], seed: int) -> float:
    """Run on every worker before the clock starts: imports, the compiled kernels loaded from
    numba's cache, one trial evaluated and thrown away. Returns the worker's CPU time."""
    _trials.random_trials(base_raw, spec_dict, seed, [0])
    return time.process_time()


def _worker_cpu() -> float:
    return time.process_time()


def _cpu_total(client: Any) -> float | None:
    try:
        return float(sum(client.run(_worker_cpu).values()))
    except Exception:  # a worker lost meanwhile: no CPU figure, the trials are still counted
        return None


TRIALS_PER_TASK = 128
"""Trials per Dask task (fewer when a campaign is small, so every worker gets work); trials of
equal shape within a task integrate as one batch (:func:`hyswarm.campaign.trials.random_trials`)."""


def _submit_all(
    client: Any,
    db: CampaignDB,
    cid: int,
    todo: list[int],
    base_raw: dict[str, Any],
    spec_dict: dict[str, Any],
    seed: int,
    *,
    progress: bool,
    total: int,
    failures: int,
) -> int:
    """Run the trials ``todo``; store each as it finishes. Returns how many were stored."""
    from distributed import as_completed
    from tqdm import tqdm

    nworkers = max(1, len(client.scheduler_info().get("workers", {})))
    window = max(4, 3 * nworkers)
    size = max(1, min(TRIALS_PER_TASK, -(-len(todo) // (2 * nworkers))))
    chunks = [todo[k : k + size] for k in range(0, len(todo), size)]
    queue = iter(chunks)
    retries: dict[int, int] = {}
    futures: dict[Any, list[int]] = {}
    ac = as_completed()

    def submit(chunk: list[int]) -> None:
        fut = client.submit(_trials.random_trials, base_raw, spec_dict, seed, chunk, pure=False)
        futures[fut] = chunk
        ac.add(fut)

    for chunk in queue:
        submit(chunk)
        if len(futures) >= window:
            break
    stored = 0
    bar = tqdm(
        total=total,
        initial=total - len(todo),
        unit="trial",
        disable=not progress,
        dynamic_ncols=True,
        desc="campaign",
    )
    bar.set_postfix(failures=failures)
    try:
        for fut in ac:
            chunk = futures.pop(fut)
            try:
                recs = fut.result()
            except Exception as exc:  # a worker died too often (KilledWorker) or similar
                key = chunk[0]
                retries[key] = retries.get(key, 0) + 1
                if retries[key] <= 2:
                    submit(chunk)
                    continue
                recs = [{
                    "params": _drawn(base_raw, spec_dict, seed, i),  # replayable all the same
                    "outcome": "inconclusive",
                    "failed": [],
                    "figures": {},
                    "checks": [],
                    "error": f"task lost: {type(exc).__name__}: {exc}",
                    "wall_s": None,
                } for i in chunk]  # fmt: skip
            ids = db.insert_trials(cid, "random", seed, list(zip(chunk, recs, strict=True)))
            for rec, rid in zip(recs, ids, strict=True):
                if rid is not None:
                    stored += 1
                    failures += rec["outcome"] == "fail"
            bar.update(len(chunk))
            bar.set_postfix(failures=failures)
            nxt = next(queue, None)
            if nxt is not None:
                submit(nxt)
    finally:
        bar.close()
    return stored


def run_campaign(
    config: Config,
    *,
    trials: int,
    db: str | Path,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    falsify: bool = False,
    progress: bool = True,
    limit: int | None = None,
) -> CampaignResult:
    """Run (or resume) the campaign of ``config``'s ``[campaign]`` section.

    ``limit`` caps how many of the missing trials this call runs (lowest indices
    first); the rest are left for a later ``resume=True`` call — a campaign can be
    run in slices.

    Raises
    ------
    ConfigError
        For an invalid ``[campaign]`` section (``campaign.<key>``), a resume
        whose stored parameters differ (``--resume``), an unreachable scheduler.
    """
    from ..errors import ConfigError

    if trials < 1:
        raise ConfigError("--trials", f"expected a positive integer, got {trials}")
    if seed < 0:
        raise ConfigError("--seed", f"expected a non-negative integer, got {seed}")
    spec = _spec.parse_spec(config.campaign, config)
    base_raw = dict(config.raw)
    spec_dict = dict(config.campaign or {})
    t0 = time.perf_counter()
    with CampaignDB(db) as store:
        cid = store.open_campaign(config.name, base_raw, seed, trials, resume=resume)
        todo = sorted(set(range(trials)) - store.done_indices(cid))[:limit]
        with dask_client(workers=workers, scheduler=scheduler, client=client) as c:
            ran = 0
            nworkers = len(c.scheduler_info().get("workers", {}))
            cpu0 = cpu1 = None
            if todo:
                with suppress(Exception):  # a worker lost here: its tasks are retried below
                    c.run(_warm_worker, base_raw, spec_dict, seed)
                cpu0 = _cpu_total(c)
            startup = time.perf_counter() - t0
            t1, p1 = time.perf_counter(), time.process_time()
            if todo:
                ran = _submit_all(
                    c,
                    store,
                    cid,
                    todo,
                    base_raw,
                    spec_dict,
                    seed,
                    progress=progress,
                    total=trials,
                    failures=store.counts(cid).get("fail", 0),
                )
                cpu1 = _cpu_total(c)
            wall, pcpu = time.perf_counter() - t1, time.process_time() - p1
            mapper = client_mapper(c)
            fz = None
            from .._progress import Progress

            later = (["falsification search"] if falsify else []) + ["shrinking failures"]
            with Progress("campaign", later, on=progress and falsify) as pg:
                if falsify:
                    from .falsify import falsify_campaign

                    with pg.stage("falsification search", total=spec.falsify_budget,
                                  unit="sim") as bar:  # fmt: skip
                        fz = falsify_campaign(store, cid, spec, config, seed, mapper,
                                              on_batch=bar.update)  # fmt: skip
                from .shrink import shrink_failures

                with pg.stage("shrinking failures"):
                    cex = shrink_failures(store, cid, spec, base_raw, mapper)
        rows = store.trials(cid, kind="random")
        res = CampaignResult(
            campaign_id=cid,
            db=str(db),
            trials=trials,
            counts=store.counts(cid),
            failing_ids=[int(r["id"]) for r in rows if r["outcome"] == "fail"],
            inconclusive_ids=[int(r["id"]) for r in rows if r["outcome"] == "inconclusive"],
            first_error=next((str(r["error"]) for r in rows if r["error"]), None),
            ran=ran,
            wall_s=wall,
            counterexamples=cex,
            falsification=fz,
            startup_s=startup,
            workers=nworkers,
            worker_cpu_s=None if cpu0 is None or cpu1 is None else cpu1 - cpu0,
            client_cpu_s=pcpu,
        )
    return res
