"""Live uPlot charts: tracking error per iteration (log), the active target's TP of each joint
(now, in the last execution, the RNEA ideal, and for a target whose CMP was predicted from the
database the prediction with its band, mean +- 2 std), and the contact force over time.

Created once; updated by assigning ``handle.data`` (at most a few times per second).
"""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as up

from app.engine.generalise import BAND_SIGMAS
from app.engine.history import EMPTY, MAX, MEAN, HistoryView, buckets
from app.engine.snapshot import EVENT_KINDS, EventKind, LabEvent, Playback, Snapshot, TorqueCurves
from cmp.execution import Execution

MAX_POINTS = 2000  # [-], the most points of the error chart (a long run is downsampled to these)
JOINT_COLORS = ("#3465a4", "#cc3333", "#2e8b57", "#9b59b6", "#e67e22", "#16a085")


LINEAR = {"x": up.Scale(time=False)}
# A chart with nothing to show gets these fixed frames: uPlot otherwise keeps the axes of the data
# it showed last (after a reset, the old iterations and torques), as a new chart has none.
EMPTY_LINEAR = {"x": up.Scale(time=False, auto=False, range=(0.0, 2.0)), "y": up.Scale(auto=False, range=(-1.0, 1.0))}
# The least pixels between y labels: small enough that a low chart still has two (uPlot's 30 left a
# joint's TP, in about 90 px, with a single "0").
Y_SPACE = 16
TOP_ROOM = (10, 12, 0, 0)  # [px] above the chart, so that the top y label is not cut in half
# Legends show the series' names, not "--" waiting for the cursor to hover a value.
LEGEND = up.Legend(show=True, live=False)
# Whole iterations only: no tick at 1.5.
ITERATION_INCRS = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0)
DECADES = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)  # [mm], ticks of the log error axis
# The error axis is fixed to the decades, so that every one is labelled inside the chart (uPlot
# draws fixed splits even outside its range) and the frame does not jump as errors fall.
ERROR_RANGE = (DECADES[0], DECADES[-1])  # [mm]
# The markers have a linear scale of their own, 0 at the bottom of the chart and 1 at its top,
# without an axis: on the log scale uPlot draws a NaN (no event) at the bottom edge.
LANES = up.Scale(auto=False, range=(0.0, 1.0))
LOG_ERROR = {
    "x": up.Scale(time=False),
    "y": up.Scale(distr=3, log=10, auto=False, range=ERROR_RANGE),
    "events": LANES,
}
EMPTY_ERROR = {**LOG_ERROR, "x": up.Scale(time=False, auto=False, range=(0.0, 10.0))}


def error_scales(last_iteration: float) -> dict:
    """The error chart's frame for a run that has reached ``last_iteration``: x from 1 to it over
    the first ten iterations, then to the next of ITERATION_INCRS's round numbers (20, 50, 100,
    ...) at or above it.

    A fixed x range, not uPlot's auto-range: viser's client keeps an auto-ranged x scale at the
    *relative* bounds it had before each data push, so a chart first drawn with a single point
    (the first iteration) could keep a frame ending at iteration 1 while the data grew past it (seen
    on the Panda's heavier page). A fixed range also stops the axis from moving every iteration;
    past ten iterations the chart is rebuilt only when the run crosses a round number.
    """
    top = last_iteration if last_iteration <= 10 else next((x for x in ITERATION_INCRS if x >= last_iteration), None)
    if top is None:  # past the last round number: the next multiple of it
        top = ITERATION_INCRS[-1] * np.ceil(last_iteration / ITERATION_INCRS[-1])
    return {**LOG_ERROR, "x": up.Scale(time=False, auto=False, range=(1.0, float(max(top, 2.0))))}


# One marker series per kind of event (wall on and off share one), in a lane of its own near the
# top of the error chart, at the first iteration that met the change: points only, no line.
MARKERS: dict[str, tuple[str, float, tuple[EventKind, ...]]] = {  # legend label: (colour, lane [-], kinds)
    "inertia bump": ("#e67e22", 0.96, ("inertia bump",)),
    "wall on/off": ("#8e44ad", 0.88, ("wall on", "wall off")),
    "new demonstration": ("#16a085", 0.80, ("demonstration",)),
    "reset": ("#c0392b", 0.72, ("reset",)),
}
MARKER_POINTS = up.Series_Points(show=True, size=9)
BAND_FILL = "#f5a62333"  # the predicted TP's band: mean +- BAND_SIGMAS std
BAND = (up.Band(series=(5, 6), fill=BAND_FILL),)
EMPTY_TP = (np.zeros(1), *(np.full(1, np.nan) for _ in range(6)))  # in its fixed empty frame
NOT_SHOWN = (True, True, False)  # previous and ideal drawn, no prediction
assert {k for *_, kinds in MARKERS.values() for k in kinds} == set(EVENT_KINDS)


