"""Frozen commands: the only way routes and viewer callbacks change the lab.

Every command carries a ``reply`` future. The engine thread applies commands in the order they
were queued, between two executions, and resolves the future with a result (or with the
exception that made the command invalid, which routes turn into a 422).
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange


@dataclass(frozen=True)
class Command:
    """Base class; ``reply`` is resolved by the engine once the command is applied."""

    reply: Future = field(default_factory=Future, compare=False, repr=False, kw_only=True)


@dataclass(frozen=True)
class Start(Command):
    """Learn continuously (clears an error status)."""


@dataclass(frozen=True)
class Pause(Command):
    """Stop after the current execution."""


@dataclass(frozen=True)
class Step(Command):
    """Run exactly one iteration (every target once), then pause; replies when it is done."""


@dataclass(frozen=True)
class Reset(Command):
    """``scope="tp"``: zero the torque primitives and the history; ``"all"``: back to the preset,
    keeping the user's gains unless ``keep_gains`` is False."""

    scope: str = "all"
    keep_gains: bool = True


@dataclass(frozen=True)
class Configure(Command):
    """Partial changes of gains, TP, robot, wall, pace and speed (see :mod:`app.engine.changes`)."""

    gains: GainsChange = field(default_factory=GainsChange)
    tp: TPChange = field(default_factory=TPChange)
    robot: RobotChange = field(default_factory=RobotChange)
    wall: WallChange = field(default_factory=WallChange)
    pace: str | None = None
    speed: float | None = None
    generalise: bool | None = None  # the Generalise switch: new and dragged targets get predicted CMPs


@dataclass(frozen=True)
class BumpInertia(Command):
    """Multiply the arm's rotational inertia by ``factor`` (the paper's x5 at iteration 26)."""

    factor: float = 5.0


@dataclass(frozen=True)
class SetTargets(Command):
    """Replace the targets (None keeps them) and choose the active one (None keeps it)."""

    targets: tuple[tuple[float, ...], ...] | None = None  # [m], each of the robot's task dimension
    active_target: int | None = None
    generalise: bool | None = None  # new targets get their predicted CMPs (None: the lab's switch)


@dataclass(frozen=True)
class MoveTarget(Command):
    """Move one target (a dragged gizmo); its DMP is relearned, its TP kept."""

    index: int
    position: tuple[float, ...]  # [m], 2 or 3 numbers


@dataclass(frozen=True)
class LearnDemonstration(Command):
    """Learn the active target's DMP from a demonstrated path made feasible; replies with an
    :class:`app.engine.demonstration.Taught` (fit error, what was changed)."""

    dt: float
    positions: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class UndoDemonstration(Command):
    """Put back the DMP the last demonstration replaced; replies with its target index."""


@dataclass(frozen=True)
class ExportCMP(Command):
    """Reply with the CMP of one target (None: the active one) as plain JSON-able data."""

    target: int | None = None


@dataclass(frozen=True)
class ExportLearned(Command):
    """Reply with an :class:`app.engine.generalise.LearnedExport`: every target's CMP, how it was
    learned, and the task they share (what ``POST /api/database/add-learned`` stores)."""


@dataclass(frozen=True)
class LoadCMP(Command):
    """Load a CMP into one target (None: the active one); ``loaded`` is an :class:`app.engine.cmp_io.LoadedCMP`
    of validated library objects, handed over by the route, which keeps no reference."""

    target: int | None
    loaded: Any


@dataclass(frozen=True)
class PrepareWallExperiment(Command):
    """Reply with an :class:`app.engine.wall_experiment.WallSetup` (copies) for one target (None: active)."""

    target: int | None = None


@dataclass(frozen=True)
class ApplyPreset(Command):
    """Load a named preset (see :mod:`app.engine.presets`) and reset learning."""

    name: str


@dataclass(frozen=True)
class ExportState(Command):
    """Reply with every target's CMP (as :class:`ExportCMP`) and the :class:`app.engine.progress.Progress`,
    all from one instant between two executions: what the state file saves."""


@dataclass(frozen=True)
class RestoreProgress(Command):
    """Put back saved progress (iteration count, history, learning states; a restart), validated
    by the lab, which stays unchanged if it is refused. Send it after the targets and CMPs."""

    progress: Any


@dataclass(frozen=True)
class Keep(Command):
    """Hand the engine a keeper (:class:`app.engine.engine.Keeper`, None: detach the current one,
    which saves once more): it is asked to save before every publication of a completed iteration
    or of a change."""

    keeper: Any


@dataclass(frozen=True)
class Shutdown(Command):
    """Stop the engine thread."""
