"""`cmp-lab sweep` running: tiny sweeps (2-4 runs of a few iterations) on the local pool and on
Ray, bit-identical to the serial runs; a killed or interrupted sweep resumed; runs that raise,
diverge or kill their worker recorded as rows; the database hook fed."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sweep_faults
from support import poll

from app import sweep
from app.cli import build_parser
from app.sweep import hook
from app.sweep.experiment import deterministic, run_row
from app.sweep.grid import axes_from, runs
from app.sweep.results import JOURNAL, TABLE, read_journal

pytestmark = pytest.mark.slow
TINY = ["--param", "kp=60,100", "--param", "iterations=4", "--param", "n_targets=2"]
ROOT = Path(__file__).resolve().parents[1]


def run_sweep(out: Path, *argv: str, experiment=None) -> int:
    return sweep.run(build_parser().parse_args(["sweep", "--out", str(out), *argv]), experiment)


def rows(out: Path) -> dict[str, dict]:
    """The journal's rows by run id, without what may differ between machines and runs (times, host)."""
    return {r["run_id"]: deterministic(r) for r in read_journal(out / JOURNAL)}


def table(out: Path) -> list[dict]:
    with open(out / TABLE, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def serial():
    """The tiny sweep's rows run one after the other in this process."""
    specs = runs(axes_from(TINY[1::2], None))
    out = {}
    for s in specs:
        r, _ = run_row(s)
        out[s.run_id] = deterministic(r)
    return out


def test_the_local_pool_gives_the_serial_rows_bit_for_bit(tmp_path, serial):
    """Two spawned workers: every row (but seconds and host) equals the serial run's, in the journal and the table."""
    assert run_sweep(tmp_path, *TINY, "--workers", "2") == 0
    got = rows(tmp_path)
    assert got == serial and all(r["status"] == "ok" for r in got.values())
    some = next(iter(serial.values()))
    assert some["converged_mean_rms_error_m"] < 0.01 and some["wall.ratio"] > 1  # it learned, and it is numbers
    for cells in table(tmp_path):  # the table's cells read back as the same floats
        want = serial[cells["run_id"]]
        for k, v in want.items():
            if isinstance(v, float) and math.isfinite(v):
                assert float(cells[k]) == v, k
    assert (tmp_path / "summary.png").stat().st_size > 10_000


def test_ray_gives_the_serial_rows_bit_for_bit(tmp_path, serial, ray_instance):
    """The Ray backend on a local instance (started once per test run): the same rows."""
    assert run_sweep(tmp_path, *TINY, "--backend", "ray") == 0
    assert rows(tmp_path) == serial


def test_each_local_worker_has_one_blas_thread_set_before_numpy(tmp_path):
    """OMP_NUM_THREADS (and the others) are 1 in a worker, set before numpy was imported there."""
    assert run_sweep(tmp_path, "--param", "kp=1,2", "--workers", "2", experiment=sweep_faults.threads) == 0
    got = list(rows(tmp_path).values())
    assert len(got) == 2 and all(r["omp_threads"] == 1 and r["numpy_before"] is False for r in got)


def test_a_run_that_raises_and_one_that_diverges_are_rows_and_the_sweep_goes_on(tmp_path):
    """kp = 77 raises (both of its runs), kd = 1000 diverges at once: rows with the error; the rest is ok."""
    argv = ["--param", f"kp={sweep_faults.BAD_KP},100", "--param", "kd=20,1000"]
    argv += ["--param", "iterations=3", "--param", "n_targets=1", "--workers", "2"]
    assert run_sweep(tmp_path, *argv, experiment=sweep_faults.raises) == 0
    by = {(r["kp"], r["kd"]): r for r in rows(tmp_path).values()}
    assert len(by) == 4
    for kd in (20.0, 1000.0):
        assert by[(77.0, kd)]["status"] == "error" and by[(77.0, kd)]["error"] == "RuntimeError: a run that raises"
    bad = by[(100.0, 1000.0)]
    assert bad["status"] == "diverged" and bad["error"].startswith("iteration 1: ") and "joint speed" in bad["error"]
    assert "unstable at the start" in bad["warning"]  # what reproduce printed, in the row
    assert bad["iterations.1.mean_rms_error_m"] is None  # a diverged target's error is unbounded
    assert by[(100.0, 20.0)]["status"] == "ok" and by[(100.0, 20.0)]["error"] == ""
    assert [r["status"] for r in table(tmp_path)].count("ok") == 1


def test_a_worker_that_dies_is_retried_once_then_recorded_as_crashed(tmp_path):
    """kp = 77 kills its worker process: the runs in flight with it are retried alone and finish;
    it dies again alone and is a crashed row."""
    argv = ["--param", f"kp=60,{sweep_faults.BAD_KP},100", "--param", "iterations=2", "--param", "n_targets=1"]
    assert run_sweep(tmp_path, *argv, "--workers", "2", experiment=sweep_faults.kills_its_worker) == 0
    by = {r["kp"]: r for r in rows(tmp_path).values()}
    assert by[77.0]["status"] == "crashed" and by[77.0]["error"] == "its worker process died, twice"
    assert by[60.0]["status"] == by[100.0]["status"] == "ok"


def test_runs_submitted_while_the_pool_breaks_are_run_once_each(tmp_path, monkeypatch):
    """A run kills its worker while the sweep records another's row: the run it submits next meets
    the broken pool, and is neither lost nor failed; every run has its row once, the killer is crashed."""
    import time

    from app.sweep.backends import run_local

    monkeypatch.setenv("SWEEP_TEST_MARKER", str(tmp_path / "returned"))
    specs = runs(axes_from([f"kp=1,{sweep_faults.BAD_KP},2,3"], None))
    got = []

    def on_done(row, learned):
        if not got:
            time.sleep(0.5)  # the pool breaks meanwhile (the killer waits for the first return)
        got.append(row)

    run_local(specs, on_done, 2, sweep_faults.quick_or_dies_after_another)
    assert sorted(r["kp"] for r in got) == [1.0, 2.0, 3.0, sweep_faults.BAD_KP]  # each run once
    assert all((r["status"] == "crashed") == (r["kp"] == sweep_faults.BAD_KP) for r in got)
    assert all(r["kp_seen"] == r["kp"] for r in got if r["status"] == "ok")


def start(out: Path, *argv: str) -> subprocess.Popen:
    """``cmp-lab sweep`` in a process group of its own (its workers with it), stderr to a file."""
    err = open(out.parent / f"{out.name}.stderr", "w")  # noqa: SIM115
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "sweep", "--out", str(out), *argv],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=err,
        start_new_session=True,
    )


