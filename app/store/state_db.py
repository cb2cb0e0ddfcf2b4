"""The lab's state file as an SQLite database: tables, incremental writes, and reading it back.

    config    one row: preset, pace, speed, targets, gains, robot, wall (JSON, as GET /api/state)
    cmps      one row per target: its CMP as GET /api/cmp returns it (DMP, TP parameters)
    learning  one row per target: TP weights w and covariances P (float64 blobs), learning gain,
              lead and last errors of Eq. (10); these override the weights in ``cmps``
    progress  one row: the iteration count
    history   one row per iteration: its summary (app.engine.history.COLUMNS)
    history_targets  one row per iteration of the details window: its per-target errors
              (``targets`` as GET /api/history lists them)

A :class:`StateWriter` remembers which history log and how many of its rows the file holds, so a
save is one transaction that appends the iterations since the last save, deletes the details of
those that left the details window, and rewrites the few per-target rows (and the config and
CMPs only when they changed): its cost is what changed, not the run's length. A reset (a new
log) empties both history tables in the same transaction. NaN (a diverged iteration's error) is
stored as NULL, as SQLite does.

The details live in their own table so that the file is the summaries (about 60 bytes per
iteration) plus one window of details: their rows are inserted at one end of its b-tree and
deleted at the other, so emptied pages go to SQLite's freelist and the next inserts reuse them.
(Schema version 1 kept them in a ``targets`` column of ``history``, set to NULL when they left
the window; that freed room inside pages that the appended rows never reach, about 0.8 kB per
iteration for good. Migration 2 moves them over and rebuilds ``history`` without the column.)
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.engine import progress, serialize
from app.engine.history import COLUMNS, HistoryLog, HistoryView
from app.store.database import transaction
from cmp.learning import LearningState

SCHEMA = "cmp-lab/state"
MIGRATIONS = (
    """
    CREATE TABLE config (id INTEGER PRIMARY KEY CHECK (id = 0), body TEXT NOT NULL);
    CREATE TABLE cmps (target INTEGER PRIMARY KEY, body TEXT NOT NULL);
    CREATE TABLE learning (
        target INTEGER PRIMARY KEY, gain REAL NOT NULL, lead REAL, last_error BLOB, last_error_rows INTEGER,
        tp_w BLOB NOT NULL, tp_P BLOB NOT NULL
    );
    CREATE TABLE progress (id INTEGER PRIMARY KEY CHECK (id = 0), iteration INTEGER NOT NULL);
    CREATE TABLE history (
        iteration INTEGER PRIMARY KEY, mean_rms_error_m REAL, std_rms_error_m REAL, worst_rms_error_m REAL,
        max_error_m REAL, diverged INTEGER NOT NULL, targets TEXT
    );
    """,
    """
    CREATE TABLE history_targets (iteration INTEGER PRIMARY KEY, targets TEXT NOT NULL);
    INSERT INTO history_targets SELECT iteration, targets FROM history WHERE targets IS NOT NULL;
    CREATE TABLE history_summary (
        iteration INTEGER PRIMARY KEY, mean_rms_error_m REAL, std_rms_error_m REAL, worst_rms_error_m REAL,
        max_error_m REAL, diverged INTEGER NOT NULL
    );
    INSERT INTO history_summary
        SELECT iteration, mean_rms_error_m, std_rms_error_m, worst_rms_error_m, max_error_m, diverged FROM history;
    DROP TABLE history;
    ALTER TABLE history_summary RENAME TO history;
    """,
)


@dataclass(frozen=True, eq=False)
class Record:
    """What one save writes: the config and CMPs when they changed (else None), every target's TP
    weights and learning state, and the history as of the save."""

    config: dict[str, Any] | None
    cmps: list[dict[str, Any]] | None
    tps: list[tuple[np.ndarray, np.ndarray]]  # per target: w (N, n) [N m], P (N,)
    learning: tuple[LearningState, ...]
    history: HistoryView


def _targets_json(h) -> str | None:
    return serialize.dumps(serialize.history_entry(h)["targets"]).decode() if h.targets else None


class StateWriter:
    """Writes :class:`Record`\\ s into one database; remembers what the file's history holds."""

    def __init__(self, con: sqlite3.Connection):
        self.con = con
        self._log: HistoryLog | None = None  # the log the history table mirrors (None: unknown)
        self._rows = 0  # its iterations in the table
        self._details_from = 1  # the first of them whose targets the table still holds
        self.saves, self.last_save_s, self.max_save_s, self.total_save_s = 0, 0.0, 0.0, 0.0

    def adopt(self, view: HistoryView, details_from: int) -> None:
        """The file's history already is ``view`` (just restored from it), details from ``details_from``."""
        self._log, self._rows, self._details_from = view.log, view.n, details_from

    def behind(self, view: HistoryView) -> bool:
        """True if the file's history is not (yet) ``view``."""
        return view.log is not self._log or view.n != self._rows

    def write(self, r: Record) -> None:
        t0 = time.perf_counter()
        view, con = r.history, self.con
        fresh = view.log is not self._log
        rows, dfrom = (0, 1) if fresh else (self._rows, self._details_from)
        with transaction(con):
            if r.config is not None:
                con.execute("INSERT OR REPLACE INTO config (id, body) VALUES (0, ?)", (json.dumps(r.config),))
            if r.cmps is not None:
                con.execute("DELETE FROM cmps WHERE target >= ?", (len(r.cmps),))
                con.executemany(
                    "INSERT OR REPLACE INTO cmps (target, body) VALUES (?, ?)",
                    [(j, serialize.dumps(cm).decode()) for j, cm in enumerate(r.cmps)],
                )
            con.execute("DELETE FROM learning WHERE target >= ?", (len(r.learning),))
            con.executemany(
                "INSERT OR REPLACE INTO learning VALUES (?, ?, ?, ?, ?, ?, ?)",
                [
                    (
                        j,
                        s.gain,
                        s.lead,
                        None if s.last_error is None else np.ascontiguousarray(s.last_error, float).tobytes(),
                        None if s.last_error is None else len(s.last_error),
                        np.ascontiguousarray(w, float).tobytes(),
                        np.ascontiguousarray(P, float).tobytes(),
                    )
                    for j, (s, (w, P)) in enumerate(zip(r.learning, r.tps))
                ],
            )
            if fresh:
                con.execute("DELETE FROM history")
                con.execute("DELETE FROM history_targets")
            first_detailed = view.details_from
            con.executemany(
                "INSERT INTO history VALUES (?, ?, ?, ?, ?, ?)",
                [
                    (rows + 1 + k, *(None if math.isnan(v) else float(v) for v in row[:-1]), int(row[-1]))
                    for k, row in enumerate(view.rows(rows, view.n))
                ],
            )
            details = ((i, _targets_json(view[i - 1])) for i in range(max(rows + 1, first_detailed), view.n + 1))
            con.executemany("INSERT INTO history_targets VALUES (?, ?)", [(i, t) for i, t in details if t is not None])
            if dfrom < first_detailed:  # iterations that left the details window keep their summary only
                con.execute(
                    "DELETE FROM history_targets WHERE iteration >= ? AND iteration < ?", (dfrom, first_detailed)
                )
            con.execute("INSERT OR REPLACE INTO progress (id, iteration) VALUES (0, ?)", (view.n,))
        self._log, self._rows, self._details_from = view.log, view.n, max(first_detailed, 1)
        self.saves += 1
        self.last_save_s = time.perf_counter() - t0
        self.max_save_s = max(self.max_save_s, self.last_save_s)
        self.total_save_s += self.last_save_s


