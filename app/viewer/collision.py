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
    """t [s] and |F| [N] of the CMP and the high-gain runs on one time grid (they use different
    steps); the high-gain curve is NaN (not drawn) when there is no baseline."""
    cmp_, hg = result["cmp"], result["high_gain"]
    runs = [cmp_] if hg is None else [cmp_, hg]
    t = np.linspace(0.0, max(r["t"][-1] for r in runs), PLOT_POINTS)
    curves = [np.interp(t, r["t"], np.linalg.norm(np.asarray(r["force"]), axis=1)) for r in runs]
    return t, curves[0], curves[1] if hg is not None else np.full(PLOT_POINTS, np.nan)


def describe(result: dict[str, Any]) -> str:
    """The panel's text: what was run on (target 0-based, as in the API), the result, the warnings."""
    k, r, g = result["conditions"], result["conditions"]["robot"], result["conditions"]["gains"]
    head = (
        f"Target {k['target']} (as the API counts, from 0), TP after iteration {k['iteration']}; "
        f"inertia ×{r['inertia_scale']:g}, mass ×{r['mass_scale']:g}, gravity {'on' if r['gravity'] else 'off'}, "
        f"your Kp {g['kp']:g}, Kd {g['kd']:g}."
    )
    cmp_, hg = result["cmp"], result["high_gain"]
    if hg is None:
        body = f"Impulse **CMP {cmp_['impulse_Ns']:.2f} N s**. {result['baseline_error']}"
    else:
        body = (
            f"Impulse **CMP {cmp_['impulse_Ns']:.2f} N s** vs **high gain {hg['impulse_Ns']:.2f} N s** "
            f"(×{result['impulse_ratio']:.1f}); peak force {cmp_['max_force_N']:.0f} N vs {hg['max_force_N']:.0f} N "
            f"(baseline's own gains: Kp {hg['gains']['kp']:.3g}, Kd {hg['gains']['kd']:.3g})."
        )
    warn = "".join(f"\n\n⚠️ {w}." for w in result["warnings"])
    return f"{head}\n\n{body}{warn}"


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
        self.info.content = describe(result)
        self.plot.data = force_curves(result)
        self.plot.visible = True
        self.last = result
        return result
