"""The engine with the Generalise switch: a dragged target starts from the CMP predicted from the
database (its first execution far better than from zero TPs), the model is fitted once per change of
the task's rows, failures are visible state and the thread lives on."""

from __future__ import annotations

import numpy as np
import pytest
from support import fast, poll
from test_database_api import FAR, ITERATIONS, MID

from app.engine import commands as c
from app.engine.changes import GainsChange
from app.engine.engine import Engine
from app.store.lab_database import LabDatabase


@pytest.fixture
def lab(tmp_path):
    """An engine of the paper's 8 targets with a database filled after 12 iterations, the switch off."""
    db = LabDatabase(tmp_path / "cmps.sqlite")
    engine = Engine(fast(n_targets=8), predictor=db)
    engine.start()
    for _ in range(ITERATIONS):
        engine.call(c.Step())
    rows, _ = db.add_learned(engine.call(c.ExportLearned()))
    assert len(rows) == 8
    yield engine, db
    engine.stop()
    db.close()


def first_error(engine: Engine, j: int) -> float:
    """The RMS error [m] of target j's execution in the next iteration."""
    it = engine.call(c.Step())
    return engine.snapshot().archive[it][j].rms_error


def test_a_dragged_target_starts_from_the_prediction_far_below_zero_tp(lab):
    """Generalise on, target 0 dragged between two stored targets: its first execution tracks within
    5 mm, more than 20x better than the same target from zero TPs, and learning goes on from there
    below 1 mm, where learning from zero TPs needs more than 4 iterations."""
    engine, db = lab
    engine.call(c.Configure(generalise=True))
    engine.call(c.MoveTarget(0, tuple(MID)))
    s = engine.snapshot()
    assert s.generalise and s.generalised[0] is not None and s.generalised[0].rows == 8
    assert "generalise: target 0 starts from the CMP predicted from 8 stored CMPs" in s.notice
    assert s.torques is not None and s.torques.predicted is not None  # the plot shows the prediction at once
    predicted = first_error(engine, 0)
    learned = [first_error(engine, 0) for _ in range(4)]
    engine.call(c.Configure(generalise=False))
    engine.call(c.Reset("tp"))
    from_zero = [first_error(engine, 0) for _ in range(4)]
    zero = from_zero[0]
    assert predicted < 5e-3 and predicted < zero / 20, (predicted, zero)
    # learning goes on from there without losing it: below 1 mm (the level) from the first
    # try on, where the same target from zero TPs is not there after 4 iterations
    assert max([predicted, *learned]) < 1e-3 < min(from_zero), (predicted, learned, from_zero)
    print(f"\nfirst try at {MID}: predicted {predicted * 1e3:.2f} mm, zero TP {zero * 1e3:.1f} mm, then {learned}")


def test_the_model_is_fitted_once_per_change_of_the_task_s_rows(lab):
    """Drags reuse the fitted model; a write to the database refits it once; rows of another task
    (other gains) do not make the lab's prediction use them."""
    engine, db = lab
    engine.call(c.Configure(generalise=True))
    engine.call(c.MoveTarget(0, tuple(MID)))
    fits = db.fits
    engine.call(c.MoveTarget(1, (MID[0], MID[1] + 0.05)))
    engine.call(c.MoveTarget(0, (MID[0] + 0.02, MID[1])))
    assert db.fits == fits
    engine.call(c.Step())
    db.add_learned(engine.call(c.ExportLearned()))  # 8 more rows of the task (each has learned once since)
    engine.call(c.MoveTarget(2, (MID[0], MID[1] + 0.1)))
    assert db.fits == fits + 1 and engine.snapshot().generalised[2].rows == 16
    engine.call(c.Configure(gains=GainsChange(kp=120.0)))  # another task: none of its rows are stored
    engine.call(c.MoveTarget(3, (MID[0], MID[1] - 0.05)))
    s = engine.snapshot()
    assert s.generalised[3] is None and "none learned with the lab's gains" in s.notice


