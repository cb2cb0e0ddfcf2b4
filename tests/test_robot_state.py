"""The robot in the state file and on the command line: a Panda lab survives a restart, an old
state (no robot) loads the planar arm, ``cmp-lab --robot`` starts on it or refuses in one line."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
from support import fast, lab_client

from app.cli import build_parser, main
from app.engine.engine import Engine
from app.main import create_app
from app.server import check_robot, settings_of
from cmp.robots import available

needs_robots = pytest.mark.skipif(not available("panda"), reason="example-robot-data is not installed")


def tp_w(client, target: int = 0) -> list:
    return client.get("/api/cmp", params={"target": target}).json()["tp"]["w"]


@needs_robots
def test_a_panda_lab_survives_a_restart(tmp_path):
    """Robot, 3-D targets, learned TPs and iteration of a Panda lab are there after a restart of a
    lab that starts on the planar arm; it learns on at the next iteration."""
    settings = fast(state_file=tmp_path / "state.sqlite", library=tmp_path / "lib")
    with lab_client(create_app(settings)) as client:
        s = client.patch("/api/config", json={"robot": {"model": "panda", "payload_kg": 0.5}}).json()
        y0 = np.array(s["y0"])
        targets = [(y0 + [0.0, 0.15, 0.0]).tolist(), (y0 + [0.0, 0.0, 0.15]).tolist()]
        assert client.put("/api/targets", json={"targets": targets, "active_target": 1}).status_code == 200
        for _ in range(2):
            client.post("/api/learning/step")
        before = client.get("/api/state").json()
        weights = [tp_w(client, j) for j in range(2)]
    assert before["iteration"] == 2 and before["robot"]["model"] == "panda"
    with lab_client(create_app(settings)) as client:
        after = client.get("/api/state").json()
        for key in ("robot", "gains", "wall", "active_target", "iteration", "y0"):
            assert after[key] == before[key], key
        assert np.allclose(after["targets"], targets, atol=0.01)
        assert [tp_w(client, j) for j in range(2)] == weights
        assert np.shape(weights[0])[1] == 7
        client.post("/api/learning/step")
        assert client.get("/api/state").json()["iteration"] == 3


@needs_robots
def test_an_old_state_without_a_robot_loads_the_planar_arm(tmp_path):
    """A state saved before the robots (robot: the three scales only) loads as the planar arm, even
    in a lab started on the Panda; its targets and iteration come back."""
    path = tmp_path / "state.sqlite"
    with lab_client(create_app(fast(state_file=path))) as client:
        client.post("/api/learning/step")
        before = client.get("/api/state").json()
    con = sqlite3.connect(path)
    try:
        body = json.loads(con.execute("SELECT body FROM config WHERE id = 0").fetchone()[0])
        body["robot"] = {k: body["robot"][k] for k in ("inertia_scale", "mass_scale", "gravity")}
        con.execute("UPDATE config SET body = ? WHERE id = 0", (json.dumps(body),))
        con.commit()
    finally:
        con.close()
    with lab_client(create_app(fast(state_file=path, robot="panda"))) as client:
        after = client.get("/api/state").json()
    assert (after["robot"]["model"], after["robot"]["task_dim"]) == ("planar3", 2)
    assert np.allclose(after["targets"], before["targets"], atol=0.01) and after["iteration"] == 1


@needs_robots
def test_the_command_line_starts_the_lab_on_the_panda():
    """``cmp-lab --robot panda``: the settings name it and the engine's first state is the Panda's."""
    settings = settings_of(build_parser().parse_args(["--robot", "panda", "--no-viewer"]))
    check_robot(settings)
    assert settings.robot == "panda"
    s = Engine(settings).snapshot()
    assert (s.robot.model, s.robot.joints, s.robot.task_dim) == ("panda", 7, 3)
    assert all(len(t) == 3 for t in s.targets) and s.drawing.urdf is not None


def test_the_command_line_takes_a_urdf_with_its_frame_and_package_dir():
    """--robot PATH.urdf --ee-frame NAME --package-dir DIR reach the settings as given."""
    args = build_parser().parse_args(["--robot", "/x/arm.urdf", "--ee-frame", "tool0", "--package-dir", "/x"])
    s = settings_of(args)
    assert (s.robot, s.ee_frame, s.package_dir) == ("/x/arm.urdf", "tool0", "/x")


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--robot", "kuka"], "unknown robot 'kuka'"),
        (["--robot", "/nonexistent/arm.urdf", "--ee-frame", "tool0"], "does not exist"),
        (["--robot", "/nonexistent/arm.urdf"], "needs its end-effector frame"),
        (["--robot", "BAD", "--ee-frame", "tool0"], "does not parse"),
    ],
)
def test_a_bad_robot_on_the_command_line_is_one_line_and_exit_code_2(argv, says, tmp_path, capfd):
    """Each bad robot: exit code 2 and one line on stderr naming the problem, before anything starts."""
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot")
    argv = [str(bad) if a == "BAD" else a for a in argv]
    assert main([*argv, "--no-viewer", "--port", "1"]) == 2
    out, err = capfd.readouterr()
    assert err.startswith("cmp-lab: ") and says in err and err.count("\n") == 1 and out == ""
