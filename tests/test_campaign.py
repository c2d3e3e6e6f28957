"""Campaigns: the [campaign] section, trial draws, SQLite, shrinking, falsification, replay,
and resuming after a killed worker and a killed campaign process."""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from hyswarm import graphs
from hyswarm.campaign import (
    CampaignDB,
    build_config,
    cli_main,
    draw_trial,
    parse_spec,
    replay,
    replay_main,
)
from hyswarm.campaign import falsify as fz
from hyswarm.campaign import shrink as sh
from hyswarm.campaign import spec as sp
from hyswarm.campaign import trials as tr
from hyswarm.config import config_from_dict
from hyswarm.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CHECKS = ["sim.psi-decrease", "sim.collision", "sim.clearance", "sim.finite"]

BASE: dict[str, Any] = {
    "name": "small",
    "swarm": {"n": 4},
    "network": {"topology": "complete"},
    "estimator": {"kind": "pi"},
    "gains": {"B": 2.0, "Gamma": 2.0, "nu": 1.0},
    "reference": {"waypoints": [{"t": 0.0, "mu": [0.0, 0.0], "a1": 2.0, "a2": 2.0, "theta": 0.0}]},
    "sim": {"t_end": 0.6, "max_step": 0.02},
    "campaign": {
        "n": [3, 6],
        "topology": ["complete", "path", "radius", "erdos_renyi", "tree"],
        "B": [1.0, 3.0],
        "B_skew": [-0.5, 0.5],
        "Gamma": [1.5, 2.5],
        "Gamma_rotate": True,
        "Delta": [0.0, 0.5],
        "speed": [0.0, 0.5],
        "box": [-3.0, 3.0],
        "min_separation": 0.5,
        "t_end": 0.6,
        "max_step": 0.02,
        "checks": CHECKS,
        "shrink": 0,
    },
}

# B = 0.1, Gamma = 0.2 far from (1 + nu) I, Delta = 0: Psi rises (the cross term of MODEL.md)
FAILING: dict[str, Any] = {
    **copy.deepcopy(BASE),
    "name": "failing",
    "gains": {"B": 0.1, "Gamma": 0.2, "nu": 1.0},
    "sim": {"t_end": 0.8, "max_step": 0.02},
    "campaign": {
        "n": 6,
        "topology": "complete",
        "box": [-3.0, 3.0],
        "min_separation": 0.5,
        "t_end": 0.8,
        "max_step": 0.02,
        "checks": ["sim.psi-decrease"],
        "shrink_budget": 12,
    },
}


def serial(fn, arglist):
    return [fn(*a) for a in arglist]


def cfg(doc: dict[str, Any]):
    return config_from_dict(copy.deepcopy(doc))


# --------------------------------------------------------------------------- the [campaign] section


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"n": [1, 4]}, "campaign.n"),
        ({"n": [5, 3]}, "campaign.n"),
        ({"n": 2.5}, "campaign.n"),
        ({"topology": ["ring"]}, "campaign.topology"),
        ({"B": [2.0, 1.0]}, "campaign.B"),
        ({"B": [0.0, 1.0]}, "campaign.B"),
        ({"Gamma": "big"}, "campaign.Gamma"),
        ({"Delta": [-1.0, 0.0]}, "campaign.Delta"),
        ({"edge_probability": [0.2, 1.5]}, "campaign.edge_probability"),
        ({"k_brake": [0.1, 1.0]}, "campaign.k_brake"),  # no [avoidance] in the base
        ({"objective": "speed"}, "campaign.objective"),
        ({"t_end": -1.0}, "campaign.t_end"),
        ({"shrink": -1}, "campaign.shrink"),
        ({"n": [40, 40], "min_separation": 2.0}, "campaign.box"),  # cannot fit
        ({"bogus": 1}, "campaign.bogus"),
    ],
    ids=lambda x: json.dumps(x) if isinstance(x, dict) else x,
)
def test_bad_campaign_section_names_field(patch: dict, field: str) -> None:
    doc = copy.deepcopy(BASE)
    doc["campaign"].update(patch)
    with pytest.raises(ConfigError) as exc:
        c = cfg(doc)
        parse_spec(c.campaign, c)
    assert exc.value.field == field


