"""Bad input through REST and the viewer: a 422 (or a visible refusal) that says what is wrong and
what is allowed, nothing changed in the lab, and the engine still running."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import FAST, lab_client

from app.main import create_app

KEPT = ("targets", "active_target", "gains", "robot", "wall", "pace", "speed", "iteration", "preset")


@pytest.fixture(scope="module")
def client():
    with lab_client(create_app(FAST)) as c:
        yield c


def lab(client) -> dict:
    s = client.get("/api/state").json()
    return {k: s[k] for k in KEPT}


def send(client, method: str, path: str, body) -> dict:
    """Send ``body`` (raw text when a str, so that NaN and Infinity can be written), expect 422,
    and check that the lab did not change and the engine lives; returns the error body."""
    before = lab(client)
    if isinstance(body, str):
        r = client.request(method, path, content=body, headers={"content-type": "application/json"})
    else:
        r = client.request(method, path, json=body)
    assert r.status_code == 422, (path, body if len(str(body)) < 300 else "...", r.status_code, r.text[:300])
    err = r.json()
    assert isinstance(err["message"], str) and err["message"]
    assert lab(client) == before
    assert client.get("/api/health").json() == {"status": "ok"}
    return err


NON_FINITE = [
    ('{"gains": {"kp": NaN}}', "gains.kp"),
    ('{"gains": {"kd": Infinity}}', "gains.kd"),
    ('{"gains": {"alpha_t": -Infinity}}', "gains.alpha_t"),
    ('{"robot": {"mass_scale": NaN}}', "robot.mass_scale"),
    ('{"wall": {"point": [NaN, 1.0]}}', "wall.point"),
    ('{"wall": {"normal": [1.0, Infinity]}}', "wall.normal"),
    ('{"wall": {"stiffness": Infinity}}', "wall.stiffness"),
    ('{"speed": NaN}', "speed"),
]


@pytest.mark.parametrize("body, field", NON_FINITE)
def test_nan_and_infinity_are_refused_as_not_finite(client, body, field):
    """NaN and ±inf in any config number: 422 naming the field and saying it must be finite."""
    err = send(client, "PATCH", "/api/config", body)
    assert field in err["message"] and "finite" in err["message"]


@pytest.mark.parametrize(
    "body, words",
    [
        ({"gains": {"kp": -5.0}}, "greater than or equal to 0"),
        ({"gains": {"kd": 1e9}}, "less than or equal to 10000000"),
        ({"gains": {"alpha_t": 1e6}}, "less than or equal to 10000"),
        ({"gains": {"n_kernels": 10**6}}, "less than or equal to 500"),
        ({"gains": {"n_kernels": 2.5}}, "gains.n_kernels"),
        ({"robot": {"inertia_scale": -1}}, "greater than or equal to 0.001"),
        ({"wall": {"damping": -1}}, "wall.damping"),
        ({"speed": 0}, "greater than or equal to 0.05"),
    ],
)
def test_negative_and_absurd_gains_are_refused_with_the_allowed_range(client, body, words):
    """Out-of-range gains, scales and speeds: 422 whose message states the bound."""
    assert words in send(client, "PATCH", "/api/config", body)["message"]


@pytest.mark.parametrize(
    "method, path, body, words",
    [
        ("PATCH", "/api/config", {"gains": {"kp": "high"}}, "valid number"),
        ("PATCH", "/api/config", {"robot": {"gravity": "maybe"}}, "valid boolean"),
        ("PATCH", "/api/config", {"wall": {"point": [1.0]}}, "wall.point"),
        ("PATCH", "/api/config", {"wall": {"point": "here"}}, "wall.point"),
        ("PATCH", "/api/config", [1, 2], "valid dictionary"),
        ("PATCH", "/api/config", "not json", "JSON"),
        ("PUT", "/api/targets", {"targets": [[1.0, "x"]]}, "targets"),
        ("PUT", "/api/targets", {"targets": "all"}, "targets"),
        ("POST", "/api/demonstrations", {"dt": "fast", "positions": [[1, 1]] * 5}, "dt"),
        ("POST", "/api/presets", {"name": 7}, "name"),
        ("POST", "/api/learning/reset", {"scope": 1}, "scope"),
    ],
)
def test_wrong_types_are_refused(client, method, path, body, words):
    """Strings for numbers, scalars for lists, arrays for objects, broken JSON: 422 naming the field."""
    assert words in send(client, method, path, body)["message"]


@pytest.mark.parametrize(
    "method, path, body, field",
    [
        ("PATCH", "/api/config", {"gains": {"kp": 100.0, "Kp": 1.0}}, "gains.Kp"),
        ("PATCH", "/api/config", {"colour": "red"}, "colour"),
        ("PUT", "/api/targets", {"targets": [[1.8, 1.2]], "hint": 1}, "hint"),
        ("POST", "/api/demonstrations", {"dt": 0.01, "positions": [[1, 1]] * 5, "x": 0}, "x"),
        ("POST", "/api/experiments/wall", {"fraction": 0.5, "speed": 3}, "speed"),
    ],
)
def test_unknown_fields_are_refused(client, method, path, body, field):
    """A misspelt or unknown field is a 422 ('Extra inputs are not permitted'), not silently ignored."""
    msg = send(client, method, path, body)["message"]
    assert f"{field}: Extra inputs are not permitted" in msg


def test_empty_and_huge_arrays_are_refused_with_the_cap(client):
    """No targets, 65 targets, 3 demonstration points and 20001 of them: 422 stating the limits."""
    assert "at least 1" in send(client, "PUT", "/api/targets", {"targets": []})["message"]
    assert "at most 64" in send(client, "PUT", "/api/targets", {"targets": [[1.8, 1.2]] * 65})["message"]
    demo = "/api/demonstrations"
    assert "at least 4" in send(client, "POST", demo, {"dt": 0.01, "positions": [[1, 1]] * 3})["message"]
    assert "at most 20000" in send(client, "POST", demo, {"dt": 0.01, "positions": [[1.0, 1.5]] * 20001})["message"]
    assert "at least 4" in send(client, "POST", demo, {"dt": 0.01, "positions": []})["message"]


def test_the_demonstration_cap_is_documented_in_openapi(client):
    """The OpenAPI description of positions states the 20000-point cap."""
    schema = client.get("/openapi.json").json()["components"]["schemas"]["DemonstrationIn"]
    positions = schema["properties"]["positions"]
    assert positions["maxItems"] == 20000 and "20000" in positions["description"]


@pytest.mark.parametrize(
    "targets, words",
    [
        ([[5.0, 5.0]], "out of the arm's reach"),
        ([[1.8, 1.2], [0.0, 2.99]], "out of the arm's reach"),
        ([[1e300, 1.0]], "out of the arm's reach"),
        ([[50.0, 50.0]], "target 0 [50.0, 50.0] is out of the arm's reach (3.0 m from the base)"),
        ([[0.0, 0.0]], "singular region near the base: a target must be at least 0.5 m"),
        ([[1.8, 1.2], [0.2, -0.2]], "singular region near the base"),
        ('{"targets": [[NaN, 1.0]]}', "finite"),
    ],
)
def test_targets_outside_the_reach_are_refused(client, targets, words):
    """Unreachable, absurd or non-finite targets: 422 saying so (and the reach), nothing moves."""
    body = targets if isinstance(targets, str) else {"targets": targets}
    assert words in send(client, "PUT", "/api/targets", body)["message"]


def test_unreachable_demonstration_is_refused(client):
    """A demonstrated path that leaves the reach: 422 saying how far the reach goes."""
    path = np.stack([np.linspace(1.0, 3.5, 50), np.full(50, 1.0)], axis=1).tolist()
    assert "reach" in send(client, "POST", "/api/demonstrations", {"dt": 0.01, "positions": path})["message"]


@pytest.mark.parametrize(
    "wall",
    [
        {"point": [0.0, 0.0], "normal": [1.0, 0.0]},  # through the base
        {"point": [0.5, 0.0], "normal": [1.0, 0.0]},  # the base behind the wall
        {"point": [-0.01, 0.3], "normal": [1.0, 0.0], "enabled": True},  # grazing the base
    ],
)
def test_a_wall_through_the_arms_base_is_refused(client, wall):
    """A wall whose solid side holds the arm's base: 422 that says the base must be on the free side."""
    msg = send(client, "PATCH", "/api/config", {"wall": wall})["message"]
    assert "base" in msg and "free side" in msg


