"""The rest of an iteration under way as one batch (fast pace), advanced a slice at a time.

:meth:`app.engine.lab.Lab.begin_rest` makes one, the engine advances it between two looks at its
command queue, and :meth:`app.engine.lab.Lab.finish_rest` learns from its executions, or drops them if
the lab's learning state changed meanwhile (which ``generation`` and ``primitives`` tell).
"""

from __future__ import annotations

import time
from collections.abc import Generator
from dataclasses import dataclass

from cmp.execution import Execution
from cmp.learning import CompliantMovementPrimitive
from cmp.robot import Robot


@dataclass(eq=False)
class BatchInFlight:
    """The rest of an iteration executing as one batch, advanced a control step at a time."""

    targets: tuple[int, ...]
    primitives: tuple[CompliantMovementPrimitive, ...]  # the CMPs it executes, to learn into
    arm: Robot  # the arm it executes on (the lab's may change meanwhile)
    generation: int  # the lab's generation when it began
    steps: Generator[int, None, list[Execution]]
    executions: list[Execution] | None = None  # set once every step ran

    def advance(self, until: float) -> bool:
        """Run control steps until ``time.perf_counter()`` passes ``until``; True once finished."""
        while self.executions is None:
            try:
                next(self.steps)
            except StopIteration as finished:
                self.executions = finished.value
                break
            if time.perf_counter() >= until:
                break
        return self.executions is not None

    def stale(self, generation: int, cursor: int, cmps: list[CompliantMovementPrimitive]) -> bool:
        """Whether the lab's learning state changed since the batch began (a reset, new targets, a
        new DMP or CMP): then its executions must not be learned from."""
        return (
            generation != self.generation
            or cursor != self.targets[0]
            or any(j >= len(cmps) or cmps[j] is not c for j, c in zip(self.targets, self.primitives))
        )
