"""Divergence and faults: a diverged iteration is marked and rolled back, learning pauses and can go on;
an exception anywhere in the engine is visible state that reset recovers; the thread never dies."""

from __future__ import annotations

import numpy as np
import pytest
from support import FAST, lab_client, poll_state, wait_for

from app.engine import checkpoint, lab, serialize
from app.engine import commands as c
from app.engine.changes import GainsChange
from app.engine.engine import Engine
from app.engine.errors import EngineFault
from app.main import create_app

WILD = {"kp": 1e7, "kd": 0.0}  # stiff and undamped: the first execution explodes


def tp_weights(engine: Engine) -> list[np.ndarray]:
    return [np.array(engine.call(c.ExportCMP(j))["tp"]["w"]) for j in range(len(engine.snapshot().targets))]


def test_simulation_divergence_is_marked_rolled_back_and_paused(engine):
    """Wild gains after 3 good iterations: iterations 4-6 diverge and recover by themselves (rolled
    back to the weights that last executed well, those of iteration 2), iteration 7 pauses with
    status 'diverged' and the reason; restoring the gains and starting learns on."""
    for _ in range(2):
        engine.call(c.Step())
    good = tp_weights(engine)
    engine.call(c.Step())
    kp, kd = engine.snapshot().gains.kp, engine.snapshot().gains.kd
    engine.call(c.Configure(gains=GainsChange.of(WILD)))
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.status == "diverged")
    assert engine.alive and s.iteration == 4 + lab.MAX_RETRIES
    assert [h.diverged for h in s.history] == [False] * 3 + [True] * (1 + lab.MAX_RETRIES)
    last = s.history[-1]
    reasons = [t.diverged for t in last.targets if t.diverged]
    assert reasons and all(isinstance(r, str) and r for r in reasons)
    assert "diverged" in s.error and "rolled back to iteration 2" in s.error and "gains" in s.error
    assert f"automatic recovery {lab.MAX_RETRIES} of {lab.MAX_RETRIES}" in s.notice
    for w_now, w_good in zip(tp_weights(engine), good):
        assert np.array_equal(w_now, w_good)
    # The user changes the gains and continues: learning resumes from the good weights.
    engine.call(c.Configure(gains=GainsChange(kp=kp, kd=kd)))
    engine.call(c.Start())
    paused_at = s.iteration
    s = wait_for(engine, lambda s: s.iteration >= paused_at + 2)
    engine.call(c.Pause())
    assert s.error is None and not any(h.diverged for h in s.history[paused_at:])


def test_learning_divergence_is_caught_and_the_weights_rolled_back(engine, monkeypatch):
    """A learning update whose weights exceed the limit counts as diverged; the TPs go back to zero."""
    monkeypatch.setattr(checkpoint, "MAX_WEIGHT", 1e-12)  # any learned weight now "explodes"
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.status == "diverged")
    assert "TP weights exploded" in s.error and s.history[-1].diverged
    assert any("TP weights exploded" in (t.diverged or "") for t in s.history[-1].targets)
    assert all(np.abs(w).max() == 0.0 for w in tp_weights(engine))
    assert engine.alive


def test_a_rollback_into_a_target_of_another_period_keeps_the_gain_and_learns_on(arm, q0):
    """A checkpoint restored into a CMP whose period changed since (a demonstration learned mid-
    iteration) gives back the weights and the gain but not the errors of the old period, and the
    next update works (the old errors would not even broadcast against the new ones)."""
    from cmp.learning import CompliantMovementPrimitive
    from cmp.periodic_dmp import PeriodicDMP
    from cmp.trajectory import reach_and_return

    old = CompliantMovementPrimitive(PeriodicDMP.fit(reach_and_return([1.0, 1.5], [1.5, 1.5], 2.0, 0.01)), 3)
    for _ in range(3):
        old.iterate(arm, q0)
    cp = checkpoint.Checkpoint.take(3, [old])
    new = CompliantMovementPrimitive(PeriodicDMP.fit(reach_and_return([1.0, 1.5], [1.5, 1.5], 3.0, 0.01)), 3)
    assert len(new.phi) != len(old.phi) and cp.matches([new])
    cp.restore([new])
    assert np.array_equal(new.tp.w, old.tp.w) and new.learning_gain == old.learning_gain != 1.0
    assert new.learning_state().last_error is None
    assert new.iterate(arm, q0).diverged is None


