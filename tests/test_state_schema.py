"""The state file's layout over a long run (it grows by the summaries alone once the details window
is full) and its schema's history (a schema-1 file of the previous lab opens and reads back)."""

from __future__ import annotations

import math
import sqlite3

import numpy as np
from support import fast, lab_client

from app.engine.history import HistoryLog, TargetResult, entry_of
from app.main import create_app
from app.store import state_db
from app.store.database import open_database, transaction

# The largest cell of a summary row in an SQLite table leaf page (file format, section 2.3 and
# 2.1): a 2-byte cell pointer, the payload length (1 byte: < 128), the rowid (the iteration, 3
# bytes below 2**21), the record header (its length and 6 serial types, 1 byte each) and 4 REALs
# of 8 bytes; the iteration column is the rowid (NULL in the record) and ``diverged`` (0 or 1) is
# stored in its serial type alone.
SUMMARY_CELL = 2 + 1 + 3 + 7 + 4 * 8  # [B]
LEAF_HEADER = 8  # [B] of a table leaf page
# Pages a sliding window may take on top: a partly filled leaf at each end of the details table,
# the summaries' last leaf, and one interior page when the summaries' b-tree gets a level deeper.
SLACK = 4  # [pages]


def pages_in_use(con: sqlite3.Connection) -> int:
    """The database's pages that hold data (the freelist's pages are free for the next inserts)."""
    return con.execute("PRAGMA page_count").fetchone()[0] - con.execute("PRAGMA freelist_count").fetchone()[0]


def test_once_the_details_window_is_full_the_file_grows_by_the_summaries_alone(tmp_path):
    """Saved after every iteration (8 targets, a 20-iteration details window), the file's pages in
    use grow over 600 further iterations by no more than 600 summary rows fill (their largest cell
    by SQLite's file format, pages packed by appends) plus a few partly filled pages: the details
    of the iterations that left the window take no room, and the details table is one window."""
    window, targets, more = 20, 8, 600
    con = open_database(tmp_path / "state.sqlite", state_db.SCHEMA, state_db.MIGRATIONS)
    writer = state_db.StateWriter(con)
    log = HistoryLog(window)
    rng = np.random.default_rng(0)

    def learn(iterations: int) -> None:
        for _ in range(iterations):
            errors = rng.uniform(1e-4, 0.05, (targets, 2))  # [m] RMS and largest error of each target
            log.append(entry_of(len(log) + 1, tuple(TargetResult(float(r), float(x), None) for r, x in errors)))
            writer.write(state_db.Record(None, None, [], (), log.view()))

    try:
        learn(10 * window)  # the window filled and slid for a while
        before = pages_in_use(con)
        learn(more)
        grown = pages_in_use(con) - before
        page = con.execute("PRAGMA page_size").fetchone()[0]
        details = [i for (i,) in con.execute("SELECT iteration FROM history_targets")]
    finally:
        con.close()
    bound = math.ceil(more * SUMMARY_CELL / (page - LEAF_HEADER)) + SLACK
    assert grown <= bound, f"{grown} pages more in use after {more} iterations (summaries alone: <= {bound})"
    assert details == list(range(len(log) - window + 1, len(log) + 1))


def as_schema_1(src, dst) -> None:
    """Write the state of the file at ``src`` to a new file at ``dst`` laid out as the previous lab
    wrote it (schema version 1): the per-target details in a ``targets`` column of ``history``,
    NULL for the iterations outside the details window."""
    con = open_database(dst, state_db.SCHEMA, state_db.MIGRATIONS[:1])
    try:
        con.execute("ATTACH DATABASE ? AS src", (str(src),))
        with transaction(con):
            for table in ("config", "cmps", "learning", "progress"):
                con.execute(f"INSERT INTO main.{table} SELECT * FROM src.{table}")
            con.execute(
                "INSERT INTO main.history SELECT h.*, t.targets "
                "FROM src.history AS h LEFT JOIN src.history_targets AS t USING (iteration)"
            )
        con.execute("DETACH DATABASE src")
    finally:
        con.close()


def test_a_schema_1_file_of_the_previous_lab_opens_and_reads_back_the_same_history(tmp_path):
    """A state file as the previous lab wrote it (schema 1) is migrated when the lab opens it: the
    same state and history come back (a diverged iteration's NULLs included), the details now in
    ``history_targets`` and ``history`` without its ``targets`` column; saving goes on there."""
    new, old = tmp_path / "new.sqlite", tmp_path / "old.sqlite"
    with lab_client(create_app(fast(state_file=new, history_details=3))) as client:
        client.patch("/api/config", json={"gains": {"kp": 1e7, "kd": 0.0}})  # iteration 1 diverges
        client.post("/api/learning/step")
        client.patch("/api/config", json={"gains": {"kp": 130.0, "kd": 20.0}})
        for _ in range(4):
            client.post("/api/learning/step")
        state = client.get("/api/state").json()
        history = client.get("/api/history").json()
    assert history["iterations"][0]["diverged"] and history["details_from"] == 3
    as_schema_1(new, old)
    with sqlite3.connect(old) as con:
        assert con.execute("SELECT version FROM schema").fetchall() == [(1,)]
        assert con.execute("SELECT iteration FROM history WHERE targets IS NOT NULL").fetchall() == [(3,), (4,), (5,)]
    with lab_client(create_app(fast(state_file=old, history_details=3))) as client:
        assert client.get("/api/history").json() == history
        after = client.get("/api/state").json()
        for key in ("iteration", "gains", "last_rms_error_m"):
            assert after[key] == state[key], key
        assert np.allclose(after["targets"], state["targets"], atol=0.01)  # DMPs relearned, as any restore
        client.post("/api/learning/step")
        on = client.get("/api/history").json()["iterations"]
    was = history["iterations"]
    assert on[:2] + on[3:5] == was[:2] + was[3:5] and on[5]["iteration"] == 6
    assert on[2] == {k: v for k, v in was[2].items() if k != "targets"}  # iteration 3 left the window
    con = sqlite3.connect(old)
    try:
        assert con.execute("SELECT version FROM schema").fetchall() == [(len(state_db.MIGRATIONS),)]
        assert "targets" not in [c[1] for c in con.execute("PRAGMA table_info(history)")]
        assert [i for (i,) in con.execute("SELECT iteration FROM history_targets")] == [4, 5, 6]
        assert [i for (i,) in con.execute("SELECT iteration FROM history")] == list(range(1, 7))
    finally:
        con.close()
