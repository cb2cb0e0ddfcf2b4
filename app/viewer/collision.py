"""The Wall panel's collision test: the paper's Fig. 3 (right) on the lab's current CMP.

The button (for a tab that may change the lab) asks the engine for copies of the active target's
CMP (a command, like every other widget) and runs the experiment on the viewer's worker thread,
never in the engine's nor on viser's event loop; back on the loop it shows both impulses and the
contact force of the CMP and of the high-gain controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
import viser.uplot as up

from app.engine import commands as c
from app.engine.wall_experiment import WallTest, run_wall_experiment
from app.viewer.actions import Actions

PLOT_POINTS = 1000  # force samples drawn per curve


def force_curves(result: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t [s] and |F| [N] of the CMP and the high-gain runs on one time grid (they use different steps)."""
    cmp_, hg = result["cmp"], result["high_gain"]
    t_end = max(cmp_["t"][-1], hg["t"][-1])
    t = np.linspace(0.0, t_end, PLOT_POINTS)
    curves = [np.interp(t, r["t"], np.linalg.norm(np.asarray(r["force"]), axis=1)) for r in (cmp_, hg)]
    return t, curves[0], curves[1]


class CollisionTest:
    """Button, result text and force plot; created inside the Wall folder."""

    def __init__(self, server: viser.ViserServer, actions: Actions):
        gui = server.gui
        self.actions = actions
        self.button = gui.add_button(
            "Run collision test", icon=viser.Icon.PLAYER_PLAY, hint="CMP vs high gain against a wall across the path"
        )
        self.info = gui.add_markdown("A wall across the active target's path: CMP vs a high-gain controller.")
        self.plot = gui.add_uplot(
            (np.zeros(1), np.full(1, np.nan), np.full(1, np.nan)),
            (
                up.Series(label="t [s]"),
                up.Series(label="CMP |F| [N]", stroke="#2e8b57", width=2),
                up.Series(label="high gain |F| [N]", stroke="#d62728", width=1),
            ),
            title="Collision test: contact force",
            aspect=2.0,
            scales={"x": up.Scale(time=False)},
            visible=False,
        )
        self.last: dict[str, Any] | None = None
        self.button.on_click(actions.on_click(self.run))

    def _experiment(self) -> dict[str, Any]:  # on a worker thread: no viser here
        setup = self.actions.engine.call(c.PrepareWallExperiment())
        return run_wall_experiment(setup, WallTest())

    async def run(self) -> dict[str, Any] | None:
        """Run the test now (about a second on a worker); the result, or None if refused. On the loop."""
        self.button.disabled = True
        self.info.content = "Running the collision test…"
        try:
            result = await self.actions.loop.blocking(self._experiment)
        except Exception as exc:  # noqa: BLE001 - shown to the user instead
            self.info.content = f"Collision test not run: {exc}"
            return None
        finally:
            self.button.disabled = False
        cmp_, hg = result["cmp"], result["high_gain"]
        self.info.content = (
            f"Target {result['target'] + 1}: impulse **CMP {cmp_['impulse_Ns']:.2f} N s** vs "
            f"**high gain {hg['impulse_Ns']:.2f} N s** (×{result['impulse_ratio']:.1f}); "
            f"peak force {cmp_['max_force_N']:.0f} N vs {hg['max_force_N']:.0f} N."
        )
        self.plot.data = force_curves(result)
        self.plot.visible = True
        self.last = result
        return result
