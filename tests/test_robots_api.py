"""The lab on any robot through REST: listing, switching and back, 3-D targets and walls, the 422s."""

from __future__ import annotations

import numpy as np
import pytest
from support import poll_state

from cmp.robots import available

needs_robots = pytest.mark.skipif(not available("panda"), reason="example-robot-data is not installed")


def _switch(client, **robot) -> dict:
    r = client.patch("/api/config", json={"robot": robot})
    assert r.status_code == 200, r.text
    return r.json()


def test_robots_lists_the_shipped_robots(client):
    """GET /api/robots names planar3, panda and ur5 with their joints, task dimension and availability."""
    r = client.get("/api/robots")
    assert r.status_code == 200
    robots = {x["name"]: x for x in r.json()}
    assert set(robots) == {"planar3", "panda", "ur5"}
    assert (robots["planar3"]["joints"], robots["planar3"]["task_dim"], robots["planar3"]["available"]) == (3, 2, True)
    assert (robots["panda"]["joints"], robots["panda"]["task_dim"]) == (7, 3)
    assert (robots["ur5"]["joints"], robots["ur5"]["task_dim"]) == (6, 3)
    assert robots["panda"]["available"] == available("panda") and robots["panda"]["title"]


def test_state_starts_on_the_planar_arm(client):
    """The state's robot says planar3, 3 joints, task dimension 2; targets and the wall have 2 numbers."""
    s = client.get("/api/state").json()
    robot = s["robot"]
    assert (robot["model"], robot["joints"], robot["task_dim"]) == ("planar3", 3, 2)
    assert len(robot["joint_names"]) == 3
    assert all(len(t) == 2 for t in s["targets"]) and len(s["wall"]["point"]) == 2


@needs_robots
def test_switching_to_the_panda_and_back(client):
    """PATCH robot.model panda loads its preset (3-D targets on its circle, gravity compensated,
    learning stopped, history reset); planar3 brings the paper's arm back with its targets."""
    planar = client.get("/api/state").json()
    assert client.post("/api/learning/start").status_code == 200
    poll_state(client, lambda s: s["iteration"] >= 1)
    s = _switch(client, model="panda")
    robot = s["robot"]
    assert (robot["model"], robot["joints"], robot["task_dim"]) == ("panda", 7, 3)
    assert robot["gravity"] and robot["gravity_compensation"] and robot["ee_frame"] == "panda_hand_tcp"
    assert robot["joint_names"][0] == "panda_joint1" and len(robot["joint_names"]) == 7
    assert s["status"] == "idle" and s["iteration"] == 0 and "robot panda" in s["notice"]
    assert all(len(t) == 3 for t in s["targets"]) and len(s["y0"]) == 3
    assert len(s["wall"]["point"]) == 3 and len(s["wall"]["normal"]) == 3
    radii = [np.linalg.norm(np.subtract(t, s["y0"])) for t in s["targets"]]
    assert radii == pytest.approx([0.2] * len(radii))  # the Panda's circle (cmp.robots.ROBOTS)
    back = _switch(client, model="planar3")
    assert (back["robot"]["model"], back["robot"]["task_dim"]) == ("planar3", 2)
    assert back["targets"] == planar["targets"] and back["y0"] == planar["y0"]


@needs_robots
def test_a_switch_applies_the_rest_of_the_patch_to_the_new_robot(client):
    """model with gravity_compensation false and a payload: the Panda loads, then hangs uncompensated with it."""
    s = _switch(client, model="panda", gravity_compensation=False, payload_kg=1.5)
    assert s["robot"]["model"] == "panda" and s["robot"]["gravity_compensation"] is False
    assert s["robot"]["payload_kg"] == 1.5


