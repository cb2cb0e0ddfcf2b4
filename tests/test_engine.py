"""Engine: commands applied in order, snapshots immutable, errors and divergence surface as state."""

from __future__ import annotations

import time

import numpy as np
import pytest
from support import FAST, fast, wait_for

from app.engine import commands as c
from app.engine.changes import GainsChange, RobotChange, WallChange
from app.engine.engine import Engine
from app.engine.errors import EngineStopped


def test_initial_snapshot_is_idle_with_the_paper_scenario(engine):
    """A fresh engine is idle at iteration 0 with targets on the 1 m circle around y0."""
    s = engine.snapshot()
    assert s.status == "idle" and s.iteration == 0 and s.error is None
    d = np.linalg.norm(np.asarray(s.targets) - np.asarray(s.y0), axis=1)
    assert np.allclose(d, 1.0)


def test_commands_are_applied_in_the_order_they_were_queued(engine):
    """Two configure commands queued back to back leave the second one's value."""
    f1 = engine.submit(c.Configure(gains=GainsChange(kp=150.0)))
    f2 = engine.submit(c.Configure(gains=GainsChange(kp=170.0)))
    f1.result(10), f2.result(10)
    assert engine.snapshot().gains.kp == 170.0


def test_step_runs_exactly_one_iteration_then_pauses(engine):
    """Step replies with iteration 1 and leaves the lab paused with one history entry."""
    assert engine.call(c.Step()) == 1
    s = engine.snapshot()
    assert s.status == "paused" and s.iteration == 1 and len(s.history) == 1
    assert len(s.history[0].targets) == 2 and len(s.executions(1)) == 2


def test_learning_reduces_the_tracking_error(engine):
    """Ten iterations cut the mean RMS error by more than a factor of ten."""
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.iteration >= 10)
    engine.call(c.Pause())
    errs = [h.mean_rms_error_m for h in s.history]
    assert errs[-1] < errs[0] / 10


def test_snapshots_are_immutable(engine):
    """Snapshot fields cannot be reassigned and its arrays are read-only."""
    engine.call(c.Step())
    s = engine.snapshot()
    with pytest.raises(AttributeError):
        s.iteration = 5
    with pytest.raises(ValueError):
        s.desired[0][0, 0] = 1.0
    with pytest.raises(ValueError):
        s.playback.points[0, 0, 0] = 1.0
    with pytest.raises(TypeError):
        s.archive[99] = ()


def test_old_snapshot_is_unchanged_by_later_commands(engine):
    """A snapshot held by a reader keeps its values after the lab changes."""
    before = engine.snapshot()
    kd = before.gains.kd
    engine.call(c.Configure(gains=GainsChange(kd=kd + 13.0), wall=WallChange(enabled=True)))
    after = engine.snapshot()
    assert before.gains.kd == kd and not before.wall.enabled
    assert after.gains.kd == kd + 13.0 and after.wall.enabled and after.version > before.version


def test_invalid_command_is_rejected_without_changing_state(engine):
    """An out-of-range gain raises through the reply and leaves every setting as it was."""
    before = engine.snapshot()
    with pytest.raises(ValueError):
        engine.call(c.Configure(gains=GainsChange(kp=-1.0), robot=RobotChange(inertia_scale=2.0)))
    s = engine.snapshot()
    assert s.gains == before.gains and s.robot == before.robot and s.status == "idle"


def test_divergence_becomes_error_state_and_start_recovers(engine):
    """Absurd gains make an execution diverge: status 'diverged' with a message; the thread lives on."""
    engine.call(c.Configure(gains=GainsChange(kp=1e7, kd=0.0)))
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.status == "diverged")
    assert "diverged" in s.error and engine.alive
    engine.call(c.Reset(scope="all"))
    assert engine.snapshot().status == "idle" and engine.snapshot().error is None


