"""The lab's state on disk (``--state-file PATH``): config, targets and every learned CMP survive a restart.

What is saved is what a user set up and what the arm learned: the preset, gains, robot, wall,
pace, speed, the targets and the active one, and each target's CMP (as ``GET /api/cmp`` returns
it). The history and the stored time series are not: after a restart learning continues from
the saved torque primitives at iteration 0.

Saving and restoring go through the engine's ordinary commands, so this module never touches the
lab itself: :func:`capture` reads the snapshot and asks for each CMP; :func:`restore` queues the
commands that rebuild it. :class:`StateKeeper` saves (atomically) every ``interval`` seconds when
the snapshot's config or weights may have changed, and once more at shutdown.
"""

from __future__ import annotations

import json
import threading
from dataclasses import asdict
from pathlib import Path
from typing import Any

from app import commands as c
from app.atomic import atomic_write
from app.cmp_io import build_cmp
from app.engine import Engine
from cmp.errors import CMPError

FORMAT = "cmp-lab/state"
FORMAT_VERSION = 1


class StateFileError(CMPError, ValueError):
    """A state file that this lab cannot read."""


def capture(engine: Engine) -> dict[str, Any]:
    """Everything to save, as JSON-able data (asks the engine for each target's CMP)."""
    s = engine.snapshot()
    cmps = [engine.call(c.ExportCMP(j)) for j in range(len(s.targets))]
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "preset": s.preset,
        "pace": s.pace,
        "speed": s.speed,
        "targets": [list(t) for t in s.targets],
        "active_target": s.active_target,
        "gains": asdict(s.gains),
        "robot": asdict(s.robot),
        "wall": {**asdict(s.wall), "point": list(s.wall.point), "normal": list(s.wall.normal)},
        "cmps": cmps,
    }


def save(engine: Engine, path: Path) -> None:
    atomic_write(Path(path), json.dumps(capture(engine), allow_nan=False).encode())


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
    if body.get("format_version") != FORMAT_VERSION:
        version = body.get("format_version")
        raise StateFileError(f"{path} has format version {version!r}; this lab reads {FORMAT_VERSION}")
    return body


def restore(engine: Engine, state: dict[str, Any]) -> None:
    """Rebuild the saved lab through commands (each validated as if it came over REST)."""
    try:
        engine.call(c.ApplyPreset(str(state["preset"])))
        targets = tuple((float(x), float(y)) for x, y in state["targets"])
        engine.call(c.SetTargets(targets, int(state["active_target"])))
        wall = {k: tuple(v) if isinstance(v, list) else v for k, v in state["wall"].items()}
        engine.call(
            c.Configure(
                gains=c.freeze(state["gains"]),
                robot=c.freeze(state["robot"]),
                wall=c.freeze(wall),
                pace=state["pace"],
                speed=float(state["speed"]),
            )
        )
        for j, cmp_json in enumerate(state["cmps"]):
            engine.call(c.LoadCMP(j, build_cmp(cmp_json)))
        engine.call(c.SetTargets(None, int(state["active_target"])))  # LoadCMP moved each target to its DMP
    except (KeyError, TypeError, ValueError) as exc:
        raise StateFileError(f"the state file does not describe a lab: {type(exc).__name__}: {exc}") from exc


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
