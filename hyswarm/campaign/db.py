"""The campaign database (SQLite): every trial recorded exactly once, never left corrupt.

* WAL journal, ``synchronous = FULL``: a killed process loses at most the trials
  being written, and a reader never sees half a transaction.
* One transaction per trial insert, or per finished task of the campaign run
  (:meth:`CampaignDB.insert_trials`: its trials all stored or none; one ``fsync`` per
  task instead of one per trial, about 3 ms each here); ``UNIQUE(campaign_id, kind, trial_index)``
  with ``INSERT OR IGNORE``: a trial delivered twice (a rescheduled Dask task,
  a resumed run) is stored once.  ``kind`` is ``random`` (the campaign's trials,
  index ``0..N-1``), ``falsify`` (violations found by the search) or ``shrunk``
  (a shrunk counterexample; ``parent_id`` points at the trial it came from).
* The campaign's parameters (base scenario document, seed, trial count) are
  stored with a fingerprint and checked on ``--resume``.

Floats in ``figures_json`` are written by :func:`json.dumps` (shortest repr,
``Infinity`` allowed): they read back bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["CampaignDB", "fingerprint"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS campaigns (
    id INTEGER PRIMARY KEY,
    fingerprint TEXT NOT NULL,
    name TEXT NOT NULL,
    seed INTEGER NOT NULL,
    trials INTEGER NOT NULL,
    base_json TEXT NOT NULL,
    created REAL NOT NULL,
    version TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id),
    kind TEXT NOT NULL,
    trial_index INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    params_json TEXT NOT NULL,
    outcome TEXT NOT NULL,
    failed TEXT NOT NULL,
    psi_increase_max REAL,
    min_distance REAL,
    min_clearance REAL,
    xi_final REAL,
    wall_s REAL,
    figures_json TEXT NOT NULL,
    checks_json TEXT NOT NULL,
    error TEXT,
    parent_id INTEGER REFERENCES trials(id),
    created REAL NOT NULL,
    UNIQUE (campaign_id, kind, trial_index)
);
CREATE TABLE IF NOT EXISTS searches (
    id INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id),
    method TEXT NOT NULL,
    result_json TEXT NOT NULL,
    created REAL NOT NULL
);
"""


def _dumps(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, allow_nan=True)


def fingerprint(base_raw: Mapping[str, Any], seed: int, trials: int) -> str:
    """SHA-256 of the canonical JSON of what determines a campaign's trials."""
    blob = _dumps({"base": base_raw, "seed": int(seed), "trials": int(trials)})
    return hashlib.sha256(blob.encode()).hexdigest()