def test_missing_section_is_bad_input(tmp_path: Path) -> None:
    doc = copy.deepcopy(BASE)
    doc.pop("campaign")
    with pytest.raises(ConfigError, match="campaign"):
        parse_spec(None, cfg(doc))


# --------------------------------------------------------------------------- drawing trials


def test_trials_are_a_pure_function_of_seed_and_index() -> None:
    c = cfg(BASE)
    s = parse_spec(c.campaign, c)
    a = [draw_trial(s, c, 7, i)[2] for i in range(12)]
    b = [draw_trial(s, c, 7, i)[2] for i in reversed(range(12))][::-1]
    assert json.dumps(a) == json.dumps(b)  # bit for bit, independent of order
    assert json.dumps(draw_trial(s, c, 8, 0)[2]) != json.dumps(a[0])
    assert len({p["topology"] for p in a}) >= 3


def test_drawn_trials_respect_ranges_and_build_valid_configs() -> None:
    c = cfg(BASE)
    s = parse_spec(c.campaign, c)
    for i in range(25):
        _, u, p = draw_trial(s, c, 0, i)
        assert np.all((u >= 0) & (u < 1))
        assert 3 <= p["n"] <= 6
        B = np.array(p["B"])
        ev = np.linalg.eigvalsh((B + B.T) / 2)
        assert 1.0 - 1e-12 <= ev[0] and ev[1] <= 3.0 + 1e-12
        assert abs(B[1, 0] - B[0, 1]) / 2 <= 0.5 + 1e-12
        g = np.linalg.eigvalsh(np.array(p["Gamma"]))
        assert 1.5 - 1e-12 <= g[0] and g[-1] <= 2.5 + 1e-12
        pos = np.array(p["p0"])
        assert pdist(pos).min() >= 0.5 and np.all(np.abs(pos) <= 3.0)
        assert np.all(np.linalg.norm(p["v0"], axis=1) <= 0.5 + 1e-12)
        conf = build_config(c.raw, p)
        assert conf.n == p["n"] and conf.campaign is None
        np.testing.assert_array_equal(conf.swarm.p0, pos)
        if p["topology"] == "radius":
            L = graphs.laplacian(graphs.radius_edges(pos, p["radius"]), n=p["n"])
        else:
            L = graphs.laplacian(conf.network.edges, n=p["n"])
        assert graphs.is_connected(L)


def test_build_config_leaves_the_base_alone_and_keeps_its_section_order() -> None:
    """build_config copies only the sections it does not replace: the base document is
    unchanged after many trials (a trial must not leak into the next), the trial's document
    keeps the base's section order, and its values are the trial's."""
    import copy as _copy
    import json as _json

    c = cfg(BASE)
    s = parse_spec(c.campaign, c)
    base = dict(c.raw)
    before = _json.dumps(_copy.deepcopy(base), sort_keys=False, default=str)
    for i in range(10):
        _, _, p = draw_trial(s, c, 3, i)
        conf = build_config(base, p)
        conf.raw["gains"]["B"] = "mutated"  # the trial's own document, not the base's
        conf.raw["reference"]["waypoints"].append("mutated")
        assert list(conf.raw) == [k for k in base if k != "campaign"]
        assert conf.raw["swarm"]["initial"]["positions"] == p["p0"]
    assert _json.dumps(base, sort_keys=False, default=str) == before


# --------------------------------------------------------------------------- database


def test_db_stores_a_tasks_trials_in_one_transaction_all_or_none(tmp_path: Path) -> None:
    """insert_trials: a task's records in one transaction; an already stored trial (a
    redelivered task) is skipped; a record that cannot be written rolls the whole task back
    (nothing of it is stored, so --resume reruns all of it)."""
    c = cfg(BASE)
    with CampaignDB(tmp_path / "c.sqlite") as store:
        cid = store.open_campaign("x", c.raw, 3, 10, resume=False)
        recs = [(i, tr.random_trial(c.raw, c.campaign, 3, i)) for i in range(3)]
        assert store.insert_trial(cid, "random", 1, 3, recs[1][1]) is not None
        ids = store.insert_trials(cid, "random", 3, recs)
        assert ids[0] is not None and ids[1] is None and ids[2] is not None
        assert store.done_indices(cid) == {0, 1, 2}
        bad = [(5, recs[0][1]), (6, {"params": {}})]  # no outcome: the insert raises
        with pytest.raises(KeyError):
            store.insert_trials(cid, "random", 3, bad)
        assert store.done_indices(cid) == {0, 1, 2}  # trial 5 rolled back with 6
        assert store.integrity() == "ok"


