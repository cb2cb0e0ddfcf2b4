"""Saved work: the CMP library through REST and the viewer, and the lab's state across a restart."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest
from support import FAST, SCRIPT, fast, lab_client, poll

from app.engine import commands as c
from app.engine import progress
from app.engine.changes import GainsChange, WallChange
from app.engine.engine import Engine
from app.main import create_app
from app.settings import Settings
from app.store import lab_state


@pytest.fixture
def lib_client(tmp_path):
    with lab_client(create_app(fast(library=tmp_path / "lib"))) as client:
        yield client


def tp_w(client, target: int = 0) -> list:
    return client.get("/api/cmp", params={"target": target}).json()["tp"]["w"]


def test_library_save_list_read_load_delete_through_rest(lib_client, tmp_path):
    """Save the learned CMP by name, list it, read it, zero the TPs, load it back (same weights), delete it."""
    client = lib_client
    assert client.get("/api/library").json() == {"folder": str(tmp_path / "lib"), "entries": []}
    for _ in range(2):
        client.post("/api/learning/step")
    learned = tp_w(client)
    r = client.put("/api/library/reach-1")
    assert r.status_code == 200 and r.json()["name"] == "reach-1" and r.json()["size_bytes"] > 0
    assert client.put("/api/library/other", json={"target": 1}).status_code == 200
    assert [e["name"] for e in client.get("/api/library").json()["entries"]] == ["other", "reach-1"]
    saved = client.get("/api/library/reach-1").json()
    assert saved["tp"]["w"] == learned and saved["format_version"] == 1
    client.post("/api/learning/reset", json={"scope": "tp"})
    assert np.abs(tp_w(client)).max() == 0.0
    r = client.post("/api/library/reach-1/load", json={"target": 0})
    assert r.status_code == 200 and tp_w(client) == learned
    assert client.delete("/api/library/reach-1").json() == {"deleted": "reach-1"}
    assert client.get("/api/library/reach-1").status_code == 404
    assert client.delete("/api/library/reach-1").status_code == 404
    assert client.post("/api/library/reach-1/load").status_code == 404


@pytest.mark.parametrize("name", [".hidden", "a..b", "-x", "x" * 65, "a b", "%2E%2E", "..", "..%2Fescape"])
def test_library_names_that_could_escape_the_folder_are_refused(lib_client, tmp_path, name):
    """Traversal, hidden, too long or odd names: 4xx, and nothing is written outside the library."""
    before = sorted(p.name for p in tmp_path.iterdir())
    r = lib_client.put(f"/api/library/{name}")
    assert r.status_code in (404, 405, 422), (name, r.status_code)
    if r.status_code == 422:
        assert any(w in r.json()["message"] for w in ("pattern", "at most 64", "letters, digits"))
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert not (tmp_path / "lib").exists() or list((tmp_path / "lib").iterdir()) == []


def test_a_corrupt_library_file_is_a_clear_422(lib_client, tmp_path):
    """A saved file that is not JSON, or of another format version, is refused with the reason."""
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "broken.json").write_text("{oops")
    (folder / "future.json").write_text(json.dumps({"format": "cmp-lab/cmp", "format_version": 9, "cmp": {}}))
    r = lib_client.post("/api/library/broken/load")
    assert r.status_code == 422 and "not valid JSON" in r.json()["message"]
    r = lib_client.post("/api/library/future/load")
    assert r.status_code == 422 and "format version 9" in r.json()["message"]


def test_viewer_library_panel_saves_loads_deletes_and_refuses_bad_names(tmp_path):
    """The viewer's Library folder: a bad name is refused with a visible message; save/load/delete work."""
    from app.store.library import Library
    from app.viewer.viewer import Viewer

    settings = fast(viewer=True, library=tmp_path / "lib")
    engine = Engine(settings)
    engine.start()
    viewer = Viewer(engine, settings)
    try:
        notes: list[tuple[str, str]] = []
        viewer.actions.notify = lambda t, b: notes.append((t, b))
        panel, run = viewer.library, viewer.loop.run  # the buttons' actions, run on viser's loop
        assert not run(panel.do_save("../escape")) and "refused" in panel.status.content and notes
        assert not run(panel.do_load(panel.saved.value))  # nothing saved yet: refused, visibly
        engine.call(c.Step())
        learned = engine.call(c.ExportCMP(0))["tp"]["w"]
        assert run(panel.do_save("mine")) and panel.saved.value == "mine" and "Saved" in panel.status.content
        engine.call(c.Reset("tp"))
        assert run(panel.do_load("mine")) and engine.call(c.ExportCMP(0))["tp"]["w"] == learned
        assert run(panel.do_delete("mine")) and Library(tmp_path / "lib").list() == []
    finally:
        viewer.stop()
        engine.stop()


