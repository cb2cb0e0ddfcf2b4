"""The engine: one thread that owns the lab, applies commands in order and publishes snapshots.

    routes / viewer callbacks --(frozen commands on a queue)--> engine thread --> Lab (mutable)
    routes / viewer  <--(immutable Snapshot, one reference swapped under a lock)-- engine thread

Live pace: learning advances one execution (one target) at a time; commands are applied between
two executions and while an execution plays back at real time x speed. Fast pace: the rest of an
iteration executes as one batch, a slice of a few milliseconds at a time, and commands are applied
between two slices, so a command waits milliseconds, not an iteration. A change of gains, robot
or wall applies from the next execution on (the ones under way finish as they began, like a real
arm's); a reset or a change of targets, DMP or CMP drops the executions under way unlearned, and
so does Pause.
With a :class:`Keeper` (``--state-file``), each snapshot of a completed iteration or of a change
is saved before it is published, on this thread (a fraction of a millisecond; see
:mod:`app.store.keeper`), so that nothing a reader saw is lost to a kill.
An exception in the engine becomes ``status == "error"`` with the message; a diverged iteration
(rolled back by the lab to its last good TP weights) becomes ``status == "diverged"`` with the
reason. Either way learning pauses and the thread keeps serving commands (Start or Reset recovers).
"""

from __future__ import annotations

import asyncio
import queue
import threading
import time
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import replace
from typing import Protocol

from app.engine import commands as c
from app.engine import lab_commands, serialize
from app.engine.batch import BatchInFlight
from app.engine.describe import snapshot_parts
from app.engine.errors import VALIDATION_ERRORS, EngineFault, EngineStopped
from app.engine.generalise import Predictor
from app.engine.lab import Lab
from app.engine.published import Published
from app.engine.snapshot import Playback, Snapshot
from app.engine.thread_priority import lower_thread_priority
from app.settings import Settings
from cmp.params import bounds_of

SPEED = bounds_of(Settings, "speed")  # [-], live pace: real time x speed
SLICE = 0.005  # [s], fast pace: simulation work between two looks at the command queue


class Keeper(Protocol):
    """Who keeps the lab on disk (:class:`app.store.keeper.StateKeeper`): called on the engine thread
    before a snapshot is published, so that what readers see is saved; ``config``: a command
    changed the lab (else only learning went on). It must be quick and must not raise."""

    def save(self, lab: Lab, snap: Snapshot, config: bool) -> None: ...


