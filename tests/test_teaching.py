"""Teaching through REST: hand-drawn-like paths become feasible references that learn below 2 mm,
the reply says what was changed, a demonstration can be undone, and a divergence recovers by
itself or pauses with advice that, followed, converges."""

from __future__ import annotations

import re

import numpy as np
import pytest
from support import lab_client

from app.main import create_app
from app.settings import Settings
from benchmarks.taught_paths import TEACH_DT, hand_drawn_path

FAST = Settings(viewer=False, realtime=False, n_targets=2, pace="fast")


@pytest.fixture
def client():
    with lab_client(create_app(FAST)) as c:
        yield c


def teach(client, path: np.ndarray) -> dict:
    r = client.post("/api/demonstrations", json={"dt": TEACH_DT, "positions": path.tolist()})
    assert r.status_code == 200, r.json()
    return r.json()


def steps(client, n: int) -> list[dict]:
    for _ in range(n):
        assert client.post("/api/learning/step").status_code == 200
    return client.get("/api/history").json()["iterations"]


@pytest.mark.parametrize(
    ("seed", "duration"),
    [(11, 3.0)]
    + [pytest.param(s, d, marks=pytest.mark.slow) for s, d in [(12, 5.5), (13, 8.0), (14, 11.5), (15, 15.0)]],
)
def test_a_dragged_path_of_3_to_15_s_learns_below_2_mm_in_30_iterations(client, seed, duration):
    """A hand-drawn-like path (random via points, tremor, 20 Hz pointer events), taught, then 30
    steps at the default gains: no iteration diverges and the taught target ends below 2 mm."""
    reply = teach(client, hand_drawn_path(seed, duration))
    j = reply["target_index"]
    assert j == client.get("/api/state").json()["active_target"] == 0
    h = steps(client, 30)
    assert client.get("/api/state").json()["status"] == "paused"
    assert not any(e["diverged"] for e in h)
    assert h[-1]["targets"][j]["rms_error_m"] < 0.002
    assert h[-1]["mean_rms_error_m"] < 0.002


@pytest.mark.parametrize(("seed", "duration"), [(102, 3.5), pytest.param(118, 6.6, marks=pytest.mark.slow)])
def test_a_jerky_drag_learns_below_2_mm_in_30_iterations(client, seed, duration):
    """Straight strokes with sudden stops and a rough hand: smoothed round its period, the path
    passes its start at speed, and the arm starts each execution moving with it (the identical
    initial condition of ILC); starting at rest left 9.7 and 3.9 mm on these two."""
    reply = teach(client, hand_drawn_path(seed, duration, jerky=True))
    h = steps(client, 30)
    assert not any(e["diverged"] for e in h)
    assert h[-1]["targets"][reply["target_index"]]["rms_error_m"] < 0.002


def test_the_reply_says_what_was_smoothed_and_slowed(client):
    """A fast jerky drag is smoothed and slowed, and the reply says by how much; the reference it
    became stays within the acceleration limit it states."""
    reply = teach(client, hand_drawn_path(6, 3.0, n_via=7, jerky=True))
    f = reply["feasibility"]
    assert f["slow_factor"] > 1.5 and f["peak_acceleration_m_s2"] > f["max_acceleration_m_s2"]
    assert "slowed" in reply["message"] and "cut-off" in reply["message"] and "smoothed" in reply["message"]
    assert f"{f['slow_factor']:.2f}x" in reply["message"]
    assert 0 < f["harmonics"] <= 25 and 0 < f["smoothing_m"] < 0.02 and reply["fit_error_m"] < 1e-3
    client.post("/api/learning/step")
    y_d = np.array(client.get("/api/iterations/1").json()["targets"][0]["y_d"])
    assert len(y_d) * 0.01 == pytest.approx(f["period_s"], abs=0.011)
    a = (np.roll(y_d, -1, 0) - 2 * y_d + np.roll(y_d, 1, 0)) / 0.01**2
    assert np.linalg.norm(a, axis=1).max() < 1.05 * f["max_acceleration_m_s2"]


def test_a_slow_path_is_smoothed_but_not_slowed(client):
    """A gentle 8 s path is within the limits: slow factor 1, and the message says so."""
    reply = teach(client, hand_drawn_path(3, 8.0))
    assert reply["feasibility"]["slow_factor"] == 1.0 and "not slowed" in reply["message"]


def test_the_limits_follow_the_gains(client):
    """Softer feedback, slower limits: Kp / 4 halves the loop's natural frequency, so the speed
    limit halves and the acceleration limit quarters (the similarity rule)."""
    path = hand_drawn_path(1, 3.0)
    stiff = teach(client, path)["feasibility"]
    client.patch("/api/config", json={"gains": {"kp": 25.0}})
    soft = teach(client, path)["feasibility"]
    assert soft["max_speed_m_s"] == pytest.approx(stiff["max_speed_m_s"] / 2, rel=1e-6)
    assert soft["max_acceleration_m_s2"] == pytest.approx(stiff["max_acceleration_m_s2"] / 4, rel=1e-6)
    assert soft["slow_factor"] > stiff["slow_factor"]


