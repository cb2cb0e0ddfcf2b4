"""The lab's state file (an SQLite database) across restarts, its append-only saves, and the JSON
files of older labs (versions 1 and 2), imported or refused and kept aside."""

from __future__ import annotations

import copy
import json
import re
import sqlite3

import numpy as np
import pytest
from support import FAST, SCRIPT, fast, lab_client, poll

from app.engine import commands as c
from app.engine import progress, serialize
from app.engine.changes import GainsChange
from app.engine.engine import Engine
from app.main import create_app
from app.store import lab_state, state_db
from app.store.keeper import StateKeeper


def tp_w(client, target: int = 0) -> list:
    return client.get("/api/cmp", params={"target": target}).json()["tp"]["w"]


def saved(path) -> tuple[dict, progress.Progress, int] | None:
    """What the file holds, read by sqlite itself (another connection)."""
    con = sqlite3.connect(path)
    try:
        return state_db.read(con)
    finally:
        con.close()


def test_state_survives_a_restart(tmp_path):
    """Config (the Generalise switch too), targets, learned CMPs, iteration and history (a diverged
    iteration's marks included) are there after a restart; learning goes on at the next iteration,
    and the time series of an iteration from before the restart is a 404 that says why."""
    path = tmp_path / "state.sqlite"
    settings = fast(state_file=path, library=tmp_path / "lib")
    targets = [[1.8, 1.2], [0.5, 2.0], [1.2, 0.8]]
    with lab_client(create_app(settings)) as client:
        client.put("/api/targets", json={"targets": targets, "active_target": 2})
        client.patch("/api/config", json={"gains": {"kp": 1e7, "kd": 0.0}})  # iteration 1 diverges
        client.post("/api/learning/step")
        client.patch(
            "/api/config",
            json={"gains": {"kp": 130.0, "kd": 20.0, "alpha_t": 15.0}, "wall": {"enabled": True}, "generalise": True},
        )
        for _ in range(3):
            client.post("/api/learning/step")
        before = client.get("/api/state").json()
        history = client.get("/api/history").json()["iterations"]
        weights = [tp_w(client, j) for j in range(3)]
    assert before["iteration"] == 4 and history[0]["diverged"] and not history[-1]["diverged"]
    assert len(history[0]["targets"]) == 1 and history[0]["targets"][0]["diverged"]  # stopped at target 0
    with lab_client(create_app(settings)) as client:
        after = client.get("/api/state").json()
        assert before["generalise"] is True
        for key in ("gains", "robot", "wall", "pace", "speed", "active_target", "preset", "iteration", "generalise"):
            assert after[key] == before[key], key
        assert after["last_rms_error_m"] == before["last_rms_error_m"] and after["status"] == "paused"
        assert np.allclose(after["targets"], targets, atol=0.01)
        assert [tp_w(client, j) for j in range(3)] == weights  # learned torques, bit for bit
        assert client.get("/api/history").json()["iterations"] == history
        r = client.get("/api/iterations/3")
        assert r.status_code == 404 and "restarted" in r.json()["message"] and "history" in r.json()["message"]
        client.post("/api/learning/step")  # and learning goes on from them, at iteration 5
        assert client.get("/api/state").json()["iteration"] == 5
        new = client.get("/api/history").json()["iterations"]
        assert new[:4] == history and new[4]["iteration"] == 5
        assert client.get("/api/iterations/5").status_code == 200


def test_a_restarted_lab_learns_on_exactly_as_an_uninterrupted_one(tmp_path):
    """Kept in the file for 4 iterations and restored into a new engine, the lab's 5th iteration
    (errors, adapted gains, TP weights) is bit for bit that of the lab that was never stopped."""
    settings = fast(n_targets=3)
    path = tmp_path / "state.sqlite"
    original = Engine(settings)
    original.start()
    try:
        keeper = StateKeeper(original, path)
        keeper.start()
        for _ in range(4):
            original.call(c.Step())
        keeper.stop()
        resumed = Engine(settings)
        resumed.start()
        try:
            assert StateKeeper(resumed, path).load()
            assert resumed.snapshot().iteration == 4
            assert resumed.snapshot().history == original.snapshot().history
            for e in (original, resumed):
                assert e.call(c.Step()) == 5
            assert resumed.snapshot().history == original.snapshot().history
            gains = [e.call(c.ExportState())[1].learning for e in (original, resumed)]
            assert [s.gain for s in gains[0]] == [s.gain for s in gains[1]] and gains[0][0].gain != 1.0
            for j in range(3):
                assert resumed.call(c.ExportCMP(j))["tp"] == original.call(c.ExportCMP(j))["tp"]
        finally:
            resumed.stop()
    finally:
        original.stop()