def test_a_wall_far_away_or_absurd_is_refused(client):
    """Wall coordinates beyond ±10 m: 422 with the bound."""
    msg = send(client, "PATCH", "/api/config", {"wall": {"point": [1e308, 1e308]}})["message"]
    assert "less than or equal to 10" in msg


def test_bad_query_parameters_are_refused(client):
    """bump-inertia factor NaN or 1e300, history since=-1: 422 with the allowed range."""
    before = lab(client)
    for factor in ("nan", "inf", "1e300", "0", "abc"):
        r = client.post("/api/robot/bump-inertia", params={"factor": factor})
        assert r.status_code == 422 and "factor" in r.json()["message"], (factor, r.text)
    r = client.get("/api/history", params={"since": -1})
    assert r.status_code == 422 and "since" in r.json()["message"]
    assert lab(client) == before


# --- PUT /api/cmp ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cmp_json(client):
    return client.get("/api/cmp").json()


def test_exported_cmp_carries_its_format_version(cmp_json):
    """GET /api/cmp says which format version it is in."""
    assert cmp_json["format_version"] == 1


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda d: d.update(format_version=2), "format version"),
        (lambda d: d.update(format_version="1"), "format_version"),
        (lambda d: d.pop("tp"), "tp: Field required"),
        (lambda d: d["dmp"].pop("w"), "dmp.w: Field required"),
        (lambda d: d["dmp"]["params"].pop("alpha_z"), "alpha_z: Field required"),
        (lambda d: d.update(extra=1), "extra: Extra inputs are not permitted"),
        (lambda d: d["tp"].update(w=d["tp"]["w"][:-1]), "shape"),
        (lambda d: d["tp"].update(w=[row + [0.0] for row in d["tp"]["w"]]), "shape"),
        (lambda d: d["tp"].update(P=[]), "tp.P: List should have at least 1"),
        (lambda d: d["tp"].update(P=d["tp"]["P"][:-1]), "shape"),
        (lambda d: d["dmp"].update(g=[1.0, 2.0, 3.0]), "dmp.g"),
        (lambda d: d["dmp"].update(omega=-1.0), "omega"),
        (lambda d: d["gains"].update(kp=-1.0), "gains.kp"),
        (lambda d: d["tp"]["params"].update(n_kernels=10**6), "n_kernels"),
        (lambda d: d["tp"].update(w=[[1e300] * len(r) for r in d["tp"]["w"]]), "tp.w"),
        (lambda d: d.update(sim={"dt": -1.0, "substeps": 1}), "sim.dt"),
        (lambda d: d["tp"]["params"].update(learning_bandwidth=0.0), "learning_bandwidth"),
        (lambda d: d["tp"]["params"].update(leakage=0.5), "leakage"),
        (lambda d: d["tp"]["params"].update(dc_leakage=-1.0), "dc_leakage"),
    ],
)
def test_put_cmp_refuses_other_versions_wrong_shapes_and_missing_keys(client, cmp_json, edit, words):
    """A CMP from another version, with missing keys, wrong shapes or values: 422 naming the problem."""
    bad = json.loads(json.dumps(cmp_json))
    edit(bad)
    assert words in send(client, "PUT", "/api/cmp", bad)["message"]


