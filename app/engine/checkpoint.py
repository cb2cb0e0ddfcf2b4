"""The last good learning state, kept so that a diverged iteration can be undone.

After every iteration that completed without divergence the lab copies each target's TP weights
and covariances and its learning state (the adapted learning gain and the last errors it adapts
from, :class:`cmp.learning.LearningState`). When an execution diverges, or a learning
update leaves weights that are not finite or beyond :data:`MAX_WEIGHT`, the lab restores this
copy: the torque primitives are exactly those of the last good iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmp.learning import CompliantMovementPrimitive, LearningState

MAX_WEIGHT = 1e5  # [N m], a TP weight beyond this is an exploded learning update (cmp's max_torque)


@dataclass(frozen=True, eq=False)
class TargetCheckpoint:
    w: np.ndarray  # (N, n) [N m]
    P: np.ndarray  # (N,)
    learning: LearningState


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """Copies of every target's learning state after iteration ``iteration``."""

    iteration: int
    targets: tuple[TargetCheckpoint, ...]

    @classmethod
    def take(cls, iteration: int, cmps: list[CompliantMovementPrimitive]) -> Checkpoint:
        return cls(
            iteration,
            tuple(TargetCheckpoint(c.tp.w.copy(), c.tp.P.copy(), c.learning_state()) for c in cmps),
        )

    def matches(self, cmps: list[CompliantMovementPrimitive]) -> bool:
        """True if every target's TP still has the checkpoint's shape (targets and basis unchanged)."""
        return len(cmps) == len(self.targets) and all(c.tp.w.shape == t.w.shape for c, t in zip(cmps, self.targets))

    def restore(self, cmps: list[CompliantMovementPrimitive]) -> None:
        """Put the saved weights back (the caller checked :meth:`matches`).

        A target whose period changed since (a demonstration learned mid-iteration) keeps the gain
        but not the last errors, which were sampled along the old period.
        """
        for c, t in zip(cmps, self.targets):
            c.tp.set_state(t.w, t.P)
            e = t.learning.last_error
            fits = e is None or len(e) == len(c.phi)
            c.restore_learning_state(t.learning if fits else LearningState(t.learning.gain, None, t.learning.lead))


def learning_diverged(c: CompliantMovementPrimitive) -> str | None:
    """Why a learning update counts as diverged (weights not finite or exploding), or None."""
    w = c.tp.w
    if not np.all(np.isfinite(w)) or not np.all(np.isfinite(c.tp.P)):
        return "TP weights became non-finite after learning"
    big = float(np.abs(w).max()) if w.size else 0.0
    if big > MAX_WEIGHT:
        return f"TP weights exploded to {big:.3g} N m (limit {MAX_WEIGHT:.0e} N m)"
    return None
