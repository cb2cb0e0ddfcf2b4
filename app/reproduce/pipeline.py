"""One law's experiments on two cores: the reaching run in two halves, the two wall tests and the
figures, spread over this process and one forked worker.

The work and what it waits for (seconds of compute on the planar arm, 2-core VM):

    this process:  reach targets 0..T/2 (0.77) -> wall test at 10 ms (0.25) -> wall test at 1 kHz (0.41)
    the worker:    import matplotlib (0.3) -> reach the other targets (0.75) -> the figures (0.5)

and without figures the worker runs the 1 kHz wall test instead, after its half. The figures need
both halves and the 10 ms wall test (the worker keeps its own half for them); the wall tests need
target 0's CMP before the change, which this process learns. A half costs 0.6 of the whole batch,
not 0.5: most of a control step is the physics' and numpy's per-call overhead, the same for 4 arms
as for 8. Every target learns on its own (a batch's arms do not interact), so the halves
joined (:meth:`cmp.experiments.ReachingResult.joined`) are the whole run bit for bit, and so are
the numbers: ``--workers 1`` runs everything here, in order, as before.

The worker is forked (Linux), before this process has run any physics, and only from a process
with no other thread (the command line's): a thread's locks would stay locked in the child. Where
fork is not available, or other threads run (a test calling ``main`` in-process), the run is serial.
"""

from __future__ import annotations

import multiprocessing
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cmp.errors import ParameterError
from cmp.experiments import ReachingResult, ReachingScenario, run_reaching
from cmp.wall_test import HIGH_GAIN_1KHZ, WallResult, iter_collision_tests, run_walls, target_cmp

_progress: Any = None  # the worker's queue of executions done (set by _start_worker)
_far: ReachingResult | None = None  # the worker's half of the reaching run, kept for its figures


@dataclass(frozen=True)
class Run:
    """What one law's experiments take besides the scenario (``cmp-lab reproduce``'s arguments)."""

    iterations: int
    bump_at: int | None
    inertia: float
    mass: float
    payload_kg: float


@dataclass(frozen=True, eq=False)
class Outcome:
    """One law's results: the reaching run, the 10 ms wall test (or why there is none) and the
    1 kHz one (None without a wall test)."""

    reaching: ReachingResult
    wall: WallResult | str
    wall_1khz: WallResult | None


def can_fork() -> bool:
    """Whether a worker can be forked safely here: the platform has fork and no other thread runs."""
    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def _start_worker(progress: Any, figures: bool) -> None:
    global _progress
    _progress = progress
    if figures:
        import app.reproduce.figures  # noqa: F401  (matplotlib, while the other process computes)


def _ticker(tick: Callable[[int], None]) -> Callable[[int, int], None]:
    """run_reaching's progress (done so far, total) as ``tick(more done)``."""
    done = [0]

    def progress(n: int, _total: int) -> None:
        tick(n - done[0])
        done[0] = n

    return progress


def _reach(scenario: ReachingScenario, run: Run, targets: list[int]) -> ReachingResult:
    global _far
    _far = _reach_here(scenario, run, targets, _ticker(_progress.put))
    return _far


def _figures_with_far(out: Path, scenario: ReachingScenario, near: ReachingResult, wall: WallResult | str) -> None:
    """The figures in the worker, of this process's half and the worker's own (queued after it)."""
    assert _far is not None
    _figures(out, scenario, ReachingResult.joined([near, _far]), wall)


def _reach_here(
    scenario: ReachingScenario, run: Run, targets: list[int] | None, progress: Callable[[int, int], None] | None
) -> ReachingResult:
    return run_reaching(
        scenario,
        run.iterations,
        run.bump_at,
        run.inertia,
        run.mass,
        run.payload_kg,
        progress=progress,
        targets=targets,
    )


def _wall_1khz(scenario: ReachingScenario, weights: np.ndarray) -> WallResult:
    """The 1 kHz wall test of target 0's CMP (``weights``), in the worker."""
    return run_walls(replace(scenario), 0, tp_weights=weights, baseline_sims=(HIGH_GAIN_1KHZ,))[0]


def _figures(out: Path, scenario: ReachingScenario, reaching: ReachingResult, wall: WallResult | str) -> None:
    from app.reproduce.figures import save_all

    save_all(out, scenario, reaching, wall)