def test_db_records_each_trial_once_and_checks_resume(tmp_path: Path) -> None:
    c = cfg(BASE)
    db = tmp_path / "c.sqlite"
    with CampaignDB(db) as store:
        cid = store.open_campaign("x", c.raw, 3, 10, resume=False)
        rec = tr.random_trial(c.raw, c.campaign, 3, 0)
        assert store.insert_trial(cid, "random", 0, 3, rec) is not None
        assert store.insert_trial(cid, "random", 0, 3, rec) is None  # a redelivered task
        assert store.done_indices(cid) == {0}
        with pytest.raises(ConfigError) as exc:
            store.open_campaign("x", c.raw, 3, 10, resume=False)
        assert exc.value.field == "--resume"
        assert store.open_campaign("x", c.raw, 3, 10, resume=True) == cid
        with pytest.raises(ConfigError, match="seed 3 vs 4"):
            store.open_campaign("x", c.raw, 4, 10, resume=True)
        assert store.integrity() == "ok"
        row = store.trial(1)
        assert json.loads(row["figures_json"]) == rec["figures"]


def test_unknown_check_id_makes_the_trial_inconclusive_with_a_reason() -> None:
    c = cfg(BASE)
    s = parse_spec(c.campaign, c)
    params = draw_trial(s, c, 0, 0)[2]
    rec = tr.evaluate(c.raw, params, checks=["sim.psi-decrease", "psi-decrase"])
    assert rec["outcome"] == "inconclusive"
    assert "campaign.checks" in rec["error"] and "'psi-decrase'" in rec["error"]
    assert tr.evaluate(c.raw, params, checks=CHECKS)["outcome"] == "pass"


# --------------------------------------------------------------------------- shrink, falsify, replay


def test_shrink_keeps_failing_with_fewer_agents_and_rounder_numbers() -> None:
    c = cfg(FAILING)
    s = parse_spec(c.campaign, c)
    _, _, params = draw_trial(s, c, 0, 0)
    rec = tr.evaluate(c.raw, params, checks=s.checks)
    assert rec["outcome"] == "fail" and rec["failed"] == ["sim.psi-decrease"]
    small, srec, spent, steps = sh.shrink(
        c.raw, params, rec["failed"], checks=s.checks, mapper=serial, budget=12
    )
    assert srec is not None and steps >= 2 and spent <= 12
    assert srec["outcome"] == "fail" and "sim.psi-decrease" in srec["failed"]
    assert small["n"] == 2 < params["n"]  # 6 -> 3 -> 2 agents
    p0 = np.array(small["p0"])
    assert np.array_equal(p0, np.round(p0, 2)) and not np.array_equal(
        p0, np.array(params["p0"])[:2]
    )
    # the shrunk trial is self-contained: evaluating it again fails the same way
    again = tr.evaluate(c.raw, small, checks=s.checks)
    assert again["figures"] == srec["figures"]


def test_falsification_climbs_into_a_violating_corner() -> None:
    """Only B near its lower end with Gamma far from (1+nu)I and Delta = 0 violates."""
    doc = copy.deepcopy(FAILING)
    doc["campaign"].update(
        {"n": 4, "B": [0.1, 3.0], "Gamma": [0.2, 2.0], "falsify_vary": ["B"], "falsify_popsize": 2}
    )
    c = cfg(doc)
    s = parse_spec(c.campaign, c)
    disc, u, _ = draw_trial(s, c, 0, 0)
    u = u.copy()
    u[:3] = 0.9  # start far from the violating corner
    u[3:8] = 0.0  # Gamma = 0.2 I
    seen: list[int] = []
    res = fz.search(c.raw, c.campaign, s, disc, mapper=serial, method="de", budget=30, x0=u,
                    on_batch=seen.append)  # fmt: skip
    assert res["first_violation"] is not None, res
    assert sum(seen) >= res["evaluations"] and len(seen) >= 1  # the progress callback
    assert res["violation"]["outcome"] == "fail"
    assert res["dimensions"] == 3