@needs_robots
def test_targets_are_three_numbers_on_the_panda(client):
    """PUT /api/targets takes [x, y, z] on the Panda; [x, y] is a 422 that says 3 numbers are needed."""
    s = _switch(client, model="panda")
    y0 = np.array(s["y0"])
    new = [(y0 + [0.0, 0.15, 0.0]).tolist(), (y0 + [0.0, 0.0, -0.15]).tolist()]
    r = client.put("/api/targets", json={"targets": new, "active_target": 1})
    assert r.status_code == 200, r.text
    assert np.allclose(r.json()["targets"], new) and r.json()["active_target"] == 1
    r = client.put("/api/targets", json={"targets": [[0.5, 0.1]]})
    assert r.status_code == 422
    assert "3 finite numbers [x, y, z]" in r.json()["message"] and "panda" in r.json()["message"]
    assert np.allclose(client.get("/api/state").json()["targets"], new)  # unchanged


def test_targets_are_two_numbers_on_the_planar_arm(client):
    """[x, y, z] on the planar arm is a 422 that says 2 numbers, the targets unchanged."""
    before = client.get("/api/state").json()["targets"]
    r = client.put("/api/targets", json={"targets": [[1.5, 1.5, 0.0]]})
    assert r.status_code == 422 and "2 finite numbers [x, y]" in r.json()["message"]
    assert client.get("/api/state").json()["targets"] == before


@needs_robots
def test_a_target_beyond_a_joint_limit_is_refused_naming_the_joint(client):
    """A Panda target whose joint path leaves a joint's range is a 422 naming that joint; the lab is unchanged."""
    before = _switch(client, model="panda")
    y0 = np.array(before["y0"])
    r = client.put("/api/targets", json={"targets": [(y0 + [-0.45, 0.0, -0.4]).tolist()]})
    assert r.status_code == 422, r.text
    assert "panda_joint" in r.json()["message"] and "range" in r.json()["message"]
    assert client.get("/api/state").json()["targets"] == before["targets"]


@needs_robots
def test_the_wall_takes_three_numbers_on_the_panda(client):
    """A 3-D wall point and normal are accepted on the Panda; a 2-D point is a 422 that says so."""
    s = _switch(client, model="panda")
    y0 = s["y0"]
    r = client.patch("/api/config", json={"wall": {"point": [y0[0], y0[1] - 0.08, y0[2]], "normal": [0, 1, 0]}})
    assert r.status_code == 200, r.text
    assert r.json()["wall"]["normal"] == [0.0, 1.0, 0.0]
    r = client.patch("/api/config", json={"wall": {"point": [0.4, 0.1]}})
    assert (
        r.status_code == 422 and "the wall point" in r.json()["message"] and "3 finite numbers" in r.json()["message"]
    )


@pytest.mark.parametrize(
    ("robot", "says"),
    [
        ({"model": "kuka"}, "unknown robot 'kuka'"),
        ({"model": "/nonexistent/arm.urdf", "ee_frame": "tool0"}, "does not exist"),
        ({"model": "/nonexistent/arm.urdf"}, "needs its end-effector frame"),
    ],
)
def test_a_robot_that_does_not_load_is_a_422_and_the_lab_unchanged(client, robot, says):
    """Unknown names, missing URDFs and a URDF without its frame: 422 with the library's line, nothing changed."""
    before = client.get("/api/state").json()
    r = client.patch("/api/config", json={"robot": robot})
    assert r.status_code == 422 and says in r.json()["message"]
    after = client.get("/api/state").json()
    assert after["robot"] == before["robot"] and after["targets"] == before["targets"]


def test_a_urdf_that_does_not_parse_is_a_422(client, tmp_path):
    """A .urdf file that is not a URDF: 422 that says it does not parse."""
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot")
    r = client.patch("/api/config", json={"robot": {"model": str(bad), "ee_frame": "tool0"}})
    assert r.status_code == 422 and "does not parse" in r.json()["message"]
    assert client.get("/api/state").json()["robot"]["model"] == "planar3"


@needs_robots
def test_an_ee_frame_not_in_the_model_is_a_422(client):
    """The Panda with an end-effector frame it lacks: 422 naming the frame, still the planar arm."""
    r = client.patch("/api/config", json={"robot": {"model": "panda", "ee_frame": "no_such_frame"}})
    assert r.status_code == 422 and "'no_such_frame' is not in the model" in r.json()["message"]
    assert client.get("/api/state").json()["robot"]["model"] == "planar3"


