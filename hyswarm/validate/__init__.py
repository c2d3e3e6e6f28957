r"""``hyswarm validate``: the deployment gate for one gain set and scenario.

:func:`validate` runs every check on a :class:`~hyswarm.config.Config` and returns a
:class:`~hyswarm.verdict.Result`:

1. structural margins of the gains (:mod:`.checks`; loading already rejected invalid ones);
2. realisability of every waypoint (minimum covariance eigenvalue of :math:`f^*`);
3. connectivity and :math:`\lambda_2` of the communication graph at the start;
4. the certificates of ``hyswarm check`` (:func:`hyswarm.certificates.run_checks`: the
   :math:`\Psi`-decrease gain condition behind (19) with a counterexample when it fails,
   CQLF of the avoidance modes (21)-(24), estimator LMIs, spectral bounds);
5. the proof obligations this gain set relies on (:mod:`.audit`);
6. one simulation of the scenario (:func:`hyswarm.trace.trace_checks`: Ψ on constant-f*
   intervals, collisions, clearance, chattering, finiteness, connectivity over the run
   (minimum :math:`\lambda_2`), final Ξ);
7. the estimator's tracking class against the reference, with the predicted steady error
   per Laplacian mode, evaluated on the simulated motion (:mod:`.tracking`);
8. a batch of simulations from perturbed initial conditions, seeds recorded (:mod:`.batch`).

Verdict (DESIGN.md): ``fail`` if any check fails, ``inconclusive`` if any is inconclusive
and none fails, ``pass`` otherwise; exit status 0 / 1 / 3, and 2 for bad input
(:class:`~hyswarm.errors.ConfigError`, raised before anything is written).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__, graphs
from .._progress import NULL, Progress
from .._progress import enabled as progress_enabled
from ..config import Config, load_config
from ..errors import ConfigError
from ..report.gainset import gain_set
from ..verdict import Check, Result
from .audit import audit_checks, cached_audit, relevant_ids
from .batch import perturbation_check, perturbed_initial_conditions, perturbed_runs
from .checks import graph_check, initial_laplacian, realisability_check, structural_checks
from .tracking import estimator_poles, steady_error, tracking_check

__all__ = [
    "Settings",
    "Validation",
    "cli_main",
    "perturbed_initial_conditions",
    "report_meta",
    "run",
    "steady_error",
    "thin_trace",
    "validate",
]


@dataclass(frozen=True)
class Settings:
    """Settings of a validation run; :meth:`for_mode` picks the quick or full defaults."""

    quick: bool = False
    perturbations: int = 64
    """Number of perturbed initial conditions (4 with ``quick``; 8 before 64 fitted in a full
    run's time)."""
    perturb_t_end: float | None = None
    """Horizon of the perturbed runs: ``None`` the scenario's ``sim.t_end``; ``0`` (quick) the
    end of the first constant-f* interval or a quarter of the run, whichever is later."""
    position_sigma: float = 0.2
    """Position perturbation, as a fraction of the smallest start spacing."""
    velocity_sigma: float = 0.1
    """Standard deviation of the velocity perturbation."""
    seed: int = 0
    """Base seed of the perturbation batch; run ``k`` uses ``seed + k``."""
    tracking_tol: float = 0.1
    """Tolerance on the predicted relative steady estimation error (:mod:`.tracking`)."""
    audit_budget_s: float = 20.0
    """Time budget per proof obligation."""
    audit_cache: bool = True
    """Reuse decided obligations from the on-disk cache (:func:`.audit.cached_audit`)."""
    workers: int | None = None
    """Processes for the run (``None``: ``min(2, cpu_count)``).  With 2 the certificates, the
    proof obligations and a share of the perturbed starts run in a forked process beside the
    scenario's simulation (:class:`_Side`); 1 runs every stage here.  The checks are the same."""
    max_step: float | None = None
    """Integrator step override for every simulation (``None``: ``sim.max_step``)."""
    check_halving: bool = True
    """Re-run a Ψ rise at half the step, to tell a real rise from integration error."""

    @classmethod
    def for_mode(cls, quick: bool, **overrides: Any) -> Settings:
        base: dict[str, Any] = {"quick": quick, "perturbations": 4 if quick else 64}
        if quick:
            base.update(audit_budget_s=10.0, perturb_t_end=0.0)
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)


@dataclass
class Validation:
    """A validation's :class:`Result` plus what a report draws: the scenario's trace."""

    result: Result
    trace: Any | None
    config: Config
    timings: dict[str, float] = field(default_factory=dict)


