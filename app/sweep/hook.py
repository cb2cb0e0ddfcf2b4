"""The hook by which a sweep hands each run's learned CMPs to a CMP database (``--database FILE``).

The database itself is issue 11's (the generalisation work, ``app/store/``); a sweep only calls

    sink = open_database(path)      # once, before any run: a bad file is an exit-2 error
    sink.add(learned)               # in the parent, once per finished run (status ok or diverged)
    sink.close()                    # at the end, also after Ctrl-C

with a :class:`LearnedCMPs` per run. Whoever builds the database registers its opener with
:func:`register` (``app.sweep.hook.register(open_cmp_database)``) so that ``--database`` finds it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np

    from app.sweep.grid import RunSpec
    from cmp.experiments import ReachingResult
    from cmp.learning import CompliantMovementPrimitive
    from cmp.scenario import ReachingScenario


@dataclass(frozen=True, eq=False)
class LearnedCMPs:
    """The CMPs one run learned, one per target, as they were before the change of dynamics
    (on the nominal arm, after ``iterations`` iterations from zero TPs).

    run_id, params: the run (:class:`app.sweep.grid.RunSpec`). scenario: its task (robot, start,
    circle, period, dynamics conditions, learning parameters): the DMP of target j is
    ``scenario.primitive(targets[j], n)`` (a DMP is fitted to the demonstration deterministically).
    targets: (T, d) [m]. tp_weights: (T, N, n), the torque primitives' weights w [N m].
    rms_error: (T,) [m], each target's tracking error at that iteration (inf: it diverged).
    """

    run_id: str
    params: dict[str, Any]
    scenario: ReachingScenario
    targets: np.ndarray
    tp_weights: np.ndarray
    iterations: int
    rms_error: np.ndarray

    @classmethod
    def of(cls, spec: RunSpec, scenario: ReachingScenario, reaching: ReachingResult) -> LearnedCMPs:
        import numpy as np

        b = reaching.bump_at
        pre = (b - 1) if b else len(reaching.mean_rms)
        return cls(
            spec.run_id,
            dict(spec.params),
            scenario,
            np.array(reaching.targets),
            np.array(reaching.tp_weights_pre_bump),
            pre,
            np.array(reaching.rms_error[pre - 1]),
        )

    def primitive(self, j: int) -> CompliantMovementPrimitive:
        """Target j's CMP: its DMP and the learned TP weights (the regression's covariances fresh:
        what a reused CMP's learning starts from is the database's choice)."""
        n = self.tp_weights.shape[2]
        c = self.scenario.primitive(self.targets[j], n)
        c.tp.set_state(self.tp_weights[j], c.tp.P)
        return c


class CMPSink(Protocol):
    """Where a sweep's learned CMPs go."""

    def add(self, learned: LearnedCMPs) -> None: ...

    def close(self) -> None: ...


_opener: Callable[[Path], CMPSink] | None = None


def register(opener: Callable[[Path], CMPSink]) -> None:
    """Make ``--database FILE`` open ``opener(FILE)``."""
    global _opener
    _opener = opener


def open_database(path: Path) -> CMPSink:
    """The sink of ``--database``; :class:`LookupError` while no database is registered."""
    if _opener is None:
        raise LookupError("no CMP database is available in this version (issue 11 brings it)")
    return _opener(Path(path))
