"""The learning history, bounded: a compact summary of every iteration, details of the recent ones.

    HistoryLog (engine thread, append-only)          HistoryView (a snapshot's, immutable)
    summary: float64 rows in chunks of CHUNK  ---->  (log, n): reads rows < n, which never change
    window: the last ``details`` entries      ---->  a tuple of them (O(details) per publication)

Every iteration keeps one summary row (:data:`COLUMNS`: mean, std and worst RMS error over the
targets, the largest error, whether it diverged), 40 bytes, in numpy chunks that are filled and
never rewritten, so a view of the first n rows costs nothing to make and stays valid while the
log grows. Only the last ``details`` iterations keep their per-target :class:`TargetResult`\\ s
(divergence reasons included) and their ``GET /api/history`` JSON, made once when the iteration
closes. A reset starts a new log; nothing in a view ever changes.

:func:`buckets` downsamples rows for plots: consecutive iterations in buckets of equal size, each
with the mean of the bucket's mean and std errors, its worst RMS and largest error (so a spike
stays visible), and the number of diverged iterations in it (so a divergence does too).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np


@dataclass(frozen=True)
class TargetResult:
    rms_error_m: float
    max_error_m: float
    diverged: str | None


@dataclass(frozen=True)
class HistoryEntry:
    """One iteration: every target executed once."""

    iteration: int  # 1-based
    mean_rms_error_m: float
    max_error_m: float
    targets: tuple[TargetResult, ...]  # empty for an iteration older than the details window
    diverged: bool
    std_rms_error_m: float = math.nan  # over the targets
    worst_rms_error_m: float = math.nan  # the largest target's RMS error


CHUNK = 4096  # [-], summary rows allocated at once (160 kB)
COLUMNS = ("mean_rms_error_m", "std_rms_error_m", "worst_rms_error_m", "max_error_m", "diverged")
MEAN, STD, WORST, MAX, DIVERGED = range(len(COLUMNS))


def entry_of(iteration: int, targets: tuple[TargetResult, ...]) -> HistoryEntry:
    """The history entry of one iteration from its per-target results (at least one)."""
    rms = np.array([t.rms_error_m for t in targets], float)
    return HistoryEntry(
        iteration,
        float(np.mean(rms)),
        float(max(t.max_error_m for t in targets)),
        targets,
        any(t.diverged for t in targets),
        float(np.std(rms)),
        float(np.max(rms)),
    )


def summary_row(h: HistoryEntry) -> tuple[float, ...]:
    return (h.mean_rms_error_m, h.std_rms_error_m, h.worst_rms_error_m, h.max_error_m, float(h.diverged))


class HistoryLog:
    """The history of one learning run (since the last reset); only the engine thread appends."""

    def __init__(self, details: int, encode=None):
        self.details = details
        self._encode = encode  # HistoryEntry -> its JSON bytes (app.engine.serialize), or None
        self._chunks: list[np.ndarray] = []
        self._n = 0
        self._window: deque[tuple[HistoryEntry, bytes]] = deque(maxlen=details)
        self.pages: dict[tuple[int, int], bytes] = {}  # JSON of summary-only pages, by last read (serialize)

    def __len__(self) -> int:
        return self._n

    def append(self, h: HistoryEntry) -> None:
        """Add the next iteration (``h.iteration`` must be ``len(self) + 1``)."""
        if h.iteration != self._n + 1:
            raise ValueError(f"history entry {h.iteration} after {self._n} iterations")
        self._put_row(summary_row(h))
        self._window.append((h, self._encode(h) if self._encode else b""))

    def _put_row(self, row) -> None:
        i = self._n
        if i % CHUNK == 0:
            self._chunks.append(np.full((CHUNK, len(COLUMNS)), np.nan))
        self._chunks[-1][i % CHUNK] = row
        self._n = i + 1  # after the row is written: a reader of rows < n never sees it half done

    @classmethod
    def restored(cls, summary: np.ndarray, window: Iterable[HistoryEntry], details: int, encode=None) -> HistoryLog:
        """A log of ``len(summary)`` iterations (rows as :data:`COLUMNS`) whose last entries are ``window``."""
        log = cls(details, encode)
        for row in np.asarray(summary, float).reshape(-1, len(COLUMNS)):
            log._put_row(row)
        for h in window:
            log._window.append((h, encode(h) if encode else b""))
        return log

    def view(self) -> HistoryView:
        """The history as of now, for a snapshot: O(details), whatever the run's length."""
        return HistoryView(self, self._n, tuple(self._window))

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Summary rows lo..hi-1 (0-based, hi <= len) as one (hi - lo, 5) array (a copy)."""
        if hi <= lo:
            return np.empty((0, len(COLUMNS)))
        first, last = lo // CHUNK, (hi - 1) // CHUNK
        parts = [self._chunks[c][max(lo - c * CHUNK, 0) : min(hi - c * CHUNK, CHUNK)] for c in range(first, last + 1)]
        return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()


@dataclass(frozen=True, eq=False)
class HistoryView(Sequence[HistoryEntry]):
    """The first ``n`` iterations of a log; entry i is iteration i + 1. Entries older than the
    details window are summaries: their ``targets`` is empty."""

    log: HistoryLog | None
    n: int
    window: tuple[tuple[HistoryEntry, bytes], ...]  # the last len(window) iterations, with their JSON

    @classmethod
    def of(cls, entries: Sequence[HistoryEntry], details: int | None = None, encode=None) -> HistoryView:
        """A view of these entries (iterations 1..len), all of them detailed unless ``details`` is less."""
        log = HistoryLog(len(entries) if details is None else details, encode)
        for h in entries:
            log.append(h)
        return log.view()

    @property
    def details_from(self) -> int:
        """The first iteration that has its per-target details (n + 1: none)."""
        return self.n - len(self.window) + 1

    def __len__(self) -> int:
        return self.n

    @overload
    def __getitem__(self, i: int) -> HistoryEntry: ...
    @overload
    def __getitem__(self, i: slice) -> list[HistoryEntry]: ...
    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.n))]
        if i < 0:
            i += self.n
        if not 0 <= i < self.n:
            raise IndexError(i)
        k = i - (self.n - len(self.window))
        if k >= 0:
            return self.window[k][0]
        return self._summary_entry(i + 1, self.rows(i, i + 1)[0])

    def __iter__(self) -> Iterator[HistoryEntry]:
        return (self[i] for i in range(self.n))

    def __eq__(self, other: object) -> bool:
        """Equal histories: the same summaries (NaN equal to NaN) and the same detailed entries."""
        if not isinstance(other, HistoryView):
            return NotImplemented
        return (
            self.n == other.n
            and np.array_equal(self.rows(0, self.n), other.rows(0, other.n), equal_nan=True)
            and [h for h, _ in self.window] == [h for h, _ in other.window]
        )

    __hash__ = None  # type: ignore[assignment]

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Summary rows of iterations lo + 1..hi (clipped to this view)."""
        lo, hi = max(lo, 0), min(hi, self.n)
        if self.log is None or hi <= lo:
            return np.empty((0, len(COLUMNS)))
        return self.log.rows(lo, hi)

    @staticmethod
    def _summary_entry(iteration: int, row: np.ndarray) -> HistoryEntry:
        m, s, w, x, d = (float(v) for v in row)
        return HistoryEntry(iteration, m, x, (), bool(d), s, w)

    @property
    def last(self) -> HistoryEntry | None:
        return self[-1] if self.n else None