def test_viewer_refuses_a_wall_through_the_base_with_a_notification():
    """A GUI change the lab refuses (a wall through the base, or 1e9 m away) pops up 'Not applied' with the reason."""
    from app.viewer.viewer import Viewer

    engine = Engine(fast(viewer=True))
    engine.start()
    viewer = Viewer(engine, fast(viewer=True))
    try:
        notes: list[tuple[str, str]] = []
        viewer.actions.notify = lambda t, b: notes.append((t, b))
        before = engine.snapshot().wall
        viewer.actions.send(c.Configure(wall=WallChange(point=(0.5, 0.0), normal=(1.0, 0.0))))
        poll(lambda: notes, 10)
        assert notes[0][0] == "Not applied" and "base" in notes[0][1]
        viewer.actions.send(c.Configure(wall=WallChange(point=(1e9, 1.0))))
        poll(lambda: len(notes) >= 2, 10)
        assert len(notes) == 2 and "within ±10" in notes[1][1]
        assert engine.snapshot().wall == before
    finally:
        viewer.stop()
        engine.stop()


# --- the lab's state across a restart ------------------------------------------------------------
def test_state_survives_a_restart(tmp_path):
    """Config, targets, learned CMPs, iteration and history (a diverged iteration's marks included)
    saved at shutdown are there after a restart; learning goes on at the next iteration, and the
    time series of an iteration from before the restart is a 404 that says why."""
    path = tmp_path / "state.json"
    settings = fast(state_file=path, state_interval=0.2, library=tmp_path / "lib")
    targets = [[1.8, 1.2], [0.5, 2.0], [1.2, 0.8]]
    with lab_client(create_app(settings)) as client:
        client.put("/api/targets", json={"targets": targets, "active_target": 2})
        client.patch("/api/config", json={"gains": {"kp": 1e7, "kd": 0.0}})  # iteration 1 diverges
        client.post("/api/learning/step")
        client.patch(
            "/api/config", json={"gains": {"kp": 130.0, "kd": 20.0, "alpha_t": 15.0}, "wall": {"enabled": True}}
        )
        for _ in range(3):
            client.post("/api/learning/step")
        before = client.get("/api/state").json()
        history = client.get("/api/history").json()["iterations"]
        weights = [tp_w(client, j) for j in range(3)]
    assert before["iteration"] == 4 and history[0]["diverged"] and not history[-1]["diverged"]
    assert len(history[0]["targets"]) == 1 and history[0]["targets"][0]["diverged"]  # stopped at target 0
    assert path.exists()
    with lab_client(create_app(settings)) as client:
        after = client.get("/api/state").json()
        for key in ("gains", "robot", "wall", "pace", "speed", "active_target", "preset", "iteration"):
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


def test_the_saved_history_is_the_engines_own_json_or_the_same_bytes_made_afresh():
    """history_json reuses the bytes the engine made for GET /api/history; for a history those
    bytes do not hold (a reset raced the save) it encodes the entries itself, identically."""
    engine = Engine(FAST)
    engine.start()
    try:
        for _ in range(3):
            engine.call(c.Step())
        history, published = engine.snapshot().history, engine.bodies()
        engine.call(c.Reset("tp"))
        saved = progress.history_json(history, published)
        assert saved == b"[" + b",".join(published.iterations) + b"]"
        assert json.loads(saved) == json.loads(published.history())["iterations"]
        assert progress.history_json(history, engine.bodies()) == saved  # engine.bodies() no longer holds them
        assert progress.history_json((), engine.bodies()) == b"[]"
    finally:
        engine.stop()


