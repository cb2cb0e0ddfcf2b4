"""Snapshots as the JSON of the REST API (plain dicts and lists, SI units)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

from app.engine.snapshot import HistoryEntry, Snapshot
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
        "robot": asdict(s.robot),
        "wall": {**asdict(s.wall), "point": list(s.wall.point), "normal": list(s.wall.normal)},
        "last_rms_error_m": s.last_rms_error_m,
        "error": s.error,
        "notice": s.notice,
        "preset": s.preset,
        "y0": list(s.y0),
        "version": s.version,
    }


def history_entry(h: HistoryEntry) -> dict[str, Any]:
    return {
        "iteration": h.iteration,
        "mean_rms_error_m": h.mean_rms_error_m,
        "max_error_m": h.max_error_m,
        "targets": [
            {"rms_error_m": t.rms_error_m, "max_error_m": t.max_error_m, "diverged": t.diverged} for t in h.targets
        ],
        "diverged": h.diverged,
    }


def history(s: Snapshot, since: int = 0) -> dict[str, Any]:
    """``GET /api/history``: every iteration after ``since``."""
    return {"iterations": [history_entry(h) for h in s.history[since:]]}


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


@dataclass(frozen=True, eq=False)
class Bodies:
    """The REST bodies of one snapshot, made by the engine when it publishes the snapshot, so that
    reading the state costs a request no serialization and no engine time."""

    state: bytes  # GET /api/state
    iterations: tuple[bytes, ...]  # one JSON object per history entry
    history_source: tuple[HistoryEntry, ...]  # the entries they were made from

    def history(self, since: int = 0) -> bytes:
        """``GET /api/history``: every iteration after ``since``."""
        return b'{"iterations":[' + b",".join(self.iterations[since:]) + b"]}"


def bodies(s: Snapshot, previous: Bodies | None = None) -> Bodies:
    """The bodies of s; history entries already serialized for ``previous`` are reused."""
    done: tuple[bytes, ...] = ()
    if previous is not None:
        n = len(previous.history_source)
        # The history only grows until a reset replaces it: one identity check tells which.
        if n <= len(s.history) and (n == 0 or s.history[n - 1] is previous.history_source[-1]):
            done = previous.iterations
    new = tuple(dumps(history_entry(h)) for h in s.history[len(done) :])
    return Bodies(dumps(state(s)), done + new, s.history)