EMPTY = HistoryView(None, 0, ())


@dataclass(frozen=True)
class Buckets:
    """Downsampled history: bucket k covers iterations first[k]..last[k]; columns as :data:`COLUMNS`,
    except that ``diverged`` counts the diverged iterations of the bucket."""

    first: np.ndarray  # (k,) int
    last: np.ndarray  # (k,) int
    values: np.ndarray  # (k, 5)

    @property
    def size(self) -> int:
        """[-] iterations per bucket (the last one may hold fewer)."""
        return int(self.last[0] - self.first[0] + 1) if len(self.first) else 1


def bucket_size(count: int, max_points: int) -> int:
    return max(1, math.ceil(count / max_points))


def buckets(view: HistoryView, since: int, max_points: int) -> Buckets:
    """Iterations since + 1..n in at most ``max_points`` buckets of ``ceil(count / max_points)``
    consecutive iterations: mean of the means and stds, max of the worst and largest errors
    (NaN of a diverged iteration ignored), and the count of diverged iterations."""
    rows = view.rows(since, view.n)
    count = len(rows)
    b = bucket_size(count, max_points)
    k = math.ceil(count / b)
    first = since + 1 + b * np.arange(k)
    last = np.minimum(first + b - 1, view.n)
    padded = np.full((k * b, len(COLUMNS)), np.nan)
    padded[:count] = rows
    cube = padded.reshape(k, b, len(COLUMNS))
    values = np.empty((k, len(COLUMNS)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a bucket of diverged iterations only: NaN
        values[:, MEAN] = np.nanmean(cube[:, :, MEAN], axis=1)
        values[:, STD] = np.nanmean(cube[:, :, STD], axis=1)
        values[:, WORST] = np.nanmax(cube[:, :, WORST], axis=1)
        values[:, MAX] = np.nanmax(cube[:, :, MAX], axis=1)
    values[:, DIVERGED] = np.nansum(cube[:, :, DIVERGED], axis=1)
    return Buckets(first, last, values)