def restarted(engine_settings: Settings, state: dict) -> Engine:
    """A fresh engine with ``state`` restored into it (the caller stops it)."""
    engine = Engine(engine_settings)
    engine.start()
    lab_state.restore(engine, state)
    return engine


def test_a_restarted_lab_learns_on_exactly_as_an_uninterrupted_one(tmp_path):
    """Saved after 4 iterations and restored into a new engine, the lab's 5th iteration (errors,
    adapted gains, TP weights) is bit for bit that of the lab that was never stopped."""
    settings = fast(n_targets=3)
    path = tmp_path / "state.json"
    original = Engine(settings)
    original.start()
    try:
        for _ in range(4):
            original.call(c.Step())
        lab_state.save(original, path)
        resumed = restarted(settings, lab_state.read(path))
        try:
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


def test_a_version_1_state_file_still_loads_without_history(tmp_path):
    """A version-1 file (config and CMPs, no progress) restores its gains, targets and weights at iteration 0."""
    settings = FAST
    source = Engine(settings)
    source.start()
    try:
        source.call(c.Configure(gains=GainsChange(kp=120.0)))
        for _ in range(2):
            source.call(c.Step())
        state, _ = lab_state.capture(source)
        weights = [source.call(c.ExportCMP(j))["tp"]["w"] for j in range(2)]
    finally:
        source.stop()
    v1 = {k: v for k, v in state.items() if k not in ("iteration", "history", "learning")}
    path = tmp_path / "v1.json"
    path.write_text(json.dumps({**v1, "format_version": 1}))
    engine = restarted(settings, lab_state.read(path))
    try:
        s = engine.snapshot()
        assert s.gains.kp == 120.0 and s.iteration == 0 and s.history == () and s.status == "idle"
        assert [engine.call(c.ExportCMP(j))["tp"]["w"] for j in range(2)] == weights
        assert engine.call(c.Step()) == 1
    finally:
        engine.stop()


@pytest.fixture(scope="module")
def saved_state():
    """A version-2 state after 3 iterations of 2 targets (the middle one diverged), as read from its file."""
    engine = Engine(FAST)
    engine.start()
    try:
        engine.call(c.Step())
        engine.call(c.Configure(gains=GainsChange(kp=1e7, kd=0.0)))
        engine.call(c.Step())
        engine.call(c.Configure(gains=GainsChange(kp=100.0, kd=20.0)))
        engine.call(c.Step())
        state = json.loads(lab_state.encode(*lab_state.capture(engine)))
    finally:
        engine.stop()
    assert [h["diverged"] for h in state["history"]] == [False, True, False]
    return state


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
}


@pytest.mark.parametrize("change, message", TAMPERED.values(), ids=TAMPERED.keys())
def test_a_tampered_state_file_is_refused_and_the_lab_is_unchanged(saved_state, tmp_path, change, message):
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
            lab_state.restore(engine, lab_state.read(path))
        after = engine.bodies()
        assert json.loads(after.state) | {"version": 0} == json.loads(before.state) | {"version": 0}
        assert after.history() == before.history()
        assert [engine.call(c.ExportCMP(j))["tp"] for j in range(3)] == weights
    finally:
        engine.stop()


def test_a_diverged_runs_non_finite_error_is_kept_as_null(saved_state):
    """null (a non-finite error, as GET /api/history writes it) is allowed where a target diverged,
    and comes back as null in the restored history."""
    state = copy.deepcopy(saved_state)
    entry = state["history"][1]
    entry["mean_rms_error_m"] = entry["max_error_m"] = None
    entry["targets"][0]["rms_error_m"] = entry["targets"][0]["max_error_m"] = None
    engine = restarted(FAST, state)
    try:
        assert json.loads(engine.bodies().history())["iterations"] == state["history"]
        assert engine.snapshot().iteration == 3 and engine.call(c.Step()) == 4
    finally:
        engine.stop()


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
        assert engine.snapshot().history == () and engine.call(c.ExportCMP(0))["tp"]["w"] == [[0.0] * 3] * 50
    finally:
        engine.stop()


