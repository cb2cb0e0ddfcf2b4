"""The hook by which a sweep hands each run's learned CMPs to a CMP database (``--database FILE``).

A sweep only calls

    sink = open_database(path)      # once, before any run: a bad file is an exit-2 error
    sink.add(learned)               # in the parent, once per run that finished (status ok or diverged)
    sink.close()                    # at the end, also after Ctrl-C

with a :class:`LearnedCMPs` per run. By default the sink is the lab's CMP database
(:class:`app.sweep.database.DatabaseSink` over :class:`app.store.cmp_database.CMPDatabase`);
:func:`register` puts another in its place.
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
    from cmp.learning import CompliantMovementPrimitive, LearningState
    from cmp.scenario import ReachingScenario


@dataclass(frozen=True, eq=False)
class LearnedCMPs:
    """The CMPs one run learned, one per target, as they were before the change of dynamics
    (on the nominal arm, after ``iterations`` iterations from zero TPs).

    run_id, params: the run (:class:`app.sweep.grid.RunSpec`). scenario: its task (robot, start,
    circle, period, dynamics conditions, learning parameters): the DMP of target j is
    ``scenario.primitive(targets[j], n)`` (a DMP is fitted to the demonstration deterministically).
    targets: (T, d) [m]. tp_weights: (T, N, n), the torque primitives' weights w [N m];
    tp_P: (T, N), their covariances; learning: per target the learning gain, lead and last errors.
    rms_error: (T,) [m], each target's tracking error at that iteration (inf: it diverged).
    """

    run_id: str
    params: dict[str, Any]
    scenario: ReachingScenario
    targets: np.ndarray
    tp_weights: np.ndarray
    tp_P: np.ndarray
    learning: tuple[LearningState, ...]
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
            np.array(reaching.tp_P_pre_bump),
            tuple(reaching.learning_pre_bump),
            pre,
            np.array(reaching.rms_error[pre - 1]),
        )

    def primitive(self, j: int) -> CompliantMovementPrimitive:
        """Target j's CMP as it was learned: its DMP, TP weights and covariances, learning state."""
        c = self.scenario.primitive(self.targets[j], self.tp_weights.shape[2])
        c.tp.set_state(self.tp_weights[j], self.tp_P[j])
        if j < len(self.learning):
            c.restore_learning_state(self.learning[j])
        return c


class CMPSink(Protocol):
    """Where a sweep's learned CMPs go."""

    def add(self, learned: LearnedCMPs) -> None: ...

    def close(self) -> None: ...


_opener: Callable[[Path], CMPSink] | None = None


def register(opener: Callable[[Path], CMPSink] | None) -> None:
    """Make ``--database FILE`` open ``opener(FILE)`` (None: the lab's CMP database again)."""
    global _opener
    _opener = opener


def open_database(path: Path, default: Callable[[Path], CMPSink]) -> CMPSink:
    """The sink of ``--database``: the registered opener's, else ``default``'s (the sweep passes the
    lab's CMP database, :class:`app.sweep.database.DatabaseSink`)."""
    return (_opener or default)(Path(path))
