"""Snapshots as the JSON of the REST API (plain dicts and lists, SI units)."""

from __future__ import annotations

import contextlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

from app.engine.history import HistoryView, buckets
from app.engine.snapshot import HistoryEntry, RobotState, Snapshot
from cmp.execution import Execution


def state(s: Snapshot) -> dict[str, Any]:
    """``GET /api/state``."""
    g = {**asdict(s.gains), **asdict(s.tp)}  # the REST state's "gains": Eq. (8) and the TP's rates
    return {
        "status": s.status,
        "iteration": s.iteration,
        "pace": s.pace,
        "speed": s.speed,
        "targets": [list(t) for t in s.targets],
        "active_target": s.active_target,
        "gains": g,
        "robot": robot(s.robot),
        "wall": {**asdict(s.wall), "point": list(s.wall.point), "normal": list(s.wall.normal)},
        "last_rms_error_m": s.last_rms_error_m,
        "error": s.error,
        "notice": s.notice,
        "preset": s.preset,
        "y0": list(s.y0),
        "generalise": s.generalise,
        "generalised": [None if g is None else generalised(g) for g in s.generalised],
        "version": s.version,
    }


def generalised(g) -> dict[str, Any]:
    """A predicted target's entry in the state's ``generalised``: where its CMP came from and how sure."""
    return {
        "distance": g.distance,
        "method": g.method,
        "nearest_row": g.nearest_row,
        "rows": g.rows,
        "tp_std_mean_Nm": g.tp_std_mean_Nm,
    }


def robot(r: RobotState) -> dict[str, Any]:
    """The state's ``robot``: which robot, its joints and task dimension, its dynamics conditions."""
    return {**asdict(r), "joint_names": list(r.joint_names)}


def history_entry(h: HistoryEntry) -> dict[str, Any]:
    """One iteration as ``GET /api/history`` lists it; ``targets`` only within the details window."""
    out: dict[str, Any] = {
        "iteration": h.iteration,
        "mean_rms_error_m": h.mean_rms_error_m,
        "std_rms_error_m": h.std_rms_error_m,
        "worst_rms_error_m": h.worst_rms_error_m,
        "max_error_m": h.max_error_m,
        "diverged": h.diverged,
    }
    if h.targets:
        out["targets"] = [
            {"rms_error_m": t.rms_error_m, "max_error_m": t.max_error_m, "diverged": t.diverged} for t in h.targets
        ]
    return out


def entry_json(h: HistoryEntry) -> bytes:
    """The JSON bytes of one entry (made once, when the engine closes the iteration)."""
    return dumps(history_entry(h))


def history(s: Snapshot, since: int = 0) -> dict[str, Any]:
    """``GET /api/history`` without a limit: every iteration after ``since``, as plain data."""
    return json.loads(history_page(s.history, since, limit=max(s.history.n, 1)))


def execution(ex: Execution, target: int) -> dict[str, Any]:
    return {
        "target": target,
        "t": ex.t.tolist(),
        "y_d": ex.y_d.tolist(),
        "y": ex.y.tolist(),
        "q": ex.q.tolist(),
        "tau": ex.tau.tolist(),
        "tau_f": ex.tau_f.tolist(),
        "force": ex.force.tolist(),
        "impulse_Ns": ex.impulse,
        "rms_error_m": ex.rms_error,
        "diverged": ex.diverged,
    }


def iteration(n: int, executions: tuple[Execution, ...]) -> dict[str, Any]:
    """``GET /api/iterations/{n}``: the time series of every target's execution in iteration n."""
    return {"iteration": n, "targets": [execution(ex, j) for j, ex in enumerate(executions)]}


