"""Snapshots as the JSON of the REST API (plain dicts and lists, SI units)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from app.snapshot import HistoryEntry, Snapshot
from cmp.simulation import Execution


def state(s: Snapshot) -> dict[str, Any]:
    """``GET /api/state``."""
    g = asdict(s.gains)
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