def test_put_cmp_refuses_nan_weights(client, cmp_json):
    """A NaN weight in the TP: 422 'finite'."""
    text = json.dumps(cmp_json).replace('"w": [[', '"w": [[NaN, ', 1)
    assert "finite" in send(client, "PUT", "/api/cmp", text)["message"]


def test_a_cmp_carries_its_q_filter_and_one_saved_before_it_gets_the_default(client, cmp_json):
    """The Q-filter's band and leakages go out and come back (null: the paper's law); a CMP without
    them (saved before they existed) loads with today's defaults."""
    from cmp.torque_primitive import TPParams

    params = cmp_json["tp"]["params"]
    assert (params["learning_bandwidth"], params["leakage"], params["dc_leakage"]) == (
        TPParams.learning_bandwidth,
        TPParams.leakage,
        TPParams.dc_leakage,
    )
    papers = json.loads(json.dumps(cmp_json))
    papers["tp"]["params"].update(learning_bandwidth=None, leakage=0.0)
    assert client.put("/api/cmp", json=papers).status_code == 200
    back = client.get("/api/cmp").json()["tp"]["params"]
    assert back["learning_bandwidth"] is None and back["leakage"] == 0.0
    old = json.loads(json.dumps(cmp_json))
    del old["tp"]["params"]["learning_bandwidth"], old["tp"]["params"]["leakage"], old["tp"]["params"]["dc_leakage"]
    assert client.put("/api/cmp", json=old).status_code == 200
    loaded = client.get("/api/cmp").json()["tp"]["params"]
    assert (loaded["learning_bandwidth"], loaded["dc_leakage"]) == (TPParams.learning_bandwidth, TPParams.dc_leakage)