def test_state_is_saved_periodically_while_running(tmp_path):
    """With a short interval the state file appears and follows a change without a shutdown."""
    path = tmp_path / "state.json"
    with lab_client(create_app(fast(state_file=path, state_interval=0.1))) as client:
        client.patch("/api/config", json={"gains": {"kp": 140.0}})
        poll(lambda: path.exists() and json.loads(path.read_text())["gains"]["kp"] == 140.0, 20)


def test_an_unreadable_state_file_is_moved_aside_and_the_lab_starts(tmp_path, capsys):
    """A corrupt state file does not stop the lab: it is kept as .unreadable and reported."""
    path = tmp_path / "state.json"
    path.write_text("{half a file")
    with lab_client(create_app(fast(state_file=path))) as client:
        assert client.get("/api/state").json()["status"] == "idle"
    assert (tmp_path / "state.json.unreadable").read_text() == "{half a file"
    assert "not valid JSON" in capsys.readouterr().err


@pytest.mark.slow
def test_a_lab_killed_with_sigkill_restarts_from_its_last_saved_state(tmp_path):
    """A real cmp-lab process with --state-file is SIGKILLed while learning; a new one starts from the
    last periodic save: same gains and targets, TP weights, iteration and history from a completed
    save, and a step learns iteration N + 1."""
    import os
    import signal
    import subprocess
    import sys

    import httpx

    from app.background import free_port

    state = tmp_path / "state.json"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "XDG_DATA_HOME": str(tmp_path / "data")}

    def launch(port: int) -> subprocess.Popen:
        args = ["--no-viewer", "--port", str(port), "--pace", "fast", "--state-file", str(state)]
        return subprocess.Popen(
            [sys.executable, "-m", "app.cli", *args, "--state-interval", "0.3"],
            cwd=root,
            env=env,
            stdout=subprocess.DEVNULL,
        )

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

        def learned_and_saved() -> bool:  # a save holds the gains, learned weights and a few iterations
            saved = json.loads(state.read_text()) if state.exists() else None
            return saved is not None and saved["gains"]["kp"] == 125.0 and saved["iteration"] >= 3

        poll(learned_and_saved, 60, 0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    saved = json.loads(state.read_text())  # whatever the kill interrupted, the file is one whole save
    port = free_port()
    proc = launch(port)
    try:
        url = f"http://127.0.0.1:{port}"
        ready(url)
        s = httpx.get(url + "/api/state", timeout=30).json()
        assert s["gains"]["kp"] == 125.0 and np.allclose(s["targets"], [[1.8, 1.2], [0.6, 2.0]], atol=0.01)
        w = httpx.get(url + "/api/cmp", params={"target": 0}, timeout=30).json()["tp"]["w"]
        assert w == saved["cmps"][0]["tp"]["w"] and np.abs(w).max() > 0
        n = saved["iteration"]
        assert n >= 3 and s["iteration"] == n and s["status"] == "paused"
        history = httpx.get(url + "/api/history", timeout=30).json()["iterations"]
        assert history == saved["history"] and [h["iteration"] for h in history] == list(range(1, n + 1))
        # Learning goes on at n + 1.
        httpx.post(url + "/api/learning/step", timeout=60, headers=SCRIPT).raise_for_status()
        assert httpx.get(url + "/api/state", timeout=30).json()["iteration"] == n + 1
        history = httpx.get(url + "/api/history", timeout=30).json()["iterations"]
        assert history[:n] == saved["history"] and history[n]["iteration"] == n + 1
    finally:
        proc.terminate()
        proc.wait(30)