def test_each_save_appends_the_new_iterations_and_drops_details_that_left_the_window(tmp_path):
    """sqlite's own triggers count what the saves do to the two history tables: every iteration's
    summary and details are inserted once, nothing is updated, and the only deletes are of the
    details of the iterations that left the 3-iteration details window, once each."""
    path = tmp_path / "state.sqlite"
    engine = Engine(fast(history_details=3))
    engine.start()
    keeper = StateKeeper(engine, path)
    try:
        keeper.start()
        engine.call(c.Step())
        con = keeper._writer.con  # the writer's own connection: temp triggers live on it
        con.execute("CREATE TEMP TABLE seen (tab TEXT, op TEXT, iteration INTEGER)")
        for table in ("history", "history_targets"):
            for op, row in (("insert", "NEW"), ("update", "NEW"), ("delete", "OLD")):
                con.execute(
                    f"CREATE TEMP TRIGGER {table}_{op}s AFTER {op.upper()} ON main.{table} "
                    f"BEGIN INSERT INTO seen VALUES ('{table}', '{op}', {row}.iteration); END"
                )
        engine.call(c.Start())
        poll(lambda: engine.snapshot().iteration >= 9, 60)
        engine.call(c.Pause())
        n = engine.snapshot().iteration
        ops = con.execute("SELECT tab, op, iteration FROM seen ORDER BY rowid").fetchall()
    finally:
        keeper.stop()
        engine.stop()

    def done(table: str, op: str) -> list[int]:
        return [i for t, o, i in ops if (t, o) == (table, op)]

    assert done("history", "insert") == done("history_targets", "insert") == list(range(2, n + 1))
    assert done("history_targets", "delete") == list(range(1, n - 2))
    assert not done("history", "update") + done("history_targets", "update") + done("history", "delete")
    con = sqlite3.connect(path)
    assert [i for (i,) in con.execute("SELECT iteration FROM history")] == list(range(1, n + 1))
    details = [i for (i,) in con.execute("SELECT iteration FROM history_targets")]
    assert details == list(range(n - 2, n + 1))  # the file mirrors what the lab keeps


def test_a_reset_empties_the_saved_history_in_the_same_save(tmp_path):
    """After a reset the file's history is the new run's: empty, then iteration 1 again."""
    path = tmp_path / "state.sqlite"
    with lab_client(create_app(fast(state_file=path))) as client:
        for _ in range(3):
            client.post("/api/learning/step")
        assert saved(path)[1].iteration == 3
        client.post("/api/learning/reset", json={"scope": "tp"})
        assert saved(path)[1].iteration == 0 and len(saved(path)[1].history) == 0
        client.post("/api/learning/step")
        assert [h.iteration for h in saved(path)[1].history] == [1]


def test_every_change_is_saved_at_once(tmp_path):
    """A config change is in the file when its reply arrives, no interval, no shutdown."""
    path = tmp_path / "state.sqlite"
    with lab_client(create_app(fast(state_file=path))) as client:
        client.patch("/api/config", json={"gains": {"kp": 140.0}})
        assert saved(path)[0]["gains"]["kp"] == 140.0
        health = client.get("/api/health").json()["state_file"]
        assert health["saves"] >= 2 and health["last_error"] is None and health["last_save_ms"] >= 0


def test_an_unreadable_state_file_is_moved_aside_and_the_lab_starts(tmp_path, capsys):
    """A corrupt state file does not stop the lab: it is kept as .unreadable and reported."""
    path = tmp_path / "state.sqlite"
    path.write_text("{half a file")
    with lab_client(create_app(fast(state_file=path))) as client:
        assert client.get("/api/state").json()["status"] == "idle"
        client.post("/api/learning/step")
    assert (tmp_path / "state.sqlite.unreadable").read_text() == "{half a file"
    assert "not valid JSON" in capsys.readouterr().err
    assert saved(path)[1].iteration == 1  # the lab went on in a new database


