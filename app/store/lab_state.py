"""The lab's state on disk (``--state-file PATH``): config, targets, learned CMPs and history survive a restart.

What is saved is what a user set up and what the arm learned: the preset, gains, robot, wall,
pace, speed, the targets and the active one, each target's CMP (as ``GET /api/cmp`` returns it),
and the learning progress (:mod:`app.engine.progress`): the iteration count, every history entry (as
``GET /api/history`` returns it, divergence marks included) and each target's learning state (the
adapted gain and lead, and the last errors of Eq. 10). After a restart ``GET /api/state`` shows the same
iteration, ``GET /api/history`` the same entries, and learning continues at iteration N + 1 with
the update the stopped lab would have made.

The stored time series (``GET /api/iterations/{n}``) are not saved: 200 iterations of 8 targets
are some 9 million numbers (about 190 MB of JSON, against 0.4 MB for everything else after 300
iterations), written every few seconds for data that only explains the past. After a restart
``GET /api/iterations/{n}`` for an iteration from before it is a 404 that says so. A save made
mid-iteration (live pace) keeps what the targets executed so far learned; that iteration then
runs again from its first target.

Format version 2 adds ``iteration``, ``history`` and ``learning`` to version 1, which is still
read (a version-1 file restores at iteration 0 with an empty history, as before).

Saving and restoring go through the engine's ordinary commands, so this module never touches the
lab itself: :func:`capture` asks for the CMPs and the progress in one command (one instant) and
reads the config from the snapshot; :func:`restore` checks the whole file first, then queues the
commands that rebuild the lab. :class:`StateKeeper` saves (atomically) every ``interval`` seconds
when the snapshot may have changed, and once more at shutdown; the history in it is the bytes
the engine already made for ``GET /api/history``, so a save encodes only CMPs and learning states.
"""

from __future__ import annotations

import json
import threading
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from app.engine import commands as c
from app.engine import progress
from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange
from app.engine.cmp_io import LoadedCMP, build_cmp
from app.engine.engine import Engine
from app.store.atomic import atomic_write
from cmp.errors import CMPError

FORMAT = "cmp-lab/state"
FORMAT_VERSION = 2  # 2: with iteration, history and learning states; 1: config and CMPs only
READABLE_VERSIONS = (1, 2)


class StateFileError(CMPError, ValueError):
    """A state file that this lab cannot read."""


def capture(engine: Engine) -> tuple[dict[str, Any], bytes]:
    """Everything to save: the JSON-able config, CMPs and learning states, and the history as
    JSON bytes; the CMPs and the progress come from one engine command (one instant)."""
    cmps, prog = engine.call(c.ExportState())
    s = engine.snapshot()  # published with (or after) the command: the config of that instant or later
    state = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "preset": s.preset,
        "pace": s.pace,
        "speed": s.speed,
        "targets": [list(t) for t in s.targets],
        "active_target": s.active_target,
        "gains": {**asdict(s.gains), **asdict(s.tp)},  # as GET /api/state says them
        "robot": asdict(s.robot),
        "wall": {**asdict(s.wall), "point": list(s.wall.point), "normal": list(s.wall.normal)},
        "cmps": cmps,
        "iteration": prog.iteration,
        "learning": progress.learning_json(prog),
    }
    return state, progress.history_json(prog.history, engine.bodies())


def encode(state: dict[str, Any], history: bytes) -> bytes:
    """The file's bytes: ``state`` with the ``history`` array spliced in as its last key."""
    head = json.dumps(state, allow_nan=False, separators=(",", ":")).encode()
    return head[:-1] + b',"history":' + history + b"}"


def save(engine: Engine, path: Path) -> None:
    atomic_write(Path(path), encode(*capture(engine)))


