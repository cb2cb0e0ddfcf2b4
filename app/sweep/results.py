"""A sweep's results on disk: ``OUT/runs.jsonl``, the journal, and ``OUT/results.csv``, the table.

    a run finishes -> its row is appended to runs.jsonl as one line, flushed and fsynced
                   -> results.csv is rewritten atomically from all rows (at most about once a
                      second, and always at the end or on Ctrl-C)

A kill at any moment leaves results.csv whole (the last version, :func:`app.store.atomic.atomic_write`)
and runs.jsonl with every finished row but at most a torn last line, which reading skips. The next
sweep into OUT reads both (the journal wins), skips the runs they hold and rewrites results.csv.
Rows of status ``crashed`` (a worker died) are run again, and so are rows computed by other code
(their ``code`` is not this installation's, :mod:`app.sweep.version`); every other row is final.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from app.store.atomic import atomic_write
from app.sweep.experiment import META

JOURNAL, TABLE = "runs.jsonl", "results.csv"
RETRIED = {"crashed"}
"""Statuses a new sweep runs again (a worker that died may have been killed from outside)."""


class Results:
    """Every row of the sweep in ``out``, by run id, in the order of ``order`` (then the others).
    ``code``: the fingerprint a row must have to be done (None: any)."""

    def __init__(self, out: Path, order: list[str] | None = None, min_interval: float = 1.0, code: str | None = None):
        self.out = Path(out)
        self.code = code
        self.out.mkdir(parents=True, exist_ok=True)
        self.rows: dict[str, dict[str, Any]] = {}
        self.order = order or []
        self.min_interval = min_interval
        self._written = 0.0
        self._cost = 0.0
        for row in read_table(self.out / TABLE) + read_journal(self.out / JOURNAL):
            self.rows[row["run_id"]] = row
        self._journal = open(self.out / JOURNAL, "a+b")  # noqa: SIM115 (closed by close())
        self._journal.seek(0, os.SEEK_END)
        if self._journal.tell():
            self._journal.seek(-1, os.SEEK_END)
            if self._journal.read(1) != b"\n":  # a torn last line: the next row starts afresh
                self._journal.write(b"\n")

    def done(self, run_id: str) -> bool:
        row = self.rows.get(run_id)
        return row is not None and row["status"] not in RETRIED and not self.stale(run_id)

    def stale(self, run_id: str) -> bool:
        """Whether the run has a row computed by other code (rows from before fingerprints count so)."""
        row = self.rows.get(run_id)
        return row is not None and self.code is not None and row.get("code") != self.code

    def add(self, row: dict[str, Any]) -> None:
        """Record one finished run: in the journal at once, in the table soon."""
        self.rows[row["run_id"]] = row
        self._journal.write((json.dumps(row, allow_nan=True) + "\n").encode())
        self._journal.flush()
        os.fsync(self._journal.fileno())
        # rewriting a long table every row would cost O(rows^2): at most once a second, and never
        # more than a twentieth of the time
        if time.monotonic() - self._written >= max(self.min_interval, 20 * self._cost):
            self.write_table()

    def write_table(self) -> None:
        t0 = time.monotonic()
        atomic_write(self.out / TABLE, to_csv(self.ordered()).encode(), before_replace=_readable)
        self._written = time.monotonic()
        self._cost = self._written - t0

    def ordered(self) -> list[dict[str, Any]]:
        first = [self.rows[i] for i in dict.fromkeys(self.order) if i in self.rows]
        seen = {r["run_id"] for r in first}
        return first + [r for i, r in self.rows.items() if i not in seen]

    def close(self) -> None:
        self.write_table()
        self._journal.close()


def _readable(tmp: Path) -> None:
    """A table as readable as any file the user writes (a temporary file is made 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o666 & ~umask)


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """run_id, the parameters, status ... host, then the metrics, each in the order first seen (a
    row is its id, its parameters, then its status and the rest)."""
    params: dict[str, None] = {}
    rest: dict[str, None] = {}
    for r in rows:
        names = list(r)
        cut = names.index("status") if "status" in names else len(names)
        params.update(dict.fromkeys(k for k in names[:cut] if k != "run_id"))
        rest.update(dict.fromkeys(names[cut:]))
    meta = [k for k in META[1:] if k in rest]
    return ["run_id", *params, *meta, *[k for k in rest if k not in meta and k not in params]]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return str(v)


def to_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = columns(rows)
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def read_journal(path: Path) -> list[dict[str, Any]]:
    """The rows of a journal; a torn line (a kill mid-write) is skipped."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_bytes().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and "run_id" in row and "status" in row:
            rows.append(row)
    return rows


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.csv (cells as text: enough to know which runs are done)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("run_id") and r.get("status")]
