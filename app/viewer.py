"""The viser viewer: one server, one render thread reading engine snapshots at 20-30 Hz.

Scene handles and GUI widgets are created once (:mod:`app.viewer_scene`, :mod:`app.viewer_gui`,
:mod:`app.viewer_plots`); the render loop only updates them, inside ``server.atomic()`` so that
each frame arrives whole. User actions (widgets, dragged targets, a taught path) become engine
commands; the viewer holds no learning state. Every browser tab sees the same shared scene.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Coroutine
from concurrent.futures import Future
from typing import Any

import numpy as np
import viser

from app import commands as c
from app.engine import Engine, EngineStopped
from app.library import Library
from app.settings import Settings
from app.snapshot import Playback
from app.viewer_gui import Panels
from app.viewer_library import LibraryPanel
from app.viewer_plots import Plots
from app.viewer_scene import Scene

log = logging.getLogger(__name__)
TEACH_DT = 0.01  # [s], resampling step of a dragged demonstration


def playback_step(pb: Playback, now: float) -> int:
    """Index of the step to show: real time x speed since the start (live), or looping (fast)."""
    K = len(pb.execution.t)
    dt = float(pb.execution.t[1] - pb.execution.t[0]) if K > 1 else 0.01
    if pb.started_at is None:
        return int(now / dt) % K
    return min(int((now - pb.started_at) * pb.speed / dt), K - 1)


class Viewer:
    """The viser server and its render thread; ``start``/``stop`` from the app's lifespan."""

    def __init__(self, engine: Engine, settings: Settings):
        self.engine, self.settings = engine, settings
        self.server = viser.ViserServer(host=settings.host, port=settings.viewer_port, verbose=False)
        self.port = self.server.get_port()
        self.frames = 0  # render-loop frames drawn so far (for benchmarks)
        self.draw_without_clients = False  # tests draw frames with no browser connected
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="cmp-viewer", daemon=True)
        self._dragging: set[int] = set()
        self._teach_lock = threading.Lock()
        self._teach_path: list[tuple[float, float, float]] = []
        self._version = -1
        self._idle = True
        self._last_plot = self._last_static = 0.0
        snap = engine.snapshot()
        self.server.gui.configure_theme(
            control_width="medium", show_logo=False, show_share_button=False, brand_color=(52, 101, 164)
        )
        self.server.gui.main_panel.dock_right()  # viser 1.1's replacement of control_layout="collapsible"
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = (1.0, -0.9, 3.3), (1.0, 1.25, 0.0), (0.0, 0.0, 1.0)
        self.scene = Scene(self.server, len(snap.rest_points) - 1)
        n = len(snap.rest_points) - 1
        self.plots: Plots  # created by Panels between its Learning and Gains folders

        def make_plots() -> None:
            self.plots = Plots(self.server, n)

        self.panels = Panels(self.server, engine, self.notify, after_learning=make_plots)
        self.panels.record.on_update(self._on_record)
        self.library = LibraryPanel(self.server, engine, Library(settings.library), self.notify)
        self.scene.teach.on_update(self._on_teach)

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.server.stop()

    def notify(self, title: str, body: str) -> None:
        """A short message in every connected browser."""
        for client in list(self.server.get_clients().values()):
            try:
                client.add_notification(title, body, auto_close_seconds=6.0, color="red")
            except Exception:  # noqa: BLE001 - a closing tab must not break the caller
                pass

    # --- render loop ------------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.settings.viewer_rate
        next_t = time.monotonic()
        while not self._stop.wait(max(0.0, next_t - time.monotonic())):
            next_t = max(next_t + period, time.monotonic() - period)
            try:
                self.frame()
                self.last_error = None
            except Exception as exc:  # noqa: BLE001 - keep drawing; the message is kept for inspection
                if self.last_error != str(exc):
                    log.exception("viewer frame failed")
                self.last_error = str(exc)

    def frame(self) -> None:
        """One update of the scene from the latest snapshot."""
        if not (self.draw_without_clients or self.server.get_clients()):  # nobody watching: no work
            self._idle = True
            return
        if self._idle:  # someone connected: send everything again
            self._idle = False
            self._version = -1
            self.scene.forget()
            self.plots.forget()
        snap = self.engine.snapshot()
        now = time.monotonic()
        pb = snap.playback
        with self.server.atomic():
            if snap.version != self._version and now - self._last_static > 0.1:
                self._version, self._last_static = snap.version, now
                self.scene.ensure_targets(len(snap.targets), self._on_drag)
                self.scene.update_static(snap, self._dragging)
                self.panels.follow(snap)
            if now - self._last_plot > 0.25:
                self._last_plot = now
                self.plots.update(snap, pb)
            k = playback_step(pb, now) if pb is not None else 0
            self.scene.update_motion(pb, k, snap.rest_points)
        self.frames += 1

    # --- dragging targets ---------------------------------------------------------------------------
    # Drag and widget callbacks are ``async``: viser runs them on its event loop in the order the
    # browser sent the events (plain ``def`` callbacks run on a thread pool, possibly reordered, so
    # the end of a quick drag could reach the engine before its start). They only queue commands.
    def _on_drag(self, j: int) -> Callable[[viser.TransformControlsEvent], Coroutine[Any, Any, None]]:
        async def callback(event: viser.TransformControlsEvent) -> None:
            if event.phase == "start":
                self._dragging.add(j)
                self._send(c.SetTargets(None, j))
            elif event.phase == "end":
                x, y, _ = event.target.position
                self._send(c.MoveTarget(j, (float(x), float(y))))
                self._dragging.discard(j)
                self.scene.forget()  # redraw the targets even if the move was refused

        return callback

    def _send(self, command: c.Command):
        try:
            reply = self.engine.submit(command)
        except EngineStopped as exc:
            self.notify("Engine stopped", str(exc))
            return None
        reply.add_done_callback(self._report)
        return reply

    def _report(self, reply: Future) -> None:
        exc = reply.exception()
        if exc is not None:
            self.notify("Not applied", str(exc))

    # --- teaching by dragging -------------------------------------------------------------------------
    def _on_record(self, event) -> None:
        snap = self.engine.snapshot()
        start = snap.desired[snap.active_target][0]
        self.scene.teach.position = (float(start[0]), float(start[1]), 0.0)
        self.scene.teach.visible = bool(self.panels.record.value)

    async def _on_teach(self, event: viser.TransformControlsEvent) -> None:
        x, y, _ = event.target.position
        with self._teach_lock:
            if event.phase == "start":
                self._teach_path = []
            self._teach_path.append((time.monotonic(), float(x), float(y)))
            if event.phase != "end":
                return
            path = np.array(self._teach_path)
            self._teach_path = []
        self.learn_path(path)

    def learn_path(self, path: np.ndarray) -> None:
        """Resample a timed path (rows t, x, y) at TEACH_DT and learn it as the active DMP."""
        if len(path) < 3 or path[-1, 0] - path[0, 0] < 0.3:
            self.panels.teach_info.content = "Too short: drag for at least half a second."
            return
        t = np.arange(path[0, 0], path[-1, 0], TEACH_DT)
        positions = np.stack([np.interp(t, path[:, 0], path[:, 1]), np.interp(t, path[:, 0], path[:, 2])], axis=1)
        reply = self._send(c.LearnDemonstration(TEACH_DT, tuple(map(tuple, positions))))
        if reply is None:
            return

        def done(f) -> None:
            if f.exception() is None:
                self.panels.teach_info.content = (
                    f"Learned a {len(positions) * TEACH_DT:.1f} s demonstration: "
                    f"DMP fit error {f.result() * 1e3:.1f} mm. Start to learn its TP."
                )
            else:
                self.panels.teach_info.content = f"Not learned: {f.exception()}"

        reply.add_done_callback(done)