def _timed(timings: dict[str, float], key: str, fn: Any, *args: Any, **kw: Any) -> Any:
    t0 = time.perf_counter()
    try:
        return fn(*args, **kw)
    finally:
        timings[key] = round(time.perf_counter() - t0, 3)


def _missing(id: str, title: str, what: str, exc: BaseException) -> Check:
    return Check(
        id, title, "inconclusive", None, f"{what} unavailable: {type(exc).__name__}: {exc}"
    )


def _certificates(config: Config) -> list[Check]:
    try:
        from ..certificates import run_checks
    except ImportError as exc:  # pragma: no cover - part of the package
        return [_missing("certificates", "LMI/SDP certificates", "hyswarm.certificates", exc)]
    return list(run_checks(config))


def _audit(config: Config, settings: Settings) -> list[Check]:
    try:
        from ..symbolic import obligation_ids
    except ImportError as exc:  # pragma: no cover
        return [_missing("audit", "proof obligations", "hyswarm.symbolic", exc)]
    ids = relevant_ids(config, list(obligation_ids()))
    obligations, _ = cached_audit(ids, budget_s=settings.audit_budget_s,
                                  use_cache=settings.audit_cache)  # fmt: skip
    return audit_checks(config, obligations)


def _deployment(config: Config, checks: list[Check], trace: Any, settings: Settings) -> list[Check]:
    """The ``deployment.*`` rows (:mod:`hyswarm.deployment`): margins for every config (about
    the idealised run's end), and the deployment simulation when ``[deployment]`` is set."""
    from ..deployment.checks import validate_checks

    return validate_checks(config, checks, trace, max_step=settings.max_step)


def _idealised(config: Config) -> Config:
    """The config without its ``[deployment]`` section: what the paper's claims are about."""
    import dataclasses

    return config if config.deployment is None else dataclasses.replace(config, deployment=None)


def _simulate(config: Config, settings: Settings, bar: bool = False) -> tuple[Any, list[Check]]:
    from ..simulate import simulate
    from ..trace import trace_checks

    tr = simulate(config, progress=bar, max_step=settings.max_step,
                  check_halving=settings.check_halving)  # fmt: skip
    return tr, list(trace_checks(tr, config))


def report_meta(config: Config, settings: Settings, L0: Any) -> dict[str, Any]:
    spec = graphs.spectrum(L0)
    est = config.estimator
    poles = estimator_poles(est.kind, spec, gamma=est.gamma, alpha=est.alpha)
    obstacles = []
    if config.avoidance is not None:
        for ob in config.avoidance.obstacles:
            d: dict[str, Any] = {"kind": ob.kind}
            if ob.kind == "circle":
                d.update(center=np.asarray(ob.center).tolist(), radius=ob.radius)
            else:
                d.update(vertices=np.asarray(ob.vertices).tolist())
            obstacles.append(d)
    desc = str(config.raw.get("description", "")) if config.raw else ""
    notes = [
        "Parameters the paper does not give (gains, obstacle geometry, shell parameters, initial "
        "positions) are chosen in the scenario file; the verdict is about those choices.",
        "Psi-decrease (19) is claimed, and checked, only while f* is constant (green bar in the "
        "Psi figure); during ramps Psi may legitimately rise (audit obligation eq19.ramp).",
    ]
    return {
        "name": config.name,
        "config": config.source,
        "description": desc,
        "n": config.n,
        "estimator_kind": est.kind
        + (f" (gamma={est.gamma:g})" if est.kind == "pi" else "")
        + (f" (alpha={est.alpha:g})" if est.kind == "ramp" else ""),
        "topology": config.network.topology
        + (f" (radius {config.network.radius:g})" if config.network.radius is not None else ""),
        "mode": "quick" if settings.quick else "full",
        "hyswarm_version": __version__,
        "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
        "graph": {"spectrum": spec.tolist(), "lambda2_0": float(spec[1]) if spec.size > 1 else 0.0},
        "estimator": {
            "kind": est.kind,
            "gamma": est.gamma,
            "alpha": est.alpha,
            "poles": poles.tolist(),
        },  # fmt: skip
        "obstacles": obstacles,
        "safety_radius": config.avoidance.safety_radius if config.avoidance else None,
        "constant_intervals": [
            list(iv) for iv in config.reference.constant_intervals(config.sim.t_end)
        ],
        "notes": notes,
        "gain_set": gain_set(config),
    }