# --- bodies serialized once per published snapshot -------------------------------------------------
def dumps(obj: Any) -> bytes:
    """Strict JSON; a non-finite number (a diverged run's error) becomes null."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        return json.dumps(_finite(obj), separators=(",", ":")).encode()


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _number(x: float) -> str:
    return repr(x) if x - x == 0.0 else "null"  # x - x is NaN for NaN and inf


SUMMARY = (
    '{"iteration":%d,"mean_rms_error_m":%s,"std_rms_error_m":%s,"worst_rms_error_m":%s,"max_error_m":%s,"diverged":%s}'
)


def _summaries_json(first: int, rows) -> bytes:
    """Summary rows as comma-separated JSON objects, row k being iteration first + k."""
    out = []
    for i, (m, sd, w, x, d) in enumerate(rows.tolist()):
        out.append(SUMMARY % (first + i, _number(m), _number(sd), _number(w), _number(x), "true" if d else "false"))
    return ",".join(out).encode()


def _bucket_json(first: int, last: int, row) -> bytes:
    m, sd, w, x, d = (float(v) for v in row)
    return (
        f'{{"iteration":{last},"first_iteration":{first},"last_iteration":{last},'
        f'"mean_rms_error_m":{_number(m)},"std_rms_error_m":{_number(sd)},"worst_rms_error_m":{_number(w)},'
        f'"max_error_m":{_number(x)},"diverged":{"true" if d else "false"},"diverged_iterations":{int(d)}}}'
    ).encode()


def _summary_page(view: HistoryView, since: int, split: int, end: int) -> bytes:
    """The JSON of iterations since + 1..split, all summaries.

    A page that is summaries from end to end (``split == end``: it lies before the details window)
    never changes: its rows are final and a reset makes a new log with its own pages. The log keeps
    the last :data:`PAGES_KEPT` such pages and drops the least recently read first, so a page that
    clients keep reading (the first) stays made whatever else they read. A segment that stops where
    the window begins moves with every iteration and would never be read again: it is made each
    time and not kept, so it cannot push the pages that are read again out.
    """
    if split < end or view.log is None:
        return _summaries_json(since + 1, view.rows(since, split))
    cache, key = view.log.pages, (since, split)
    body = cache.pop(key, None)  # read again: to the end of the (insertion-ordered) dict
    if body is None:
        body = _summaries_json(since + 1, view.rows(since, split))
    cache[key] = body
    with contextlib.suppress(StopIteration, RuntimeError, KeyError):  # two requests trimming at once
        while len(cache) > PAGES_KEPT:
            del cache[next(iter(cache))]  # the least recently read
    return body


def history_page(view: HistoryView, since: int = 0, limit: int = 1000, max_points: int | None = None) -> bytes:
    """``GET /api/history``: iterations since + 1..since + limit, or with ``max_points`` every
    iteration after ``since`` in at most that many buckets (:func:`app.engine.history.buckets`).

    Costs O(limit) (or O(n - since) numpy work for buckets), whatever the run's length: the
    entries of the details window are the bytes made when their iteration closed, older ones are
    written from their summary row.
    """
    n, since = view.n, min(since, view.n)
    if max_points is not None:
        b = buckets(view, since, max_points)
        items = [_bucket_json(int(f), int(la), row) for f, la, row in zip(b.first, b.last, b.values)]
        end, bucket = n, b.size
    else:
        end, bucket = min(n, since + limit), 1
        split = max(min(view.details_from - 1, end), since)  # iterations since+1..split are summaries
        items = [_summary_page(view, since, split, end)] if split > since else []
        offset = view.details_from - 1
        items += [view.window[i - offset][1] or entry_json(view.window[i - offset][0]) for i in range(split, end)]
    head = (
        f'{{"total":{n},"since":{since},"next":{end if end < n else "null"},"bucket":{bucket},'
        f'"details_from":{view.details_from},"details_window":{view.log.details if view.log else 0},"iterations":['
    ).encode()
    return head + b",".join(items) + b"]}"


PAGES_KEPT = 8  # [-], pages of summaries only each log keeps serialized (about 0.19 kB per iteration)


@dataclass(frozen=True, eq=False)
class Bodies:
    """The REST bodies of one snapshot, made by the engine when it publishes the snapshot, so that
    reading the state costs a request no serialization and no engine time; the history is paged
    from the snapshot's view (O(page), the entries' JSON made once)."""

    state: bytes  # GET /api/state
    view: HistoryView  # the snapshot's history

    def history(self, since: int = 0, limit: int = 1000, max_points: int | None = None) -> bytes:
        """``GET /api/history`` (see :func:`history_page`)."""
        return history_page(self.view, since, limit, max_points)


def bodies(s: Snapshot, previous: Bodies | None = None) -> Bodies:
    """The bodies of s: O(1) in the history's length."""
    return Bodies(dumps(state(s)), s.history)