def test_a_database_with_inconsistent_history_is_refused_and_kept_aside(tmp_path, capsys):
    """A history row missing from the file is refused with the reason; the file (and WAL) go aside."""
    path = tmp_path / "state.sqlite"
    with lab_client(create_app(fast(state_file=path))) as client:
        for _ in range(3):
            client.post("/api/learning/step")
    with sqlite3.connect(path) as con:
        con.execute("DELETE FROM history WHERE iteration = 2")
    with lab_client(create_app(fast(state_file=path))) as client:
        assert client.get("/api/state").json()["iteration"] == 0
    assert "not iterations 1 to 2" in capsys.readouterr().err
    assert (tmp_path / "state.sqlite.unreadable").exists()


def test_a_tampered_summary_in_the_database_is_refused_with_its_iteration(tmp_path, capsys):
    """An error < 0 in a summary row (outside the details window, so only the summary checks see
    it) is refused naming the entry; the lab starts afresh."""
    path = tmp_path / "state.sqlite"
    settings = fast(state_file=path, history_details=1)
    with lab_client(create_app(settings)) as client:
        for _ in range(3):
            client.post("/api/learning/step")
    with sqlite3.connect(path) as con:
        con.execute("UPDATE history SET max_error_m = -1 WHERE iteration = 2")
    with lab_client(create_app(settings)) as client:
        assert client.get("/api/state").json()["iteration"] == 0
    assert "history[1].max_error_m must be a finite error >= 0 m" in capsys.readouterr().err


# --- JSON state files of older labs ---------------------------------------------------------------
def v2_file(engine: Engine) -> dict:
    """The lab's state as a version-2 JSON file held it (no std or worst errors in the history)."""
    state, prog = lab_state.capture(engine)
    history = [serialize.history_entry(h) for h in prog.history]
    for h in history:
        del h["std_rms_error_m"], h["worst_rms_error_m"]
    head = {"format": lab_state.FORMAT, "format_version": 2, **state, "iteration": prog.iteration}
    return {**head, "learning": progress.learning_json(prog), "history": history}


@pytest.fixture(scope="module")
def saved_state():
    """A version-2 state after 3 iterations of 2 targets (the middle one diverged)."""
    engine = Engine(FAST)
    engine.start()
    try:
        engine.call(c.Step())
        engine.call(c.Configure(gains=GainsChange(kp=1e7, kd=0.0)))
        engine.call(c.Step())
        engine.call(c.Configure(gains=GainsChange(kp=100.0, kd=20.0)))
        engine.call(c.Step())
        state = json.loads(json.dumps(v2_file(engine)))  # NaN as the JSON files wrote it
    finally:
        engine.stop()
    assert [h["diverged"] for h in state["history"]] == [False, True, False]
    return state


@pytest.mark.parametrize("version", [1, 2])
def test_a_json_state_file_is_imported_into_a_new_database_and_kept_aside(tmp_path, saved_state, version, capsys):
    """--state-file naming a version-1 or -2 JSON file: the lab restores it (v1: config and CMPs at
    iteration 0; v2: with its history and learning), moves it to PATH.imported-vN and saves on in
    a new SQLite database at PATH."""
    state = copy.deepcopy(saved_state)
    if version == 1:
        state = {k: v for k, v in state.items() if k not in ("iteration", "history", "learning")}
        state["format_version"] = 1
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))
    with lab_client(create_app(fast(state_file=path))) as client:
        s = client.get("/api/state").json()
        assert s["gains"]["kp"] == 100.0 and s["iteration"] == (3 if version == 2 else 0)
        assert tp_w(client, 1) == state["cmps"][1]["tp"]["w"]
        h = client.get("/api/history").json()["iterations"]
        if version == 2:
            assert [{k: e[k] for k in old} for e, old in zip(h, state["history"])] == state["history"]
        client.post("/api/learning/step")
    assert json.loads((tmp_path / f"state.json.imported-v{version}").read_text()) == state
    assert "imported" in capsys.readouterr().err
    assert saved(path)[1].iteration == (4 if version == 2 else 1)


def _set(path: str, value):
    """A change of the saved state: set the item at a dotted path (list indices as numbers)."""

    def change(state: dict) -> None:
        *parents, last = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = state
        for k in parents:
            node = node[k]
        node[last] = value

    return change


def _extra_entry(state: dict) -> None:
    state["history"].append({**state["history"][-1], "iteration": 4})


def _extra_result(state: dict) -> None:
    state["history"][0]["targets"].append(state["history"][0]["targets"][0])