def error_plot_data(
    history: HistoryView, events: tuple[LabEvent, ...], max_points: int = MAX_POINTS
) -> tuple[np.ndarray, ...]:
    """The error chart's columns: iteration, mean RMS [mm], max [mm], then one per MARKERS entry.

    At most ``max_points`` points whatever the run's length: beyond that, buckets of consecutive
    iterations (:func:`app.engine.history.buckets`) drawn at their last iteration, with their
    mean RMS and their largest error, so a spike stays visible. An event after k completed
    iterations is marked at iteration k + 1, the first that met it (at the bucket holding it), in
    its kind's lane (not drawn before that iteration is complete).
    """
    if not len(history):
        return (np.zeros(1), _nan(), _nan(), *(_nan() for _ in MARKERS))
    b = buckets(history, 0, max_points)
    it = b.last.astype(float)
    cols = [it, b.values[:, MEAN] * 1e3, b.values[:, MAX] * 1e3]
    for _, lane, kinds in MARKERS.values():
        met = np.array([e.iteration + 1 for e in events if e.kind in kinds and e.iteration < history.n], int)
        at = np.zeros(len(it), bool)
        at[(met - 1) // b.size] = True  # the bucket of iteration met
        cols.append(np.where(at, lane, np.nan))
    return tuple(cols)


def tp_series(col: str, shown: tuple[bool, ...]) -> tuple[up.Series, ...]:
    """A TP chart's series; ``shown``: whether previous, RNEA ideal and the prediction (mean and its
    band's edges) are drawn."""
    prev, ideal, pred = shown
    band = "#f5a623aa"
    return (
        up.Series(label="t [s]"),
        up.Series(label="TP now", stroke=col, width=2),
        up.Series(label="previous", stroke=col, width=1, dash=(4, 4), show=prev),
        up.Series(label="RNEA ideal", stroke="#222222", width=1, show=ideal),
        up.Series(label="predicted", stroke="#e67e22", width=1, dash=(2, 3), show=pred),
        up.Series(label=f"+{BAND_SIGMAS:g}σ", stroke=band, width=1, show=pred),
        up.Series(label=f"−{BAND_SIGMAS:g}σ", stroke=band, width=1, show=pred),
    )


def tp_plot_data(tq: TorqueCurves, i: int) -> tuple[tuple[np.ndarray, ...], tuple[bool, ...]]:
    """Joint i's TP chart columns, t [s], TP now, previous, RNEA ideal, and the prediction's mean and
    its band's edges (mean +- BAND_SIGMAS std) [N m], and which of the optional ones there are
    (previous, ideal, prediction). A column there is not repeats TP now, hidden: uPlot ranges its
    axis over every value, and one NaN leaves the whole chart undrawn."""
    now = tq.current[:, i]
    prev = tq.previous[:, i] if tq.previous is not None else now
    ideal = tq.ideal[:, i] if tq.ideal is not None else now
    if tq.predicted is not None and tq.predicted_std is not None:
        mean, std = tq.predicted[:, i], tq.predicted_std[:, i]
        pred = (mean, mean + BAND_SIGMAS * std, mean - BAND_SIGMAS * std)
    else:
        pred = (now, now, now)
    cols = (tq.t, now, prev, ideal, *pred)
    k = min(len(col) for col in cols)
    shown = (tq.previous is not None, tq.ideal is not None, tq.predicted is not None)
    return tuple(col[:k] for col in cols), shown


def _nan(n: int = 1) -> np.ndarray:
    return np.full(n, np.nan)


def _show(h: viser.GuiUplotHandle, data: tuple[np.ndarray, ...], scales: dict, empty: dict) -> None:
    """Assign a chart's data, in its fixed empty frame when no value is finite."""
    frame = scales if any(np.isfinite(col).any() for col in data[1:]) else empty
    if h.scales != frame:
        h.scales = frame  # uPlot builds the chart anew: no axis of the data it showed before stays
    h.data = data


class Plots:
    """The chart handles and how they follow a snapshot."""

    def __init__(self, server: viser.ViserServer, n_joints: int):
        gui = server.gui
        with gui.add_folder("Plots"):
            self.error = gui.add_uplot(
                error_plot_data(EMPTY, ()),
                (
                    up.Series(label="iteration"),
                    up.Series(label="mean RMS [mm]", stroke="#3465a4", width=2),
                    up.Series(label="max [mm]", stroke="#bbbbbb", width=1),
                    *(
                        up.Series(
                            label=label, scale="events", stroke=col, width=0, points=MARKER_POINTS | {"fill": col}
                        )
                        for label, (col, *_) in MARKERS.items()
                    ),
                ),
                title="Tracking error per iteration",
                scales=LOG_ERROR,  # the first update frames it (see _show)
                axes=(
                    up.Axis(label="iteration", incrs=ITERATION_INCRS),
                    # space: the least pixels between labels; small enough that every decade is labelled.
                    up.Axis(label="mm", size=56, splits=DECADES, space=8),
                ),
                legend=LEGEND,
                padding=(14, 12, 0, 0),  # room above the top decade's label, which was cut off
                aspect=1.6,
            )
            self.force = gui.add_uplot(
                (np.zeros(1), _nan()),
                (up.Series(label="t [s]"), up.Series(label="|F| [N]", stroke="#d62728", width=2, fill="#d6272822")),
                title="Contact force (latest execution)",
                legend=LEGEND,
                aspect=2.4,
                scales=LINEAR,  # the first update frames it (see _show)
                axes=(up.Axis(), up.Axis(space=Y_SPACE)),
                padding=TOP_ROOM,
            )
            self.tp = []
            self._tp_shown: list[tuple[bool, ...]] = []  # each TP chart's optional series shown now
            for i in range(n_joints):
                col = JOINT_COLORS[i % len(JOINT_COLORS)]
                self.tp.append(
                    gui.add_uplot(
                        EMPTY_TP,
                        tp_series(col, NOT_SHOWN),
                        bands=None,  # the band only while there is a prediction (update)
                        title=f"TP of joint {i + 1} [N m], active target",
                        legend=LEGEND,
                        aspect=2.0,
                        scales=LINEAR,  # the first update frames it (see _show)
                        axes=(up.Axis(), up.Axis(space=Y_SPACE)),
                        padding=TOP_ROOM,
                    )
                )
                self._tp_shown.append(NOT_SHOWN)
        self.forget()

    def forget(self) -> None:
        """Send every chart's data again at the next update."""
        self._errors_seen: tuple[int, tuple[LabEvent, ...]] | None = None
        self._torques: TorqueCurves | None = None
        self._force_ex: Execution | None = None

    def update(self, s: Snapshot, playback: Playback | None) -> None:
        """Reassign the data of the charts whose inputs changed."""
        if (len(s.history), s.events) != self._errors_seen:
            self._errors_seen = (len(s.history), s.events)  # O(iterations) numpy, a few times a second at most
            data = error_plot_data(s.history, s.events)
            _show(self.error, data, error_scales(float(data[0][-1])), EMPTY_ERROR)
        for i, h in enumerate(self.tp):  # the robot's joints' charts (a switch changes how many)
            if h.visible != (i < s.robot.joints):
                h.visible = i < s.robot.joints
        if s.torques is not self._torques:
            self._torques = tq = s.torques
            for i, h in enumerate(self.tp[: s.robot.joints]):
                data, shown = (EMPTY_TP, NOT_SHOWN) if tq is None else tp_plot_data(tq, i)
                if self._tp_shown[i] != shown:  # rare: a prediction comes or goes
                    self._tp_shown[i] = shown
                    h.series = tp_series(JOINT_COLORS[i % len(JOINT_COLORS)], shown)
                    h.bands = BAND if shown[2] else None
                _show(h, data, LINEAR, EMPTY_LINEAR)
        ex = playback.execution if playback is not None else None
        if ex is not self._force_ex:
            self._force_ex = ex
            data = (np.zeros(1), _nan()) if ex is None else (ex.t, np.linalg.norm(ex.force, axis=1))
            _show(self.force, data, LINEAR, EMPTY_LINEAR)
