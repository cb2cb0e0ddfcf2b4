"""REST API through TestClient: every route, the 422 paths, and a learning run that converges."""

from __future__ import annotations

import numpy as np
import pytest
from support import poll_state


def test_health_is_ok(client):
    """GET /api/health answers {"status": "ok"}."""
    r = client.get("/api/health")
    assert r.status_code == 200 and r.json() == {"status": "ok"}


def test_state_has_the_documented_fields(client):
    """GET /api/state carries status, iteration, pace, targets, gains, robot, wall, errors."""
    r = client.get("/api/state")
    assert r.status_code == 200
    s = r.json()
    assert s["status"] == "idle" and s["iteration"] == 0 and s["pace"] == "fast"
    assert len(s["targets"]) == 2 and s["active_target"] == 0
    assert set(s["gains"]) >= {"kp", "kd", "ki", "kn", "alpha_t", "beta_t"}
    assert set(s["robot"]) == {
        "inertia_scale",
        "mass_scale",
        "gravity",
        "model",
        "ee_frame",
        "package_dir",
        "payload_kg",
        "gravity_compensation",
        "joints",
        "task_dim",
        "joint_names",
    }
    assert set(s["wall"]) >= {"enabled", "point", "normal", "stiffness"}
    assert s["last_rms_error_m"] is None and s["error"] is None


def test_learning_converges_through_rest(client):
    """Start, poll until 12 iterations, pause: the mean RMS error falls below 1 cm and 1/10 of the first."""
    assert client.post("/api/learning/start").status_code == 200
    poll_state(client, lambda s: s["iteration"] >= 12)
    r = client.post("/api/learning/pause")
    assert r.status_code == 200
    poll_state(client, lambda s: s["status"] == "paused")
    h = client.get("/api/history").json()["iterations"]
    errs = [e["mean_rms_error_m"] for e in h]
    assert errs[-1] < 0.01 and errs[-1] < errs[0] / 10
    summary = {"iteration", "mean_rms_error_m", "std_rms_error_m", "worst_rms_error_m", "max_error_m", "diverged"}
    assert set(h[0]) == summary | {"targets"}
    assert len(h[0]["targets"]) == 2 and not any(e["diverged"] for e in h)
    assert client.get("/api/state").json()["last_rms_error_m"] == pytest.approx(errs[-1])


def test_step_runs_one_iteration_and_history_since(client):
    """POST /api/learning/step waits for one iteration; /api/history?since=1 skips the first."""
    r = client.post("/api/learning/step")
    assert r.status_code == 200 and r.json() == {"status": "paused", "iteration": 1}
    client.post("/api/learning/step")
    assert [e["iteration"] for e in client.get("/api/history", params={"since": 1}).json()["iterations"]] == [2]


def test_iteration_time_series(client):
    """GET /api/iterations/1 returns t, y_d, y, q, tau, tau_f, force per target; unknown n is 404."""
    client.post("/api/learning/step")
    r = client.get("/api/iterations/1")
    assert r.status_code == 200
    tgt = r.json()["targets"]
    assert len(tgt) == 2
    K = len(tgt[0]["t"])
    assert np.shape(tgt[0]["y_d"]) == (K, 2) and np.shape(tgt[0]["q"]) == (K, 3)
    for key in ("y", "tau", "tau_f", "force"):
        assert len(tgt[0][key]) == K
    r = client.get("/api/iterations/7")
    assert r.status_code == 404 and "not stored" in r.json()["detail"]