TAMPERED = {
    "NaN error": (_set("history.0.targets.1.rms_error_m", float("nan")), "history[0].targets[1].rms_error_m"),
    "negative error": (_set("history.2.max_error_m", -1.0), "history[2].max_error_m"),
    "null error of a good run": (_set("history.0.targets.0.max_error_m", None), "history[0].targets[0].max_error_m"),
    "negative iteration": (_set("iteration", -1), "iteration must be an integer"),
    "iteration as text": (_set("iteration", "3"), "iteration must be an integer"),
    "iteration beyond the history": (_set("iteration", 4), "3 entries for 4 iterations"),
    "too many entries": (_extra_entry, "4 entries for 3 iterations"),
    "entries out of order": (_set("history.1.iteration", 3), "history[1] is iteration 3"),
    "a result too many": (_extra_result, "results of 3 targets, the lab has 2"),
    "a result missing": (lambda s: s["history"][2]["targets"].pop(), "results of 1 targets, the lab has 2"),
    "divergence mark unexplained": (_set("history.2.diverged", True), "history[2].diverged"),
    "learning states missing": (lambda s: s["learning"].pop(), "1 learning states for 2 targets"),
    "gain not finite": (_set("learning.0.gain", None), "learning gain must be finite"),
    "errors not finite": (_set("learning.1.last_error.0.0", float("inf")), "last_error must be a finite"),
    "lead out of range": (_set("learning.0.lead", 2.0), "lead must be finite and in [0, 1] s"),
    "a history that is not a list": (_set("history", {"0": 1}), "must be lists"),
    "a switch that is not one": (_set("generalise", "yes"), "generalise must be true or false"),
}


@pytest.mark.parametrize("change, message", TAMPERED.values(), ids=TAMPERED.keys())
def test_a_tampered_json_state_file_is_refused_and_the_lab_is_unchanged(saved_state, tmp_path, change, message):
    """A file whose progress is inconsistent or not finite is a StateFileError naming the fault, and
    a lab that has learned on its own keeps its state, history and weights."""
    state = copy.deepcopy(saved_state)
    change(state)
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))  # NaN and inf as the literals a tampered file could hold
    engine = Engine(fast(n_targets=3))
    engine.start()
    try:
        engine.call(c.Configure(gains=GainsChange(kp=110.0)))
        engine.call(c.Step())
        before = engine.bodies()
        weights = [engine.call(c.ExportCMP(j))["tp"] for j in range(3)]
        with pytest.raises(lab_state.StateFileError, match=re.escape(message)):
            lab_state.restore(engine, lab_state.read_json(path))
        after = engine.bodies()
        assert json.loads(after.state) | {"version": 0} == json.loads(before.state) | {"version": 0}
        assert after.history() == before.history()
        assert [engine.call(c.ExportCMP(j))["tp"] for j in range(3)] == weights
    finally:
        engine.stop()


def test_a_refused_json_state_file_is_kept_aside_and_the_lab_starts_afresh(saved_state, tmp_path, capsys):
    """Through --state-file, a tampered JSON file is moved to .unreadable with the reason printed."""
    state = copy.deepcopy(saved_state)
    TAMPERED["too many entries"][0](state)
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))
    with lab_client(create_app(fast(state_file=path))) as client:
        assert client.get("/api/state").json()["iteration"] == 0
    assert "4 entries for 3 iterations" in capsys.readouterr().err
    assert json.loads((tmp_path / "state.json.unreadable").read_text()) == state
    assert saved(path) is not None  # a new database took its place


def test_a_diverged_runs_non_finite_error_is_kept_as_null(saved_state, tmp_path):
    """null (a non-finite error, as GET /api/history writes it) is allowed where a target diverged,
    and comes back as null in the restored history, and from the database after a restart."""
    state = copy.deepcopy(saved_state)
    entry = state["history"][1]
    entry["mean_rms_error_m"] = entry["max_error_m"] = None
    entry["targets"][0]["rms_error_m"] = entry["targets"][0]["max_error_m"] = None
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))
    for _ in range(2):  # imported, then read back from the database
        with lab_client(create_app(fast(state_file=path))) as client:
            h = client.get("/api/history").json()["iterations"]
            assert h[1]["mean_rms_error_m"] is None and h[1]["targets"][0]["rms_error_m"] is None
            assert h[1]["diverged"] and client.get("/api/state").json()["iteration"] == 3


