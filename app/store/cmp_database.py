"""The CMP database: one SQLite file (:mod:`app.store.database`), one row per learned CMP.

    cmps   id, name (unique or NULL), robot, target_x/y/z [m], start_x/y/z [m], period_s,
           payload_kg, inertia_scale, mass_scale, gains (JSON), iterations, final_rms_error_m,
           learning_gain, lead_s, saved_at [s since the epoch], cmp (the JSON of GET /api/cmp),
           gravity, gravity_compensation (NULL: not known)
    library_imports   folder, imported_at, files: the JSON library folders already imported

A row holds the task's parameters (what it was learned for), how it was learned, and the CMP itself
as :func:`app.engine.cmp_io.export_cmp` writes it; a 2-D task has NULL z. Every save is one
transaction (:func:`app.store.database.transaction`): :meth:`CMPDatabase.add_many` commits its rows
together or not at all, and a writer killed at any point leaves every committed row readable (WAL).
Rows are queried by robot and by region (a box, or a radius around a point, on the target), and
:meth:`CMPDatabase.compatible` selects the rows one prediction may use (same robot, start, period
and gains: :mod:`cmp.generalisation`); :meth:`CMPDatabase.stored_cmps` turns rows into its samples.

**One source of truth.** The database is where learned CMPs live. The named CMP library of JSON
files (:mod:`app.store.library`) moves in: :meth:`CMPDatabase.import_library` copies its files as
named rows (their task read from the CMP: start y0, period, target the point of the DMP's period
farthest from the start), and a file becomes an export format (:meth:`CMPDatabase.export_file`
writes the library's format, which ``PUT /api/cmp`` and the import read).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.engine.cmp_io import build_cmp
from app.store.database import open_database, transaction
from app.store.library import FORMAT, FORMAT_VERSION, Library, LibraryError, check_name
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.generalisation import StoredCMP, query_of

SCHEMA = "cmp-lab/cmp-database"
MIGRATIONS = (
    """
    CREATE TABLE cmps (
        id INTEGER PRIMARY KEY AUTOINCREMENT, name TEXT UNIQUE, robot TEXT NOT NULL,
        target_x REAL NOT NULL, target_y REAL NOT NULL, target_z REAL,
        start_x REAL NOT NULL, start_y REAL NOT NULL, start_z REAL,
        period_s REAL NOT NULL, payload_kg REAL NOT NULL, inertia_scale REAL NOT NULL, mass_scale REAL NOT NULL,
        gains TEXT NOT NULL, iterations INTEGER, final_rms_error_m REAL, learning_gain REAL, lead_s REAL,
        saved_at REAL NOT NULL, cmp TEXT NOT NULL
    );
    CREATE INDEX cmps_robot_target ON cmps (robot, target_x, target_y)
    """,
    # 2: gravity and its compensation (NULL: not known, rows saved before), and which JSON library
    # folders were imported (each once: a row deleted afterwards is not imported again)
    """
    ALTER TABLE cmps ADD COLUMN gravity INTEGER;
    ALTER TABLE cmps ADD COLUMN gravity_compensation INTEGER;
    CREATE TABLE library_imports (folder TEXT PRIMARY KEY, imported_at REAL NOT NULL, files INTEGER NOT NULL)
    """,
)
TOLERANCE = 1e-9  # [m], [s]: starts and periods this close are the same (compatible)
COLUMNS = (
    "id, name, robot, target_x, target_y, target_z, start_x, start_y, start_z, period_s, payload_kg, "
    "inertia_scale, mass_scale, gains, iterations, final_rms_error_m, learning_gain, lead_s, saved_at, cmp, "
    "gravity, gravity_compensation"
)


@dataclass(frozen=True)
class Task:
    """What a CMP was learned for: robot, target and start [m] (2 or 3 numbers), period [s], the
    dynamics conditions (payload [kg], inertia and mass scales) and the gains of Eq. (8)."""

    robot: str
    target: tuple[float, ...]
    start: tuple[float, ...]
    period_s: float
    payload_kg: float = 0.0
    inertia_scale: float = 1.0
    mass_scale: float = 1.0
    gains: Gains = field(default_factory=Gains)
    gravity: bool | None = None  # None: not known (a row saved before the lab recorded it)
    gravity_compensation: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", tuple(float(x) for x in self.target))
        object.__setattr__(self, "start", tuple(float(x) for x in self.start))
        if len(self.target) not in (2, 3) or len(self.start) != len(self.target):
            raise ParameterError(f"target and start must both have 2 or 3 numbers, got {self.target}, {self.start}")
        numbers = (*self.target, *self.start, self.period_s, self.payload_kg, self.inertia_scale, self.mass_scale)
        if not all(math.isfinite(x) for x in numbers):
            raise ParameterError(f"a task's numbers must be finite, got {self}")
        if not (self.period_s > 0 and self.inertia_scale > 0 and self.mass_scale > 0 and self.payload_kg >= 0):
            raise ParameterError("period and scales must be positive and the payload not negative")
        if not self.robot:
            raise ParameterError("a task needs its robot's name")


@dataclass(frozen=True)
class Learned:
    """One CMP to save: its task, how it was learned (iterations, final RMS error [m], the learning
    gain and lead [s] it ended with; None where unknown), its JSON (``GET /api/cmp``) and an
    optional unique name (a library entry)."""

    task: Task
    cmp: dict[str, Any]
    iterations: int | None = None
    final_rms_error_m: float | None = None
    learning_gain: float | None = None
    lead_s: float | None = None
    name: str | None = None


@dataclass(frozen=True)
class Row(Learned):
    """A saved CMP: :class:`Learned` with its id and the time it was saved [s since the epoch]."""

    id: int = 0
    saved_at: float = 0.0


def _xyz(v: Sequence[float]) -> tuple[float, float, float | None]:
    return (v[0], v[1], v[2] if len(v) == 3 else None)


def _check(item: Learned) -> None:
    """The CMP must load (:func:`build_cmp`) and belong to its task (start, period, dimension)."""
    loaded = build_cmp(item.cmp)
    t = item.task
    if loaded.dmp.y0.shape != (len(t.start),) or not np.allclose(loaded.dmp.y0, t.start, atol=1e-6):
        raise ParameterError(f"the CMP starts at {loaded.dmp.y0.tolist()}, its task at {list(t.start)}")
    if abs(loaded.dmp.period - t.period_s) > 1e-6 * t.period_s:
        raise ParameterError(f"the CMP's period is {loaded.dmp.period:g} s, its task's {t.period_s:g} s")
    if item.name is not None:
        check_name(item.name)


class CMPDatabase:
    """One database file. Methods are not thread-safe: one thread uses an instance at a time."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.con = open_database(self.path, SCHEMA, MIGRATIONS)

    def close(self) -> None:
        self.con.close()

    def __enter__(self) -> CMPDatabase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add(self, item: Learned) -> int:
        """Save one CMP (one transaction); its id."""
        return self.add_many([item])[0]

    def add_many(self, items: Iterable[Learned], validate: bool = True) -> list[int]:
        """Save CMPs in one transaction: all or none. ``validate`` loads each CMP first
        (ParameterError, nothing saved, if one does not load or does not match its task)."""
        items = list(items)
        if validate:
            for item in items:
                _check(item)
        now = time.time()
        with transaction(self.con):
            return [self._insert(it, now) for it in items]

    def _insert(self, it: Learned, now: float) -> int:
        t = it.task
        flags = [None if b is None else int(b) for b in (t.gravity, t.gravity_compensation)]
        cur = self.con.execute(
            f"INSERT INTO cmps ({COLUMNS.split(', ', 1)[1]}) VALUES ({', '.join('?' * 21)})",
            (
                it.name,
                t.robot,
                *_xyz(t.target),
                *_xyz(t.start),
                t.period_s,
                t.payload_kg,
                t.inertia_scale,
                t.mass_scale,
                json.dumps(asdict(t.gains)),
                it.iterations,
                it.final_rms_error_m,
                it.learning_gain,
                it.lead_s,
                now,
                json.dumps(it.cmp, allow_nan=False),
                *flags,
            ),
        )
        return int(cur.lastrowid or 0)

    # --- named rows: the CMP library ----------------------------------------------------------------
    def named(self) -> list[tuple[str, float, int]]:
        """The named rows (the library): (name, saved_at [s since the epoch], size of the CMP's JSON [B]), by name."""
        sql = "SELECT name, saved_at, length(cmp) FROM cmps WHERE name IS NOT NULL ORDER BY name"
        return [(str(n), float(at), int(size)) for n, at, size in self.con.execute(sql)]

    def get_named(self, name: str) -> Row:
        rows = self._select("WHERE name = ?", (name,))
        if not rows:
            raise KeyError(f"no CMP named {name!r} in {self.path}")
        return rows[0]

    def put_named(self, item: Learned) -> int:
        """Save a named CMP, replacing the row of that name if there is one, in one transaction; its id."""
        if item.name is None:
            raise ParameterError("put_named needs a name")
        _check(item)
        with transaction(self.con):
            self.con.execute("DELETE FROM cmps WHERE name = ?", (item.name,))
            return self._insert(item, time.time())

    def delete_named(self, name: str) -> None:
        with transaction(self.con):
            if self.con.execute("DELETE FROM cmps WHERE name = ?", (name,)).rowcount == 0:
                raise KeyError(f"no CMP named {name!r} in {self.path}")

    def get(self, row_id: int) -> Row:
        rows = self._select("WHERE id = ?", (row_id,))
        if not rows:
            raise KeyError(f"no CMP with id {row_id} in {self.path}")
        return rows[0]

    def delete(self, row_id: int) -> None:
        with transaction(self.con):
            if self.con.execute("DELETE FROM cmps WHERE id = ?", (row_id,)).rowcount == 0:
                raise KeyError(f"no CMP with id {row_id} in {self.path}")

    def count(self, robot: str | None = None) -> int:
        where, args = ("WHERE robot = ?", (robot,)) if robot is not None else ("", ())
        return int(self.con.execute(f"SELECT COUNT(*) FROM cmps {where}", args).fetchone()[0])

    def rows(
        self,
        robot: str | None = None,
        box: tuple[Sequence[float], Sequence[float]] | None = None,
        center: Sequence[float] | None = None,
        radius: float | None = None,
    ) -> list[Row]:
        """Rows by robot and region of their target: inside ``box`` (low, high corners, 2 or 3
        numbers each; a 2-D box ignores z) and/or within ``radius`` [m] of ``center``; by id."""
        conds: list[str] = []
        args: list[Any] = []
        if robot is not None:
            conds.append("robot = ?")
            args.append(robot)
        if box is not None:
            lo, hi = box
            for axis, a, b in zip("xyz", lo, hi):
                conds.append(f"target_{axis} BETWEEN ? AND ?")
                args += [float(a), float(b)]
        if (center is None) != (radius is None):
            raise ParameterError("a radius query needs both center and radius")
        if center is not None and radius is not None:
            c = [float(x) for x in center]
            if not (all(math.isfinite(x) for x in c) and math.isfinite(radius) and radius >= 0):
                raise ParameterError(f"center and radius must be finite (radius >= 0), got {c}, {radius}")
            terms = [f"(target_{axis} - ?) * (target_{axis} - ?)" for axis in "xyz"[: len(c)]]
            for axis, x in zip("xyz", c):  # a box around the sphere first: the index can use it
                conds.append(f"target_{axis} BETWEEN ? AND ?")
                args += [x - radius, x + radius]
            conds.append(f"{' + '.join(terms)} <= ?")
            for x in c:
                args += [x, x]
            args.append(radius * radius)
        return self._select(("WHERE " + " AND ".join(conds)) if conds else "", tuple(args))

    def compatible(self, robot: str, start: Sequence[float], period_s: float, gains: Gains | None = None) -> list[Row]:
        """The rows a prediction for this task may use: same robot, start, period (and gains)."""
        where, args = _same_task(robot, start, period_s)
        rows = self._select(where, args)
        return [r for r in rows if gains is None or r.task.gains == gains]

    def compatible_ids(self, robot: str, start: Sequence[float], period_s: float) -> list[int]:
        """The ids of :meth:`compatible`'s rows before the gains are compared: a cheap look (no
        CMP is read) at whether the rows of a task changed."""
        where, args = _same_task(robot, start, period_s)
        return [int(r[0]) for r in self.con.execute(f"SELECT id FROM cmps {where} ORDER BY id", args)]

    def _select(self, where: str, args: tuple) -> list[Row]:
        return [_row(r) for r in self.con.execute(f"SELECT {COLUMNS} FROM cmps {where} ORDER BY id", args)]

    def import_library(self, folder: Path | str, robot: str, payload_kg: float = 0.0) -> list[int]:
        """Copy the JSON library's files into the database as named rows of ``robot``, in one
        transaction (names already in the database are skipped); the files are left as they are."""
        lib = Library(folder)
        taken = {r[0] for r in self.con.execute("SELECT name FROM cmps WHERE name IS NOT NULL")}
        items = []
        for entry in lib.list():
            if entry.name in taken:
                continue
            data = lib.load(entry.name)
            loaded = build_cmp(data)
            dmp = loaded.dmp
            path = dmp.rollout(dmp.period / 200.0, 200).y
            target = path[int(np.argmax(np.linalg.norm(path - dmp.y0, axis=1)))]
            task = Task(robot, tuple(target), tuple(dmp.y0), dmp.period, payload_kg, gains=loaded.gains)
            items.append(Learned(task, data, name=entry.name))
        return self.add_many(items)

    def import_library_once(self, folder: Path | str, robot: str) -> list[int] | None:
        """:meth:`import_library` unless this folder was imported before (None then): a row deleted
        after the import stays deleted. The folder is recorded once its rows are committed."""
        key = str(Path(folder).resolve())
        if self.con.execute("SELECT 1 FROM library_imports WHERE folder = ?", (key,)).fetchone():
            return None
        ids = self.import_library(folder, robot)
        with transaction(self.con):
            self.con.execute(
                "INSERT OR REPLACE INTO library_imports (folder, imported_at, files) VALUES (?, ?, ?)",
                (key, time.time(), len(ids)),
            )
        return ids

    def export_file(self, row_id: int) -> dict[str, Any]:
        """A row as a file of the JSON library's format (what :mod:`app.store.library` reads)."""
        row = self.get(row_id)
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "saved_at": row.saved_at, "cmp": row.cmp}

    @staticmethod
    def stored_cmps(rows: Sequence[Row], with_payload: bool = False) -> list[StoredCMP]:
        """The samples of :class:`cmp.generalisation.Generaliser` for rows (their query: the target,
        and the payload if ``with_payload``)."""
        out = []
        for r in rows:
            loaded = build_cmp(r.cmp)
            query = query_of(r.task.target, r.task.payload_kg if with_payload else None)
            out.append(StoredCMP(query, loaded.dmp, loaded.tp_w, loaded.tp_P))
        return out