def test_exception_in_the_engine_becomes_error_state(engine, monkeypatch):
    """A bug raised inside an execution shows as status 'error' with its message."""

    def boom():
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(engine._lab, "run_next", boom)  # live pace, one execution at a time
    monkeypatch.setattr(engine._lab, "begin_rest", boom)  # fast pace, the rest of an iteration as one batch
    engine.call(c.Start())
    s = wait_for(engine, lambda s: s.status == "error")
    assert "simulated failure" in s.error and engine.alive


def test_bump_inertia_multiplies_the_inertia_scale(engine):
    """BumpInertia(5) makes the robot's inertia scale five times larger."""
    before = engine.snapshot().robot.inertia_scale
    engine.call(c.BumpInertia(5.0))
    assert engine.snapshot().robot.inertia_scale == pytest.approx(5.0 * before)


def test_moving_a_target_relearns_its_dmp_and_keeps_its_tp(engine):
    """After learning, moving target 0 changes its desired path but not its TP weights."""
    engine.call(c.Step())
    w_before = np.array(engine.call(c.ExportCMP(0))["tp"]["w"])
    engine.call(c.MoveTarget(0, (1.8, 1.2)))
    s = engine.snapshot()
    assert s.targets[0] == (1.8, 1.2)
    assert np.linalg.norm(s.desired[0] - np.array([1.8, 1.2]), axis=1).min() < 0.02
    assert np.allclose(engine.call(c.ExportCMP(0))["tp"]["w"], w_before)


def test_demonstration_becomes_the_active_dmp(engine):
    """A demonstrated open path is closed and learned; the fit error is small."""
    s = np.linspace(0, 1, 100)
    path = np.stack([1.0 + 0.6 * s, 1.5 + 0.3 * np.sin(np.pi * s)], axis=1)
    taught = engine.call(c.LearnDemonstration(0.01, tuple(map(tuple, path))))
    assert taught.target == 0 and 0 <= taught.fit_error_m < 0.02
    assert taught.feasibility.return_s > 0 and "smoothed" in taught.feasibility.message()
    assert engine.snapshot().demonstration is not None


def test_stopped_engine_refuses_commands():
    """After stop, submit raises EngineStopped instead of hanging."""
    e = Engine(FAST)
    e.start()
    e.stop()
    assert not e.alive
    with pytest.raises(EngineStopped):
        e.submit(c.Start())


def test_published_bodies_are_the_snapshot_as_json(engine):
    """The engine's pre-serialized state and history bodies equal the snapshot serialized now."""
    import json

    from app.engine import serialize

    engine.call(c.Step())
    engine.call(c.Step())
    snap, bodies = engine.snapshot(), engine.bodies()
    assert json.loads(bodies.state) == json.loads(json.dumps(serialize.state(snap)))
    assert json.loads(bodies.history()) == json.loads(json.dumps(serialize.history(snap)))
    assert json.loads(bodies.history(1))["iterations"][0]["iteration"] == 2
    engine.call(c.Reset("tp"))
    engine.call(c.Step())
    h = json.loads(engine.bodies().history())["iterations"]
    assert [e["iteration"] for e in h] == [1]  # rebuilt after the reset, not appended


@pytest.mark.slow  # waits on real time: the live pace plays at real time x speed
def test_speed_change_retimes_the_live_playback_from_its_current_step():
    """In live pace a new speed applies to the execution playing: same step now, new speed."""
    from app.viewer.viewer import playback_step

    e = Engine(fast(n_targets=1, pace="live", speed=0.25, realtime=True))
    e.start()
    try:
        e.call(c.Start())
        old = wait_for(e, lambda s: s.playback is not None and s.playback.started_at is not None).playback
        e.call(c.Configure(speed=2.0))
        new = e.snapshot().playback
        assert new is not None and new.execution is old.execution and new.speed == 2.0
        now = time.monotonic()
        assert abs(playback_step(new, now) - playback_step(old, now)) <= 1
        # At 2x the 2 s execution ends within about a second, not the 8 s of 0.25x.
        wait_for(e, lambda s: s.playback is not None and s.playback.execution is not old.execution, timeout=6.0)
    finally:
        e.stop()