def test_patch_config_changes_every_group(client):
    """PATCH /api/config with gains, robot, wall, pace and speed updates the state."""
    r = client.patch(
        "/api/config",
        json={
            "gains": {"kp": 120.0, "alpha_t": 15.0},
            "robot": {"inertia_scale": 2.0, "gravity": True},
            "wall": {"enabled": True, "point": [1.5, 1.5], "normal": [-2.0, 0.0], "stiffness": 5e4},
            "pace": "live",
            "speed": 2.0,
        },
    )
    assert r.status_code == 200
    s = r.json()
    assert s["gains"]["kp"] == 120.0 and s["gains"]["alpha_t"] == 15.0
    robot = {k: s["robot"][k] for k in ("inertia_scale", "mass_scale", "gravity", "model")}
    assert robot == {"inertia_scale": 2.0, "mass_scale": 1.0, "gravity": True, "model": "planar3"}
    assert s["wall"]["enabled"] and s["wall"]["normal"] == [-1.0, 0.0] and s["wall"]["stiffness"] == 5e4
    assert s["pace"] == "live" and s["speed"] == 2.0


@pytest.mark.parametrize(
    "body, words",
    [
        ({"gains": {"kp": -1}}, "gains.kp"),
        ({"gains": {"n_kernels": 1}}, "gains.n_kernels"),
        ({"robot": {"inertia_scale": 0}}, "robot.inertia_scale"),
        ({"wall": {"stiffness": 0}}, "wall.stiffness"),
        ({"wall": {"normal": [0, 0]}}, "normal must not be zero"),
        ({"pace": "slow"}, "pace"),
        ({"speed": 1000}, "speed"),
        ({"gain": {"kp": 1}}, "gain: Extra inputs are not permitted"),
    ],
)
def test_patch_config_rejects_invalid_input_with_a_clear_message(client, body, words):
    """Invalid config is a 422 whose message names the field, and nothing changes."""
    before = client.get("/api/state").json()
    r = client.patch("/api/config", json=body)
    assert r.status_code == 422 and words in r.json()["message"]
    after = client.get("/api/state").json()
    assert {k: after[k] for k in ("gains", "robot", "wall", "pace", "speed")} == {
        k: before[k] for k in ("gains", "robot", "wall", "pace", "speed")
    }


def test_put_targets_replaces_targets_and_active(client):
    """PUT /api/targets sets the targets and the active one; DMPs follow."""
    r = client.put("/api/targets", json={"targets": [[1.8, 1.2], [0.5, 2.0], [1.0, 0.7]], "active_target": 2})
    assert r.status_code == 200
    s = r.json()
    assert s["targets"] == [[1.8, 1.2], [0.5, 2.0], [1.0, 0.7]] and s["active_target"] == 2


@pytest.mark.parametrize(
    "body, words",
    [
        ({"targets": [[5.0, 5.0]]}, "out of the arm's reach"),
        ({"targets": []}, "targets"),
        ({"targets": [[1.0, "x"]]}, "targets"),
    ],
)
def test_put_targets_rejects_invalid_targets(client, body, words):
    """Unreachable, empty or malformed targets are a 422 with a message."""
    r = client.put("/api/targets", json=body)
    assert r.status_code == 422 and words in r.json()["message"]


def test_reset_tp_and_reset_all(client):
    """Reset 'tp' clears history but keeps config; reset 'all' restores the preset but keeps the
    gains, unless keep_gains is false."""
    client.patch("/api/config", json={"gains": {"kp": 150.0, "alpha_t": 15.0}, "robot": {"inertia_scale": 2.0}})
    client.post("/api/learning/step")
    r = client.post("/api/learning/reset", json={"scope": "tp"})
    assert r.status_code == 200 and r.json() == {"status": "idle", "iteration": 0}
    assert client.get("/api/state").json()["gains"]["kp"] == 150.0
    assert client.post("/api/learning/reset").status_code == 200
    s = client.get("/api/state").json()
    assert s["gains"]["kp"] == 150.0 and s["gains"]["alpha_t"] == 15.0 and s["robot"]["inertia_scale"] == 1.0
    assert client.post("/api/learning/reset", json={"scope": "all", "keep_gains": False}).status_code == 200
    g = client.get("/api/state").json()["gains"]
    assert g["kp"] == 100.0 and g["alpha_t"] == 20.0
    assert client.post("/api/learning/reset", json={"scope": "some"}).status_code == 422


