"""Saved work: the CMP library through REST and the viewer (the lab's state file: test_state_file.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import fast, lab_client, poll

from app.engine import commands as c
from app.engine.changes import WallChange
from app.engine.engine import Engine
from app.main import create_app


@pytest.fixture
def lib_client(tmp_path):
    with lab_client(create_app(fast(library=tmp_path / "lib"))) as client:
        yield client


def tp_w(client, target: int = 0) -> list:
    return client.get("/api/cmp", params={"target": target}).json()["tp"]["w"]


def test_library_save_list_read_load_delete_through_rest(lib_client, tmp_path):
    """Save the learned CMP by name, list it, read it, zero the TPs, load it back (same weights), delete it."""
    client = lib_client
    listed = client.get("/api/library").json()
    assert listed["folder"] == str(tmp_path / "lib") and listed["entries"] == []
    assert listed["database"].endswith(".sqlite")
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


def test_a_corrupt_library_file_is_reported_and_the_lab_starts(tmp_path, capsys):
    """A JSON library file that is not JSON, or of another format version: the lab starts, says on
    stderr that the folder was not imported and why, and imports it at a later start once it is readable."""
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "broken.json").write_text("{oops")
    settings = fast(library=folder)
    with lab_client(create_app(settings)) as client:
        assert client.get("/api/library").json()["entries"] == []
    err = capsys.readouterr().err
    assert "not imported" in err and "not valid JSON" in err
    (folder / "broken.json").unlink()
    (folder / "future.json").write_text(json.dumps({"format": "cmp-lab/cmp", "format_version": 9, "cmp": {}}))
    with lab_client(create_app(settings)) as client:
        assert client.get("/api/library").json()["entries"] == []
    assert "format version 9" in capsys.readouterr().err


def test_viewer_library_panel_saves_loads_deletes_and_refuses_bad_names(tmp_path):
    """The viewer's Library folder: a bad name is refused with a visible message; save/load/delete work."""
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
        assert run(panel.do_delete("mine")) and viewer.database.library() == []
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


def test_the_json_library_of_an_older_lab_is_imported_once(tmp_path, capsys):
    """A JSON library folder moves into the CMP database at the first start (said on stderr): its CMP
    is listed and loads; deleted in the lab, it stays deleted at the next start; the files stay."""
    from app.store.library import Library

    folder = tmp_path / "lib"
    with lab_client(create_app(fast())) as client:
        client.post("/api/learning/step")
        Library(folder).save("old-reach", client.get("/api/cmp").json())
    settings = fast(library=folder)
    with lab_client(create_app(settings)) as client:
        assert [e["name"] for e in client.get("/api/library").json()["entries"]] == ["old-reach"]
        assert client.post("/api/library/old-reach/load", json={"target": 1}).status_code == 200
        rows = client.get("/api/database").json()["rows"]
        assert [(r["name"], r["iterations"]) for r in rows] == [("old-reach", None)]
        assert client.delete("/api/library/old-reach").status_code == 200
    assert "imported 1 CMPs of the library" in capsys.readouterr().err
    with lab_client(create_app(settings)) as client:
        assert client.get("/api/library").json()["entries"] == []
    assert "imported" not in capsys.readouterr().err
    assert [e.name for e in Library(folder).list()] == ["old-reach"]