def _args(**kw: Any) -> argparse.Namespace:
    base = dict(
        workers=None,
        scheduler=None,
        db=None,
        seed=0,
        resume=False,
        falsify=False,
        json=None,
        no_progress=True,
        report=None,
    )
    base.update(kw)
    return argparse.Namespace(**base)


def test_replay_reproduces_bit_for_bit_and_detects_tampering(tmp_path: Path, capsys) -> None:
    c = cfg(FAILING)
    db = tmp_path / "f.sqlite"
    with CampaignDB(db) as store:
        cid = store.open_campaign(c.name, c.raw, 0, 1, resume=False)
        store.insert_trial(cid, "random", 0, 0, tr.random_trial(c.raw, c.campaign, 0, 0))
    out = tmp_path / "r.json"
    assert replay_main(_args(db=str(db), trial_id=1, json=str(out))) == 1  # the failure, again
    doc = json.loads(out.read_text())
    assert doc["verdict"] == "fail"
    ident = [ch for ch in doc["checks"] if ch["id"] == "replay-identical"][0]
    assert ident["status"] == "pass"
    assert replay(db, 1).reproduced
    html = tmp_path / "r.html"
    assert replay_main(_args(db=str(db), trial_id=1, report=str(html))) == 1
    assert "replay-identical" in html.read_text()
    con = sqlite3.connect(db)
    figs = json.loads(con.execute("SELECT figures_json FROM trials WHERE id = 1").fetchone()[0])
    figs["Xi"] = np.nextafter(figs["Xi"], np.inf)  # one ulp
    con.execute("UPDATE trials SET figures_json = ? WHERE id = 1", (json.dumps(figs),))
    con.commit()
    con.close()
    rp = replay(db, 1)
    assert not rp.reproduced and any(d.startswith("Xi") for d in rp.differences)
    assert replay_main(_args(db=str(db), trial_id=1)) == 3
    with pytest.raises(ConfigError, match="trial_id"):
        replay(db, 99)


# --------------------------------------------------------------------------- Dask: run, kill, resume


def test_local_cluster_campaign_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "c.toml"
    doc = copy.deepcopy(FAILING)
    doc["campaign"].update(
        {"n": [3, 4], "shrink": 1, "shrink_budget": 4, "falsify_budget": 4, "speed": [0.0, 0.3]}
    )
    path.write_text(_toml(doc))
    out = tmp_path / "c.json"
    db = tmp_path / "c.sqlite"
    args = _args(config=str(path), trials=3, workers=1, db=str(db), json=str(out), falsify=True)
    code = cli_main(args)
    res = json.loads(out.read_text())
    assert code == 1 and res["verdict"] == "fail"
    assert capsys.readouterr().out.splitlines()[-1].startswith("FAIL: campaign-trials fail")
    data = res["checks"][0]["data"]
    assert data["counts"]["fail"] == 3
    cex = data["counterexamples"][0]
    assert cex["trial_id"] == data["failing_trial_ids"][0]
    if cex["shrunk_id"] is not None:
        assert replay(db, cex["shrunk_id"]).reproduced
    fals = res["checks"][1]
    assert fals["id"] == "falsification" and fals["status"] == "fail"
    assert fals["data"]["first_violation"] == 1  # every trial of this scenario fails
    assert fals["data"]["random_first_failure"] == 1
    assert replay(db, fals["data"]["trial_id"]).reproduced
    with pytest.raises(ConfigError) as exc:  # the same campaign again without --resume
        cli_main(args)
    assert exc.value.field == "--resume"


