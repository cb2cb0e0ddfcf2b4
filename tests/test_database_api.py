"""The CMP database through REST: add-learned then list, predict a CMP (POST /api/generalise), its
refusals, targets with generalise, the Generalise switch in the state, and the CLI's bad file."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from support import fast, lab_client, private_database

from app.cli import main
from app.engine import commands as c
from app.engine.engine import Engine
from app.main import create_app
from app.store.lab_database import LabDatabase

ITERATIONS = 12  # [-], learned before the database is filled (the paper's targets are at 0.5 mm by then)
Y0 = np.array([1.0, 1.5])


def on_circle(deg: float, radius: float = 1.0) -> list[float]:
    """A target of the paper's task: on the circle around y0, at an angle [deg] (targets 0-7 at 0, 45, ...)."""
    a = math.radians(deg)
    return [float(Y0[0] + radius * math.cos(a)), float(Y0[1] + radius * math.sin(a))]


MID = on_circle(22.5)  # between the paper's targets 0 and 1: inside what the database knows
FAR = [1.0, 1.6]  # 0.1 m from the start, 0.9 m from every stored target: too far to generalise


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A database of the paper's 8 targets learned for 12 iterations (a file each test copies)."""
    path = tmp_path_factory.mktemp("filled") / "cmps.sqlite"
    db = LabDatabase(path)
    engine = Engine(fast(n_targets=8), predictor=db)
    engine.start()
    try:
        for _ in range(ITERATIONS):
            engine.call(c.Step())
        rows, skipped = db.add_learned(engine.call(c.ExportLearned()))
        assert len(rows) == 8 and skipped == []
    finally:
        engine.stop()
        db.close()
    return path


@pytest.fixture
def client(filled):
    """A lab of the paper's 8 targets on a copy of the filled database."""
    copy = private_database()
    shutil.copy(filled, copy)
    with lab_client(create_app(fast(n_targets=8, database=copy))) as client:
        yield client


def test_add_learned_stores_every_target_then_lists_them_by_robot_and_region(tmp_path):
    """After learning, add-learned returns one row per target with its task and learning record;
    GET /api/database lists them, by robot, inside a box and around a center."""
    with lab_client(create_app(fast(n_targets=4, database=tmp_path / "db.sqlite"))) as client:
        r = client.post("/api/database/add-learned")
        assert r.status_code == 409 and "nothing learned to store yet" in r.json()["message"]
        for _ in range(3):
            client.post("/api/learning/step")
        r = client.post("/api/database/add-learned")
        assert r.status_code == 200
        out = r.json()
        targets = client.get("/api/state").json()["targets"]
        assert out["iteration"] == 3 and out["skipped"] == []
        assert [row["target"] for row in out["added"]] == targets
        row = out["added"][0]
        assert row["robot"] == "planar3" and row["start"] == [1.0, 1.5] and row["period_s"] == pytest.approx(2.0)
        assert row["iterations"] == 3 and 0 < row["final_rms_error_m"] < 0.1 and row["name"] is None
        assert row["gravity"] is False and row["gains"]["kp"] == 100.0
        listed = client.get("/api/database").json()
        assert listed["count"] == 4 and [x["id"] for x in listed["rows"]] == [x["id"] for x in out["added"]]
        assert client.get("/api/database", params={"robot": "panda"}).json()["rows"] == []
        box = client.get("/api/database", params={"box": "1.5,1.0,2.5,2.0"}).json()["rows"]
        assert [x["target"] for x in box] == [targets[0]]  # (2, 1.5) only
        near = client.get("/api/database", params={"center": "1,2.5", "radius": "0.1"}).json()["rows"]
        assert [x["target"] for x in near] == [[1.0, 2.5]]
        for params in ({"box": "1,2,3"}, {"box": "a,b,c,d"}, {"center": "1,2"}, {"box": "nan,0,1,1"}):
            r = client.get("/api/database", params=params)
            assert r.status_code == 422, params
        exported = client.get(f"/api/database/rows/{row['id']}").json()
        assert exported["format"] == "cmp-lab/cmp" and exported["cmp"]["dmp"]["y0"] == [1.0, 1.5]
        assert client.delete(f"/api/database/rows/{row['id']}").json() == {"deleted": row["id"]}
        assert client.get(f"/api/database/rows/{row['id']}").status_code == 404
        assert client.get("/api/database").json()["count"] == 3


def test_a_moved_target_that_has_not_learned_is_left_out(tmp_path):
    """A target moved after learning has not learned on its new path: add-learned skips it, saying so."""
    with lab_client(create_app(fast(n_targets=4, database=tmp_path / "db.sqlite"))) as client:
        client.post("/api/learning/step")
        targets = client.get("/api/state").json()["targets"]
        targets[2] = MID
        assert client.put("/api/targets", json={"targets": targets}).status_code == 200
        out = client.post("/api/database/add-learned").json()
        assert [row["target"] for row in out["added"]] == [t for i, t in enumerate(targets) if i != 2]
        assert out["skipped"] == [{"target": 2, "reason": "not learned on its present path yet"}]