@needs_robots
def test_the_panda_learns_through_the_engine(client):
    """Four iterations on the Panda through REST: the mean RMS error falls below a fifth of the first."""
    _switch(client, model="panda")
    for _ in range(4):
        assert client.post("/api/learning/step").status_code == 200
    h = client.get("/api/history").json()["iterations"]
    errs = [e["mean_rms_error_m"] for e in h]
    assert len(errs) == 4 and not any(e["diverged"] for e in h)
    assert errs[-1] < errs[0] / 5
    it = client.get("/api/iterations/4").json()
    ex = it["targets"][0]
    assert np.shape(ex["y"])[1] == 3 and np.shape(ex["q"])[1] == 7


@needs_robots
def test_a_demonstration_in_3d_teaches_the_panda(client):
    """A closed 3-D path on the Panda is learned as the active target's DMP; [x, y] points are a 422."""
    s = _switch(client, model="panda")
    y0 = np.array(s["y0"])
    t = np.linspace(0.0, 2 * np.pi, 200)
    path = y0 + 0.1 * np.stack([0 * t, np.sin(t), 1 - np.cos(t)], axis=1)
    r = client.post("/api/demonstrations", json={"dt": 0.02, "positions": path.tolist()})
    assert r.status_code == 200, r.text
    assert len(r.json()["target"]) == 3 and r.json()["fit_error_m"] < 0.005
    assert r.json()["target"][2] == pytest.approx(y0[2] + 0.2, abs=0.01)  # the farthest point: the top
    r = client.post("/api/demonstrations", json={"dt": 0.02, "positions": path[:, :2].tolist()})
    assert r.status_code == 422 and "[x, y, z]" in r.json()["message"]


@needs_robots
def test_reset_and_presets_keep_the_robot(client):
    """A full reset and a preset load stay on the Panda: the preset's targets on its circle."""
    _switch(client, model="panda", payload_kg=1.0)
    assert client.post("/api/learning/reset", json={"scope": "all"}).status_code == 200
    s = client.get("/api/state").json()
    assert s["robot"]["model"] == "panda" and s["robot"]["payload_kg"] == 0.0  # the robot's own conditions again
    s = client.post("/api/presets", json={"name": "four-targets"}).json()
    assert s["robot"]["model"] == "panda" and len(s["targets"]) == 4 and all(len(t) == 3 for t in s["targets"])


def test_the_contact_mass_of_any_robot_matches_the_planar_closed_form():
    """At the paper's start the planar arm's general contact mass (all joints free) is within 15 %
    below the closed form of its last link alone, which it generalises to 3-D robots."""
    from app.engine.setup import Setup
    from app.engine.workspace import contact_mass, robot_contact_mass

    s = Setup("paper", 2)
    m = robot_contact_mass(s.arm, s.q0(0))
    assert 0.85 * contact_mass(s.arm.params) < m <= contact_mass(s.arm.params)


@needs_robots
def test_a_users_urdf_with_its_frame_loads_and_learns(client):
    """The UR5's URDF given as a path with ee_frame tool0: 6 joints, targets 10 cm around the hand
    at the zero posture in the y-z plane, and two iterations lower the error."""
    from cmp.robots import example_robot_data

    share = example_robot_data()
    urdf = share / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    s = _switch(client, model=str(urdf), ee_frame="tool0", package_dir=str(share))
    assert (s["robot"]["model"], s["robot"]["joints"], s["robot"]["task_dim"]) == (str(urdf), 6, 3)
    offsets = np.subtract(s["targets"], s["y0"])
    assert np.allclose(np.linalg.norm(offsets, axis=1), 0.1) and np.allclose(offsets[:, 0], 0.0)
    for _ in range(2):
        client.post("/api/learning/step")
    errs = [e["mean_rms_error_m"] for e in client.get("/api/history").json()["iterations"]]
    assert errs[1] < errs[0]