def _toml(doc: dict[str, Any]) -> str:
    """A tiny TOML writer for the test documents (tables of scalars, lists, inline tables)."""

    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {val(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{a} = {val(b)}" for a, b in v.items()]
    return "\n".join(lines) + "\n"


def _count(db: Path) -> int:
    if not db.exists():
        return 0
    con = sqlite3.connect(db, timeout=30)
    try:
        return int(con.execute("SELECT COUNT(*) FROM trials WHERE kind='random'").fetchone()[0])
    except sqlite3.OperationalError:
        return 0
    finally:
        con.close()


def _wait_for(db: Path, k: int, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    t0 = time.time()
    while time.time() - t0 < timeout:
        n = _count(db)
        if n >= k or proc.poll() is not None:
            return n
        time.sleep(0.1)
    raise AssertionError(f"no {k} trials after {timeout} s")


@contextlib.contextmanager
def _closing(cluster: Any) -> Iterator[Any]:
    """Close a LocalCluster whose worker was SIGKILLed by the test.  distributed's
    ``SpecCluster._update_worker_status`` can see the killed worker's removal after the
    scheduler already forgot it and raise ``KeyError(address)`` from ``close()`` (seen once
    in CI: every assertion of the test had passed).  That is distributed's bookkeeping of
    the worker this test killed on purpose, not hyswarm's; any other error still fails."""
    try:
        yield cluster
    finally:
        try:
            cluster.close()
        except KeyError as e:
            if not str(e).strip("'").startswith("tcp://"):
                raise


def test_killed_worker_and_killed_campaign_resume_to_exactly_n(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    N = 200  # enough that the campaign cannot finish before it is killed (30 raced once the
    # compiled loop made trials fast: the process had ended when the test came to kill it)
    path = tmp_path / "c.toml"
    doc = copy.deepcopy(BASE)
    doc["campaign"]["t_end"] = 1.0
    path.write_text(_toml(doc))
    db = tmp_path / "k.sqlite"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    with _closing(cluster), Client(cluster) as client:
        cmd = [sys.executable, "-m", "hyswarm", "campaign", str(path), "--trials", str(N)]
        cmd += ["--db", str(db), "--scheduler", cluster.scheduler_address, "--no-progress"]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            _wait_for(db, 3, proc)
            worker_pids = list(client.run(os.getpid).values())
            os.kill(worker_pids[0], signal.SIGKILL)  # a worker dies mid-trial
            seen = _wait_for(db, 10, proc)
            assert proc.poll() is None, proc.communicate()
            os.kill(proc.pid, signal.SIGKILL)  # then the campaign process itself
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        partial = _count(db)
        assert seen <= partial < N
        con = sqlite3.connect(db)
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        con.close()
        client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker
        code = cli_main(
            _args(
                config=str(path),
                trials=N,
                db=str(db),
                scheduler=cluster.scheduler_address,
                resume=True,
            )
        )
    assert code == 0
    con = sqlite3.connect(db)
    rows = con.execute("SELECT trial_index FROM trials WHERE kind='random'").fetchall()
    assert sorted(r[0] for r in rows) == list(range(N))  # exactly N distinct trials
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    # the resumed trials equal a fresh draw of the same (seed, index)
    c = cfg(doc)
    s = parse_spec(c.campaign, c)
    k = N - 1
    stored = con.execute("SELECT params_json FROM trials WHERE trial_index = ?", (k,)).fetchone()
    assert json.loads(stored[0]) == json.loads(json.dumps(sp.draw_trial(s, c, 0, k)[2]))
    con.close()


def test_psi_rate_max_is_scale_free_and_signed() -> None:
    from types import SimpleNamespace

    t = np.linspace(0.0, 2.0, 401)
    q = np.exp(-t)
    v = np.zeros((t.size, 1, 2))
    v[:, 0, 0] = np.sqrt(q)
    x = np.zeros((t.size, 1, 5))
    f = np.zeros((t.size, 5))

    def rate(psi, scale=1.0):
        tr_ = SimpleNamespace(t=t, v=v * np.sqrt(scale), x=x, f=f, psi=psi * scale)
        return tr._psi_rate_max(tr_, [(0.0, 2.0)])

    r = rate(3.0 * q)  # dPsi/dt = -3 q exactly; the finite difference is within ~dt/2
    np.testing.assert_allclose(r, -3.0, rtol=5e-3)
    assert rate(3.0 * q, scale=1e4) == pytest.approx(r, rel=1e-12)
    bump = 3.0 * q + 0.5 * np.exp(-((t - 1.0) ** 2) / 0.01)  # max slope ~4.3 > 3 q(1) ~ 1.1: a rise
    assert rate(bump) > 0
    assert tr._psi_rate_max(SimpleNamespace(t=t, v=v, x=x, f=f, psi=q), [(5.0, 6.0)]) is None


def test_batched_trials_equal_single_trials_bit_for_bit():
    """A task's trials of equal shape integrate as one batch; each record is its solo record."""
    from pathlib import Path

    from hyswarm.campaign import spec as _spec
    from hyswarm.campaign import trials as _trials
    from hyswarm.config import load_config

    base = load_config(Path(__file__).resolve().parents[1] / "sims" / "campaign_small.toml")
    raw = dict(base.raw)
    sp = _spec.parse_spec(dict(base.campaign), base)
    params = [_spec.draw_trial(sp, base, 7, i)[2] for i in range(12)]
    batch = _trials.evaluate_batch(raw, params, checks=sp.checks)
    keys = {_trials._batch_key(_spec.build_config(raw, p)) for p in params}
    assert len(keys) < len(params)  # some trials really shared a batch
    for p, rec in zip(params, batch, strict=True):
        solo = _trials.evaluate(raw, p, checks=sp.checks)
        assert rec["figures"] == solo["figures"]
        assert rec["outcome"] == solo["outcome"] and rec["failed"] == solo["failed"]
        assert [c["margin"] for c in rec["checks"]] == [c["margin"] for c in solo["checks"]]


def _asdict_reference(check: Any) -> dict:
    """What Check.to_dict returned before it was written out by hand."""
    import dataclasses

    d = dataclasses.asdict(check)
    if not d["data"]:
        d.pop("data")
    return d


def test_check_to_dict_equals_asdicts_output_and_copies_deeply() -> None:
    import dataclasses
    from collections import namedtuple

    from hyswarm.verdict import Check

    @dataclasses.dataclass
    class Inner:
        a: float
        b: list

    Pair = namedtuple("Pair", "x y")
    arr = np.arange(6.0).reshape(2, 3)
    cases = [
        Check("a", "t", "pass", None, "d"),
        Check("b", "t", "fail", -0.5, "d", {}, "sampled"),
        Check("c", "t", "info", np.float64(2.5), "d",
              {"x": [1, 2.0, None, True], "n": {"deep": (1, [2, {"k": "v"}])},
               "arr": arr, "np": np.int64(3), "pair": Pair(1, [2]),
               "inner": Inner(1.0, [3, 4]), 5: "int key"}, "simulation"),  # fmt: skip
    ]
    # and every check a real trial makes
    rec = tr.evaluate(BASE, draw_trial(parse_spec(BASE["campaign"], config_from_dict(BASE)),
                                       config_from_dict(BASE), 0, 1)[2], keep_trace=True)  # fmt: skip
    cases += list(rec["check_objects"])
    assert len(cases) > 6
    for c in cases:
        got, want = c.to_dict(), _asdict_reference(c)
        assert list(got) == list(want)  # same keys in the same order
        assert json.dumps(got, default=str, sort_keys=False) == json.dumps(want, default=str)
        for k in want:
            assert type(got[k]) is type(want[k])
    got = cases[2].to_dict()
    assert got["data"]["arr"] is not arr and np.array_equal(got["data"]["arr"], arr)
    assert got["data"]["inner"] == {"a": 1.0, "b": [3, 4]}
    assert type(got["data"]["pair"]) is Pair
    got["data"]["n"]["deep"][1][1]["k"] = "changed"  # a copy: the check is untouched
    assert cases[2].data["n"]["deep"][1][1]["k"] == "v"


def _same_config(a: Any, b: Any, path: str = "config") -> None:
    import dataclasses

    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            _same_config(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, tuple | list):
        assert type(a) is type(b) and len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_config(x, y, f"{path}[{k}]")
    elif isinstance(a, dict):
        assert json.dumps(a, default=str) == json.dumps(b, default=str), path
    else:
        assert a == b or (a != a and b != b), (path, a, b)


AVOIDING: dict[str, Any] = {
    **BASE,
    "avoidance": {"r_s": 0.4, "alpha_s_deg": 30.0, "k_brake": 2.0,
                  "obstacles": [{"kind": "circle", "center": [9.0, 9.0], "radius": 0.5}]},  # fmt: skip
    "campaign": {**BASE["campaign"], "k_brake": [1.0, 3.0], "B": [0.5, 2.0]},
}


@pytest.mark.parametrize("doc", ["base", "avoiding", "campaign_small"])
def test_trial_fast_path_equals_full_validation(doc: str) -> None:
    """build_config with the task's base Config (only the sections a trial changes validated)
    gives the same Config as validating the whole trial document."""
    from hyswarm.config import load_config

    c = (load_config(REPO / "sims/campaign_small.toml") if doc == "campaign_small"
         else cfg(BASE if doc == "base" else AVOIDING))  # fmt: skip
    s = parse_spec(c.campaign, c)
    for i in range(15):
        p = draw_trial(s, c, 5, i)[2]
        _same_config(build_config(c.raw, p, c), build_config(c.raw, p))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"B": [[-1.0, 0.0], [0.0, 1.0]]}, "gains.B"),
        ({"Gamma": [[1.0, 2.0], [3.0, 4.0]]}, "gains.Gamma"),
        ({"Delta": -0.1}, "gains.Delta"),
        ({"t_end": -1.0}, "sim.t_end"),
        ({"max_step": 0.0}, "sim.max_step"),
        ({"n": 1}, "swarm.n"),
        ({"topology": "path", "edges": [[0, 99]]}, "network.edges"),
        ({"k_brake": -2.0}, "avoidance.k_brake"),
    ],
)
def test_trial_fast_path_refuses_what_full_validation_refuses(change: dict, field: str) -> None:
    """A bad value in a section a trial changes is caught on the fast path too, with the
    same message naming the field; in a task it makes that trial inconclusive, and
    on the command line a bad [campaign] range still exits 2 (test_bad_campaign_section...)."""
    c = cfg(AVOIDING)
    s = parse_spec(c.campaign, c)
    p = {**draw_trial(s, c, 5, 0)[2], **change}
    msgs = []
    for base in (c, None):
        with pytest.raises(ConfigError) as ei:
            build_config(c.raw, p, base)
        msgs.append(str(ei.value))
    assert msgs[0] == msgs[1] and msgs[0].startswith(field), msgs
    good = draw_trial(s, c, 5, 1)[2]
    recs = tr.evaluate_batch(c.raw, [p, good], checks=CHECKS, base=c)
    assert recs[0]["outcome"] == "inconclusive" and field in recs[0]["error"]
    assert recs[1]["error"] is None and recs[1]["outcome"] in ("pass", "fail")