def test_bump_inertia_and_presets(client):
    """POST bump-inertia multiplies the inertia by 5; POST /api/presets loads one by name."""
    r = client.post("/api/robot/bump-inertia")
    assert r.status_code == 200 and r.json()["robot"]["inertia_scale"] == pytest.approx(5.0)
    r = client.post("/api/presets", json={"name": "vertical-gravity"})
    assert r.status_code == 200 and r.json()["robot"]["gravity"] is True
    r = client.post("/api/presets", json={"name": "nope"})
    assert r.status_code == 422 and "paper|four-targets" in r.json()["message"]  # the schema's preset names
    schema = client.get("/openapi.json").json()["components"]["schemas"]["PresetBody"]
    assert set(schema["properties"]["name"]["enum"]) >= {"paper", "four-targets"}


def test_missing_targets_are_404_and_a_bump_out_of_range_is_409(client):
    """Schema-valid requests naming a target that does not exist: 404; a bump past the range: 409."""
    r = client.put("/api/targets", json={"targets": [[1.8, 1.2]], "active_target": 3})
    assert r.status_code == 404 and "no active_target 3" in r.json()["message"]
    r = client.get("/api/cmp", params={"target": 62})
    assert r.status_code == 404 and "there is no target 62" in r.json()["message"]
    r = client.post("/api/experiments/wall", json={"target": 62})
    assert r.status_code == 404
    client.post("/api/robot/bump-inertia", params={"factor": 1000})
    r = client.post("/api/robot/bump-inertia", params={"factor": 1000})
    assert r.status_code == 409 and "inertia" in r.json()["message"]
    ops = client.get("/openapi.json").json()["paths"]["/api/cmp"]["get"]["responses"]
    assert "404" in ops and "409" in ops


def test_405_lists_every_documented_method_in_allow(client):
    """DELETE /api/cmp: 405 whose Allow header names GET and PUT (two routes at one path)."""
    r = client.delete("/api/cmp")
    assert r.status_code == 405
    assert {m.strip() for m in r.headers["allow"].split(",")} >= {"GET", "PUT"}


def test_demonstration_is_learned_and_invalid_ones_rejected(client):
    """POST /api/demonstrations returns a small fit error; bad paths are 422."""
    s = np.linspace(0, 1, 120)
    path = np.stack([1.0 + 0.7 * s, 1.5 + 0.4 * np.sin(np.pi * s)], axis=1).tolist()
    r = client.post("/api/demonstrations", json={"dt": 0.01, "positions": path})
    assert r.status_code == 200 and r.json()["fit_error_m"] < 0.02
    assert client.post("/api/demonstrations", json={"dt": 0.01, "positions": [[1, 1]] * 3}).status_code == 422
    r = client.post("/api/demonstrations", json={"dt": 0.01, "positions": [[1.0, 1.5], [2.9, 1.0], [1, 1], [1, 2]]})
    assert r.status_code == 422 and "reach" in r.json()["message"]
    r = client.post("/api/demonstrations", json={"dt": 0.0001, "positions": path})
    assert r.status_code == 422 and "lasts" in r.json()["message"]


def test_cmp_round_trip_and_validation(client):
    """GET /api/cmp then PUT it back is accepted; a wrong TP shape or NaN is a 422."""
    client.post("/api/learning/step")
    cmp_json = client.get("/api/cmp").json()
    assert set(cmp_json) == {"format_version", "target", "dmp", "tp", "gains", "sim"}
    assert np.abs(cmp_json["tp"]["w"]).max() > 0
    assert client.put("/api/cmp", json=cmp_json).status_code == 200
    assert client.get("/api/cmp").json()["tp"]["w"] == cmp_json["tp"]["w"]
    bad = {**cmp_json, "tp": {**cmp_json["tp"], "w": cmp_json["tp"]["w"][:-1]}}
    r = client.put("/api/cmp", json=bad)
    assert r.status_code == 422 and "shape" in r.json()["message"]
    bad = {**cmp_json, "dmp": {**cmp_json["dmp"], "omega": -1.0}}
    assert client.put("/api/cmp", json=bad).status_code == 422
    assert client.get("/api/cmp", params={"target": 9}).status_code == 404