def test_undo_puts_the_previous_path_back(client):
    """POST /api/demonstrations/undo restores the active target's DMP and target from before the
    last demonstration, one at a time; with nothing left it is a 422."""
    before = client.get("/api/cmp").json()["dmp"]
    target = client.get("/api/state").json()["targets"][0]
    teach(client, hand_drawn_path(2, 4.0))
    first = client.get("/api/cmp").json()["dmp"]
    teach(client, hand_drawn_path(3, 5.0))
    assert client.get("/api/cmp").json()["dmp"] != first
    r = client.post("/api/demonstrations/undo")
    assert r.status_code == 200 and client.get("/api/cmp").json()["dmp"] == first
    assert client.post("/api/demonstrations/undo").status_code == 200
    assert client.get("/api/cmp").json()["dmp"] == before
    assert client.get("/api/state").json()["targets"][0] == target
    r = client.post("/api/demonstrations/undo")
    assert r.status_code == 409 and "no demonstration to undo" in r.json()["message"]  # valid, but not now


def test_a_learning_divergence_recovers_by_itself(client):
    """With Eq. (10)'s error, alpha_t = 100, beta_t = 50 make the updates overshoot: the diverged
    iterations are rolled back and learning goes on at a halved learning gain, never pausing, and the
    error still falls."""
    client.patch("/api/config", json={"gains": {"learning_error": "eq10", "alpha_t": 100.0, "beta_t": 50.0}})
    h = steps(client, 30)
    s = client.get("/api/state").json()
    assert any(e["diverged"] for e in h) and s["status"] == "paused" and s["error"] is None
    assert "automatic recovery" in s["notice"] and "learning gain halved" in s["notice"]
    assert not h[-1]["diverged"] and h[-1]["mean_rms_error_m"] < min(0.01, h[0]["mean_rms_error_m"] / 10)


@pytest.mark.parametrize("gains", [{"kd": 200.0}, {"kp": 1e7, "kd": 0.0}])
def test_an_unstable_loop_pauses_with_advice_that_works(client, gains):
    """Kd = 200 (over-damped for the 10 ms step) or Kp = 1e7 undamped make the feedback loop
    unstable: after the automatic recoveries learning pauses, naming gains (a stable scaling, or
    the preset's when no scaling is stable); set to them, 30 iterations converge below 2 mm."""
    client.patch("/api/config", json={"gains": gains})
    h = steps(client, 4)
    s = client.get("/api/state").json()
    assert s["status"] == "diverged" and all(e["diverged"] for e in h)
    m = re.search(r"set Kp ([0-9.e+-]+), Kd ([0-9.e+-]+), Kn ([0-9.e+-]+)", s["error"])
    assert m and "unstable" in s["error"], s["error"]
    kp, kd, kn = map(float, m.groups())
    assert (kp, kd) != (gains.get("kp", 100.0), gains["kd"])
    client.patch("/api/config", json={"gains": {"kp": kp, "kd": kd, "kn": kn}})
    h = steps(client, 30)[4:]
    assert not any(e["diverged"] for e in h) and h[-1]["mean_rms_error_m"] < 0.002


def step_until_diverged(client, most: int = 12) -> dict:
    """Step until learning pauses as diverged (after the automatic recoveries); the state then."""
    for _ in range(most):
        client.post("/api/learning/step")
        if client.get("/api/state").json()["status"] == "diverged":
            break
    s = client.get("/api/state").json()
    assert s["status"] == "diverged", s
    return s


def test_overshooting_learning_pauses_with_advice_that_works(client):
    """With Eq. (10)'s error, alpha_t = 300 overshoots at any adapted gain: after the automatic
    recoveries learning pauses, naming TP gains and a TP reset; followed, 30 iterations converge below 2 mm."""
    client.patch("/api/config", json={"gains": {"learning_error": "eq10", "alpha_t": 300.0}})
    s = step_until_diverged(client)
    m = re.search(r"Reset TP, set alpha_t ([0-9.e+-]+) and beta_t ([0-9.e+-]+)", s["error"])
    assert m, s["error"]
    alpha, beta = map(float, m.groups())
    assert client.post("/api/learning/reset", json={"scope": "tp"}).status_code == 200
    client.patch("/api/config", json={"gains": {"alpha_t": alpha, "beta_t": beta}})
    h = steps(client, 30)
    assert not any(e["diverged"] for e in h) and h[-1]["mean_rms_error_m"] < 0.002


def test_an_overshooting_learning_gain_pauses_with_advice_that_works(client):
    """With the default learning error a learning gain of 10 overshoots every update (an update ten
    times the torque the step lacked): after the automatic recoveries learning pauses, naming a
    learning gain and a TP reset; followed, 30 iterations converge below 2 mm."""
    client.patch("/api/config", json={"gains": {"initial_gain": 10.0}})
    assert client.get("/api/state").json()["gains"]["learning_error"] == "inverse"
    s = step_until_diverged(client)
    m = re.search(r"Reset TP, set initial_gain ([0-9.e+-]+)", s["error"])
    assert m, s["error"]
    assert client.post("/api/learning/reset", json={"scope": "tp"}).status_code == 200
    client.patch("/api/config", json={"gains": {"initial_gain": float(m.group(1))}})
    h = steps(client, 30)
    assert not any(e["diverged"] for e in h) and h[-1]["mean_rms_error_m"] < 0.002