def test_campaign_rate_is_steady_state_with_start_up_apart(tmp_path: Path, monkeypatch) -> None:
    """trials/s counts from the first task submitted to the last trial stored: a slow start
    (here a worker warm-up made 1.5 s long) is reported as startup_s and not in wall_s."""
    from distributed import Client, LocalCluster

    from hyswarm.campaign import run as rn

    real = rn._warm_worker

    def slow_warm(*a: Any) -> float:
        time.sleep(1.5)
        return real(*a)

    monkeypatch.setattr(rn, "_warm_worker", slow_warm)
    with (LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                       dashboard_address=":0") as cluster, Client(cluster) as client):  # fmt: skip
        t0 = time.perf_counter()
        res = rn.run_campaign(cfg(BASE), trials=6, db=tmp_path / "c.sqlite", client=client,
                              progress=False)  # fmt: skip
        elapsed = time.perf_counter() - t0
    assert res.ran == 6 and res.workers == 1
    assert res.startup_s >= 1.5
    assert 0 < res.wall_s <= elapsed - 1.5
    assert res.trials_per_s == pytest.approx(6 / res.wall_s)
    assert res.worker_cpu_s is not None and res.worker_cpu_s > 0
    meta = res.result().meta
    assert meta["startup_s"] == res.startup_s and meta["trials_per_s"] == res.trials_per_s
    assert meta["trials_per_total_cpu_s"] <= meta["trials_per_worker_cpu_s"]