def read(path: Path) -> dict[str, Any] | None:
    """The saved state, or None when there is no file yet; StateFileError when it is unreadable."""
    try:
        body = json.loads(Path(path).read_bytes())
    except FileNotFoundError:
        return None
    except (ValueError, UnicodeDecodeError) as exc:
        raise StateFileError(f"state file {path} is not valid JSON: {exc}") from None
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise StateFileError(f"{path} is not a CMP Lab state file")
    version = body.get("format_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        readable = " and ".join(map(str, READABLE_VERSIONS))
        raise StateFileError(f"{path} has format version {version!r}; this lab reads versions {readable}")
    return body


@dataclass(frozen=True)
class Plan:
    """A state file read into validated values, before anything is sent to the lab."""

    preset: str
    targets: tuple[tuple[float, float], ...]
    active_target: int
    configure: c.Configure
    cmps: tuple[LoadedCMP, ...]
    progress: progress.Progress | None  # None in a version-1 file


def plan(state: dict[str, Any]) -> Plan:
    """Check the whole file (CMPs by the library's constructors, the progress by
    :func:`app.engine.progress.from_json`); StateFileError says what is wrong."""
    try:
        targets = tuple((float(x), float(y)) for x, y in state["targets"])
        configure = c.Configure(
            gains=GainsChange.of(state["gains"]),
            tp=TPChange.of(state["gains"]),
            robot=RobotChange.of(state["robot"]),
            wall=WallChange.of(state["wall"]),
            pace=state["pace"],
            speed=float(state["speed"]),
        )
        cmps = tuple(build_cmp(j) for j in state["cmps"])
        if len(cmps) != len(targets):
            raise ValueError(f"{len(cmps)} CMPs for {len(targets)} targets")
        prog = progress.from_json(state, len(targets)) if state["format_version"] >= 2 else None
        return Plan(str(state["preset"]), targets, int(state["active_target"]), configure, cmps, prog)
    except (KeyError, TypeError, ValueError) as exc:
        raise StateFileError(f"the state file does not describe a lab: {type(exc).__name__}: {exc}") from exc


def restore(engine: Engine, state: dict[str, Any]) -> None:
    """Rebuild the saved lab through commands (each validated as if it came over REST).

    A file refused by :func:`plan` leaves the lab untouched. What only the lab can check (a
    target out of this arm's reach, errors of another length than the period) is refused
    part-way; the lab is then put back to the preset, pace and speed it had (as at start).
    """
    p = plan(state)
    before = engine.snapshot()
    try:
        engine.call(c.ApplyPreset(p.preset))
        engine.call(c.SetTargets(p.targets, p.active_target))
        engine.call(p.configure)
        for j, loaded in enumerate(p.cmps):
            engine.call(c.LoadCMP(j, loaded))
        engine.call(c.SetTargets(None, p.active_target))  # LoadCMP moved each target to its DMP
        if p.progress is not None:
            engine.call(c.RestoreProgress(p.progress))  # last: the commands above reset the history
    except (TypeError, ValueError, CMPError) as exc:
        engine.call(c.ApplyPreset(before.preset))
        engine.call(c.Configure(pace=before.pace, speed=before.speed))
        raise StateFileError(f"the state file does not fit this lab: {type(exc).__name__}: {exc}") from exc


class StateKeeper:
    """A thread that saves the lab's state every ``interval`` seconds when it changed, and at stop."""

    def __init__(self, engine: Engine, path: Path, interval: float = 5.0):
        self.engine, self.path, self.interval = engine, Path(path), interval
        self.saves = 0
        self.last_error: str | None = None
        self._saved_version = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cmp-state-keeper", daemon=True)

    def load(self) -> bool:
        """Restore the file's state if there is one (before learning starts); True if restored."""
        state = read(self.path)
        if state is None:
            return False
        restore(self.engine, state)
        self._saved_version = self.engine.snapshot().version
        return True

    def start(self) -> None:
        self._thread.start()

    def save_now(self) -> None:
        version = self.engine.snapshot().version
        try:
            save(self.engine, self.path)
        except Exception as exc:  # noqa: BLE001 - a failed save is reported, never fatal
            self.last_error = f"{type(exc).__name__}: {exc}"
            return
        self._saved_version, self.last_error = version, None
        self.saves += 1

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            if self.engine.alive and self.engine.snapshot().version != self._saved_version:
                self.save_now()

    def stop(self) -> None:
        """Stop the thread and save one last time (the engine must still run)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(self.interval + 30)
        if self.engine.alive:
            self.save_now()
