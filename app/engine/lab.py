"""The lab's learning run: iterations over the :class:`~app.engine.setup.Setup`'s targets, and their history.

Nothing here is thread-safe and nothing needs to be: only :class:`app.engine.engine.Engine`'s thread
calls it. One iteration executes every target once (and learns from each execution); a
divergence stops it and puts back the last good TP weights. The configuration it runs on is
``lab.setup``; the changes to it go through the Lab, which forgets its history when one of them
makes the learned state meaningless. It describes itself as the fields of a :class:`Snapshot`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from app.engine import serialize
from app.engine.advice import advice, halve_learning_gains
from app.engine.batch import BatchInFlight
from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange
from app.engine.checkpoint import Checkpoint, learning_diverged
from app.engine.demonstration import Taught
from app.engine.errors import check_target
from app.engine.generalise import ENGINE_WAIT, Generalised, Predicted, Predictor
from app.engine.history import HistoryLog, entry_of
from app.engine.progress import Progress, check_progress, restore_learning
from app.engine.setup import Setup
from app.engine.snapshot import EventKind, LabEvent, Playback, TargetResult, TorqueCurves, frozen
from app.engine.wall_experiment import WallSetup
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.ideal_torques import ideal_path_torques, ideal_torques
from cmp.learning import batch_steps
from cmp.robot import Robot
from cmp.robots import RobotParams

N_PREVIOUS = 4  # earlier actual paths of the active target kept for the viewer
MAX_EVENTS = 1000  # [-], the latest events kept for the error plot (a script toggling the wall all day)
MAX_RETRIES = 3  # [-], divergences recovered automatically before learning pauses (see _diverge)


class Lab:
    """Learning state of one lab; see the module docstring for who may call it."""

    def __init__(
        self,
        preset: str = "paper",
        n_targets: int | None = None,
        max_stored: int = 200,
        details: int = 1000,
        robot: RobotParams | None = None,
    ):
        self.n_targets_override = n_targets
        self.max_stored = max_stored
        self.details = details  # [-], iterations whose per-target results the history keeps
        self.generation = 0  # [-], counts resets of the learning state
        self.predictor: Predictor | None = None  # the CMP database's (app.store.lab_database), if any
        self.generalise = False  # new and dragged targets get their CMP from the database
        self.notice: str | None = None  # what the last generalisation did, for the engine to show once
        self.load_preset(preset, robot)

    # --- loading and resetting -----------------------------------------------------------------
    def load_preset(self, name: str, robot: RobotParams | None = None) -> None:
        """The preset ``name`` on ``robot`` (None: the robot the lab is on; at first the planar
        arm), learning reset. All or nothing: a robot that does not load changes nothing."""
        if robot is None:
            robot = self.setup.robot if hasattr(self, "setup") else RobotParams()
        self.setup: Setup = Setup(name, self.n_targets_override, robot)
        self.reset_learning()

    def reset_learning(self, zero_tp: bool = True) -> None:
        """Zero every TP (fresh regression state) and forget the history."""
        n = len(self.setup.targets)
        if zero_tp:
            self.setup.zero_tps()
            self.with_wall = [0] * n  # iterations each target's TP learned with the wall on
        else:  # the TPs are kept (by index): so is what they learned
            kept = getattr(self, "with_wall", [])
            self.with_wall = (kept + [0] * n)[:n]
        if zero_tp or not hasattr(self, "generalised"):
            self.generalised: list[Generalised | None] = [None] * n  # each target's prediction, if predicted
        self.generalised = (self.generalised + [None] * n)[:n]
        self.on_path = [0] * n  # iterations each target's TP learned on its current DMP
        self.weights_of = 0  # the iteration whose learning made the TP weights (a rollback goes back)
        self.iteration, self.cursor = 0, 0
        self.generation += 1  # executions under way no longer count (see finish_rest)
        self.checkpoint: Checkpoint | None = None  # TP state at the start of the running iteration
        self.before: Checkpoint | None = None  # and of the iteration before it, whose weights executed well
        self.last_divergence: str | None = None  # why the last execution's iteration was stopped
        self.recovery: str | None = None  # what the last automatic recovery did (see _diverge)
        self.retries = 0  # [-], automatic recoveries since the user last started, reset or configured
        self.reasons: list[str | None] = []  # divergence reason of each execution of the iteration
        self.history = HistoryLog(self.details, serialize.entry_json)
        # A reset of a running lab is an event itself (a curve that starts again is why).
        self.events: deque[LabEvent] = deque([LabEvent(0, "reset")] if self.generation > 1 else [], MAX_EVENTS)
        self.restored_iteration = 0  # iterations restored from a state file (their time series are not)
        self.archive: dict[int, tuple[Execution, ...]] = {}
        self.current: list[Execution] = []
        self.latest: Playback | None = None  # the last execution of any target (of a batch: its last)
        self.latest_active: Playback | None = None  # the last execution of the active target
        self.torques: TorqueCurves | None = None
        self.previous: list[deque[np.ndarray]] = [deque(maxlen=N_PREVIOUS) for _ in self.setup.targets]

    # --- changes to the setup, and what they do to learning ---------------------------------------
    def mark(self, kind: EventKind) -> None:
        """Record an event at the present iteration, for the error plot."""
        self.events.append(LabEvent(self.iteration, kind))

    def set_targets(self, targets, active: int | None, generalise: bool | None = None) -> None:
        """New targets and/or the active one. With ``generalise`` (None: the lab's switch) each new
        target (an index beyond the old ones, or a new position) gets its predicted CMP; one that
        cannot be predicted refuses the whole change (ParameterError saying which and why)."""
        before = list(self.setup.targets)
        use = self.generalise if generalise is None else generalise
        predicted = self._predict_new(targets, before) if use and targets is not None else None
        recount, moved, shown = self.setup.set_targets(targets, active, predicted)
        if targets is not None:  # a target that stayed keeps what it learned on its path
            n = len(self.setup.targets)
            stayed = [i < len(before) and before[i] == t for i, t in enumerate(self.setup.targets)]
            self.on_path = [self.on_path[i] if stayed[i] and i < len(self.on_path) else 0 for i in range(n)]
            old = self.generalised
            self.generalised = [shown.get(i, old[i] if stayed[i] and i < len(old) else None) for i in range(n)]
            if shown:
                self.notice = f"generalise: targets {sorted(shown)} start from their predicted CMPs"
        if recount:
            self.reset_learning(zero_tp=False)
        if moved:
            self.torques, self.latest_active = None, None

    def _predict(self, target: tuple[float, ...]) -> Predicted:
        if self.predictor is None:
            raise ParameterError("generalise: this lab has no CMP database")
        return self.predictor.predict(self.setup.task(), target, wait=ENGINE_WAIT)

    def _predict_new(self, targets, before: list[tuple[float, ...]]) -> dict[int, Predicted]:
        out = {}
        for i, t in enumerate(targets):
            p = self.setup.check_target(t)
            if i >= len(before) or before[i] != p:
                try:
                    out[i] = self._predict(p)
                except Exception as exc:  # noqa: BLE001 - whatever the database says, the change is refused
                    raise ParameterError(f"generalise: target {i} {list(p)} cannot be predicted: {exc}") from None
        return out

    def move_target(self, index: int, position) -> None:
        """Move a target (a drag). With the Generalise switch on its CMP is predicted; when that
        fails the move still applies, the TP is kept as without the switch, and ``notice`` says why."""
        check_target(index, len(self.setup.targets))
        predicted = None
        if self.generalise:
            target = self.setup.check_target(position)  # out of reach: refused, as without the switch
            try:
                predicted = self._predict(target)
            except Exception as exc:  # noqa: BLE001 - a database that fails must not refuse the drag
                self.notice = f"generalise: target {index} not predicted ({exc}); it keeps its TP"
        info = self.setup.move_target(index, position, predicted)
        self.on_path[index] = 0
        self.generalised[index] = info
        if info is not None:
            self.notice = (
                f"generalise: target {index} starts from the CMP predicted from {info.rows} stored CMPs "
                f"({info.method}, {info.distance:.2f} std from the nearest, row {info.nearest_row})"
            )
            if index == self.setup.active:  # the plot shows the prediction before it executes
                c = self.setup.cmps[index]
                ff = frozen(c.feedforward())
                self.torques = TorqueCurves(frozen(c.reference.t), ff, None, None, info.band_mean, info.band_std)

    def configure(
        self,
        gains: GainsChange | None = None,
        tp: TPChange | None = None,
        robot: RobotChange | None = None,
        wall: WallChange | None = None,
    ) -> str | None:
        """Apply typed partial changes all or nothing (see :meth:`Setup.configure`; None: no
        change of that group); a notice for the user or None."""
        self.retries = 0  # the user changed something: the automatic recoveries may begin again
        robot = robot or RobotChange()
        new_robot = robot.robot_params(self.setup.robot, self.setup.arm.ee_frame)
        if new_robot is not None:  # another robot: its preset loads, then the rest of the change applies
            return self._switch_robot(new_robot, gains, tp, robot.conditions(), wall)
        changes = (gains or GainsChange(), tp or TPChange(), robot, wall or WallChange())
        wall_was = self.setup.wall_enabled
        rebased = self.setup.configure(*changes)
        if rebased:
            self.reset_learning(zero_tp=False)
            self.generalised = [None] * len(self.setup.cmps)  # new TPs: nothing predicted is left
        if self.setup.wall_enabled != wall_was:
            self.mark("wall on" if self.setup.wall_enabled else "wall off")
        if not rebased:
            return None
        return f"TP now has {self.setup.tp_params.basis.n} kernels: torque primitives and history reset"

    def _switch_robot(
        self,
        robot: RobotParams,
        gains: GainsChange | None,
        tp: TPChange | None,
        conditions: RobotChange,
        wall: WallChange | None,
    ) -> str:
        """Load the lab's preset on another robot with its own targets, posture, gravity and
        gains, then apply the other changes to it; all or nothing (a robot that does not load,
        or a change that does not fit it, leaves the lab as it was)."""
        setup = Setup(self.setup.preset, self.n_targets_override, robot)
        setup.configure(gains or GainsChange(), tp or TPChange(), conditions, wall or WallChange())
        self.setup = setup
        self.reset_learning()
        a = setup.arm
        return (
            f"robot {robot.model}: {a.n} joints, task dimension {a.d}; its preset loaded "
            f"(gravity {'on' if a.params.gravity else 'off'}"
            f"{', compensated' if a.compensates_gravity else ''}), torque primitives and history reset"
        )

    def bump_inertia(self, factor: float) -> None:
        self.setup.bump_inertia(factor)
        self.mark("inertia bump")

    def learn_demonstration(self, dt: float, positions) -> Taught:
        taught = self.setup.learn_demonstration(dt, positions)
        self._new_movement(taught.target)
        return taught

    def undo_demonstration(self) -> int:
        j = self.setup.undo_demonstration()
        self._new_movement(j)  # the movement changed back: a jump as much as a new one
        return j

    def _new_movement(self, j: int) -> None:
        """Target j moves along another path: its shown paths and curves go, the event is marked."""
        self.torques, self.latest_active = None, None
        self.previous[j].clear()
        self.on_path[j] = 0
        self.generalised[j] = None
        self.mark("demonstration")

    def load_cmp(self, target: int | None, loaded) -> None:
        self.setup.load_cmp(target, loaded)
        j = self.setup.active if target is None else target
        self.on_path[j], self.generalised[j] = 0, None
        self.torques = None

    def wall_setup(self, target: int | None) -> WallSetup:
        ws = self.setup.wall_setup(target)
        j = ws.target
        return replace(ws, iteration=self.iteration, learned_with_wall=self.with_wall[j], on_path=self.on_path[j])

    # --- learning --------------------------------------------------------------------------------
    def run_next(self) -> tuple[Execution, bool]:
        """Execute (and learn from) the next target; returns it and whether the iteration is complete."""
        j, s = self.cursor, self.setup
        self._begin()
        ex = s.cmps[j].execute(s.arm, s.q0(j), s.active_wall(), gains=s.gains)
        return ex, self._record(j, ex, s.arm)

    def begin_rest(self) -> BatchInFlight | None:
        """The rest of the iteration as a batch to advance step by step (None: run_next instead).

        Nothing is learned until :meth:`finish_rest`; the caller may change the lab meanwhile.
        """
        s = self.setup
        js = list(range(self.cursor, len(s.cmps)))
        prims = [s.cmps[j] for j in js]
        if len(js) < 2 or len({c.reference.n_samples for c in prims}) > 1:
            return None
        self._begin()
        q0 = np.array([s.q0(j) for j in js])
        steps = batch_steps(prims, s.arm, q0, [s.active_wall()] * len(js), [s.gains] * len(js))
        return BatchInFlight(tuple(js), tuple(prims), s.arm, self.generation, steps)

    def finish_rest(self, batch: BatchInFlight) -> tuple[Execution, bool] | None:
        """Learn from a finished batch in target order; None, learning nothing, if the lab's
        learning state changed since :meth:`begin_rest` (reset, new targets, DMP or CMP)."""
        if batch.executions is None:
            raise ValueError("the batch has not finished")
        if batch.stale(self.generation, self.cursor, self.setup.cmps):
            return None
        last = batch.targets[-1]
        for j, ex in zip(batch.targets, batch.executions):
            if self._record(j, ex, batch.arm, show=j == last):
                return ex, True
        return batch.executions[-1], True

    def _record(self, j: int, ex: Execution, arm: Robot, show: bool = True) -> bool:
        """Learn from target j's execution (run on ``arm``) and keep what the viewer and history
        need; True when the iteration is complete (or stopped by a divergence).

        ``show=False`` skips the arm's points along the execution for the viewer (a batch's
        executions that no one will see), unless it is the active target's or it diverged.
        """
        c = self.setup.cmps[j]
        reason = ex.diverged
        # Not learned from if it touched the wall: learning the wall's errors taught the arm to push
        # through it until it diverged (30 iterations at Kp 345). The TP learns free-space dynamics.
        if reason is None and not (self.setup.wall_enabled and ex.impulse > 0):
            c.learn(ex)
            reason = learning_diverged(c)
            self.on_path[j] += 1
            if self.setup.wall_enabled:
                self.with_wall[j] += 1
        if show or j == self.setup.active or reason is not None:
            points = frozen(arm.points_along(ex.q))
            self.latest = Playback(j, self.iteration + 1, ex, points, None, 1.0)
        self.current.append(ex)
        self.reasons.append(reason)
        self.cursor += 1
        if reason is not None:
            self._diverge(j, reason)
        elif j == self.setup.active:
            self.latest_active = self.latest
            path = c.joint_path(arm, self.setup.q0(j))  # the ideal: RNEA of the desired motion, as reproduce's
            ideal = frozen(ideal_torques(arm, ex) if path is None else ideal_path_torques(arm, path))
            g = self.generalised[j]  # a predicted target's band stays as the reference it started from
            band = (g.band_mean, g.band_std) if g is not None else (None, None)
            self.torques = TorqueCurves(frozen(c.reference.t), frozen(c.feedforward()), ex.tau_f, ideal, *band)
        if reason is None and self.cursor < len(self.setup.cmps):
            return False
        if reason is None:
            self._close_iteration()
        return True

    def _begin(self) -> None:
        """Before the next execution: a new iteration keeps the TP state it began with."""
        if self.cursor == 0:
            self.before, self.checkpoint = self.checkpoint, Checkpoint.take(self.weights_of, self.setup.cmps)
        self.last_divergence = None

    def _diverge(self, j: int, reason: str) -> None:
        """Stop the iteration at target j: mark it diverged and put back the last good TP weights.

        Up to :data:`MAX_RETRIES` times learning then goes on by itself: the weights go back
        one iteration further, to those that last executed without diverging (the ones this
        iteration began with came from an update that made them diverge), and every target's
        learning gain is halved, so the update that overshot is made again at half its size.
        After that learning pauses with advice that names values (:func:`app.engine.advice.advice`).
        """
        cp = self.checkpoint
        retry = self.retries < MAX_RETRIES
        if retry and self.before is not None and self.before.matches(self.setup.cmps):
            cp = self.before
        restored = cp is not None and cp.matches(self.setup.cmps)
        if cp is not None and restored:
            cp.restore(self.setup.cmps)
            self.weights_of = cp.iteration
            back = f"TP weights rolled back to iteration {cp.iteration}"
        else:
            back = "TP weights kept (the targets changed since the iteration began)"
        it = self.iteration + 1
        self._close_iteration()
        self.checkpoint = self.before = None
        what = f"iteration {it} diverged at target {j}: {reason}; {back}"
        if restored and retry:
            self.retries += 1
            gain = halve_learning_gains(self.setup.cmps)
            self.recovery = (
                f"{what}; learning gain halved (now {gain:.2g} at most); learning goes on "
                f"(automatic recovery {self.retries} of {MAX_RETRIES})"
            )
            return
        self.recovery = None
        self.last_divergence = f"{what}; learning paused: {advice(self.setup, j)}"

    def _close_iteration(self) -> None:
        self.iteration += 1
        per = tuple(TargetResult(e.rms_error, e.max_error, r) for e, r in zip(self.current, self.reasons))
        self.history.append(entry_of(self.iteration, per))
        if not any(self.reasons):
            self.weights_of = self.iteration
        self.archive[self.iteration] = tuple(self.current)
        self.archive.pop(self.iteration - self.max_stored, None)
        for j, (e, r) in enumerate(zip(self.current, self.reasons)):
            if r is None:  # a diverged path would only blow up the viewer's scale
                self.previous[j].append(e.y)
        self.current, self.reasons, self.cursor = [], [], 0

    # --- saving and restoring progress ----------------------------------------------------------
    def progress(self) -> Progress:
        """The iteration count, the history and every target's learning state, as of now."""
        return Progress(self.iteration, self.history.view(), tuple(c.learning_state() for c in self.setup.cmps))

    def restore_progress(self, p: Progress) -> None:
        """Continue from saved progress (a restart): the next iteration is ``p.iteration + 1`` and
        each target learns on with its saved gain and errors. All or nothing: a progress that does
        not fit this lab (targets, shapes, bounds) raises ParameterError and changes nothing."""
        check_progress(p, len(self.setup.targets))
        restore_learning(self.setup.cmps, p.learning)
        self.reset_learning(zero_tp=False)
        h = p.history
        window = [e for e, _ in h.window][-self.details :]
        self.history = HistoryLog.restored(h.rows(0, h.n), window, self.details, serialize.entry_json)
        self.iteration, self.restored_iteration = p.iteration, p.iteration
        self.events.clear()  # a restart is not a reset: the saved history goes on
        self.weights_of = p.iteration