def _parallel(s: Settings) -> bool:
    """Whether :func:`run` may fork a side process (:class:`_Side`): ``s.workers`` allows two,
    the platform is Linux (macOS system libraries are not fork-safe; Windows cannot fork), and
    no other thread could hold a lock the child would need (a tqdm monitor thread only sleeps);
    never from a daemon process (a Dask worker)."""
    import multiprocessing as mp
    import sys
    import threading

    workers = min(2, os.cpu_count() or 1) if s.workers is None else s.workers
    if workers < 2 or not sys.platform.startswith("linux") or mp.current_process().daemon:
        return False
    others = [t for t in threading.enumerate()
              if t is not threading.current_thread() and type(t).__name__ != "TMonitor"]  # fmt: skip
    return not others


class _Starts:
    """The perturbed starts, in chunks that this process and the side process share.

    Each process takes the next chunk when it is free (a counter in shared memory), so the one
    that finishes its own stages first simulates more starts.  Without a side process all the
    starts are one chunk: one :func:`~hyswarm.simulate.simulate_batch`.
    """

    def __init__(self, chunks: list[list[int]], counter: Any) -> None:
        self.chunks, self.counter = chunks, counter

    @property
    def shared(self) -> bool:
        return self.counter is not None

    @classmethod
    def make(cls, k: int, *, shared: bool) -> _Starts:
        ks = list(range(k))
        if not shared:
            return cls([ks] if ks else [], None)
        import multiprocessing as mp

        parts = 4 if k >= 32 else 2  # a chunk is one batch: fewer chunks, fewer batched steps
        size = max(1, -(-k // parts))
        counter = mp.get_context("fork").Value("i", 0)
        return cls([ks[a : a + size] for a in range(0, k, size)], counter)

    def _next(self) -> int:
        with self.counter.get_lock():
            j = int(self.counter.value)
            self.counter.value = j + 1
        return j

    def runs(self, config: Config, s: Settings) -> list[dict[str, Any]] | Exception:
        """The records of every chunk this process takes (or the exception that stopped it)."""
        out: list[dict[str, Any]] = []
        try:
            if not self.shared:
                return perturbed_runs(_idealised(config), s, self.chunks[0]) if self.chunks else []
            while (j := self._next()) < len(self.chunks):
                out += perturbed_runs(_idealised(config), s, self.chunks[j])
        except Exception as exc:
            return _picklable(exc)
        return out


def _side_main(conn: Any, config: Config, s: Settings, starts: _Starts) -> None:
    """The forked process of :class:`_Side`: certificates, obligations, perturbed starts."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        certs = _timed(timings, "certificates", _certificates, config)
        audit = _timed(timings, "audit", _audit, config, s)
        runs = _timed(timings, "perturbed", starts.runs, config, s)
        timings["total"] = round(time.perf_counter() - t0, 3)
        conn.send(("ok", (certs, audit, runs, timings)))
    except BaseException as exc:  # re-raised by the parent, as if raised there
        conn.send(("raise", _picklable(exc) if isinstance(exc, Exception) else RuntimeError(
            f"validate's side process stopped: {type(exc).__name__}")))  # fmt: skip
    finally:
        conn.close()


def _picklable(exc: Exception) -> Exception:
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


class _Side:
    """The stages that do not need the scenario's trace, in a forked process.

    On a machine with two cores the certificates (cvxpy and python-control are imported there),
    the proof obligations and a share of the perturbed starts (:class:`_Starts`) run beside this
    process's simulation:
    validate's wall time is the longer of the two, not their sum.  Every check is computed by
    the same functions as in one process, so the result does not depend on it (tested).
    """

    def __init__(self, proc: Any, conn: Any) -> None:
        self._proc, self._conn = proc, conn

    @classmethod
    def start(cls, config: Config, s: Settings, starts: _Starts) -> _Side:
        import multiprocessing as mp
        import sys

        ctx = mp.get_context("fork")
        recv, send = ctx.Pipe(duplex=False)
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            stream.flush()
        proc = ctx.Process(target=_side_main, args=(send, config, s, starts), daemon=True)
        proc.start()
        send.close()
        return cls(proc, recv)

    def result(self) -> tuple[list[Check], list[Check], list[dict[str, Any]] | Exception,
                              dict[str, float]]:  # fmt: skip
        try:
            kind, value = self._conn.recv()
        except EOFError:  # the process died (killed, out of memory): nothing was computed
            self._proc.join()
            raise RuntimeError(
                f"validate's side process exited with status {self._proc.exitcode} before "
                "sending its checks (run with workers=1 to compute them in one process)"
            ) from None
        finally:
            self._conn.close()
        self._proc.join()
        if kind == "raise":
            raise value
        return value  # type: ignore[no-any-return]

    def stop(self) -> None:
        self._proc.kill()
        self._proc.join()
        self._conn.close()


STAGES = ("gain conditions", "certificates", "proof obligations", "simulation", "tracking",
          "deployment margins", "perturbed starts")  # fmt: skip
"""The stages of :func:`run`, as the progress display names them."""


def run(
    config: Config,
    *,
    quick: bool = False,
    settings: Settings | None = None,
    progress: Progress | None = None,
) -> Validation:
    """Run every check of the validation on ``config``; see the module docstring.

    Parameters
    ----------
    config : hyswarm.config.Config
        A loaded scenario (use :func:`hyswarm.load_config`).
    quick : bool, keyword-only
        Smaller perturbation batch and audit budget (ignored when ``settings`` is given).
    settings : Settings, keyword-only
        Full control over the run.
    progress : hyswarm._progress.Progress, keyword-only
        Stage display on a terminal (default: silent); its stages are :data:`STAGES`.

    Returns
    -------
    Validation
        The :class:`~hyswarm.verdict.Result` (checks and ``meta``) and the scenario's trace.
    """
    s = settings if settings is not None else Settings.for_mode(quick)
    pg = progress if progress is not None else NULL
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    checks: list[Check] = []
    with pg.stage("gain conditions"):
        checks += structural_checks(config)
        L0 = initial_laplacian(config)
    starts = _Starts.make(s.perturbations, shared=_parallel(s))
    side = _Side.start(config, s, starts) if starts.shared else None
    if side is None:
        with pg.stage("certificates"):
            certs: list[Check] = _timed(timings, "certificates", _certificates, config)
        with pg.stage("proof obligations"):
            audit: list[Check] = _timed(timings, "audit", _audit, config, s)
    trace = None
    sim_checks: list[Check] = []
    try:
        with pg.stage("simulation"):
            trace, sim_checks = _timed(timings, "simulation", _simulate, _idealised(config), s, pg.on)
    except ConfigError:
        if side is not None:
            side.stop()
        raise
    except Exception as exc:  # the simulator failing is a finding, never a pass
        sim_checks = [_missing("sim.run", "simulation of the scenario", "the simulation", exc)]
    with pg.stage("tracking"):
        tracking = _timed(timings, "tracking", tracking_check, config, trace, tol=s.tracking_tol)
    runs: list[dict[str, Any]] | Exception = []
    if s.perturbations > 0:
        with pg.stage("perturbed starts"):  # one batched simulation (simulate_batch) per process
            runs = _timed(timings, "perturbed", starts.runs, config, s)
    if side is not None:
        with pg.stage("certificates"), pg.stage("proof obligations"):
            certs, audit, side_runs, side_timings = side.result()
        timings.update(certificates=side_timings["certificates"], audit=side_timings["audit"],
                       side_process=side_timings["total"])  # fmt: skip
        if not isinstance(runs, Exception):
            runs = side_runs if isinstance(side_runs, Exception) else side_runs + runs
    if not any(c.id.startswith("reference.realisable") for c in certs):
        checks.append(realisability_check(config))
    checks.append(graph_check(config, L0))
    checks += certs + audit + sim_checks + [tracking]
    with pg.stage("deployment margins"):
        checks += _timed(timings, "deployment", _deployment, config, checks, trace, s)
    if s.perturbations > 0:
        try:
            if isinstance(runs, Exception):
                raise runs
            checks.append(perturbation_check(_idealised(config), s, runs)[0])
        except Exception as exc:
            checks.append(_missing("perturbed.batch", "perturbed initial conditions",
                                   "the perturbation batch", exc))  # fmt: skip
    meta = report_meta(config, s, L0)
    meta["certificate_ids"] = [c.id for c in certs]
    timings["total"] = round(time.perf_counter() - t_start, 3)
    meta["timings_s"] = timings
    meta["wall_s"] = timings["total"]
    return Validation(Result(tuple(checks), meta), trace, config, timings)


def validate(config: Config | str | os.PathLike[str], *, quick: bool = False) -> Result:
    """Validate one gain set and scenario: the :class:`~hyswarm.verdict.Result` of :func:`run`.

    ``config`` may be a loaded :class:`~hyswarm.config.Config` or a path to a TOML file
    (a bad file raises :class:`~hyswarm.errors.ConfigError`).
    """
    cfg = config if isinstance(config, Config) else load_config(Path(config))
    return run(cfg, quick=quick).result


TRACE_SAVE_SAMPLES = 1500
"""The trace saved beside ``--json`` keeps at most this many samples (it is for drawing)."""


def thin_trace(trace: Any, max_samples: int = TRACE_SAVE_SAMPLES) -> Any:
    """A copy of ``trace`` with at most ``max_samples`` samples, for the report's figures.

    Evenly spaced samples plus the first, the last and those where the minimum distance
    and the clearance are smallest; events and meta are kept whole.  The checks are always
    computed on the full trace; ``meta["thinned_from"]`` records the original length.
    """
    import dataclasses

    T = len(trace.t)
    if T <= max_samples:
        return trace
    idx = np.linspace(0, T - 1, max_samples - 2).round().astype(np.intp)
    extra = [int(np.argmin(trace.min_distance))]
    if np.any(np.isfinite(trace.clearance)):
        extra.append(int(np.argmin(trace.clearance)))
    idx = np.unique(np.concatenate([idx, extra]))
    arrays = {f.name: getattr(trace, f.name)[idx] for f in dataclasses.fields(trace)
              if isinstance(getattr(trace, f.name), np.ndarray)}  # fmt: skip
    return dataclasses.replace(trace, **arrays, thinned_from=T)


def _trace_path(json_path: Path) -> Path:
    name = json_path.name
    stem = name[: -len(".json")] if name.endswith(".json") else json_path.stem
    return json_path.with_name(stem + ".trace.npz")


def cli_main(args: Any) -> int:
    """``hyswarm validate CONFIG [--json P] [--report P.html] [--markdown P.md] [--quick]``.

    Prints one line per check and the verdict; writes the outputs atomically (the config is
    loaded, and rejected with :class:`ConfigError`, before anything is written).  With
    ``--json`` the trace is saved beside it (``RESULT.trace.npz``, named in ``meta.trace``)
    so that ``hyswarm report RESULT.json`` can draw it.  Returns the verdict's exit code.
    """
    config = load_config(args.config)
    outputs = [getattr(args, k, None) for k in ("json", "report", "markdown")]
    src = Path(args.config).resolve()
    for out in outputs:
        if out and Path(out).resolve() == src:
            raise ConfigError(
                "--json/--report/--markdown", f"output {out!r} would overwrite the config"
            )
    cert_dir = getattr(args, "certificates", None)
    if cert_dir and Path(cert_dir).exists() and not Path(cert_dir).is_dir():
        raise ConfigError("--certificates", f"{cert_dir!r} exists and is not a directory")
    quick = bool(getattr(args, "quick", False))
    stages = STAGES if Settings.for_mode(quick).perturbations > 0 else STAGES[:-1]
    with Progress("validate", stages, on=progress_enabled(json=args.json)) as pg:
        v = run(config, quick=quick, progress=pg)
        pg.close(final=f"checks done in {v.timings.get('total', 0):.1f} s")
    res = v.result
    if getattr(args, "rigorous", False) or cert_dir:
        from ..certificates.portable import rigorous, write_certificates

        if getattr(args, "rigorous", False):
            res = Result(tuple(rigorous(res.checks, res.meta.get("certificate_ids", []))), res.meta)
            res.meta["rigorous"] = True
        if cert_dir:
            res.meta["certificate_files"] = [
                str(p) for p in write_certificates(res.checks, config, cert_dir)
            ]
    width = max((len(c.id) for c in res.checks), default=10)
    for c in res.checks:
        margin = "" if c.margin is None else f" [margin {c.margin:.4g}]"
        print(f"{c.status:<12} {c.id:<{width}}  {c.detail}{margin}")
    print(f"verdict: {res.verdict}  ({res.summary_line()}; {v.timings.get('total', 0):.1f} s)")
    from .._io import write_json

    if args.json:
        jp = Path(args.json)
        if v.trace is not None and str(args.json) != "-":  # no file beside standard output
            tp = _trace_path(jp)
            thin_trace(v.trace).save(tp)
            res.meta["trace"] = tp.name
        write_json(jp, res.to_dict())
    if args.report or args.markdown:
        from ..report import write_report

        write_report(res, v.trace, html=args.report, markdown=args.markdown)
    return res.exit_code
