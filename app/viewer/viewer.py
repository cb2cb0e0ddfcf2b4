"""The viser viewer: one server, one render loop reading engine snapshots at 20-30 Hz.

Scene handles (once per robot: a switch loads the new robot's meshes on a worker, then replaces the
old nodes) and GUI widgets are created once (:mod:`app.viewer.scene`, :mod:`app.viewer.gui`,
:mod:`app.viewer.plots`); the render loop only updates them, inside ``server.atomic()`` so that
each frame arrives whole. User actions (widgets, dragged targets, a taught path) become engine
commands (:mod:`app.viewer.actions`), refused for a tab that has not unlocked the lab when a
token is in force (:mod:`app.viewer.access`); a page of another site cannot connect at all
(:mod:`app.viewer.handshake`). The viewer holds no learning state. Every browser
tab sees the same shared scene.

After construction everything here runs on viser's event loop, the one thread that changes
the scene and the widgets (:mod:`app.viewer.loop` says why): the render loop is a task on it and
the callbacks are ``async``.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import logging
import threading
import time
from collections.abc import Callable, Coroutine
from concurrent.futures import Future
from typing import Any

import numpy as np
import viser

from app.engine import commands as c
from app.engine.engine import Engine
from app.engine.snapshot import Playback, Snapshot
from app.origins import Sites
from app.settings import Settings, resolve_token
from app.store.lab_database import LabDatabase, default_path
from app.viewer.access import ViewerAccess
from app.viewer.actions import Actions
from app.viewer.arm_drawing import RobotView, as3, robot_key, view_of
from app.viewer.database import DatabasePanel
from app.viewer.gui import Panels
from app.viewer.handshake import HandshakeGuard, guarded_viser_server
from app.viewer.library import LibraryPanel
from app.viewer.loop import ViewerLoop
from app.viewer.plots import Plots
from app.viewer.scene import Scene, camera_of
from cmp.robots import ROBOTS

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
    """The viser server and its render loop; ``start``/``stop`` from the app's lifespan.

    ``token``: what a tab must present to change the lab (the REST token; None: no token, every
    tab may act). Left out, it is resolved from the settings as the REST API does.
    """

    def __init__(
        self, engine: Engine, settings: Settings, token: str | None = None, database: LabDatabase | None = None
    ):
        self.engine, self.settings = engine, settings
        # The app's database (the engine's predictor's: one lock, one count of writes); a viewer
        # started alone (tests) opens the settings' own and closes it when it stops.
        self._own_database = database is None
        self.database = database if database is not None else LabDatabase(settings.database or default_path())
        self.token = token if token is not None else resolve_token(settings.host, settings.token)
        # Foreign Hosts and Origins are refused in the websocket handshake (app.viewer.handshake).
        self.guard = HandshakeGuard(Sites.of(settings.host, settings.allowed_hosts), settings.port)
        # viser prints a box of its own (its port only) when it starts; the lab's banner, printed
        # last (app.main.announce), gives both URLs, so viser's box is kept off the terminal.
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = guarded_viser_server(self.guard, settings.host, settings.viewer_port)
        self.port = self.server.get_port()
        self.frames = 0  # render-loop frames drawn so far (for benchmarks)
        self.draw_without_clients = False  # tests draw frames with no browser connected
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._render: Future | None = None
        self._dragging: set[int] = set()
        self._teach_path: list[tuple[float, ...]] = []
        self._version = -1
        self._idle = True
        self._resync = False
        self._last_plot = self._last_static = 0.0
        self._seen_resets = 0
        self.loop = ViewerLoop(self.server)
        self.access = ViewerAccess(self.server, self.token, on_refused=self.resync)
        self.actions = Actions(self.server, engine, self.access, self.loop)
        snap = engine.snapshot()
        self.server.gui.configure_theme(
            control_width="medium", show_logo=False, show_share_button=False, brand_color=(52, 101, 164)
        )
        self.server.gui.main_panel.dock_right()  # viser 1.1's replacement of control_layout="collapsible"
        view = view_of(snap)  # the first robot's meshes: once, before the lab serves
        self._aim_camera(view)
        self.scene = Scene(self.server, view, self._on_drag, self._on_teach)
        self._switching: asyncio.Future | None = None  # loading another robot's drawing
        # A TP chart per joint, for the robot with the most joints (the others' extra charts hidden).
        n = max(snap.robot.joints, *(len(p.ready) for p in ROBOTS.values()))
        self.plots: Plots  # created by Panels between its Learning and Gains folders, after the Database
        self.database_panel: DatabasePanel

        def make_plots() -> None:
            self.database_panel = DatabasePanel(self.server, self.actions, self.database)
            self.plots = Plots(self.server, n)

        self.panels = Panels(self.server, self.actions, after_learning=make_plots)
        self.panels.record.on_update(self.actions.on_local(self.panels.record, self._on_record))
        self.library = LibraryPanel(self.server, self.actions, self.database)

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        self._render = asyncio.run_coroutine_threadsafe(self._loop(), self.loop.loop)

    def stop(self) -> None:
        self._stop.set()
        if self._render is not None:
            try:
                self._render.result(5.0)
            except Exception:  # noqa: BLE001 - stopping anyway; the loop's errors are in last_error
                log.exception("viewer render loop did not stop cleanly")
        self.loop.close()
        self.server.stop()
        if self._own_database:
            self.database.close()

    def notify(self, title: str, body: str) -> None:
        """A short message in every connected browser (from any thread)."""
        self.actions.notify(title, body)

    def resync(self) -> None:
        """Write the engine's values into every widget and target again at the next frame (after a
        locked tab changed them). On the loop."""
        self._resync = True

    # --- render loop (a task on viser's event loop) -------------------------------------------------
    async def _loop(self) -> None:
        period = 1.0 / self.settings.viewer_rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if self._stop.is_set():
                break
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
        if self._resync:  # a locked tab moved widgets or targets: put the engine's values back now
            self._resync = False
            self._version, self._last_static = -1, 0.0
            self.scene.forget()
        snap = self.engine.snapshot()
        now = time.monotonic()
        pb = snap.playback
        drawn = robot_key(snap) == self.scene.view.key  # else the new robot's drawing is loading
        if not drawn and self._switching is None:
            self._switching = asyncio.ensure_future(self._switch_robot(snap))
        with self.server.atomic():
            if snap.version != self._version and now - self._last_static > 0.1:
                self._version, self._last_static = snap.version, now
                if drawn:
                    self.scene.ensure_targets(len(snap.targets))
                    self.scene.update_static(snap, self._dragging)
                self.panels.follow(snap)
                self.database_panel.follow(snap)
                self._end_recording_on_reset(snap.resets)
            if now - self._last_plot > 0.25:
                self._last_plot = now
                self.plots.update(snap, pb)
            if drawn:
                k = playback_step(pb, now) if pb is not None else 0
                self.scene.update_motion(pb, k, snap.rest_points, snap.rest_q)
        self.frames += 1

    # --- switching robots ------------------------------------------------------------------------
    async def _switch_robot(self, snap: Snapshot) -> None:
        """Draw the snapshot's robot: its meshes read on a worker (the Panda's take about half a
        second), then the old robot's nodes replaced, at one frame. On the loop."""
        view: RobotView | None = None
        try:
            view = await self.loop.blocking(view_of, snap)
        except Exception as exc:  # noqa: BLE001 - kept for inspection; the old drawing stays
            log.exception("robot %s not drawn", snap.robot.model)
            self.last_error = f"robot {snap.robot.model} not drawn: {exc}"
        try:
            if view is not None:
                with self.server.atomic():
                    self.scene.set_robot(view)
                    self._aim_camera(view)
                if view.error:
                    self.notify("Robot drawn without meshes", view.error)
                self._version, self._dragging = -1, set()
                self.panels.record.value = False  # type: ignore[misc]
        finally:
            self._switching = None

    def _aim_camera(self, view: RobotView) -> None:
        """The camera for this robot: in every open tab, and in tabs that open later."""
        position, look_at = camera_of(view)
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = position, look_at, (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            client.camera.position, client.camera.look_at = position, look_at

    def _end_recording_on_reset(self, resets: int) -> None:
        """A reset or a preset load ends a recording: Record unticked, its handle hidden. (Counted
        by the lab: a reset at iteration 0, or to the same preset, counts too.)"""
        reset, self._seen_resets = resets != self._seen_resets, resets
        if reset and self.panels.record.value:
            self.panels.record.value = False  # type: ignore[misc]
            self.scene.teach.visible = False
            self._teach_path = []

    # --- dragging targets ---------------------------------------------------------------------------
    # Drag and widget callbacks are ``async``: viser runs them on its event loop in the order the
    # browser sent the events (plain ``def`` callbacks run on a thread pool, possibly reordered, so
    # the end of a quick drag could reach the engine before its start). They only queue commands.
    # A locked tab's drag is refused at every phase; the target snaps back at the next frame.
    def _on_drag(self, j: int) -> Callable[[viser.TransformControlsEvent], Coroutine[Any, Any, None]]:
        async def callback(event: viser.TransformControlsEvent) -> None:
            if not self.access.allows(event):
                return
            if event.phase == "start":
                self._dragging.add(j)
                self._send(c.SetTargets(None, j))
            elif event.phase == "end":
                d = self.scene.view.d
                self._send(c.MoveTarget(j, tuple(float(x) for x in event.target.position[:d])))
                self._dragging.discard(j)
                self.scene.forget()  # redraw the targets even if the move was refused

        return callback

    def _send(self, command: c.Command) -> Future | None:
        return self.actions.send(command)

    # --- teaching by dragging -------------------------------------------------------------------------
    def _on_record(self, event: viser.GuiEvent | None = None) -> None:
        """Show the teach handle (at the active path's start) while Record is ticked."""
        snap = self.engine.snapshot()
        start = snap.desired[snap.active_target][0]
        self.scene.teach.position = as3(start)
        self.scene.teach.visible = bool(self.panels.record.value)

    async def _on_teach(self, event: viser.TransformControlsEvent) -> None:
        if not self.access.allows(event):  # a locked tab: nothing recorded, the handle goes back
            self._teach_path = []
            if event.phase == "end":
                self._on_record()
            return
        position = event.target.position[: self.scene.view.d]
        if event.phase == "start":
            self._teach_path = []
        self._teach_path.append((time.monotonic(), *map(float, position)))
        if event.phase != "end":
            return
        path = np.array(self._teach_path)
        self._teach_path = []
        self.learn_path(path)

    def _teach_text(self, text: str) -> None:
        self.loop.post(setattr, self.panels.teach_info, "content", text)

    def learn_path(self, path: np.ndarray) -> None:
        """Resample a timed path (rows t, x, y[, z]) at TEACH_DT and learn it as the active DMP (any thread)."""
        if len(path) < 3 or path[-1, 0] - path[0, 0] < 0.3:
            self._teach_text("Too short: drag for at least half a second.")
            return
        t = np.arange(path[0, 0], path[-1, 0], TEACH_DT)
        positions = np.stack([np.interp(t, path[:, 0], path[:, i]) for i in range(1, path.shape[1])], axis=1)
        reply = self._send(c.LearnDemonstration(TEACH_DT, tuple(map(tuple, positions))))
        if reply is None:
            return

        def done(f) -> None:  # on the engine thread
            if f.exception() is None:
                taught = f.result()
                self._teach_text(
                    f"Target {taught.target} learned a {len(positions) * TEACH_DT:.1f} s demonstration, "
                    f"{taught.feasibility.message()}. DMP fit error {taught.fit_error_m * 1e3:.1f} mm. "
                    "Start to learn its TP; *Undo demonstration* puts the previous path back."
                )
            else:
                self._teach_text(f"Not learned: {f.exception()}")

        reply.add_done_callback(done)