class Engine:
    """Owner of all mutable learning state; see the module docstring."""

    def __init__(self, settings: Settings | None = None, preset: str = "paper", predictor: Predictor | None = None):
        self.settings = settings or Settings()
        self._queue: queue.Queue[c.Command] = queue.Queue()
        st = self.settings
        self._lab = Lab(preset, st.n_targets, st.max_stored_iterations, st.history_details, st.robot_params())
        self._lab.predictor = predictor  # the CMP database's: the Generalise switch needs it
        self._running = False
        self._stepping: list[Future] = []
        self._batch: BatchInFlight | None = None  # fast pace: the executions under way
        self._pace, self._speed = self.settings.pace, self.settings.speed
        self._error: str | None = None
        self._error_kind = "error"  # the status while _error is set: "error" or "diverged"
        self._notice: str | None = None
        self._keeper: Keeper | None = None
        self._changed = False  # a command changed the lab since the last publication
        self._published = Published(self._build(None, version=1))
        self._thread = threading.Thread(target=self._run, name="cmp-engine", daemon=True)

    # --- the public, thread-safe side --------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the thread to finish and join it."""
        if self._thread.is_alive():
            self._queue.put(c.Shutdown())
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def snapshot(self) -> Snapshot:
        """The latest published snapshot (immutable)."""
        return self._published.snapshot()

    def bodies(self) -> serialize.Bodies:
        """The latest snapshot's REST bodies (JSON bytes made once per publication)."""
        return self._published.bodies()

    def submit(self, command: c.Command) -> Future:
        """Queue a command; its ``reply`` future resolves once the engine has applied it."""
        if not self._thread.is_alive():
            raise EngineStopped("the engine is not running")
        self._queue.put(command)
        return command.reply

    def call(self, command: c.Command, timeout: float | None = None):
        """Submit and wait for the result (re-raises the command's error)."""
        return self.submit(command).result(timeout or self.settings.command_timeout)

    async def call_async(self, command: c.Command, timeout: float | None = None):
        """:meth:`call` for an event loop: awaits the reply without holding a thread.

        A timeout or a cancelled request leaves the command to be applied; only the wait ends.
        """
        reply = asyncio.wrap_future(self.submit(command))
        try:
            return await asyncio.wait_for(asyncio.shield(reply), timeout or self.settings.command_timeout)
        except asyncio.TimeoutError:
            raise FutureTimeout(f"the engine did not apply {type(command).__name__} in time") from None

    # --- the engine thread -------------------------------------------------------------------
    def _run(self) -> None:
        lower_thread_priority(self.settings.engine_nice)
        while True:
            try:
                busy = self._running or bool(self._stepping)
                if not self._drain(block=not busy):
                    break
                if self._running or self._stepping:
                    self._advance()
            except Exception as exc:  # noqa: BLE001 - every failure becomes visible state
                try:
                    self._fail(f"{type(exc).__name__}: {exc}")
                except Exception:  # noqa: BLE001 - even a failing report must not end the thread
                    self._running, self._stepping = False, []
        for f in self._stepping:
            f.set_exception(EngineStopped("the engine stopped"))
        self._drain_rejecting()

    def _drain(self, block: bool, timeout: float = 0.5) -> bool:
        """Apply queued commands (waiting up to timeout for the first if block); False on Shutdown."""
        try:
            cmd = self._queue.get(timeout=timeout) if block else self._queue.get_nowait()
        except queue.Empty:
            return True
        done: list[tuple[c.Command, object, BaseException | None]] = []
        running = True
        while True:
            if isinstance(cmd, c.Shutdown):
                done.append((cmd, None, None))
                running = False
                break
            done.append((cmd, *self._apply(cmd)))
            try:
                cmd = self._queue.get_nowait()
            except queue.Empty:
                break
        try:
            if any(not isinstance(cmd, lab_commands.READS) or isinstance(exc, EngineFault) for cmd, _, exc in done):
                self._changed = True
                self._publish(self._shown())  # reads alone change nothing: no new version to draw
        except Exception as failure:
            fault = EngineFault(f"{type(failure).__name__}: {failure}")
            for cmd, _, _ in done:
                if not isinstance(cmd, c.Step):  # steps are failed by _fail
                    cmd.reply.set_exception(fault)
            if not running:
                return False  # shutting down anyway: do not lose the Shutdown to the error path
            raise
        for cmd, result, exc in done:  # replies after publishing: a caller then sees its own change
            if exc is not None:
                cmd.reply.set_exception(exc)
            elif not isinstance(cmd, c.Step):
                cmd.reply.set_result(result)
        return running

    def _drain_rejecting(self) -> None:
        while True:
            try:
                self._queue.get_nowait().reply.set_exception(EngineStopped("the engine stopped"))
            except queue.Empty:
                return

    def _apply(self, cmd: c.Command) -> tuple[object, BaseException | None]:
        try:
            return self._dispatch(cmd), None
        except VALIDATION_ERRORS as exc:
            return None, exc
        except Exception as exc:  # noqa: BLE001 - a bug: the caller and the state both show it
            message = f"{type(exc).__name__}: {exc}"
            self._running, self._error, self._error_kind = False, message, "error"
            fault = EngineFault(message)
            fault.__cause__ = exc
            return None, fault

    def _dispatch(self, cmd: c.Command):
        lab = self._lab
        match cmd:
            case c.Start():
                self._running, self._error = True, None
                lab.retries = 0  # the user's start: the automatic recoveries may begin again
            case c.Pause():
                self._running, self._batch = False, None  # what is under way is dropped
            case c.Step():
                self._running, self._error = False, None
                self._stepping.append(cmd.reply)
            case c.Reset() | c.ApplyPreset() | c.RestoreProgress():
                lab_commands.apply(lab, cmd)  # a new start: learning waits for Start
                self._running, self._error, self._notice = False, None, None
                if isinstance(cmd, c.Reset) and cmd.scope == "all":
                    self._pace, self._speed = self.settings.pace, self.settings.speed
            case c.Keep():
                old, self._keeper = self._keeper, cmd.keeper
                if old is not None:  # its last save: what the lab is now
                    old.save(lab, self._build(None, self._published.version), config=True)
            case c.Configure():
                if cmd.pace is not None and cmd.pace not in ("live", "fast"):
                    raise ValueError(f"pace must be 'live' or 'fast', got {cmd.pace!r}")
                if cmd.speed is not None and not SPEED.contains(cmd.speed):
                    raise ValueError(f"speed must be in {SPEED.describe()}, got {cmd.speed!r}")
                if cmd.generalise and lab.predictor is None:
                    raise ValueError("generalise needs the CMP database, and this lab has none")
                setup = lab.setup
                notice = lab.configure(cmd.gains, cmd.tp, cmd.robot, cmd.wall)
                self._notice = notice or self._notice
                if lab.setup is not setup:  # another robot: a new start, like a preset
                    self._running, self._error, self._batch = False, None, None
                self._pace = cmd.pace or self._pace
                self._speed = cmd.speed or self._speed
                if cmd.generalise is not None:
                    lab.generalise = cmd.generalise
                if lab.generalise and lab.predictor is not None:  # the task's model, fitted before a drag needs it
                    lab.predictor.prepare(lab.setup.task())
            case _:
                try:
                    result = lab_commands.apply(lab, cmd)
                finally:
                    notice, lab.notice = lab.notice, None
                self._notice = notice or self._notice  # what a generalisation did, or why it could not
                return result
        return None

    def _advance(self) -> None:
        """Live pace: one execution, then wait while it plays, serving commands meanwhile.
        Fast pace: a slice (:data:`SLICE`) of the batch that executes the rest of the iteration;
        ``_run`` applies the queued commands between two slices."""
        live = self._pace == "live" and self.settings.realtime
        if live:
            self._batch = None  # a batch left from fast pace is dropped
        elif self._batch is None:
            self._batch = self._lab.begin_rest()
        if self._batch is not None:
            if not self._batch.advance(time.perf_counter() + SLICE):
                return
            batch, self._batch = self._batch, None
            result = self._lab.finish_rest(batch)
            if result is None:  # reset, or its targets changed meanwhile: nothing learned, begin again
                return
            ex, done = result
        else:
            ex, done = self._lab.run_next()
        started = time.monotonic() if live else None
        if self._lab.last_divergence is not None:
            self._running, self._error, self._error_kind = False, self._lab.last_divergence, "diverged"
        if self._lab.recovery is not None:  # diverged, rolled back and learning on: say so
            self._notice, self._lab.recovery = self._lab.recovery, None
        finished = self._stepping if done else []
        if finished:
            self._stepping = []
        shown = self._lab.latest if live else self._lab.latest_active
        self._publish(replace(shown, started_at=started, speed=self._speed) if shown else None)
        for f in finished:
            f.set_result(self._lab.iteration)
        while live and (self._running or self._stepping) and self._pace == "live":
            # The published playback's timing, which a speed change re-times (see _shown).
            pb = self._published.snapshot().playback
            if pb is None or pb.started_at is None or pb.execution is not ex:
                return
            left = pb.started_at + float(ex.t[-1]) / pb.speed - time.monotonic()
            if left <= 0:
                return
            if not self._drain(block=True, timeout=left):
                self._queue.put(c.Shutdown())  # let _run see it
                return

    def _fail(self, message: str) -> None:
        self._running, self._error, self._error_kind, self._batch = False, message, "error", None
        for f in self._stepping:
            f.set_exception(EngineFault(message))
        self._stepping = []
        self._publish_safely()

    def _publish_safely(self) -> None:
        """Publish the error state even when building or serializing a snapshot is what fails."""
        for playback in (self._shown, lambda: None):
            try:
                self._publish(playback())
                return
            except Exception:  # noqa: BLE001 - fall back to something simpler
                pass
        self._published.mark_error(self._error)

    def _shown(self) -> Playback | None:
        """The playback to keep showing after a command: the current one unless it is gone.

        A live playback under way is re-timed to a new speed from the step it has reached.
        """
        shown, lab = self._published.snapshot().playback, self._lab
        gone = lab.latest is None and lab.latest_active is None
        if shown is None or shown.target >= len(lab.setup.targets) or gone:
            return None
        return shown.at_speed(self._speed, time.monotonic())

    def _status(self) -> str:
        if self._error:
            return self._error_kind
        if self._running or self._stepping:
            return "learning"
        return "paused" if self._lab.iteration or self._lab.cursor else "idle"

    def _build(self, playback: Playback | None, version: int) -> Snapshot:
        return Snapshot(
            version=version,
            status=self._status(),
            pace=self._pace,
            speed=self._speed,
            error=self._error,
            notice=self._notice,
            playback=playback,
            **snapshot_parts(self._lab),
        )

    def _publish(self, playback: Playback | None) -> None:
        snap = self._build(playback, self._published.version + 1)
        if self._keeper is not None:
            self._keeper.save(self._lab, snap, self._changed)
        self._changed = False
        self._published.swap(snap)