def read(con: sqlite3.Connection) -> tuple[dict[str, Any], progress.Progress, int] | None:
    """The saved state (config with ``cmps``, as :func:`app.store.lab_state.restore` takes it), its
    progress and the first iteration with details; None for a database nothing was saved in yet.
    ValueError (or ParameterError) says what does not fit."""
    row = con.execute("SELECT body FROM config WHERE id = 0").fetchone()
    if row is None:
        return None
    state = json.loads(row[0])
    cmps = [json.loads(b) for (b,) in con.execute("SELECT body FROM cmps ORDER BY target")]
    learning = []
    for j, (t, gain, lead, e, e_rows, w, P) in enumerate(con.execute("SELECT * FROM learning ORDER BY target")):
        if t != j or j >= len(cmps):
            raise ValueError(f"learning row {t} has no CMP")
        tp = cmps[j]["tp"]
        tp["w"] = np.frombuffer(w, float).reshape(np.shape(tp["w"])).tolist()
        tp["P"] = np.frombuffer(P, float).reshape(np.shape(tp["P"])).tolist()
        last = None if e is None else np.frombuffer(e, float).reshape(e_rows, -1).copy()
        learning.append(LearningState(float(gain), last, None if lead is None else float(lead)))
    if len(learning) != len(cmps):
        raise ValueError(f"{len(learning)} learning states for {len(cmps)} CMPs")
    (iteration,) = con.execute("SELECT iteration FROM progress WHERE id = 0").fetchone() or (0,)
    rows = con.execute(
        "SELECT history.*, targets FROM history LEFT JOIN history_targets USING (iteration) ORDER BY iteration"
    ).fetchall()
    its = np.array([r[0] for r in rows], int)
    if not np.array_equal(its, np.arange(1, len(rows) + 1)):
        raise ValueError(f"the history rows are not iterations 1 to {len(rows)}")
    summary = np.array([[np.nan if v is None else v for v in r[1 : 1 + len(COLUMNS)]] for r in rows], float)
    k = len(rows)
    while k > 0 and rows[k - 1][-1] is not None:  # the details window: the trailing rows with targets
        k -= 1
    window = []
    for i in range(k, len(rows)):
        it, m, sd, worst, x, d, targets = rows[i]
        h = progress.entry_from_json(
            {
                "iteration": it,
                "mean_rms_error_m": m,
                "max_error_m": x,
                "diverged": bool(d),
                "targets": json.loads(targets),
            },
            i,
        )
        window.append(replace(h, std_rms_error_m=_nan(sd), worst_rms_error_m=_nan(worst)))
    view = HistoryLog.restored(summary, window, max(len(window), 1)).view()
    return {**state, "cmps": cmps}, progress.Progress(int(iteration), view, tuple(learning)), k + 1


def _nan(v) -> float:
    return math.nan if v is None else float(v)
