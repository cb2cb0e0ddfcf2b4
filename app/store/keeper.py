"""The state keeper: restores ``--state-file`` at start, then saves after every iteration and change.

    start:  SQLite file -> restore it | JSON file (version 1 or 2) -> import it, move it aside to
            PATH.imported-v1/-v2, and continue in a new SQLite file at PATH | no file -> a new one
    run:    the engine calls :meth:`StateKeeper.save` on its own thread, before it publishes the
            snapshot of a completed iteration or of a change (commands), so what any reader has
            seen is already committed: a SIGKILL loses at most the iteration under way.
    stop:   detach from the engine (a last save), close the database.

A save between iterations is one small transaction (:class:`app.store.state_db.StateWriter`): the
new history rows, each target's TP weights and learning state; the config and the CMPs are
written only after a command. A save that fails is reported (:meth:`status`), never fatal.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

from app.engine import commands as c
from app.engine.cmp_io import export_cmp
from app.engine.engine import Engine
from app.engine.lab import Lab
from app.engine.snapshot import Snapshot
from app.store import lab_state, state_db
from app.store.database import DatabaseError, files_of, is_database, open_database
from cmp.errors import ParameterError


def open_state(path: Path) -> sqlite3.Connection:
    try:
        return open_database(path, state_db.SCHEMA, state_db.MIGRATIONS)
    except DatabaseError as exc:
        raise lab_state.StateFileError(str(exc)) from None


class StateKeeper:
    """Keeps one lab's state in the SQLite database at ``path`` (see the module docstring)."""

    def __init__(self, engine: Engine, path: Path):
        self.engine, self.path = engine, Path(path)
        self.imported: Path | None = None  # where an imported JSON file was moved
        self.last_error: str | None = None
        self._writer: state_db.StateWriter | None = None

    # --- start -------------------------------------------------------------------------------
    def load(self) -> bool:
        """Restore the file's state if there is one (before learning starts); True if restored.
        StateFileError when the file cannot be read or does not fit; the lab is then unchanged."""
        if not self.path.exists():
            return False
        if not is_database(self.path):
            return self._import_json()
        con = open_state(self.path)
        try:
            saved = state_db.read(con)
            if saved is not None:
                state, prog, details_from = saved
                lab_state.restore(self.engine, state, prog)
        except (ValueError, KeyError, TypeError, ParameterError, sqlite3.DatabaseError) as exc:
            con.close()
            if isinstance(exc, lab_state.StateFileError):
                raise
            raise lab_state.StateFileError(f"{self.path} does not describe a lab: {type(exc).__name__}: {exc}") from exc
        self._writer = state_db.StateWriter(con)
        if saved is not None:
            self._writer.adopt(self.engine.snapshot().history, details_from)
        return saved is not None

    def _import_json(self) -> bool:
        state = lab_state.read_json(self.path)
        lab_state.restore(self.engine, state)
        self.imported = self.path.with_name(f"{self.path.name}.imported-v{state['format_version']}")
        self.path.replace(self.imported)
        return True

    def start(self) -> None:
        """Attach to the engine: the first save (config, CMPs, all history) happens at once."""
        if self._writer is None:
            self._writer = state_db.StateWriter(open_state(self.path))
        self.engine.call(c.Keep(self))

    def move_aside(self) -> Path:
        """Move an unreadable file (and its WAL) aside to ``PATH.unreadable``; the path where it went."""
        aside = self.path.with_name(self.path.name + ".unreadable")
        for p in files_of(self.path):
            p.replace(aside.with_name(aside.name + p.name[len(self.path.name) :]))
        return aside

    # --- on the engine thread ----------------------------------------------------------------
    def save(self, lab: Lab, snap: Snapshot, config: bool) -> None:
        """Save what changed: called by the engine before it publishes ``snap``."""
        w = self._writer
        if w is None or not (config or w.behind(snap.history)):
            return
        cmps = lab.setup.cmps
        record = state_db.Record(
            lab_state.config_of(snap) if config else None,
            [export_cmp(cm, j) for j, cm in enumerate(cmps)] if config else None,
            [(cm.tp.w, cm.tp.P) for cm in cmps],
            tuple(cm.learning_state() for cm in cmps),
            snap.history,
        )
        try:
            w.write(record)
            self.last_error = None
        except Exception as exc:  # noqa: BLE001 - a failed save is reported, never fatal
            self.last_error = f"{type(exc).__name__}: {exc}"

    # --- stop --------------------------------------------------------------------------------
    def stop(self) -> None:
        """Detach from the engine (which saves one last time) and close the database."""
        if self.engine.alive:
            try:
                self.engine.call(c.Keep(None))
            except Exception as exc:  # noqa: BLE001 - the engine may be stopping: report, then close
                self.last_error = f"{type(exc).__name__}: {exc}"
        if self._writer is not None:
            self._writer.con.close()
            self._writer = None

    def status(self) -> dict[str, Any]:
        """For ``GET /api/health``: saves so far, the last, longest and mean save [ms], the last error."""
        w = self._writer
        return {
            "path": str(self.path),
            "saves": w.saves if w else 0,
            "last_save_ms": round(w.last_save_s * 1e3, 3) if w else None,
            "max_save_ms": round(w.max_save_s * 1e3, 3) if w else None,
            "mean_save_ms": round(w.total_save_s / w.saves * 1e3, 3) if w and w.saves else None,
            "last_error": self.last_error,
        }