def run_rest(lab):
    """The rest of the iteration as one batch, run to its end and learned from (as fast pace does)."""
    batch = lab.begin_rest()
    batch.advance(until=float("inf"))
    result = lab.finish_rest(batch)
    assert result is not None  # nothing changed the lab in between
    return result


def test_fast_pace_batch_gives_the_same_iteration_as_one_target_at_a_time():
    """One batch of the whole iteration and repeated Lab.run_next learn the same TPs and errors."""
    from app.engine.lab import Lab

    batched, single = Lab("paper", n_targets=3), Lab("paper", n_targets=3)
    for _ in range(2):
        _, done = run_rest(batched)
        assert done
        done = False
        while not done:
            _, done = single.run_next()
    for a, b in zip(batched.setup.cmps, single.setup.cmps):
        np.testing.assert_allclose(a.tp.w, b.tp.w, rtol=0, atol=1e-12)
    assert batched.iteration == single.iteration == 2
    rms = [[t.rms_error_m for t in h.targets] for h in batched.history.view()]
    assert len(rms) == 2 and len(rms[0]) == 3
    np.testing.assert_allclose(rms, [[t.rms_error_m for t in h.targets] for h in single.history.view()], rtol=1e-12)


def test_a_batch_advanced_one_step_at_a_time_learns_what_one_run_learns():
    """begin_rest + advance in slices of one control step + finish_rest equals one whole batch."""
    from app.engine.lab import Lab

    sliced, whole = Lab("paper", n_targets=3), Lab("paper", n_targets=3)
    batch = sliced.begin_rest()
    slices = 1
    while not batch.advance(until=0.0):  # a deadline already passed: one control step per call
        slices += 1
    assert slices == len(sliced.setup.cmps[0].phi) + 1  # one per control step, and one to collect the executions
    sliced.finish_rest(batch)
    run_rest(whole)
    for a, b in zip(sliced.setup.cmps, whole.setup.cmps):
        np.testing.assert_array_equal(a.tp.w, b.tp.w)
    assert sliced.history.view()[0].mean_rms_error_m == whole.history.view()[0].mean_rms_error_m


@pytest.mark.parametrize(
    "change",
    [
        lambda lab: lab.reset_learning(),
        lambda lab: lab.move_target(1, (1.8, 1.2)),
        lambda lab: lab.set_targets([(1.8, 1.2), (0.4, 1.1)], None),
        lambda lab: lab.load_preset("paper"),
    ],
    ids=["reset", "move-target", "new-targets", "preset"],
)
def test_a_batch_is_dropped_unlearned_when_its_cmps_change_under_way(change):
    """A reset or new targets/DMPs between two slices: finish_rest learns nothing and returns None."""
    from app.engine.lab import Lab

    lab = Lab("paper", n_targets=2)
    batch = lab.begin_rest()
    batch.advance(until=0.0)
    change(lab)
    w = [c.tp.w.copy() for c in lab.setup.cmps]
    batch.advance(until=float("inf"))
    assert lab.finish_rest(batch) is None
    assert lab.iteration == 0 and lab.cursor == 0 and len(lab.history) == 0
    assert all(np.array_equal(c.tp.w, wc) for c, wc in zip(lab.setup.cmps, w))


def test_a_gain_change_under_way_is_learned_from_and_applies_to_the_next_batch():
    """Gains changed between two slices: the batch finishes with its old gains and is learned from."""
    from app.engine.lab import Lab

    changed, plain = Lab("paper", n_targets=2), Lab("paper", n_targets=2)
    batch = changed.begin_rest()
    batch.advance(until=0.0)
    changed.configure(GainsChange(kd=35.0))
    batch.advance(until=float("inf"))
    assert changed.finish_rest(batch) is not None
    run_rest(plain)
    assert changed.iteration == plain.iteration == 1
    for a, b in zip(changed.setup.cmps, plain.setup.cmps):
        np.testing.assert_array_equal(a.tp.w, b.tp.w)  # the executions ran with the old Kd
    assert changed.setup.gains.kd == 35.0 and next(iter(changed.setup.cmps)).params.gains.kd == 35.0