class Pipeline:
    """The worker process, kept for every law of one ``cmp-lab reproduce`` (None: serial)."""

    def __init__(self, workers: int, figures: bool = True):
        """``workers`` >= 2: fork the worker (where that is safe); ``figures``: whether it will draw
        figures, and so imports matplotlib at once."""
        self.pool: ProcessPoolExecutor | None = None
        self.progress: Any = None
        if workers >= 2 and can_fork():
            ctx = multiprocessing.get_context("fork")
            self.progress = ctx.Queue()
            self.pool = ProcessPoolExecutor(
                1, mp_context=ctx, initializer=_start_worker, initargs=(self.progress, figures)
            )
            # a fork context launches the worker in submit: now, before any physics here; its
            # initializer (matplotlib) runs beside this process, which does not wait for it
            self.pool.submit(int)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def run(
        self,
        scenario: ReachingScenario,
        run: Run,
        tick: Callable[[int], None],
        figures: Path | None,
    ) -> tuple[Outcome, Callable[[], None]]:
        """One law's experiments; ``tick(n)``: n more executions done. Returns the outcome and a
        function that waits until the figures (``figures``: their folder, or None) are written."""
        if self.pool is None or scenario.n_targets < 2:
            reaching = _reach_here(scenario, run, None, _ticker(tick))
            wall, wall_1khz = _both_walls(scenario, reaching)
            if figures is not None:
                _figures(figures, scenario, reaching, wall)
            return Outcome(reaching, wall, wall_1khz), lambda: None
        return self._parallel(self.pool, scenario, run, tick, figures)

    def _parallel(
        self,
        pool: ProcessPoolExecutor,
        scenario: ReachingScenario,
        run: Run,
        tick: Callable[[int], None],
        figures: Path | None,
    ) -> tuple[Outcome, Callable[[], None]]:
        T = scenario.n_targets
        mine, theirs = list(range((T + 1) // 2)), list(range((T + 1) // 2, T))
        far: Future = pool.submit(_reach, scenario, run, theirs)
        ticks = _ticker(tick)

        def progress(n: int, total: int) -> None:
            ticks(n, total)
            self._drain(tick)

        near = _reach_here(scenario, run, mine, progress)
        weights = near.tp_weights_pre_bump[0]  # target 0's CMP before the change
        wall: WallResult | str
        tests = None
        # with figures both wall tests run here (the CMP's own runs made once), the 10 ms one first;
        # without, the worker, which has no figures to draw, runs the 1 kHz one after its half (and
        # the CMP's own wall runs again, 0.05 s, beside this process's 10 ms test)
        sims = (None, HIGH_GAIN_1KHZ) if figures is not None else (None,)
        try:
            tests = iter_collision_tests(*target_cmp(replace(scenario), 0, tp_weights=weights), baseline_sims=sims)
        except ParameterError as exc:  # a wall through the arm at its start: no collision test, and why
            wall = str(exc)
        there: Future | None = None
        if tests is not None and figures is None:
            there = pool.submit(_wall_1khz, scenario, weights)
        if tests is not None:
            wall = next(tests)
        drawn: Future | None = None
        if figures is not None:  # queued behind the worker's half, drawn while the 1 kHz test runs here
            drawn = pool.submit(_figures_with_far, figures, scenario, near, wall)
        reaching = ReachingResult.joined([near, self._wait(far, tick)])
        wall_1khz = None if tests is None else next(tests) if there is None else self._wait(there, tick)

        def wait() -> None:
            if drawn is not None:
                drawn.result()

        return Outcome(reaching, wall, wall_1khz), wait

    def also(self, drawn: Callable[[], None], draw: Callable[..., None], *args: Any) -> Callable[[], None]:
        """Draw one more figure, ``draw(*args)``, in the worker (here when serial); returns a function
        that waits until it and ``drawn`` are done."""
        if self.pool is None:
            draw(*args)
            return drawn
        future = self.pool.submit(draw, *args)

        def wait() -> None:
            drawn()
            future.result()

        return wait

    def _drain(self, tick: Callable[[int], None]) -> None:
        while True:
            try:
                tick(self.progress.get_nowait())
            except queue.Empty:
                return

    def _wait(self, future: Future, tick: Callable[[int], None]) -> Any:
        while True:
            try:
                result = future.result(timeout=0.05)
            except TimeoutError:
                self._drain(tick)
                continue
            self._drain(tick)
            return result


def _both_walls(scenario: ReachingScenario, reaching: ReachingResult) -> tuple[WallResult | str, WallResult | None]:
    """Both wall tests in this process, their CMP's runs made once (the serial order)."""
    try:
        wall, wall_1khz = run_walls(
            replace(scenario), 0, tp_weights=reaching.tp_weights_pre_bump[0], baseline_sims=(None, HIGH_GAIN_1KHZ)
        )
    except ParameterError as exc:  # a wall through the arm at its start: no collision test, and why
        return str(exc), None
    return wall, wall_1khz