def _same_task(robot: str, start: Sequence[float], period_s: float) -> tuple[str, tuple]:
    """The WHERE clause of the rows of one robot, start and period (:meth:`CMPDatabase.compatible`)."""
    start = list(start)
    conds = ["robot = ?", "abs(period_s - ?) <= ?"]
    args: list[Any] = [robot, period_s, TOLERANCE * max(1.0, period_s)]
    for axis, x in zip("xyz", start):
        conds.append(f"abs(start_{axis} - ?) <= ?")
        args += [x, TOLERANCE]
    conds.append("start_z IS NULL" if len(start) == 2 else "start_z IS NOT NULL")
    return "WHERE " + " AND ".join(conds), tuple(args)


def _row(r: tuple) -> Row:
    (rid, name, robot, tx, ty, tz, sx, sy, sz, period, payload, inertia, mass, gains, it, err, gain, lead, at, body,
     gravity, compensation) = r  # fmt: skip
    target = (tx, ty) if tz is None else (tx, ty, tz)
    start = (sx, sy) if sz is None else (sx, sy, sz)
    flags = [None if b is None else bool(b) for b in (gravity, compensation)]
    task = Task(robot, target, start, period, payload, inertia, mass, Gains(**json.loads(gains)), *flags)
    return Row(task, json.loads(body), it, err, gain, lead, name, rid, at)


__all__ = ["MIGRATIONS", "SCHEMA", "CMPDatabase", "Learned", "LibraryError", "Row", "Task"]