@pytest.mark.slow
def test_wall_experiment_gives_impulses_and_forces(client):
    """POST /api/experiments/wall after some learning: the high-gain impulse exceeds the CMP's."""
    for _ in range(8):
        client.post("/api/learning/step")
    r = client.post("/api/experiments/wall", json={"target": 0})
    assert r.status_code == 200
    out = r.json()
    assert out["cmp"]["impulse_Ns"] > 0 and out["high_gain"]["impulse_Ns"] > out["cmp"]["impulse_Ns"]
    assert len(out["cmp"]["force"]) == len(out["cmp"]["t"])
    assert client.post("/api/experiments/wall", json={"fraction": 2}).status_code == 422


def test_landing_page_and_openapi(client):
    """GET / serves the lab page; /docs and /openapi.json describe the API; /api/info says viewer off."""
    assert client.get("/").status_code == 200 and "<html" in client.get("/").text.lower()
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/state", "/api/config", "/api/targets", "/api/history", "/api/cmp", "/api/demonstrations"):
        assert p in paths
    assert client.get("/api/info").json()["viewer_port"] is None


def test_divergence_is_reported_in_state(client):
    """Gains that make the arm explode give status 'diverged' with a message, and reset recovers."""
    client.patch("/api/config", json={"gains": {"kp": 1e7, "kd": 0}})
    client.post("/api/learning/start")
    s = poll_state(client, lambda s: s["status"] == "diverged")
    assert "diverged" in s["error"]
    client.post("/api/learning/reset")
    assert client.get("/api/state").json()["error"] is None


def test_every_response_says_how_long_the_lab_took(client):
    """A read, a write, a refused write and an unknown route each carry Server-Timing app;dur=<ms>."""
    import re

    for r, status in (
        (client.get("/api/state"), 200),
        (client.patch("/api/config", json={"gains": {"kd": 21.0}}), 200),
        (client.patch("/api/config", json={"gains": {"kd": -1.0}}), 422),
        (client.get("/api/no-such-route"), 404),
    ):
        assert r.status_code == status, r.text
        m = re.fullmatch(r"app;dur=(\d+\.\d\d)", r.headers.get("server-timing", ""))
        assert m is not None, (r.status_code, r.headers)
        assert 0.0 <= float(m.group(1)) < 30_000


def test_the_readme_routes_table_names_every_route(client):
    """Every path of the OpenAPI document appears in the README's REST table (learning verbs by their tail)."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    paths = client.get("/openapi.json").json()["paths"]
    missing = [p for p in paths if p not in readme and p.removeprefix("/api/learning") not in readme]
    assert missing == []


def test_the_null_space_gains_and_the_new_tp_parameters_travel_end_to_end(client):
    """PATCH gains.kq shows in the state and the exported CMP; the CMP JSON carries the adaptive lead and the
    null-space learning switch, and a CMP without them (an older one) loads with today's defaults."""
    r = client.patch("/api/config", json={"gains": {"kq": 35.0, "kn": 3.0}})
    assert r.status_code == 200
    g = client.get("/api/state").json()["gains"]
    assert (g["kq"], g["kn"]) == (35.0, 3.0)
    cmp_ = client.get("/api/cmp").json()
    assert cmp_["gains"]["kq"] == 35.0
    tp = cmp_["tp"]["params"]
    assert {"adaptive_lead", "lead_max", "learn_null_space"} <= tp.keys()
    for key in ("adaptive_lead", "lead_max", "learn_null_space"):
        del tp[key]
    del cmp_["gains"]["kq"]
    assert client.put("/api/cmp", json=cmp_).status_code == 200
    assert client.patch("/api/config", json={"gains": {"kq": -1.0}}).status_code == 422