def test_a_drag_that_cannot_be_predicted_moves_keeps_its_tp_and_says_why(lab):
    """Too far outside the database: the target moves, keeps its TP as without the switch, the
    notice says why, the engine keeps running."""
    engine, _ = lab
    engine.call(c.Configure(generalise=True))
    kept = engine.call(c.ExportCMP(4))["tp"]["w"]
    engine.call(c.MoveTarget(4, tuple(FAR)))
    s = engine.snapshot()
    assert s.targets[4] == tuple(FAR) and s.generalised[4] is None
    assert "generalise: target 4 not predicted" in s.notice and "too far outside the database" in s.notice
    assert engine.call(c.ExportCMP(4))["tp"]["w"] == kept
    engine.call(c.Step())
    assert engine.alive and engine.snapshot().status == "paused" and engine.snapshot().error is None


def test_generalise_without_a_database_is_refused():
    """An engine without a database refuses the switch with the reason; nothing else changes."""
    engine = Engine(fast())
    engine.start()
    try:
        with pytest.raises(ValueError, match="generalise needs the CMP database"):
            engine.call(c.Configure(generalise=True, speed=2.0))
        assert engine.snapshot().generalise is False and engine.snapshot().speed != 2.0
    finally:
        engine.stop()


def test_the_predicted_band_follows_the_target_until_it_is_moved_without_a_prediction(lab):
    """The active target's TP curves carry the prediction's mean and std while its CMP is the
    predicted one (learning included), and lose them when it is dragged with the switch off."""
    engine, _ = lab
    engine.call(c.Configure(generalise=True))
    engine.call(c.MoveTarget(0, tuple(MID)))
    engine.call(c.Step())
    tq = engine.snapshot().torques
    assert tq.predicted is not None and tq.predicted_std.shape == tq.current.shape
    assert np.all(tq.predicted_std > 0)
    engine.call(c.Configure(generalise=False))
    engine.call(c.MoveTarget(0, (MID[0] + 0.02, MID[1])))
    engine.call(c.Step())
    assert engine.snapshot().torques.predicted is None and engine.snapshot().generalised[0] is None


def test_fits_queued_behind_a_later_write_are_skipped(lab):
    """Writes in a row each queue a background fit; those a later write superseded are skipped (one
    fit, of the latest rows), and a prediction made meanwhile gets the latest model."""
    import threading

    engine, db = lab
    export = engine.call(c.ExportLearned())
    db.predict(engine.snapshot().task, MID)  # the fill's own fit is done
    hold = threading.Event()
    db._pool.submit(hold.wait, 30)  # the worker is busy: the next fits queue behind it
    fits = db.fits
    for _ in range(3):
        db.add_learned(export)
    hold.set()
    p = db.predict(engine.snapshot().task, MID)
    assert p.rows == 32 and db.fits == fits + 1


def test_the_engine_does_not_wait_for_a_slow_fit(lab):
    """A fit that takes longer than ENGINE_WAIT (here: the worker held busy) does not hold the engine:
    the drag moves with its TP kept and the notice says the model is still being fitted; once the
    fit is done the next drag is predicted."""
    import threading

    engine, db = lab
    engine.call(c.Configure(generalise=True))
    db.predict(engine.snapshot().task, MID)
    hold = threading.Event()
    db._pool.submit(hold.wait, 30)
    db.add_learned(engine.call(c.ExportLearned()))  # its fit queues behind the held worker
    engine.call(c.MoveTarget(0, tuple(MID)))  # answered while the worker is still held: no prediction yet
    s = engine.snapshot()
    assert s.generalised[0] is None and "still being fitted" in s.notice
    hold.set()
    poll(lambda: engine.call(c.MoveTarget(1, (MID[0], MID[1] + 0.05))) or engine.snapshot().generalised[1])
    assert engine.snapshot().generalised[1].rows == 16