def test_progress_only_the_lab_can_refuse_puts_the_preset_back(saved_state):
    """Errors of another length than the period pass the file's checks but not the lab's: a
    StateFileError, and the lab is the fresh preset again, not half restored."""
    state = copy.deepcopy(saved_state)
    state["learning"][0]["last_error"] = state["learning"][0]["last_error"][:50]
    engine = Engine(FAST)
    engine.start()
    try:
        fresh = engine.bodies()
        with pytest.raises(lab_state.StateFileError, match=r"last_error must have shape \(200, 3\)"):
            lab_state.restore(engine, state)
        after = json.loads(engine.bodies().state)
        assert after | {"version": 0} == json.loads(fresh.state) | {"version": 0}
        assert len(engine.snapshot().history) == 0 and engine.call(c.ExportCMP(0))["tp"]["w"] == [[0.0] * 3] * 50
    finally:
        engine.stop()


@pytest.mark.slow
def test_a_lab_killed_with_sigkill_loses_at_most_the_iteration_under_way(tmp_path):
    """A real cmp-lab process with --state-file is SIGKILLed while learning in fast pace; a new one
    starts from the file: every iteration the killed lab had reported complete is there (with its
    history, gains, targets and TP weights as the file holds them), and a step learns the next."""
    import os
    import signal
    import subprocess
    import sys

    import httpx

    from app.background import free_port

    state = tmp_path / "state.sqlite"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "XDG_DATA_HOME": str(tmp_path / "data")}

    def launch(port: int) -> subprocess.Popen:
        args = ["--no-viewer", "--port", str(port), "--pace", "fast", "--state-file", str(state)]
        return subprocess.Popen([sys.executable, "-m", "app.cli", *args], cwd=root, env=env, stdout=subprocess.DEVNULL)

    def ready(url: str) -> None:
        def healthy() -> bool:
            try:
                return httpx.get(url + "/api/health", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        poll(healthy, 60, 0.1, explain=lambda: "the lab did not start")

    port = free_port()
    proc = launch(port)
    try:
        url = f"http://127.0.0.1:{port}"
        ready(url)
        httpx.patch(url + "/api/config", json={"gains": {"kp": 125.0}}, timeout=30).raise_for_status()
        httpx.put(url + "/api/targets", json={"targets": [[1.8, 1.2], [0.6, 2.0]]}, timeout=30).raise_for_status()
        httpx.post(url + "/api/learning/start", timeout=30, headers=SCRIPT).raise_for_status()
        reported = poll(lambda: (n := httpx.get(url + "/api/state", timeout=30).json()["iteration"]) >= 5 and n, 60)
    finally:
        proc.send_signal(signal.SIGKILL)  # right after the lab said `reported` iterations were complete
        proc.wait(30)
    kept, prog, _ = saved(state)
    n = prog.iteration
    assert n >= reported  # nothing the lab reported complete is lost
    port = free_port()
    proc = launch(port)
    try:
        url = f"http://127.0.0.1:{port}"
        ready(url)
        s = httpx.get(url + "/api/state", timeout=30).json()
        assert s["gains"]["kp"] == 125.0 and np.allclose(s["targets"], [[1.8, 1.2], [0.6, 2.0]], atol=0.01)
        w = httpx.get(url + "/api/cmp", params={"target": 0}, timeout=30).json()["tp"]["w"]
        assert w == kept["cmps"][0]["tp"]["w"] and np.abs(w).max() > 0
        assert s["iteration"] == n and s["status"] == "paused"
        history = httpx.get(url + "/api/history", timeout=30).json()["iterations"]
        assert [h["iteration"] for h in history] == list(range(1, n + 1))
        httpx.post(url + "/api/learning/step", timeout=60, headers=SCRIPT).raise_for_status()
        assert httpx.get(url + "/api/state", timeout=30).json()["iteration"] == n + 1
        after = httpx.get(url + "/api/history", timeout=30).json()["iterations"]
        assert after[:n] == history and after[n]["iteration"] == n + 1
    finally:
        proc.terminate()
        proc.wait(30)


def test_the_command_line_still_takes_the_old_save_interval_and_sets_the_details_window(tmp_path):
    """--state-interval of older labs is accepted (saves follow every iteration now); --history-details
    reaches the settings."""
    import argparse

    from app import server

    parser = argparse.ArgumentParser()
    server.add_arguments(parser)
    args = parser.parse_args(
        ["--state-file", str(tmp_path / "s.db"), "--state-interval", "5", "--history-details", "50"]
    )
    s = server.settings_of(args)
    assert s.state_file == tmp_path / "s.db" and s.history_details == 50