class CampaignDB:
    """A connection to a campaign database (created if absent)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.con = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None)
            self.con.execute("PRAGMA journal_mode=WAL")
            self.con.execute("PRAGMA synchronous=FULL")
            self.con.execute("PRAGMA foreign_keys=ON")
            self.con.executescript(SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise ConfigError(
                "--db", f"{str(self.path)!r} is not a campaign database: {exc}"
            ) from None
        self.con.row_factory = sqlite3.Row

    def close(self) -> None:
        self.con.close()

    def __enter__(self) -> CampaignDB:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        self.con.execute("BEGIN IMMEDIATE")
        try:
            yield self.con
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        self.con.execute("COMMIT")

    # -- campaigns

    def campaigns(self) -> list[sqlite3.Row]:
        return list(self.con.execute("SELECT * FROM campaigns ORDER BY id"))

    def campaign(self, campaign_id: int) -> sqlite3.Row:
        row = self.con.execute("SELECT * FROM campaigns WHERE id = ?", (campaign_id,)).fetchone()
        if row is None:
            raise ConfigError("campaign_id", f"no campaign {campaign_id} in {str(self.path)!r}")
        return row

    def open_campaign(
        self, name: str, base_raw: Mapping[str, Any], seed: int, trials: int, *, resume: bool
    ) -> int:
        """The id of the campaign to run: a new one, or with ``resume`` the stored one.

        Raises
        ------
        ConfigError
            ``--resume`` when the stored campaign's parameters differ (naming
            which), and when starting afresh a campaign the database already holds.
        """
        from .. import __version__

        fp = fingerprint(base_raw, seed, trials)
        rows = self.campaigns()
        same = [r for r in rows if r["fingerprint"] == fp]
        if resume:
            if same:
                return int(same[-1]["id"])
            if rows:
                last = rows[-1]
                diffs = []
                if last["seed"] != seed:
                    diffs.append(f"seed {last['seed']} vs {seed}")
                if last["trials"] != trials:
                    diffs.append(f"trials {last['trials']} vs {trials}")
                if json.loads(last["base_json"]) != json.loads(_dumps(base_raw)):
                    diffs.append("the scenario/campaign configuration changed")
                raise ConfigError(
                    "--resume",
                    f"the campaign stored in {str(self.path)!r} (id {last['id']}) has different "
                    f"parameters: {'; '.join(diffs) or 'fingerprint differs'}; rerun with its "
                    "config, --seed and --trials, or use a new --db",
                )
        elif same:
            raise ConfigError(
                "--resume",
                f"{str(self.path)!r} already holds this campaign (id {same[-1]['id']}); "
                "pass --resume to continue it or use a new --db",
            )
        with self._tx() as con:
            cur = con.execute(
                "INSERT INTO campaigns (fingerprint, name, seed, trials, base_json, created, version)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (fp, name, int(seed), int(trials), _dumps(base_raw), time.time(), __version__),
            )
            return int(cur.lastrowid or 0)

    # -- trials

    def insert_trial(
        self,
        campaign_id: int,
        kind: str,
        index: int,
        seed: int,
        rec: Mapping[str, Any],
        *,
        parent_id: int | None = None,
    ) -> int | None:
        """Store one trial record in its own transaction; ``None`` if it was already stored."""
        with self._tx() as con:
            return self._insert(con, campaign_id, kind, index, seed, rec, parent_id)

    def insert_trials(
        self, campaign_id: int, kind: str, seed: int, recs: Sequence[tuple[int, Mapping[str, Any]]]
    ) -> list[int | None]:
        """Store the records ``(index, rec)`` of one finished task in one transaction (all of
        them or, if the process dies while writing, none); ``None`` for each already stored."""
        with self._tx() as con:
            return [self._insert(con, campaign_id, kind, i, seed, rec, None) for i, rec in recs]

    @staticmethod
    def _insert(con: sqlite3.Connection, campaign_id: int, kind: str, index: int, seed: int,
                rec: Mapping[str, Any], parent_id: int | None) -> int | None:  # fmt: skip
        f = rec.get("figures") or {}
        cur = con.execute(
            "INSERT OR IGNORE INTO trials (campaign_id, kind, trial_index, seed, params_json,"
            " outcome, failed, psi_increase_max, min_distance, min_clearance, xi_final, wall_s,"
            " figures_json, checks_json, error, parent_id, created)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                campaign_id,
                kind,
                int(index),
                int(seed),
                _dumps(rec["params"]),
                rec["outcome"],
                _dumps(list(rec.get("failed", []))),
                f.get("psi_increase_max"),
                f.get("min_distance"),
                f.get("min_clearance"),
                f.get("Xi"),
                rec.get("wall_s"),
                _dumps(f),
                _dumps(rec.get("checks", [])),
                rec.get("error"),
                parent_id,
                time.time(),
            ),
        )
        return int(cur.lastrowid) if cur.rowcount == 1 and cur.lastrowid else None

    def done_indices(self, campaign_id: int, kind: str = "random") -> set[int]:
        rows = self.con.execute(
            "SELECT trial_index FROM trials WHERE campaign_id = ? AND kind = ?", (campaign_id, kind)
        )
        return {int(r[0]) for r in rows}

    def next_index(self, campaign_id: int, kind: str) -> int:
        row = self.con.execute(
            "SELECT MAX(trial_index) FROM trials WHERE campaign_id = ? AND kind = ?",
            (campaign_id, kind),
        ).fetchone()
        return 0 if row[0] is None else int(row[0]) + 1

    def trial(self, trial_id: int) -> sqlite3.Row:
        row = self.con.execute("SELECT * FROM trials WHERE id = ?", (trial_id,)).fetchone()
        if row is None:
            raise ConfigError("trial_id", f"no trial {trial_id} in {str(self.path)!r}")
        return row

    def trials(self, campaign_id: int, *, kind: str | None = None) -> list[sqlite3.Row]:
        q = "SELECT * FROM trials WHERE campaign_id = ?"
        args: tuple[Any, ...] = (campaign_id,)
        if kind is not None:
            q += " AND kind = ?"
            args += (kind,)
        return list(self.con.execute(q + " ORDER BY kind, trial_index", args))

    def counts(self, campaign_id: int, kind: str = "random") -> dict[str, int]:
        rows = self.con.execute(
            "SELECT outcome, COUNT(*) FROM trials WHERE campaign_id = ? AND kind = ? GROUP BY outcome",
            (campaign_id, kind),
        )
        return {str(r[0]): int(r[1]) for r in rows}

    def add_search(self, campaign_id: int, method: str, result: Mapping[str, Any]) -> None:
        with self._tx() as con:
            con.execute(
                "INSERT INTO searches (campaign_id, method, result_json, created) VALUES (?, ?, ?, ?)",
                (campaign_id, method, _dumps(result), time.time()),
            )

    def integrity(self) -> str:
        return str(self.con.execute("PRAGMA integrity_check").fetchone()[0])
