"""Events on the error plot: the engine records when the inertia was bumped, the wall went on or
off, a demonstration was learned or the lab was reset, and the viewer marks them at the first
iteration that met them."""

from __future__ import annotations

import numpy as np

from app.engine import commands as c
from app.engine.changes import WallChange
from app.engine.history import EMPTY, HistoryView
from app.engine.snapshot import HistoryEntry, LabEvent
from app.viewer.plots import MARKERS, error_plot_data


def entry(i: int, rms_mm: float) -> HistoryEntry:
    return HistoryEntry(i, rms_mm / 1e3, 2 * rms_mm / 1e3, (), False)


def test_a_fresh_lab_has_no_events(engine):
    """Nothing happened yet: no marker, not even a reset."""
    assert engine.snapshot().events == ()


def test_changes_are_recorded_with_the_iteration_they_followed(engine):
    """Two iterations, a bump, the wall on, one more, the wall off, a demonstration: each event
    carries the number of iterations complete when it happened."""
    engine.call(c.Step(), timeout=60)
    engine.call(c.Step(), timeout=60)
    engine.call(c.BumpInertia(5.0))
    engine.call(c.Configure(wall=WallChange(enabled=True)))
    engine.call(c.Configure(wall=WallChange(enabled=True)))  # already on: no event
    engine.call(c.Step(), timeout=60)
    engine.call(c.Configure(wall=WallChange(enabled=False)))
    s = np.linspace(0, 1, 100)
    path = np.stack([1.0 + 0.6 * s, 1.5 + 0.3 * np.sin(np.pi * s)], axis=1)
    engine.call(c.LearnDemonstration(0.01, tuple(map(tuple, path))))
    assert engine.snapshot().events == (
        LabEvent(2, "inertia bump"),
        LabEvent(2, "wall on"),
        LabEvent(3, "wall off"),
        LabEvent(3, "demonstration"),
    )


def test_a_reset_forgets_the_events_and_is_one_itself(engine):
    """After a reset the history starts again, and so do the events: with the reset at 0."""
    engine.call(c.Step(), timeout=60)
    engine.call(c.BumpInertia(2.0))
    engine.call(c.Reset(scope="tp"))
    s = engine.snapshot()
    assert s.iteration == 0 and s.events == (LabEvent(0, "reset"),)


def test_markers_sit_at_the_first_iteration_that_met_the_event_in_their_lane():
    """A bump after iteration 2 is marked at iteration 3 in the bump lane; an event that no
    iteration has met yet is not drawn; the error columns are the history's in mm."""
    history = HistoryView.of((entry(1, 100.0), entry(2, 50.0), entry(3, 120.0)))
    events = (LabEvent(0, "reset"), LabEvent(2, "inertia bump"), LabEvent(2, "wall on"), LabEvent(3, "wall off"))
    x, rms, worst, *marks = error_plot_data(history, events)
    assert x.tolist() == [1.0, 2.0, 3.0]
    assert rms.tolist() == [100.0, 50.0, 120.0] and worst.tolist() == [200.0, 100.0, 240.0]
    lanes = {label: lane for label, (_, lane, _) in MARKERS.items()}
    by_label = dict(zip(MARKERS, marks))
    assert np.isnan(by_label["inertia bump"][:2]).all() and by_label["inertia bump"][2] == lanes["inertia bump"]
    assert by_label["wall on/off"][2] == lanes["wall on/off"]  # wall off (after 3) is not met yet
    assert np.isnan(by_label["wall on/off"][:2]).all()
    assert by_label["reset"][0] == lanes["reset"] and np.isnan(by_label["reset"][1:]).all()
    assert np.isnan(by_label["new demonstration"]).all()
    assert len(set(lanes.values())) == len(lanes)  # two kinds at one iteration do not hide each other


def test_no_history_is_an_empty_chart_whatever_the_events():
    """Right after a reset: one x and no finite value, so the chart shows its empty frame."""
    x, *cols = error_plot_data(EMPTY, (LabEvent(0, "reset"),))
    assert len(x) == 1 and all(np.isnan(col).all() for col in cols)


def test_a_long_run_is_drawn_in_a_bounded_number_of_points_that_keep_its_spike_and_events():
    """50,000 iterations are at most 2000 points; the one iteration whose error jumps to 900 mm
    still shows as the max of its point, and a bump is marked at the point that holds it."""
    n = 50_000
    history = HistoryView.of([entry(i, 500.0 if i == 31_337 else 1.0) for i in range(1, n + 1)], details=10)
    x, rms, worst, *marks = error_plot_data(history, (LabEvent(40_000, "inertia bump"),))
    assert len(x) <= 2000 and x[-1] == n
    assert np.nanmax(worst) == 1000.0 and worst[np.searchsorted(x, 31_337)] == 1000.0
    bump = dict(zip(MARKERS, marks))["inertia bump"]
    assert np.isfinite(bump).sum() == 1 and x[np.isfinite(bump)][0] >= 40_001 > x[np.isfinite(bump).argmax() - 1]
