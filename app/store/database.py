"""SQLite databases of the lab (standard library ``sqlite3``): one way to open, version and write them.

    open_database(path, name, migrations) -> connection in WAL mode, synchronous=NORMAL, schema current
    with transaction(con): ...            -> one atomic write (BEGIN IMMEDIATE ... COMMIT, or ROLLBACK)

WAL with ``synchronous=NORMAL``: a commit is a few appended pages and no fsync (the WAL is synced at
checkpoints), so a killed process loses nothing committed; a power cut may lose the last commits,
never the file's consistency. The ``schema`` table records, per named schema, how many of its
migrations ran; a file written by a newer lab (more migrations than this one knows) is refused
rather than misread. The lab's state file (:mod:`app.store.lab_state`) is one such database.
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Iterator, Sequence
from pathlib import Path

HEADER = b"SQLite format 3\x00"


class DatabaseError(ValueError):
    """A file that is not a database this lab can use."""


def is_database(path: Path) -> bool:
    """True for an SQLite file (or an empty one, which SQLite makes a database)."""
    with open(path, "rb") as f:
        head = f.read(len(HEADER))
    return head == HEADER or head == b""


def open_database(path: Path, name: str, migrations: Sequence[str]) -> sqlite3.Connection:
    """Open (creating it if need be) the database at ``path`` with schema ``name`` brought up to
    date by ``migrations`` (SQL scripts, in order, each run once in its own transaction).

    The connection may be handed to another thread (``check_same_thread=False``): the caller
    makes sure only one thread uses it at a time. DatabaseError when the file is not SQLite or
    was written by a newer lab.
    """
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    try:
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=NORMAL")
        con.execute("CREATE TABLE IF NOT EXISTS schema (name TEXT PRIMARY KEY, version INTEGER NOT NULL)")
        row = con.execute("SELECT version FROM schema WHERE name = ?", (name,)).fetchone()
        version = 0 if row is None else int(row[0])
        if version > len(migrations):
            raise DatabaseError(
                f"{path} has {name} schema version {version}; this lab knows versions up to {len(migrations)}"
            )
        for v in range(version, len(migrations)):
            with transaction(con):
                _script(con, migrations[v])
                con.execute("INSERT OR REPLACE INTO schema (name, version) VALUES (?, ?)", (name, v + 1))
    except sqlite3.DatabaseError as exc:
        con.close()
        raise DatabaseError(f"{path} is not a database this lab can use: {exc}") from None
    except BaseException:
        con.close()
        raise
    return con


def _script(con: sqlite3.Connection, sql: str) -> None:
    """Run the statements of ``sql`` one by one (``executescript`` would commit the transaction)."""
    for statement in sql.split(";"):
        if statement.strip():
            con.execute(statement)


@contextlib.contextmanager
def transaction(con: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One atomic write: everything inside is committed together, or rolled back on an exception."""
    con.execute("BEGIN IMMEDIATE")
    try:
        yield con
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


def files_of(path: Path) -> list[Path]:
    """The database's files: itself, and its write-ahead log and shared memory when present."""
    path = Path(path)
    return [p for p in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")) if p.exists()]