def test_exception_in_an_execution_is_error_state_and_reset_recovers(engine, monkeypatch):
    """A bug raised inside an execution: status 'error' with the message; reset clears it and steps work."""

    def bug():
        raise RuntimeError("simulated bug")

    originals = engine._lab.run_next, engine._lab.begin_rest
    monkeypatch.setattr(engine._lab, "run_next", bug)  # live pace
    monkeypatch.setattr(engine._lab, "begin_rest", bug)  # fast pace: the rest of an iteration as one batch
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.status == "error")
    assert "simulated bug" in s.error and engine.alive
    monkeypatch.setattr(engine._lab, "run_next", originals[0])
    monkeypatch.setattr(engine._lab, "begin_rest", originals[1])
    engine.call(c.Reset("tp"))
    assert engine.snapshot().status == "idle" and engine.snapshot().error is None
    assert engine.call(c.Step()) == 1


def test_exception_while_publishing_does_not_kill_the_engine(engine, monkeypatch):
    """serialize.bodies failing (three times in a row) is reported as error state; the thread lives on."""
    real, failures = serialize.bodies, [3]

    def flaky(*args, **kwargs):
        if failures[0] > 0:
            failures[0] -= 1
            raise RuntimeError("publish failed")
        return real(*args, **kwargs)

    monkeypatch.setattr(serialize, "bodies", flaky)
    with pytest.raises(RuntimeError):
        engine.call(c.Start(), timeout=10)
    s = wait_for(engine, lambda s: s.status == "error")
    assert "publish failed" in s.error and engine.alive
    engine.call(c.Reset("all"))
    assert engine.snapshot().status == "idle" and engine.alive


def test_exception_in_a_command_handler_is_error_state_not_a_dead_thread(engine, monkeypatch):
    """A non-validation exception while applying a command: the caller gets it, the state shows it."""
    monkeypatch.setattr(engine._lab, "bump_inertia", lambda f: 1 / 0)
    with pytest.raises(EngineFault, match="ZeroDivisionError"):
        engine.call(c.BumpInertia(2.0))
    s = engine.snapshot()
    assert s.status == "error" and "ZeroDivisionError" in s.error and engine.alive
    engine.call(c.Reset("all"))
    assert engine.snapshot().status == "idle"


# --- the same through REST: never a 500 ------------------------------------------------------------
def test_divergence_through_rest_is_a_clear_status_and_never_a_500():
    """REST: wild gains -> status 'diverged', history marks it with the reason; every reply < 500."""
    with lab_client(create_app(FAST), raise_server_exceptions=False) as client:
        codes = [client.post("/api/learning/step").status_code]
        codes.append(client.patch("/api/config", json={"gains": WILD}).status_code)
        codes.append(client.post("/api/learning/start").status_code)
        s = poll_state(client, lambda s: s["status"] == "diverged")
        assert "diverged" in s["error"]
        h = client.get("/api/history").json()["iterations"]
        assert h[-1]["diverged"] and any(t["diverged"] for t in h[-1]["targets"])
        codes += [client.get(p).status_code for p in ("/api/state", "/api/history", "/api/cmp", "/api/iterations/2")]
        codes.append(client.post("/api/learning/step").status_code)  # diverges again: still a 200
        codes.append(client.patch("/api/config", json={"gains": {"kp": 100.0, "kd": 20.0}}).status_code)
        codes.append(client.post("/api/learning/start").status_code)
        poll_state(client, lambda s: s["status"] == "learning" and s["iteration"] >= 5)
        assert all(code < 500 for code in codes), codes
        assert client.get("/api/health").json() == {"status": "ok"}