def group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


FOUR = ["--param", "kp=60,80,100,120", "--param", "iterations=4", "--param", "n_targets=2", "--workers", "1"]


def test_a_sweep_killed_half_way_resumes_with_only_the_missing_runs(tmp_path):
    """SIGKILL (sweep and workers) after two rows: results.csv is whole, and the same command runs
    only the runs that have no row; the first rows stay as they were."""
    out = tmp_path / "out"
    proc = start(out, *FOUR)
    try:
        poll(lambda: len(read_journal(out / JOURNAL)) >= 2, timeout=300, every=0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    before = rows(out)
    assert 2 <= len(before) < 4, "the kill came too late to test a resume"
    if (out / TABLE).exists():  # whole, and a subset of the journal
        assert {r["run_id"] for r in table(out)} <= set(before)
    lines = (out / JOURNAL).read_bytes().splitlines()
    assert run_sweep(out, *FOUR) == 0
    after = read_journal(out / JOURNAL)
    ids = [r["run_id"] for r in after]
    assert len(ids) == len(set(ids)) == 4  # every run once: none of the first ran again
    assert (out / JOURNAL).read_bytes().splitlines()[: len(lines)] == lines
    assert {k: v for k, v in rows(out).items() if k in before} == before
    assert [r["status"] for r in table(out)] == ["ok"] * 4
    assert [r["kp"] for r in table(out)] == ["60.0", "80.0", "100.0", "120.0"]  # the sweep's order


def test_ctrl_c_leaves_a_consistent_results_file_and_no_worker(tmp_path):
    """SIGINT to the sweep's group, as a terminal's Ctrl-C: exit 130, results.csv holds exactly the
    journal's rows, no temporary file, no worker left; the same command then runs the rest."""
    out = tmp_path / "out"
    proc = start(out, *FOUR)
    try:
        poll(lambda: len(read_journal(out / JOURNAL)) >= 1, timeout=300, every=0.02)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 130
        poll(lambda: group_gone(proc.pid), timeout=30)
    finally:
        if proc.poll() is None or not group_gone(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    done = rows(out)
    assert 1 <= len(done) < 4
    assert {r["run_id"] for r in table(out)} == set(done)
    assert not list(out.glob(".*.tmp"))
    assert "interrupted" in (tmp_path / "out.stderr").read_text()
    assert run_sweep(out, *FOUR) == 0 and len(table(out)) == 4


def test_the_database_hook_gets_every_runs_learned_cmps(tmp_path, monkeypatch):
    """--database FILE: the registered opener's sink gets one LearnedCMPs per run, and is closed."""

    class Sink:
        def __init__(self, path):
            self.path, self.got, self.closed = path, [], False

        def add(self, learned):
            self.got.append(learned)

        def close(self):
            self.closed = True

    sinks = []
    monkeypatch.setattr(hook, "_opener", lambda path: sinks.append(Sink(path)) or sinks[-1])  # any sink
    db = tmp_path / "cmps.db"
    assert run_sweep(tmp_path / "out", *TINY, "--workers", "2", "--database", str(db)) == 0
    (sink,) = sinks
    assert sink.path == db and sink.closed and len(sink.got) == 2
    assert {learned.params["kp"] for learned in sink.got} == {60.0, 100.0}
    for learned in sink.got:
        assert learned.tp_weights.shape == (2, 50, 3) and learned.targets.shape == (2, 2)
        assert learned.iterations == 4 and np.all(learned.rms_error < 0.01)
        c = learned.primitive(1)
        assert np.array_equal(c.tp.w, learned.tp_weights[1])
        reach = c.dmp.rollout(0.01, 200).y  # its DMP reaches target 1 and returns
        assert np.min(np.linalg.norm(reach - learned.targets[1], axis=1)) < 0.02


def test_database_stores_every_target_of_every_run_in_the_cmp_database(tmp_path):
    """--database FILE with the lab's CMP database: one row per target and run, its task with the
    planar link mass as the mass scale, its CMP loading back with the learned TP weights."""
    from app.engine.cmp_io import build_cmp
    from app.store.cmp_database import CMPDatabase

    db = tmp_path / "cmps.sqlite"
    argv = ["--param", "link_mass=1,2", "--param", "iterations=4", "--param", "n_targets=2", "--database", str(db)]
    assert run_sweep(tmp_path / "out", *argv, "--workers", "2") == 0
    with CMPDatabase(db) as d:
        got = d.rows()
    assert len(got) == 4
    assert sorted(r.task.mass_scale for r in got) == [1.0, 1.0, 2.0, 2.0]
    targets = sorted(r.task.target for r in got)
    assert np.allclose(targets, [(0.0, 1.5)] * 2 + [(2.0, 1.5)] * 2) and all(r.iterations == 4 for r in got)
    for row in rows(tmp_path / "out").values():  # each run's worst target is the one metrics.json names
        worst = max(r.final_rms_error_m for r in got if r.task.mass_scale == row["link_mass"])
        assert worst == row["converged_worst_rms_error_m"]
    loaded = build_cmp(got[0].cmp)
    assert loaded.tp_w.shape == (50, 3) and np.any(loaded.tp_w != 0)


def test_a_row_is_the_metrics_of_cmp_lab_reproduce_with_its_arguments(tmp_path, serial):
    """Each row's figures are the metrics.json that `cmp-lab reproduce --no-figures` writes with
    the run's arguments (on reproduce's own two workers), number for number."""
    import json

    from app.cli import main
    from app.sweep.experiment import flatten

    for spec in runs(axes_from(TINY[1::2], None)):
        out = tmp_path / spec.run_id
        assert main(["reproduce", "--no-figures", "--out", str(out), *spec.argv]) == 0
        want = deterministic(flatten(json.loads((out / "metrics.json").read_text())))
        got = serial[spec.run_id]
        assert {k: got[k] for k in want} == want


def test_rows_of_other_code_are_run_again_and_said_so(tmp_path, capsys):
    """A resume after an upgrade: a row whose code fingerprint is not this installation's is not
    done; the sweep runs it again, says how many, and its new row carries today's fingerprint."""
    from app.sweep.version import code_version

    def stub(spec, with_cmps):
        return {"law": "stub", "iterations": [], "seconds": 0.0, "kp": spec.params["kp"]}, None

    argv = ["--param", "kp=60,100", "--workers", "1"]
    assert run_sweep(tmp_path, *argv, experiment=stub) == 0
    first = read_journal(tmp_path / JOURNAL)
    assert [r["code"] for r in first] == [code_version()] * 2
    lines = (tmp_path / JOURNAL).read_text().splitlines()
    old = {**first[0], "code": "0ld0ld0ld0ld", "kp_seen": "old"}
    (tmp_path / JOURNAL).write_text("\n".join([json.dumps(old), lines[1]]) + "\n")
    capsys.readouterr()
    assert run_sweep(tmp_path, *argv, experiment=stub) == 0
    assert "(1 more by other code, run again); running 1" in capsys.readouterr().err
    latest = {r["run_id"]: r for r in read_journal(tmp_path / JOURNAL)}
    assert all(r["code"] == code_version() for r in latest.values()) and len(latest) == 2
    assert [r["code"] for r in table(tmp_path)] == [code_version()] * 2
