"""The collision test through REST: it runs on a copy of the learned CMP with the arm's current
dynamics, says which iteration, target and conditions it used, warns when the CMP learned with
the wall present, and reports a failed baseline search as the baseline's, never as a 422 or 500."""

from __future__ import annotations

import pytest
from support import lab_client

from app.engine import wall_experiment
from app.main import create_app
from app.settings import Settings
from cmp.errors import ParameterError

FAST = Settings(viewer=False, realtime=False, n_targets=2, pace="fast")


@pytest.fixture
def client():
    with lab_client(create_app(FAST)) as c:
        yield c


def wall(client, **body) -> dict:
    r = client.post("/api/experiments/wall", json=body)
    assert r.status_code == 200, r.json()
    return r.json()


def test_it_says_which_iteration_target_and_conditions_it_used(client):
    """After 3 iterations, inertia x2 and target 1 active: the reply names iteration 3, target 1
    (0-based, as active_target), inertia x2 and the user's gains, and learning is untouched."""
    targets = client.get("/api/state").json()["targets"]
    targets[1] = [1.707, 2.207]  # up and right: a wall across this reach is met during it (the left
    # target's would cut the arm's links at their start, test_a_wall_through_the_arm_at_its_start_is_refused)
    client.put("/api/targets", json={"targets": targets, "active_target": 1})
    for _ in range(3):
        client.post("/api/learning/step")
    client.post("/api/robot/bump-inertia", params={"factor": 2.0})
    state = client.get("/api/state").json()
    r = wall(client)
    k = r["conditions"]
    assert r["target"] == k["target"] == state["active_target"] == 1
    assert k["iteration"] == state["iteration"] == 3 and k["goal"] == state["targets"][1]
    assert k["robot"] == state["robot"] and k["robot"]["inertia_scale"] == pytest.approx(2.0)
    assert k["gains"] == {name: state["gains"][name] for name in ("kp", "kd", "ki", "kn")}
    assert k["learned_with_wall_iterations"] == 0 and r["warnings"] == []
    assert r["high_gain"] is not None and r["baseline_error"] is None
    assert client.get("/api/state").json()["iteration"] == 3  # a copy: the lab learned nothing
    assert wall(client, target=0)["conditions"]["target"] == 0


def test_a_wall_through_the_arm_at_its_start_is_refused(client):
    """The wall across the reach to the left target is an infinite line through the arm's upper
    links at their start: not an unforeseen wall but one both controllers would push on from the
    first step. It is a 422 that says so, not an impulse ratio."""
    client.post("/api/learning/step")
    r = client.post("/api/experiments/wall", json={"target": 1})
    assert r.status_code == 422
    assert "cuts the arm at its start posture" in r.text


def test_the_arm_s_current_dynamics_change_the_result(client):
    """The same CMP against the same wall hits differently with a heavier arm: it runs on the
    arm as it is now, not as it was when it learned."""
    for _ in range(3):
        client.post("/api/learning/step")
    light = wall(client)["cmp"]["impulse_Ns"]
    client.patch("/api/config", json={"robot": {"mass_scale": 3.0}})
    heavy = wall(client)
    assert heavy["conditions"]["robot"]["mass_scale"] == 3.0 and heavy["cmp"]["impulse_Ns"] != light


def test_executions_that_touch_the_wall_are_not_learned_from(client):
    """Two iterations with the wall on, whose reach of target 0 hits it, one without: only the last
    is learned (the reply counts 0 learned with the wall, 1 on this path, and does not warn of a
    learned push); before any learning it says nothing is learned yet."""
    assert "nothing is learned yet" in wall(client)["warnings"][0]
    before = client.get("/api/cmp").json()["tp"]["w"]
    client.patch("/api/config", json={"wall": {"enabled": True}})
    client.post("/api/learning/step")
    client.post("/api/learning/step")
    assert client.get("/api/iterations/2").json()["targets"][0]["impulse_Ns"] > 0
    assert client.get("/api/cmp").json()["tp"]["w"] == before  # touched the wall: nothing learned
    client.patch("/api/config", json={"wall": {"enabled": False}})
    client.post("/api/learning/step")
    assert client.get("/api/cmp").json()["tp"]["w"] != before
    r = wall(client)
    assert r["conditions"]["learned_with_wall_iterations"] == 0
    assert r["conditions"]["learned_on_this_path_iterations"] == 1
    assert not any("learned with the wall present" in w for w in r["warnings"])


def test_a_failed_baseline_search_is_reported_as_the_baseline_s(client, monkeypatch):
    """When the library's baseline search raises (here: its trial gain out of bounds, as Kp = 1000
    once did), the reply is 200 with the CMP's runs, no high gain, and a message that says the
    gains are the baseline's, not the user's."""

    def failing(*args, **kwargs):
        raise ParameterError("gain kp must be finite and in [0, 1e7], got 19664225.3")

    monkeypatch.setattr(wall_experiment, "collision_test", failing)
    client.post("/api/learning/step")
    r = wall(client)
    assert r["high_gain"] is None and r["impulse_ratio"] is None and r["cmp"]["impulse_Ns"] > 0
    assert "no high-gain baseline" in r["baseline_error"] and "not yours" in r["baseline_error"]


def test_kp_1000_is_not_a_user_error(client):
    """Kp = 1000 (the case that surfaced the baseline's gain as a 422): a 200, with a baseline or
    with the baseline's own error, never the user's."""
    client.patch("/api/config", json={"gains": {"kp": 1000.0}})
    client.post("/api/learning/step")
    r = wall(client)
    assert r["conditions"]["gains"]["kp"] == 1000.0
    assert r["high_gain"] is not None or "not yours" in r["baseline_error"]


def test_it_warns_when_the_tp_has_not_learned_the_taught_path(client):
    """A demonstration after 2 iterations: the TP has learned another movement, and the reply
    says so until an iteration has run on the new path."""
    from benchmarks.taught_paths import TEACH_DT, hand_drawn_path

    client.post("/api/learning/step")
    client.post("/api/learning/step")
    path = hand_drawn_path(7, 4.0).tolist()  # to the right: its wall is met during the movement
    assert client.post("/api/demonstrations", json={"dt": TEACH_DT, "positions": path}).status_code == 200
    r = wall(client)
    assert r["conditions"]["learned_on_this_path_iterations"] == 0
    assert any("has not learned this path yet" in w for w in r["warnings"])
    client.post("/api/learning/step")
    r = wall(client)
    assert r["conditions"]["learned_on_this_path_iterations"] == 1 and r["warnings"] == []
