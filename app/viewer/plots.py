"""Live uPlot charts: tracking error per iteration (log), the active target's TP of each joint
(now, in the last execution, and the RNEA ideal), and the contact force over time.

Created once; updated by assigning ``handle.data`` (at most a few times per second).
"""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as up

from app.engine.snapshot import Playback, Snapshot, TorqueCurves
from cmp.simulation import Execution

JOINT_COLORS = ("#3465a4", "#cc3333", "#2e8b57", "#9b59b6", "#e67e22", "#16a085")


LINEAR = {"x": up.Scale(time=False)}
# Legends show the series' names, not "--" waiting for the cursor to hover a value.
LEGEND = up.Legend(show=True, live=False)
# Whole iterations only: no tick at 1.5.
ITERATION_INCRS = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0)
DECADES = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)  # [mm], ticks of the log error axis


def _nan(n: int = 1) -> np.ndarray:
    return np.full(n, np.nan)


class Plots:
    """The chart handles and how they follow a snapshot."""

    def __init__(self, server: viser.ViserServer, n_joints: int):
        gui = server.gui
        with gui.add_folder("Plots"):
            self.error = gui.add_uplot(
                (np.zeros(1), _nan(), _nan()),
                (
                    up.Series(label="iteration"),
                    up.Series(label="mean RMS [mm]", stroke="#3465a4", width=2),
                    up.Series(label="max [mm]", stroke="#bbbbbb", width=1),
                ),
                title="Tracking error per iteration",
                scales={"x": up.Scale(time=False), "y": up.Scale(distr=3, log=10)},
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
                scales=LINEAR,
            )
            self.tp = []
            for i in range(n_joints):
                col = JOINT_COLORS[i % len(JOINT_COLORS)]
                self.tp.append(
                    gui.add_uplot(
                        (np.zeros(1), _nan(), _nan(), _nan()),
                        (
                            up.Series(label="t [s]"),
                            up.Series(label="TP now", stroke=col, width=2),
                            up.Series(label="previous", stroke=col, width=1, dash=(4, 4)),
                            up.Series(label="RNEA ideal", stroke="#222222", width=1),
                        ),
                        title=f"TP of joint {i + 1} [N m], active target",
                        legend=LEGEND,
                        aspect=2.0,
                        scales=LINEAR,
                    )
                )
        self.forget()

    def forget(self) -> None:
        """Send every chart's data again at the next update."""
        self._hist_len = -1
        self._torques: TorqueCurves | None = None
        self._force_ex: Execution | None = None

    def update(self, s: Snapshot, playback: Playback | None) -> None:
        """Reassign the data of the charts whose inputs changed."""
        if len(s.history) != self._hist_len:
            self._hist_len = len(s.history)
            if s.history:
                it = np.array([h.iteration for h in s.history], float)
                self.error.data = (
                    it,
                    np.array([h.mean_rms_error_m for h in s.history]) * 1e3,
                    np.array([h.max_error_m for h in s.history]) * 1e3,
                )
            else:
                self.error.data = (np.zeros(1), _nan(), _nan())
        if s.torques is not self._torques:
            self._torques = tq = s.torques
            for i, h in enumerate(self.tp):
                if tq is None:
                    h.data = (np.zeros(1), _nan(), _nan(), _nan())
                    continue
                prev = tq.previous[:, i] if tq.previous is not None else _nan(len(tq.t))
                ideal = tq.ideal[:, i] if tq.ideal is not None else _nan(len(tq.t))
                k = min(len(tq.t), len(prev), len(ideal))
                h.data = (tq.t[:k], tq.current[:k, i], prev[:k], ideal[:k])
        ex = playback.execution if playback is not None else None
        if ex is not self._force_ex:
            self._force_ex = ex
            if ex is None:
                self.force.data = (np.zeros(1), _nan())
            else:
                self.force.data = (ex.t, np.linalg.norm(ex.force, axis=1))