def test_generalise_returns_a_cmp_of_the_lab_s_schema_with_its_uncertainty(client):
    """POST /api/generalise between two stored targets: a CMP that PUT /api/cmp loads, reaching the
    target, with a finite, positive TP std, the GP, the nearest row and the rows it used; the model
    is fitted once (refit) and reused by the next request; the lab itself is unchanged."""
    before = client.get("/api/state").json()
    r = client.post("/api/generalise", json={"target": MID})
    assert r.status_code == 200, r.text
    out = r.json()
    u = out["uncertainty"]
    assert u["method"] == "gp+model" and u["rows"] == 8 and u["nearest_row"] in (1, 2) and u["refit"] is True
    assert 0 < u["distance"] < 1 and 0 < u["tp_w_std_mean_Nm"] and np.isfinite(u["tp_w_std"]).all()
    assert np.shape(u["tp_w_std"]) == np.shape(out["cmp"]["tp"]["w"]) == (50, 3)
    assert out["cmp"]["target"] is None and out["cmp"]["dmp"]["y0"] == [1.0, 1.5]
    assert client.post("/api/generalise", json={"target": MID}).json()["uncertainty"]["refit"] is False
    assert client.get("/api/state").json()["targets"] == before["targets"]
    assert client.put("/api/cmp", json={**out["cmp"], "target": 3}).status_code == 200
    reached = client.get("/api/state").json()["targets"][3]
    assert np.linalg.norm(np.subtract(reached, MID)) < 0.01  # the predicted DMP's farthest point is the target


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ({"target": FAR}, "too far outside the database"),
        ({"target": [1.9, 1.9, 0.0]}, "a target of planar3 has 2 numbers, got 3"),
        ({"target": MID, "payload_kg": 2.0}, "every stored sample has the same value"),
        ({"target": [1.9]}, "at least 2"),
    ],
)
def test_generalise_refuses_what_it_cannot_predict_with_the_library_s_message(client, body, says):
    """Far outside the stored targets, a wrong length, a payload the database never saw: 422 saying why."""
    r = client.post("/api/generalise", json=body)
    assert r.status_code == 422 and says in r.json()["message"], r.text


def test_generalise_refuses_nan_and_a_database_with_too_few_rows(tmp_path):
    """A NaN target is a 422; so is a database with no rows, or fewer than 3, of the lab's task."""
    with lab_client(create_app(fast(n_targets=2, database=tmp_path / "db.sqlite"))) as client:
        json_type = {"content-type": "application/json"}
        r = client.post("/api/generalise", content=b'{"target": [NaN, 1.5]}', headers=json_type)
        assert r.status_code == 422 and "finite" in r.json()["message"]
        r = client.post("/api/generalise", json={"target": MID})
        assert r.status_code == 422 and "holds no CMP of this task" in r.json()["message"]
        client.post("/api/learning/step")
        assert client.post("/api/database/add-learned").status_code == 200
        r = client.post("/api/generalise", json={"target": MID})
        assert r.status_code == 422 and "at least 3 stored CMPs" in r.json()["message"]


def test_put_targets_with_generalise_gives_new_targets_their_predicted_cmps(client):
    """PUT /api/targets with generalise: the new target's TP is the prediction's, the others keep
    theirs (zero here), the state says where each came from; one target too far: 422, nothing changed."""
    targets = client.get("/api/state").json()["targets"]
    predicted = client.post("/api/generalise", json={"target": MID}).json()["cmp"]["tp"]["w"]
    new = [*targets[:7], MID]
    r = client.put("/api/targets", json={"targets": new, "generalise": True})
    assert r.status_code == 200
    state = r.json()
    assert state["generalised"][:7] == [None] * 7 and state["generalised"][7]["method"] == "gp+model"
    assert state["generalised"][7]["rows"] == 8 and "generalise: targets [7]" in state["notice"]
    assert client.get("/api/cmp", params={"target": 7}).json()["tp"]["w"] == predicted
    assert np.abs(client.get("/api/cmp", params={"target": 0}).json()["tp"]["w"]).max() == 0.0
    r = client.put("/api/targets", json={"targets": [*new[:7], FAR], "generalise": True})
    assert r.status_code == 422 and "target 7" in r.json()["message"] and "too far" in r.json()["message"]
    assert client.get("/api/state").json()["targets"] == new
    assert client.get("/api/cmp", params={"target": 7}).json()["tp"]["w"] == predicted


def test_the_generalise_switch_is_in_the_state_and_drives_put_targets(client):
    """PATCH /api/config generalise: the state says it, and PUT /api/targets without the flag then
    generalises too; switched off, a new target starts from a kept TP (no prediction)."""
    assert client.get("/api/state").json()["generalise"] is False
    r = client.patch("/api/config", json={"generalise": True})
    assert r.status_code == 200 and r.json()["generalise"] is True
    targets = client.get("/api/state").json()["targets"]
    state = client.put("/api/targets", json={"targets": [MID, *targets[1:]]}).json()
    assert state["generalised"][0] is not None
    assert client.patch("/api/config", json={"generalise": False}).json()["generalise"] is False
    state = client.put("/api/targets", json={"targets": [on_circle(-22.5), *targets[1:]]}).json()
    assert state["generalised"][0] is None
    assert client.patch("/api/config", json={"generalise": "yes"}).status_code == 422


def test_a_database_file_that_is_not_sqlite_is_one_line_and_exit_code_2(tmp_path, capfd):
    """cmp-lab --database on a file that is not SQLite: exit code 2, one line naming it, the file untouched."""
    bad = tmp_path / "notes.sqlite"
    bad.write_bytes(b"not a database at all, but my notes" * 10)
    assert main(["--database", str(bad), "--no-viewer", "--port", "1"]) == 2
    out, err = capfd.readouterr()
    assert err.startswith("cmp-lab: --database: ") and "not a database" in err and err.count("\n") == 1
    assert bad.read_bytes() == b"not a database at all, but my notes" * 10