def _gated_batches(engine, monkeypatch, begun: list | None = None):
    """Make the engine's fast-pace batches stall after their first control step until released;
    each batch begun is appended to ``begun``."""
    import threading

    started, released = threading.Event(), threading.Event()
    begin = engine._lab.begin_rest

    def gated_begin():
        batch = begin()
        if batch is None:
            return None
        if begun is not None:
            begun.append(batch)
        steps = batch.steps

        def gated():
            k = next(steps)
            started.set()
            while not released.is_set():
                yield k  # no progress, but the engine keeps slicing and serving commands
                time.sleep(0.001)
            yield k
            return (yield from steps)

        batch.steps = gated()
        return batch

    monkeypatch.setattr(engine._lab, "begin_rest", gated_begin)
    return started, released


def test_fast_pace_applies_a_command_while_an_iteration_is_under_way(engine, monkeypatch):
    """A gain change sent mid-iteration is applied (and answered) before the iteration ends."""
    started, released = _gated_batches(engine, monkeypatch)
    engine.call(c.Start())
    assert started.wait(10)
    engine.call(c.Configure(gains=GainsChange(kd=30.0)), timeout=5.0)  # answered while stalled
    s = engine.snapshot()
    assert s.gains.kd == 30.0 and s.iteration == 0 and s.status == "learning"
    released.set()
    assert wait_for(engine, lambda s: s.iteration >= 1).history[0].diverged is False


def test_a_reset_mid_iteration_drops_the_executions_under_way(engine, monkeypatch):
    """Reset while a batch is under way: the batch runs to its end when learning resumes, but it is
    not learned from; a new batch executes the iteration that the next step completes."""
    begun: list = []
    started, released = _gated_batches(engine, monkeypatch, begun)
    engine.call(c.Start())
    assert started.wait(10)
    engine.call(c.Reset("tp"), timeout=5.0)
    s = engine.snapshot()
    assert s.status == "idle" and s.iteration == 0 and len(s.history) == 0
    assert not np.any(engine.call(c.ExportCMP(0))["tp"]["w"])
    released.set()
    assert engine.call(c.Step()) == 1  # the step first finishes the batch of before the reset
    assert len(begun) == 2 and begun[0].executions is not None  # that one ran out, and a new one was learned
    assert len(engine.snapshot().history) == 1


def test_an_async_wait_that_times_out_leaves_the_command_to_complete(engine, monkeypatch):
    """call_async's timeout ends only the wait: the step still completes and the engine stays well."""
    import asyncio
    from concurrent.futures import TimeoutError as FutureTimeout

    started, released = _gated_batches(engine, monkeypatch)
    with pytest.raises(FutureTimeout):
        asyncio.run(engine.call_async(c.Step(), timeout=0.2))
    assert started.wait(10)  # the step runs on (under load it may begin after the wait timed out)
    released.set()
    s = wait_for(engine, lambda s: s.iteration == 1 and s.status == "paused")
    assert s.error is None and engine.alive
    assert asyncio.run(engine.call_async(c.Configure(gains=GainsChange(kd=21.0)))) is None
    assert engine.snapshot().gains.kd == 21.0


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="per-thread niceness is Linux's")
def test_the_engine_thread_gives_way_to_the_server_threads(engine):
    """The engine thread runs engine_nice steps below the thread that started it (only it)."""
    import os
    import threading

    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert FAST.engine_nice > 0
    engine.call(c.Pause())  # the thread is in its loop
    assert os.getpriority(os.PRIO_PROCESS, engine._thread.native_id) == min(19, base + FAST.engine_nice)
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base


def test_reading_a_cmp_publishes_no_new_snapshot(engine):
    """ExportCMP and PrepareWallExperiment change nothing, so the snapshot version stays; a write bumps it."""
    v = engine.snapshot().version
    engine.call(c.ExportCMP(0))
    engine.call(c.PrepareWallExperiment(None))
    assert engine.snapshot().version == v
    engine.call(c.Configure(gains=GainsChange(kd=22.0)))
    assert engine.snapshot().version > v
