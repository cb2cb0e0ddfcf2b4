"""Saved work: the CMP library through REST and the viewer, and the lab's state across a restart."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app import commands as c
from app.api import create_app
from app.engine import Engine
from app.settings import Settings

FAST = dict(viewer=False, realtime=False, n_targets=2, pace="fast")


@pytest.fixture
def lib_client(tmp_path):
    with TestClient(create_app(Settings(**FAST, library=tmp_path / "lib"))) as client:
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
    from app.library import Library
    from app.viewer import Viewer

    settings = Settings(**{**FAST, "viewer": True}, viewer_port=0, library=tmp_path / "lib")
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
    from app.viewer import Viewer

    engine = Engine(Settings(**{**FAST, "viewer": True}, viewer_port=0))
    engine.start()
    viewer = Viewer(engine, Settings(**{**FAST, "viewer": True}, viewer_port=0))
    try:
        notes: list[tuple[str, str]] = []
        viewer.actions.notify = lambda t, b: notes.append((t, b))
        before = engine.snapshot().wall
        viewer.actions.send(c.Configure(wall=c.freeze({"point": (0.5, 0.0), "normal": (1.0, 0.0)})))
        deadline = time.monotonic() + 10
        while not notes and time.monotonic() < deadline:
            time.sleep(0.02)
        assert notes and notes[0][0] == "Not applied" and "base" in notes[0][1]
        viewer.actions.send(c.Configure(wall=c.freeze({"point": (1e9, 1.0)})))
        deadline = time.monotonic() + 10
        while len(notes) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(notes) == 2 and "within ±10" in notes[1][1]
        assert engine.snapshot().wall == before
    finally:
        viewer.stop()
        engine.stop()


# --- the lab's state across a restart ------------------------------------------------------------
def test_state_survives_a_restart(tmp_path):
    """Config, targets and learned CMPs saved at shutdown are there after a restart with the same file."""
    path = tmp_path / "state.json"
    settings = Settings(**FAST, state_file=path, state_interval=0.2, library=tmp_path / "lib")
    targets = [[1.8, 1.2], [0.5, 2.0], [1.2, 0.8]]
    with TestClient(create_app(settings)) as client:
        client.put("/api/targets", json={"targets": targets, "active_target": 2})
        client.patch("/api/config", json={"gains": {"kp": 130.0, "alpha_t": 15.0}, "wall": {"enabled": True}})
        for _ in range(3):
            client.post("/api/learning/step")
        before = client.get("/api/state").json()
        weights = [tp_w(client, j) for j in range(3)]
    assert path.exists()
    with TestClient(create_app(settings)) as client:
        after = client.get("/api/state").json()
        for key in ("gains", "robot", "wall", "pace", "speed", "active_target", "preset"):
            assert after[key] == before[key], key
        assert np.allclose(after["targets"], targets, atol=0.01)
        assert [tp_w(client, j) for j in range(3)] == weights  # learned torques, bit for bit
        client.post("/api/learning/step")  # and learning goes on from them
        assert client.get("/api/state").json()["iteration"] == 1


def test_state_is_saved_periodically_while_running(tmp_path):
    """With a short interval the state file appears and follows a change without a shutdown."""
    path = tmp_path / "state.json"
    with TestClient(create_app(Settings(**FAST, state_file=path, state_interval=0.1))) as client:
        client.patch("/api/config", json={"gains": {"kp": 140.0}})
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if path.exists() and json.loads(path.read_text())["gains"]["kp"] == 140.0:
                break
            time.sleep(0.05)
        assert json.loads(path.read_text())["gains"]["kp"] == 140.0


def test_an_unreadable_state_file_is_moved_aside_and_the_lab_starts(tmp_path, capsys):
    """A corrupt state file does not stop the lab: it is kept as .unreadable and reported."""
    path = tmp_path / "state.json"
    path.write_text("{half a file")
    with TestClient(create_app(Settings(**FAST, state_file=path))) as client:
        assert client.get("/api/state").json()["status"] == "idle"
    assert (tmp_path / "state.json.unreadable").read_text() == "{half a file"
    assert "not valid JSON" in capsys.readouterr().err


def test_a_lab_killed_with_sigkill_restarts_from_its_last_saved_state(tmp_path):
    """A real cmp-lab process with --state-file is SIGKILLed while learning; a new one starts from the
    last periodic save: same gains and targets, and TP weights from a completed save."""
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
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise AssertionError("the lab did not start")

    port = free_port()
    proc = launch(port)
    try:
        url = f"http://127.0.0.1:{port}"
        ready(url)
        httpx.patch(url + "/api/config", json={"gains": {"kp": 125.0}}, timeout=30).raise_for_status()
        httpx.put(url + "/api/targets", json={"targets": [[1.8, 1.2], [0.6, 2.0]]}, timeout=30).raise_for_status()
        httpx.post(url + "/api/learning/start", timeout=30).raise_for_status()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # until a save holds learned (non-zero) weights
            if state.exists():
                saved = json.loads(state.read_text())
                if saved["gains"]["kp"] == 125.0 and any(any(r) for r in saved["cmps"][0]["tp"]["w"]):
                    break
            time.sleep(0.1)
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
    finally:
        proc.terminate()
        proc.wait(30)
