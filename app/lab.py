"""The lab's mutable learning state: arm, one CMP per target, history. Owned by the engine thread.

Nothing here is thread-safe and nothing needs to be: only :class:`app.engine.Engine`'s thread
calls it. It turns commands into library calls and describes itself as a :class:`Snapshot`.
One iteration executes every target once (and learns from each execution).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from types import MappingProxyType
from typing import Any

import numpy as np

from app import presets
from app.batch import BatchInFlight
from app.checkpoint import Checkpoint, learning_diverged
from app.demonstration import demonstration_trajectory
from app.progress import Progress, check_progress
from app.snapshot import GainsState, HistoryEntry, Playback, RobotState, TargetResult, TorqueCurves, WallState, frozen
from app.wall_experiment import WallSetup
from app.workspace import check_wall_clear_of_base
from cmp.arm import PlanarArm
from cmp.contact import Wall
from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario
from cmp.kernels import VonMisesBasis
from cmp.learning import CMPParams, CompliantMovementPrimitive, batch_steps, ideal_torques
from cmp.periodic_dmp import PeriodicDMP
from cmp.simulation import Execution
from cmp.torque_primitive import TorquePrimitive
from cmp.trajectory import reach_and_return

N_PREVIOUS = 4  # earlier actual paths of the active target kept for the viewer


class Lab:
    """Learning state of one lab; see the module docstring for who may call it."""

    def __init__(self, preset: str = "paper", n_targets: int | None = None, max_stored: int = 200):
        self.n_targets_override = n_targets
        self.max_stored = max_stored
        self.generation = 0  # [-], counts resets of the learning state
        self.load_preset(preset)

    # --- loading and resetting -----------------------------------------------------------------
    def load_preset(self, name: str) -> None:
        sc = presets.scenario(name, self.n_targets_override)
        self.preset, self.scenario = name, sc
        self.gains, self.tp_params = sc.cmp.gains, sc.cmp.tp
        self.arm = PlanarArm(sc.arm)
        self._q0: dict[tuple, np.ndarray] = {}
        wall = presets.default_wall(sc)
        self.wall, self.wall_enabled = wall, False
        self.targets: list[tuple[float, float]] = [(float(t[0]), float(t[1])) for t in sc.targets()]
        self.active = 0
        self.cmps = [self._new_cmp(self._reach_dmp(t)) for t in self.targets]
        self.demonstration: np.ndarray | None = None
        self.reset_learning()

    def reset_learning(self, zero_tp: bool = True) -> None:
        """Zero every TP (fresh regression state) and forget the history."""
        if zero_tp:
            for c in self.cmps:
                c.tp = TorquePrimitive(self.arm.n, self.tp_params)
        self.iteration, self.cursor = 0, 0
        self.generation += 1  # executions under way no longer count (see finish_rest)
        self.checkpoint: Checkpoint | None = None  # TP state at the start of the running iteration
        self.last_divergence: str | None = None  # why the last execution's iteration was stopped
        self.reasons: list[str | None] = []  # divergence reason of each execution of the iteration
        self.history: list[HistoryEntry] = []
        self.restored_iteration = 0  # iterations restored from a state file (their time series are not)
        self.archive: dict[int, tuple[Execution, ...]] = {}
        self.current: list[Execution] = []
        self.latest: Playback | None = None  # the last execution of any target (of a batch: its last)
        self.latest_active: Playback | None = None  # the last execution of the active target
        self.torques: TorqueCurves | None = None
        self.previous: list[deque[np.ndarray]] = [deque(maxlen=N_PREVIOUS) for _ in self.targets]

    # --- building primitives -----------------------------------------------------------------
    def _reach_dmp(self, target) -> PeriodicDMP:
        sc = self.scenario
        demo = reach_and_return(sc.y0, target, sc.period, sc.cmp.sim.dt)
        return PeriodicDMP.fit(demo, sc.dmp)

    def _params(self) -> CMPParams:
        return CMPParams(self.gains, self.tp_params, self.scenario.cmp.sim)

    def _new_cmp(self, dmp: PeriodicDMP, tp: TorquePrimitive | None = None) -> CompliantMovementPrimitive:
        return CompliantMovementPrimitive(dmp, self.arm.n, self._params(), tp=tp)

    def q0(self, j: int) -> np.ndarray:
        """Initial posture of target j: IK of its DMP's start (y0 unless a demonstration moved it)."""
        key = tuple(self.cmps[j].dmp.y0)
        if key not in self._q0:  # kinematics never change in the lab: cache by start point
            self._q0[key] = self.arm.inverse_kinematics(self.cmps[j].dmp.y0, self.scenario.q0_seed)
        return self._q0[key]

    def _retune(self, new_tp) -> None:
        """Give every TP the parameters new_tp (same basis), keeping weights and covariances."""
        self.tp_params = new_tp
        for c in self.cmps:
            if c.tp.params != new_tp:
                tp = TorquePrimitive(self.arm.n, new_tp)
                tp.set_state(c.tp.w, c.tp.P)
                c.tp = tp

    def _check_target(self, p) -> tuple[float, float]:
        p = np.asarray(p, float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ParameterError("a target must be a finite [x, y]")
        if np.linalg.norm(p) >= 0.98 * self.arm.params.reach:
            raise ParameterError(f"target {p.round(3).tolist()} is out of the arm's reach ({self.arm.params.reach} m)")
        if np.linalg.norm(p - np.asarray(self.scenario.y0)) < 0.05:
            raise ParameterError("a target must be at least 5 cm from the start y0")
        return float(p[0]), float(p[1])

    # --- configuration -------------------------------------------------------------------------
    def set_targets(self, targets, active: int | None) -> None:
        if targets is not None:
            checked = [self._check_target(t) for t in targets]
            if not 1 <= len(checked) <= 64:
                raise ParameterError("between 1 and 64 targets")
            old = self.cmps
            self.targets = checked
            # Keep the learned TPs of the targets that remain (by index); new ones start from the nearest.
            self.cmps = [
                self._new_cmp(self._reach_dmp(t), tp=old[min(i, len(old) - 1)].tp) for i, t in enumerate(checked)
            ]
            if len(checked) != len(old):
                self.reset_learning(zero_tp=False)
            self.active = min(self.active, len(checked) - 1)
            self.demonstration = None
        if active is not None:
            if not 0 <= active < len(self.targets):
                raise ParameterError(f"active_target must be in [0, {len(self.targets) - 1}], got {active}")
            if active != self.active:
                self.active, self.demonstration, self.torques, self.latest_active = active, None, None, None

    def move_target(self, index: int, position) -> None:
        if not 0 <= index < len(self.targets):
            raise ParameterError(f"target index must be in [0, {len(self.targets) - 1}], got {index}")
        self.targets[index] = self._check_target(position)
        self.cmps[index] = self._new_cmp(self._reach_dmp(self.targets[index]), tp=self.cmps[index].tp)
        if index == self.active:
            self.demonstration = None

    def configure(self, gains: dict, robot: dict, wall: dict) -> str | None:
        """Apply partial updates all or nothing; returns a notice for the user or None.

        Every new value is validated by the library's dataclasses before anything changes.
        """
        g = {k: float(v) for k, v in gains.items() if k in ("kp", "kd", "ki", "kn")}
        new_gains = replace(self.gains, **g)
        tp_changes: dict[str, Any] = {k: float(v) for k, v in gains.items() if k in ("alpha_t", "beta_t")}
        new_tp = replace(self.tp_params, **tp_changes)
        n_k = gains.get("n_kernels")
        if n_k is not None and int(n_k) != self.tp_params.basis.n:
            new_tp = replace(new_tp, basis=VonMisesBasis(int(n_k)))
        r = {k: v for k, v in robot.items() if k in ("inertia_scale", "mass_scale", "gravity")}
        new_arm = self.arm.with_params(**r) if r else self.arm
        w: dict[str, Any] = {
            k: (float(v[0]), float(v[1])) if k in ("point", "normal") else float(v)
            for k, v in wall.items()
            if k in ("point", "normal", "stiffness", "damping")
        }
        new_wall = replace(self.wall, **w)
        check_wall_clear_of_base(new_wall)
        # --- commit
        notice = None
        self.gains, self.arm, self.wall = new_gains, new_arm, new_wall
        self.wall_enabled = bool(wall.get("enabled", self.wall_enabled))
        if new_tp.basis != self.tp_params.basis:
            self.tp_params = new_tp
            self.cmps = [self._new_cmp(c.dmp) for c in self.cmps]
            self.reset_learning(zero_tp=False)
            notice = f"TP now has {new_tp.basis.n} kernels: torque primitives and history reset"
        elif new_tp != self.tp_params:
            self._retune(new_tp)
        for c in self.cmps:
            c.params = self._params()
        return notice

    def bump_inertia(self, factor: float) -> None:
        self.arm = self.arm.with_params(inertia_scale=self.arm.params.inertia_scale * factor)

    def learn_demonstration(self, dt: float, positions) -> float:
        """The active target's DMP from a demonstration; its TP is kept. Returns the fit error [m]."""
        demo = demonstration_trajectory(dt, positions, self.scenario.cmp.sim.dt, self.arm.params.reach)
        dmp = PeriodicDMP.fit(demo, self.scenario.dmp)
        self.arm.inverse_kinematics(dmp.y0, self.scenario.q0_seed)  # raises if the start is unreachable
        j = self.active
        self.cmps[j] = self._new_cmp(dmp, tp=self.cmps[j].tp)
        far = demo.y[np.argmax(np.linalg.norm(demo.y - demo.y[0], axis=1))]
        self.targets[j] = (float(far[0]), float(far[1]))
        self.demonstration = frozen(demo.y)
        self.torques = None
        return dmp.fit_error(demo)

    def load_cmp(self, target: int | None, loaded) -> None:
        """Install a CMP loaded from JSON in one target; the TP basis must match the lab's."""
        j = self.active if target is None else target
        if not 0 <= j < len(self.targets):
            raise ParameterError(f"target must be in [0, {len(self.targets) - 1}], got {j}")
        if loaded.dmp.g.shape != (2,):
            raise ParameterError(f"the DMP must have 2 DOFs (x, y), got {loaded.dmp.g.shape[0]}")
        lb, mb = loaded.tp_params.basis, self.tp_params.basis
        if (lb.n, lb.width) != (mb.n, mb.width):
            raise ParameterError(
                f"the TP has {loaded.tp_params.basis.n} kernels, the lab {self.tp_params.basis.n}; "
                "PATCH /api/config gains.n_kernels first"
            )
        tp = TorquePrimitive(self.arm.n, loaded.tp_params)
        tp.set_state(loaded.tp_w, loaded.tp_P)
        self.arm.inverse_kinematics(loaded.dmp.y0, self.scenario.q0_seed)
        self.gains = loaded.gains
        self._retune(loaded.tp_params)
        self.cmps[j] = self._new_cmp(loaded.dmp, tp=tp)
        for c in self.cmps:
            c.params = self._params()
        y = self.cmps[j].reference.y
        far = y[np.argmax(np.linalg.norm(y - y[0], axis=1))]
        self.targets[j] = (float(far[0]), float(far[1]))
        self.demonstration, self.torques = None, None

    def wall_setup(self, target: int | None) -> WallSetup:
        """Copies of one target's CMP and arm for a collision test in another thread."""
        j = self.active if target is None else target
        if not 0 <= j < len(self.targets):
            raise ParameterError(f"target must be in [0, {len(self.targets) - 1}], got {j}")
        c = self.cmps[j]
        d = c.dmp
        dmp = PeriodicDMP(d.omega, d.g, d.w, d.y0, d.z0, d.params)  # copies its arrays
        return WallSetup(
            j,
            self.targets[j],
            self.arm.params,
            dmp,
            c.tp.params,
            c.tp.w.copy(),
            c.tp.P.copy(),
            self.gains,
            self.scenario.cmp.sim,
            self.q0(j).copy(),
        )

    # --- learning --------------------------------------------------------------------------------
    def run_next(self) -> tuple[Execution, bool]:
        """Execute (and learn from) the next target; returns it and whether the iteration is complete."""
        j = self.cursor
        if j == 0:
            self.checkpoint = Checkpoint.take(self.iteration, self.cmps)
        self.last_divergence = None
        ex = self.cmps[j].execute(self.arm, self.q0(j), self.wall if self.wall_enabled else None, gains=self.gains)
        return ex, self._record(j, ex, self.arm)

    def run_rest(self) -> tuple[Execution, bool]:
        """Execute the rest of the iteration's targets as one batch (fast pace), then learn from
        each in order as :meth:`run_next` would; the same numbers, one ABA call per physics step."""
        batch = self.begin_rest()
        if batch is None:
            return self.run_next()  # nothing to batch, or periods that differ
        batch.advance(math.inf)
        result = self.finish_rest(batch)
        assert result is not None  # nothing changed the lab in between
        return result

    def begin_rest(self) -> BatchInFlight | None:
        """The rest of the iteration as a batch to advance step by step (None: run_next instead).

        Nothing is learned until :meth:`finish_rest`; the caller may change the lab meanwhile.
        """
        js = list(range(self.cursor, len(self.cmps)))
        prims = [self.cmps[j] for j in js]
        if len(js) < 2 or len({c.reference.n_samples for c in prims}) > 1:
            return None
        if self.cursor == 0:
            self.checkpoint = Checkpoint.take(self.iteration, self.cmps)
        self.last_divergence = None
        wall = self.wall if self.wall_enabled else None
        q0 = np.array([self.q0(j) for j in js])
        steps = batch_steps(prims, self.arm, q0, [wall] * len(js), [self.gains] * len(js))
        return BatchInFlight(tuple(js), tuple(prims), self.arm, self.generation, steps)

    def finish_rest(self, batch: BatchInFlight) -> tuple[Execution, bool] | None:
        """Learn from a finished batch in target order; None, learning nothing, if the lab's
        learning state changed since :meth:`begin_rest` (reset, new targets, DMP or CMP)."""
        if batch.executions is None:
            raise ValueError("the batch has not finished")
        if (
            batch.generation != self.generation
            or self.cursor != batch.targets[0]
            or any(j >= len(self.cmps) or self.cmps[j] is not c for j, c in zip(batch.targets, batch.primitives))
        ):
            return None
        last = batch.targets[-1]
        for j, ex in zip(batch.targets, batch.executions):
            if self._record(j, ex, batch.arm, show=j == last):
                return ex, True
        return batch.executions[-1], True

    def _record(self, j: int, ex: Execution, arm: PlanarArm, show: bool = True) -> bool:
        """Learn from target j's execution (run on ``arm``) and keep what the viewer and history
        need; True when the iteration is complete (or stopped by a divergence).

        ``show=False`` skips the arm's points along the execution for the viewer (a batch's
        executions that no one will see), unless it is the active target's or it diverged.
        """
        c = self.cmps[j]
        reason = ex.diverged
        if reason is None:
            c.learn(ex)
            reason = learning_diverged(c)
        if show or j == self.active or reason is not None:
            points = frozen(arm.points_along(ex.q))
            self.latest = Playback(j, self.iteration + 1, ex, points, None, 1.0)
        self.current.append(ex)
        self.reasons.append(reason)
        self.cursor += 1
        if reason is not None:
            self._diverge(j, reason)
        elif j == self.active:
            self.latest_active = self.latest
            ideal = frozen(ideal_torques(arm, ex))
            self.torques = TorqueCurves(frozen(c.reference.t), frozen(c.feedforward()), ex.tau_f, ideal)
        if reason is None and self.cursor < len(self.cmps):
            return False
        if reason is None:
            self._close_iteration()
        return True

    def _diverge(self, j: int, reason: str) -> None:
        """Stop the iteration at target j: mark it diverged and put back the last good TP weights."""
        cp = self.checkpoint
        restored = cp is not None and cp.matches(self.cmps)
        if cp is not None and restored:
            cp.restore(self.cmps)
            back = f"TP weights rolled back to iteration {cp.iteration}"
        else:
            back = "TP weights kept (the targets changed since the iteration began)"
        it = self.iteration + 1
        self._close_iteration()
        self.last_divergence = (
            f"iteration {it} diverged at target {j}: {reason}; {back}; learning paused: "
            "change the gains (lower Kp or alpha_t, raise Kd) and Start to continue"
        )

    def _close_iteration(self) -> None:
        self.iteration += 1
        per = tuple(TargetResult(e.rms_error, e.max_error, r) for e, r in zip(self.current, self.reasons))
        rms = np.array([p.rms_error_m for p in per])
        self.history.append(
            HistoryEntry(
                self.iteration,
                float(np.mean(rms)),
                float(max(p.max_error_m for p in per)),
                per,
                any(p.diverged for p in per),
            )
        )
        self.archive[self.iteration] = tuple(self.current)
        self.archive.pop(self.iteration - self.max_stored, None)
        for j, (e, r) in enumerate(zip(self.current, self.reasons)):
            if r is None:  # a diverged path would only blow up the viewer's scale
                self.previous[j].append(e.y)
        self.current, self.reasons, self.cursor = [], [], 0

    # --- saving and restoring progress ----------------------------------------------------------
    def progress(self) -> Progress:
        """The iteration count, the history and every target's learning state, as of now."""
        return Progress(self.iteration, tuple(self.history), tuple(c.learning_state() for c in self.cmps))

    def restore_progress(self, p: Progress) -> None:
        """Continue from saved progress (a restart): the next iteration is ``p.iteration + 1`` and
        each target learns on with its saved gain and errors. All or nothing: a progress that does
        not fit this lab (targets, shapes, bounds) raises ParameterError and changes nothing."""
        check_progress(p, len(self.targets))
        before = [c.learning_state() for c in self.cmps]
        try:
            for c, state in zip(self.cmps, p.learning):
                c.restore_learning_state(state)
        except ParameterError:
            for c, state in zip(self.cmps, before):
                c.restore_learning_state(state)
            raise
        self.reset_learning(zero_tp=False)
        self.iteration, self.history, self.restored_iteration = p.iteration, list(p.history), p.iteration

    # --- describing ------------------------------------------------------------------------------
    def gains_state(self) -> GainsState:
        g, t = self.gains, self.tp_params
        return GainsState(g.kp, g.kd, g.ki, g.kn, t.alpha_t, t.beta_t, t.basis.n)

    def robot_state(self) -> RobotState:
        p = self.arm.params
        return RobotState(p.inertia_scale, p.mass_scale, p.gravity)

    def wall_state(self) -> WallState:
        w: Wall = self.wall
        return WallState(self.wall_enabled, w.point, w.normal, w.stiffness, w.damping)

    def snapshot_parts(self) -> dict:
        """The snapshot fields the lab knows (the engine adds status, pace and version)."""
        j = self.active
        return dict(
            iteration=self.iteration,
            targets=tuple(self.targets),
            active_target=j,
            gains=self.gains_state(),
            robot=self.robot_state(),
            wall=self.wall_state(),
            last_rms_error_m=self.history[-1].mean_rms_error_m if self.history else None,
            preset=self.preset,
            y0=tuple(map(float, self.scenario.y0)),
            reach=self.arm.params.reach,
            history=tuple(self.history),
            desired=tuple(c.reference.y for c in self.cmps),
            previous_paths=tuple(self.previous[j]),
            rest_points=frozen(self.arm.points(self.q0(j))),
            torques=self.torques,
            demonstration=self.demonstration,
            archive=MappingProxyType(dict(self.archive)),
            restored_iteration=self.restored_iteration,
        )


__all__ = ["Lab", "ReachingScenario"]