def test_the_round_trip_still_works_after_all_the_refusals(client, cmp_json):
    """After every refusal above the exported CMP is accepted back unchanged."""
    r = client.put("/api/cmp", json=cmp_json)
    assert r.status_code == 200
    assert client.get("/api/cmp").json()["tp"]["w"] == cmp_json["tp"]["w"]


def test_a_setting_out_of_range_on_the_command_line_is_one_line_and_exit_2(capsys):
    """cmp-lab --speed 1000: the range read from Settings, on stderr, exit status 2, no traceback, no server."""
    import argparse

    from app import server
    from app.settings import Settings
    from cmp.params import bounds_of

    parser = argparse.ArgumentParser()
    server.add_arguments(parser)
    assert parser.parse_args([]).speed == Settings.speed
    assert server.run(parser.parse_args(["--speed", "1000", "--port", "0"])) == 2
    err = capsys.readouterr().err
    assert err.startswith("cmp-lab: speed") and bounds_of(Settings, "speed").describe() in err
    assert "Traceback" not in err


def test_a_cmp_for_a_target_that_does_not_exist_is_a_404(client, cmp_json):
    """PUT /api/cmp into target 99 of a 2-target lab: 404 naming the targets there are, nothing changes."""
    before = lab(client)
    r = client.put("/api/cmp", json={**cmp_json, "target": 99})
    assert r.status_code == 404 and "there is no target 99" in r.json()["message"]
    assert lab(client) == before


def test_a_wall_stiffer_than_the_step_integrates_is_refused_with_the_limit(client):
    """A 1e7 N/m wall: 422 stating the limit 2 m / h^2; the schema states it too; just below it is accepted."""
    from app.engine.workspace import max_wall_stiffness
    from cmp.arm import ArmParams
    from cmp.simulation import SimParams

    k_max = max_wall_stiffness(ArmParams(), SimParams())
    assert k_max == pytest.approx(2 * (1 / 3) / 1e-3**2)  # a slender 1 kg, 1 m rod struck at its tip: m / 3
    message = send(client, "PATCH", "/api/config", {"wall": {"stiffness": 1e7}})["message"]
    assert f"{k_max:.4g}" in message and "2 m / h^2" in message and "stably" in message
    schema = client.get("/openapi.json").json()["components"]["schemas"]["WallPatch"]["properties"]["stiffness"]
    limit = schema["anyOf"][0]["maximum"] if "anyOf" in schema else schema["maximum"]
    assert limit == pytest.approx(k_max) and "2 m / h^2" in schema["description"]
    assert client.patch("/api/config", json={"wall": {"stiffness": 0.99 * k_max}}).status_code == 200


def test_a_lighter_arm_makes_the_same_wall_a_409(client):
    """A wall fine for the default arm, on an arm ten times lighter: 409 saying the lighter limit."""
    assert client.patch("/api/config", json={"wall": {"stiffness": 5e5}}).status_code == 200
    r = client.patch("/api/config", json={"robot": {"mass_scale": 0.1}})
    assert r.status_code == 409 and "too stiff" in r.json()["message"]


def test_a_motionless_demonstration_is_refused(client):
    """A demonstration that stays within 2 cm of its start: 422 saying it does not move."""
    body = {"dt": 0.01, "positions": [[1.0, 1.5 + 1e-4 * (i % 2)] for i in range(100)]}
    assert "does not move" in send(client, "POST", "/api/demonstrations", body)["message"]


def test_gravity_must_be_a_boolean(client):
    """robot.gravity 0 (a number) is refused: strict booleans."""
    assert "gravity" in send(client, "PATCH", "/api/config", {"robot": {"gravity": 0}})["message"]


def test_a_body_that_is_not_json_gets_a_sentence(client):
    """A body that is not JSON: a sentence saying so, not pydantic's "0: JSON decode error"."""
    message = send(client, "PATCH", "/api/config", "not json")["message"]
    assert message.startswith("the body is not valid JSON") and "JSON decode error" not in message


def test_messages_write_numbers_plainly(client):
    """A wall through the base: the message writes its point as [0.0, 0.0], with no np.float64(...)."""
    message = send(client, "PATCH", "/api/config", {"wall": {"point": [0.0, 0.0], "normal": [1.0, 0.0]}})["message"]
    assert "point [0.0, 0.0]" in message and "np." not in message


def test_plain_rewrites_numpy_scalar_reprs():
    """app.main.plain: np.float64(0.5) and np.int64(3) become 0.5 and 3."""
    from app.main import plain

    assert plain("at [np.float64(0.5), np.int64(3)]") == "at [0.5, 3]"
