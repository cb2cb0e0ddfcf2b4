"""The CMP database (app.store.cmp_database): rows, transactions, region queries, the import of the
JSON library, a killed writer, and files it must refuse without touching them."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from app.engine.cmp_io import export_cmp
from app.store.cmp_database import CMPDatabase, Learned, Task
from app.store.database import DatabaseError
from app.store.library import Library
from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario
from cmp.generalisation import Generaliser

ROOT = Path(__file__).resolve().parents[1]
SC = ReachingScenario(n_targets=4)


def learned(target, name=None, robot="planar3") -> Learned:
    """A (zero-TP) CMP of the paper's task to the given target, as the lab exports it."""
    c = SC.primitive(np.asarray(target, float), 3)
    task = Task(robot, tuple(target), SC.y0, SC.period, gains=SC.cmp.gains)
    return Learned(task, export_cmp(c, 0), iterations=25, final_rms_error_m=5e-4, learning_gain=0.2, name=name)


def test_a_saved_row_reads_back_with_its_task_and_cmp(tmp_path):
    """A row's task, learning record and CMP JSON come back as saved."""
    item = learned((2.0, 1.5), name="right")
    with CMPDatabase(tmp_path / "db.sqlite") as db:
        rid = db.add(item)
        row = db.get(rid)
    assert row.task == item.task and row.cmp == item.cmp and row.name == "right"
    assert (row.iterations, row.final_rms_error_m, row.learning_gain) == (25, 5e-4, 0.2)
    assert row.saved_at > 0


def test_rows_are_queried_by_robot_box_and_radius(tmp_path):
    """Region queries return exactly the targets inside the box or the circle, of the robot asked."""
    targets = [(2.0, 1.5), (1.0, 2.5), (0.0, 1.5), (1.0, 0.5)]
    with CMPDatabase(tmp_path / "db.sqlite") as db:
        db.add_many([learned(t) for t in targets] + [learned((2.0, 1.5), robot="planar4")])
        assert db.count() == 5 and db.count("planar3") == 4
        in_box = db.rows("planar3", box=((0.5, 1.0), (2.5, 3.0)))
        assert sorted(r.task.target for r in in_box) == [(1.0, 2.5), (2.0, 1.5)]
        near = db.rows(center=(1.9, 1.6), radius=0.2)
        assert sorted(r.task.robot for r in near) == ["planar3", "planar4"]
        assert db.rows("planar3", center=(1.0, 1.5), radius=0.99) == []
        assert len(db.compatible("planar3", SC.y0, SC.period, SC.cmp.gains)) == 4
        assert db.compatible("planar3", (1.0, 1.6), SC.period) == []


def test_a_failed_save_saves_nothing(tmp_path):
    """A batch with one CMP that does not belong to its task is refused whole."""
    good, bad = learned((2.0, 1.5)), learned((1.0, 2.5))
    bad = Learned(Task("planar3", (1.0, 2.5), (0.0, 0.0), SC.period), bad.cmp)
    with CMPDatabase(tmp_path / "db.sqlite") as db:
        with pytest.raises(ParameterError, match="starts at"):
            db.add_many([good, bad])
        assert db.count() == 0


def test_rows_become_samples_a_generaliser_fits(tmp_path):
    """Rows of one task give the Generaliser's samples; the predicted DMP of a stored target is its own."""
    with CMPDatabase(tmp_path / "db.sqlite") as db:
        db.add_many([learned(t) for t in SC.targets()])
        samples = db.stored_cmps(db.compatible("planar3", SC.y0, SC.period))
    pred = Generaliser(samples).predict(SC.targets()[1])
    np.testing.assert_allclose(pred.dmp.w, samples[1].dmp.w, atol=1e-9)


def test_the_json_library_moves_in_as_named_rows(tmp_path):
    """import_library copies each saved file as a named row with its task read from the CMP, once."""
    lib = Library(tmp_path / "lib")
    lib.save("up", learned((1.0, 2.5)).cmp)
    with CMPDatabase(tmp_path / "db.sqlite") as db:
        assert len(db.import_library(lib.folder, "planar3")) == 1
        assert db.import_library(lib.folder, "planar3") == []  # already in
        (row,) = db.rows()
        assert row.name == "up" and row.task.start == SC.y0
        np.testing.assert_allclose(row.task.target, (1.0, 2.5), atol=2e-3)
        assert db.export_file(row.id)["cmp"] == lib.load("up")


def test_a_file_that_is_not_sqlite_is_refused_and_left_as_it_was(tmp_path):
    """Opening a text file as the database raises DatabaseError and does not change it."""
    path = tmp_path / "notes.sqlite"
    path.write_text("my notes, not a database\n" * 100)
    before = path.read_bytes()
    with pytest.raises(DatabaseError, match="not a database"):
        CMPDatabase(path)
    assert path.read_bytes() == before


def test_a_database_of_a_newer_schema_is_refused_and_left_as_it_was(tmp_path):
    """A file whose CMP schema version is beyond this lab's raises DatabaseError; rows untouched."""
    path = tmp_path / "db.sqlite"
    with CMPDatabase(path) as db:
        db.add(learned((2.0, 1.5)))
    con = sqlite3.connect(path)
    con.execute("UPDATE schema SET version = 99 WHERE name = 'cmp-lab/cmp-database'")
    con.commit()
    con.close()
    before = path.read_bytes()
    with pytest.raises(DatabaseError, match="schema version 99"):
        CMPDatabase(path)
    assert path.read_bytes() == before


WRITER = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from test_cmp_database import learned
    from app.store.cmp_database import CMPDatabase
    db = CMPDatabase(sys.argv[1])
    item = learned((2.0, 1.5))
    for i in range(100000):
        rid = db.add_many([item, item])[-1]
        print(rid, flush=True)
    """
)


@pytest.mark.slow
def test_a_writer_killed_mid_save_leaves_every_committed_row_readable(tmp_path):
    """SIGKILL a process saving rows in a loop: every row it reported committed loads."""
    path = tmp_path / "db.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER.format(tests=str(ROOT / "tests")), str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    committed = 0
    deadline = time.monotonic() + 120
    assert proc.stdout is not None
    while committed < 40 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        committed = int(line)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert committed >= 40, "the writer did not commit 40 rows in time"
    with CMPDatabase(path) as db:
        rows = db.rows()
        assert len(rows) >= committed and len(rows) % 2 == 0  # pairs: each save whole or not at all
        assert all(r.id == i + 1 for i, r in enumerate(rows))
        db.stored_cmps(rows)  # every CMP loads
    assert json.dumps(rows[-1].cmp)
